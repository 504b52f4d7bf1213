"""Presets with flag overrides: the one way a phase's frozen config is built from the CLI."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, TypeVar

C = TypeVar("C")


def from_preset(presets: Mapping[str, C], preset: str, overrides: Mapping[str, Any],
                label: str) -> C:
    """`presets[preset]` with the non-None `overrides` replaced (validated by the config's own
    `__post_init__`); an unknown preset or field name is a ValueError naming it."""
    if preset not in presets:
        raise ValueError(f"unknown preset {preset!r}: choose one of {sorted(presets)}")
    base = presets[preset]
    known = {f.name for f in dataclasses.fields(base)}
    if unknown := sorted(set(overrides) - known):
        raise ValueError(f"unknown {label} setting(s) {unknown}")
    return dataclasses.replace(base, **{k: v for k, v in overrides.items() if v is not None})
