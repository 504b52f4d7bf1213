"""Designs files: a JSON list of designs, read and written, and the JSON Schema they follow.

A designs file is a list of {"template", "start", "angle" (deg), "spacing", "amplitude",
"wave"} objects (`python -m bricklax.sim.designs sample` writes one, `eval.py --designs` reads
one); `designs_schema` is what `load_designs` checks, as a JSON Schema for other tools.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from bricklax.sim.designs.space import (
    LINEAR_PARAMS,
    PARAM_NAMES,
    PARAM_UNITS,
    RANGES,
    TEMPLATES,
    Design,
)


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
