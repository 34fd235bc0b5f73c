"""The ``mes-bench`` command line (thin: parsing, messages and exit codes).

Exit codes: 0 success; 1 the run finished but some cell raised an error, died or was
killed (see the report); 2 bad input or usage, an output location that cannot be used or a
run folder another run holds (checked before any work: nothing was run); 3 an output could
not be written on the way (a full disk, an I/O error: the message says what was kept);
4 mes-bench itself failed (out of memory, or a bug: the message names it, and
``MES_BENCH_DEBUG=1`` shows the traceback); 130 interrupted.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

EXIT_OK, EXIT_CELL_ERRORS, EXIT_BAD_INPUT, EXIT_WRITE_FAILED, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
EXIT_INTERNAL = 4


def _err(msg: str) -> None:
    print(f"mes-bench: error: {msg}", file=sys.stderr)


def _positive_seconds(text: str) -> float:
    value = _positive_float_or_none(text)
    if value is None:
        raise argparse.ArgumentTypeError(f"expected a positive number of seconds, got {text!r}")
    return value


def _positive_float_or_none(text: str) -> float | None:
    """Seconds > 0, or ``none``/``off`` for no limit (``0`` is an error, not "unlimited")."""
    if text.lower() in ("none", "off"):
        return None
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds or 'none', got {text!r}") from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"expected a positive number of seconds, got {text!r}")
    return value


def _solver_names(text: str) -> str:
    """``--solvers``: comma-separated names; an empty list is a usage error, not "every solver"."""
    if not [s for s in text.split(",") if s.strip()]:
        raise argparse.ArgumentTypeError("expected solver names (comma-separated), got none")
    return text


def _run_time_limit(text: str) -> float | None | str:
    """``auto`` (a budget that grows with the instance), seconds > 0, or ``none``."""
    if text.strip().lower() == "auto":
        return "auto"
    return _positive_float_or_none(text)


def _memory_limit(text: str) -> int | None:
    """A size such as ``4G`` or ``512M``, or ``none`` for no limit."""
    from mes_bench.bench.memory import parse_bytes

    try:
        return parse_bytes(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _checked(parse, ok, malformed: str, out_of_range: str):
    """An argparse type: ``parse(text)``, then ``ok(value)``; each failure says what was expected."""
    def convert(text: str):
        try:
            value = parse(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{malformed}, got {text!r}") from None
        if not ok(value):
            raise argparse.ArgumentTypeError(f"{out_of_range}, got {text!r}")
        return value
    return convert


_positive_int = _checked(int, lambda v: v >= 1, "expected an integer", "expected an integer >= 1")
#: A positive finite number (``inf``, ``nan``, ``0`` and negatives are usage errors).
_positive_finite = _checked(float, lambda v: v > 0 and math.isfinite(v), "expected a positive number",
                            "expected a positive finite number")


def _seed_ok(v: int) -> bool:
    from mes_bench.bench.config import MAX_SEED  # the one limit (results store seeds as 64-bit integers)

    return 0 <= v <= MAX_SEED


_seed = _checked(int, _seed_ok, "expected an integer seed", "expected a seed from 0 to 2^63 - 1")


def _default_out_dir() -> Path:
    import datetime as dt

    stamp = dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = Path("reports") / "runs"
    out = base / stamp
    k = 1
    while out.exists():
        k += 1
        out = base / f"{stamp}-{k}"
    return out


def _unusable_output(path, flag: str = "--out") -> bool:
    """Say why ``path`` cannot take an output file, before any work; ``True`` if it cannot."""
    from mes_bench.fileio import output_file_problem

    why = output_file_problem(path)
    if why:
        _err(f"{path}: {flag}: {why}")
    return bool(why)


def _emit(text: str, out) -> int:
    """Write ``text`` to the file ``out`` (atomically), or to standard output without one."""
    from mes_bench.fileio import atomic_write_text

    if out:
        if _unusable_output(out):
            return EXIT_BAD_INPUT
        try:
            atomic_write_text(out, text)
        except OSError as exc:
            _err(f"{out}: --out: cannot write: {(exc.strerror or str(exc)).lower()}; "
                 "any earlier file there is unchanged")
            return EXIT_WRITE_FAILED
        print(f"wrote {out}")
    else:
        sys.stdout.write(text)
    return EXIT_OK


# -- commands ---------------------------------------------------------------------------


def cmd_validate(args) -> int:
    from mes_bench.errors import InputError
    from mes_bench.instance import load_instance, scan_instance_files

    files, problems = scan_instance_files(args.paths)
    for exc in problems:
        print(str(exc), file=sys.stderr)
    bad = 0
    for f in files:
        try:
            inst = load_instance(f)
        except InputError as exc:
            bad += 1
            print(str(exc), file=sys.stderr)
            continue
        print(f"ok  {f}: {inst.name} ({inst.n_robots} robots, {inst.n_sensors} sensors, m_max {inst.m_max})")
    print(f"{len(files) - bad} of {len(files)} file(s) valid"
          + (f"; {len(problems)} path(s) could not be searched" if problems else ""), file=sys.stderr)
    return EXIT_OK if bad == 0 and not problems else EXIT_BAD_INPUT


def cmd_generate(args) -> int:
    from mes_bench.errors import InputError, Issue
    from mes_bench.fileio import atomic_write_text, output_file_problem
    from mes_bench.generate import check_arguments, generate_instance

    messages = []
    if args.family is not None:
        issues = [Issue(flag, "not used with --family (the family places the points)")
                  for flag, value in (("--side", args.side), ("--comm-range", args.comm_range)) if value is not None]
    else:
        issues = [Issue(flag, "required without --family") for flag, value in
                  (("--robots", args.robots), ("--m-max", args.m_max)) if value is None]
        if not issues:
            issues = check_arguments(args.robots, args.sensors, args.m_max, args.side, args.comm_range, args.seed)
    if issues:
        messages.append(str(InputError("generate arguments", issues)))
    why = output_file_problem(args.out)  # before any work
    if why:
        messages.append(f"{args.out}: --out: {why}")
    if messages:
        _err("\n".join(messages))
        return EXIT_BAD_INPUT
    if args.family is not None:
        from mes_bench.families import family_instance

        inst = family_instance(args.family, args.sensors, args.m_max, args.seed, n_robots=args.robots, name=args.name)
    else:
        inst = generate_instance(args.robots, args.sensors, args.m_max, args.seed, side=args.side,
                                 comm_range=args.comm_range, name=args.name)
    try:
        atomic_write_text(args.out, inst.to_json())
    except OSError as exc:
        _err(f"{args.out}: --out: cannot write: {(exc.strerror or str(exc)).lower()}; nothing was written "
             "(any earlier file there is unchanged)")
        return EXIT_WRITE_FAILED
    print(f"wrote {args.out}: {inst.name}, {inst.n_robots} robots, {inst.n_sensors} sensors, m_max {inst.m_max}")
    return EXIT_OK


def cmd_import(args) -> int:
    from mes_bench.importers import write_instance

    if _unusable_output(args.out):  # before reading anything: never a folder, a device, a pipe
        return EXIT_BAD_INPUT
    kw = {"m_max": args.m_max, "heading": args.heading, "scale": args.scale, "name": args.name,
          "comm_range": args.comm_range}
    if args.format == "cordeau":
        from mes_bench.importers.cordeau import import_cordeau

        result = import_cordeau(args.file, robots_per_depot=args.robots_per_depot, **kw)
    else:
        from mes_bench.importers.vrplib_files import import_vrplib

        result = import_vrplib(args.file, robots=args.robots, **kw)
    try:
        write_instance(result.instance, args.out, source=args.file)
    except OSError as exc:
        _err(f"{args.out}: --out: cannot write: {(exc.strerror or str(exc)).lower()}; nothing was written "
             "(any earlier file there is unchanged)")
        return EXIT_WRITE_FAILED
    inst = result.instance
    print(f"wrote {args.out}: {inst.name}, {inst.n_robots} robots, {inst.n_sensors} sensors, m_max {inst.m_max}")
    for note in result.notes:
        print(f"  {note}")
    return EXIT_OK


def _instance_and_table(args, *, csv_rows: bool = False):
    """The instance of ``args.instance`` and its action table under the planner options.

    The table is built only if its estimated peak memory (and, with ``csv_rows``, that of its CSV
    text) is within ``--memory-limit``; otherwise :class:`TooLargeError` names the estimate."""
    from mes_bench.actions import build_action_table
    from mes_bench.bench.memory import CSV_PER_ROW, DEFAULT_MEMORY_LIMIT, fmt_bytes, table_build_bytes
    from mes_bench.errors import TooLargeError
    from mes_bench.instance import load_instance
    from mes_bench.paths import make_planner
    from mes_bench.solving.sizes import Sizes

    inst = load_instance(args.instance)
    limit = getattr(args, "memory_limit", DEFAULT_MEMORY_LIMIT)
    sizes = Sizes.of(inst)
    need = table_build_bytes(sizes) + (CSV_PER_ROW * sizes.n_robots * sizes.n_actions if csv_rows else 0)
    if limit is not None and need > limit:
        raise TooLargeError(f"{args.instance}: the action table ({sizes.describe()}) needs about {fmt_bytes(need)} "
                            f"to build{' and write' if csv_rows else ''}, more than --memory-limit {fmt_bytes(limit)}; "
                            "lower m_max, or raise --memory-limit (none: no limit)")
    table = build_action_table(inst, make_planner(args.planner, inst, args.energy_engine),
                               cache_dir=args.cache_dir, use_cache=not args.no_cache)
    return inst, table


def cmd_actions(args) -> int:
    if args.csv and _unusable_output(args.csv, "--csv"):  # before the table is built
        return EXIT_BAD_INPUT
    try:
        inst, table = _instance_and_table(args, csv_rows=bool(args.csv))
    except ValueError as exc:
        _err(str(exc))
        return EXIT_BAD_INPUT
    how = "from the cache" if table.cached else f"built in {table.build_s * 1e3:.1f} ms ({table.n_segments} distinct segments)"
    print(f"{inst.name}: {table.n_robots} robots x {table.n_actions} actions, {how}")
    if args.csv:
        try:
            table.write_csv(args.csv)
        except OSError as exc:
            _err(f"{args.csv}: --csv: cannot write: {(exc.strerror or str(exc)).lower()}; "
                 "any earlier file there is unchanged")
            return EXIT_WRITE_FAILED
        print(f"wrote {args.csv}")
    return EXIT_OK


def cmd_run(args) -> int:
    from mes_bench.errors import InputError, InputErrors, TooLargeError
    from mes_bench.provenance import command_line
    from mes_bench.bench.config import RunConfig
    from mes_bench.bench.runner import run
    from mes_bench.bench.store import FolderBusyError
    from mes_bench.fileio import OutputWriteError

    solvers = [s.strip() for s in args.solvers.split(",") if s.strip()] if args.solvers else None
    if solvers == ["all"]:
        from mes_bench.bench.config import all_solvers

        solvers = all_solvers()
    options = {k: v for k, v in (("utility", args.utility), ("penalty", args.penalty),
                                  ("restarts", args.restarts), ("actions", args.actions)) if v is not None}
    try:
        config = RunConfig(solvers=solvers, solver_options=options, seeds=args.seeds, seed0=args.seed,
                           time_limit_s=args.time_limit,
                           max_iter=args.max_iter, planner=args.planner, energy_engine=args.energy_engine,
                           cache_dir=args.cache_dir,
                           use_cache=not args.no_cache, figures=not args.no_figures,
                           partition=args.partition, groups=args.groups, jobs=args.jobs, scheduler=args.scheduler,
                           memory_limit_bytes=args.memory_limit, isolate=args.isolate, oracle=args.oracle)
    except ValueError as exc:
        _err(str(exc))
        return EXIT_BAD_INPUT
    out_dir = Path(args.out) if args.out else _default_out_dir()
    try:
        result = run(args.paths, config, out_dir, progress=not args.quiet, command=command_line(), fresh=args.fresh)
    except (InputError, InputErrors, TooLargeError):
        raise  # bad instance files: the message of every command's bad input (_guarded)
    except KeyError as exc:
        _err(exc.args[0] if exc.args else str(exc))
        return EXIT_BAD_INPUT
    except (ValueError, FolderBusyError) as exc:  # ValueError includes OutputPathError
        _err(str(exc))
        return EXIT_BAD_INPUT
    except OutputWriteError as exc:
        _err(str(exc))
        return EXIT_WRITE_FAILED
    except KeyboardInterrupt:
        _err(f"interrupted; finished cells are in {out_dir / 'cells.jsonl'}, no results.csv was written; "
             "run the same command again to resume")
        return EXIT_INTERRUPTED
    n = len(result.results)
    print(f"{n} rows -> {result.out_dir / 'results.csv'}")
    code = _write_run_report(result.out_dir, None)
    if code != EXIT_OK:
        return code
    print(f"report   -> {result.out_dir / 'report.md'}")
    if result.errors:
        _err(f"{result.errors} cell(s) raised an error; see the report")
        return EXIT_CELL_ERRORS
    return EXIT_OK


def _write_run_report(out_dir: Path, figures: bool | None) -> int:
    """Write a finished run folder's report (under its lock); the exit code."""
    from mes_bench.bench.store import FolderBusyError, RunLock
    from mes_bench.errors import InputError
    from mes_bench.report.run import write_report

    try:
        with RunLock(out_dir):
            write_report(out_dir, figures=figures)
    except InputError as exc:
        _err(f"no report written:\n{exc}")
        return EXIT_BAD_INPUT
    except FolderBusyError as exc:
        _err(str(exc))
        return EXIT_BAD_INPUT
    except OSError as exc:
        _err(f"{out_dir}: cannot write the report: {(exc.strerror or str(exc)).lower()}; results.csv is complete; "
             f"free some space and run `mes-bench report {out_dir}` to write it")
        return EXIT_WRITE_FAILED
    except KeyboardInterrupt:
        _err(f"interrupted; results.csv is complete, report.md may be missing: run `mes-bench report {out_dir}`")
        return EXIT_INTERRUPTED
    return EXIT_OK


