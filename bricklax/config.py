"""One configuration tree: frozen dataclasses nested (a phase's config holds its EnvConfig), a
preset per use, and dotted-key overrides from the command line (`env.wall_contacts=rigid`).

`from_preset(presets, "gpu", {"batch_size": "256", "env.substeps": 4}, "DAgger")` is the one way
a phase's config is built from flags: each key names a leaf by its path, a string value is read
as the leaf's type (int, float, bool, str), and the config's own `__post_init__` validates the
result. `to_dict` / `from_dict` write and read the tree as JSON (a run directory's config.json).
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import json
import typing
from collections.abc import Mapping
from typing import Any, TypeVar

C = TypeVar("C")
_TRUE, _FALSE = ("true", "1", "yes", "on"), ("false", "0", "no", "off")


@functools.cache
def _field_types(cls) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def _is_config(tp) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def parse_value(text: str, tp, key: str):
    """`text` read as a leaf of type `tp` (int, float, bool or str); a ValueError naming `key`."""
    if tp is bool:
        low = text.strip().lower()
        if low in _TRUE or low in _FALSE:
            return low in _TRUE
    elif tp is int:
        try:
            return int(text)
        except ValueError:
            pass
    elif tp is float:
        try:
            return float(text)
        except ValueError:
            pass
    elif tp is str:
        return text
    else:
        raise ValueError(f"{key} cannot be set from the command line (type {tp})")
    article = "an" if tp.__name__[0] in "aeiou" else "a"
    raise ValueError(f"{key}={text!r} is not {article} {tp.__name__}")


def leaf_keys(cls, prefix: str = "") -> list[str]:
    """Every dotted leaf key of the config class `cls` (nested configs expanded)."""
    keys = []
    for name, tp in _field_types(cls).items():
        keys += leaf_keys(tp, f"{prefix}{name}.") if _is_config(tp) else [f"{prefix}{name}"]
    return keys


def override(cfg: C, overrides: Mapping[str, Any], label: str = "") -> C:
    """`cfg` with the dotted `overrides` replaced (None values skipped, strings read as the
    leaf's type); an unknown key is a ValueError naming it (and the closest known keys).
    Validation is the configs' own `__post_init__`."""
    given = {k: v for k, v in overrides.items() if v is not None}
    known = leaf_keys(type(cfg))
    if unknown := sorted(set(given) - set(known)):
        close = sorted({m for k in unknown for m in difflib.get_close_matches(k, known, 3)})
        hint = f"did you mean {', '.join(close)}?" if close else f"the keys: {', '.join(known)}"
        raise ValueError(f"unknown {label or type(cfg).__name__} setting(s) {unknown}: {hint}")
    return _apply(cfg, given, "")


def _apply(cfg: C, overrides: Mapping[str, Any], prefix: str) -> C:
    types = _field_types(type(cfg))
    nested: dict[str, dict[str, Any]] = {}
    direct: dict[str, Any] = {}
    for key, value in overrides.items():
        head, _, rest = key.partition(".")
        if rest:
            nested.setdefault(head, {})[rest] = value
        else:
            if isinstance(value, str):
                value = parse_value(value, types[head], prefix + key)
            direct[head] = value
    for head, sub in nested.items():
        direct[head] = _apply(getattr(cfg, head), sub, f"{prefix}{head}.")
    return dataclasses.replace(cfg, **direct) if direct else cfg


def from_preset(presets: Mapping[str, C], preset: str, overrides: Mapping[str, Any],
                label: str) -> C:
    """`presets[preset]` with the dotted `overrides` replaced (`override`); an unknown preset
    or key is a ValueError naming it."""
    if preset not in presets:
        raise ValueError(f"unknown preset {preset!r}: choose one of {sorted(presets)}")
    return override(presets[preset], overrides, label)


def parse_assignments(pairs) -> dict[str, str]:
    """`["env.substeps=4", "batch_size=256"]` -> {"env.substeps": "4", "batch_size": "256"}."""
    out = {}
    for pair in pairs or ():
        key, sep, value = pair.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--set {pair!r}: write KEY=VALUE, e.g. --set env.substeps=4")
        out[key.strip()] = value.strip()
    return out


def to_dict(cfg) -> dict:
    """The config tree as nested dicts (JSON-ready)."""
    return dataclasses.asdict(cfg)


def from_dict(cls: type[C], data: Mapping[str, Any], label: str = "") -> C:
    """The config `cls` rebuilt from `to_dict`'s output; keys it does not know are ignored
    (a run directory's extra entries), missing ones take the class's defaults."""
    kwargs = {}
    for name, tp in _field_types(cls).items():
        if name not in data:
            continue
        value = data[name]
        kwargs[name] = from_dict(tp, value, label) if _is_config(tp) else value
    return cls(**kwargs)


def describe(cfg) -> str:
    """The config tree as one JSON line (a run's first log line)."""
    return json.dumps(to_dict(cfg))
