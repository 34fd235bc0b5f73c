"""Maps that scale: the legend rule, labels by size, sizes that follow the instance, colours of
close tours, and batched drawing that plans the same segments as one-by-one planning."""

from __future__ import annotations

import numpy as np
import pytest

from mes_bench.generate import generate_instance
from mes_bench.paths import make_planner
from mes_bench.plotting import maps
from mes_bench.plotting.maps import (LABEL_SENSORS_UP_TO, LEGEND_ROBOTS_UP_TO, TOUR_PALETTE, colour_similarity,
                                     map_style, tour_colours, tour_figure, tour_map)
from mes_bench.tours import (all_tour_plans, plan_tours, tour_plans, tour_segments, tours_from_json,
                             tours_to_json)


def one_sensor_each(inst) -> dict:
    """Robot i visits sensor i (the rest of the sensors are left out: the map draws any routes)."""
    return {r.id: [s.id] for r, s in zip(inst.robots, inst.sensors)}


def texts(fig) -> list[str]:
    return [t.get_text() for ax in fig.axes for t in ax.texts]


@pytest.mark.parametrize("n_robots", [LEGEND_ROBOTS_UP_TO, LEGEND_ROBOTS_UP_TO + 1])
def test_the_per_robot_legend_stops_above_a_dozen_robots(n_robots):
    inst = generate_instance(n_robots, n_robots, 1, seed=3)
    planner = make_planner("turn-line", inst)
    routes = one_sensor_each(inst)
    fig = tour_map(inst, plan_tours(inst, routes, planner), "t")
    ax = fig.axes[0]
    # the energies, independently: each robot's two segments through the planner's batch API
    poses, sxy = inst.robot_poses(), inst.sensor_xy()
    expected = {}
    for i, r in enumerate(inst.robots):
        segs = tour_segments(poses[i], sxy, [i])
        e, _, _ = planner.batch(np.array([s for s, _ in segs]), np.array([g for _, g in segs]))
        expected[r.id] = float(e.sum())
    legend = ax.get_legend()
    if n_robots <= LEGEND_ROBOTS_UP_TO:
        assert legend is not None
        labels = [t.get_text() for t in legend.get_texts()]
        assert labels == [f"{rid}: {expected[rid]:.1f} J" for rid in inst.robot_ids]
        assert not any("team energy" in t for t in texts(fig))
    else:
        assert legend is None
        table = [t for t in texts(fig) if "team energy" in t]
        assert len(table) == 1
        assert f"{sum(expected.values()):,.1f} J" in table[0]
        assert f"{n_robots} of {n_robots} robots drive a tour" in table[0]
        dearest = max(expected, key=expected.get)
        assert f"({dearest})" in table[0].splitlines()[-1]


def test_the_legend_and_the_table_sit_outside_the_map():
    for n in (3, LEGEND_ROBOTS_UP_TO + 3):
        inst = generate_instance(n, n, 1, seed=5)
        fig = tour_map(inst, plan_tours(inst, one_sensor_each(inst), make_planner("turn-line", inst)))
        fig.canvas.draw()
        ax = fig.axes[0]
        box = ax.get_window_extent()
        side = ax.get_legend() if ax.get_legend() is not None else next(t for t in ax.texts if "team" in t.get_text())
        assert side.get_window_extent().x0 >= box.x1 - 1e-6


@pytest.mark.parametrize("n_sensors, shown", [(LABEL_SENSORS_UP_TO, True), (LABEL_SENSORS_UP_TO + 1, False)])
def test_sensor_labels_are_off_by_default_above_a_few_dozen(n_sensors, shown):
    inst = generate_instance(4, n_sensors, 11, seed=2)
    fig = tour_map(inst, None)
    labelled = set(texts(fig)) & set(inst.sensor_ids)
    assert labelled == (set(inst.sensor_ids) if shown else set())
    forced = tour_map(inst, None, labels=True)
    assert set(texts(forced)) >= set(inst.sensor_ids)


def test_sizes_follow_the_instance():
    small = generate_instance(3, 4, 2, seed=1)
    big = generate_instance(50, 200, 5, seed=1)
    s, b = (map_style(i.sensor_xy(), i.robot_poses()[:, :2]) for i in (small, big))
    assert (b.width_in, b.height_in) > (s.width_in, s.height_in)
    assert max(b.width_in, b.height_in) <= 16.0 and min(s.width_in, s.height_in) >= 4.5
    # the figure grows as the square root of the points, so markers keep their size while it
    # can; once it stops growing (16 in) denser points get smaller markers and fonts
    grid = lambda k: np.array([(x, y) for x in range(k) for y in range(k)], dtype=float)  # noqa: E731
    roomy, dense = map_style(grid(15), grid(2)), map_style(grid(120), grid(2))
    assert max(dense.width_in, dense.height_in) == 16.0
    assert dense.sensor_size < roomy.sensor_size and dense.font_size < roomy.font_size
    assert s.legend and not b.legend and s.sensor_labels and not b.sensor_labels
    # a long thin area gives a wide figure (aspect at most 2:1)
    xy = np.column_stack([np.linspace(0, 100, 30), np.linspace(0, 10, 30)])
    wide = map_style(xy, xy[:2])
    assert wide.width_in == pytest.approx(2 * wide.height_in)