def cmd_report(args) -> int:
    from mes_bench.fileio import output_dir_problem

    out_dir = Path(args.run)
    if not out_dir.is_dir():
        _err(f"{out_dir}: not a run folder (no such folder)")
        return EXIT_BAD_INPUT
    why = output_dir_problem(out_dir)
    if why is not None:
        _err(f"{out_dir}: {why}")
        return EXIT_BAD_INPUT
    code = _write_run_report(out_dir, False if args.no_figures else None)
    if code == EXIT_OK:
        print(f"report -> {out_dir / 'report.md'}")
    return code


def cmd_verify(args) -> int:
    from mes_bench.instance import load_instance
    from mes_bench.paths import make_planner
    from mes_bench.verify import REFERENCES, read_plan, render, verify_plan

    inst = load_instance(args.instance)
    routes = read_plan(args.plan)
    references = args.references or (Path(args.instance).parent / REFERENCES)
    verdict = verify_plan(inst, routes, make_planner(args.planner, inst, args.energy_engine), references=references)
    sys.stdout.write(render(verdict, str(args.instance), str(args.plan)))
    return EXIT_OK if verdict.feasible else EXIT_CELL_ERRORS


def cmd_library(args) -> int:
    from mes_bench.fileio import output_dir_problem
    from mes_bench.library import build

    out = Path(args.out)
    why = output_dir_problem(out)
    if why is not None:
        _err(f"{out}: --out: {why}")
        return EXIT_BAD_INPUT
    try:
        paths = build(out)
    except OSError as exc:
        _err(f"{out}: cannot write: {(exc.strerror or str(exc)).lower()}")
        return EXIT_WRITE_FAILED
    print(f"wrote {len(paths)} instances and README.md to {out}")
    return EXIT_OK


