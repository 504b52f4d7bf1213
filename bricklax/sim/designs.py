"""Parametric wall designs: the five design parameters, their sampling, and the brick targets.

Two templates, as in the paper: *linear* and *curvilinear* walls, each drawn by Latin
Hypercube Sampling. A design is five numbers, always in this order (the policy state uses it):

    start, angle, spacing, amplitude, wave

Geometry (world frame of `bricklax.sim.cell`: robot base at the origin, z up, +x ahead):

* The wall baseline is a curve on the floor anchored at (start, 0). With a = angle, the wall
  direction is d = (-sin a, cos a) (a = 0 deg: the wall runs along the robot's y-axis) and its
  normal n = (cos a, sin a). At chord coordinate u the baseline point is

      P(u) = (start, 0) + u d + amplitude * sin(2 pi wave u / L0) n,    L0 = 1.5 m,

  so `wave` is the number of sine periods over the nominal wall span L0.
* Bricks are laid along P by ARC LENGTH with pitch p = 0.230 m + spacing (`spacing` is the gap
  between neighbouring end faces along the curve). Course c brick i is centred at signed arc
  length s = (i - (N - 1) / 2) p + (p / 4 if c is odd) from the anchor (quarter bond), at height
  z = 0.0295 + 0.059 c, its long axis along the curve tangent (yaw only). Order: course by
  course, i ascending; N = cell.BRICKS_PER_COURSE, cell.COURSES courses. Why a quarter and not
  a half pitch: with whole bricks only, a half-pitch (running) bond leaves the end brick of
  every other course with its centre p / 2 - 0.115 m = spacing / 2 past the end of the course
  below, and it tips over when released (seen in the expert demo); a quarter pitch keeps every
  centre over the brick below while the joints still stagger.

Ranges (`RANGES`): start [0.75, 0.95] m, angle [-25, 25] deg, spacing [0.012, 0.030] m;
curvilinear amplitude [0.03, 0.12] m and wave [0.25, 0.60]; linear walls have amplitude = 0 and
wave = 0 exactly. Why these bounds: the largest curvature A (2 pi w / L0)^2 = 0.76 1/m stays
below the no-overlap bound g / (w_half (l + g)) = 0.88 1/m at the smallest gap (the inner corners
of neighbouring bricks would touch above it), and every brick centre stays within about 1.55 m
of the base axis, inside the IRB2600's reach with the tool pointing down at floor level.

`angle` is in degrees everywhere a design is stored or passed as a 5-vector (`Design.params`,
JSON, `brick_targets_jax`); `normalize_params` maps the 5-vector to [-1, 1] for the policy state
(amplitude and wave over [0, max], so a linear wall reads -1 there).

Sampling: `sample_designs` draws a Latin Hypercube per template (3-D for linear walls, 5-D for
curvilinear ones), rejects designs failing a `reachable` predicate, redraws the missing ones
from fresh hypercubes, and returns a `Sample` carrying the designs and the rejection count.
With both templates, linear and curvilinear designs alternate (linear first; an odd n gives the
extra one to curvilinear), so any prefix is balanced. `training_pool` and `unseen_split` (the
test split) are the first named splits; the unseen one uses seed + 10_000 and never repeats a
training design. `bricklax.sim.splits` adds the validation and the fresh test split.

CLI:  python -m bricklax.sim.designs sample --n 200 --split test --seed 0 --out designs.json
      python -m bricklax.sim.designs plot designs.json --out walls.png
      python -m bricklax.sim.designs schema            # the JSON Schema of a designs file
Every usage or input error exits 2 with one line on stderr.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bricklax import cli
from bricklax.sim import cell

# --- The design space ---------------------------------------------------------------------
PARAM_NAMES = ("start", "angle", "spacing", "amplitude", "wave")
PARAM_UNITS = {"start": "m", "angle": "deg", "spacing": "m", "amplitude": "m", "wave": ""}
TEMPLATES = ("linear", "curvilinear")
RANGES = {
    "start": (0.75, 0.95),
    "angle": (-25.0, 25.0),
    "spacing": (0.012, 0.030),
    "amplitude": (0.03, 0.12),
    "wave": (0.25, 0.60),
}
LINEAR_PARAMS = ("start", "angle", "spacing")  # amplitude = wave = 0 for linear walls
NOMINAL_SPAN = 1.5  # L0, m: `wave` counts sine periods over this span

# Normalisation bounds of the 5-vector: [lo, hi] -> [-1, 1]; amplitude and wave from 0.
NORM_LO = np.array([RANGES["start"][0], RANGES["angle"][0], RANGES["spacing"][0], 0.0, 0.0])
NORM_HI = np.array([RANGES[k][1] for k in PARAM_NAMES])

# --- Geometric reach of the IRB2600 with the tool pointing down ----------------------------
REACH_MIN = 0.45  # m, horizontal distance of a brick centre from the base axis
REACH_MAX = 1.58
SHOULDER = np.array([0.15, 0.0, 0.445])  # joint_2 at q = 0 (radial offset, height)
WRIST_BEHIND_TOOL0 = 0.085  # joint_5 centre to tool0 along the tool axis
WRIST_REACH = 1.45  # m, wrist centre to shoulder in the arm's vertical plane

# Dense arc-length table: u in [-U_MAX, U_MAX]; |s| <= 3 * 0.26 = 0.78 m needs |u| <= 0.78.
_U_MAX = 1.2
_N_GRID = 1025
SEED_UNSEEN = 10_000


# --- Design --------------------------------------------------------------------------------
def _range_error(field: str, value: float) -> ValueError:
    lo, hi = RANGES[field]
    unit = f" {PARAM_UNITS[field]}" if PARAM_UNITS[field] else ""
    return ValueError(f"design.{field} = {value!r}{unit} is outside [{lo:g}, {hi:g}]")


@dataclass(frozen=True)
class Design:
    """One wall: its template and five parameters (angle in degrees), validated on creation."""

    template: str
    start: float
    angle: float
    spacing: float
    amplitude: float = 0.0
    wave: float = 0.0

    def __post_init__(self):
        if self.template not in TEMPLATES:
            raise ValueError(f"design.template = {self.template!r} is not one of {TEMPLATES}")
        for field in PARAM_NAMES:
            value = getattr(self, field)
            if isinstance(value, bool) or not isinstance(
                value, (int, float, np.integer, np.floating)
            ):
                raise ValueError(
                    f"design.{field} = {value!r} is not a number ({type(value).__name__})"
                )
            value = float(value)
            if math.isnan(value):
                raise ValueError(f"design.{field} is NaN")
            object.__setattr__(self, field, value)
            if self.template == "linear" and field not in LINEAR_PARAMS:
                if value != 0.0:
                    raise ValueError(f"design.{field} = {value!r} must be 0 for a linear wall")
                continue
            lo, hi = RANGES[field]
            if not lo <= value <= hi:
                raise _range_error(field, value)

    @property
    def params(self) -> np.ndarray:
        """The 5-vector (start, angle [deg], spacing, amplitude, wave), float64."""
        return np.array([getattr(self, k) for k in PARAM_NAMES], dtype=np.float64)

    def to_dict(self) -> dict[str, Any]:
        return {"template": self.template, **{k: getattr(self, k) for k in PARAM_NAMES}}

    @classmethod
    def from_dict(cls, entry: Any) -> Design:
        """Build from a JSON object; every problem is a ValueError naming the field."""
        if not isinstance(entry, dict):
            raise ValueError(f"expected an object, got {type(entry).__name__}")
        fields = ("template", *PARAM_NAMES)
        unknown = sorted(set(entry) - set(fields))
        if unknown:
            raise ValueError(f"unknown field {unknown[0]!r} (fields: {', '.join(fields)})")
        for field in fields:
            if field not in entry:
                raise ValueError(f"missing field {field!r}")
        if not isinstance(entry["template"], str):
            raise ValueError(f"design.template = {entry['template']!r} is not a string")
        return cls(**{k: entry[k] for k in fields})

    @classmethod
    def from_params(cls, params: Sequence[float], template: str | None = None) -> Design:
        """From a 5-vector; the template defaults to linear iff amplitude = wave = 0."""
        values = [float(v) for v in params]
        if template is None:
            template = "linear" if values[3] == 0.0 and values[4] == 0.0 else "curvilinear"
        return cls(template, *values)


def normalize_params(params):
    """Map 5-vectors (..., 5) to [-1, 1]: NumPy in, NumPy out; JAX in, JAX out."""
    return 2.0 * (params - NORM_LO) / (NORM_HI - NORM_LO) - 1.0


def denormalize_params(normed):
    """Inverse of `normalize_params`."""
    return NORM_LO + (normed + 1.0) * 0.5 * (NORM_HI - NORM_LO)


# --- Brick targets: one implementation over the array namespace (np or jax.numpy) ---------
def brick_arc_lengths(spacing, xp=np):
    """Signed arc length of every brick centre from the anchor, (N_WALL_BRICKS,)."""
    n, courses = cell.BRICKS_PER_COURSE, cell.COURSES
    pitch = cell.BRICK_SIZE[0] + spacing
    i = xp.tile(xp.arange(n), courses)
    c = xp.repeat(xp.arange(courses), n)
    return (i - (n - 1) / 2.0) * pitch + (c % 2) * (pitch / 4.0)


def brick_layout(params, xp=np):
    """Brick centres (N_WALL_BRICKS, 3) and yaws (N_WALL_BRICKS,) of one 5-vector of params.

    Pure in `xp`: with xp = jax.numpy it jits and vmaps. The arc length s(u) of the baseline is
    tabulated on a dense u grid (trapezoid rule on the speed |P'(u)|) and inverted by linear
    interpolation.
    """
    start, angle_deg, spacing, amplitude, wave = (params[k] for k in range(5))
    a = angle_deg * (np.pi / 180.0)
    d = xp.stack([-xp.sin(a), xp.cos(a)])
    nrm = xp.stack([xp.cos(a), xp.sin(a)])
    k = 2.0 * np.pi * wave / NOMINAL_SPAN

    u = xp.linspace(-_U_MAX, _U_MAX, _N_GRID, dtype=params.dtype)
    speed = xp.sqrt(1.0 + (amplitude * k * xp.cos(k * u)) ** 2)
    steps = 0.5 * (speed[1:] + speed[:-1]) * (u[1:] - u[:-1])
    s_grid = xp.concatenate([xp.zeros(1, dtype=u.dtype), xp.cumsum(steps)])
    s_grid = s_grid - s_grid[_N_GRID // 2]  # u = 0 is the middle grid point

    s = brick_arc_lengths(spacing, xp).astype(u.dtype)
    ub = xp.interp(s, s_grid, u)
    lateral = amplitude * xp.sin(k * ub)
    xy = xp.stack([start + ub * d[0] + lateral * nrm[0], ub * d[1] + lateral * nrm[1]], axis=-1)
    slope = amplitude * k * xp.cos(k * ub)  # dP/du = d + slope n
    yaw = xp.arctan2(d[1] + slope * nrm[1], d[0] + slope * nrm[0])
    c = xp.repeat(xp.arange(cell.COURSES), cell.BRICKS_PER_COURSE)
    z = (cell.BRICK_HALF[2] + cell.BRICK_SIZE[2] * c).astype(u.dtype)
    return xp.concatenate([xy, z[:, None]], axis=-1), yaw


def yaw_to_quat(yaw, xp=np):
    """Quaternions (w, x, y, z), MuJoCo order, of rotations by `yaw` about z."""
    zero = xp.zeros_like(yaw)
    return xp.stack([xp.cos(yaw / 2.0), zero, zero, xp.sin(yaw / 2.0)], axis=-1)


def brick_targets(design: Design | Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """Target centres (N_WALL_BRICKS, 3) and quaternions (N_WALL_BRICKS, 4) of a design."""
    params = design.params if isinstance(design, Design) else np.asarray(design, np.float64)
    pos, yaw = brick_layout(params, np)
    return pos, yaw_to_quat(yaw, np)


def brick_targets_jax(params):
    """JAX `brick_targets` of a 5-vector (angle in degrees); jit- and vmap-able."""
    import jax.numpy as jnp

    params = jnp.asarray(params)
    if not jnp.issubdtype(params.dtype, jnp.floating):
        params = params.astype(jnp.result_type(float))
    pos, yaw = brick_layout(params, jnp)
    return pos, yaw_to_quat(yaw, jnp)


def brick_yaws(design: Design | Sequence[float]) -> np.ndarray:
    """Yaw of every brick's long axis (N_WALL_BRICKS,), radians."""
    params = design.params if isinstance(design, Design) else np.asarray(design, np.float64)
    return brick_layout(params, np)[1]


def max_curvature(design: Design) -> float:
    """Largest curvature of the baseline, 1/m: A (2 pi w / L0)^2 at the sine's crests."""
    return design.amplitude * (2.0 * np.pi * design.wave / NOMINAL_SPAN) ** 2


# --- Reachability --------------------------------------------------------------------------
def reach_extents(design: Design) -> tuple[float, float, float]:
    """(min, max) horizontal brick-centre distance from the base axis, and the largest
    wrist-centre to shoulder distance in the arm's vertical plane, for a tool pointing down."""
    pos, _ = brick_targets(design)
    radial = np.hypot(pos[:, 0], pos[:, 1])
    wrist_z = pos[:, 2] + cell.TCP_OFFSET + WRIST_BEHIND_TOOL0
    wrist = np.hypot(radial - SHOULDER[0], wrist_z - SHOULDER[2])
    return float(radial.min()), float(radial.max()), float(wrist.max())


def reachable(design: Design) -> bool:
    """Geometric check: every brick centre within [REACH_MIN, REACH_MAX] of the base axis and
    its wrist centre within WRIST_REACH of the shoulder. The IK expert can supply a stricter one."""
    r_min, r_max, wrist = reach_extents(design)
    return REACH_MIN <= r_min and r_max <= REACH_MAX and wrist <= WRIST_REACH


# --- Sampling ------------------------------------------------------------------------------
@dataclass(frozen=True)
class Sample:
    """Sampled designs and how many draws the `reachable` predicate rejected."""

    designs: tuple[Design, ...]
    rejected: int


def _scale(unit: np.ndarray, fields: Sequence[str]) -> np.ndarray:
    from scipy.stats import qmc

    lo = np.array([RANGES[f][0] for f in fields])
    hi = np.array([RANGES[f][1] for f in fields])
    return np.clip(qmc.scale(unit, lo, hi), lo, hi)


def _draw_template(
    template: str,
    n: int,
    rng: np.random.Generator,
    accept: Callable[[Design], bool],
    max_rounds: int,
) -> tuple[list[Design], int]:
    from scipy.stats import qmc  # imported here: loading and plotting designs need no SciPy

    fields = LINEAR_PARAMS if template == "linear" else PARAM_NAMES
    designs: list[Design] = []
    rejected = 0
    for _ in range(max_rounds):
        missing = n - len(designs)
        if missing == 0:
            return designs, rejected
        unit = qmc.LatinHypercube(d=len(fields), rng=rng).random(missing)
        for row in _scale(unit, fields):
            design = Design(template, **dict(zip(fields, (float(v) for v in row), strict=True)))
            if accept(design):
                designs.append(design)
            else:
                rejected += 1
    if len(designs) < n:
        raise RuntimeError(
            f"sample_designs: only {len(designs)} of {n} {template} designs passed the "
            f"reachable predicate after {max_rounds} rounds ({rejected} rejected); "
            "loosen the predicate or the ranges"
        )
    return designs, rejected


def _interleave(linear: list[Design], curvilinear: list[Design]) -> list[Design]:
    out: list[Design] = []
    for k in range(max(len(linear), len(curvilinear))):
        out.extend(group[k] for group in (linear, curvilinear) if k < len(group))
    return out


def sample_designs(
    n: int,
    seed: int = 0,
    template: str | None = None,
    reachable: Callable[[Design], bool] | None = reachable,
    exclude: Iterable[Design] = (),
    max_rounds: int = 100,
) -> Sample:
    """Draw n designs by Latin Hypercube Sampling over each template's parameter ranges.

    template None: n // 2 linear and n - n // 2 curvilinear, alternating (linear first).
    Designs failing `reachable` (None: accept all) or within 1e-9 of one in `exclude` are
    rejected and redrawn from fresh hypercubes; `Sample.rejected` counts them.
    """
    if n < 0:
        raise ValueError(f"sample_designs: n = {n} must be >= 0")
    if template is not None and template not in TEMPLATES:
        raise ValueError(f"sample_designs: template = {template!r} is not one of {TEMPLATES}")
    excluded = [(e.template, e.params) for e in exclude]

    def accept(design: Design) -> bool:
        p = design.params
        if any(t == design.template and np.max(np.abs(q - p)) <= 1e-9 for t, q in excluded):
            return False
        return reachable is None or bool(reachable(design))

    counts = {"linear": n // 2, "curvilinear": n - n // 2} if template is None else {template: n}
    streams = np.random.SeedSequence(seed).spawn(len(TEMPLATES))  # one stream per template
    drawn, rejected = {}, 0
    for t, count in counts.items():
        rng = np.random.default_rng(streams[TEMPLATES.index(t)])
        drawn[t], rej = _draw_template(t, count, rng, accept, max_rounds)
        rejected += rej
    if template is None:
        return Sample(tuple(_interleave(drawn["linear"], drawn["curvilinear"])), rejected)
    return Sample(tuple(drawn[template]), rejected)


def training_pool(
    n_per_template: int = 100,
    seed: int = 0,
    reachable: Callable[[Design], bool] | None = reachable,
) -> Sample:
    """The training designs: n_per_template of each template, alternating."""
    return sample_designs(2 * n_per_template, seed=seed, reachable=reachable)


def unseen_split(
    n: int,
    seed: int = 0,
    template: str | None = None,
    n_train_per_template: int = 100,
    reachable: Callable[[Design], bool] | None = reachable,
) -> Sample:
    """Held-out designs: drawn from seed + 10_000, none equal to (within 1e-9) a design of
    `training_pool(n_train_per_template, seed)`."""
    train = training_pool(n_train_per_template, seed=seed, reachable=reachable).designs
    return sample_designs(
        n, seed=seed + SEED_UNSEEN, template=template, reachable=reachable, exclude=train
    )


# --- JSON ----------------------------------------------------------------------------------
def save_designs(path: str | Path, designs: Iterable[Design]) -> None:
    """Write designs as a JSON list of {"template", "start", "angle" (deg), ...} objects."""
    entries = [d.to_dict() for d in designs]
    Path(path).write_text(json.dumps(entries, indent=1) + "\n")


def load_designs(path: str | Path) -> list[Design]:
    """Read and validate a designs file; any problem is one ValueError naming the entry."""
    text = Path(path).read_text()
    try:
        entries = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(entries, list):
        raise ValueError(f"{path}: expected a JSON list of designs, got {type(entries).__name__}")
    designs = []
    for index, entry in enumerate(entries):
        try:
            designs.append(Design.from_dict(entry))
        except ValueError as exc:
            raise ValueError(f"{path}: entry {index}: {exc}") from None
    return designs


def _number(field: str, linear: bool) -> dict[str, Any]:
    unit = PARAM_UNITS[field]
    if linear and field not in LINEAR_PARAMS:
        return {"const": 0, "description": f"{field}: exactly 0 for a linear wall"}
    lo, hi = RANGES[field]
    return {"type": "number", "minimum": lo, "maximum": hi,
            "description": f"{field}{f' [{unit}]' if unit else ''}"}


def designs_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of a designs file, as `load_designs` checks it: a list
    of objects with every field of `Design`, in range, amplitude and wave exactly 0 on a
    linear wall."""
    fields = ("template", *PARAM_NAMES)

    def entry(template: str) -> dict[str, Any]:
        props = {"template": {"const": template}}
        props.update({k: _number(k, template == "linear") for k in PARAM_NAMES})
        return {"type": "object", "properties": props, "required": list(fields),
                "additionalProperties": False}

    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "bricklax wall designs",
        "description": "A list of wall designs (angle in degrees, lengths in metres), as read by "
        "bricklax.sim.designs.load_designs and eval.py --designs.",
        "type": "array",
        "items": {"oneOf": [entry(t) for t in TEMPLATES]},
    }


# --- CLI -----------------------------------------------------------------------------------
def main(argv: Sequence[str] | None = None) -> int:
    parser = cli.OneLineParser(prog="python -m bricklax.sim.designs",
                               description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p_sample = sub.add_parser("sample", help="draw designs into a JSON file")
    p_sample.add_argument("--n", type=int, required=True)
    p_sample.add_argument("--split", choices=("train", "test", "val", "fresh"), default="train",
                          help="the training pool, the unseen test, the validation split or "
                          "the fresh test (bricklax.sim.splits)")
    p_sample.add_argument("--seed", type=int, default=0)
    p_sample.add_argument("--template", choices=TEMPLATES, default=None)
    p_sample.add_argument("--out", type=Path, required=True)
    p_plot = sub.add_parser("plot", help="draw the walls of a JSON file into a PNG")
    p_plot.add_argument("designs", type=Path)
    p_plot.add_argument("--out", type=Path, required=True)
    p_plot.add_argument("--max-walls", type=int, default=50)
    sub.add_parser("schema", help="print the JSON Schema of a designs file")
    args = parser.parse_args(argv)

    try:
        if args.command == "schema":
            print(json.dumps(designs_schema(), indent=2))
        elif args.command == "sample":
            if args.split == "train":
                sample = sample_designs(args.n, seed=args.seed, template=args.template)
            else:
                from bricklax.sim import splits

                sample = splits.split_designs(args.split, args.n, seed=args.seed,
                                              template=args.template)
            save_designs(args.out, sample.designs)
            print(
                f"wrote {len(sample.designs)} {args.split} designs to {args.out} "
                f"({sample.rejected} rejected as unreachable)"
            )
        else:
            designs = load_designs(args.designs)
            from bricklax.sim.design_plots import plot_designs

            plot_designs(designs, args.out, max_walls=args.max_walls)
            print(f"wrote {args.out} ({min(len(designs), args.max_walls)} walls)")
    except (OSError, ValueError, RuntimeError) as exc:
        message = (
            f"{exc.strerror}: {exc.filename}" if isinstance(exc, OSError) and exc.strerror else exc
        )
        print(f"{parser.prog} {args.command}: error: {message}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    # run the imported module's main: under `python -m` this file is `__main__`, whose Design
    # is another class than the Design that design_plots and splits import
    from bricklax.sim.designs import main as module_main

    sys.exit(module_main())
