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
import dataclasses
import os
import sys
import time

import jax
import numpy as np

from rals_jax.cli.main import Parser, check_out_file, int_arg, int_option, seed_arg, traced_arg
from rals_jax.config import StaticConfig, paper
from rals_jax.estimate.anticipation import MODELS
from rals_jax.estimate.datasets import PAPER_SPLITS, make_splits
from rals_jax.estimate.model_io import save_models
from rals_jax.estimate.training import OPTIMIZERS, check_train_args, train_models
from rals_jax.fileio import write_json


def add_train_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``train`` sub-command to an argparse ``subparsers`` object."""
    summary = "train the anticipation model(s) (docs/model.md §6)"
    p = subparsers.add_parser("train", help=summary, description=summary[0].upper() + summary[1:] + ".")
    _add_model_options(p)
    _add_data_options(p)
    p.set_defaults(func=run_train)
    return p


def _add_model_options(p: argparse.ArgumentParser) -> None:
    """What is trained: SNRs, widths, memory, restarts, the model, the optimizer and its stopping rule."""
    p.add_argument(
        "--snr",
        type=traced_arg("snr_db", 40),
        action="append",
        metavar="DB",
        help="training SNR in dB (repeatable, each once; default 40)",
    )
    int_option(
        p, "--hidden", 1, 1000, None, "hidden units H (repeatable, each once; default 5)", metavar="H", action="append"
    )
    memory_max = StaticConfig().throw_samples - 1
    int_option(p, "--memory", 1, memory_max, 20, f"input memory L, samples (1 .. {memory_max})", metavar="L")
    p.add_argument("--seeds", type=int_arg(1, 1000), default=1, metavar="N", help="restarts per cell")
    p.add_argument("--model", choices=MODELS, default="model2", help="the anticipation model (docs/model.md §6)")
    p.add_argument("--optimizer", choices=OPTIMIZERS, default="lbfgs", help="the training optimizer")
    p.add_argument("--max-iter", type=int_arg(1, 1_000_000), default=5000, metavar="N", help="iteration cap")
    int_option(p, "--patience", 1, 1_000_000, 250, "early stop this many iterations after the best validation loss")


def _add_data_options(p: argparse.ArgumentParser) -> None:
    """What it is trained on and where it goes: noise, throw variability, splits, key, output file."""
    p.add_argument(
        "--noise", choices=("gaussian", "uniform"), default="gaussian", help="distribution of the sensing noise"
    )
    p.add_argument(
        "--throw-var",
        type=traced_arg("throw_var", 1),
        default=0.0,
        metavar="LEVEL",
        help="throw variability level of the training throws, in [0, 2] (docs/model.md §11.9)",
    )
    int_option(
        p,
        "--splits",
        1,
        10_000_000,
        list(PAPER_SPLITS),
        "launches in the training, validation and test splits",
        metavar=("TRAIN", "VAL", "TEST"),
        nargs=3,
    )
    p.add_argument(
        "--key", type=seed_arg, default=0, help="PRNG seed of the data and the initial weights, 0 .. 2**32 - 1"
    )
    p.add_argument(
        "--out",
        default="models.msgpack",
        metavar="FILE",
        help="output model file (and FILE's name with .metrics.json)",
    )


def metrics_path(out: str) -> str:
    """``models.msgpack`` -> ``models.metrics.json``."""
    root, _ = os.path.splitext(out)
    return root + ".metrics.json"


def _check_out(out: str) -> None:
    """The model file and its metrics file can be written (checked before training, which they would outlive)."""
    for path in (out, metrics_path(out)):
        if os.path.isdir(path):
            raise ValueError(f"--out: {path!r} is a directory; give a file name (e.g. models.msgpack)")
        check_out_file("--out", path)


def _check_unique(flag: str, values: list) -> None:
    """Each value of a repeatable option once: a repeat would train (and store) the same model twice."""
    seen = set()
    for v in values:
        if v in seen:
            raise ValueError(f"{flag} {v:g} is given twice; give each value once")
        seen.add(v)


def run_train(args: argparse.Namespace) -> int:
    """Run ``rals-jax train``; returns the exit status (2 on bad arguments)."""
    snrs = args.snr or [40.0]
    hidden = args.hidden or [5]
    try:
        # Validate everything before the (slow) dataset generation.
        _check_unique("--snr", snrs)
        _check_unique("--hidden", hidden)
        _check_out(args.out)
        check_train_args(
            snrs, hidden, args.seeds, args.model, args.optimizer, args.max_iter, args.patience, 1e-2, 10, None
        )
        trained = _train_and_save(args, snrs, hidden)
    except (ValueError, TypeError) as e:
        print(f"rals-jax train: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    mpath = _write_metrics(args.out, trained)
    for i, s in enumerate(trained.snr_db):
        _, pos, vel = np.asarray(trained.metrics["test_mse"])[i].min(axis=(0, 1))
        print(f"  {s:g} dB: best test MSE position {pos:.3g} m^2, velocity {vel:.3g} (m/s)^2")
    print(f"done: {args.out}, {mpath}")
    return 0


def _train_and_save(args: argparse.Namespace, snrs: list[float], hidden: list[int]):
    """Draw the splits, train every (SNR, H, seed) cell and save the models to ``args.out``; returns them."""
    cfg = paper(memory=args.memory, noise=args.noise, throw_var=args.throw_var)
    key = jax.random.key(args.key)
    t0 = time.perf_counter()
    print(f"[1/3] dataset: {sum(args.splits)} training-stream launches, L = {args.memory}, SNR {snrs} dB", flush=True)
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
    # The key, so a sweep can tell these models from others (rals_jax.estimate.model_io: options["key_data"]).
    key_data = [int(v) for v in np.asarray(jax.random.key_data(key)).reshape(-1)]
    trained = dataclasses.replace(trained, options=trained.options | {"key_data": key_data})
    t2 = time.perf_counter()
    print(f"[3/3] writing {args.out} ... (training {t2 - t1:.1f} s)", flush=True)
    save_models(args.out, trained)
    return trained


def _write_metrics(out: str, trained) -> str:
    """The training summary (cells, stop iterations, MSEs per split) as JSON beside the model file; its path."""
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
    mpath = metrics_path(out)
    write_json(mpath, summary, indent=1)
    return mpath


def main(argv=None) -> int:
    """Stand-alone entry point (``python -m rals_jax.cli.train ...``)."""
    parser = Parser(prog="rals-jax")
    add_train_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    raise SystemExit(main())
