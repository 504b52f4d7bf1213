"""Pictures of wall designs for people: the walls of a designs file overlaid in a top view of
the cell, and one wall in 3-D (`python -m bricklax.sim.designs plot designs.json --out x.png`).
matplotlib is imported only inside the drawing functions, so that importing this module (and
sampling or loading designs) never loads it."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from bricklax.sim import cell
from bricklax.sim.designs.layout import REACH_MAX, REACH_MIN, brick_targets, brick_yaws
from bricklax.sim.designs.space import Design

_COURSE_COLOURS = ("#c0392b", "#e67e22", "#2e86c1")


def brick_corners(pos: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Floor-plan corners (n, 4, 2) of the bricks."""
    hx, hy = cell.BRICK_HALF[0], cell.BRICK_HALF[1]
    local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # (n, 2, 2)
    return pos[:, None, :2] + np.einsum("nij,kj->nki", rot, local)


def _draw_cell(ax) -> None:
    """Robot base (arrow: +x, the arm at q = 0), brick pile and the reach annulus, top view."""
    from matplotlib.patches import Circle, Rectangle

    ax.add_patch(Circle((0, 0), 0.2, fc="0.25", ec="k", zorder=3))
    ax.annotate(
        "",
        xy=(0.4, 0),
        xytext=(0, 0),
        zorder=4,
        arrowprops={"arrowstyle": "->", "color": "w", "lw": 1.5},
    )
    ax.text(0, -0.26, "robot base", ha="center", va="top", fontsize=8)
    px, py = cell.PILE_POSITION[:2]
    ax.add_patch(
        Rectangle(
            (px - cell.BRICK_HALF[0], py - cell.BRICK_HALF[1]),
            *cell.BRICK_SIZE[:2],
            fc="0.6",
            ec="k",
            zorder=3,
        )
    )
    ax.text(px, py - 0.09, "brick pile", ha="center", va="top", fontsize=8)
    for r, angle in ((REACH_MIN, 0.75), (REACH_MAX, -0.55)):
        ax.add_patch(Circle((0, 0), r, fill=False, ls="--", ec="0.5", lw=0.8))
        ax.text(r * np.cos(angle) + 0.02, r * np.sin(angle), f"{r} m", fontsize=8, color="0.35")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)


def _draw_wall(
    ax, design: Design, filled: bool = True, alpha: float = 1.0, courses: int = cell.COURSES
) -> None:
    """Top view of a wall's first `courses` courses, coloured by course (higher ones on top)."""
    from matplotlib.collections import PolyCollection

    pos, _ = brick_targets(design)
    corners = brick_corners(pos, brick_yaws(design))
    course = np.repeat(np.arange(cell.COURSES), cell.BRICKS_PER_COURSE)
    for c in range(courses):
        colour = _COURSE_COLOURS[c]
        style = {"fc": colour, "ec": "k", "lw": 0.5} if filled else {"fc": "none", "ec": colour}
        ax.add_collection(PolyCollection(corners[course == c], alpha=alpha, **style))


def _label(design: Design) -> str:
    text = (
        f"{design.template}: start {design.start:.3f} m, angle {design.angle:+.1f} deg,\n"
        f"spacing {design.spacing * 1e3:.1f} mm"
    )
    if design.template == "curvilinear":
        text += f", amplitude {design.amplitude * 1e3:.0f} mm, wave {design.wave:.2f}"
    return text


