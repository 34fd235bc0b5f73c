"""The set-partitioning model over an action table, shared by ``milp*`` and ``lp-bound``.

Variables ``x[r, a]`` (robot ``r`` plays column ``a``)::

    minimise    sum_{r,a} E[r, a] x[r, a]
    subject to  sum_a x[r, a] = 1                  for every robot r
                sum_{r,a} B[a, s] x[r, a] = 1      for every sensor s
                x binary (MILP) or x >= 0 (LP relaxation; x <= 1 is implied)

Columns are either the full table (every ordering, as the paper poses it) or the
pruned one (cheapest ordering of each sensor set per robot), which is exact because
only the set of an action enters the constraints.
"""

from __future__ import annotations

import os
import sys
import warnings
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from mes_bench.problem import Problem
from mes_bench.solving.sizes import Sizes

_banner_done = False

# Memory of a MILP through cvxpy and HiGHS (bytes; measured peaks in docs/design-measurements.md,
# with margins): per column (cvxpy's variable, HiGHS' bounds, costs, basis) and per constraint
# nonzero (scipy's matrix, cvxpy's canonicalised copies, HiGHS' column- and row-wise copies, presolve)
MILP_PER_COLUMN = 256
MILP_PER_NONZERO = 400


def setpart_bytes(s: Sizes, *, prune: bool) -> int:
    """Working memory of the set-partitioning model (``milp``, ``milp-full``, ``lp-bound``).

    Columns: one per robot and sensor set (``prune``) or ordering; nonzeros: one per
    column in its robot's row and one per sensor it visits.
    """
    per_robot = s.n_sets if prune else s.n_actions
    cols = s.n_robots * per_robot
    nnz = model_nonzeros(s, prune=prune)
    pruning = (16 * s.n_actions + 8 * cols + 4 * per_robot * s.m_max) if prune else 0
    return int(MILP_PER_COLUMN * cols + MILP_PER_NONZERO * nnz + pruning)


def highs_feasible() -> int:
    """HiGHS' solution status "feasible" (``kSolutionStatusFeasible``), as the integer its info reports."""
    import highspy

    return int(highspy.SolutionStatus.kSolutionStatusFeasible)


def silence_highs_banner() -> None:
    """HiGHS prints a copyright banner on stdout once per process, whatever the options.

    Create one ``Highs`` object with file descriptor 1 pointed at ``/dev/null`` so the
    banner never lands in a user's terminal or in a results pipe.
    """
    global _banner_done
    if _banner_done:
        return
    import highspy

    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 1)
            highspy.Highs()
    finally:
        os.dup2(saved, 1)
        os.close(saved)
    _banner_done = True


@dataclass(frozen=True)
class SetPartitionData:
    """Matrices of the model. Column ``r * C + a`` is robot ``r``'s column ``a``."""

    cost: np.ndarray          # (N * C,)
    a_eq: sp.csr_matrix       # (N + M, N * C)
    n_robots: int
    n_cols: int               # C, columns per robot
    col_action: np.ndarray    # (N, C) full-table row of each column

    def decode(self, x: np.ndarray) -> np.ndarray | None:
        """Joint action from a 0/1 vector, or ``None`` if ``x`` is not a valid assignment."""
        if x is None:
            return None
        X = np.asarray(x, dtype=float).reshape(self.n_robots, self.n_cols)
        if not np.all(np.isfinite(X)):
            return None
        cols = X.argmax(axis=1)
        picked = X[np.arange(self.n_robots), cols]
        if np.any(picked < 0.5) or np.any(np.abs(X.sum(axis=1) - 1) > 1e-6):
            return None
        return self.col_action[np.arange(self.n_robots), cols]


def build_data(problem: Problem, prune: bool) -> SetPartitionData:
    if prune:
        pr = problem.pruned
        seqs, energy, col_action = pr.set_seqs, pr.energy_j, pr.best_action
    else:
        seqs, energy = problem.table.seqs, problem.energy_j
        col_action = np.broadcast_to(np.arange(problem.n_actions), (problem.n_robots, problem.n_actions))
    return assemble(seqs, energy, problem.n_sensors, col_action)


def assemble(seqs: np.ndarray, energy: np.ndarray, n_sensors: int, col_action: np.ndarray) -> SetPartitionData:
    """The model's matrices from the columns' sensor sequences (``(C, m_max)``, ``-1`` padded) and
    their energies per robot (``(N, C)``)."""
    N, C = energy.shape
    rows, cols = np.nonzero(seqs >= 0)
    B = sp.csr_matrix((np.ones(len(rows)), (rows, seqs[rows, cols])), shape=(C, n_sensors))
    a_robot = sp.kron(sp.eye(N, format="csr"), sp.csr_matrix(np.ones((1, C))), format="csr")
    a_sensor = sp.kron(sp.csr_matrix(np.ones((1, N))), B.T.tocsr(), format="csr")
    a_eq = sp.vstack([a_robot, a_sensor], format="csr")
    return SetPartitionData(energy.reshape(-1).astype(float), a_eq, N, C, np.asarray(col_action))


