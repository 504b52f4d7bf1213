"""Pictures and videos of an evaluation: the error plots, the snapshot grid of final placements
(the paper's Figure 5), GIF videos, and `write_outputs`, which writes them beside the report.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from bricklax import checkpoint
from bricklax.evaluation import paired
from bricklax.evaluation.cases import showcase
from bricklax.evaluation.config import EvalConfig
from bricklax.evaluation.episodes import EPISODE_FIELDS, Evaluation, pad, pct
from bricklax.sim import contract, designs, model, render, reward, video

_HIGHLIGHT = (0.95, 0.8, 0.15)  # the episode's brick


_SKY = (0.62, 0.74, 0.86)


_HIDDEN = np.array([0.0, 0.0, -50.0])  # unplaced wall bricks: far below the floor


def wall_camera(wall_pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(position, camera-to-world rotation) of an oblique view of a wall from outside the cell,
    the robot behind it (a `video.View` per wall; its pose is traced, so one compile serves all)."""
    centre = wall_pos.mean(axis=0) + np.array([0.0, 0.0, 0.1])
    out = np.array([centre[0], centre[1], 0.0])
    out /= max(np.linalg.norm(out), 1e-6)
    side = np.array([-out[1], out[0], 0.0])
    eye = centre + 1.4 * out - 0.7 * side + np.array([0.0, 0.0, 1.0])
    return video.View(eye=tuple(eye), target=tuple(centre)).pose()


class SceneRenderer:
    """RGB images of scene states (qpos + wall poses) from any viewpoint: MuJoCo kinematics on
    the host, the env's JAX ray caster for the pixels (jitted over a fixed batch of frames)."""

    def __init__(self, size: int, fovy_deg: float = 55.0, batch: int = 8):
        self.model = model.load_model()
        self.data = mujoco.MjData(self.model)
        self.ids = model.scene_ids(self.model)
        self.key = self.model.key(model.POST_PICK_KEY).id
        scene = video.video_scene(self.model)
        held = list(np.asarray(scene.geom_ids)).index(self.ids.brick_held_geom)
        scene = scene.replace(rgb=scene.rgb.at[held].set(jnp.asarray(_HIGHLIGHT)))
        rays = render.camera_rays(size, size, fovy_deg)
        self.batch = batch
        self._render = jax.jit(
            jax.vmap(
                lambda xpos, xmat, cp, cx: render.render_rgbd(scene, rays, xpos, xmat, cp, cx)[0]
            )
        )

    def poses(self, qpos, wall_pos, wall_quat, n_placed: int):
        m, d, ids = self.model, self.data, self.ids
        mujoco.mj_resetDataKeyframe(m, d, self.key)
        d.qpos[:] = qpos
        for i, row in enumerate(ids.wall_mocap):
            d.mocap_pos[row] = wall_pos[i] if i < n_placed else _HIDDEN + [i, 0.0, 0.0]
            d.mocap_quat[row] = wall_quat[i]
        mujoco.mj_kinematics(m, d)
        return d.geom_xpos.copy(), d.geom_xmat.reshape(-1, 3, 3).copy()

    def render(self, frames) -> np.ndarray:
        """frames: list of (qpos, wall_pos, wall_quat, n_placed, cam_pos, cam_xmat) ->
        uint8 (n, H, W, 3)."""
        out = []
        for start in range(0, len(frames), self.batch):
            part = frames[start : start + self.batch]
            poses = [self.poses(*f[:4]) for f in part]
            args = [
                np.stack(x)
                for x in zip(
                    *[(*p, f[4], f[5]) for p, f in zip(poses, part, strict=True)], strict=True
                )
            ]
            n = len(part)
            args = [pad(a.astype(np.float32), self.batch) for a in args]
            rgb = np.asarray(self._render(*args))[:n]
            sky = np.all(rgb <= 0.0, axis=-1, keepdims=True)  # no geom hit: above the horizon
            rgb = np.where(sky, np.asarray(_SKY, np.float32), rgb)
            out.append(np.round(np.clip(rgb, 0, 1) * 255).astype(np.uint8))
        return np.concatenate(out) if out else np.zeros((0, 1, 1, 3), np.uint8)


