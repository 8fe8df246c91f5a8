"""Execute figure notebooks with nbclient (no Jupyter server needed).

    python notebooks/run.py                      # runs nothing: lists the notebooks and their full-size times
    python notebooks/run.py --all                # every notebook, full size, figures in notebooks/out/
    python notebooks/run.py --small --out /tmp/f  # every notebook, tiny CI size
    python notebooks/run.py fig04_launch_validity.ipynb --executed /tmp/nb   # also keep the executed copies
    python notebooks/run.py --in-place notebooks/*.ipynb   # execute and save the outputs for committing
    python notebooks/run.py --strip notebooks/*.ipynb   # clear outputs in place

A notebook is named by its path or by its file name in ``notebooks/`` (so
``fig04_launch_validity.ipynb`` works from the repository root too). Sizes are
set by the RALS_NB_* environment variables (see notebooks/README.md);
``--small`` sets RALS_NB_SMALL=1 and ``--out`` sets RALS_NB_OUT for the kernels.

Executed notebooks are written without anything volatile (:func:`clean_executed`):
no cell timings, no kernel version or widget state, no stderr streams (warnings
carry the machine's paths), execution counts 1, 2, ... in cell order.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import nbclient
import nbformat

HERE = Path(__file__).resolve().parent
#: Notebook metadata kept in executed notebooks; everything else (e.g. ``widgets``) is dropped.
NOTEBOOK_METADATA = ("kernelspec", "language_info", "rals")
#: Cell metadata kept in executed notebooks (nbclient's ``execution`` timestamps and the like are dropped).
CELL_METADATA = ("tags",)
#: Rough full-size run time of each notebook, minutes, on the 2-core CPU: the times measured in
#: docs/performance.md ("Current figures"), rounded up; the one copy of them outside that page, so that
#: ``run.py`` without arguments can say what ``--all`` would cost instead of starting it.
FULL_SIZE_MINUTES = {
    "beyond_the_paper": 4,
    "fig04_launch_validity": 0.5,
    "fig05_10_model_studies": 14,
    "fig11_12_switching_time": 1,
    "fig13_14_snr": 1,
    "fig15_joint_velocity": 1,
    "throw_variability": 2,
}


def print_plan(paths: list[Path]) -> None:
    """What ``--all`` would run, and roughly how long it takes (nothing is run)."""
    print("run.py runs nothing without arguments. At full size, --all would execute:")
    total = 0.0
    for p in paths:
        minutes = FULL_SIZE_MINUTES.get(p.stem)
        total += minutes or 0.0
        print(f"  {p.name:<36} {'?' if minutes is None else f'about {minutes:g} min'}")
    print(
        f"about {round(total)} min in all, with the Figs. 11-15 models loaded through RALS_NB_MODELS "
        "(training them takes about 4 min more). Run them with --all, at the tiny CI size with --small, "
        "or name the notebooks to run."
    )


def resolve(name: str | os.PathLike) -> Path:
    """A notebook path as given, or else the file of that name in ``notebooks/``.

    Raises:
      FileNotFoundError: neither exists.
    """
    p = Path(name)
    for cand in (p, HERE / p, HERE / p.name):
        if cand.is_file():
            return cand.resolve()
    raise FileNotFoundError(f"no notebook {os.fspath(name)!r} (looked in the current directory and in {HERE})")


def clean_executed(nb) -> None:
    """Drop what changes from run to run or machine to machine from an executed notebook, in place.

    Keeps the outputs (text, images), joins consecutive stdout chunks into one
    stream (how the kernel flushed them varies from run to run), numbers the
    executed code cells 1, 2, ..., drops stderr streams, cell metadata other
    than tags, the kernel's ``language_info`` details (Python version) and
    notebook metadata other than kernelspec / language_info / rals.
    """
    nb.metadata = nbformat.from_dict({k: v for k, v in nb.metadata.items() if k in NOTEBOOK_METADATA})
    nb.metadata["language_info"] = {"name": "python"}
    count = 0
    for cell in nb.cells:
        cell.metadata = nbformat.from_dict({k: v for k, v in cell.metadata.items() if k in CELL_METADATA})
        if cell.cell_type != "code":
            continue
        outputs = []
        for o in cell.outputs:
            if o.output_type == "stream" and o.name == "stderr":
                continue
            if o.output_type == "stream" and outputs and outputs[-1].output_type == "stream":
                # One stream, however the kernel happened to flush it.
                outputs[-1].text += o.text
                continue
            outputs.append(o)
        cell.outputs = outputs
        for o in cell.outputs:
            if "execution_count" in o:
                o.execution_count = count + 1
            if "data" in o:
                o.data = {k: v for k, v in o.data.items() if "widget" not in k}
        if cell.execution_count is not None:
            count += 1
            cell.execution_count = count


def run_notebook(
    path: Path, timeout: int = 3600, executed: Path | None = None, *, in_place: bool = False
) -> tuple[float, Path | None]:
    """Execute one notebook in its own directory. Raises on a cell error.

    Args:
      path: the notebook.
      timeout: per-cell limit, s.
      executed: a folder to write the executed (cleaned) copy into, or None.
      in_place: write the executed, cleaned notebook over ``path`` instead.

    Returns:
      (wall time, s; the file written or None).
    """
    nb = nbformat.read(path, as_version=4)
    t0 = time.perf_counter()
    client = nbclient.NotebookClient(
        nb,
        timeout=timeout,
        kernel_name="python3",
        record_timing=False,
        resources={"metadata": {"path": str(path.parent)}},
    )
    client.execute()
    seconds = time.perf_counter() - t0
    target = path if in_place else (None if executed is None else executed / path.name)
    if target is not None:
        clean_executed(nb)
        target.parent.mkdir(parents=True, exist_ok=True)
        nbformat.write(nb, target)
    return seconds, target


def strip_outputs(path: Path) -> None:
    """Clear the outputs and execution counts of a notebook, in place."""
    nb = nbformat.read(path, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            cell.outputs = []
            cell.execution_count = None
    nbformat.write(nb, path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "notebooks", nargs="*", help="notebook files or names in notebooks/ (none: list them; see --all, --small)"
    )
    ap.add_argument("--all", action="store_true", help="every notebook in notebooks/, at full size unless --small")
    ap.add_argument("--small", action="store_true", help="tiny CI size (RALS_NB_SMALL=1); without names: all of them")
    ap.add_argument("--out", help="figure directory (RALS_NB_OUT; default notebooks/out)")
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--executed", type=Path, help="also write the executed notebooks (with outputs) here")
    mode.add_argument("--in-place", action="store_true", help="write the executed notebooks over the originals")
    mode.add_argument("--strip", action="store_true", help="clear the outputs in place instead of running")
    ap.add_argument("--timeout", type=int, default=3600, help="per-cell timeout, s")
    args = ap.parse_args(argv)
    if args.small:
        os.environ["RALS_NB_SMALL"] = "1"
    if args.out:
        os.environ["RALS_NB_OUT"] = str(Path(args.out).resolve())
    if args.all and args.notebooks:
        print("run.py: error: --all runs every notebook; drop it or the notebook names", file=sys.stderr)
        return 2
    try:
        paths = [resolve(p) for p in args.notebooks] or sorted(HERE.glob("*.ipynb"))
    except FileNotFoundError as err:
        print(f"run.py: error: {err}", file=sys.stderr)
        return 2
    if not (args.notebooks or args.all or args.small or args.strip):
        # A full-size run of every notebook takes tens of minutes (FULL_SIZE_MINUTES): only on request (--all).
        print_plan(paths)
        return 0
    if args.strip:
        for p in paths:
            strip_outputs(p)
        return 0
    executed = None if args.executed is None else args.executed.resolve()
    for p in paths:
        seconds, written = run_notebook(p, args.timeout, executed, in_place=args.in_place)
        print(f"{p.name}: {seconds:.1f} s" + (f" -> {written}" if written else ""), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
