"""Sampling designs by Latin Hypercube, one hypercube per template.

`sample_designs` draws a Latin Hypercube per template (3-D for linear walls, 5-D for
curvilinear ones), rejects designs failing a `reachable` predicate, redraws the missing ones
from fresh hypercubes, and returns a `Sample` carrying the designs and the rejection count.
With both templates, linear and curvilinear designs alternate (linear first; an odd n gives the
extra one to curvilinear), so any prefix is balanced. The named splits drawn this way (train,
val, test, fresh) are `splits`'s. SciPy is imported only when a hypercube is drawn.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from bricklax.sim.designs.layout import reachable
from bricklax.sim.designs.space import LINEAR_PARAMS, PARAM_NAMES, RANGES, TEMPLATES, Design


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