def test_tours_that_come_close_get_colours_that_differ():
    # 30 parallel horizontal tours 1 m apart: neighbours are closer than 1.5 m, others are not
    lines = [np.array([[0.0, float(k)], [20.0, float(k)]]) for k in range(30)]
    colours = tour_colours(lines, near_m=1.5)
    sim = colour_similarity(TOUR_PALETTE)
    index = {c: k for k, c in enumerate(TOUR_PALETTE)}
    for k in range(29):
        assert colours[k] != colours[k + 1]
        assert sim[index[colours[k]], index[colours[k + 1]]] < 0.5
    assert tour_colours(lines, near_m=1.5) == colours  # deterministic
    # up to the palette's length: robot i gets colour i
    few = tour_colours(lines[:len(TOUR_PALETTE)], near_m=1.5)
    assert few == list(TOUR_PALETTE)


def test_batched_drawing_plans_the_same_segments_as_one_by_one():
    inst = generate_instance(2, 4, 2, seed=4)
    planner = make_planner("continuous", inst)
    seqs = {0: [0, 3], 1: [2, 1]}
    batched = all_tour_plans(inst, seqs, planner)
    for i, seq in seqs.items():
        single = tour_plans(inst, i, seq, planner)
        assert len(batched[i]) == len(single) == len(seq) + 1
        for a, b in zip(batched[i], single):
            assert a.energy_j == pytest.approx(b.energy_j, rel=1e-9)
            assert a.length_m == pytest.approx(b.length_m, rel=1e-12)
            np.testing.assert_allclose(a.points(), b.points(), atol=1e-9)


def test_a_planner_without_a_batch_is_planned_segment_by_segment(monkeypatch):
    inst = generate_instance(2, 3, 2, seed=4)
    planner = make_planner("turn-line", inst)
    assert not hasattr(planner, "plan_many")
    out = all_tour_plans(inst, {0: [0, 2], 1: [1]}, planner)
    assert [len(out[0]), len(out[1])] == [3, 2]


def test_stored_tours_draw_the_same_map_as_planned_ones():
    inst = generate_instance(4, 6, 2, seed=7)
    routes = {inst.robot_ids[0]: [inst.sensor_ids[0], inst.sensor_ids[3]], inst.robot_ids[2]: [inst.sensor_ids[1]]}
    planned = plan_tours(inst, routes, make_planner("continuous", inst))
    assert set(planned) == set(routes)
    stored = tours_from_json(tours_to_json(planned))
    for rid, plans in planned.items():
        assert [p.energy_j for p in stored[rid]] == pytest.approx([p.energy_j for p in plans], rel=1e-12)
        for a, b in zip(stored[rid], plans):
            np.testing.assert_allclose(a.points(), b.points(), atol=1e-4)
    a, b = tour_map(inst, planned, "t"), tour_map(inst, stored, "t")
    assert [t.get_text() for t in a.axes[0].get_legend().get_texts()] == \
        [t.get_text() for t in b.axes[0].get_legend().get_texts()]


def test_tour_figure_writes_a_png(tmp_path):
    inst = generate_instance(3, 4, 2, seed=1)
    path = tour_figure(inst, plan_tours(inst, one_sensor_each(inst), make_planner("turn-line", inst)),
                       tmp_path / "m" / "x.png", "t")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert maps.LABEL_ROBOTS_UP_TO >= LEGEND_ROBOTS_UP_TO


def test_the_palettes_added_colours_differ_from_every_other_as_documented():
    from matplotlib.colors import to_rgb

    def lab(c):  # sRGB (D65) -> CIE L*a*b*, written out here independently of maps._lab
        rgb = np.array(to_rgb(c))
        lin = np.where(rgb <= 0.04045, rgb / 12.92, ((rgb + 0.055) / 1.055) ** 2.4)
        xyz = np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]]) @ lin
        t = xyz / np.array([0.95047, 1.0, 1.08883])
        f = np.where(t > (6 / 29) ** 3, np.cbrt(t), t / (3 * (6 / 29) ** 2) + 4 / 29)
        return np.array([116 * f[1] - 16, 500 * (f[0] - f[1]), 200 * (f[1] - f[2])])

    L = np.array([lab(c) for c in TOUR_PALETTE])
    n_base = len(TOUR_PALETTE) - 7
    for i in range(n_base, len(TOUR_PALETTE)):
        d = np.linalg.norm(L - L[i], axis=1)
        assert np.delete(d, i).min() >= 28.0, TOUR_PALETTE[i]
    sim = colour_similarity(TOUR_PALETTE)
    off = [sim[i, j] for i in range(n_base, len(TOUR_PALETTE)) for j in range(len(TOUR_PALETTE)) if i != j]
    assert max(off) < 0.31
