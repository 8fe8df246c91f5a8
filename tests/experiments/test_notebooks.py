"""The figure notebooks: committed executed at full size, and runnable end to end at the tiny CI size.

Each ``notebooks/*.ipynb`` is picked up automatically (one test per file).

* The committed file carries its full-size outputs, so the figures show when
  it is browsed: every figure cell (a code cell calling ``figures.plot_*``)
  has an image output, and nothing volatile is stored (no cell timings, no
  kernel version or widget state, no stderr, no machine paths; execution
  counts 1, 2, ... in order), as ``notebooks/run.py --in-place`` writes it.
* CI executes a COPY in a temporary directory with nbclient (through
  ``notebooks/run.py``) in a ``python3`` kernel of this interpreter, with
  ``RALS_NB_SMALL=1`` and ``RALS_NB_OUT`` = a temporary directory; a cell
  error fails the test; every PNG / JSON the notebook declares in its metadata
  (``{"rals": {"figures": [...png], "data": [...json]}}``) must be written,
  and the committed notebook must be left byte for byte as it was.
* The default run executes ``FIRST``, the quickest; ``--runslow`` executes
  every one (about 100 s more on 2 cores; ``.ci/run`` runs that tier after
  the default one). ``FIRST`` runs through ``run.py``'s ``run_notebook`` in a
  kernel of its own; the others share one kernel (starting a kernel, importing jax and
  tracing the same programs again is most of a tiny run's cost), and each
  starts in a namespace emptied with ``%reset -f``, in its own directory, with
  its own ``RALS_NB_OUT``, so a notebook cannot use a name another defined.
"""

import hashlib
import importlib.util
import json
import os
import shutil
import time
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOK_DIR = Path(__file__).resolve().parents[2] / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
#: The notebook the default run executes, through run.py in a kernel of its own: the quickest one.
FIRST = NOTEBOOK_DIR / "fig04_launch_validity.ipynb"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
#: Largest committed notebook, bytes (PNG outputs at 120 dpi: a few hundred kB each notebook).
MAX_BYTES = 1_500_000
#: Text that must not appear in committed outputs: machine-specific paths.
MACHINE_PATHS = ("/tmp/", "/home/", "/work/", "/root/", "site-packages", "\\Users\\")


def _read(path: Path):
    return nbformat.read(path, as_version=4)


