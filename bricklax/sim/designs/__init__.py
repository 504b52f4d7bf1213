"""Parametric wall designs: the five design parameters, their sampling, and the brick targets.

Two templates, as in the paper (*linear* and *curvilinear* walls), five numbers a design
(start, angle [deg], spacing, amplitude, wave), drawn by Latin Hypercube Sampling. The modules,
each importing only those above it in this list:

    space      the five parameters, their ranges and units, `Design`, the normalisation
    layout     the brick targets (centres, yaws, quaternions; NumPy and JAX) and the reach check
    sampling   `sample_designs`: one Latin Hypercube per template, unreachable draws redrawn
    splits     the four named splits (train, val, test, fresh), their distances and overlap
    files      designs files: JSON load and save, the JSON Schema
    plots      pictures of designs (matplotlib, imported only when drawing)
    __main__   the command line: python -m bricklax.sim.designs sample|plot|schema

The names most code needs are here as `designs.X` (`from bricklax.sim import designs`); the
splits beyond the training pool and the test split are `designs.splits`'s, the pictures
`designs.plots`'s.
"""

from bricklax.sim.designs.files import designs_schema, load_designs, save_designs
from bricklax.sim.designs.layout import (
    REACH_MAX,
    REACH_MIN,
    SHOULDER,
    WRIST_BEHIND_TOOL0,
    WRIST_REACH,
    brick_arc_lengths,
    brick_layout,
    brick_targets,
    brick_targets_jax,
    brick_yaws,
    max_curvature,
    reach_extents,
    reachable,
    yaw_to_quat,
)
from bricklax.sim.designs.sampling import Sample, sample_designs
from bricklax.sim.designs.space import (
    LINEAR_PARAMS,
    NOMINAL_SPAN,
    NORM_HI,
    NORM_LO,
    PARAM_NAMES,
    PARAM_UNITS,
    RANGES,
    TEMPLATES,
    Design,
    denormalize_params,
    normalize_params,
)
from bricklax.sim.designs.splits import SEED_UNSEEN, training_pool, unseen_split

__all__ = [
    "LINEAR_PARAMS",
    "NOMINAL_SPAN",
    "NORM_HI",
    "NORM_LO",
    "PARAM_NAMES",
    "PARAM_UNITS",
    "RANGES",
    "REACH_MAX",
    "REACH_MIN",
    "SEED_UNSEEN",
    "SHOULDER",
    "TEMPLATES",
    "WRIST_BEHIND_TOOL0",
    "WRIST_REACH",
    "Design",
    "Sample",
    "brick_arc_lengths",
    "brick_layout",
    "brick_targets",
    "brick_targets_jax",
    "brick_yaws",
    "denormalize_params",
    "designs_schema",
    "load_designs",
    "max_curvature",
    "normalize_params",
    "reach_extents",
    "reachable",
    "sample_designs",
    "save_designs",
    "training_pool",
    "unseen_split",
    "yaw_to_quat",
]
