"""Render the fault-injection table of docs/reliability.md from a ``pytest --fault-report`` summary.

    python scripts/fault_table.py SUMMARY.json                              # print the block
    python scripts/fault_table.py SUMMARY.json --update docs/reliability.md # replace it between the markers

The summary is what the fault tests recorded (tests/faults.py: per row, the cases tried and those
whose assertions held); nothing in the table is typed by hand. ``make fault-report`` runs the fault
tests with ``--fault-report docs/fault-report.json`` and then this with ``--update``;
tests/test_fault_report.py checks that the committed table is the rendering of the committed summary.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

BEGIN = "<!-- fault-report:begin (make fault-report; scripts/fault_table.py) -->"
END = "<!-- fault-report:end -->"


def _cell(text: str) -> str:
    return " ".join(str(text).split()).replace("|", "\\|")


def _tests(names: list[str]) -> str:
    """The test files a row's cases came from (``tests/test_x.py::test_y[...]`` -> ``test_x.py``)."""
    out: list[str] = []
    for name in names:
        file = name.split("::")[0].rsplit("/", 1)[-1]
        if file not in out:
            out.append(file)
    return ", ".join(f"`{f}`" for f in out)


def render(summary: dict) -> str:
    """The block (markers included) of the table of ``summary``."""
    rows = summary["rows"]
    modified = summary.get("modified") or []
    where = f"commit `{summary['commit']}`" + (f" with {len(modified)} modified file(s) ({', '.join(modified)})" if modified else "")
    lines = [BEGIN, "",
             f"Regenerated {summary['date']} at {where}, on {summary['machine']}, Python {summary['python']}, "
             f"torch {summary['torch']}, by `make fault-report`, which runs", "",
             f"    {summary['command']}", "",
             f"(exit status {summary['exit_status']}; {summary['tests_failed']} test(s) failed). A case is *handled* when "
             "the test's own assertions of the correct behaviour held for it; a case not handled fails its test.", "",
             "| kind | fault | tried | handled | handled means | tests |", "|---|---|---:|---:|---|---|"]
    for row in rows:
        tried, handled = row["tried"], row["handled"]
        counts = ("not run", "-") if tried == 0 else (str(tried), str(handled) if handled == tried else f"**{handled}**")
        lines.append(f"| {row['group']} | {_cell(row['fault'])} | {counts[0]} | {counts[1]} | {_cell(row['check'])} | "
                     f"{_tests(row['tests'])} |")
    total, handled = sum(r["tried"] for r in rows), sum(r["handled"] for r in rows)
    lines += ["", f"In all: {total} cases tried, {handled} handled."]
    unrun = [r["row"] for r in rows if r["tried"] == 0]
    if unrun:
        lines.append(f"Not run in this session: {', '.join(unrun)}.")
    failures = [f for r in rows for f in r["failures"]]
    if failures:
        lines += ["", f"Not handled ({len(failures)}):", ""] + [f"- {_cell(f)}" for f in failures[:50]]
    return "\n".join(lines + ["", END])


def update(doc: Path, block: str) -> None:
    """Replace the text between ``BEGIN`` and ``END`` (markers included) in ``doc`` with ``block``."""
    text = doc.read_text()
    start = text.find(BEGIN)
    end = text.find(END, start)
    if start < 0 or end < 0:
        raise ValueError(f"{doc} has no block between {BEGIN} and {END}; add the two marker lines where the table belongs")
    doc.write_text(text[:start] + block + text[end + len(END):])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python scripts/fault_table.py", description=__doc__.splitlines()[0])
    parser.add_argument("summary", help="the JSON that pytest --fault-report PATH wrote")
    parser.add_argument("--update", metavar="DOC", help="replace the table between the markers in DOC (docs/reliability.md)")
    args = parser.parse_args(argv)
    try:
        block = render(json.loads(Path(args.summary).read_text()))
        if args.update:
            update(Path(args.update), block)
            print(f"wrote the fault-injection table into {args.update}")
        else:
            print(block)
    except (OSError, ValueError, KeyError) as err:
        print(f"python scripts/fault_table.py: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
