"""Writes the generated result tables into README.md and the docs from the stored results.

A generated table sits between ``<!-- NAME table: generated, do not edit -->`` and
``<!-- end of NAME table -->``; its rows come from ``docs/results/NAME.json`` (a benchmark's
``results.json``: the rows, and the command, machine and versions that made them), formatted
by that benchmark's ``table``. After a benchmark run, copy its ``results.json`` there and run

    .venv/bin/python benchmarks/tables.py

``tests/test_docs_tables.py`` checks that every table in the files equals what this writes.
"""

import json
import re
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import identify_systems  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
FILES = [ROOT / "README.md", ROOT / "docs" / "identify.md"]
TABLES = {"identify_systems": identify_systems.table}
"""Each generated table's name: the function that formats its stored rows."""


def block(name: str) -> re.Pattern:
    return re.compile(rf"(<!-- {name} table: generated, do not edit -->\n)(.*?)"
                      rf"(<!-- end of {name} table -->)", re.S)


def generated(name: str) -> str:
    """The table NAME from ``docs/results/NAME.json``, with a line saying what made it."""
    stored = json.loads((RESULTS / f"{name}.json").read_text(encoding="utf-8"))
    made = stored["provenance"]
    return (TABLES[name](stored["rows"]) + f"\n`{made['command']}` on {made['machine']}, "
            f"sdn-drake {made['sdn_drake']} (commit {made['commit']}), drake {made['drake']}, "
            f"torch {made['torch']}.\n")


def filled(text: str) -> str:
    """``text`` with every generated table it holds written from the stored results."""
    for name in TABLES:
        text = block(name).sub(lambda m, name=name: m[1] + generated(name) + m[3], text)
    return text


def main() -> int:
    for path in FILES:
        text = path.read_text(encoding="utf-8")
        path.write_text(filled(text), encoding="utf-8")
        print(f"wrote the tables of {path.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
