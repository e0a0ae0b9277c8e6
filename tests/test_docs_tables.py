"""The result tables in README.md and the docs are what benchmarks/tables.py writes from the
stored results (docs/results/*.json): no number in them is typed by hand."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import tables  # noqa: E402


def test_every_generated_table_equals_the_stored_results():
    found = 0
    for path in tables.FILES:
        text = path.read_text(encoding="utf-8")
        for name in tables.TABLES:
            for match in tables.block(name).finditer(text):
                found += 1
                assert match[2] == tables.generated(name), \
                    f"{path.name}: the {name} table differs from docs/results/{name}.json " \
                    f"(run benchmarks/tables.py)"
    assert found >= 2


def test_the_documentation_site_builds_strict(tmp_path):
    """`make docs`: MkDocs with the API reference from the docstrings, every warning an error
    (a broken link, a docstring parameter that is not in the signature)."""
    import os
    import subprocess
    root = Path(__file__).resolve().parents[1]
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir",
                           str(tmp_path / "site")], cwd=root, capture_output=True, text=True,
                          timeout=300, env=os.environ | {"NO_MKDOCS_2_WARNING": "1"})
    assert done.returncode == 0, done.stdout + done.stderr
    assert (tmp_path / "site" / "api" / "index.html").is_file()
