"""The notebooks run top to bottom (short missions): every code cell is executed in order in
one namespace, with the non-interactive matplotlib backend, in a scratch directory."""

import json
from pathlib import Path

import matplotlib
import pytest

NOTEBOOKS = sorted((Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs(path, tmp_path, monkeypatch):
    matplotlib.use("Agg")
    monkeypatch.setenv("UVMS_NOTEBOOK_DURATION", "0.3")
    monkeypatch.chdir(tmp_path)
    nb = json.loads(path.read_text())
    ns = {"__name__": "__notebook__"}
    cells = [c for c in nb["cells"] if c["cell_type"] == "code"]
    assert cells, f"{path.name} has no code cells"
    for i, cell in enumerate(cells):
        src = "".join(cell["source"])
        exec(compile(src, f"{path.name}[cell {i}]", "exec"), ns)


def test_there_are_notebooks():
    assert NOTEBOOKS
