"""Instance maps with tours, and one tour with its speed and power profiles.

Maps scale with the instance (:func:`map_style`): the figure grows with the number of points
spread over the area, markers, fonts and arrows shrink to the spacing of the points, sensor
labels are dropped above :data:`LABEL_SENSORS_UP_TO` sensors and robot labels above
:data:`LABEL_ROBOTS_UP_TO` robots, and above :data:`LEGEND_ROBOTS_UP_TO` robots the per-robot
legend gives way to a small table of the tours' energies (team total, fewest and most
expensive tours). Tours are coloured by robot from a palette of distinct colours, assigned
so that tours which pass close to each other get different colours (:func:`tour_colours`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mes_bench.plotting.figure import ROBOT_COLOURS, new_figure, plain_text, save_figure

#: Most robots that get a per-robot legend (robot: tour energy); above it, a small table.
LEGEND_ROBOTS_UP_TO = 12
#: Most sensors whose ids are written next to them (by default).
LABEL_SENSORS_UP_TO = 40
#: Most robots whose ids are written at their start poses (by default).
LABEL_ROBOTS_UP_TO = 60

#: Tour colours: the ten robot colours (tab10) first, then seven more chosen to differ from
#: every other by a CIE76 difference of at least 28 (similarity below 0.31, :func:`colour_similarity`).
TOUR_PALETTE = (*ROBOT_COLOURS, "black", "#637939", "#1b9e77", "#a6761d", "#e7298a", "#ffb703", "#8338ec")


@dataclass(frozen=True)
class MapStyle:
    """Sizes of one map, from :func:`map_style`.

    Attributes
    ----------
    width_in, height_in
        Figure size (inches).
    sensor_size
        Sensor marker area (points squared, matplotlib's ``s``).
    font_size
        Labels and legend (points).
    line_width
        Tours (points).
    arrow_m
        Length of a robot's arrow (metres, data units).
    sensor_labels, robot_labels
        Whether ids are written.
    legend
        Per-robot legend (else a small table of the tours' energies).
    """

    width_in: float
    height_in: float
    sensor_size: float
    font_size: float
    line_width: float
    arrow_m: float
    sensor_labels: bool
    robot_labels: bool
    legend: bool


def _spacing(points: np.ndarray) -> float:
    """Median distance from a point to its nearest neighbour (0 for fewer than 2 distinct points)."""
    from scipy.spatial import cKDTree

    pts = np.unique(np.asarray(points, dtype=float), axis=0)
    if len(pts) < 2:
        return 0.0
    d, _ = cKDTree(pts).query(pts, k=2)
    return float(np.median(d[:, 1]))


def map_style(sensor_xy: np.ndarray, robot_xy: np.ndarray, *, labels: bool | None = None,
              legend: bool | None = None) -> MapStyle:
    """The sizes of a map of these sensors and robots.

    The figure's longer side grows with the square root of the number of points (6 in up to
    about 40 points, at most 16 in) and follows the aspect of the area (at most 2:1; the
    shorter side at least 4.5 in); marker,
    font and arrow sizes follow the median nearest-neighbour spacing of the points on paper.

    Parameters
    ----------
    sensor_xy, robot_xy
        ``(M, 2)`` and ``(N, 2)`` positions (m).
    labels
        Write sensor and robot ids; ``None`` (default): sensors up to
        :data:`LABEL_SENSORS_UP_TO`, robots up to :data:`LABEL_ROBOTS_UP_TO`.
    legend
        Per-robot legend; ``None`` (default): up to :data:`LEGEND_ROBOTS_UP_TO` robots.
    """
    sensor_xy = np.asarray(sensor_xy, dtype=float).reshape(-1, 2)
    robot_xy = np.asarray(robot_xy, dtype=float).reshape(-1, 2)
    pts = np.vstack([sensor_xy, robot_xy])
    n_s, n_r = len(sensor_xy), len(robot_xy)
    extent = np.ptp(pts, axis=0) if len(pts) else np.zeros(2)
    span = float(extent.max()) or 1.0
    w_m, h_m = (max(float(e), 0.05 * span) for e in extent)
    aspect = min(max(w_m / h_m, 0.5), 2.0)
    side = min(max(6.0, 0.95 * math.sqrt(len(pts))), 16.0)
    width, height = (side, side / aspect) if aspect >= 1 else (side * aspect, side)
    grow = max(1.0, 4.5 / min(width, height))  # at least 4.5 in each way, aspect kept
    width, height = width * grow, height * grow
    # points (1/72 in) per metre on paper: the axes take about 80% of the figure
    pt_per_m = 0.8 * 72.0 * min(width / w_m, height / h_m)
    gap_pt = (_spacing(pts) or span / 4) * pt_per_m
    marker_pt = min(max(0.45 * gap_pt, 2.5), 6.8)
    font = min(max(0.45 * gap_pt, 5.0), 8.0)
    arrow_m = min(0.06 * span, max(0.7 * _spacing(pts), 0.012 * span))
    line = 1.6 if n_r <= LEGEND_ROBOTS_UP_TO else 1.1
    return MapStyle(
        width_in=round(width, 2), height_in=round(height, 2), sensor_size=marker_pt ** 2, font_size=font,
        line_width=line, arrow_m=arrow_m,
        sensor_labels=(n_s <= LABEL_SENSORS_UP_TO) if labels is None else bool(labels),
        robot_labels=(n_r <= LABEL_ROBOTS_UP_TO) if labels is None else bool(labels),
        legend=(n_r <= LEGEND_ROBOTS_UP_TO) if legend is None else bool(legend))


def _resample(poly: np.ndarray, step: float) -> np.ndarray:
    """Points along a polyline, at most ``step`` apart (its vertices included)."""
    poly = np.asarray(poly, dtype=float)
    if len(poly) < 2 or step <= 0:
        return poly
    out = [poly[:1]]
    for a, b in zip(poly[:-1], poly[1:]):
        n = max(1, int(math.ceil(np.hypot(*(b - a)) / step)))
        t = np.linspace(0.0, 1.0, n + 1)[1:, None]
        out.append(a + t * (b - a))
    return np.vstack(out)


def _lab(colour) -> np.ndarray:
    """CIE L*a*b* (D65) of a matplotlib colour."""
    from matplotlib.colors import to_rgb

    rgb = np.asarray(to_rgb(colour), dtype=float)
    lin = np.where(rgb <= 0.04045, rgb / 12.92, ((rgb + 0.055) / 1.055) ** 2.4)
    xyz = np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]]) @ lin
    xyz = xyz / np.array([0.95047, 1.0, 1.08883])
    f = np.where(xyz > (6 / 29) ** 3, np.cbrt(xyz), xyz / (3 * (6 / 29) ** 2) + 4 / 29)
    return np.array([116 * f[1] - 16, 500 * (f[0] - f[1]), 200 * (f[1] - f[2])])


def colour_similarity(palette, scale: float = 40.0) -> np.ndarray:
    """``(K, K)`` similarity of the palette's colours: 1 for the same colour, falling linearly to 0
    at a CIE76 colour difference of ``scale`` (so two browns count as a near clash, blue and
    orange as none)."""
    lab = np.array([_lab(c) for c in palette])
    d = np.linalg.norm(lab[:, None, :] - lab[None, :, :], axis=2)
    return np.clip(1.0 - d / scale, 0.0, 1.0)


def tour_colours(polylines: list[np.ndarray], near_m: float, palette=TOUR_PALETTE) -> list:
    """One colour per tour, different for tours that come within ``near_m`` of each other.

    Up to the palette's length, robot ``i`` gets colour ``i`` (all distinct). Beyond it, greedy
    colouring: tours with the most close neighbours first, each taking the colour that clashes
    least with its already coloured neighbours (close points of each neighbour times the
    similarity of the two colours, :func:`colour_similarity`; ties: the least used colour, then
    palette order).
    Deterministic.

    Parameters
    ----------
    polylines
        Each robot's drawn tour, ``(k, 2)`` points (an empty array for a robot without a tour).
    near_m
        Distance (m) under which two tours count as close.
    palette
        Colours to choose from.
    """
    from scipy.spatial import cKDTree

    n = len(polylines)
    if n == 0:
        return []
    pts, owner = [], []
    for i, p in enumerate(polylines):
        p = _resample(np.asarray(p, dtype=float).reshape(-1, 2), near_m / 2)
        pts.append(p)
        owner.append(np.full(len(p), i))
    allp = np.vstack(pts) if any(len(p) for p in pts) else np.zeros((0, 2))
    own = np.concatenate(owner) if owner else np.zeros(0, dtype=int)
    weight = np.zeros((n, n))
    if len(allp) > 1 and near_m > 0:
        pairs = cKDTree(allp).query_pairs(near_m, output_type="ndarray")
        a, b = own[pairs[:, 0]], own[pairs[:, 1]]
        keep = a != b
        np.add.at(weight, (a[keep], b[keep]), 1.0)
        weight = weight + weight.T
    if n <= len(palette):
        return [palette[i] for i in range(n)]
    order = sorted(range(n), key=lambda i: (-np.count_nonzero(weight[i]), i))
    similar = colour_similarity(palette)
    colour = [-1] * n
    used = np.zeros(len(palette))
    for i in order:
        clash = np.zeros(len(palette))
        for j in np.flatnonzero(weight[i]):
            if colour[j] >= 0:
                clash += weight[i, j] * similar[:, colour[j]]
        c = min(range(len(palette)), key=lambda k: (round(float(clash[k]), 9), used[k], k))
        colour[i] = c
        used[c] += 1
    return [palette[c] for c in colour]


def draw_map(ax, instance, tours: dict[str, list] | None = None,
             labels: bool | None = None, style: MapStyle | None = None) -> dict[str, float]:
    """Draw sensors (squares), robots (arrows at their start poses) and each robot's tour.

    Parameters
    ----------
    ax
        Matplotlib axes.
    instance
        The instance.
    tours
        Robot id -> its tour's planned segments, each with ``points()`` (a ``(k, 2)`` polyline)
        and ``energy_j`` (:func:`mes_bench.tours.plan_tours`, or a run's stored drawing); robots
        left out have no tour, ``None`` draws none.
    labels
        Write ids; ``None``: by the instance's size (:func:`map_style`).
    style
        Sizes; default :func:`map_style` of the instance.

    Returns
    -------
    dict
        Each drawn robot's tour energy (J): the sum of its segments'.
    """
    return _draw(ax, instance, tours, labels, style)[0]


def _draw(ax, instance, tours, labels, style) -> tuple[dict[str, float], dict[str, object]]:
    """:func:`draw_map`; returns the energies and each robot's colour."""
    sxy = instance.sensor_xy()
    poses = instance.robot_poses()
    style = style or map_style(sxy, poses[:, :2], labels=labels)
    fs = style.font_size
    edge = 1.2 if style.sensor_size >= 30 else 0.7
    ax.scatter(sxy[:, 0], sxy[:, 1], marker="s", s=style.sensor_size, facecolor="white", edgecolor="black",
               linewidth=edge, zorder=4, label="sensors")
    if style.sensor_labels:
        for s in instance.sensors:
            ax.annotate(s.id, (s.x, s.y), textcoords="offset points", xytext=(0.6 * fs, 0.6 * fs), fontsize=fs)
    energies: dict[str, float] = {}
    drawn: list[np.ndarray] = []
    plans_of = {i: (tours or {}).get(robot.id) for i, robot in enumerate(instance.robots)}
    plans_of = {i: p for i, p in plans_of.items() if p}
    for i in range(instance.n_robots):
        drawn.append(np.vstack([p.points() for p in plans_of[i]]) if i in plans_of else poses[i:i + 1, :2])
    colours = tour_colours(drawn, near_m=2.0 * style.arrow_m)
    arrow = style.arrow_m
    for i, robot in enumerate(instance.robots):
        colour = colours[i]
        if i in plans_of:
            for plan in plans_of[i]:
                pts = plan.points()
                ax.plot(pts[:, 0], pts[:, 1], color=colour, linewidth=style.line_width, zorder=2)
            energies[robot.id] = sum(p.energy_j for p in plans_of[i])
        ax.arrow(robot.x, robot.y, arrow * math.cos(robot.theta), arrow * math.sin(robot.theta),
                 width=0.16 * arrow, head_width=0.5 * arrow, head_length=0.45 * arrow,
                 length_includes_head=True, color=colour, zorder=5)
        if style.robot_labels:  # behind the arrow's tail, where neither arrow nor first segment is
            ax.annotate(robot.id, (robot.x, robot.y), textcoords="offset points",
                        xytext=(-1.4 * fs * math.cos(robot.theta), -1.4 * fs * math.sin(robot.theta)),
                        ha="center", va="center", fontsize=fs, color=colour, fontweight="bold", zorder=6)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, linewidth=0.3, alpha=0.5)
    return energies, dict(zip(instance.robot_ids, colours))


def energy_table(energies: dict[str, float], n_robots: int) -> str:
    """The small table that replaces the legend of a large team: team total and extreme tours."""
    if not energies:
        return f"{n_robots} robots, no tour drawn"
    items = sorted(energies.items(), key=lambda kv: (kv[1], kv[0]))
    (lo_id, lo), (hi_id, hi) = items[0], items[-1]
    med = float(np.median([e for _, e in items]))
    return "\n".join([
        f"{len(items)} of {n_robots} robots drive a tour",
        f"team energy   {sum(energies.values()):,.1f} J",
        f"cheapest tour {lo:,.1f} J ({lo_id})",
        f"median tour   {med:,.1f} J",
        f"dearest tour  {hi:,.1f} J ({hi_id})",
    ])


@plain_text
def tour_map(instance, tours, title: str = "", *, labels: bool | None = None,
             legend: bool | None = None):
    """A map of ``instance`` with ``tours`` (robot id -> planned segments, :func:`draw_map`)
    drawn: the figure (not saved).

    Up to :data:`LEGEND_ROBOTS_UP_TO` robots (unless ``legend`` says otherwise) a legend gives
    each robot's colour and tour energy; above it, a small table gives the team's energy and the
    cheapest, median and dearest tours. Either sits right of the map, outside it (the figure is
    widened for it), so it never hides a tour.
    """
    sxy = instance.sensor_xy()
    style = map_style(sxy, instance.robot_poses()[:, :2], labels=labels, legend=legend)
    beside = any(bool(t) for t in (tours or {}).values())  # a legend or a table, right of the map
    fig = new_figure(style.width_in + (2.4 if beside else 0.0), style.height_in)
    ax = fig.add_subplot(111)
    energies, colours = _draw(ax, instance, tours, labels, style)
    if energies and style.legend:
        ax.legend(handles=[_line(colours[r.id], f"{r.id}: {energies[r.id]:.1f} J", style.line_width)
                           for r in instance.robots if r.id in energies], fontsize=8, loc="upper left",
                  bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, title="tour energy", title_fontsize=8)
    elif energies:
        ax.text(1.02, 1.0, energy_table(energies, instance.n_robots), transform=ax.transAxes, ha="left", va="top",
                fontsize=8.0, family="monospace",
                bbox={"boxstyle": "round", "facecolor": "white", "edgecolor": "grey"})
    ax.set_title(title, fontsize=10 if style.width_in < 9 else 12)
    return fig


def tour_figure(instance, tours, path: str | Path, title: str = "", *, labels: bool | None = None,
                legend: bool | None = None) -> Path:
    """Write a PNG map of ``instance`` with ``tours`` (robot id -> planned segments) drawn (:func:`tour_map`)."""
    return save_figure(tour_map(instance, tours, title, labels=labels, legend=legend), path)


def _line(colour, label, width: float = 1.6):
    from matplotlib.lines import Line2D

    return Line2D([0], [0], color=colour, linewidth=width, label=label)


@plain_text
def plan_figure(instance, robot_id: str, route: list[str], plans: list, path: str | Path) -> Path:
    """Map of one robot's tour and, under it, speed and power against time."""
    model = instance.energy_model()
    fig = new_figure(7.0, 9.0)
    gs = fig.add_gridspec(3, 1, height_ratios=[2.2, 1, 1])
    ax = fig.add_subplot(gs[0])
    _, colours = _draw(ax, instance, None, None, None)
    colour = colours[robot_id]
    for plan in plans:
        pts = plan.points()
        ax.plot(pts[:, 0], pts[:, 1], color=colour, linewidth=1.8)
    total = sum(p.energy_j for p in plans)
    ax.set_title(f"{instance.name}: {robot_id} via {' -> '.join(route) or '(no sensor)'}: {total:.1f} J", fontsize=10)
    axv, axp = fig.add_subplot(gs[1]), fig.add_subplot(gs[2])
    t0 = 0.0
    stops = ["home", *route, "home"]
    for k, plan in enumerate(plans):
        if plan.profile is None or not np.isfinite(plan.duration_s):
            continue
        t, v, a = plan.profile.sample(400)
        axv.plot(t0 + t, v, color=colour)
        axp.plot(t0 + t, model.power_w(v, a), color=colour)
        t0 += plan.duration_s
        for axis in (axv, axp):
            axis.axvline(t0, color="grey", linestyle=":", linewidth=0.8)
        axv.annotate(stops[k + 1], (t0, 0), textcoords="offset points", xytext=(2, 2), fontsize=7)
    axv.axhline(model.v_max, color="grey", linestyle="--", linewidth=0.8)
    axv.set_ylabel("speed (m/s)")
    axp.set_ylabel("power (W)")
    axp.set_xlabel("time (s)")
    for axis in (axv, axp):
        axis.grid(True, linewidth=0.3, alpha=0.5)
    return save_figure(fig, path)
