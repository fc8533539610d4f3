"""The fault-injection table of docs/reliability.md: regenerated from what the fault tests recorded
(``make fault-report``), never typed; the recorder counts a case that fails as tried and not
handled, and fails its test."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

import faults

ROOT = Path(__file__).resolve().parents[1]
SUMMARY, DOC = ROOT / "docs" / "fault-report.json", ROOT / "docs" / "reliability.md"


def _table():
    spec = importlib.util.spec_from_file_location("fault_table", ROOT / "scripts" / "fault_table.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_committed_table_is_the_rendering_of_the_committed_summary():
    table = _table()
    summary = json.loads(SUMMARY.read_text())
    text = DOC.read_text()
    start, end = text.index(table.BEGIN), text.index(table.END) + len(table.END)
    assert text[start:end] == table.render(summary), "docs/reliability.md's table was edited by hand: run make fault-report"
    # the summary is of the rows the tests record now, with their texts, and every row was run
    assert [(r["row"], r["fault"], r["check"]) for r in summary["rows"]] == [(k, r.fault, r.check) for k, r in faults.ROWS.items()]
    assert [r["row"] for r in summary["rows"] if r["tried"] == 0] == []


def test_update_replaces_only_the_block_and_refuses_a_document_without_markers(tmp_path, capsys):
    table = _table()
    recorder = faults.Recorder()
    recorder.add("umask", "tests/test_x.py::test_y", True)
    recorder.add("umask", "tests/test_x.py::test_z", False, "AssertionError")
    summary = recorder.summary({"date": "today", "commit": "abc", "modified": [], "machine": "m", "python": "3",
                                "torch": "2", "command": "python -m pytest", "exit_status": 1, "tests_failed": 1})
    block = table.render(summary)
    assert "| other | umask 027 over every file of a run | 2 | **1** |" in block and "Not handled (1):" in block
    assert "Not run in this session: " in block and "In all: 2 cases tried, 1 handled." in block
    (tmp_path / "summary.json").write_text(json.dumps(summary))
    doc = tmp_path / "doc.md"
    doc.write_text(f"# Title\n\nbefore\n\n{table.BEGIN}\nold table\n{table.END}\n\nafter\n")
    assert table.main([str(tmp_path / "summary.json"), "--update", str(doc)]) == 0
    assert doc.read_text() == f"# Title\n\nbefore\n\n{table.render(summary)}\n\nafter\n"
    doc.write_text("# no markers\n")
    assert table.main([str(tmp_path / "summary.json"), "--update", str(doc)]) == 2
    assert "has no block between" in capsys.readouterr().err and doc.read_text() == "# no markers\n"


def test_a_failed_case_is_tried_not_handled_and_fails_its_test(tmp_path):
    """The recorder end to end (tests/conftest.py as a plugin of a pytest run of its own): a marked test
    that fails, and a case of the fixture that fails, are counted tried and not handled, the other
    cases of that test still run, and both tests fail."""
    (tmp_path / "test_recorded.py").write_text(
        "import pytest\n\n"
        "@pytest.mark.fault('umask')\ndef test_marked_passes():\n    pass\n\n"
        "@pytest.mark.fault('umask')\ndef test_marked_fails():\n    assert 1 == 2\n\n"
        "def test_cases(faults):\n"
        "    with faults.case('fragments', 'one'):\n        assert True\n"
        "    with faults.case('fragments', 'two'):\n        assert 1 == 2, 'the second case'\n"
        "    with faults.case('fragments', 'three'):\n        pass\n")
    report = tmp_path / "report.json"
    result = subprocess.run([sys.executable, "-m", "pytest", "-p", "conftest", "-p", "no:cacheprovider", "-q",
                             "--rootdir", str(tmp_path), str(tmp_path / "test_recorded.py"), "--fault-report", str(report)],
                            cwd=tmp_path, capture_output=True, text=True, timeout=300,
                            env={**__import__("os").environ, "PYTHONPATH": f"{ROOT / 'tests'}:{ROOT}"})
    assert result.returncode == 1, result.stdout[-3000:] + result.stderr[-3000:]
    assert "1 fault case(s) not handled" in result.stdout and "fragments two: AssertionError: the second case" in result.stdout
    rows = {r["row"]: r for r in json.loads(report.read_text())["rows"]}
    assert (rows["umask"]["tried"], rows["umask"]["handled"]) == (2, 1)
    assert (rows["fragments"]["tried"], rows["fragments"]["handled"]) == (3, 2)
    assert len(rows["fragments"]["failures"]) == 1 and "two" in rows["fragments"]["failures"][0]
    assert all(r["tried"] == 0 for key, r in rows.items() if key not in ("umask", "fragments"))


def test_an_unknown_row_is_refused():
    with pytest.raises(KeyError, match="not in tests/faults.py ROWS"):
        with faults.Cases("t", faults.Recorder()).case("no-such-row"):
            pass
