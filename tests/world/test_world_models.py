"""The world models of docs/model.md §11 (drag, latency, frame drops): physics, pairing, axes, bad input.

Independent computations: the dragged flight against the float64 numpy
RK4 of rals_jax/testing/reference_world.py and against closed-form limits,
the lossy camera at zero latency and zero drops against the paper's camera
bit for bit, and a drag axis of a grid against per-cell ``simulate``.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rals_jax
from rals_jax.engine.axes import Grid
from rals_jax.engine.grid import evaluate_grid
from rals_jax.sim.methods import CLASSICAL, World, resolve_world, world_needs
from rals_jax.testing import reference
from rals_jax.testing import reference_world as rw
from rals_jax.world.flight import DRAG, LIGHT_BALL_K, PARABOLA, TENNIS_BALL_K, drag_k, drag_table
from rals_jax.world.sensing import CAMERA, LOSSY_CAMERA, delay_samples, drop_uniforms

DISCRETE = ("caught", "cause", "catch_step", "has_target")
N = 96
CFG = rals_jax.paper(chunk=128)


@pytest.fixture(scope="module")
def launches():
    return rals_jax.sample_launches(jax.random.key(3), N, CFG)


def _table(p0, v0, k, cfg):
    params = cfg.params.replace(drag_k=k)
    t = jax.jit(jax.vmap(lambda p, v: drag_table(p, v, params, cfg.static)))(p0, v0)
    return np.stack(t.p, -1), np.stack(t.v, -1)


def test_drag_constants_are_the_documented_balls():
    assert abs(TENNIS_BALL_K - rw.drag_k(0.057, 0.066, 0.55)) < 1e-15
    assert abs(LIGHT_BALL_K - rw.drag_k(0.025, 0.066, 0.55)) < 1e-15
    assert round(TENNIS_BALL_K, 4) == 0.0198 and round(LIGHT_BALL_K, 4) == 0.0452
    with pytest.raises(ValueError, match="mass_kg"):
        drag_k(0.0, 0.066, 0.55)


def test_dragged_flight_matches_the_float64_reference(launches):
    p0, v0 = np.asarray(launches.p0[:16]), np.asarray(launches.v0[:16])
    pos, vel = _table(p0, v0, TENNIS_BALL_K, CFG)
    worst_p = worst_v = 0.0
    for i in range(16):
        rp, rv = rw.drag_trajectory(p0[i].astype(np.float64), v0[i].astype(np.float64), TENNIS_BALL_K, 0.01, 150)
        worst_p = max(worst_p, float(np.max(np.abs(pos[i] - rp))))
        worst_v = max(worst_v, float(np.max(np.abs(vel[i] - rv))))
    # float32 rounding over 600 RK4 sub-steps (measured on 64 launches: 8.2e-6 m, 1.1e-5 m/s).
    assert worst_p < 3e-5 and worst_v < 3e-5, (worst_p, worst_v)


def test_dragged_flight_float64_is_the_reference_to_rounding(launches):
    with jax.enable_x64(True):
        cfg = rals_jax.paper()
        p0 = np.asarray(launches.p0[:4], np.float64)
        v0 = np.asarray(launches.v0[:4], np.float64)
        pos, vel = _table(jnp.asarray(p0), jnp.asarray(v0), LIGHT_BALL_K, cfg)
        for i in range(4):
            rp, rv = rw.drag_trajectory(p0[i], v0[i], LIGHT_BALL_K, 0.01, 150)
            np.testing.assert_allclose(pos[i], rp, rtol=0, atol=1e-11)
            np.testing.assert_allclose(vel[i], rv, rtol=0, atol=1e-11)


def test_zero_drag_integrates_the_parabola(launches):
    """RK4 is exact for the drag-free flight (a quadratic): the table is the closed form to rounding."""
    p0, v0 = np.asarray(launches.p0[:8]), np.asarray(launches.v0[:8])
    pos, vel = _table(p0, v0, 0.0, CFG)
    t = np.arange(151) * 0.01
    want = p0[:, None, :] + v0[:, None, :] * t[None, :, None]
    want[..., 2] -= 0.5 * 9.81 * t**2
    # float32 accumulation over 600 sub-steps (measured 3.3e-5 m at 1.5 s; float64 is exact to 1e-12).
    np.testing.assert_allclose(pos, want, rtol=0, atol=1e-4)


def test_drag_makes_the_ball_land_short_and_earlier(launches):
    p0, v0 = np.asarray(launches.p0[:16]), np.asarray(launches.v0[:16])
    pos, _ = _table(p0, v0, TENNIS_BALL_K, CFG)
    free, _ = _table(p0, v0, 0.0, CFG)
    # Toward the robot (-x) the dragged ball is behind the free one at every instant of the flight.
    assert np.all(pos[:, 1:80, 0] > free[:, 1:80, 0])
    # At 0.8 s the tennis ball is 5-30 cm short (docs/model.md §11.1 motivation: 10-20 cm at landing).
    short = pos[:, 80, 0] - free[:, 80, 0]
    assert np.all((short > 0.03) & (short < 0.4)), short


@pytest.mark.slow  # 10 s: the RK4 world's programs; by default test_zero_drag_integrates_the_parabola checks its flight
def test_near_zero_drag_gives_the_parabola_outcomes(launches):
    """drag_k = 1e-9 runs the RK4 model; its outcomes equal the closed-form parabola's."""
    key = jax.random.key(4)
    for m in ("classical", "oracle"):
        a = rals_jax.simulate(key, launches, CFG, m)
        b = rals_jax.simulate(key, launches, rals_jax.paper(chunk=128, drag_k=1e-9), m)
        for v in DISCRETE:
            np.testing.assert_array_equal(np.asarray(getattr(a, v)), np.asarray(getattr(b, v)), err_msg=(m, v))
        np.testing.assert_allclose(np.asarray(a.target_error_m), np.asarray(b.target_error_m), atol=2e-4)