def cmd_references(args) -> int:
    from mes_bench.library import update_references

    lib = Path(args.library)
    if not lib.is_dir():
        _err(f"{lib}: not a folder")
        return EXIT_BAD_INPUT
    if args.action == "report":
        return _references_report(args, lib)
    solvers = [s.strip() for s in args.solvers.split(",") if s.strip()] if args.solvers else None
    kw = {"solvers": solvers} if solvers else {}
    try:
        rows = update_references(lib, time_limit_s=args.time_limit, jobs=args.jobs, progress=not args.quiet,
                                 memory_limit_bytes=args.memory_limit, **kw)
    except KeyError as exc:
        _err(exc.args[0] if exc.args else str(exc))
        return EXIT_BAD_INPUT
    proven = sum(r["status"] == "proven" for r in rows)
    print(f"{len(rows)} references ({proven} proven) -> {lib / 'references.csv'}")
    return EXIT_OK


def _references_report(args, lib: Path) -> int:
    from mes_bench.fileio import output_dir_problem
    from mes_bench.report.library import write_library_report

    run_dir = Path(args.run) if args.run else lib / ".runs" / f"limit_{args.time_limit:g}s"
    if not (run_dir / "results.csv").is_file():
        _err(f"{run_dir}: not a finished run of `mes-bench references update` (no results.csv); "
             "give it with --run")
        return EXIT_BAD_INPUT
    out = Path(args.out)
    why = output_dir_problem(out, files=("report.md",), folders=("figures",))
    if why is not None:
        _err(f"{out}: {why}")
        return EXIT_BAD_INPUT
    path = write_library_report(run_dir, lib, out)
    print(f"report -> {path}")
    return EXIT_OK