def _draw_wall_3d(ax, design: Design) -> None:
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    pos, _ = brick_targets(design)
    corners = brick_corners(pos, brick_yaws(design))
    elev, azim = np.radians(22.0), np.radians(-160.0)
    toward_viewer = np.array([np.cos(azim), np.sin(azim)]) * np.cos(elev)
    # Painter's order (the axes are made with computed_zorder=False): lower courses first,
    # then far to near; a box's own faces are depth-sorted by matplotlib.
    order = np.lexsort((pos[:, :2] @ toward_viewer, pos[:, 2]))
    for rank, b in enumerate(order):
        lo, hi = pos[b, 2] - cell.BRICK_HALF[2], pos[b, 2] + cell.BRICK_HALF[2]
        bottom = np.c_[corners[b], np.full(4, lo)]
        top = np.c_[corners[b], np.full(4, hi)]
        sides = [np.array([bottom[j], bottom[j - 1], top[j - 1], top[j]]) for j in range(4)]
        colour = _COURSE_COLOURS[b // cell.BRICKS_PER_COURSE]
        box = Poly3DCollection([top, *sides], fc=colour, ec="k", lw=0.3, zorder=rank)
        ax.add_collection3d(box)
    lo = corners.reshape(-1, 2).min(axis=0) - 0.05
    hi = corners.reshape(-1, 2).max(axis=0) + 0.05
    height = cell.COURSES * cell.BRICK_SIZE[2] + 0.05
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(0, height)
    ax.set_box_aspect((*(hi - lo), 2 * height), zoom=1.25)  # z drawn 2x to show the courses
    ax.set_zticks([0.0, 0.1, 0.2])
    ax.set_xticks(np.round(np.linspace(lo[0] + 0.05, hi[0] - 0.05, 2), 2))  # the thin axis
    ax.set_proj_type("ortho")
    ax.view_init(elev=np.degrees(elev), azim=np.degrees(azim))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")


def plot_designs(designs: Sequence[Design], out: str | Path, max_walls: int = 50) -> None:
    """PNG: up to max_walls walls overlaid in the cell (top view), the first three walls one by
    one, and one curvilinear wall (else the first) in 3-D; bricks coloured by course."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    if not designs:
        raise ValueError("no designs to draw")
    shown = list(designs[:max_walls])
    fig = plt.figure(figsize=(18, 10), layout="constrained")
    grid = fig.add_gridspec(2, 4, width_ratios=[2.3, 1, 1, 1], height_ratios=[1.25, 1])

    ax = fig.add_subplot(grid[:, 0])
    _draw_cell(ax)
    for design in shown:
        _draw_wall(ax, design, filled=False, alpha=0.5, courses=2)  # course 2 lies on course 0
    ax.set_xlim(-0.35, 1.75)
    ax.set_ylim(-1.2, 1.2)
    n_lin = sum(d.template == "linear" for d in shown)
    ax.set_title(
        f"{len(shown)} of {len(designs)} walls overlaid, top view "
        f"({n_lin} linear, {len(shown) - n_lin} curvilinear)\n"
        "courses 0 and 1 drawn; course 2 lies exactly over course 0"
    )
    handles = [
        Line2D([], [], ls="", marker="s", ms=9, color=col, label=f"course {c}")
        for c, col in enumerate(_COURSE_COLOURS)
    ]
    ax.legend(handles=handles, loc="lower right")

    for k, design in enumerate(shown[:3]):
        sub = fig.add_subplot(grid[0, 1 + k])
        _draw_wall(sub, design)
        pos, _ = brick_targets(design)
        sub.set_xlim(pos[:, 0].min() - 0.25, pos[:, 0].max() + 0.25)
        sub.set_ylim(pos[:, 1].min() - 0.2, pos[:, 1].max() + 0.2)
        sub.set_aspect("equal")
        sub.grid(alpha=0.3)
        sub.set_xlabel("x [m]")
        sub.set_title(f"wall {k}\n{_label(design)}", fontsize=8)

    design = next((d for d in shown if d.template == "curvilinear"), shown[0])
    ax3 = fig.add_subplot(grid[1, 1:], projection="3d", computed_zorder=False)
    _draw_wall_3d(ax3, design)
    label = _label(design).replace(",\n", ", ")
    ax3.set_title(f"wall {shown.index(design)} in 3-D (z drawn 2x): {label}")
    fig.savefig(out, dpi=110)
    plt.close(fig)
