"""Command line: ``rals-jax demo | bench | train | sweep | reproduce``."""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time

import numpy as np


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a binomial proportion k/n (see :func:`rals_jax.results.wilson_interval`)."""
    from rals_jax.results import wilson_interval

    lo, hi = wilson_interval(k, n, z)
    return float(lo), float(hi)


def _demo(args: argparse.Namespace) -> int:
    import jax

    import rals_jax
    from rals_jax.plots import plot_episode
    from rals_jax.rollout import CAUSES, trace_episodes

    cfg = rals_jax.paper(snr_db=args.snr, vmax_deg_s=args.vmax, switch_samples=args.switch)
    t0 = time.perf_counter()
    launches = rals_jax.sample_launches(jax.random.key(args.seed), args.launches, cfg)
    print(
        f"{args.launches} valid launches drawn in {time.perf_counter() - t0:.1f} s "
        f"(SNR {args.snr} dB, vmax {args.vmax} deg/s, S = {args.switch})"
    )
    key = jax.random.key(args.seed + 1)
    outs = {}
    for method in ("classical", "oracle"):
        t0 = time.perf_counter()
        out = jax.tree_util.tree_map(np.asarray, rals_jax.simulate(key, launches, cfg, method))
        outs[method] = out
        n, k = len(out.caught), int(out.caught.sum())
        lo, hi = wilson(k, n)
        causes = ", ".join(f"{c} {np.mean(out.cause == i):6.1%}" for i, c in enumerate(CAUSES) if i)
        print(
            f"{method:>9}: success {k / n:6.1%} [95% CI {lo:.1%}-{hi:.1%}]  failures: {causes}  "
            f"({time.perf_counter() - t0:.1f} s incl. compile)"
        )
    both = outs["oracle"].caught & ~outs["classical"].caught
    i = int(np.argmax(both)) if both.any() else 0
    traces, ep = {}, {}
    one = launches.take(slice(i, i + 1))
    for method in ("classical", "oracle"):
        o, tr = trace_episodes(key, one, cfg, method)
        traces[method] = jax.tree_util.tree_map(lambda a: np.asarray(a)[0], tr)
        ep[method] = jax.tree_util.tree_map(lambda a: np.asarray(a)[0], o)
    title = (
        f"launch #{i}: classical {'caught' if ep['classical'].caught else 'missed'}, "
        f"oracle {'caught' if ep['oracle'].caught else 'missed'} ({args.snr} dB, {args.vmax} deg/s, S={args.switch})"
    )
    plot_episode(args.out, cfg, np.asarray(one.p0[0]), np.asarray(one.v0[0]), float(one.t_ground[0]), traces, ep, title)
    print(f"wrote {args.out} (episode #{i})")
    return 0


def _bench(args: argparse.Namespace) -> int:
    if args.grid:
        from rals_jax.bench_grid import run_grid_bench

        run_grid_bench(
            launches=args.launches, repeats=args.repeats, full=args.full, models=args.models, json_out=args.json
        )
        return 0
    from rals_jax.bench import run_bench

    run_bench(
        sizes=args.sizes, method=args.method, repeats=args.repeats, ref_episodes=args.ref_episodes, json_out=args.json
    )
    return 0


def _sweep(args: argparse.Namespace) -> int:
    import jax

    from rals_jax.results import format_summary
    from rals_jax.sweep import load_sweep, run_sweep

    sweep = load_sweep(args.sweep_file)
    if args.launches is not None:
        sweep = sweep.with_launches(args.launches)
    if args.models is not None:
        sweep = dataclasses.replace(sweep, model=sweep.model | {"file": args.models})
    g = sweep.grid
    print(
        f"sweep {sweep.name!r}: {' x '.join(map(str, g.shape))} cells (method x SNR x vmax x S) x {g.n_launches} "
        f"launches = {g.n_episodes:,} episodes on {jax.local_device_count()} device(s) -> {args.out}",
        flush=True,
    )
    t = time.perf_counter()
    ds = run_sweep(sweep, args.out, progress=not args.quiet)
    print(format_summary(ds))
    print(f"wrote {args.out}/results.nc and {args.out}/summary.csv ({time.perf_counter() - t:.1f} s)")
    return 0


def _use_every_core() -> None:
    """One XLA host device per core (:func:`rals_jax.use_all_cores`), so independent chunks run concurrently.

    Called in-process after JAX has started (tests, notebooks), the command
    keeps the devices it finds: the count is fixed once the backend runs,
    and outcomes do not depend on it. An explicit XLA_FLAGS setting wins.
    """
    from rals_jax.devices import backend_started, use_all_cores

    if not backend_started():
        use_all_cores()


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``rals-jax`` console script."""
    _use_every_core()
    parser = argparse.ArgumentParser(prog="rals-jax", description=__doc__)
    sub = parser.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("demo", help="classical vs oracle on the paper's defaults, plus one episode as a PNG")
    d.add_argument("--launches", type=int, default=1000)
    d.add_argument("--snr", type=float, default=40.0, help="dB")
    d.add_argument("--vmax", type=float, default=135.0, help="deg/s")
    d.add_argument("--switch", type=int, default=20, help="S, flight samples")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--out", default="demo_episode.png")
    d.set_defaults(func=_demo)
    b = sub.add_parser("bench", help="episodes/s of the JAX rollout vs the numpy reference")
    b.add_argument("--sizes", type=int, nargs="+", default=[1000, 10_000, 100_000])
    b.add_argument("--method", default="classical", choices=["classical", "oracle"])
    b.add_argument("--repeats", type=int, default=3)
    b.add_argument("--ref-episodes", type=int, default=10)
    b.add_argument("--json", default=None, help="also write the results as JSON")
    b.add_argument("--grid", action="store_true", help="time the paper's figure slices through the grid engine")
    b.add_argument("--full", action="store_true", help="with --grid: also run the full Cartesian grid once")
    b.add_argument("--launches", type=int, default=1000, help="with --grid: launches per cell")
    b.add_argument("--models", default=None, help="with --grid: model file (default: train them first)")
    b.set_defaults(func=_bench)
    w = sub.add_parser("sweep", help="evaluate a sweep file's grid into a (resumable) results directory")
    w.add_argument("sweep_file", help="TOML sweep definition (see sweeps/)")
    w.add_argument("--out", required=True, help="results directory (rerun to resume)")
    w.add_argument("--launches", type=int, default=None, help="override the launches per cell")
    w.add_argument("--models", default=None, help="model file to load instead of training")
    w.add_argument("--quiet", action="store_true", help="no progress bar")
    w.set_defaults(func=_sweep)
    from rals_jax.reproduce import add_reproduce_parser
    from rals_jax.train_cli import add_train_parser

    add_train_parser(sub)
    add_reproduce_parser(sub)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ValueError as err:
        print(f"rals-jax: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
