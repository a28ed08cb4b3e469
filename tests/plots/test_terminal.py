"""Terminal output that fits the terminal: the scenario list, summary tables, 'wrote' lines."""

from __future__ import annotations

import io
import re
from pathlib import Path

import pytest

from aerowrench._term import console, print_scenarios, print_table, wrote_line
from aerowrench.cli import SUMMARY_HEAD, main


def _render(fn, width: int, *args) -> str:
    buf = io.StringIO()
    fn(console(file=buf, width=width), *args)
    return buf.getvalue()


def _flat(text: str) -> str:
    """Text without box-drawing characters, whitespace collapsed: what a reader reads."""
    return " ".join(re.sub(r"[│┃┏┓┗┛┡┩━─┳╇┻└┘┴┬┼]", " ", text).split())


@pytest.fixture(scope="module")
def scenario_rows():
    from aerowrench.experiments.scenarios import list_scenarios, load_scenario

    rows = []
    for p in list_scenarios():
        sc = load_scenario(p)
        rows.append((sc.name, sc.paper, sc.vehicle.preset, f"{sc.sim.duration:g}", sc.description))
    return rows


@pytest.mark.parametrize("width", [80, 100, 120, 200])  # 100: measured fitting, laid out wider
def test_scenario_list_keeps_names_and_descriptions_whole(scenario_rows, width):
    text = _render(print_scenarios, width, scenario_rows)
    lines = text.splitlines()
    assert max(len(line.rstrip()) for line in lines) <= width
    for name, _, _, _, description in scenario_rows:
        # the name whole on one line, never broken
        assert any(re.search(rf"(^|[\s│]){re.escape(name)}([\s│]|$)", line) for line in lines), name
        # the whole description, wrapped at word boundaries only
        assert " ".join(description.split()) in _flat(text), name
    longest = max(len(r[4]) for r in scenario_rows)
    assert longest > 300  # descriptions longer than any terminal line are shown in full


def test_scenario_list_layout_by_width(scenario_rows):
    narrow = _render(print_scenarios, 80, scenario_rows)
    wide = _render(print_scenarios, 200, scenario_rows)
    assert "┃ name" not in narrow  # one block per scenario at 80 columns
    assert "┃ name" in wide and "description" in wide  # a table at 200


def test_cli_list_uses_the_terminal_width(monkeypatch, capsys):
    monkeypatch.setenv("COLUMNS", "80")
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert max(len(line.rstrip()) for line in out.splitlines()) <= 80
    assert "exp3_wind_contact_hover" in out.split()  # 23 characters, not broken at 80 columns


ROWS = [["exp3_wind_contact_hover", "hybrid", "seed", "0.123", "0.00456", "0.0312", "12.3", "0.05",
         "∞", "45.6", "PASS"],
        ["calm_push", "momentum", "seed", "0.1", "0.004", "0.03", "1", "—", "0.1", "40", "FAIL"]]


def test_summary_table_wide_terminal_is_one_table():
    text = _render(print_table, 200, SUMMARY_HEAD, ROWS, "run x")
    lines = [line.rstrip() for line in text.splitlines()]
    assert max(len(line) for line in lines) <= 200
    for row in ROWS:  # one line per run, every cell whole, in order
        line = next(line for line in lines if line.startswith(row[0]))
        assert line.split() == [c for cell in row for c in cell.split()]
    assert any("force RMSE (N)" in line for line in lines)


def test_summary_table_narrow_terminal_is_not_forced_wide():
    text = _render(print_table, 80, SUMMARY_HEAD, ROWS, "run x")
    lines = [line.rstrip() for line in text.splitlines()]
    assert max(len(line) for line in lines) <= 80  # was forced to 160 columns
    for row in ROWS:
        assert row[0] in lines
        for head, cell in zip(SUMMARY_HEAD[1:], row[1:], strict=True):
            assert any(line.split() == head.split() + [cell] for line in lines), (head, cell)


def test_wrote_line_lists_file_names(tmp_path):
    out = tmp_path / "runs" / "exp1"
    files = {"log": out / "log.parquet", "metrics": out / "metrics.json",
             "tracking": out / "tracking.png", "elsewhere": Path("/data/other.csv")}
    line = wrote_line(out, files, width=200)
    assert line == f"wrote {out}/: log.parquet, metrics.json, tracking.png, /data/other.csv"
    wrapped = wrote_line(out, {f"k{i}": out / f"figure_{i:02d}.png" for i in range(12)}, width=40)
    lines = wrapped.splitlines()
    assert len(lines) > 3 and all(len(x) <= max(40, len(f"wrote {out}/:")) for x in lines[1:])
    assert all(f"figure_{i:02d}.png" in wrapped.split() or f"figure_{i:02d}.png," in wrapped.split()
               for i in range(12))
