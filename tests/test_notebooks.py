"""The tutorials run top to bottom (executed with nbclient in a scratch folder), every plotting
cell draws a figure, no cell raises a Python warning, and every number their text states is
one that the notebook's own code sets or its run prints.

Nothing here depends on how fast the machine is: cells run without a time limit, and what a
cell writes to stderr fails the test only where it is a Python warning (a progress bar or a
library's notice on a loaded machine does not)."""

import re
import sys
import tempfile
from pathlib import Path

import nbformat
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
from execute import EXAMPLES, execute  # noqa: E402


PYTHON_WARNING = re.compile(r"\b\w*Warning: ")
# A decimal number, or a whole number followed by "%" (the tutorials' results); "section 4.2" is
# a citation of the paper, not a number to check.
STATED_NUMBER = re.compile(r"(?<![\w.])(?<!section )[-−]?\d+\.\d+|(?<![\w.])\d+(?= ?%)")


def unbacked_numbers(notebook) -> list[str]:
    """The numbers that ``notebook``'s markdown states and that neither its code sets nor its
    outputs print ("cell N: 0.25 in '...context...'"): text that could go stale."""
    code = "\n".join(c.source for c in notebook.cells if c.cell_type == "code")
    printed = "\n".join(str(o.get("text", "")) + str(o.get("data", {}).get("text/plain", ""))
                        for c in notebook.cells for o in c.get("outputs", []))
    missing = []
    for index, cell in enumerate(notebook.cells):
        if cell.cell_type != "markdown":
            continue
        for match in STATED_NUMBER.finditer(cell.source):
            number = match.group(0).replace("−", "-")
            if number not in code and number not in printed:
                context = cell.source[max(0, match.start() - 40):match.end() + 20]
                missing.append(f"cell {index}: {number} in {context!r}")
    return missing


def test_the_number_check_finds_a_number_no_cell_backs():
    notebook = nbformat.v4.new_notebook(cells=[
        nbformat.v4.new_markdown_cell("The gain is 0.51 and 40 % saturate (section 4.2)."),
        nbformat.v4.new_code_cell("gain = 0.51", outputs=[nbformat.v4.new_output(
            "stream", name="stdout", text="saturated: 38 %")])])
    # 0.51 is set by the code, 4.2 is a citation, 40 % is printed nowhere (38 % is).
    assert unbacked_numbers(notebook) == ["cell 0: 40 in 'The gain is 0.51 and 40 % saturate "
                                          "(section'"]


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(p.name for p in EXAMPLES.glob("*.ipynb")))
def test_notebook_runs_and_draws(name, tmp_path):
    system_temporary = set(Path(tempfile.gettempdir()).iterdir())
    notebook = execute(EXAMPLES / name, tmp_path, timeout=None)
    left = {p for p in set(Path(tempfile.gettempdir()).iterdir()) - system_temporary
            if "tutorial" in p.name or p.name.startswith("SB3-")}
    assert not left, f"{name} left {sorted(map(str, left))} in the system's temporary folder"
    for index, cell in enumerate(notebook.cells):
        if cell.cell_type != "code":
            continue
        outputs = cell.get("outputs", [])
        stderr = "".join(o.get("text", "") for o in outputs if o.get("name") == "stderr")
        assert not PYTHON_WARNING.search(stderr), f"{name} cell {index} warned: {stderr}"
        if "plt.show()" in cell.source:
            assert any("image/png" in o.get("data", {}) for o in outputs), \
                f"{name} cell {index} draws but produced no image"
    assert not list(EXAMPLES.glob("*.npz")), "a tutorial wrote into examples/"
    assert not unbacked_numbers(notebook), \
        f"{name} states numbers that its code and outputs do not: {unbacked_numbers(notebook)}"