def test_lossy_camera_without_latency_or_drops_is_the_paper_camera(launches):
    """Forced through the lossy camera's per-episode sample fetch: the same outcomes.

    Discrete fields are identical; distances and times agree to float32
    rounding (measured 1.4e-6 m: another program, fused differently by XLA).
    """
    key = jax.random.key(5)
    world = World(PARABOLA, LOSSY_CAMERA)
    for m in ("classical", "oracle"):
        a = rals_jax.simulate(key, launches, CFG, m)
        b = rals_jax.simulate(key, launches, CFG, m, world=world)
        for v in DISCRETE:
            np.testing.assert_array_equal(np.asarray(getattr(a, v)), np.asarray(getattr(b, v)), err_msg=(m, v))
        for v in ("min_distance_m", "catch_time_s", "target_error_m", "start_time_s"):
            np.testing.assert_allclose(np.asarray(getattr(a, v)), np.asarray(getattr(b, v)), atol=1e-5, err_msg=(m, v))


def test_the_world_is_picked_from_the_knobs():
    paper = World()
    assert resolve_world(paper, False, False) == paper
    assert resolve_world(paper, True, False) == World(DRAG, CAMERA)
    assert resolve_world(paper, True, True) == World(DRAG, LOSSY_CAMERA)
    assert world_needs({"drag_k": np.array([0.0, 0.02]), "drop_p": np.zeros(2)}) == (True, False)
    assert world_needs({"latency_s": np.array([0.0]), "drop_p": np.array([0.1])}) == (False, True)


def test_latency_quantisation_rounds_half_up():
    d = np.asarray(delay_samples(jnp.asarray([0.0, 0.004, 0.005, 0.0149, 0.015, 0.03, 0.1], jnp.float32), 0.01))
    assert d.tolist() == [0, 0, 1, 1, 2, 3, 10]


def test_drop_draws_are_per_launch_and_common_across_cells():
    key = jax.random.key(6)
    u = np.asarray(jax.vmap(lambda i: drop_uniforms(key, i, CFG.static))(jnp.arange(200)))
    assert u.shape == (200, 150) and 0.0 <= u.min() and u.max() < 1.0
    assert abs(u.mean() - 0.5) < 0.01
    # The same launch index draws the same frames whatever else is in the batch.
    np.testing.assert_array_equal(u[17], np.asarray(drop_uniforms(key, jnp.int32(17), CFG.static)))
    # Monotone in p: what is lost at 0.1 is lost at 0.3.
    assert np.all((u < 0.3) | ~(u < 0.1))


