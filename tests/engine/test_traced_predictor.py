"""A predictor's weights are traced, and every batch size runs one fixed-shape program: count the compilations.

A compilation is counted when JAX lowers a program to MLIR (the monitoring
event ``/jax/core/compile/jaxpr_to_mlir_module_duration``): that happens on
every miss of the in-memory jit caches, whether XLA then compiles it or the
persistent compilation cache has it, so the count does not depend on what an
earlier session left on disk. Eager operations count too (each is a small
program per shape), so "no compile" means nothing new at all.
"""

from __future__ import annotations

import contextlib
import dataclasses

import jax
import numpy as np
import pytest

import rals_jax
from rals_jax.engine import runner as rollout
from rals_jax.engine.grid import Grid, evaluate_grid
from rals_jax.estimate.anticipation import MLPApply, Predictor
from rals_jax.world.sensing import noisy_throws

LOWERING = "/jax/core/compile/jaxpr_to_mlir_module_duration"
CFG = rals_jax.paper(chunk=128)  # small chunks (the size most test files use): the batch sizes below straddle them


@contextlib.contextmanager
def lowerings():
    """Collects the names of the programs lowered (compiled or loaded from the persistent cache) inside."""
    names: list[str] = []

    def listen(event: str, duration: float, **kw) -> None:
        if event == LOWERING:
            names.append(str(kw.get("fun_name")))

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        yield names
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)


def _host(launches: rals_jax.Launches) -> rals_jax.Launches:
    # numpy leaves: slicing them is host work, not an eager device op (which would compile per shape).
    return jax.tree_util.tree_map(np.asarray, launches)


def _alone_at_40db(trained: rals_jax.TrainedModels, i: int) -> rals_jax.TrainedModels:
    """The nets trained at ``trained.snr_db[i]`` as a model of their own, labelled 40 dB."""

    def take(a):
        return np.asarray(a)[i : i + 1]

    return dataclasses.replace(
        trained,
        snr_db=np.array([40.0]),
        weights=jax.tree.map(take, trained.weights),
        scaler=jax.tree.map(take, trained.scaler),
        metrics={k: take(v) for k, v in trained.metrics.items()},
        curves={k: take(v) for k, v in trained.curves.items()},
    )


@pytest.fixture(scope="module")
def models(two_snr_models):
    """Two tiny Model 2 models of one architecture (L = 20, H = 4, 2 seeds) with different weights.

    They are the suite's shared training (tests/conftest.py), its 40 dB and its
    30 dB nets, each alone and labelled 40 dB: what matters here is only that
    their weights differ while their shapes do not.
    """
    return [_alone_at_40db(two_snr_models.trained, i) for i in range(2)]


@pytest.fixture(scope="module")
def launches():
    return _host(rals_jax.sample_launches(jax.random.key(5), 3 * CFG.static.chunk * jax.local_device_count(), CFG))


def test_models_share_the_architecture_not_the_weights(models, launches):
    a, b = (rals_jax.make_predictor(m) for m in models)
    assert isinstance(a, Predictor) and isinstance(a.apply, MLPApply)
    assert a.apply == b.apply and hash(a.apply) == hash(b.apply), "same architecture: one static half"
    obs = noisy_throws(jax.random.key(2), launches.take(slice(0, 64)), CFG)[:, : CFG.static.memory]
    pa, pb = (np.asarray(jax.vmap(p)(obs)) for p in (a, b))
    assert np.abs(pa - pb).max() > 1e-3, "the two models must predict differently, or this file proves nothing"


def test_another_model_compiles_nothing_in_simulate(models, launches):
    key = jax.random.key(3)
    la = launches.take(slice(0, 300))
    a, b = (rals_jax.make_predictor(m) for m in models)
    out_a = rals_jax.simulate(key, la, CFG, "rals", predictor=a)  # compiles the release kernel and the rollout
    traces = dict(rollout.TRACES)
    with lowerings() as lowered:
        out_b = rals_jax.simulate(key, la, CFG, "rals", predictor=b)
    assert lowered == [], f"another model of the same architecture compiled {lowered}"
    assert dict(rollout.TRACES) == traces, "another model retraced a kernel"
    # Its own weights ran, not the first model's baked-in ones: the release states are b's predictions.
    est = rollout.release_states(jax.random.key_data(key), la.p0, la.v0, la.index, CFG.params, CFG.static, b)
    obs = noisy_throws(key, la, CFG)[:, : CFG.static.memory]
    np.testing.assert_allclose(est, np.asarray(jax.vmap(b)(obs)), rtol=1e-5, atol=1e-6, err_msg="b's release states")
    err_a, err_b = np.asarray(out_a.target_error_m), np.asarray(out_b.target_error_m)
    assert not np.array_equal(err_a, err_b), "the second model's outcomes equal the first's: weights baked in"


