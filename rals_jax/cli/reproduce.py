"""The ``rals-jax reproduce`` sub-command: its arguments and the call of its pipeline.

It lives in the cli layer so the paper pipeline (:func:`rals_jax.experiments.reproduce.reproduce`) never
imports the command line.
"""

from __future__ import annotations

import argparse
import sys

# The CLI's own argparse types, so a bad value names its flag and the accepted range before any work.
from rals_jax.cli.main import int_option, seed_arg
from rals_jax.experiments.reproduce import reproduce


def add_reproduce_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``reproduce`` sub-command to an argparse ``subparsers`` object (its func returns an exit code)."""
    p = subparsers.add_parser("reproduce", help="every figure of the paper and summary.md (claims vs ours)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (rerun to resume)")
    int_option(p, "--launches", 1, 10**9, 1000, "launches per grid cell (default 1000, the paper's)")
    p.add_argument("--models", default=None, help="model file covering SNR 30..60 dB (default: train, cache in --out)")
    p.add_argument(
        "--seed", type=seed_arg, default=0, metavar="SEED", help="PRNG seed of the launches, noise and training"
    )
    p.add_argument(
        "--small",
        action="store_true",
        help="reduced axes and tiny training, CI size (see docs/performance.md for run times; its verdicts "
        "are not meaningful)",
    )
    int_option(p, "--max-iter", 1, 1_000_000, None, "training iteration cap (default 5000; small 30)")
    p.add_argument("--progress", action="store_true", help="progress bars")
    p.add_argument(
        "--no-model-studies",
        dest="model_studies",
        action="store_false",
        help="skip the model studies of Figs. 5-10 (see docs/performance.md for run times; an existing "
        "model_studies.json is still drawn)",
    )
    p.add_argument(
        "--beyond",
        action="store_true",
        help="also run the studies beyond the paper (docs/beyond.md: drag, latency, drops, SNR 10-60 dB, plus "
        "training at 10 and 20 dB; docs/throw_variability.md); see docs/performance.md for run times",
    )
    p.set_defaults(func=run_reproduce)
    return p


def run_reproduce(args: argparse.Namespace) -> int:
    """Run ``rals-jax reproduce``; returns the exit status (2 on bad arguments)."""
    training = {} if args.max_iter is None else {"max_iter": args.max_iter}
    try:
        reproduce(
            args.out,
            launches=args.launches,
            seed=args.seed,
            models=args.models,
            small=args.small,
            training=training,
            progress=args.progress,
            model_studies=args.model_studies,
            beyond=args.beyond,
        )
    except ValueError as err:
        print(f"rals-jax reproduce: error: {err}", file=sys.stderr)
        return 2
    return 0


__all__ = ["add_reproduce_parser", "run_reproduce"]
