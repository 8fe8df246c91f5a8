"""``rals-jax bench --grid``: the paper's figure slices (and optionally the full grid) through the grid engine.

Reports, on this machine: the grid kernel's compile time (lowered and
compiled explicitly), the wall time of the three figure slices (Figs. 11-12,
13-14, 15; 1000 launches per cell, 322 000 episodes) after compile as the
median of ``repeats`` runs, episodes/s, and peak resident memory; with
``full`` also one run of the full Cartesian grid (2 x 16 x 9 x 40 cells x
1000 launches = 11.5 M episodes). Models for the RALS cells are loaded from
``models`` or trained first (that time is reported separately).
"""

from __future__ import annotations

import time

import jax
import numpy as np

from rals_jax.bench.rollout import peak_rss_mib
from rals_jax.fileio import write_json


def _models(path: str | None, snrs: list[float], log=print):
    """The RALS models at ``snrs`` (dB): loaded from ``path``, or trained as a sweep would; (models, training s)."""
    from rals_jax.config import paper
    from rals_jax.experiments.sweep import models_for

    t = time.perf_counter()
    tr = models_for(snrs, paper(), 0, {"file": path}, log=log)
    jax.block_until_ready(jax.tree.leaves(tr.weights))
    return tr, 0.0 if path else time.perf_counter() - t


def compile_times(config, n_devices: int | None = None, method="classical", models=None) -> dict:
    """Seconds to compile the chunk kernel of ``method`` for ``config``'s chunk on the local devices.

    ``models``: the predictor a method that needs one runs (its weights do
    not change the kernel).

    Returns:
      dict: ``chunk_s``, what a first call pays: the four programs of the
      chunk kernel compiled concurrently (:meth:`rals_jax.engine.runner.ChunkKernel.compile`);
      then, after ``jax.clear_caches()``, each program alone from scratch:
      ``rollout_s`` (lower + compile of the method's loop program), of which
      ``rollout_lower_s`` (tracing and lowering) and ``rollout_xla_s`` (XLA's
      compile); ``draws_s`` (the flight-draws program, one per H, noise kind,
      drop draws and dtype) and ``world_s`` (the episode-constants and
      scoring programs, one pair per world), each shared by every method;
      ``serial_s``, their sum (the first call's compile done one program after another).
    """
    from rals_jax.engine.grid import Grid, plan_grid
    from rals_jax.engine.runner import chunk_size, sharded_core

    devices = tuple(jax.local_devices()[: n_devices or None])
    plan = plan_grid(Grid(method=(method,), n_launches=8), config, 0, models=models)
    kernel, sharding = sharded_core(devices, config.static, plan.programs[0])
    size = chunk_size(config.static, devices) * len(devices)
    idx = np.resize(plan.order, size)
    p0, v0, t_ground, index, est, cells = jax.device_put(plan.inputs(idx), sharding)
    key_data = jax.numpy.asarray(plan.noise_key_data)
    params = config.params

    t = time.perf_counter()
    kernel.compile(key_data, p0, v0, t_ground, index, est, cells, params)
    t_chunk = time.perf_counter() - t
    jax.clear_caches()

    def timed(fn, *args):
        t = time.perf_counter()
        fn.lower(*args).compile()
        return time.perf_counter() - t, fn(*args)

    draws = kernel.draws_program(p0.dtype)
    t_draws, flat = timed(draws, key_data, index)
    t_eps, eps = timed(kernel.episodes, p0, v0, t_ground, est, cells, params)
    t = time.perf_counter()
    lowered = kernel.rollout.lower(eps, flat, cells, params)
    t_lower = time.perf_counter() - t
    lowered.compile()
    t_all = time.perf_counter() - t
    carry, k = kernel.rollout(eps, flat, cells, params)
    t_finish, _ = timed(kernel.finish, eps, carry, k, cells, params)
    return {
        "rollout_s": t_all,
        "rollout_lower_s": t_lower,
        "rollout_xla_s": t_all - t_lower,
        "draws_s": t_draws,
        "world_s": t_eps + t_finish,
        "serial_s": t_all + t_draws + t_eps + t_finish,
        "chunk_s": t_chunk,
    }


