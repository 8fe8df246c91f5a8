"""Every figure notebook runs end to end at the tiny CI size and writes the figures it declares.

Each ``notebooks/*.ipynb`` is picked up automatically (one test per file) and
executed with nbclient in a ``python3`` kernel; jupyter_client starts that
kernel with this interpreter (``sys.executable``), so the notebooks see the
same venv as the tests. The kernel gets ``RALS_NB_SMALL=1`` (tiny sizes) and
``RALS_NB_OUT`` = a temporary directory; a cell error fails the test. A
notebook declares its outputs in its metadata, ``{"rals": {"figures":
[...png], "data": [...json]}}``; each must be written (see notebooks/README.md).
"""

import json
import os
import time
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOK_DIR = Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
# A guard against a notebook that ignores RALS_NB_SMALL (full size takes many
# minutes); at the tiny size each notebook takes well under a minute on 2 cores.
MAX_SECONDS = 180


def _read(path: Path):
    return nbformat.read(path, as_version=4)


def test_there_are_notebooks():
    assert NOTEBOOKS, f"no notebooks in {NOTEBOOK_DIR}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_is_committed_clean(path):
    """Outputs stripped, a "parameters" cell near the top, declared outputs."""
    nb = _read(path)
    nbformat.validate(nb)
    for i, cell in enumerate(nb.cells):
        if cell.cell_type == "code":
            assert not cell.get("outputs"), f"{path.name}: cell {i} has outputs; strip them before committing"
            assert cell.get("execution_count") is None, f"{path.name}: cell {i} has an execution count"
    tagged = [i for i, c in enumerate(nb.cells) if "parameters" in c.get("metadata", {}).get("tags", [])]
    assert tagged and tagged[0] <= 3, f"{path.name}: needs a code cell tagged 'parameters' among the first cells"
    params = nb.cells[tagged[0]].source
    assert "RALS_NB_SMALL" in params and "RALS_NB_OUT" in params, f"{path.name}: parameters must read RALS_NB_*"
    figures = nb.metadata.get("rals", {}).get("figures", [])
    assert figures and all(f.endswith(".png") for f in figures), f"{path.name}: metadata rals.figures lists no PNG"
    assert any(c.cell_type == "markdown" and "paper" in c.source.lower() for c in nb.cells), (
        f"{path.name}: needs a markdown cell stating the paper's claim"
    )


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_executes_at_tiny_size(path, tmp_path, monkeypatch):
    nb = _read(path)
    out = tmp_path / "out"
    monkeypatch.setenv("RALS_NB_SMALL", "1")
    monkeypatch.setenv("RALS_NB_OUT", str(out))
    # Only the tiny run's compile time matters here, not the speed of the compiled code.
    flags = os.environ.get("XLA_FLAGS", "")
    monkeypatch.setenv("XLA_FLAGS", f"{flags} --xla_backend_optimization_level=0".strip())
    client = nbclient.NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(NOTEBOOK_DIR)}}
    )
    started, t0 = time.time(), time.perf_counter()
    client.execute()  # raises CellExecutionError on any cell error
    seconds = time.perf_counter() - t0
    print(f"{path.name}: {seconds:.1f} s at the tiny size")
    assert seconds < MAX_SECONDS, f"{path.name} took {seconds:.0f} s at the tiny size"

    meta = nb.metadata["rals"]
    for name in meta["figures"]:
        png = out / name
        assert png.is_file(), f"{path.name} did not write {name} into RALS_NB_OUT"
        data = png.read_bytes()
        assert data[:8] == PNG_MAGIC and len(data) > 5000, f"{name} is not a drawn PNG"
    for name in meta.get("data", []):
        assert isinstance(json.loads((out / name).read_text()), dict), f"{name} is not a JSON object"
    stray = [
        n
        for n in meta["figures"]
        if (NOTEBOOK_DIR / "out" / n).is_file() and (NOTEBOOK_DIR / "out" / n).stat().st_mtime >= started
    ]
    assert not stray, f"{path.name} wrote {stray} into notebooks/out instead of RALS_NB_OUT"
