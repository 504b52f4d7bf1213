"""SAC's learning curve: reward and success per batch of ended episodes, critic loss and alpha
per iteration (both fine-tuning methods and the baseline)."""

from __future__ import annotations

from pathlib import Path

from bricklax.learn import curves
from bricklax.learn.sac.config import SacConfig


def episode_rows(rows) -> list[dict]:
    """The metrics rows of iterations in which episodes ended (their return and success exist)."""
    return [r for r in rows if float(r.get("new_episodes", 1)) > 0]


def plot_learning_curve(rows, out: Path, title: str, cfg: SacConfig):
    """Reward and success per batch of ended episodes, critic loss and alpha per iteration;
    the dashed line ends the critic warm-up."""
    if not rows:
        return
    ended = episode_rows(rows)
    panels = []
    for key, label in (("mean_return", "mean episodic reward"), ("success_rate", "success rate"),
                       ("critic_loss", "critic loss"), ("alpha", "temperature alpha")):
        shown = ended if key in ("mean_return", "success_rate") else rows
        panels.append((label, *curves.points(shown, key)))
    warm = [float(r["episodes"]) for r in rows if r["phase"] == "warmup"]
    curves.plot_panels(
        panels, out, f"{title}: critic warm-up ({cfg.critic_warmup_steps} gradient steps) | SAC",
        max(warm) if warm else None,
    )
