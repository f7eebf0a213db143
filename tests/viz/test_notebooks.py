"""Every notebook in notebooks/ is stored without outputs and runs top to bottom as a user
opens it: in a Jupyter kernel with matplotlib's inline backend (what ``jupyter lab``
gives), where every cell that draws a figure must show it as an image."""

from __future__ import annotations

import re

import pytest
from tests.paths import NOTEBOOKS
from tests.compiled import compiled

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")
pytest.importorskip("matplotlib_inline")

PATHS = sorted(NOTEBOOKS.glob("*.ipynb"))
#: The inline backend a Jupyter kernel starts with (ipykernel sets it when MPLBACKEND is unset).
INLINE = "module://matplotlib_inline.backend_inline"
#: A cell draws a figure when it makes one with pyplot or calls one of the package's figure
#: functions (they return a Figure, which the inline backend shows as the cell's result).
DRAWS = re.compile(r"plt\.(subplots|figure|plot)\(|\bplot_(sweep|run|network)\(")


def figure_cells(nb) -> list[int]:
    """Indices of the code cells that draw a figure."""
    return [i for i, c in enumerate(nb.cells) if c.cell_type == "code" and DRAWS.search(c.source)]


def shown_images(cell) -> int:
    """How many PNG images a cell's outputs hold (displayed or the cell's result)."""
    return sum(1 for o in cell.get("outputs", []) if "image/png" in o.get("data", {}))


def test_the_notebooks_are_there():
    names = {p.stem for p in PATHS}
    for expected in ("01_model_and_projector", "02_closed_loop", "03_user_assist", "04_subtasks",
                     "05_control_rate", "07_sweeps", "08_gains", "09_contact", "10_teleoperate"):
        assert expected in names


def test_the_figure_cells_are_found():
    """The detector finds the figure cells of the notebooks that draw (so the image check
    below cannot pass by finding none)."""
    counts = {p.stem: len(figure_cells(nbformat.read(p, as_version=4))) for p in PATHS}
    for name in ("02_closed_loop", "07_sweeps", "08_gains", "09_contact"):
        assert counts.get(name, 0) >= 1, counts


@pytest.mark.parametrize("path", PATHS, ids=[p.stem for p in PATHS])
def test_notebook_is_stored_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    for i, cell in enumerate(nb.cells):
        if cell.cell_type == "code":
            assert not cell.get("outputs") and cell.get("execution_count") is None, f"cell {i} has outputs"


@compiled
@pytest.mark.parametrize("path", PATHS, ids=[p.stem for p in PATHS])
def test_notebook_runs_and_shows_its_figures(path, monkeypatch):
    monkeypatch.setenv("MPLBACKEND", INLINE)
    monkeypatch.setenv("BROWSER", "true")   # no browser is opened
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(NOTEBOOKS)}})
    client.execute()   # raises CellExecutionError, naming the cell, on the first error
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "error"]
    assert not errors
    blank = [i for i in figure_cells(nb) if shown_images(nb.cells[i]) == 0]
    assert not blank, f"{path.name}: figure cells {blank} showed no image"