def test_another_model_compiles_nothing_in_evaluate_grid(models):
    grid = Grid(method=("rals",), snr_db=(40.0,), switch_samples=(10, 20), n_launches=200)
    first = evaluate_grid(grid, CFG, 4, models[0])
    traces = dict(rollout.TRACES)
    with lowerings() as lowered:
        second = evaluate_grid(grid, CFG, 4, models[1])
    assert lowered == [], f"another model of the same architecture compiled {lowered}"
    assert dict(rollout.TRACES) == traces, "another model retraced a kernel"
    assert not np.array_equal(first.target_error_m.values, second.target_error_m.values), "weights baked in"


def test_batch_sizes_compile_nothing_after_the_first(models, launches):
    size = CFG.static.chunk * jax.local_device_count()  # episodes per chunk
    key = jax.random.key(6)
    pred = rals_jax.make_predictor(models[0])
    for method, p in (("classical", None), ("rals", pred)):
        rals_jax.simulate(key, launches.take(slice(0, size - 10)), CFG, method, predictor=p)
        traces = dict(rollout.TRACES)
        with lowerings() as lowered:
            outs = {
                n: rals_jax.simulate(key, launches.take(slice(0, n)), CFG, method, predictor=p)
                for n in (size - 9, size + 1, 2 * size + 17, 1)
            }
        assert lowered == [], f"{method}: a new batch size compiled {lowered}"
        assert dict(rollout.TRACES) == traces, f"{method}: a new batch size retraced a kernel"
        # And the batch size changes no outcome (episode i is the same in every batch).
        small, big = outs[size - 9], outs[2 * size + 17]
        for f in ("caught", "cause", "catch_step", "has_target"):
            np.testing.assert_array_equal(
                np.asarray(getattr(small, f)), np.asarray(getattr(big, f))[: size - 9], err_msg=f"{method} {f}"
            )


def test_issue_batch_sizes_at_the_default_chunk():
    """1000, 1001 and 4097 launches at the paper's chunk (4096 per device): one program for all three."""
    cfg = rals_jax.paper()
    la = _host(rals_jax.sample_launches(jax.random.key(8), 4097, cfg))
    key = jax.random.key(9)
    rals_jax.simulate(key, la.take(slice(0, 1000)), cfg, "classical")
    traces = dict(rollout.TRACES)
    with lowerings() as lowered:
        for n in (1001, 4097):
            out = rals_jax.simulate(key, la.take(slice(0, n)), cfg, "classical")
            assert out.caught.shape == (n,)
    assert lowered == [], f"a new batch size compiled {lowered}"
    assert dict(rollout.TRACES) == traces


def test_chunk_kernel_compile_lowers_the_four_programs_once_and_the_calls_hit_the_jit_cache():
    """ChunkKernel.compile builds exactly what the calls run: the chunk that follows compiles nothing."""
    from rals_jax.engine.grid import plan_grid

    cfg = rals_jax.paper(chunk=136)  # a chunk shape no other test compiles: the kernel is new here
    devices = tuple(jax.local_devices())
    plan = plan_grid(Grid(method=("classical",), n_launches=8), cfg, 0)
    kernel, sharding = rollout.sharded_core(devices, cfg.static, plan.programs[0])
    size = rollout.chunk_size(cfg.static, devices) * len(devices)
    args = jax.device_put(plan.inputs(np.resize(plan.order, size)), sharding)
    key_data = jax.numpy.asarray(plan.noise_key_data)
    # Lowerings, not XLA compiles: a program found in the persistent compilation cache is lowered
    # but not compiled, and a call that misses the jit cache lowers its program again.
    with lowerings() as lowered:
        kernel.compile(key_data, *args, cfg.params)
    assert sorted(lowered) == [
        "jit(rals_kernel_draws)",
        "jit(rals_kernel_episodes)",
        "jit(rals_kernel_finish)",
        "jit(rals_kernel_grid)",
    ], lowered
    with lowerings() as lowered:
        kernel.compile(key_data, *args, cfg.params)  # compiled before: a no-op
        out = jax.block_until_ready(kernel(key_data, *args, cfg.params))
    assert lowered == [], f"the call lowered {lowered} again: ChunkKernel.compile missed the jit cache"
    assert out.caught.shape == (size,)
