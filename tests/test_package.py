"""The package's shape: the library never imports its test code (sdn_drake.testing)."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "sdn_drake"


def test_the_library_never_imports_its_test_code():
    found = []
    for path in PACKAGE.rglob("*.py"):
        if path.parent.name == "testing":
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            if isinstance(node, ast.ImportFrom) and node.module == "sdn_drake":
                names += [f"sdn_drake.{a.name}" for a in node.names]
            found += [f"{path.relative_to(PACKAGE)}: {n}" for n in names
                      if n == "sdn_drake.testing" or n.startswith("sdn_drake.testing.")]
    assert found == []