def _runner():
    """notebooks/run.py as a module (it is a script, not part of the package)."""
    spec = importlib.util.spec_from_file_location("notebooks_run", NOTEBOOK_DIR / "run.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _volatile(nb) -> list[str]:
    """What in an executed notebook changes between runs or machines (empty: nothing)."""
    bad = [f"notebook metadata {k!r}" for k in nb.metadata if k not in ("kernelspec", "language_info", "rals")]
    if dict(nb.metadata.get("language_info", {})) != {"name": "python"}:
        bad.append(f"language_info {dict(nb.metadata.get('language_info', {}))} (kernel details)")
    counts = []
    for i, cell in enumerate(nb.cells):
        extra = set(cell.get("metadata", {})) - {"tags"}
        if extra:
            bad.append(f"cell {i} metadata {sorted(extra)}")
        if cell.cell_type != "code":
            continue
        counts.append(cell.execution_count)
        kinds = [out.output_type for out in cell.outputs]
        if any(a == b == "stream" for a, b in zip(kinds, kinds[1:], strict=False)):
            bad.append(f"cell {i}: consecutive stream outputs (their split depends on the kernel's flushes)")
        for out in cell.outputs:
            if out.output_type == "stream" and out.name == "stderr":
                bad.append(f"cell {i}: a stderr stream")
            if out.output_type == "error":
                bad.append(f"cell {i}: an error output")
            text = out.get("text", "") + "".join(
                v for k, v in out.get("data", {}).items() if k.startswith("text/") and isinstance(v, str)
            )
            bad += [f"cell {i}: output text names a machine path ({p!r})" for p in MACHINE_PATHS if p in text]
            bad += [f"cell {i}: widget output" for k in out.get("data", {}) if "widget" in k]
    if counts != list(range(1, len(counts) + 1)):
        bad.append(f"execution counts {counts} are not 1, 2, ... in order")
    return bad


def _figure_cells(nb) -> list[int]:
    return [i for i, c in enumerate(nb.cells) if c.cell_type == "code" and "figures.plot_" in c.source]


def _images(cell) -> int:
    return sum("image/png" in out.get("data", {}) for out in cell.get("outputs", []))


def _tiny_env() -> dict[str, str]:
    """What a tiny run's kernel gets: the tiny size, and XLA's fastest compile (the code runs briefly)."""
    flags = os.environ.get("XLA_FLAGS", "")
    return {"RALS_NB_SMALL": "1", "XLA_FLAGS": f"{flags} --xla_backend_optimization_level=0".strip()}


@pytest.fixture(scope="module")
def shared_kernel(tmp_path_factory):
    """Runs notebooks in one python3 kernel: (notebook, out dir) -> the executed notebook (raises on a cell error).

    Before each notebook the kernel's namespace is emptied (``%reset -f``), its
    working directory becomes the notebook's and RALS_NB_OUT the given folder.
    """
    from jupyter_client.manager import AsyncKernelManager
    from nbclient.util import run_sync

    env = {k: v for k, v in os.environ.items() if not k.startswith("RALS_NB_")} | _tiny_env()
    km = AsyncKernelManager(kernel_name="python3")
    run_sync(km.start_kernel)(env=env, cwd=str(tmp_path_factory.mktemp("kernel")))

    def run(path: Path, out: Path):
        prelude = (
            'get_ipython().run_line_magic("reset", "-f")\n'
            f"import os\n\nos.chdir({str(path.parent)!r})\nos.environ['RALS_NB_OUT'] = {str(out)!r}\ndel os\n"
        )
        for nb in (nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(prelude)]), _read(path)):
            client = nbclient.NotebookClient(
                nb,
                km=km,
                timeout=600,
                kernel_name="python3",
                record_timing=False,
                resources={"metadata": {"path": str(path.parent)}},
            )
            try:
                client.execute()
            finally:
                if client.kc is not None:
                    client.kc.stop_channels()
        return nb

    yield run
    run_sync(km.shutdown_kernel)(now=False)


def test_there_are_notebooks():
    assert NOTEBOOKS, f"no notebooks in {NOTEBOOK_DIR}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_is_committed_with_its_figures(path):
    """A "parameters" cell near the top, declared outputs, each figure cell run with its image, nothing volatile."""
    nb = _read(path)
    nbformat.validate(nb)
    tagged = [i for i, c in enumerate(nb.cells) if "parameters" in c.get("metadata", {}).get("tags", [])]
    assert tagged and tagged[0] <= 3, f"{path.name}: needs a code cell tagged 'parameters' among the first cells"
    params = nb.cells[tagged[0]].source
    assert "RALS_NB_SMALL" in params and "RALS_NB_OUT" in params, f"{path.name}: parameters must read RALS_NB_*"
    first_code = next(c for c in nb.cells if c.cell_type == "code").source
    assert "rals_jax.use_all_cores()" in first_code and first_code.index("import jax") < first_code.index(
        "use_all_cores()"
    ), f"{path.name}: the first code cell must call rals_jax.use_all_cores() right after `import jax`"
    figures = nb.metadata.get("rals", {}).get("figures", [])
    assert figures and all(f.endswith(".png") for f in figures), f"{path.name}: metadata rals.figures lists no PNG"
    assert any(c.cell_type == "markdown" and "paper" in c.source.lower() for c in nb.cells), (
        f"{path.name}: needs a markdown cell stating the paper's claim"
    )
    sources = "".join(c.source for c in nb.cells)
    old_path = ".." + "/shared"  # spelled in two pieces so that this file does not contain it
    assert "SPEC" not in sources and old_path not in sources, f"{path.name}: cite docs/model.md §N, not the old spec"

    fig_cells = _figure_cells(nb)
    assert fig_cells, f"{path.name}: no cell draws through rals_jax.experiments.figures"
    missing = [i for i in fig_cells if _images(nb.cells[i]) < 1]
    assert not missing, (
        f"{path.name}: figure cell(s) {missing} have no image output; commit the notebook executed at full size "
        "(python notebooks/run.py --in-place notebooks/<name>.ipynb)"
    )
    shown = sum(_images(c) for c in nb.cells if c.cell_type == "code")
    assert shown >= len(figures), f"{path.name}: {shown} images shown for {len(figures)} declared figures"
    assert not _volatile(nb), f"{path.name}: volatile content {_volatile(nb)}"
    assert path.stat().st_size < MAX_BYTES, f"{path.name} is {path.stat().st_size} bytes (limit {MAX_BYTES})"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_tiny_runs_say_so_on_their_figures(path):
    """Every plot call passes ``note=NOTE``, and NOTE is a small-run note under RALS_NB_SMALL only (None else).

    The committed outputs are full size (no note); what a tiny run draws is checked here on the source.
    """
    import re

    nb = _read(path)
    code = [c.source for c in nb.cells if c.cell_type == "code"]
    defined = [src for src in code if re.search(r"^NOTE = ", src, re.M)]
    assert len(defined) == 1, f"{path.name}: NOTE must be defined once, next to the imports"
    assert re.search(r"small run: .* if SMALL\s+else None", defined[0], re.S) or (
        "figures.small_run_note(N_LAUNCHES) if SMALL else None" in defined[0]
    ), f"{path.name}: NOTE must be a small-run note under RALS_NB_SMALL and None otherwise"
    calls = [m for src in code for m in re.finditer(r"\b(?:figures|beyond|variability)\.plot_\w+\(", src)]
    noted = sum(src.count("note=NOTE") for src in code)
    assert calls and noted == len(calls), f"{path.name}: {len(calls)} plot calls, {noted} with note=NOTE"