def settled_label(m: dict) -> bool:
    """Whether an episode's settled errors mean anything: the brick was placed (success), then
    released and left to settle (mjx); after a collision or a time-out nothing settled."""
    return not np.isnan(m["settled_success"]) and m["success"] > 0


def snapshot_frames(ev: Evaluation, n: int):
    """(frames, titles) of the final placements to show: per-brick episodes by `showcase`, or
    the finished walls (full wall)."""
    ep, (wall_pos, wall_quat) = ev.episodes, ev.walls
    frames, titles = [], []
    if ev.placed is None:
        picks = showcase(ep.design, ep.brick, n)
    else:  # each wall's last episode: its settled bricks plus the last brick's end pose
        last = {}
        for e, d in enumerate(ep.design):
            last[int(d)] = e
        picks = [last[d] for d in sorted(last)][:n]
    for e in picks:
        d, k = int(ep.design[e]), int(ep.brick[e])
        eye, rot = wall_camera(designs.brick_targets(ev.designs[d])[0])
        frames.append((ep.final_qpos[e], wall_pos[d], wall_quat[d], k, eye, rot))
        m = {f: ep.metrics[f][e] for f in EPISODE_FIELDS}
        verdict = (
            "success"
            if m["success"] > 0
            else ("collision" if m["collision"] > 0 else "timeout" if m["timeout"] > 0 else "fail")
        )
        head = f"wall {d} ({ev.designs[d].template[:3]}), " + (
            f"{ev.placed[d]}/18 placed" if ev.placed is not None else f"brick {k}"
        )
        settled = (
            f"; settled {1e3 * m['settled_position_error']:.0f} mm, "
            f"{m['settled_angle_error_deg']:.1f} deg"
            if settled_label(m)
            else ""
        )
        titles.append(
            f"{head}\n{verdict} {1e3 * m['position_error']:.0f} mm, "
            f"{m['angle_error_deg']:.1f} deg{settled}"
        )
    return frames, titles


def video_frames(ev: Evaluation, n: int, stride: int = 1) -> list[tuple[str, list]]:
    """(name, frames) per recorded video: one episode each, or one whole wall (full wall)."""
    ep, (wall_pos, wall_quat) = ev.episodes, ev.walls
    groups: dict[str, list[int]] = {}
    for e in sorted(ep.traj):
        d, k = int(ep.design[e]), int(ep.brick[e])
        name = f"wall{d:03d}" if ev.placed is not None else f"wall{d:03d}_brick{k:02d}"
        groups.setdefault(name, []).append(e)
    videos = []
    for name, eps in list(groups.items())[:n]:
        frames = []
        for e in eps:
            d, k = int(ep.design[e]), int(ep.brick[e])
            eye, rot = wall_camera(designs.brick_targets(ev.designs[d])[0])
            frames += [(q, wall_pos[d], wall_quat[d], k, eye, rot) for q in ep.traj[e][::stride]]
        videos.append((name, frames))
    return videos


