"""Learning-curve PNGs of the training phases: one panel per metric against episodes."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path


def plot_panels(panels: Sequence[tuple[str, Sequence[float], Sequence[float]]], out: Path,
                title: str, boundary: float | None = None):
    """One row of panels (title, episodes, values); `boundary` draws a dashed line at that
    episode count on each (the end of behaviour cloning, of the critic warm-up)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.6))
    for ax, (label, xs, ys) in zip(axes, panels, strict=True):
        ax.plot(list(xs), list(ys), marker=".")
        ax.set_xlabel("episodes")
        ax.set_title(label)
        ax.grid(alpha=0.3)
        if boundary is not None:
            ax.axvline(boundary, color="grey", ls="--", lw=1)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def value(row: dict, key: str) -> float:
    """A metrics row's number: floats as written, NaN for an empty csv cell or a missing key."""
    cell = row.get(key, "")
    if cell is None or cell == "":
        return math.nan
    return float(cell)


def points(rows: Sequence[dict], key: str) -> tuple[list[float], list[float]]:
    """(episodes, values) of the rows where `key` holds a finite number: an iteration in which
    no episode ended has no reward or success to plot."""
    xs, ys = [], []
    for row in rows:
        y = value(row, key)
        if math.isfinite(y):
            xs.append(float(row["episodes"]))
            ys.append(y)
    return xs, ys