def cmd_plan(args) -> int:
    from mes_bench.instance import load_instance
    from mes_bench.paths import make_planner
    from mes_bench.plotting.maps import plan_figure
    from mes_bench.routes.oracle import stop_energies_j
    from mes_bench.tours import route_indices, tour_plans

    if args.out and _unusable_output(args.out):  # before any planning
        return EXIT_BAD_INPUT
    inst = load_instance(args.instance)
    route = [s.strip() for s in args.route.split(",") if s.strip()] if args.route else []
    try:
        robot, seq = route_indices(inst, args.robot, route, source=str(args.instance))
        planner = make_planner(args.planner, inst, args.energy_engine)
        plans = tour_plans(inst, robot, list(seq), planner)
    except ValueError as exc:
        _err(str(exc))
        return EXIT_BAD_INPUT
    stops = ["home", *route, "home"]
    print(f"{inst.name}: robot {args.robot}, planner {args.planner}, engine {args.energy_engine}")
    print(f"{'segment':<16} {'length (m)':>11} {'time (s)':>9} {'energy (J)':>11}  pieces")
    for k, plan in enumerate(plans):
        kinds = "".join("S" if type(p).__name__ == "Line" else ("L" if p.sweep > 0 else "R") for p in plan.pieces)
        print(f"{stops[k] + ' -> ' + stops[k + 1]:<16} {plan.length_m:>11.3f} {plan.duration_s:>9.3f} "
              f"{plan.energy_j:>11.3f}  {kinds}")
    total, seconds = sum(p.energy_j for p in plans), sum(p.duration_s for p in plans)
    stop_j = stop_energies_j(inst, planner)
    if stop_j is not None and seq:  # v2: the stops at the sensors (as every energy counts them)
        dwell, energy = float(inst.dwell_s()[list(seq)].sum()), float(stop_j[list(seq)].sum())
        print(f"{'stops':<16} {'':>11} {dwell:>9.3f} {energy:>11.3f}")
        total, seconds = total + energy, seconds + dwell
    print(f"{'total':<16} {sum(p.length_m for p in plans):>11.3f} {seconds:>9.3f} {total:>11.3f}")
    if inst.has_budgets:
        battery = float(inst.batteries_j()[robot])
        print(f"battery budget {battery:,.3f} J" + (": over it" if total > battery else ""))
    if args.out:
        try:
            plan_figure(inst, args.robot, route, plans, args.out)
        except OSError as exc:
            _err(f"{args.out}: --out: cannot write: {(exc.strerror or str(exc)).lower()}")
            return EXIT_WRITE_FAILED
        print(f"wrote {args.out}")
    return EXIT_OK


def cmd_analyze(args) -> int:
    from mes_bench.game.analysis import equilibrium_report
    from mes_bench.problem import Problem
    from mes_bench.problem import sensor_cost_scale

    try:
        inst, table = _instance_and_table(args)
        problem = Problem(table, inst.name)
        penalty = args.penalty * sensor_cost_scale(problem)
        rep = equilibrium_report(problem, args.utility, penalty)
    except ValueError as exc:
        _err(str(exc))
        return EXIT_BAD_INPUT
    print(f"{inst.name}: {rep['robots']} robots, {rep['sensors']} sensors, m_max {rep['m_max']}, "
          f"{rep['joint_actions']:,} joint actions; utility {args.utility}, penalty C = {penalty:.1f} J")
    print(f"pure Nash equilibria: {rep['pure_ne']} ({rep['acceptable_ne']} acceptable); "
          f"acceptable joint actions: {rep['acceptable']} ({rep['well_ordered']} well-ordered, "
          f"{rep['well_ordered_ne']} of them equilibria)")
    def joules(x: float) -> str:
        return "none" if math.isnan(x) else f"{x:.2f} J"

    print(f"acceptable energy: best {joules(rep['best_acceptable_j'])}, worst {joules(rep['worst_acceptable_j'])}; "
          f"over acceptable equilibria: best {joules(rep['best_acceptable_ne_j'])}, "
          f"worst {joules(rep['worst_acceptable_ne_j'])}")
    print(f"the optimum is an equilibrium: {'yes' if rep['optimum_is_ne'] else 'no'}")
    top = rep["max_potential_ne"]
    if top is not None:
        print(f"equilibrium of largest potential: {top['label']} ({top['energy_j']:.2f} J, "
              f"{'acceptable' if top['acceptable'] else 'not acceptable'})")
    ex, od = rep["exact"], rep["ordinal"]
    print(f"exact potential game (with the game's potential): {'yes' if ex.is_exact else 'no'}"
          + ("" if ex.is_exact or ex.counterexample is None else f"; counterexample: {ex.counterexample.describe(problem)}"))
    print(f"generalized ordinal potential exists: {'yes' if od.has_generalized_ordinal_potential else 'no'}"
          + (f" ({od.n_on_cycles} joint actions on improvement cycles)" if not od.has_generalized_ordinal_potential else ""))
    return EXIT_OK


def cmd_reproduce(args) -> int:
    from mes_bench.studies.reproduce import reproduce

    try:
        path = reproduce(args.out, seeds=args.seeds, seed0=args.seed, instances=args.instances,
                         progress=not args.quiet, jobs=args.jobs, fresh=args.fresh, actions=args.actions)
    except ValueError as exc:
        _err(str(exc))
        return EXIT_BAD_INPUT
    print(f"report -> {path}")
    return EXIT_OK


def cmd_bench_report(args) -> int:
    from mes_bench.report.bench import load_benchmarks, render

    files = list(args.json)
    written = list(args.written_by or [])
    if len(files) > 1 and written and len(written) != len(files):
        _err(f"--written-by: given {len(written)} times for {len(files)} files; give it once per file, in order, "
             "or not at all")
        return EXIT_BAD_INPUT
    data = [load_benchmarks(f) for f in files]
    out = str(args.out) if args.out else None
    if len(files) == 1:
        text = render(data[0], source=str(files[0]), out=out, written_by=written[0] if written else None)
    else:
        text = render(data, source=[str(f) for f in files], out=out, written_by=written or [None] * len(files))
    return _emit(text, args.out)