#: The default run executes FIRST (through run.py end to end); the others, 100 s of kernel time on 2 cores
#: together, run with --runslow (as .ci/run does after the default run).
EXECUTED = [pytest.param(p, id=p.name, marks=() if p == FIRST else pytest.mark.slow) for p in NOTEBOOKS]


@pytest.mark.parametrize("path", EXECUTED)
def test_notebook_executes_at_tiny_size_on_a_copy(path, tmp_path, monkeypatch, request):
    """Run a copy at the tiny size; the committed notebook is never rewritten."""
    committed = _sha256(path)
    copy = tmp_path / "nb" / path.name
    copy.parent.mkdir()
    shutil.copyfile(path, copy)
    out = tmp_path / "out"
    started = time.time()
    run = _runner()
    if path == FIRST:  # run.py end to end, in a kernel of its own
        monkeypatch.setenv("RALS_NB_OUT", str(out))
        for name, value in _tiny_env().items():
            monkeypatch.setenv(name, value)
        _, written = run.run_notebook(copy, timeout=600, executed=tmp_path / "executed")  # raises on a cell error
    else:
        nb = request.getfixturevalue("shared_kernel")(copy, out)  # raises on a cell error
        run.clean_executed(nb)  # as run_notebook writes its executed copy
        written = tmp_path / "executed" / path.name
        written.parent.mkdir()
        nbformat.write(nb, written)

    assert _sha256(path) == committed, f"executing {path.name} rewrote the committed notebook"
    executed = _read(written)
    assert not _volatile(executed), f"run.py left volatile content in {path.name}: {_volatile(executed)}"
    assert all(_images(executed.cells[i]) for i in _figure_cells(executed)), f"{path.name}: a figure cell shows nothing"
    meta = executed.metadata["rals"]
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


def test_run_py_finds_notebooks_by_name(tmp_path, monkeypatch):
    """`python notebooks/run.py fig04_launch_validity.ipynb` works from the repository root (or anywhere)."""
    run = _runner()
    monkeypatch.chdir(tmp_path)
    name = NOTEBOOKS[0].name
    assert run.resolve(name) == NOTEBOOKS[0]
    assert run.resolve(f"notebooks/{name}") == NOTEBOOKS[0]
    with pytest.raises(FileNotFoundError):
        run.resolve("no_such_notebook.ipynb")


def test_run_py_without_arguments_runs_nothing(monkeypatch, capsys):
    """`python notebooks/run.py` alone lists what --all would run and its full-size times; it starts nothing."""
    run = _runner()

    def started(*args, **kwargs):
        raise AssertionError("run.py started a notebook without being asked to")

    monkeypatch.setattr(run, "run_notebook", started)
    assert run.main([]) == 0
    out = capsys.readouterr().out
    assert all(p.name in out for p in NOTEBOOKS) and "--all" in out and " min" in out
    assert run.main(["--all", NOTEBOOKS[0].name]) == 2
