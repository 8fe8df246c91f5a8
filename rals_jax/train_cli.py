"""``rals-jax train``: train anticipation models and write them to a file.

Wire into the main CLI with::

    sub = parser.add_subparsers(dest="command")
    add_train_parser(sub)            # sets func=run_train on its parser
    args = parser.parse_args(argv)
    return args.func(args)

Example: ``rals-jax train --snr 40 --snr 30 --hidden 5 --memory 20 --seeds 1 --out models.msgpack``
writes ``models.msgpack`` and ``models.metrics.json`` (train/val/test MSE).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax
import numpy as np

from rals_jax.anticipation import MODELS
from rals_jax.config import paper
from rals_jax.datasets import PAPER_SPLITS, make_splits
from rals_jax.model_io import save_models
from rals_jax.training import OPTIMIZERS, check_train_args, train_models


def add_train_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``train`` sub-command to an argparse ``subparsers`` object."""
    p = subparsers.add_parser("train", help="train the anticipation model(s) (docs/model.md §6)")
    p.add_argument("--snr", type=float, action="append", help="training SNR in dB (repeatable; default 40)")
    p.add_argument("--hidden", type=int, action="append", help="hidden units H (repeatable; default 5)")
    p.add_argument("--memory", type=int, default=20, help="input memory L, samples (default 20)")
    p.add_argument("--seeds", type=int, default=1, help="restarts per cell (default 1)")
    p.add_argument("--model", choices=MODELS, default="model2")
    p.add_argument("--optimizer", choices=OPTIMIZERS, default="lbfgs")
    p.add_argument("--max-iter", type=int, default=5000)
    p.add_argument("--patience", type=int, default=250)
    p.add_argument("--noise", choices=("gaussian", "uniform"), default="gaussian")
    p.add_argument("--splits", type=int, nargs=3, default=list(PAPER_SPLITS), metavar=("TRAIN", "VAL", "TEST"))
    p.add_argument("--key", type=int, default=0, help="PRNG seed of the data and the initial weights")
    p.add_argument("--out", default="models.msgpack", help="output model file")
    p.set_defaults(func=run_train)
    return p


def metrics_path(out: str) -> str:
    """``models.msgpack`` -> ``models.metrics.json``."""
    root, _ = os.path.splitext(out)
    return root + ".metrics.json"


def run_train(args: argparse.Namespace) -> int:
    """Run ``rals-jax train``; returns the exit status (2 on bad arguments)."""
    snrs = args.snr or [40.0]
    hidden = args.hidden or [5]
    try:
        # Validate everything before the (slow) dataset generation.
        check_train_args(
            snrs, hidden, args.seeds, args.model, args.optimizer, args.max_iter, args.patience, 1e-2, 10, None
        )
        cfg = paper(memory=args.memory, noise=args.noise)
        key = jax.random.key(args.key)
        t0 = time.perf_counter()
        print(
            f"[1/3] dataset: {sum(args.splits)} training-stream launches, L = {args.memory}, SNR {snrs} dB", flush=True
        )
        splits = make_splits(key, cfg, snrs, args.splits)
        t1 = time.perf_counter()
        n = len(snrs) * len(hidden) * args.seeds
        print(f"[2/3] training {n} {args.model} model(s) ({args.optimizer}) ... ({t1 - t0:.1f} s)", flush=True)
        trained = train_models(
            key,
            cfg,
            snrs,
            hidden,
            args.seeds,
            args.model,
            args.optimizer,
            args.max_iter,
            args.patience,
            splits=splits,
        )
    except ValueError as e:
        print(f"rals-jax train: error: {e}", file=sys.stderr)
        return 2
    t2 = time.perf_counter()
    print(f"[3/3] writing {args.out} ... (training {t2 - t1:.1f} s)", flush=True)
    save_models(args.out, trained)
    summary = {
        "model": trained.model,
        "memory": trained.memory,
        "snr_db": trained.snr_db.tolist(),
        "hidden": trained.hidden.tolist(),
        "seeds": trained.seeds.tolist(),
        "columns": ["all", "position_m2", "velocity_m2_s2"],
        "stop_iter": np.asarray(trained.curves["stop_iter"]).tolist(),
    }
    summary |= {k: np.asarray(v).tolist() for k, v in trained.metrics.items()}
    mpath = metrics_path(args.out)
    with open(mpath, "w") as f:
        json.dump(summary, f, indent=1)
    for i, s in enumerate(trained.snr_db):
        _, pos, vel = np.asarray(trained.metrics["test_mse"])[i].min(axis=(0, 1))
        print(f"  {s:g} dB: best test MSE position {pos:.3g} m^2, velocity {vel:.3g} (m/s)^2")
    print(f"done: {args.out}, {mpath}")
    return 0


def main(argv=None) -> int:
    """Stand-alone entry point (``python -m rals_jax.train_cli ...``)."""
    parser = argparse.ArgumentParser(prog="rals-jax")
    add_train_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    raise SystemExit(main())