def test_drops_and_latency_cost_catches(launches):
    key = jax.random.key(8)
    base = float(np.mean(rals_jax.simulate(key, launches, CFG, "classical").caught))
    late = float(
        np.mean(rals_jax.simulate(key, launches, rals_jax.paper(chunk=128, latency_s=0.1), "classical").caught)
    )
    assert late < base, (late, base)


def test_a_drag_axis_equals_per_cell_simulate(launches):
    grid = Grid(axes={"method": ["classical", "oracle"], "drag_k": [TENNIS_BALL_K, LIGHT_BALL_K]}, n_launches=N)
    ds = evaluate_grid(grid, CFG, 9, launches=launches)
    noise = jax.random.fold_in(jax.random.key(9), 1)
    assert ds["drag_k"].attrs["units"] == "1/m"
    for m in ("classical", "oracle"):
        for k in (TENNIS_BALL_K, LIGHT_BALL_K):
            out = rals_jax.simulate(noise, launches, rals_jax.paper(chunk=128, drag_k=k), m)
            cell = ds.sel({"method_name": m, "drag_k": k})
            for v in DISCRETE:
                np.testing.assert_array_equal(cell[v].values, np.asarray(getattr(out, v)), err_msg=(m, k, v))
    # A lighter ball is harder to catch for the anticipating oracle (its parabola prior is further off).
    rate = ds["caught"].mean("launch")
    light = float(rate.sel({"method_name": "oracle", "drag_k": LIGHT_BALL_K}))
    assert light < float(rate.sel({"method_name": "oracle", "drag_k": TENNIS_BALL_K}))


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"drag_k": -0.1}, "drag_k"),
        ({"drag_k": float("nan")}, "drag_k"),
        ({"drag_k": float("inf")}, "drag_k"),
        ({"drag_k": 11.0}, "drag_k"),
        ({"drag_k": True}, "drag_k"),
        ({"latency_s": -0.01}, "latency_s"),
        ({"latency_s": 1.5}, "latency_s"),
        ({"latency_s": "10ms"}, "latency_s"),
        ({"drop_p": 1.0}, "drop_p"),
        ({"drop_p": -0.1}, "drop_p"),
        ({"drop_p": float("nan")}, "drop_p"),
        ({"prior_scale": -1.0}, "prior_scale"),
        ({"prior_scale": float("inf")}, "prior_scale"),
        ({"drag_substeps": 0}, "drag_substeps"),
        ({"drag_substeps": 65}, "drag_substeps"),
        ({"drag_substeps": 4.0}, "drag_substeps"),
    ],
)
def test_bad_world_values_are_refused_by_paper(kw, match):
    with pytest.raises(ValueError, match=match):
        rals_jax.paper(**kw)


@pytest.mark.parametrize(
    "axis, value",
    [("drag_k", -0.01), ("latency_s", 2.0), ("drop_p", 1.0), ("drop_p", -0.5), ("prior_scale", -2.0)],
)
def test_bad_world_axis_values_are_refused_before_compiling(axis, value):
    from rals_jax.engine.runner import TRACES

    before = dict(TRACES)
    grid = Grid(axes={"method": ["classical"], axis: [0.0, value]}, n_launches=8)
    with pytest.raises(ValueError, match=axis):
        evaluate_grid(grid, CFG, 0)
    assert dict(TRACES) == before


def test_replace_params_refuses_bad_world_values():
    with pytest.raises(ValueError, match="drop_p"):
        CFG.replace_params(drop_p=1.2)


