"""benchmarks/results_table.py: RESULTS.md's current figures are what the entries generate (pure
Python: no jax)."""

import json

import pytest

from benchmarks import results_table as rt


def test_results_md_holds_the_generated_table():
    assert rt.main(["--check"]) == 0  # else: python benchmarks/results_table.py --write


def test_the_table_is_short_and_its_pipes_agree():
    block = rt.generate(json.loads(rt.ENTRIES.read_text()))
    rows = rt.rows_of(block)
    assert 0 < len(rows) <= rt.MAX_ROWS
    assert all(len(line) <= rt.MAX_ROW_CHARS for line in rows)
    tables = [[]]  # runs of table lines; each line has its head's count of cells
    for line in block.splitlines():
        if line.startswith("|"):
            tables[-1].append(line)
        elif tables[-1]:
            tables.append([])
    tables = [t for t in tables if t]
    assert len(tables) == 2
    for table in tables:
        assert table[1].startswith("|---") and len(table) > 2
        assert all(line.count("|") == table[0].count("|") for line in table), table
    numbers = [int(line.split("|")[1]) for line in rows]
    assert numbers == list(range(1, len(rows) + 1))


def test_every_entry_names_where_its_figures_are():
    entries = json.loads(rt.ENTRIES.read_text())
    for entry in entries["placement"] + entries["other"]:
        if "report" in entry:
            assert (rt.ROOT / entry["report"]).is_file(), entry["report"]
        else:
            assert entry.get("source"), entry["what"]
        assert all(entry.get(k) for k in rt.TAIL), entry["what"]
    assert any("report" in e for e in entries["placement"])


def small_entries(report_path: str) -> dict:
    return {
        "placement_intro": "intro", "other_intro": "other", "not_measured": ["x"],
        "placement": [{"what": "p", "report": report_path,
                       "fields": ["success_rate", "success_rate_strict+se",
                                  "position_error_m.median", "orientation_error_deg.median"],
                       "expect": {"split": "test"},
                       "date": "d", "card": "c", "commit": "abc", "command": "`eval.py`"},
                      {"what": "q", "success": "1.0%", "source": "\"S\"",
                       "date": "d", "card": "c", "commit": "abc", "command": "cmd"}],
        "other": [{"what": "o", "figure": "5 k", "source": "\"T\"",
                   "date": "d", "card": "c", "commit": "abc", "command": "cmd"}],
    }


def test_a_report_row_prints_the_fields_asked(tmp_path):
    report = {"split": "test", "success_rate": 0.99972, "success_rate_strict": 0.97194,
              "standard_error": {"success_rate_strict": 0.0027522},
              "position_error_m": {"median": 0.0015637},
              "orientation_error_deg": {"median": 0.2216}}
    (tmp_path / "report.json").write_text(json.dumps(report))
    block = rt.generate(small_entries("report.json"), root=tmp_path)
    rows = rt.rows_of(block)
    assert rows[0] == ("| 1 | p | 100.0% | 97.2% (0.28) | | 1.56 mm / 0.22 deg | d | c | abc "
                       "| `eval.py` |")
    assert rows[1] == "| 2 | q | 1.0% | | | | d | c | abc | cmd |"
    assert rows[2] == "| 3 | o | 5 k | d | c | abc | cmd |"
    assert '1: `report.json`; 2: "S"; 3: "T"' in block
    assert "Not yet measured: x." in block
    report["split"] = "val"
    (tmp_path / "report.json").write_text(json.dumps(report))
    with pytest.raises(ValueError, match="split"):
        rt.generate(small_entries("report.json"), root=tmp_path)


def test_check_fails_on_a_stale_table_and_write_mends_it(tmp_path):
    results = tmp_path / "RESULTS.md"
    text = rt.RESULTS.read_text()
    results.write_text(text.replace(rt.END, "| a stale row |\n" + rt.END))
    assert rt.main(["--check", "--results", str(results)]) == 1
    assert rt.main(["--write", "--results", str(results)]) == 0
    assert results.read_text() == text
    assert rt.main(["--check", "--results", str(results)]) == 0


def test_a_cell_may_not_hold_a_pipe():
    with pytest.raises(ValueError, match="'\\|'"):
        rt.row(["a", "b | c"], "here")