def model_nonzeros(s: Sizes, *, prune: bool) -> int:
    """Nonzeros of the model's constraint matrix: one per column in its robot's row and one per
    sensor it visits (known from the sizes, before anything is built)."""
    per_robot = s.n_sets if prune else s.n_actions
    sensors = s.set_sensors if prune else s.action_sensors
    return int(s.n_robots * (per_robot + sensors))


def highs_info(prob) -> dict:
    """HiGHS' own statistics from a solved cvxpy problem (empty if unavailable)."""
    stats = getattr(prob, "solver_stats", None)
    extra = getattr(stats, "extra_stats", None) if stats is not None else None
    out: dict = {}
    if stats is not None and stats.solve_time is not None:
        out["highs_s"] = float(stats.solve_time)
    if extra is None:
        return out
    for key in ("primal_solution_status", "mip_gap", "mip_node_count", "mip_dual_bound",
                "objective_function_value", "simplex_iteration_count"):
        value = getattr(extra, key, None)
        if value is not None:
            out[key] = value.item() if hasattr(value, "item") else value
    return out


def warmup_cvxpy_highs() -> None:
    """Import cvxpy, silence the banner, solve one tiny MILP and measure this process's model
    rates (:func:`model_rates`), outside any timing."""
    import cvxpy as cp

    silence_highs_banner()
    x = cp.Variable(2, boolean=True)
    cp.Problem(cp.Minimize(x[0] + 2 * x[1]), [cp.sum(x) == 1]).solve(solver=cp.HIGHS, output_flag=False)
    model_rates()


#: cvxpy's canonicalisation backend: SciPy's is 1.7-2.5x faster than the default C++ one on these
#: models (1,066,580 columns, 6.3 million nonzeros: 2.0 s against 3.5 s) and peaks lower.
CANON_BACKEND = "SCIPY"


@dataclass(frozen=True)
class ModelRates:
    """Seconds per constraint nonzero this process spends before HiGHS' own clock can stop it:
    building and compiling a model (``build_compile``), and handing it to HiGHS, which reads and
    presolves it (``handoff``). Measured once per process on a set-partitioning model of
    :data:`CALIBRATION_SHAPE`."""

    build_compile: float
    handoff: float
    nonzeros: int

    def before_highs_s(self, nonzeros: int) -> float:
        """What a model of ``nonzeros`` would take before HiGHS can stop, with :data:`RATE_SAFETY`."""
        return RATE_SAFETY * (self.build_compile + self.handoff) * nonzeros

    def handoff_s(self, nonzeros: int) -> float:
        return RATE_SAFETY * self.handoff * nonzeros


#: The calibration model: robots, columns per robot, sensors, sensors per column (120,000 columns,
#: 600,000 nonzeros; 0.2 s on the 2-core development machine).
CALIBRATION_SHAPE = (4, 30_000, 24, 4)
#: The rates grow with the model (cache misses): on the full models of 3 x 11 to 4 x 14 (m_max 5,
#: 1.1-6.3 million nonzeros) the time before HiGHS could stop was 0.42-0.67 microseconds per
#: nonzero, against 0.44 measured on the calibration model at warm-up; the estimate takes 1.5 x.
RATE_SAFETY = 1.5

_RATES: ModelRates | None = None


def model_rates() -> ModelRates:
    """This process's :class:`ModelRates`, measured on first call (the solvers' warm-up calls it)."""
    global _RATES
    if _RATES is None:
        import cvxpy as cp

        silence_highs_banner()
        N, C, M, k = CALIBRATION_SHAPE
        rng = np.random.default_rng(0)
        seqs = np.argsort(rng.random((C, M)), axis=1)[:, :k]
        t0 = time.perf_counter()
        data = assemble(seqs, rng.random((N, C)), M, np.zeros((N, C), dtype=np.int64))
        x = cp.Variable(len(data.cost), boolean=True)
        prob = cp.Problem(cp.Minimize(data.cost @ x), [data.a_eq @ x == 1])
        compiled, chain, inverse = prob.get_problem_data(cp.HIGHS, canon_backend=CANON_BACKEND)
        t1 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            chain.solve_via_data(prob, compiled, warm_start=False, verbose=False,
                                 solver_opts={"output_flag": False, "time_limit": 1e-3})
        t2 = time.perf_counter()
        nnz = int(data.a_eq.nnz)
        _RATES = ModelRates((t1 - t0) / nnz, (t2 - t1) / nnz, nnz)
    return _RATES