def _a_run_file(out, *run_dirs) -> bool:
    """Say so when ``out`` is one of the runs' own files (its table, logs, record or report); ``True`` if it is."""
    from mes_bench.fileio import RUN_FILES

    if not out:
        return False
    target = Path(out).resolve()
    for run_dir in run_dirs:
        base = Path(run_dir)
        if base.is_file():  # a results.csv given instead of its folder
            base = base.parent
        if target in {(base / name).resolve() for name in RUN_FILES}:
            _err(f"{out}: --out: is {target.name} of the run {run_dir}; choose another file (the run's own files "
                 "are never overwritten)")
            return True
    return False


def cmd_summary(args) -> int:
    from mes_bench.provenance import command_line
    from mes_bench.report.summary import write_summary

    if args.out and (_unusable_output(args.out) or _a_run_file(args.out, args.run_dir)):
        return EXIT_BAD_INPUT
    try:
        path = write_summary(args.run_dir, args.out, draw=not args.no_figures, target_gap=args.target_gap,
                             command=command_line())
    except OSError as exc:
        _err(f"{args.out or args.run_dir}: cannot write the summary: {(exc.strerror or str(exc)).lower()}; "
             "the run's files are unchanged")
        return EXIT_WRITE_FAILED
    print(f"summary -> {path}")
    return EXIT_OK


def cmd_compare(args) -> int:
    from mes_bench.provenance import command_line
    from mes_bench.report.compare import compare_runs, render

    if args.out and (_unusable_output(args.out) or _a_run_file(args.out, args.run_a, args.run_b)):
        return EXIT_BAD_INPUT
    c, a, b, fa, fb = compare_runs(args.run_a, args.run_b, time_band=args.time_band, min_time_s=args.min_time,
                                   gap_band=args.gap_band)
    code = _emit(render(c, fa, fb, a, b, command=command_line()), args.out)
    if code != EXIT_OK:  # a failed write is never a clean comparison
        return code
    if c.errors:
        _err(f"{len(c.errors)} proven optimum/optima changed between the runs (see the Errors table)")
    return c.exit_code


_fraction = _checked(lambda t: float(t.rstrip("%")) / (100.0 if t.endswith("%") else 1.0),
                     lambda v: v >= 0 and math.isfinite(v), "expected a number (0.01 or 1%)", "expected a number >= 0")
_band = _checked(float, lambda v: v > 1 and math.isfinite(v), "expected a factor > 1", "expected a factor > 1")
_seconds = _checked(float, lambda v: v >= 0 and math.isfinite(v), "expected seconds >= 0", "expected seconds >= 0")


def _size_list(text: str | None, what: str) -> list[int] | None:
    """``"4,6,8"`` -> ``[4, 6, 8]``; ``"none"`` or ``""`` -> ``[]``; ``None`` -> ``None`` (the default)."""
    if text is None:
        return None
    if text.strip().lower() in ("", "none"):
        return []
    try:
        values = [int(x) for x in text.split(",")]
    except ValueError:
        raise ValueError(f"{what}: expected comma-separated integers or 'none', got {text!r}") from None
    return values


def cmd_scale(args) -> int:
    from mes_bench.studies.scale import DEFAULT_LARGE_SIZES, DEFAULT_SIZES, run_scale

    try:
        sizes = _size_list(args.sizes, "--sizes")
        large = _size_list(args.large_sizes, "--large-sizes")
        large_m = _size_list(args.large_m_max, "--large-m-max")
    except ValueError as exc:
        _err(str(exc))
        return EXIT_BAD_INPUT
    if sizes is not None and any(m < 2 for m in sizes):
        _err("--sizes: every size must be at least 2 sensors")
        return EXIT_BAD_INPUT
    if large_m is not None and any(k < 2 for k in large_m):
        _err("--large-m-max: every m_max must be at least 2 (robots are ceil(M / (m_max - 1)))")
        return EXIT_BAD_INPUT
    kw = {"sizes": sizes} if sizes is not None else {}
    if large is not None:
        kw["large_sizes"] = large
    if large_m is not None:
        kw["large_m"] = large_m
    eff_small = list(DEFAULT_SIZES) if sizes is None else sizes
    eff_large = list(DEFAULT_LARGE_SIZES) if large is None else large
    if eff_small and eff_large and min(eff_large) <= max(eff_small):
        _err(f"--large-sizes: every oracle size must exceed the largest table size ({max(eff_small)})")
        return EXIT_BAD_INPUT
    if not eff_small and not eff_large:
        _err("--sizes and --large-sizes: nothing to run")
        return EXIT_BAD_INPUT
    path = run_scale(args.out, seeds=args.seeds, time_limit_s=args.time_limit, progress=not args.quiet,
                     large_time_limit_s=args.large_time_limit, bp_max_labels=args.bp_max_labels, jobs=args.jobs,
                     fresh=args.fresh, **kw)
    print(f"report -> {path}")
    return EXIT_OK


def cmd_solvers(args) -> int:
    from mes_bench.registry import solver_names, solver_spec

    for name in solver_names():
        spec = solver_spec(name)
        opts = ", ".join(f"{k}={v!r}" for k, v in spec.defaults.items()) or "-"
        budgets = "; keeps battery budgets" if getattr(spec.cls, "honours_budgets", False) else ""
        print(f"{name:<18} {spec.kind:<10} {spec.description}{budgets}  [options: {opts}]")
    return EXIT_OK


def cmd_schema(args) -> int:
    import json

    from mes_bench.instance import json_schema

    text = json.dumps(json_schema(), indent=2) + "\n"
    return _emit(text, args.out)


