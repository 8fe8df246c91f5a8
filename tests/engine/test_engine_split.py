"""The engine by concern: the one shard_map helper, the one chunk driver, the one key policy, and
trace_episodes on simulate's plan."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rals_jax
from rals_jax.engine import checks, chunks, kernels, runner, sharding, trace_counts
from rals_jax.engine.chunks import drive_chunks, map_chunks
from rals_jax.engine.run_keys import calibration_noise, grid_keys, simulate_keys
from rals_jax.engine.sharding import episode_sharding, shard_episodes

CFG = rals_jax.paper(chunk=16)


def test_runner_still_names_every_piece_it_did():
    for name in runner.__all__:
        homes = [m for m in (checks, chunks, kernels, sharding, trace_counts) if name in getattr(m, "__all__", ())]
        assert len(homes) == 1 and getattr(runner, name) is getattr(homes[0], name), name


def test_traces_count_a_kernels_traces_not_its_calls():
    devices = tuple(jax.local_devices())
    fn, where = kernels.sharded_exit_times(devices, CFG.static)
    before = dict(runner.TRACES)
    for n in (24, 24, 56):  # shapes no other test uses; the second call hits the cache
        n *= len(devices)
        args = (np.tile(np.float32([0, 0, 1]), (n, 1)), np.tile(np.float32([1, 0.5, 3]), (n, 1)), np.full(n, 0.7))
        fn(*jax.device_put(tuple(a.astype(np.float32) for a in args), where), CFG.params)
    grew = {k: v - before.get(k, 0) for k, v in runner.TRACES.items() if v != before.get(k, 0)}
    assert grew == {"exit": 2}, grew


def test_shard_episodes_splits_e_and_replicates_r():
    devices = tuple(jax.local_devices())
    n = 4 * len(devices)
    fn = shard_episodes(lambda x, r: x * 2.0 + r, devices, "er")
    x = np.arange(n, dtype=np.float32)
    out = fn(jax.device_put(x, episode_sharding(devices)), jnp.float32(0.5))
    np.testing.assert_array_equal(np.asarray(out), x * 2.0 + 0.5)
    assert out.sharding.is_equivalent_to(episode_sharding(devices), 1)
    (one,) = shard_episodes(lambda x: (x + 1.0,), devices, "e", out_tuple=True, fix_out=False)(x)
    np.testing.assert_array_equal(np.asarray(one), x + 1.0)


@pytest.mark.parametrize("depth", [None, 1, 2, 5])
def test_drive_chunks_pads_dispatches_and_fetches_in_order(depth):
    rows = np.arange(10) * 3
    log = []

    def dispatch(start, m):
        log.append(("dispatch", start))
        return chunks.pad_rows(rows[start : start + m], 4)

    got = []
    for start, m, out in drive_chunks(rows.size, 4, dispatch, depth=depth):
        log.append(("fetch", start))
        got.append((start, m, out.tolist()))
    assert got == [(0, 4, [0, 3, 6, 9]), (4, 4, [12, 15, 18, 21]), (8, 2, [24, 27, 27, 27])]
    most = max(
        sum(1 for e in log[: i + 1] if e[0] == "dispatch") - sum(1 for e in log[: i + 1] if e[0] == "fetch")
        for i in range(len(log))
    )
    assert most == (3 if depth is None else min(depth, 3))


def test_map_chunks_drops_the_padding():
    x = np.arange(11.0)
    out = map_chunks(lambda a: (a * a,), (x,), 4, None)
    np.testing.assert_array_equal(out[0], x * x)


def test_the_key_policy_matches_its_table():
    k = jax.random.key(7)
    kd = np.asarray(jax.random.key_data(k))
    fold = lambda key, t: np.asarray(jax.random.key_data(jax.random.fold_in(key, t)))  # noqa: E731
    g = grid_keys(kd)
    np.testing.assert_array_equal(g.launches, fold(k, 0))
    np.testing.assert_array_equal(g.noise, fold(k, 1))
    np.testing.assert_array_equal(g.calibration, fold(k, 3))
    s = simulate_keys(kd)
    assert s.launches is None
    np.testing.assert_array_equal(s.noise, kd)
    np.testing.assert_array_equal(s.calibration, g.calibration)
    np.testing.assert_array_equal(calibration_noise(g.calibration), fold(jax.random.fold_in(k, 3), 1))
    from rals_jax.engine.grid import calibration_noise_key

    np.testing.assert_array_equal(calibration_noise(g.calibration), calibration_noise_key(kd))


def test_trace_episodes_gives_simulates_outcomes():
    launches = rals_jax.sample_launches(jax.random.key(2), 12, CFG)
    key = jax.random.key(8)
    out = rals_jax.simulate(key, launches, CFG, "oracle")
    traced, trace = rals_jax.trace_episodes(key, launches, CFG, "oracle")
    for f in ("caught", "cause", "catch_step", "has_target"):
        np.testing.assert_array_equal(np.asarray(getattr(traced, f)), np.asarray(getattr(out, f)), err_msg=f)
    for f in ("catch_time_s", "min_distance_m", "start_time_s", "target_error_m"):
        np.testing.assert_allclose(np.asarray(getattr(traced, f)), np.asarray(getattr(out, f)), atol=1e-6, err_msg=f)
    assert trace.q.shape == (12, CFG.static.horizon_steps - CFG.static.first_step, 3)
    assert bool(np.asarray(out.caught).any())
