"""The "Current figures" tables of benchmarks/RESULTS.md, generated from
benchmarks/current_figures.json.

    python benchmarks/results_table.py           # print the generated block
    python benchmarks/results_table.py --write   # replace it in RESULTS.md, between the markers
    python benchmarks/results_table.py --check   # exit 1 if RESULTS.md's block differs

Each entry of the list names its row's date, card, commit and command. A placement row either
reads its figures from an `eval.py` report.json in the repository (`report`, `fields`: which of
the report's keys to print) or gives them as text with a `source` (the RESULTS.md section, or the
file, that holds them: figures measured on machines whose reports are not in the repository).
Other rows (speed, the test suite) are text with a source. Nothing here imports jax.
"""

from __future__ import annotations

import argparse
import difflib
import json
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ENTRIES = ROOT / "benchmarks" / "current_figures.json"
RESULTS = ROOT / "benchmarks" / "RESULTS.md"
START = "<!-- current-figures:start -->"
END = "<!-- current-figures:end -->"
MAX_ROWS = 20
MAX_ROW_CHARS = 200
WIDTH = 100  # the prose around the tables, wrapped as the rest of RESULTS.md

PLACEMENT_COLUMNS = ("success", "strict (SE)", "settled strict (SE)", "median")
# a report key -> (the column it fills, how it is written); "+se" after a rate adds its SE
FIELDS = {
    "success_rate": ("success", "pct"),
    "success_rate_strict": ("strict (SE)", "pct"),
    "settled_success_rate_strict": ("settled strict (SE)", "pct"),
    "position_error_m.median": ("median", "mm"),
    "orientation_error_deg.median": ("median", "deg"),
}
LITERAL_KEYS = {"success": "success", "strict": "strict (SE)",
                "settled": "settled strict (SE)", "median": "median"}
TAIL = ("date", "card", "commit", "command")


def lookup(report: dict, dotted: str):
    value = report
    for part in dotted.split("."):
        value = value[part]
    return value


def write_value(value: float, how: str) -> str:
    if how == "pct":
        return f"{100 * value:.1f}%"
    if how == "mm":
        return f"{1000 * value:.2f} mm"
    if how == "deg":
        return f"{value:.2f} deg"
    raise ValueError(f"unknown format {how!r}")


def report_cells(entry: dict, root: Path) -> dict[str, str]:
    """The placement cells of an entry that reads a report.json."""
    path = root / entry["report"]
    report = json.loads(path.read_text())
    for key, want in entry.get("expect", {}).items():
        if report.get(key) != want:
            raise ValueError(f"{entry['report']}: {key} is {report.get(key)!r}, the entry "
                             f"expects {want!r}")
    cells: dict[str, list[str]] = {}
    for field in entry["fields"]:
        key, se = (field[: -len("+se")], True) if field.endswith("+se") else (field, False)
        if key not in FIELDS:
            raise ValueError(f"{entry['report']}: no column for field {key!r}")
        column, how = FIELDS[key]
        text = write_value(lookup(report, key), how)
        if se:
            text += f" ({100 * report['standard_error'][key]:.2f})"
        cells.setdefault(column, []).append(text)
    return {column: " / ".join(parts) for column, parts in cells.items()}


def check_cell(text: str, where: str) -> str:
    if "|" in text.replace("\\|", "") or "\n" in text:
        raise ValueError(f"{where}: a cell may hold no '|' nor a line break: {text!r}")
    return text


def row(cells: list[str], where: str) -> str:
    return "|" + "|".join(f" {check_cell(c, where)} " if c else " " for c in cells) + "|"


def prose(text: str) -> str:
    return textwrap.fill(text, WIDTH, break_long_words=False, break_on_hyphens=False)


def source_of(entry: dict) -> str:
    if "report" in entry:
        return f"`{entry['report']}`"
    if not entry.get("source"):
        raise ValueError(f"{entry['what']!r}: a row without a report names its source")
    return entry["source"]


def generate(entries: dict, root: Path = ROOT) -> str:
    """The markdown block between the markers: the two tables, the sources, the list of what is
    not yet measured."""
    lines = [START, "", prose(entries["placement_intro"]), ""]
    head = ["#", "what", *PLACEMENT_COLUMNS, *TAIL]
    lines += [row(head, "head"), "|---:|---|" + "---:|" * len(PLACEMENT_COLUMNS) + "---|" * 4]
    sources: dict[str, list[int]] = {}
    n = 0
    for entry in entries["placement"]:
        n += 1
        where = f"row {n} ({entry['what']})"
        cells = report_cells(entry, root) if "report" in entry else {
            column: entry[key] for key, column in LITERAL_KEYS.items() if key in entry}
        lines.append(row([str(n), entry["what"], *(cells.get(c, "") for c in PLACEMENT_COLUMNS),
                          *(entry[k] for k in TAIL)], where))
        sources.setdefault(source_of(entry), []).append(n)
    lines += ["", prose(entries["other_intro"]), "",
              row(["#", "what", "figure", *TAIL], "head"), "|---:|---|---|" + "---|" * 4]
    for entry in entries["other"]:
        n += 1
        lines.append(row([str(n), entry["what"], entry["figure"], *(entry[k] for k in TAIL)],
                         f"row {n} ({entry['what']})"))
        sources.setdefault(source_of(entry), []).append(n)
    said = "; ".join(f"{', '.join(map(str, rows))}: {where}" for where, rows in sources.items())
    lines += ["", prose(f"Where each row's figures are, by row: {said}."), "",
              prose("Not yet measured: " + "; ".join(entries["not_measured"]) + "."), "", END]
    return "\n".join(lines)


def rows_of(block: str) -> list[str]:
    """The table rows of a generated block (no heads, no separators)."""
    out = []
    for line in block.splitlines():
        if line.startswith("| ") and not line.startswith(("| # |", "|---")):
            out.append(line)
    return out


def split_results(text: str) -> tuple[str, str, str]:
    """RESULTS.md's text before the block, the block (markers included) and after it."""
    if text.count(START) != 1 or text.count(END) != 1:
        raise ValueError(f"RESULTS.md needs one {START} and one {END}")
    head, rest = text.split(START)
    block, tail = rest.split(END)
    return head, START + block + END, tail


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    what = p.add_mutually_exclusive_group()
    what.add_argument("--write", action="store_true", help="replace the block in RESULTS.md")
    what.add_argument("--check", action="store_true",
                      help="exit 1 when RESULTS.md's block is not what the entries generate")
    p.add_argument("--entries", type=Path, default=ENTRIES)
    p.add_argument("--results", type=Path, default=RESULTS)
    args = p.parse_args(argv)
    block = generate(json.loads(args.entries.read_text()))
    rows = rows_of(block)
    if len(rows) > MAX_ROWS:
        raise SystemExit(f"{len(rows)} rows: at most {MAX_ROWS}")
    long = [f"{len(line)} characters: {line}" for line in rows if len(line) > MAX_ROW_CHARS]
    if long:
        raise SystemExit(f"rows of more than {MAX_ROW_CHARS} characters:\n" + "\n".join(long))
    if not (args.write or args.check):
        print(block)
        return 0
    head, old, tail = split_results(args.results.read_text())
    if args.write:
        args.results.write_text(head + block + tail)
        return 0
    if old != block:
        sys.stdout.writelines(difflib.unified_diff(
            old.splitlines(True), block.splitlines(True), "RESULTS.md", "generated"))
        print(f"\n{args.results} is out of date: python benchmarks/results_table.py --write")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
