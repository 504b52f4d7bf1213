"""One markdown table of `eval.py` reports, a row per policy, each set against the first row:
success, strict and settled strict with their standard errors, placed and dropped, the median
position / angle error and the training time from the run's metrics.csv.

    python benchmarks/lever_table.py "cpu preset=runs/cpu" "no decay=runs/levers/no_decay" ...

A path is a run directory (its eval/report.json, or eval_sac/ with --sac) or a report.json.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

RATES = (("success_rate", "success"), ("success_rate_strict", "strict"),
         ("settled_success_rate_strict", "settled strict"))


def report_of(path: Path, sac: bool) -> tuple[dict, Path | None]:
    """(report, run directory or None) of a run directory or a report.json."""
    if path.suffix == ".json":
        return json.loads(path.read_text()), None
    for name in (("eval_sac", "eval") if sac else ("eval",)):
        if (path / name / "report.json").exists():
            return json.loads((path / name / "report.json").read_text()), path
    raise FileNotFoundError(f"no eval report in {path}: run `python eval.py --checkpoint {path} "
                            "--unseen 200` first")


def training_minutes(run_dir: Path | None, sac: bool) -> float:
    """The last wall_s of the run's metrics csv, in minutes (NaN when there is none)."""
    if run_dir is None:
        return math.nan
    config = run_dir / "config.json"
    if not sac and config.exists():  # a policy taken from a checkpoint (diagnose/policy_at_step.py)
        at = json.loads(config.read_text()).get("dagger", {}).get("checkpoint_of")
        if at:
            return float(at["wall_s"]) / 60
    path = run_dir / ("metrics_sac.csv" if sac else "metrics.csv")
    if not path.exists():
        return math.nan
    with path.open() as f:
        rows = list(csv.DictReader(f))
    return float(rows[-1]["wall_s"]) / 60 if rows else math.nan


def versus(r: dict, base: dict, key: str) -> float:
    """(r - base) over their unpaired standard error, for rate `key`."""
    se = math.hypot(r["standard_error"][key], base["standard_error"][key])
    return (r[key] - base[key]) / se if se > 0 else math.nan


def table(rows: list[tuple[str, dict, float]]) -> str:
    head = ["policy", "train min", *(f"{n} (SE)" for _, n in RATES), "strict vs row 1",
            "settled strict vs row 1", "placed", "dropped", "median error", "episodes"]
    lines = ["| " + " | ".join(head) + " |", "|---|" + "---:|" * (len(head) - 1)]
    base = rows[0][1]
    for label, r, minutes in rows:
        cells = [label, "-" if math.isnan(minutes) else f"{minutes:.1f}"]
        cells += [f"{100 * r[k]:.1f}% ({100 * r['standard_error'][k]:.2f})" for k, _ in RATES]
        cells += [f"{versus(r, base, k):+.1f} SE" if r is not base else ""
                  for k in ("success_rate_strict", "settled_success_rate_strict")]
        cells += [f"{100 * r.get('settled_placed_rate', math.nan):.1f}%",
                  f"{100 * r.get('dropped_rate', math.nan):.1f}%",
                  f"{1000 * r['position_error_m']['median']:.2f} mm / "
                  f"{r['orientation_error_deg']['median']:.2f} deg",
                  f"{r['n_episodes']:,}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("rows", nargs="+", metavar="LABEL=PATH")
    p.add_argument("--sac", action="store_true", help="prefer each run's eval_sac report")
    args = p.parse_args(argv)
    rows = []
    for item in args.rows:
        label, sep, path = item.rpartition("=")
        if not sep:
            print(f"error: {item!r} is not LABEL=PATH", file=sys.stderr)
            return 2
        try:
            report, run_dir = report_of(Path(path), args.sac)
        except FileNotFoundError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        rows.append((label, report, training_minutes(run_dir, args.sac)))
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