# -- parser -----------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    from mes_bench import __version__
    from mes_bench.bench.config import GROUPS, ISOLATION, ORACLE_STARTS, PARTITIONS
    from mes_bench.bench.memory import DEFAULT_MEMORY_LIMIT
    from mes_bench.energy.engines import DEFAULT_ENGINE
    from mes_bench.families import FAMILIES
    from mes_bench.game import UTILITIES
    from mes_bench.importers.common import HEADING_RULES
    from mes_bench.paths import DEFAULT_PLANNER, ENGINES, PLANNERS
    from mes_bench.registry import MAIN_PANEL
    from mes_bench.solving.actions import ACTION_MODES

    p = argparse.ArgumentParser(prog="mes-bench", description=(
        "Benchmark suite for energy-aware multi-robot data collection: game-theoretic "
        "learners against an exact HiGHS MILP and convex bounds."))
    p.add_argument("--version", action="version", version=f"mes-bench {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def planner_args(sp, cache: bool = True):
        sp.add_argument("--planner", default=DEFAULT_PLANNER, choices=list(PLANNERS),
                        help=f"segment planner (default: {DEFAULT_PLANNER})")
        sp.add_argument("--energy-engine", default=DEFAULT_ENGINE, choices=list(ENGINES),
                        help=f"velocity-profile engine for segment energies (default: {DEFAULT_ENGINE})")
        if not cache:
            return
        sp.add_argument("--cache-dir", default=None, help="action-table cache (default: ~/.cache/mes-bench)")
        sp.add_argument("--no-cache", action="store_true", help="neither read nor write the table cache")

    sp = sub.add_parser("validate", help="check instance files and folders")
    sp.add_argument("paths", nargs="+", metavar="PATH")
    sp.set_defaults(func=cmd_validate)

    sp = sub.add_parser("generate", help="write a random instance (uniform, or of a family: --family)")
    sp.add_argument("--family", default=None, choices=list(FAMILIES),
                    help="; ".join(f"{f.name}: {f.description}" for f in FAMILIES.values()))
    sp.add_argument("--robots", type=int, default=None, help="required without --family (a family has a default)")
    sp.add_argument("--sensors", type=int, required=True)
    sp.add_argument("--m-max", type=int, default=None, help="required without --family (a family's default: 4, long: 8)")
    sp.add_argument("--seed", type=_seed, required=True, help="integer >= 0")
    sp.add_argument("--side", type=float, default=None, help="square side in metres (default 5 sqrt(N+M))")
    sp.add_argument("--comm-range", type=float, default=None, help="communication range in metres")
    sp.add_argument("--name", default=None)
    sp.add_argument("--out", required=True, metavar="FILE")
    sp.set_defaults(func=cmd_generate)

    sp = sub.add_parser("import", help="convert a standard routing instance file (Cordeau MDVRP, VRPLIB)")
    fmt = sp.add_subparsers(dest="format", required=True, metavar="FORMAT")
    for f, help_text in (("cordeau", "Cordeau's multi-depot VRP files (p01-p23, pr01-pr10)"),
                         ("vrplib", "VRPLIB files through the vrplib package (extra: peers)")):
        fp = fmt.add_parser(f, help=help_text)
        fp.add_argument("file", metavar="FILE")
        fp.add_argument("--m-max", type=_positive_int, required=True, help="most sensors per tour")
        if f == "cordeau":
            fp.add_argument("--robots-per-depot", type=_positive_int, default=None, metavar="R",
                            help="robots at each depot (default: the file's m, capped at ceil(customers / m_max))")
        else:
            fp.add_argument("--robots", type=_positive_int, default=None, metavar="R",
                            help="robots in all, dealt to the depots in turn (default: VEHICLES, "
                                 "else ceil(customers / m_max))")
        fp.add_argument("--heading", default="centroid", choices=list(HEADING_RULES),
                        help="robots face the customers' centroid (default), their nearest customer, or east")
        fp.add_argument("--scale", type=float, default=1.0, help="metres per file unit (default 1)")
        fp.add_argument("--comm-range", type=float, default=None, help="robots' communication range in metres")
        fp.add_argument("--name", default=None, help="instance name (default: the file's)")
        fp.add_argument("--out", required=True, metavar="FILE")
        fp.set_defaults(func=cmd_import, input_error="cannot import, nothing was written:")

    sp = sub.add_parser("actions", help="build an instance's action table")
    sp.add_argument("instance", metavar="INSTANCE")
    sp.add_argument("--csv", default=None, metavar="OUT", help="write robot, action, n_sensors, energy_j")
    sp.add_argument("--memory-limit", type=_memory_limit, default=DEFAULT_MEMORY_LIMIT, metavar="SIZE",
                    help=f"refuse a table whose estimated build (and CSV) exceeds it (default "
                         f"{DEFAULT_MEMORY_LIMIT // 1024 ** 3}G; none: no limit)")
    planner_args(sp)
    sp.set_defaults(func=cmd_actions)

    sp = sub.add_parser("run", help="run solvers on instances; write results, report and figures")
    sp.add_argument("paths", nargs="+", metavar="PATH", help="instance files or folders (recursive)")
    sp.add_argument("--solvers", type=_solver_names, default=None, help="comma-separated names (see `mes-bench solvers`), or all; default: "
                                                    "the main panel (" + ", ".join(MAIN_PANEL) + ")")
    sp.add_argument("--seeds", type=_positive_int, default=1, help="number of seeds (default 1)")
    sp.add_argument("--seed", type=_seed, default=0, help="first seed, an integer >= 0 (default 0)")
    sp.add_argument("--time-limit", type=_run_time_limit, default="auto",
                    help="seconds per cell, 'none', or 'auto' (default): a budget that grows with the instance, "
                         "sensors / 50 s, at least 1 s and at most 20 s")
    sp.add_argument("--max-iter", type=_positive_int, default=None, help="iteration cap for learners")
    sp.add_argument("--utility", default=None, choices=list(UTILITIES),
                    help="utility of the game-theoretic learners (default: marginal)")
    sp.add_argument("--penalty", type=_positive_finite, default=None,
                    help="marginal utility's penalty C, in units of the sensor cost scale (the dearest sensor "
                         "to visit alone: max over sensors of the cheapest single-sensor tour)")
    sp.add_argument("--restarts", type=_positive_int, default=None, help="independent runs per learner cell")
    sp.add_argument("--actions", default=None, choices=list(ACTION_MODES),
                    help="learners: play over action-table rows or over routes through the route oracle "
                         "(default auto: the table where it is built, else the oracle)")
    sp.add_argument("--out", default=None, metavar="DIR", help="output folder (default: reports/runs/<time>)")
    sp.add_argument("--no-figures", action="store_true")
    sp.add_argument("--partition", default="voronoi", choices=list(PARTITIONS),
                    help="teams with a comm_range: voronoi solves each communication group alone (default), "
                         "none the whole team, both both (the report gives the price of partitioning)")
    sp.add_argument("--groups", default="clique", choices=list(GROUPS),
                    help="a communication group (the paper's 'fully connected'): clique, robots all in range of "
                         "each other (default), or component, robots that reach each other by relay")
    sp.add_argument("--jobs", type=_positive_int, default=1, help="cells run at once in local processes (default 1)")
    sp.add_argument("--scheduler", default=None, metavar="ADDRESS", help="run cells on a Dask scheduler")
    sp.add_argument("--memory-limit", type=_memory_limit, default=DEFAULT_MEMORY_LIMIT, metavar="SIZE",
                    help="skip a cell whose estimated memory exceeds SIZE and kill one that grows past it "
                         f"(e.g. 2G, 512M, none; default {DEFAULT_MEMORY_LIMIT // 1024 ** 3}G)")
    sp.add_argument("--isolate", default="auto", choices=list(ISOLATION),
                    help="run cells in a watched child process: auto (large memory estimates, cells that "
                         "crashed before), always, never (default auto)")
    sp.add_argument("--oracle", default="cold", choices=list(ORACLE_STARTS),
                    help="how each cell's route oracle starts: cold, on a fresh oracle holding only the action "
                         "table's segments, so no cell reuses segments an earlier cell planned (default); shared, "
                         "one oracle per instance (faster; times then depend on the order of the cells)")
    sp.add_argument("--fresh", action="store_true", help="discard finished cells of an earlier run in --out")
    sp.add_argument("--quiet", action="store_true", help="no progress bar")
    planner_args(sp)
    sp.set_defaults(func=cmd_run, input_error="invalid input, nothing was run:")

    sp = sub.add_parser("report", help="write a finished run folder's report again from its files")
    sp.add_argument("run", metavar="RUN_DIR", help="a folder `mes-bench run` finished (results.csv, run.json)")
    sp.add_argument("--no-figures", action="store_true")
    sp.set_defaults(func=cmd_report)

    sp = sub.add_parser("library", help="write the benchmark library's instances (mes_bench.library.SPEC)")
    sp.add_argument("--out", default="instances/lib", metavar="DIR", help="default instances/lib")
    sp.set_defaults(func=cmd_library)

    sp = sub.add_parser("references", help="improve a library's reference values (best plans that verify, "
                                           "higher bounds)")
    sp.add_argument("action", choices=["update", "report"],
                    help="update: run and improve references.csv; report: write a report of such a run")
    sp.add_argument("library", nargs="?", default="instances/lib", metavar="DIR", help="default instances/lib")
    sp.add_argument("--time-limit", type=_positive_seconds, default=600.0, metavar="S",
                    help="per cell (default 600 s); report: which run (DIR/.runs/limit_<S>s)")
    sp.add_argument("--run", default=None, metavar="RUN_DIR", help="report: the run folder (default from --time-limit)")
    sp.add_argument("--out", default="reports/library", metavar="DIR", help="report: default reports/library")
    sp.add_argument("--solvers", type=_solver_names, default=None, help="comma-separated (default: milp, branch-price, coalition-rr, "
                                                    "coalition-br, pyvrp)")
    sp.add_argument("--jobs", type=_positive_int, default=1)
    sp.add_argument("--memory-limit", type=_memory_limit, default=DEFAULT_MEMORY_LIMIT, metavar="SIZE",
                    help=f"as for run (default {DEFAULT_MEMORY_LIMIT // 1024 ** 3}G)")
    sp.add_argument("--quiet", action="store_true")
    sp.set_defaults(func=cmd_references, input_error="cannot update the references:")

    sp = sub.add_parser("verify", help="check a plan made by anything: every violation (exit 1), or the "
                                       "team energy recomputed and the gap to the library's reference (exit 0)")
    sp.add_argument("instance", metavar="INSTANCE")
    sp.add_argument("plan", metavar="PLAN.json", help="JSON with a 'routes' object: robot id -> sensor ids in order")
    sp.add_argument("--references", default=None, metavar="CSV",
                    help="the references table (default: references.csv beside the instance, if there)")
    planner_args(sp, cache=False)
    sp.set_defaults(func=cmd_verify, input_error="cannot verify:")

    sp = sub.add_parser("plan", help="plan one robot's tour; print segment energies, draw it")
    sp.add_argument("instance", metavar="INSTANCE")
    sp.add_argument("--robot", required=True, metavar="ID")
    sp.add_argument("--route", default="", metavar="T1,T3", help="sensor ids in visiting order")
    sp.add_argument("--out", default=None, metavar="FILE.png", help="map with speed and power against time")
    planner_args(sp, cache=False)
    sp.set_defaults(func=cmd_plan)

    sp = sub.add_parser("analyze", help="enumerate a small game's equilibria and check its potential")
    sp.add_argument("instance", metavar="INSTANCE")
    sp.add_argument("--utility", default="marginal", choices=list(UTILITIES))
    sp.add_argument("--penalty", type=_positive_finite, default=2.0,
                    help="marginal utility's C in units of the sensor cost scale (default 2)")
    planner_args(sp)
    sp.set_defaults(func=cmd_analyze)

    sp = sub.add_parser("reproduce", help="reproduce the seed paper's cases, figures and claims")
    sp.add_argument("--out", default="reports/paper", metavar="DIR")
    sp.add_argument("--seeds", type=_positive_int, default=20, help="runs per learner and utility (default 20)")
    sp.add_argument("--seed", type=_seed, default=0, help="first seed, an integer >= 0 (default 0)")
    sp.add_argument("--instances", default="instances/paper", help="folder holding case1.json and case2.json")
    sp.add_argument("--jobs", type=_positive_int, default=1, help="cells run at once in local processes (default 1)")
    sp.add_argument("--fresh", action="store_true", help="discard finished cells of an earlier reproduction in --out")
    sp.add_argument("--actions", choices=list(ACTION_MODES), default="auto",
                    help="learners: play over action-table rows or over routes through the route oracle "
                         "(default auto: the table, which the paper's cases have)")
    sp.add_argument("--quiet", action="store_true")
    sp.set_defaults(func=cmd_reproduce)

    sp = sub.add_parser("bench-report", help="turn pytest-benchmark JSON files into markdown tables")
    sp.add_argument("json", metavar="BENCH.json", nargs="+",
                    help="one file, or several: a later file's run of a benchmark replaces an earlier one's")
    sp.add_argument("--out", default=None, metavar="FILE.md")
    sp.add_argument("--written-by", default=None, metavar="COMMAND", action="append",
                    help="the pytest command that wrote the JSON file, for the header (default: the whole benchmark "
                         "run); once per file, in order")
    sp.set_defaults(func=cmd_bench_report)

    sp = sub.add_parser("summary", help="a finished run across its instances: performance and gap profiles, "
                                        "a table per solver")
    sp.add_argument("run_dir", metavar="RUN_DIR", help="a run folder (its results.csv is read)")
    sp.add_argument("--out", default=None, metavar="FILE.md", help="default RUN_DIR/summary.md; figures/ beside it")
    sp.add_argument("--target-gap", type=_fraction, default=0.01, metavar="GAP",
                    help="an acceptable plan within this gap of the best bound solves (default 0.01, or 1%%)")
    sp.add_argument("--no-figures", action="store_true")
    sp.set_defaults(func=cmd_summary, input_error="cannot summarise, nothing was written:")

    sp = sub.add_parser("compare", help="the same cells in two runs: changed optima (exit 1), regressions, "
                                        "improvements")
    sp.add_argument("run_a", metavar="RUN_A", help="the earlier run's folder (or results.csv)")
    sp.add_argument("run_b", metavar="RUN_B", help="the later run's folder (or results.csv)")
    sp.add_argument("--out", default=None, metavar="FILE.md", help="write the markdown here (default: stdout)")
    sp.add_argument("--time-band", type=_band, default=2.0, metavar="FACTOR",
                    help="wall-time ratios within 1/FACTOR..FACTOR are noise (default 2)")
    sp.add_argument("--min-time", type=_seconds, default=0.05, metavar="S",
                    help="wall-time changes under S seconds are noise (default 0.05)")
    sp.add_argument("--gap-band", type=_fraction, default=0.001, metavar="GAP",
                    help="gap changes up to GAP (Delta; relative energy where no gap) are noise (default 0.001)")
    sp.set_defaults(func=cmd_compare, input_error="cannot compare:")

    sp = sub.add_parser("scale", help="scale study: learners against the exact models as instances grow, "
                                      "past the action table with branch-price as the reference")
    sp.add_argument("--out", default="reports/scale", metavar="DIR")
    sp.add_argument("--sizes", default=None,
                    help="table sizes: comma-separated sensor counts, m_max 2 and 3, robots ceil(M/2), action table "
                         "built ('none': skip; default 4,6,8,10,12,16,20,24)")
    sp.add_argument("--large-sizes", default=None,
                    help="oracle sizes: sensor counts past the table sizes, no table, each cell on a cold route oracle "
                         "('none': skip; default 40,80,120,200)")
    sp.add_argument("--large-m-max", default=None,
                    help="m_max values at oracle sizes, robots ceil(M / (m_max - 1)) (default 3,5)")
    sp.add_argument("--seeds", type=_positive_int, default=3)
    sp.add_argument("--time-limit", type=_positive_seconds, default=60.0,
                    help="seconds per run at table sizes (default 60)")
    sp.add_argument("--large-time-limit", type=_positive_seconds, default=300.0,
                    help="seconds per run at oracle sizes, branch-price's included (default 300)")
    sp.add_argument("--bp-max-labels", type=_positive_int, default=None, metavar="N",
                    help="branch-price's pricing label budget at oracle sizes (default: the solver's, 2,000,000)")
    sp.add_argument("--jobs", type=_positive_int, default=1, help="cells run at once in local processes (default 1)")
    sp.add_argument("--fresh", action="store_true", help="discard finished cells of an earlier study in --out")
    sp.add_argument("--quiet", action="store_true")
    sp.set_defaults(func=cmd_scale)

    sp = sub.add_parser("solvers", help="list registered solvers")
    sp.set_defaults(func=cmd_solvers)

    sp = sub.add_parser("schema", help="print or write the instance JSON Schema")
    sp.add_argument("--out", default=None, metavar="FILE")
    sp.set_defaults(func=cmd_schema)
    return p


def main(argv: list[str] | None = None) -> int:
    from mes_bench import provenance

    provenance.ARGV = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    return _guarded(args)


def _guarded(args) -> int:
    """Run the command; the one place where bad input of any command becomes its message and exit 2.

    A command's own context for the message (``input_error``, set on its parser: what was not
    done) heads the error's text, which names the file, the field and the reason.
    """
    from mes_bench.errors import InputError, InputErrors, TooLargeError
    from mes_bench.importers import MissingDependencyError

    try:
        return int(args.func(args))
    except MissingDependencyError as exc:  # says which extra to install
        _err(str(exc))
        return EXIT_BAD_INPUT
    except (InputError, InputErrors, TooLargeError) as exc:
        context = getattr(args, "input_error", "")
        _err(f"{context}\n{exc}" if context else str(exc))
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        _err("interrupted")
        return EXIT_INTERRUPTED
    except MemoryError:
        _err("out of memory: this machine could not hold what the command needed (lower the instance's size "
             "or m_max, or give --memory-limit where the command has it)")
        return EXIT_INTERNAL
    except Exception as exc:  # noqa: BLE001 - the last resort: a bug is named, never a traceback
        import os
        import traceback

        if os.environ.get("MES_BENCH_DEBUG"):
            traceback.print_exc()
        _err(f"internal error, a bug in mes-bench ({type(exc).__name__}: {exc}); please report it with the "
             "command; MES_BENCH_DEBUG=1 shows the traceback")
        return EXIT_INTERNAL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