def too_slow_to_start(nonzeros: int, time_limit_s: float | None) -> dict | None:
    """Why a model of ``nonzeros`` is not built under ``time_limit_s`` (``None``: it is).

    cvxpy's compilation and HiGHS' reading and presolve cannot be interrupted: a model whose
    estimated cost before HiGHS can stop (:class:`ModelRates`) exceeds the whole limit would
    overrun it whatever follows, so it is not started. The returned ``info`` says so, with the
    estimate and the rates it came from."""
    limit = time_limit_s or DEFAULT_TIME_LIMIT_S
    rates = model_rates()
    need = rates.before_highs_s(nonzeros)
    if need <= limit:
        return None
    return {"reason": (f"the model has {nonzeros:,} nonzeros: building, compiling and handing it to HiGHS "
                       f"would take about {need:.2f} s on this machine (rates measured at warm-up, x 1.5), "
                       f"more than the time limit of {limit:g} s, and cannot be interrupted; not started"),
            "estimated_start_s": need, "model_nonzeros": nonzeros,
            "rate_build_compile_us": rates.build_compile * 1e6, "rate_handoff_us": rates.handoff * 1e6}


#: Used when the budget gives no time limit.
DEFAULT_TIME_LIMIT_S = 3600.0


@dataclass
class SolvedModel:
    """A solved cvxpy model of the set-partitioning problem, with its timings."""

    data: SetPartitionData
    x: object          # the cvxpy variable
    prob: object       # the cvxpy problem
    info: dict
    build_s: float     # model construction + cvxpy canonicalisation
    solve_s: float     # the rest of ``Problem.solve`` (HiGHS and unpacking)


#: What HiGHS spends beyond its own time limit on a model (cvxpy's handoff in ``solve_via_data``,
#: then reading the model and presolve, which its clock does not interrupt), as a share of the
#: compile time: measured on the full model of a 3 x 11, m_max 5 instance, 0.24-0.30 s past the
#: limit after compiles of 0.42-0.72 s; ignoring it let a 1 s limit run 1.33-1.75 s.
HANDOFF_SHARE = 0.5


#: Why HiGHS was not started when building or compiling the model used the time limit.
OUT_OF_TIME = "the time limit ran out while the model was built"


def _not_started(prob, info: dict, reason: str) -> dict:
    """Mark ``prob`` as stopped by its time limit before HiGHS ran (cvxpy's ``user_limit``, no
    solution) and say why in ``info``, which is returned."""
    import cvxpy as cp

    prob._status = cp.USER_LIMIT
    info.update({"cvxpy_status": cp.USER_LIMIT, "reason": reason})
    return info


def run_highs(prob, *, time_limit_s: float | None, elapsed_s: float, **highs_options) -> tuple[float, float, dict]:
    """Solve a built cvxpy problem with HiGHS inside what is left of the time budget.

    cvxpy's canonicalisation runs first (``get_problem_data``), so HiGHS is handed the time
    that is left after model building *and* compilation; if nothing is left (after building,
    the model is not even compiled; after compiling, HiGHS is not started) the status is
    cvxpy's ``user_limit`` with no solution.

    Returns ``(run_s, compile_s, info)``: the wall time of compilation plus solve, the
    compilation's share, and HiGHS' statistics plus the cvxpy status.
    """
    import cvxpy as cp

    silence_highs_banner()
    limit = time_limit_s or DEFAULT_TIME_LIMIT_S
    info: dict = {"compile_s": 0.0}
    if limit - elapsed_s <= 0:  # building the model used the whole budget: do not compile it
        return 0.0, 0.0, _not_started(prob, info, OUT_OF_TIME)
    t1 = time.perf_counter()
    data, chain, inverse_data = prob.get_problem_data(cp.HIGHS, canon_backend=CANON_BACKEND)
    compile_s = time.perf_counter() - t1
    # handing the compiled model to HiGHS (cvxpy builds and passes its HighsLp), reading and
    # presolving it run past HiGHS' own clock: charge them to the budget, estimated from the
    # compile time (HANDOFF_SHARE) or the measured handoff rate, whichever is larger; when nothing
    # is left, HiGHS is not started
    nnz = sum(int(getattr(c, "nnz", 0)) for c in (data.get("A"), data.get("G")) if c is not None)
    handoff = max(HANDOFF_SHARE * compile_s, model_rates().handoff_s(nnz))
    left = limit - elapsed_s - compile_s - handoff
    info["compile_s"] = compile_s
    if left <= 0:
        return time.perf_counter() - t1, compile_s, _not_started(prob, info, OUT_OF_TIME)
    info["highs_time_limit_s"] = left
    opts = {"output_flag": False, "time_limit": left, **highs_options}
    with warnings.catch_warnings():
        # cvxpy warns "may be inaccurate" on user_limit; callers decide from HiGHS' own status
        warnings.simplefilter("ignore", UserWarning)
        solution = chain.solve_via_data(prob, data, warm_start=False, verbose=False, solver_opts=opts)
        prob.unpack_results(solution, chain, inverse_data)
    run_s = time.perf_counter() - t1
    info.update(highs_info(prob))
    info["cvxpy_status"] = prob.status
    return run_s, compile_s, info




