"""Every notebook in notebooks/ runs top to bottom in a real Jupyter kernel, in fast mode and in
full mode (issue 10 item 2), and is committed with its outputs cleared.

The kernel is the ``python3`` kernelspec; jupyter_client launches its ``python`` with
``sys.executable``, i.e. this virtual environment's interpreter, and each run checks that
the kernel imported the same pvtol_design as the tests. Fast mode (``PVTOL_FAST=1``) makes
the notebooks shorten their simulations (Algorithms 2 and 3: 120 s instead of 1000 and
1500 s) and skip numba's compile; ``MPLBACKEND=Agg`` keeps matplotlib headless.
"""

from __future__ import annotations

import copy
import os
import sys
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

import pvtol_design  # noqa: E402

NOTEBOOKS_DIR = Path(__file__).resolve().parent.parent / "notebooks"
NOTEBOOKS = sorted(NOTEBOOKS_DIR.glob("*.ipynb"))
EXPECTED = [
    "01_model.ipynb",
    "02_gain_design.ipynb",
    "03_algorithms_compared.ipynb",
    "04_actuator_limits.ipynb",
    "05_tracking.ipynb",
    "06_interactive_design.ipynb",
    "07_open_air.ipynb",
    "08_mpc.ipynb",
]
CELL_TIMEOUT = 300  # seconds per cell

# jupyter_client/nbclient on this stack emit no warnings in the test process as of
# jupyter_client 8.10, nbclient 0.11, pyzmq 27; the one known-harmless one of older
# jupyter_core versions (the platformdirs migration notice) is filtered here, by message, so
# that anything else still fails under `filterwarnings = error`.
HARMLESS_WARNINGS = [
    "ignore:Jupyter is migrating its paths to use standard platformdirs:DeprecationWarning",
]

_WHICH_PYTHON = "import sys, pvtol_design\nprint(sys.executable)\nprint(pvtol_design.__file__)"


def test_every_notebook_is_there():
    assert [p.name for p in NOTEBOOKS] == EXPECTED


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_is_committed_with_outputs_cleared(path):
    book = nbformat.read(path, as_version=4)
    nbformat.validate(book)
    code = [cell for cell in book.cells if cell.cell_type == "code"]
    assert code, f"{path.name} has no code cells"
    for index, cell in enumerate(code):
        assert cell.outputs == [], f"{path.name}: code cell {index} has outputs"
        assert cell.execution_count is None, f"{path.name}: code cell {index} has an execution count"
    assert book.metadata["kernelspec"]["name"] == "python3"
    assert any("PVTOL_FAST" in cell.source for cell in code), f"{path.name} ignores PVTOL_FAST"


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["fast", "full"])
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
@pytest.mark.filterwarnings(*HARMLESS_WARNINGS)
def test_notebook_runs_in_a_jupyter_kernel(path, mode, monkeypatch):
    """Fast mode (shortened runs) and full mode (the paper's durations, as a reader runs it)."""
    if mode == "fast":
        monkeypatch.setenv("PVTOL_FAST", "1")
    else:
        monkeypatch.delenv("PVTOL_FAST", raising=False)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    # the kernel imports the same pvtol_design as this test process (the checkout under
    # test, also when the package is installed non-editable into the environment)
    package_root = str(Path(pvtol_design.__file__).resolve().parent.parent)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [package_root, os.environ.get("PYTHONPATH")])))
    book = copy.deepcopy(nbformat.read(path, as_version=4))
    book.cells.append(nbformat.v4.new_code_cell(_WHICH_PYTHON))
    client = nbclient.NotebookClient(
        book,
        kernel_name="python3",
        timeout=CELL_TIMEOUT,
        allow_errors=False,
        resources={"metadata": {"path": str(NOTEBOOKS_DIR)}},
    )
    client.execute()  # raises CellExecutionError, naming the cell, on any error

    for cell in book.cells:
        if cell.cell_type == "code":
            assert not [out for out in cell.outputs if out.output_type == "error"]
    which = "".join(out.get("text", "") for out in book.cells[-1].outputs).split()
    assert which == [sys.executable, pvtol_design.__file__], (
        "the notebook kernel did not run this environment's python and package"
    )
