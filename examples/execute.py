"""Executes the tutorials in place so that they are stored with their outputs (``make notebooks``).

Each notebook runs top to bottom in a scratch folder, with the small settings it is written with;
a notebook whose run fails is left as it was.
"""

import os
import sys
import tempfile
from pathlib import Path

import nbformat
from nbclient import NotebookClient

EXAMPLES = Path(__file__).resolve().parent


def execute(path: Path, workdir: Path, timeout: int | None = 900) -> nbformat.NotebookNode:
    """Runs the notebook at ``path`` with ``workdir`` as its current folder and as its
    temporary folder (``TMPDIR``: what a tutorial writes with ``tempfile`` goes when
    ``workdir`` goes); returns it. ``timeout``: seconds a cell may run (None: no limit)."""
    notebook = nbformat.read(path, as_version=4)
    NotebookClient(notebook, timeout=timeout, kernel_name="python3",
                   resources={"metadata": {"path": str(workdir)}}).execute(
        env=dict(os.environ, TMPDIR=str(workdir)))
    return notebook


def main(names: list[str]) -> int:
    paths = [EXAMPLES / n for n in names] if names else sorted(EXAMPLES.glob("*.ipynb"))
    for path in paths:
        with tempfile.TemporaryDirectory() as workdir:
            notebook = execute(path, Path(workdir))
        tmp = path.with_suffix(".ipynb.tmp")
        nbformat.write(notebook, tmp)
        tmp.replace(path)
        print(f"executed {path.name}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
