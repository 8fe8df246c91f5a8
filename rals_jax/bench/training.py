"""Benchmark: N Model-2 trainings as one vmapped call vs one after another.

``python -m rals_jax.bench.training [--n 100] [--sequential 5] [--loop flat|nested] [--segment K]``

Paper setting (3000 episodes, L = 20, H = 5, L-BFGS, 5000 / 250). The N
trainings differ by seed. The sequential time is *extrapolated* from
``--sequential`` timed single runs (same compiled program, seeds 0..k-1)
times N / k. Compile time is excluded from both: the single runs are timed
after a warm-up call; the vmapped call runs once (it is the long one) and
the compile time, estimated as the warm-up call's extra time, is subtracted.
Under ``vmap`` the while-loop runs until the slowest training stops
(``--segment K`` drops stopped trainings between calls of K iterations,
each new batch width is a compile of its own, counted in the vmapped
time). ``--loop nested`` is optax's L-BFGS as is (a linesearch loop inside
every iteration: under vmap the batch pays the largest linesearch and both
branches of its ``lax.cond``); ``flat`` (default) is the same algorithm with
one loss evaluation per loop tick. Numbers and discussion:
``docs/training_performance.md``.
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np

from rals_jax.config import paper
from rals_jax.estimate.datasets import make_splits
from rals_jax.estimate.training import train_models


def _timed(fn):
    t = time.perf_counter()
    out = fn()
    jax.block_until_ready(jax.tree.leaves(out.weights))
    return out, time.perf_counter() - t


def run(
    n: int = 100,
    sequential: int = 5,
    max_iter: int = 5000,
    patience: int = 250,
    loop: str = "flat",
    segment: int | None = None,
) -> dict:
    """Returns a dict of timings (s) and iteration counts."""
    cfg = paper()
    key = jax.random.key(0)
    t = time.perf_counter()
    splits = make_splits(key, cfg, [40.0])
    t_data = time.perf_counter() - t
    kw = dict(splits=splits, max_iter=max_iter, patience=patience, loop=loop)

    _, t_first = _timed(lambda: train_models(key, cfg, 40.0, seeds=[0], **kw))
    singles, stops = [], []
    for s in range(sequential):
        tr, dt = _timed(lambda s=s: train_models(key, cfg, 40.0, seeds=[s], **kw))
        singles.append(dt)
        stops.append(int(tr.curves["stop_iter"].max()))
    seq_est = float(np.mean(singles)) * n

    # One vmapped call only (it is the long one); its compile time is
    # estimated as the single run's first-call overhead and subtracted.
    compile_est = max(t_first - float(np.mean(singles)), 0.0)
    tr_v, t_vmap_first = _timed(lambda: train_models(key, cfg, 40.0, seeds=n, segment=segment, **kw))
    # Segmented runs compile once per batch width: that is part of their cost.
    t_vmap = t_vmap_first if segment else max(t_vmap_first - compile_est, 1e-9)
    st = tr_v.curves["stop_iter"]
    return {
        "device": str(jax.devices()[0]),
        "n": n,
        "loop": loop,
        "segment": segment,
        "data_s": t_data,
        "single_first_call_s": t_first,
        "single_s": singles,
        "single_stop_iter": stops,
        "single_median_s": float(np.median(singles)),
        "sequential_estimate_s": seq_est,
        "vmapped_first_call_s": t_vmap_first,
        "vmapped_s": t_vmap,
        "speedup": seq_est / t_vmap,
        "vmapped_stop_iter_median": float(np.median(st)),
        "vmapped_stop_iter_max": int(st.max()),
        "test_mse_median_pos_vel": np.median(tr_v.metrics["test_mse"][0, 0], axis=0)[1:].tolist(),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m rals_jax.bench.training")
    p.add_argument("--n", type=int, default=100, help="trainings in the vmapped call")
    p.add_argument("--sequential", type=int, default=5, help="single runs timed for the sequential estimate")
    p.add_argument("--max-iter", type=int, default=5000)
    p.add_argument("--patience", type=int, default=250)
    p.add_argument("--loop", choices=("flat", "nested"), default="flat")
    p.add_argument("--segment", type=int, default=None, help="iterations per call, compacting in between")
    a = p.parse_args(argv)
    r = run(a.n, a.sequential, a.max_iter, a.patience, a.loop, a.segment)
    print(f"loop {r['loop']}, segment {r['segment']}")
    print(f"device: {r['device']}   (dataset {r['data_s']:.1f} s, not counted)")
    print(
        f"single Model 2 training: {np.mean(r['single_s']):.2f} s (mean of {len(r['single_s'])}, "
        f"median {r['single_median_s']:.2f} s; "
        f"first call incl. compile {r['single_first_call_s']:.1f} s; stop iters {r['single_stop_iter']})"
    )
    print(f"sequential x{r['n']} (extrapolated from {len(r['single_s'])} runs): {r['sequential_estimate_s']:.1f} s")
    print(
        f"vmapped x{r['n']} (one call): {r['vmapped_s']:.1f} s (measured incl. compile "
        f"{r['vmapped_first_call_s']:.1f} s{'' if r['segment'] else ', minus the compile estimate'}; "
        f"stop iter median {r['vmapped_stop_iter_median']:.0f}, "
        f"max {r['vmapped_stop_iter_max']})"
    )
    print(f"speed-up vmapped / sequential: {r['speedup']:.2f}x   (target >= 10x)")
    print(f"test MSE median (pos m^2, vel (m/s)^2): {r['test_mse_median_pos_vel']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
