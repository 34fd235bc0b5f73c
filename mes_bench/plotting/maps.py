"""Instance maps with tours, and one tour with its speed and power profiles."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from mes_bench.plotting.figure import ROBOT_COLOURS, new_figure, save_figure
from mes_bench.tours import tour_segments

def draw_map(ax, instance, routes: dict[str, list[str]] | None = None, planner=None,
             labels: bool = True) -> dict[str, float]:
    """Draw sensors (squares), robots (arrows at their start poses) and each robot's tour.

    Returns each drawn robot's tour energy (J) as planned by ``planner``.
    """
    sxy = instance.sensor_xy()
    poses = instance.robot_poses()
    span = float(np.ptp(np.vstack([sxy, poses[:, :2]]), axis=0).max()) or 1.0
    ax.scatter(sxy[:, 0], sxy[:, 1], marker="s", s=46, facecolor="white", edgecolor="black",
               linewidth=1.2, zorder=4, label="sensors")
    if labels:
        for s in instance.sensors:
            ax.annotate(s.id, (s.x, s.y), textcoords="offset points", xytext=(5, 5), fontsize=8)
    index = {s.id: j for j, s in enumerate(instance.sensors)}
    energies: dict[str, float] = {}
    arrow = 0.06 * span
    for i, robot in enumerate(instance.robots):
        colour = ROBOT_COLOURS[i % len(ROBOT_COLOURS)]
        seq = [index[s] for s in (routes or {}).get(robot.id, [])]
        if planner is not None and seq:
            plans = tour_plans(instance, i, seq, planner)
            for plan in plans:
                pts = plan.points()
                ax.plot(pts[:, 0], pts[:, 1], color=colour, linewidth=1.6, zorder=2)
            energies[robot.id] = sum(p.energy_j for p in plans)
        ax.arrow(robot.x, robot.y, arrow * math.cos(robot.theta), arrow * math.sin(robot.theta),
                 width=0.012 * span, head_width=0.035 * span, head_length=0.03 * span,
                 length_includes_head=True, color=colour, zorder=5)
        if labels:
            ax.annotate(robot.id, (robot.x, robot.y), textcoords="offset points", xytext=(-12, -12),
                        fontsize=8, color=colour, fontweight="bold")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, linewidth=0.3, alpha=0.5)
    return energies


def tour_figure(instance, routes, planner, path: str | Path, title: str = "") -> Path:
    """Write a PNG map of ``instance`` with ``routes`` (robot id -> sensor ids) drawn."""
    fig = new_figure()
    ax = fig.add_subplot(111)
    energies = draw_map(ax, instance, routes, planner)
    if energies:
        ax.legend(handles=[
            _line(ROBOT_COLOURS[i % len(ROBOT_COLOURS)], f"{r.id}: {energies[r.id]:.1f} J")
            for i, r in enumerate(instance.robots) if r.id in energies], fontsize=8, loc="best")
    ax.set_title(title, fontsize=10)
    return save_figure(fig, path)


def _line(colour, label):
    from matplotlib.lines import Line2D

    return Line2D([0], [0], color=colour, linewidth=1.6, label=label)


def tour_plans(instance, robot_index: int, sequence: list[int], planner) -> list:
    """The planned segments (``PathPlan``) of one robot's tour."""
    return [planner.plan(s, g) for s, g in tour_segments(instance.robot_poses()[robot_index],
                                                            instance.sensor_xy(), sequence)]


def plan_figure(instance, robot_id: str, route: list[str], plans: list, path: str | Path) -> Path:
    """Map of one robot's tour and, under it, speed and power against time."""
    model = instance.energy_model()
    fig = new_figure(7.0, 9.0)
    gs = fig.add_gridspec(3, 1, height_ratios=[2.2, 1, 1])
    ax = fig.add_subplot(gs[0])
    draw_map(ax, instance, None, None)
    i = instance.robot_ids.index(robot_id)
    colour = ROBOT_COLOURS[i % len(ROBOT_COLOURS)]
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