def exact_solution(solver, problem: Problem, prob, info: dict, decode, build_s: float, solve_s: float):
    """The :class:`Solution` of an exact MILP, guarded by HiGHS' own solution status.

    ``decode()`` turns the solved variables into a joint action (or ``None``). A plan is
    reported only when HiGHS holds a feasible solution and the decoded joint action
    visits every sensor exactly once; otherwise the status is ``no_solution`` (or
    ``infeasible``), never a constraint-violating vector passed off as a plan.
    """
    import cvxpy as cp

    from mes_bench.solving.contract import make_solution

    actions = None
    if prob.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE, cp.USER_LIMIT) and \
            info.get("primal_solution_status") == highs_feasible():
        actions = decode()
    if actions is not None and not problem.is_acceptable(actions):
        actions = None
    if actions is not None:
        status = "optimal" if prob.status == cp.OPTIMAL else "time_limit"
    elif prob.status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
        status = "infeasible"
    else:
        status = "no_solution"
        # keep why HiGHS was never started (run_highs) over the generic reason
        info.setdefault("reason", f"HiGHS stopped ({prob.status}) without a feasible plan")
    bound = info.get("mip_dual_bound")
    lower = float(bound) if bound is not None and np.isfinite(bound) else None
    if status == "optimal" and lower is None:
        lower = problem.team_energy(actions)
    return make_solution(solver, problem, status, actions, lower_bound_j=lower, build_s=build_s,
                         solve_s=solve_s, info=info)


def solve_model(problem: Problem, *, prune: bool, integer: bool, time_limit_s: float | None,
                **highs_options) -> SolvedModel:
    """Build the model (binary or LP relaxation), solve it with HiGHS, collect statistics.

    A model too large to start within the time limit (:func:`too_slow_to_start`) is not built:
    the result has no solution and ``info`` says why."""
    import cvxpy as cp

    nnz = model_nonzeros(Sizes.of(problem), prune=prune)
    t0 = time.perf_counter()
    slow = too_slow_to_start(nnz, time_limit_s)
    if slow is not None:
        data = SetPartitionData(np.zeros(0), sp.csr_matrix((0, 0)), problem.n_robots, 0, np.zeros((problem.n_robots, 0)))
        x = cp.Variable(1)
        prob = cp.Problem(cp.Minimize(x))
        info = _not_started(prob, {"compile_s": 0.0, **slow}, slow["reason"])
        return SolvedModel(data, x, prob, info, time.perf_counter() - t0, 0.0)
    data = build_data(problem, prune=prune)
    x = cp.Variable(len(data.cost), boolean=True) if integer else cp.Variable(len(data.cost), nonneg=True)
    constraints = [data.a_eq @ x == 1]
    # battery budgets (v2): a column whose tour is over its robot's budget is fixed at 0 (the pruned model
    # stays exact: a set is within a budget exactly when its cheapest ordering is)
    over = (np.flatnonzero(data.cost > np.repeat(problem.batteries_j, data.n_cols)) if problem.has_budgets
            else np.zeros(0, dtype=np.int64))
    if len(over):
        constraints.append(x[over] == 0)
    prob = cp.Problem(cp.Minimize(data.cost @ x), constraints)
    build_s = time.perf_counter() - t0
    run_s, compile_s, info = run_highs(prob, time_limit_s=time_limit_s, elapsed_s=build_s, **highs_options)
    info.update({"columns": int(len(data.cost)), "columns_per_robot": int(data.n_cols), "model_build_s": build_s,
                 "model_nonzeros": nnz, "columns_over_budget": int(len(over))})
    return SolvedModel(data, x, prob, info, build_s + compile_s, max(run_s - compile_s, 0.0))
