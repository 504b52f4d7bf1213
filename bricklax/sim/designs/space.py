"""The design space: the five parameters of a wall, their ranges and their normalisation.

Two templates, as in the paper: *linear* and *curvilinear* walls. A design is five numbers,
always in this order (the policy state uses it):

    start, angle, spacing, amplitude, wave

`start` is where the wall's baseline is anchored, (start, 0) in the cell's frame; `angle`
turns the wall about that anchor; `spacing` is the gap between neighbouring end faces along
the curve; `amplitude` and `wave` shape the sine of a curvilinear wall, `wave` counting sine
periods over the nominal span L0 = 1.5 m (`layout` holds the geometry).

Ranges (`RANGES`): start [0.75, 0.95] m, angle [-25, 25] deg, spacing [0.012, 0.030] m;
curvilinear amplitude [0.03, 0.12] m and wave [0.25, 0.60]; linear walls have amplitude = 0 and
wave = 0 exactly. Why these bounds: the largest curvature A (2 pi w / L0)^2 = 0.76 1/m stays
below the no-overlap bound g / (w_half (l + g)) = 0.88 1/m at the smallest gap (the inner corners
of neighbouring bricks would touch above it), and every brick centre stays within about 1.55 m
of the base axis, inside the IRB2600's reach with the tool pointing down at floor level.

`angle` is in degrees everywhere a design is stored or passed as a 5-vector (`Design.params`,
JSON, `brick_targets_jax`); `normalize_params` maps the 5-vector to [-1, 1] for the policy state
(amplitude and wave over [0, max], so a linear wall reads -1 there).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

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
