"""The seed paper's Fig. 1: communication groups, their hulls and the Voronoi boundaries."""

from __future__ import annotations

import math
from pathlib import Path

import shapely

from mes_bench.instance import Instance
from mes_bench.partition import Partition
from mes_bench.plotting.figure import ROBOT_COLOURS, new_figure, plain_text, save_figure


def group_colours(n: int) -> list:
    """``n`` matplotlib colours: the robot palette up to 10, ``tab20`` (cycled) beyond."""
    from matplotlib import colormaps

    if n <= len(ROBOT_COLOURS):
        return list(ROBOT_COLOURS[:n])
    tab20 = colormaps["tab20"].colors
    order = [*tab20[0::2], *tab20[1::2]]  # the ten strong shades first, then their light pairs
    return [order[k % len(order)] for k in range(n)]


@plain_text
def partition_figure(instance: Instance, partition: Partition, path: str | Path, title: str | None = None) -> Path:
    """Write a PNG like the seed paper's Fig. 1.

    Each group in its own colour: its communication links as lines, its robots as arrows
    at their start poses, its hull lightly shaded and labelled with the group's index.
    Sensors are black triangles; sensors moved by rebalancing get a ring in the colour of
    the group that took them and a dotted line to its hull. The generalized Voronoi
    boundaries are dashed grey.

    Parameters
    ----------
    instance
        The instance that was split.
    partition
        ``split(instance)``.
    path
        Output file; its folder is created.
    title
        Defaults to the instance name and the partition's size.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    from matplotlib.lines import Line2D
    from shapely.ops import nearest_points


    fig = new_figure(7.0, 7.0)
    ax = fig.add_subplot(111)
    colours = group_colours(len(partition.groups))
    xmin, ymin, xmax, ymax = partition.bbox
    span = max(xmax - xmin, ymax - ymin)
    poses = instance.robot_poses()
    for group, colour in zip(partition.groups, colours):
        hull = group.hull
        if hull.geom_type == "Polygon":
            ax.fill(*hull.exterior.xy, color=colour, alpha=0.15, linewidth=0, zorder=1)
        elif hull.geom_type == "LineString":
            ax.plot(*hull.xy, color=colour, alpha=0.15, linewidth=10, solid_capstyle="round", zorder=1)
        else:
            ax.scatter([hull.x], [hull.y], s=300, color=colour, alpha=0.15, linewidth=0, zorder=1)
        centre = hull.centroid
        ax.annotate(str(group.index), (centre.x, centre.y), textcoords="offset points", xytext=(4, 4),
                    fontsize=8, fontweight="bold", color=colour, zorder=6)
        members = set(group.robots)
        for i, j in partition.links:
            if i in members and j in members:
                ax.plot(poses[[i, j], 0], poses[[i, j], 1], color=colour, linewidth=1.0, alpha=0.8, zorder=2)
        arrow = 0.025 * span
        for i in group.robots:
            x, y, theta = poses[i]
            ax.arrow(x, y, arrow * math.cos(theta), arrow * math.sin(theta), width=0.004 * span,
                     head_width=0.014 * span, head_length=0.012 * span, length_includes_head=True,
                     color=colour, zorder=5)
    for boundary in partition.boundaries:
        ax.plot(boundary.xy[:, 0], boundary.xy[:, 1], color="grey", linestyle="--", linewidth=1.0, zorder=0)
    sxy = instance.sensor_xy()
    ax.scatter(sxy[:, 0], sxy[:, 1], marker="^", s=22, color="black", zorder=4)
    for move in partition.moves:
        colour = colours[move.to_group]
        x, y = sxy[move.sensor]
        ax.scatter([x], [y], s=120, facecolor="none", edgecolor=colour, linewidth=1.5, zorder=4)
        _, on_hull = nearest_points(shapely.Point(x, y), partition.groups[move.to_group].hull)
        ax.plot([x, on_hull.x], [y, on_hull.y], color=colour, linestyle=":", linewidth=1.0, zorder=3)
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    handles = [
        Line2D([0], [0], marker="^", linestyle="none", color="black", label="sensor"),
        Line2D([0], [0], marker="o", linestyle="none", markerfacecolor="none", markeredgecolor="black",
               markersize=9, label="moved by rebalancing"),
        Line2D([0], [0], color="grey", linestyle="--", label="generalized Voronoi boundary"),
    ]
    ax.legend(handles=handles, fontsize=8, loc="upper right", framealpha=0.9)
    if title is None:
        rng = "none" if instance.comm_range is None else f"{instance.comm_range:g} m"
        kind = "cliques" if partition.reading == "clique" else "connected components"
        title = (f"{instance.name}: {len(partition.groups)} groups, {kind} (comm range {rng}), "
                 f"{len(partition.moves)} sensors moved")
    ax.set_title(title, fontsize=10)
    return save_figure(fig, path)