def plot_report(ev: Evaluation, out: Path) -> None:
    """Error distributions (position, orientation) and success per template, one PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep, report = ev.episodes, ev.report
    templates = np.array([ev.designs[d].template for d in ep.design])
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    for ax, key, scale, unit, tols in (
        (
            axes[0],
            "position_error",
            1e3,
            "mm",
            (reward.STRICT_POSITION_M * 1e3, reward.SUCCESS_POSITION_M * 1e3),
        ),
        (
            axes[1],
            "angle_error_deg",
            1.0,
            "deg",
            (reward.STRICT_ANGLE_DEG, reward.SUCCESS_ANGLE_DEG),
        ),
    ):
        values = np.maximum(ep.metrics[key] * scale, 1e-3)
        bins = np.logspace(-3, np.log10(max(values.max(), 10.0)) + 0.1, 40)
        for t in designs.TEMPLATES:
            if np.any(templates == t):
                ax.hist(values[templates == t], bins=bins, alpha=0.6, label=t)
        for tol, style in zip(tols, (":", "--"), strict=True):
            ax.axvline(tol, color="k", ls=style, lw=1)
        ax.set_xscale("log")
        ax.set_xlabel(
            f"{key.replace('_deg', '').replace('_', ' ')} at episode end [{unit}]"
            "  (dotted: strict, dashed: paper)"
        )
        ax.set_ylabel("episodes")
        ax.legend()
    names = ("success_rate", "success_rate_strict", "settled_success_rate", "collision_rate",
             "timeout_rate")
    width = 0.38
    x = np.arange(len(names))
    for i, t in enumerate(designs.TEMPLATES):
        block = report["per_template"][t]
        vals = [np.nan if block[k] is None else block[k] for k in names]
        bars = axes[2].bar(
            x + (i - 0.5) * width, vals, width, label=f"{t} ({block['n_episodes']} ep.)"
        )
        axes[2].bar_label(bars, fmt="%.2f", fontsize=7)
    axes[2].set_xticks(x, ["success", "strict", "settled", "collision", "timeout"])
    axes[2].set_ylim(0, 1.1)
    axes[2].legend(fontsize=8)
    axes[2].set_title("per template")
    fig.suptitle(
        f"{report['policy']} on {report['n_designs']} designs, "
        f"{report['n_episodes']} episodes: success {pct(report['success_rate'])}, "
        f"strict {pct(report['success_rate_strict'])}"
    )
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)


def plot_snapshots(images: np.ndarray, titles: Sequence[str], out: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = min(4, len(images))
    rows = math.ceil(len(images) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 3.4 * rows), squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for ax, im, t in zip(axes.flat, images, titles, strict=False):
        ax.imshow(im)
        ax.set_title(t, fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)


def write_outputs(ev: Evaluation, cfg: EvalConfig, out: Path, log=print) -> list[Path]:
    """report JSON at `out`; beside it <stem>_episodes.npz (the per-episode outcomes, for
    paired comparisons: `paired`), <stem>_config.json, <stem>_errors.png, <stem>_snapshots.png
    and <stem>_<video>.gif / .png. The saved report adds "episodes_file" and "episode_key" to
    `ev.report`. Returns the paths written."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    stem = out.parent / out.stem
    episodes_file = paired.episodes_path(out)
    written = [out, episodes_file, Path(f"{stem}_config.json"), Path(f"{stem}_errors.png")]
    paired.write_episodes(episodes_file, paired.episode_table(cfg, ev.designs, ev.episodes))
    checkpoint.save_json(out, {**ev.report, "episodes_file": episodes_file.name,
                               "episode_key": paired.episode_key(cfg, ev.designs)})
    checkpoint.save_json(written[2], dataclasses.asdict(cfg))
    plot_report(ev, written[3])
    renderer = None
    if cfg.snapshots or cfg.video:
        log(f"[eval] drawing {cfg.snapshots} snapshots and {cfg.video} videos at "
            f"{cfg.snapshot_size} px")
        renderer = SceneRenderer(cfg.snapshot_size)
    if cfg.snapshots:
        frames, titles = snapshot_frames(ev, cfg.snapshots)
        path = Path(f"{stem}_snapshots.png")
        plot_snapshots(
            renderer.render(frames),
            titles,
            path,
            f"final placements: {ev.report['policy']} (yellow: the episode's brick)",
        )
        written.append(path)
    for name, frames in video_frames(ev, cfg.video, stride=2 if cfg.full_wall else 1):
        images = renderer.render(frames)
        gif, strip = Path(f"{stem}_{name}.gif"), Path(f"{stem}_{name}.png")
        # one frame per control step (every second one for a whole wall), in real time
        frame_ms = 1e3 * contract.CONTROL_DT * (2 if cfg.full_wall else 1)
        video.write_gif(images, gif, fps=1e3 / frame_ms)
        video.write_strip(images, strip, ncols=8, max_frames=16)
        written += [gif, strip]
        log(f"[eval] video {gif} ({len(images)} frames)")
    return written
