"""What the throughput scripts share: the device line they print, and the sweep over world
counts and variants that keeps going when one size fails (an out-of-memory is a result)."""

from __future__ import annotations

import json
import platform
from collections.abc import Callable, Iterable

import jax
import mujoco


def device_header() -> str:
    dev = jax.devices()[0]
    return (f"device: {dev.device_kind} ({dev.platform}), jax {jax.__version__}, "
            f"mujoco {mujoco.__version__}, python {platform.python_version()}")


def run_variants(worlds: Iterable[int], variants: Iterable[str],
                 measure: Callable[[int, str], dict],
                 skip: Callable[[int, str], bool] = lambda n, v: False) -> list[dict]:
    """`measure(n_worlds, variant)` for every pair, each row printed as JSON when it is done; a
    pair that raises becomes a row with its error's first line."""
    variants = list(variants)
    rows = []
    for n in worlds:
        for variant in variants:
            if skip(n, variant):
                continue
            try:
                row = measure(n, variant)
            except Exception as exc:  # noqa: BLE001 - a failure at a size is a result
                row = {"worlds": n, "variant": variant, "error": str(exc).splitlines()[0][:160]}
            rows.append(row)
            print(json.dumps(row), flush=True)
    return rows


def print_table(header: str, rows: list[dict], columns: list[tuple[str, Callable[[dict], str]]]):
    """The rows as a Markdown table after the device line: `columns` are (title, cell) with
    `cell(row) -> str`; the first two columns are always worlds and variant (left-aligned
    variant, the rest right-aligned), and a failed row shows its error instead of cells."""
    print(f"\n{header}")
    print("| worlds | variant | " + " | ".join(title for title, _ in columns) + " |")
    print("|---:|---|" + "---:|" * len(columns))
    for r in rows:
        cells = ([r["error"]] + [""] * (len(columns) - 1) if "error" in r
                 else [cell(r) for _, cell in columns])
        print(f"| {r['worlds']} | {r['variant']} | " + " | ".join(cells) + " |")
