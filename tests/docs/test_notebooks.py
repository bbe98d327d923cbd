"""The tutorials in notebooks/ run top to bottom without errors.

By default each notebook runs with its fits cut to one iteration without restarts (a cell
put before the first one wraps ``torchdrcpi.fit`` and ``experiments.table``): every cell
and every call of the tutorial runs, in about half the time. The committed outputs come
from whole runs (``jupyter nbconvert --to notebook --execute --inplace notebooks/*.ipynb``;
``TORCHDRCPI_TUTORIALS=full`` runs them whole here too).
"""

import os
from pathlib import Path

import nbclient
import nbformat
import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parents[2] / "notebooks").glob("*.ipynb"))

# wraps the two entry points the tutorials fit through; the tutorial's own settings stay,
# these four replace theirs
SHORTER_FITS = """\
import functools as _functools

import torchdrcpi as _torchdrcpi
from torchdrcpi import experiments as _experiments

_CUT = {"max_iterations": 1, "attempts": 1, "restarts": 0, "best_of": 1}
_fit, _table = _torchdrcpi.fit, _experiments.table


@_functools.wraps(_fit)
def _short_fit(*args, **kwargs):
    return _fit(*args, **{**kwargs, **_CUT})


@_functools.wraps(_table)
def _short_table(*args, params=None, **kwargs):
    return _table(*args, params={**(params or {}), **_CUT}, **kwargs)


_torchdrcpi.fit, _experiments.table = _short_fit, _short_table
"""


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_executes(path, tmp_path, monkeypatch):
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(path, as_version=4)
    cells = len(nb.cells)
    if os.environ.get("TORCHDRCPI_TUTORIALS") != "full":
        nb.cells.insert(0, nbformat.v4.new_code_cell(SHORTER_FITS))
    nbclient.NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    ).execute()
    errors = [
        o
        for c in nb.cells
        if c.cell_type == "code"
        for o in c.get("outputs", [])
        if o.get("output_type") == "error"
    ]
    assert not errors
    # every cell of the tutorial ran
    ran = [c for c in nb.cells if c.cell_type == "code" and c.get("execution_count")]
    assert len(ran) == sum(c.cell_type == "code" for c in nb.cells) and len(nb.cells) >= cells
    assert len(NOTEBOOKS) >= 1
