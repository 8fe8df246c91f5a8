"""Execute figure notebooks with nbclient (no Jupyter server needed).

    python notebooks/run.py                      # every notebook, full size, figures in notebooks/out/
    python notebooks/run.py --small --out /tmp/f  # tiny CI size
    python notebooks/run.py fig04_launch_validity.ipynb --executed /tmp/nb   # also keep the executed copies
    python notebooks/run.py --strip notebooks/*.ipynb   # clear outputs in place before committing

Sizes are set by the RALS_NB_* environment variables (see notebooks/README.md);
``--small`` sets RALS_NB_SMALL=1 and ``--out`` sets RALS_NB_OUT for the kernels.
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


def run_notebook(path: Path, timeout: int = 3600, executed: Path | None = None) -> float:
    """Execute one notebook in its own directory; return the wall time, s. Raises on a cell error."""
    nb = nbformat.read(path, as_version=4)
    t0 = time.perf_counter()
    client = nbclient.NotebookClient(
        nb, timeout=timeout, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}
    )
    client.execute()
    if executed is not None:
        executed.mkdir(parents=True, exist_ok=True)
        nbformat.write(nb, executed / path.name)
    return time.perf_counter() - t0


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
    ap.add_argument("notebooks", nargs="*", help="notebook files (default: notebooks/*.ipynb)")
    ap.add_argument("--small", action="store_true", help="tiny CI size (RALS_NB_SMALL=1)")
    ap.add_argument("--out", help="figure directory (RALS_NB_OUT; default notebooks/out)")
    ap.add_argument("--executed", type=Path, help="also write the executed notebooks (with outputs) here")
    ap.add_argument("--strip", action="store_true", help="clear the outputs in place instead of running")
    ap.add_argument("--timeout", type=int, default=3600, help="per-cell timeout, s")
    args = ap.parse_args(argv)
    if args.small:
        os.environ["RALS_NB_SMALL"] = "1"
    if args.out:
        os.environ["RALS_NB_OUT"] = str(Path(args.out).resolve())
    paths = [Path(p).resolve() for p in args.notebooks] or sorted(HERE.glob("*.ipynb"))
    if args.strip:
        for p in paths:
            strip_outputs(p)
        return 0
    for p in paths:
        print(f"{p.name}: {run_notebook(p, args.timeout, args.executed):.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
