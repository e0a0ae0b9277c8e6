"""The tutorials run top to bottom (executed with nbclient in a scratch folder), every plotting
cell draws a figure, and no cell writes to stderr."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
from execute import EXAMPLES, execute  # noqa: E402


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(p.name for p in EXAMPLES.glob("*.ipynb")))
def test_notebook_runs_and_draws(name, tmp_path):
    notebook = execute(EXAMPLES / name, tmp_path)
    for index, cell in enumerate(notebook.cells):
        if cell.cell_type != "code":
            continue
        outputs = cell.get("outputs", [])
        stderr = [o.get("text", "") for o in outputs if o.get("name") == "stderr"]
        assert not stderr, f"{name} cell {index} wrote to stderr: {stderr}"
        if "plt.show()" in cell.source:
            assert any("image/png" in o.get("data", {}) for o in outputs), \
                f"{name} cell {index} draws but produced no image"
    assert not list(EXAMPLES.glob("*.npz")), "a tutorial wrote into examples/"