def compile_time(config, n_devices: int | None = None, method="classical", models=None) -> float:
    """Seconds to lower and compile the rollout program of ``method`` (:func:`compile_times`' ``rollout_s``)."""
    return compile_times(config, n_devices, method, models)["rollout_s"]


def run_grid_bench(
    launches: int = 1000,
    repeats: int = 3,
    full: bool = False,
    models: str | None = None,
    json_out: str | None = None,
    log=print,
) -> dict:
    """Time the figure slices (median of ``repeats``) and optionally the full grid; print and return the numbers."""
    from rals_jax.config import paper
    from rals_jax.engine.results import summarize
    from rals_jax.experiments.sweep import paper_grids

    cfg = paper()
    grids = paper_grids(launches)
    slices = {k: grids[k] for k in ("fig11_12", "fig13_14", "fig15")}
    snrs = sorted({s for g in grids.values() for s in g.snr_db})
    trained, t_train = _models(models, snrs, log)
    n_dev = jax.local_device_count()
    res = {"device": str(jax.devices()[0]), "devices": n_dev, "launches_per_cell": launches, "train_s": t_train}
    res["compile_s"] = compile_time(cfg)
    log(
        f"rals-jax bench --grid: {n_dev} device(s) ({jax.devices()[0].platform}), compile {res['compile_s']:.1f} s, "
        f"model training {t_train:.1f} s"
    )
    res["slices"], ds15 = _time_slices(slices, cfg, trained, repeats, log)
    s = summarize(ds15)
    log(
        "  fig15 check: success at 135 deg/s, classical "
        f"{float(s.success_rate.sel({'method_name': 'classical', 'vmax_deg_s': 135.0}).squeeze()):.1%}, rals "
        f"{float(s.success_rate.sel({'method_name': 'rals', 'vmax_deg_s': 135.0}).squeeze()):.1%}"
    )
    if full:
        res["full"] = _time_full(grids["full"], cfg, trained, log)
    if json_out:
        write_json(json_out, res)
    return res


def _time_slices(slices: dict, cfg, trained, repeats: int, log):
    """The figure slices' wall time, median of ``repeats`` after a warm-up; also the last slice's result."""
    from rals_jax.engine.grid import evaluate_grid

    n_slices = sum(g.n_episodes for g in slices.values())
    # Warm-up: compiles the kernel and each slice's release-state table.
    for g in slices.values():
        evaluate_grid(g, cfg, 0, trained)
    runs = []
    for _ in range(repeats):
        t = time.perf_counter()
        per = {}
        for name, g in slices.items():
            t1 = time.perf_counter()
            ds = evaluate_grid(g, cfg, 0, trained)
            per[name] = time.perf_counter() - t1
        runs.append((time.perf_counter() - t, per))
    wall = float(np.median([r[0] for r in runs]))
    out = {
        "episodes": n_slices,
        "runs_s": [r[0] for r in runs],
        "median_s": wall,
        "episodes_per_s": n_slices / wall,
        "per_slice_median_s": {k: float(np.median([r[1][k] for r in runs])) for k in slices},
        "peak_rss_mib": peak_rss_mib(),
    }
    log(
        f"figure slices (Figs. 11-15): {n_slices} episodes in {wall:.2f} s (median of {repeats}: "
        f"{', '.join(f'{r[0]:.2f}' for r in runs)}) = {n_slices / wall:,.0f} episodes/s; "
        f"peak RSS {out['peak_rss_mib']:.0f} MiB"
    )
    return out, ds


def _time_full(g, cfg, trained, log) -> dict:
    """One run of the full Cartesian grid ``g``: wall time, episodes/s, peak memory."""
    from rals_jax.engine.grid import evaluate_grid

    log(f"full grid: {g.n_cells} cells x {g.n_launches} launches = {g.n_episodes:,} episodes ...")
    t = time.perf_counter()
    evaluate_grid(g, cfg, 0, trained, progress=True)
    t_full = time.perf_counter() - t
    out = {
        "episodes": g.n_episodes,
        "wall_s": t_full,
        "episodes_per_s": g.n_episodes / t_full,
        "peak_rss_mib": peak_rss_mib(),
    }
    log(
        f"full grid: {g.n_episodes:,} episodes in {t_full:.1f} s = {g.n_episodes / t_full:,.0f} episodes/s; "
        f"peak RSS {out['peak_rss_mib']:.0f} MiB"
    )
    return out