def test_simulate_episode_refuses_a_world_that_would_ignore_the_knobs(launches):
    """Refused before anything compiles: the drag world is passed explicitly to simulate_episode."""
    cfg = rals_jax.paper(drag_k=TENNIS_BALL_K)
    z = jnp.zeros((150, 3))
    est = jnp.zeros(6)
    with pytest.raises(ValueError, match="World\\(drag"):
        rals_jax.simulate_episode(
            launches.p0[0], launches.v0[0], launches.t_ground[0], z, est, False, cfg.params, cfg.static
        )


def test_path_reachable_counts_what_drag_moves_out_of_reach(launches):
    """Against the float64 reference: the dragged path sampled every 1 ms, tested with its IK."""
    ok0 = rals_jax.path_reachable(launches, CFG)
    # Launches are validated drag-free: all but ones reachable only between 1 ms points stay reachable.
    assert ok0.mean() >= 0.98
    cfg = rals_jax.paper(drag_k=LIGHT_BALL_K)
    ok = rals_jax.path_reachable(launches, cfg)
    assert ok.mean() < ok0.mean() - 0.1  # a light ball falls short of a good part of the box
    for i in range(24):
        p0, v0 = np.asarray(launches.p0[i], np.float64), np.asarray(launches.v0[i], np.float64)
        pos, vel = rw.drag_trajectory(p0, v0, LIGHT_BALL_K, 0.01, 150)
        t_land = rw.landing_time_drag(p0, v0, LIGHT_BALL_K, 0.01, 150)
        s = np.arange(10)[:, None] * 1e-3
        pts = [pos[k] + vel[k] * s - np.outer(0.5 * 9.81 * s[:, 0] ** 2, [0, 0, 1]) for k in range(151)]
        t = (np.arange(151)[:, None] * 0.01 + s[:, 0]).ravel()
        pts = np.concatenate(pts)[t <= t_land]
        assert bool(ok[i]) == any(reference.reachable(p) for p in pts), i


@pytest.mark.slow  # 17 s: the recorded scan of the fused program compiles on its own
def test_trace_episodes_of_the_fused_method_equals_simulate(launches):
    """trace_episodes measures the same calibrated prior as simulate, so the outcomes are the same."""
    key = jax.random.key(10)
    cfg = rals_jax.paper(chunk=128, drop_p=0.1)
    la = launches.take(slice(0, 32))
    out = rals_jax.simulate(key, la, cfg, "fused", predictor=_last_sample)
    traced, trace = rals_jax.trace_episodes(key, la, cfg, "fused", predictor=_last_sample)
    for v in DISCRETE:
        np.testing.assert_array_equal(np.asarray(getattr(out, v)), np.asarray(getattr(traced, v)), err_msg=v)
    # No switch: the filter has an estimate from the first instant (its prior) on.
    assert bool(np.all(np.asarray(trace.has_estimate)[:, 0]))


def _last_sample(obs):
    return obs[-1]


def test_tennis_ball_preset_is_the_paper_with_drag():
    cfg = rals_jax.tennis_ball(snr_db=30.0)
    assert cfg.params.drag_k == TENNIS_BALL_K and cfg.params.snr_db == 30.0
    from rals_jax.estimate.model_io import config_to_dict

    plain = cfg.replace(params=cfg.params.replace(drag_k=0.0))
    assert config_to_dict(plain) == config_to_dict(rals_jax.paper(snr_db=30.0))


@pytest.mark.slow  # 11 s: a batch-of-one rollout compiles for its own shape
def test_simulate_episode_runs_in_the_world_it_asks_for(launches):
    """Noise-free (300 dB, zero draws), simulate_episode in the drag world gives simulate's outcome."""
    cfg = rals_jax.paper(drag_k=TENNIS_BALL_K, snr_db=300.0)
    one = launches.take(slice(0, 1))
    out = rals_jax.simulate_episode(
        one.p0[0],
        one.v0[0],
        one.t_ground[0],
        jnp.zeros((150, 3)),
        jnp.zeros(6),
        False,
        cfg.params,
        cfg.static,
        method=CLASSICAL,
        world=World(DRAG, CAMERA),
    )
    want = rals_jax.simulate(jax.random.key(0), one, cfg, "classical")
    for v in DISCRETE:
        assert int(getattr(out, v)) == int(np.asarray(getattr(want, v))[0]), v
