"""The vmapped rollout: invariances, physics sanity, the fast search, bad input."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rals_jax
from rals_jax.engine import runner as rollout

N = 1000


@pytest.fixture(scope="module")
def launches():
    return rals_jax.sample_launches(jax.random.key(11), N, rals_jax.paper())


def _rate(out):
    return float(np.mean(np.asarray(out.caught)))


def test_outputs_finite_and_consistent(launches):
    cfg = rals_jax.paper()
    for method in ("classical", "oracle"):
        o = jax.tree_util.tree_map(np.asarray, rals_jax.simulate(jax.random.key(1), launches, cfg, method))
        for name in ("catch_time_s", "min_distance_m", "start_time_s", "target_error_m"):
            assert np.all(np.isfinite(getattr(o, name))), name
        assert np.all(o.caught == (o.cause == 0))
        assert np.all(o.min_distance_m[o.caught] < 0.02)
        assert np.all(o.min_distance_m[~o.caught] >= 0.02)
        assert np.all((o.catch_step >= 0) == o.caught)
        assert np.all(o.catch_time_s[o.caught] >= o.catch_step[o.caught] * 0.01 - 1e-6)
        assert np.all(o.catch_time_s[o.caught] <= (o.catch_step[o.caught] + 1) * 0.01 + 1e-6)
        moved = o.start_time_s != -1
        if method == "classical":
            assert np.all(o.start_time_s[moved] >= 0.2 - 1e-6), "classical must wait S = 20 samples"
        else:
            # From the L-th throw sample on, unless no predicted point is reachable
            # within the 1.2 s lookahead yet (late catch points).
            assert np.mean(np.isclose(o.start_time_s, -0.16)) > 0.9, "anticipation starts at the L-th sample"
            assert np.all(o.start_time_s[moved] >= -0.16 - 1e-6)


def test_batch_size_invariance(launches):
    cfg = rals_jax.paper()
    key = jax.random.key(5)
    full = rals_jax.simulate(key, launches, cfg, "oracle")
    seven = rals_jax.simulate(key, launches.take(slice(300, 307)), cfg, "oracle")
    alone = rals_jax.simulate(key, launches.take(slice(303, 304)), cfg, "oracle")
    for name in ("caught", "cause", "catch_step", "start_time_s"):
        a = np.asarray(getattr(full, name))
        np.testing.assert_array_equal(a[300:307], np.asarray(getattr(seven, name)), err_msg=name)
        np.testing.assert_array_equal(a[303:304], np.asarray(getattr(alone, name)), err_msg=name)
    np.testing.assert_allclose(np.asarray(full.min_distance_m)[300:307], np.asarray(seven.min_distance_m), atol=1e-6)
    # Chunked (episodes sorted by exit time, 8 chunks of 128) equals one batch.
    chunked = rals_jax.simulate(key, launches, rals_jax.paper(chunk=128), "oracle")
    for name in ("caught", "cause", "catch_step", "start_time_s"):
        np.testing.assert_array_equal(np.asarray(getattr(full, name)), np.asarray(getattr(chunked, name)), err_msg=name)
    np.testing.assert_allclose(np.asarray(full.min_distance_m), np.asarray(chunked.min_distance_m), atol=1e-6)


def test_chunked_path_keeps_per_episode_inputs(launches):
    """Per-episode release errors and a predictor survive the exit-time reordering of the chunked path."""
    key = jax.random.key(8)
    sub = launches.take(slice(0, 300))
    err = np.zeros((300, 6))
    err[::3, 0] = 0.05  # every third episode gets a 5 cm release error
    small = rals_jax.paper(chunk=64)
    one = rals_jax.simulate(key, sub, rals_jax.paper(), "oracle", release_error=err)
    chunked = rals_jax.simulate(key, sub, small, "oracle", release_error=err)
    for name in ("caught", "cause", "catch_step"):
        np.testing.assert_array_equal(np.asarray(getattr(one, name)), np.asarray(getattr(chunked, name)), err_msg=name)
    np.testing.assert_allclose(np.asarray(one.target_error_m), np.asarray(chunked.target_error_m), atol=1e-6)
    # The error reaches exactly the episodes it was given to: the others equal a run without errors.
    clean = rals_jax.simulate(key, sub, small, "oracle")
    hit = np.zeros(300, bool)
    hit[::3] = True
    d_err, d_clean = np.asarray(chunked.min_distance_m), np.asarray(clean.min_distance_m)
    np.testing.assert_allclose(d_err[~hit], d_clean[~hit], atol=1e-6)
    assert np.mean(np.abs(d_err[hit] - d_clean[hit]) > 1e-4) > 0.2  # 0 for the others

    def crude(obs):  # linear extrapolation of the last two samples to the release, vmappable
        return jnp.concatenate([obs[-1, :3] + 0.16 * obs[-1, 3:], obs[-1, 3:]])

    one = rals_jax.simulate(key, sub, rals_jax.paper(), "rals", predictor=crude)
    chunked = rals_jax.simulate(key, sub, small, "rals", predictor=crude)
    for name in ("caught", "cause", "catch_step", "has_target"):
        np.testing.assert_array_equal(np.asarray(getattr(one, name)), np.asarray(getattr(chunked, name)), err_msg=name)


def test_same_noise_for_every_method_and_deterministic(launches):
    cfg = rals_jax.paper()
    a = rals_jax.simulate(jax.random.key(3), launches, cfg, "classical")
    b = rals_jax.simulate(jax.random.key(3), launches, cfg, "classical")
    np.testing.assert_array_equal(np.asarray(a.min_distance_m), np.asarray(b.min_distance_m))
    c = rals_jax.simulate(jax.random.key(4), launches, cfg, "classical")
    assert np.any(np.asarray(a.min_distance_m) != np.asarray(c.min_distance_m)), "the key must drive the noise"
    # Oracle with a huge release error and S = 2 switches to LS early: after
    # the switch it sees the same flight noise as classical.
    cfg2 = rals_jax.paper(switch_samples=2)
    cl = rals_jax.simulate(jax.random.key(3), launches, cfg2, "classical")
    orc = rals_jax.simulate(jax.random.key(3), launches, cfg2, "oracle", release_error=np.array([0, 50.0, 0, 0, 0, 0]))
    assert np.mean(np.asarray(cl.caught) == np.asarray(orc.caught)) > 0.97


def test_physics_sanity(launches):
    noiseless = dict(noise_mode="absolute")
    fast_arm = rals_jax.simulate(jax.random.key(0), launches, rals_jax.paper(vmax_deg_s=2000.0, **noiseless), "oracle")
    r = _rate(fast_arm)
    print(f"noiseless oracle at 2000 deg/s: {r:.3f}")
    assert r >= 0.98, "a near-instant arm with the true release state must catch almost every valid launch"
    rates = {}
    for v in (90.0, 135.0, 180.0):
        cfg = rals_jax.paper(vmax_deg_s=v, **noiseless)
        o = _rate(rals_jax.simulate(jax.random.key(0), launches, cfg, "oracle"))
        c = _rate(rals_jax.simulate(jax.random.key(0), launches, cfg, "classical"))
        c40 = _rate(rals_jax.simulate(jax.random.key(0), launches, rals_jax.paper(vmax_deg_s=v), "classical"))
        o40 = _rate(rals_jax.simulate(jax.random.key(0), launches, rals_jax.paper(vmax_deg_s=v), "oracle"))
        rates[v] = (o, c, o40, c40)
        print(f"vmax {v}: noiseless oracle {o:.3f} classical {c:.3f} | 40 dB oracle {o40:.3f} classical {c40:.3f}")
        assert o >= c, f"without noise the oracle must catch at least as many as classical at {v} deg/s"
    for idx in (1, 3):
        assert rates[90.0][idx] < rates[135.0][idx] < rates[180.0][idx], "classical rate must rise with vmax"


def test_fast_search_agrees_with_full_search(launches):
    key = jax.random.key(2)
    for method in ("classical", "oracle"):
        fast = rals_jax.simulate(key, launches, rals_jax.paper(), method)
        full = rals_jax.simulate(key, launches, rals_jax.paper(search="full"), method)
        same = np.mean(
            (np.asarray(fast.caught) == np.asarray(full.caught)) & (np.asarray(fast.cause) == np.asarray(full.cause))
        )
        print(f"{method}: fast and full candidate search agree on {same:.4f} of {N}")
        assert same >= 0.995


def _through(point, t, p0=(3.6, 0.0, 1.1)):
    p0 = np.asarray(p0, np.float64)
    v0 = (np.asarray(point) - p0) / t
    v0[2] += 0.5 * 9.81 * t
    tg = float((v0[2] + np.sqrt(v0[2] ** 2 + 2 * 9.81 * p0[2])) / 9.81)
    return rals_jax.Launches(
        p0=jnp.asarray(p0[None], jnp.float32),
        v0=jnp.asarray(v0[None], jnp.float32),
        tof=jnp.array([t], jnp.float32),
        t_ground=jnp.array([tg], jnp.float32),
        index=jnp.array([0], jnp.int32),
    )


def test_ball_between_samples_is_caught():
    """A ball passing 1 cm from the resting end effector between two samples is caught."""
    cfg = rals_jax.paper(switch_samples=150, noise_mode="absolute")  # the arm never moves
    ee = np.asarray(rals_jax.forward_kinematics(jnp.asarray(cfg.params.robot.q0)), np.float64)
    out = rals_jax.simulate(jax.random.key(0), _through(ee + [0, 0.01, 0], 0.505), cfg, "classical")
    assert bool(out.caught[0]) and int(out.catch_step[0]) == 50
    assert abs(float(out.catch_time_s[0]) - 0.505) < 1e-3
    assert abs(float(out.min_distance_m[0]) - 0.01) < 1e-3
    miss = rals_jax.simulate(jax.random.key(0), _through(ee + [0, 0.03, 0], 0.505), cfg, "classical")
    assert not bool(miss.caught[0]) and abs(float(miss.min_distance_m[0]) - 0.03) < 1e-3


def test_one_compile_serves_traced_parameters(launches):
    small = launches.take(slice(0, 16))
    rals_jax.simulate(jax.random.key(0), small, rals_jax.paper(), "classical")
    before = dict(rollout.TRACES)
    for snr, v, s in ((30.0, 90.0, 5), (55.0, 225.0, 40), (40.0, 45.0, 1)):
        rals_jax.simulate(
            jax.random.key(0), small, rals_jax.paper(snr_db=snr, vmax_deg_s=v, switch_samples=s), "classical"
        )
    assert dict(rollout.TRACES) == before, "changing a traced parameter recompiled"


def test_float64_works(launches):
    f32 = rals_jax.simulate(jax.random.key(0), launches.take(slice(0, 200)), rals_jax.paper(), "oracle")
    with jax.enable_x64(True):
        la64 = jax.tree_util.tree_map(
            lambda a: jnp.asarray(a, jnp.float64) if a.dtype == jnp.float32 else a, launches.take(slice(0, 200))
        )
        o = rals_jax.simulate(jax.random.key(0), la64, rals_jax.paper(), "oracle")
        assert o.min_distance_m.dtype == jnp.float64
        assert np.all(np.isfinite(np.asarray(o.min_distance_m)))
    assert np.mean(np.asarray(o.caught) == np.asarray(f32.caught)) >= 0.98


def test_bad_input(launches):
    cfg = rals_jax.paper()
    with pytest.raises(ValueError, match="unknown method"):
        rals_jax.simulate(jax.random.key(0), launches, cfg, "magic")
    with pytest.raises(ValueError, match="needs a predictor"):
        rals_jax.simulate(jax.random.key(0), launches, cfg, "rals")
    with pytest.raises(ValueError, match="release_error must broadcast"):
        rals_jax.simulate(jax.random.key(0), launches, cfg, "oracle", release_error=np.zeros(5))
    with pytest.raises(ValueError, match="only used by a method whose release is the truth"):
        rals_jax.simulate(jax.random.key(0), launches, cfg, "classical", release_error=np.zeros(6))
    broken = launches.replace(p0=launches.p0[:, :2])
    with pytest.raises(ValueError, match="p0 must have shape"):
        rals_jax.simulate(jax.random.key(0), broken, cfg, "classical")
    with pytest.raises(TypeError):
        rals_jax.simulate(jax.random.key(0), {"p0": 1}, cfg, "classical")
