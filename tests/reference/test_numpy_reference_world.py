"""Tests of the §11 numpy reference (rals_jax/testing/reference_world.py).

They check the reference itself against independent computation: closed
forms of 1-D quadratic drag, a much finer integration, numpy's lstsq, a
direct solve of the augmented normal equations, hand-made target cases and
the §1-§10 reference (reference.simulate_episode), which the §11 episode
must reproduce exactly with every new knob at its default.
"""

import math

import numpy as np
import pytest

from rals_jax.testing import reference as R
from rals_jax.testing import reference_world as W

G = R.PAPER["g"]
DT = R.PAPER["dt"]
H = R.PAPER["horizon"]
TENNIS_K = 0.0198
LIGHT_K = 0.0452


def _valid_launches(n, seed):
    """n valid paper launches, each with its flight noise, drop uniforms and a
    noisy release estimate (the truth plus a few cm / dm/s of error)."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        p0, v0, _ = R.sample_uniform_launch(rng.random(6))
        code, _ = R.classify_launch(p0, v0)
        if code != R.LAUNCH_VALID:
            continue
        z_B = rng.standard_normal((H, 3))
        u_drop = rng.random(H)
        err = rng.normal(0.0, 1.0, 6) * np.array([0.02, 0.02, 0.02, 0.1, 0.1, 0.1])
        rel = np.concatenate([p0, v0]) + err
        out.append((p0, v0, z_B, u_drop, rel))
    return out


@pytest.fixture(scope="module")
def launches():
    return _valid_launches(6, seed=11)


def _same_outcome(a, b):
    for key in ("caught", "catch_time_s", "catch_step", "min_distance_m", "start_time_s", "cause"):
        assert a[key] == b[key], (key, a[key], b[key])
    if a["last_target"] is None:
        assert b["last_target"] is None
    else:
        np.testing.assert_array_equal(a["last_target"], b["last_target"])


# --------------------------------------------------------------------------
# §11.1 drag: constant, integration, landing
# --------------------------------------------------------------------------


def test_drag_k_presets():
    # docs/model.md §11.1: tennis ball 0.0198 1/m, light ball 0.0452 1/m.
    assert W.drag_k(0.057, 0.066, 0.55) == pytest.approx(TENNIS_K, abs=5e-5)
    assert W.drag_k(0.025, 0.066, 0.55) == pytest.approx(LIGHT_K, abs=5e-5)
    area = math.pi * 0.066**2 / 4.0
    assert W.drag_k(0.057, 0.066, 0.55, air_density=1.0) == pytest.approx(0.55 * area / (2 * 0.057), rel=1e-14)


def test_drag_trajectory_k0_is_the_parabola():
    p0 = np.array([3.6, 0.05, 1.1])
    v0 = np.array([-6.0, 0.3, 3.0])
    pos, vel = W.drag_trajectory(p0, v0, 0.0, DT, H, substeps=4, g=G)
    assert pos.shape == (H + 1, 3) and vel.shape == (H + 1, 3)
    for j in range(H + 1):
        np.testing.assert_allclose(pos[j], R.ball_position(p0, v0, j * DT), rtol=0, atol=1e-12)
        np.testing.assert_allclose(vel[j], R.ball_velocity(v0, j * DT), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(pos[0], p0)
    np.testing.assert_array_equal(vel[0], v0)


def test_drag_trajectory_vertical_fall_closed_form():
    # Dropped from rest: v = -vt tanh(g t / vt), z = z0 - vt^2/g ln cosh(g t / vt).
    k = 0.3  # strong drag so that the closed form differs a lot from free fall
    vt = math.sqrt(G / k)
    pos, vel = W.drag_trajectory([0.0, 0.0, 50.0], [0.0, 0.0, 0.0], k, DT, H, substeps=4, g=G)
    for j in range(H + 1):
        t = j * DT
        assert vel[j, 2] == pytest.approx(-vt * math.tanh(G * t / vt), abs=1e-9)
        assert pos[j, 2] == pytest.approx(50.0 - vt**2 / G * math.log(math.cosh(G * t / vt)), abs=1e-9)
    # rising ball: v = vt tan(a - g t / vt), a = atan(v0 / vt), while it rises
    v_up = 8.0
    pos, vel = W.drag_trajectory([0.0, 0.0, 0.0], [0.0, 0.0, v_up], k, DT, 40, substeps=4, g=G)
    a = math.atan(v_up / vt)
    for j in range(41):
        t = j * DT
        if a - G * t / vt <= 0.0:
            break
        assert vel[j, 2] == pytest.approx(vt * math.tan(a - G * t / vt), abs=1e-9)
        assert pos[j, 2] == pytest.approx(vt**2 / G * math.log(math.cos(a - G * t / vt) / math.cos(a)), abs=1e-9)


def test_drag_trajectory_horizontal_closed_form():
    # No gravity: v = v0 / (1 + k v0 t), x = ln(1 + k v0 t) / k.
    k, v_x = 0.5, 7.0
    pos, vel = W.drag_trajectory([0.0, 0.0, 0.0], [v_x, 0.0, 0.0], k, DT, H, substeps=4, g=0.0)
    for j in range(H + 1):
        t = j * DT
        # k v = 3.5 1/s: strong enough for the RK4 truncation to show (~1e-10)
        assert vel[j, 0] == pytest.approx(v_x / (1.0 + k * v_x * t), rel=1e-9)
        assert pos[j, 0] == pytest.approx(math.log(1.0 + k * v_x * t) / k, abs=1e-9)
    assert np.all(pos[:, 1:] == 0.0) and np.all(vel[:, 1:] == 0.0)


def test_drag_trajectory_against_fine_integration_tennis_ball():
    # A tennis ball over the whole horizon (1.5 s): 4 sub-steps against 200
    # (measured against 1000 while writing this: 3.4e-13 m, 1.3e-13 m/s),
    # and against the Richardson extrapolation of 4 and 8 sub-steps.
    p0 = np.array([3.6, 0.05, 1.1])
    v0 = np.array([-6.0, 0.3, 3.0])
    pos4, vel4 = W.drag_trajectory(p0, v0, TENNIS_K, DT, H, substeps=4)
    pos8, vel8 = W.drag_trajectory(p0, v0, TENNIS_K, DT, H, substeps=8)
    posf, velf = W.drag_trajectory(p0, v0, TENNIS_K, DT, H, substeps=200)
    # rounding level: the truncation error of 4 sub-steps is below 1e-12 m
    assert np.max(np.abs(pos4 - posf)) < 2e-12
    assert np.max(np.abs(vel4 - velf)) < 2e-12
    rich = pos8 + (pos8 - pos4) / 15.0
    assert np.max(np.abs(pos4 - rich)) < 2e-12
    # one sub-step is already within 1e-10 m (the order test below: / 16 per halving)
    pos1, _ = W.drag_trajectory(p0, v0, TENNIS_K, DT, H, substeps=1)
    assert np.max(np.abs(pos1 - posf)) < 2e-10
    # and drag matters: far from the parabola (cm after 1 s)
    par = np.array([R.ball_position(p0, v0, j * DT) for j in range(H + 1)])
    assert np.max(np.abs(pos4 - par)) > 0.05


def test_drag_trajectory_is_fourth_order():
    # Strong drag (k = 2 1/m, fast ball) so the truncation error beats rounding:
    # halving the sub-step divides the error by about 2^4.
    p0 = np.array([3.6, 0.0, 1.1])
    v0 = np.array([-12.0, 1.0, 6.0])
    k = 2.0
    ref, _ = W.drag_trajectory(p0, v0, k, DT, H, substeps=64)
    errs = [np.max(np.abs(W.drag_trajectory(p0, v0, k, DT, H, substeps=s)[0] - ref)) for s in (1, 2, 4)]
    for coarse, fine in zip(errs[:-1], errs[1:], strict=True):
        assert 12.0 < coarse / fine < 20.0, errs


def test_drag_energy_decreases_and_velocity_signs_hold():
    rng = np.random.default_rng(3)
    for _ in range(5):
        p0, v0, _ = R.sample_uniform_launch(rng.random(6))
        for k in (TENNIS_K, LIGHT_K):
            pos, vel = W.drag_trajectory(p0, v0, k, DT, H)
            energy = 0.5 * np.sum(vel * vel, axis=1) + G * pos[:, 2]
            assert np.all(np.diff(energy) < 0.0)
            for axis in (0, 1):
                if v0[axis] != 0.0:
                    assert np.all(np.sign(vel[:, axis]) == np.sign(v0[axis]))
                    assert np.all(np.diff(np.abs(vel[:, axis])) < 0.0)
            # a falling ball never rises again
            falling = np.nonzero(vel[:, 2] < 0.0)[0]
            assert np.all(vel[falling[0] :, 2] < 0.0)


def _landing_point(pos, t_land):
    j = int(math.floor(t_land / DT))
    s = t_land / DT - j
    return pos[j] + (pos[j + 1] - pos[j]) * s


def test_dragged_ball_lands_short():
    # A 5 m/s throw at 45 degrees toward the robot, tennis ball.
    p0 = np.array([3.6, 0.0, 1.1])
    v0 = 5.0 * np.array([-math.sqrt(0.5), 0.0, math.sqrt(0.5)])
    pos, _ = W.drag_trajectory(p0, v0, TENNIS_K, DT, H)
    t_land = W.landing_time_drag(p0, v0, TENNIS_K, DT, H)
    tg = R.t_ground(p0, v0)
    range_drag = np.linalg.norm((_landing_point(pos, t_land) - p0)[:2])
    range_free = np.linalg.norm((R.ball_position(p0, v0, tg) - p0)[:2])
    # measured: 3.244 m against 3.378 m (13.4 cm, 4.0 % short); 2.3 ms earlier
    assert 0.12 < range_free - range_drag < 0.15
    assert 0.0015 < tg - t_land < 0.003
    # every dragged instant is short of the parabola's horizontal travel
    par = np.array([R.ball_position(p0, v0, j * DT) for j in range(H + 1)])
    assert np.all(pos[1:, 0] > par[1:, 0])


def test_landing_time_linear_in_z():
    rng = np.random.default_rng(4)
    for _ in range(5):
        p0, v0, _ = R.sample_uniform_launch(rng.random(6))
        # k = 0: linear interpolation of the exact parabola, within g dt^2 / 8 in z
        t_land = W.landing_time_drag(p0, v0, 0.0, DT, H)
        tg = R.t_ground(p0, v0)
        assert t_land <= tg + 1e-12
        assert tg - t_land < (G * DT * DT / 8.0) / abs(R.ball_velocity(v0, tg)[2]) + 1e-9
        # drag: the interpolation of the RK4 instants, by hand
        pos, _ = W.drag_trajectory(p0, v0, LIGHT_K, DT, H)
        t_land = W.landing_time_drag(p0, v0, LIGHT_K, DT, H)
        j = int(np.nonzero(pos[:, 2] <= 0.0)[0][0]) - 1
        assert pos[j, 2] > 0.0 >= pos[j + 1, 2]
        assert t_land == pytest.approx((j + pos[j, 2] / (pos[j, 2] - pos[j + 1, 2])) * DT, abs=1e-15)
    # no landing within the horizon: capped at H dt
    assert W.landing_time_drag([0, 0, 100.0], [0, 0, 0.0], TENNIS_K, DT, H) == H * DT


# --------------------------------------------------------------------------
# §11.4 / §11.5 fits
# --------------------------------------------------------------------------


def _noisy_samples(rng, n, idx=None):
    p0 = np.array([3.6, 0.05, 1.1])
    v0 = np.array([-5.0, 0.3, 3.5])
    j = np.arange(1, n + 1) if idx is None else np.asarray(idx)
    times = j * DT
    pos = np.array([R.ball_position(p0, v0, t) for t in times]).reshape(-1, 3)
    return times, pos + rng.normal(0.0, 0.01, (len(j), 3)), p0, v0


def test_fit_release_no_prior_is_lstsq():
    rng = np.random.default_rng(5)
    for n, idx in ((2, None), (7, None), (30, None), (5, [3, 4, 9, 17, 40])):
        times, pos, _, _ = _noisy_samples(rng, n, idx)
        p0, v0, ok = W.fit_release(times, pos)
        assert ok
        for a in range(3):
            A = np.stack([np.ones_like(times), times], axis=1)
            y = pos[:, a] + (0.5 * G * times**2 if a == 2 else 0.0)
            sol, *_ = np.linalg.lstsq(A, y, rcond=None)
            np.testing.assert_allclose([p0[a], v0[a]], sol, rtol=0, atol=1e-9)
        rp, rv = R.fit_parabola(times, pos)
        np.testing.assert_allclose(p0, rp, rtol=0, atol=1e-9)
        np.testing.assert_allclose(v0, rv, rtol=0, atol=1e-9)


def test_fit_release_infinite_prior_is_no_prior():
    rng = np.random.default_rng(6)
    times, pos, _, _ = _noisy_samples(rng, 9)
    prior = (rng.normal(size=6), np.full(6, np.inf), np.full(3, 0.01))
    a = W.fit_release(times, pos, prior=prior)
    b = W.fit_release(times, pos)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert a[2] and b[2]


def test_fit_release_zero_prior_is_the_prior():
    rng = np.random.default_rng(7)
    mean = rng.normal(size=6)
    for n in (0, 1, 5):
        times, pos, _, _ = _noisy_samples(rng, n)
        p0, v0, ok = W.fit_release(times, pos, prior=(mean, np.zeros(6), np.full(3, 0.01)))
        assert ok
        np.testing.assert_array_equal(np.concatenate([p0, v0]), mean)


def _augmented_solve(times, pos, mean, var, sigma):
    """Posterior mean from the stacked least squares [H/sigma; Lambda0^1/2]."""
    theta = np.zeros(6)
    for a in range(3):
        rows = [np.array([1.0, t]) / sigma[a] for t in times]
        rhs = [(pos[j, a] + (0.5 * G * times[j] ** 2 if a == 2 else 0.0)) / sigma[a] for j in range(len(times))]
        for i, idx in enumerate((a, 3 + a)):
            if np.isfinite(var[idx]):
                e = np.zeros(2)
                e[i] = 1.0 / math.sqrt(var[idx])
                rows.append(e)
                rhs.append(mean[idx] / math.sqrt(var[idx]))
        sol, *_ = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)
        theta[a], theta[3 + a] = sol
    return theta


def test_fit_release_finite_prior_matches_augmented_normal_equations():
    rng = np.random.default_rng(8)
    sigma = np.array([0.02, 0.005, 0.01])
    for n in (0, 1, 2, 6, 25):
        times, pos, p_true, v_true = _noisy_samples(rng, n)
        mean = np.concatenate([p_true, v_true]) + rng.normal(0.0, 0.05, 6)
        var = rng.uniform(0.01, 0.2, 6) ** 2
        var[4] = np.inf  # one axis with a half-informative prior
        if n == 0:
            var[4] = 0.5  # with no sample each axis needs two finite variances
        p0, v0, ok = W.fit_release(times, pos, prior=(mean, var, sigma))
        assert ok
        expect = _augmented_solve(times, pos, mean, var, sigma)
        np.testing.assert_allclose(np.concatenate([p0, v0]), expect, rtol=0, atol=1e-9)
        if n == 0:
            np.testing.assert_allclose(np.concatenate([p0, v0]), mean, rtol=0, atol=1e-15)


def test_fit_release_mixed_exact_prior_is_the_limit():
    # Variance 0 on p0 only: the limit of a vanishing variance.
    rng = np.random.default_rng(9)
    times, pos, p_true, v_true = _noisy_samples(rng, 4)
    sigma = np.full(3, 0.01)
    mean = np.concatenate([p_true, v_true]) + 0.03
    var0 = np.array([0.0, 0.0, 0.0, 0.04, np.inf, 0.04])
    var_eps = np.where(var0 == 0.0, 1e-16, var0)
    a = W.fit_release(times, pos, prior=(mean, var0, sigma))
    b = W.fit_release(times, pos, prior=(mean, var_eps, sigma))
    np.testing.assert_array_equal(a[0], mean[:3])
    np.testing.assert_allclose(a[1], b[1], rtol=0, atol=1e-9)


def test_fit_release_ok_rule():
    rng = np.random.default_rng(10)
    mean = rng.normal(size=6)
    sigma = np.full(3, 0.01)
    inf6 = np.full(6, np.inf)
    cases = [
        (0, None, False),
        (1, None, False),
        (2, None, True),
        (0, inf6, False),
        (1, inf6, False),
        (0, np.full(6, 0.1), True),  # 0 samples + 2 finite variances per axis
        (0, np.array([0.1, 0.1, 0.1, np.inf, np.inf, np.inf]), False),
        (1, np.array([0.1, 0.1, 0.1, np.inf, np.inf, np.inf]), True),
        (1, np.array([0.0, 0.0, 0.0, np.inf, np.inf, np.inf]), True),
        (1, np.array([0.1, 0.1, np.inf, np.inf, np.inf, np.inf]), False),  # z axis has 1 + 0
    ]
    for n, var, ok_expected in cases:
        times, pos, _, _ = _noisy_samples(rng, n)
        prior = None if var is None else (mean, var, sigma)
        p0, v0, ok = W.fit_release(times, pos, prior=prior)
        assert ok == ok_expected, (n, var)
        if ok:
            assert np.all(np.isfinite(p0)) and np.all(np.isfinite(v0))
    # one sample and exact p0: v0 = (y - p0 - ...) / t exactly
    times, pos, _, _ = _noisy_samples(rng, 1)
    p0, v0, ok = W.fit_release(times, pos, prior=(mean, np.array([0, 0, 0, np.inf, np.inf, np.inf]), sigma))
    expect = (pos[0] + np.array([0.0, 0.0, 0.5 * G * times[0] ** 2]) - mean[:3]) / times[0]
    np.testing.assert_allclose(v0, expect, rtol=1e-12)


# --------------------------------------------------------------------------
# §11.6 time-aware target
# --------------------------------------------------------------------------


def _arm_time_by_hand(c, q, vmax):
    best = math.inf
    qs, valid = R.ik(c)
    for i in range(2):
        if valid[i]:
            np.testing.assert_allclose(R.fk(qs[i]), c, atol=1e-10)
            best = min(best, max(abs(qs[i][j] - q[j]) for j in range(3)) / vmax)
    return best


def test_time_aware_target_disagrees_with_nearest():
    # The estimated ball passes exactly through the end effector at t = 0.05 s
    # moving down and toward the robot: the nearest rule takes that point
    # (m = 5, margin 0.05 s); a point 4 instants later, 2.3 cm away, leaves
    # more time to spare (m = 9, margin 0.058 s).
    q0 = R.PAPER_ROBOT["q0"]
    ee = R.fk(q0)
    vmax = np.deg2rad(135.0)
    tc = 0.05
    v0 = np.array([-0.3, 0.0, -0.3 + G * tc])
    p0 = ee - v0 * tc + np.array([0.0, 0.0, 0.5 * G * tc * tc])
    near = R.select_target(p0, v0, 0, ee)
    timed = W.select_target_time_aware(p0, v0, 0, q0, vmax)
    np.testing.assert_allclose(near, R.ball_position(p0, v0, 5 * DT), atol=1e-15)
    np.testing.assert_allclose(near, ee, atol=1e-12)
    np.testing.assert_allclose(timed, R.ball_position(p0, v0, 9 * DT), atol=1e-15)
    margins = {}
    for m in range(1, 121):
        c = R.ball_position(p0, v0, m * DT)
        if R.reachable(c):
            margins[m] = m * DT - _arm_time_by_hand(c, q0, vmax)
    assert max(margins, key=lambda m: (margins[m], -m)) == 9
    assert margins[9] > margins[5] + 0.005
    assert W.arm_time(near, q0, vmax) < 1e-9


def test_time_aware_target_when_nothing_is_in_time_and_ties():
    # A slow arm: every candidate is late; the target is the one missed by the least.
    q0 = R.PAPER_ROBOT["q0"]
    vmax = np.deg2rad(5.0)
    p0 = np.array([3.6, 0.05, 1.1])
    v0 = np.array([-5.0, 0.2, 3.6])
    k = 10
    timed = W.select_target_time_aware(p0, v0, k, q0, vmax)
    margins = {}
    for m in range(k + 1, k + 121):
        c = R.ball_position(p0, v0, m * DT)
        if R.reachable(c):
            margins[m] = (m - k) * DT - _arm_time_by_hand(c, q0, vmax)
    assert margins and max(margins.values()) < 0.0
    best = max(margins, key=lambda m: (margins[m], -m))
    np.testing.assert_allclose(timed, R.ball_position(p0, v0, best * DT), atol=1e-15)
    # no reachable candidate: None
    assert W.select_target_time_aware(p0, -v0, k, q0, vmax) is None
    # before release the first candidate is m = 1
    assert W.select_target_time_aware(p0, v0, -16, q0, np.deg2rad(135.0)) is not None


# --------------------------------------------------------------------------
# §11 episode: paper defaults, Kalman, fused
# --------------------------------------------------------------------------

_SETTINGS = [(40.0, 135.0, 20), (30.0, 90.0, 5), (50.0, 180.0, 1), (36.0, 135.0, 30)]


def _run_paper_equality(launch_list):
    for i, (p0, v0, z_B, u_drop, rel) in enumerate(launch_list):
        snr, vmax_deg, S = _SETTINGS[i % len(_SETTINGS)]
        vmax = np.deg2rad(vmax_deg)
        for method in ("classical", "rals", "oracle"):
            est = np.concatenate([p0, v0]) if method == "oracle" else rel
            a = R.simulate_episode(p0, v0, method, z_B, snr, vmax, S, release_estimate=est)
            b = W.simulate_episode_world(p0, v0, method, z_B, u_drop, snr, vmax, S, release_estimate=est)
            _same_outcome(a, b)


def test_defaults_equal_paper_reference(launches):
    _run_paper_equality(launches[:4])


@pytest.mark.slow
def test_defaults_equal_paper_reference_20_per_method():
    _run_paper_equality(_valid_launches(20, seed=12))


def test_kalman_equals_classical(launches):
    for p0, v0, z_B, u_drop, _ in launches[:3]:
        a = W.simulate_episode_world(p0, v0, "classical", z_B, u_drop, 40.0, np.deg2rad(135.0), 10)
        b = W.simulate_episode_world(p0, v0, "kalman", z_B, u_drop, 40.0, np.deg2rad(135.0), 10)
        for key in ("caught", "catch_step", "cause"):
            assert a[key] == b[key]
        for key in ("catch_time_s", "min_distance_m", "start_time_s"):
            assert a[key] == pytest.approx(b[key], abs=1e-9)
        np.testing.assert_allclose(a["last_target"], b["last_target"], atol=1e-9)


def test_fused_exact_prior_is_rals_without_switch(launches):
    # prior_scale = 0: the prediction is trusted exactly for the whole episode,
    # which is rals whose switch never comes (S past the horizon).
    p0, v0, z_B, u_drop, rel = launches[0]
    var = np.full(6, 0.05**2)
    a = R.simulate_episode(p0, v0, "rals", z_B, 40.0, np.deg2rad(135.0), H, release_estimate=rel)
    b = W.simulate_episode_world(
        p0,
        v0,
        "fused",
        z_B,
        u_drop,
        40.0,
        np.deg2rad(135.0),
        20,
        release_estimate=rel,
        release_var=var,
        prior_scale=0.0,
    )
    _same_outcome(a, b)


def test_fused_without_prior_is_kalman_from_two_samples(launches):
    # Infinite prior variances: fused is the flight-only filter, from 2 samples.
    p0, v0, z_B, u_drop, rel = launches[1]
    a = W.simulate_episode_world(p0, v0, "kalman", z_B, u_drop, 40.0, np.deg2rad(135.0), 2)
    b = W.simulate_episode_world(
        p0, v0, "fused", z_B, u_drop, 40.0, np.deg2rad(135.0), 20, release_estimate=rel, release_var=np.full(6, np.inf)
    )
    _same_outcome(a, b)


def test_fused_trace_is_the_posterior(launches):
    p0, v0, z_B, u_drop, rel = launches[2]
    var = np.array([0.02, 0.02, 0.02, 0.1, 0.1, 0.1]) ** 2
    scale = 2.0
    out = W.simulate_episode_world(
        p0,
        v0,
        "fused_time",
        z_B,
        u_drop,
        40.0,
        np.deg2rad(135.0),
        20,
        release_estimate=rel,
        release_var=var,
        prior_scale=scale,
        latency_s=0.02,
        trace=True,
    )
    _, sigma_B = R.noise_sigmas(p0, v0, 40.0)
    for step in out["trace"]:
        k = step["k"]
        assert step["held"] == list(range(1, max(k - 2, 0) + 1))
        times = np.array([j * DT for j in step["held"]])
        obs = np.array(
            [R.ball_position(p0, v0, t) + sigma_B * z_B[j - 1] for j, t in zip(step["held"], times, strict=True)]
        )
        expect = _augmented_solve(times, obs.reshape(-1, 3), rel, var * scale, sigma_B)
        np.testing.assert_allclose(np.concatenate(step["estimate"]), expect, rtol=0, atol=1e-9)
        if k <= 2:
            np.testing.assert_allclose(np.concatenate(step["estimate"]), rel, atol=1e-15)
    assert out["trace"][0]["k"] == R.PAPER["L"] - R.PAPER["T"]


# --------------------------------------------------------------------------
# §11.2 latency, §11.3 drops
# --------------------------------------------------------------------------


def test_latency_quantisation():
    assert W.latency_samples(0.0) == 0
    assert W.latency_samples(0.004) == 0
    assert W.latency_samples(0.005) == 1  # round half up
    assert W.latency_samples(0.015) == 2  # the docs' example
    assert W.latency_samples(0.03) == 3
    assert W.latency_samples(1.0) == 100


def _by_k(out):
    return {step["k"]: step for step in out["trace"]}


@pytest.mark.parametrize("method, noisy", [("classical", False), ("fused", True)])
def test_latency_delays_the_estimate(launches, method, noisy):
    # Dragged flight (so the fit depends on which samples it holds).
    p0, v0, z_B, u_drop, rel = launches[3]
    z = z_B if noisy else np.zeros_like(z_B)
    d = 3
    kw = dict(release_estimate=rel, release_var=np.full(6, 0.03**2), drag_k=LIGHT_K, trace=True)
    a = _by_k(W.simulate_episode_world(p0, v0, method, z, u_drop, 40.0, np.deg2rad(135.0), 2, **kw))
    b = _by_k(W.simulate_episode_world(p0, v0, method, z, u_drop, 40.0, np.deg2rad(135.0), 2, latency_s=0.03, **kw))
    compared = 0
    for k, step in b.items():
        if k - d in a:
            assert step["held"] == a[k - d]["held"]
            if step["estimate"] is not None and a[k - d]["estimate"] is not None:
                np.testing.assert_array_equal(step["estimate"][0], a[k - d]["estimate"][0])
                np.testing.assert_array_equal(step["estimate"][1], a[k - d]["estimate"][1])
                compared += 1
        if method == "classical":
            # the switch at S_eff = 2 waits until two samples are held (k = 5)
            assert (step["estimate"] is None) == (k < 2 + d)
    assert compared > 20


def test_drops_above_p_change_nothing(launches):
    p0, v0, z_B, _, rel = launches[4]
    p = 0.3
    u_high = p + (1.0 - p) * np.random.default_rng(13).random(H)
    for method in ("classical", "rals"):
        a = R.simulate_episode(p0, v0, method, z_B, 40.0, np.deg2rad(135.0), 20, release_estimate=rel)
        b = W.simulate_episode_world(
            p0, v0, method, z_B, u_high, 40.0, np.deg2rad(135.0), 20, release_estimate=rel, drop_p=p
        )
        _same_outcome(a, b)


def test_dropped_sample_changes_the_estimate(launches):
    p0, v0, z_B, _, rel = launches[5]
    j_lost = 4
    u = np.ones(H)
    u[j_lost - 1] = 0.05
    kw = dict(trace=True)
    a = _by_k(W.simulate_episode_world(p0, v0, "classical", z_B, None, 40.0, np.deg2rad(135.0), 2, **kw))
    b = _by_k(W.simulate_episode_world(p0, v0, "classical", z_B, u, 40.0, np.deg2rad(135.0), 2, drop_p=0.1, **kw))
    _, sigma_B = R.noise_sigmas(p0, v0, 40.0)
    changed = 0
    for k, step in b.items():
        if k < 1:
            continue
        assert step["held"] == [j for j in range(1, k + 1) if j != j_lost]
        if k < j_lost:
            if k >= 2:
                np.testing.assert_array_equal(step["estimate"][0], a[k]["estimate"][0])
            continue
        # k = 4 holds 1, 2, 3; from then on the fit never includes sample 4
        times = np.array([j * DT for j in step["held"]])
        obs = np.array(
            [R.ball_position(p0, v0, t) + sigma_B * z_B[j - 1] for j, t in zip(step["held"], times, strict=True)]
        )
        rp, rv = R.fit_parabola(times, obs)
        np.testing.assert_array_equal(step["estimate"][0], rp)
        np.testing.assert_array_equal(step["estimate"][1], rv)
        if k in a and a[k]["estimate"] is not None:
            if np.max(np.abs(step["estimate"][1] - a[k]["estimate"][1])) > 1e-12:
                changed += 1
    assert changed >= 5


# --------------------------------------------------------------------------
# §11.1 in the episode
# --------------------------------------------------------------------------


def test_dragged_world_tends_to_the_paper_world(launches):
    # The drag branch with a vanishing k against reference.py's parabola world.
    for p0, v0, _, _, _ in launches[:3]:
        _, _, t_land, t_out, sigma_B, target_error = W._dragged_world(p0, v0, 1e-12, 40.0, None, 4)
        tg = R.t_ground(p0, v0)
        assert abs(t_land - tg) < 1e-4
        _, sigma_paper = R.noise_sigmas(p0, v0, 40.0)
        np.testing.assert_allclose(sigma_B, sigma_paper, rtol=1e-6)
        t_exit = R.exit_time(p0, v0)
        assert t_exit + DT < t_out <= t_exit + 2 * DT + 1e-12 or t_out == pytest.approx(t_land)
        rng = np.random.default_rng(14)
        for _ in range(3):
            t = rng.uniform(0.1, 0.9 * tg)
            point = R.ball_position(p0, v0, t) + rng.normal(0.0, 0.05, 3)
            assert target_error(point) == pytest.approx(R.distance_to_trajectory(point, p0, v0, 0.0, tg), abs=1e-7)


def test_episode_tiny_drag_matches_the_paper(launches):
    for p0, v0, z_B, u_drop, rel in launches[:2]:
        a = R.simulate_episode(p0, v0, "rals", z_B, 40.0, np.deg2rad(135.0), 20, release_estimate=rel)
        b = W.simulate_episode_world(
            p0, v0, "rals", z_B, u_drop, 40.0, np.deg2rad(135.0), 20, release_estimate=rel, drag_k=1e-12
        )
        for key in ("caught", "catch_step", "cause"):
            assert a[key] == b[key]
        assert a["catch_time_s"] == pytest.approx(b["catch_time_s"], abs=1e-9)


def test_dragged_episode_sees_the_dragged_ball(launches):
    # Noise-free classical episodes in a dragged world: the fit is on the RK4
    # instants, the catch is on the dragged path, and the failure cause uses
    # the distance to the dragged path.
    for index, k, caught in ((4, LIGHT_K, True), (3, 0.1, False)):
        p0, v0, _, u_drop, _ = launches[index]
        out = W.simulate_episode_world(
            p0, v0, "classical", np.zeros((H, 3)), u_drop, 40.0, np.deg2rad(135.0), 2, drag_k=k, trace=True
        )
        assert out["caught"] == caught
        pos, vel = W.drag_trajectory(p0, v0, k, DT, H)
        last = out["trace"][-1]
        times = np.array([j * DT for j in last["held"]])
        rp, rv = R.fit_parabola(times, pos[last["held"]])
        np.testing.assert_array_equal(last["estimate"][0], rp)
        np.testing.assert_array_equal(last["estimate"][1], rv)
        t_land = W.landing_time_drag(p0, v0, k, DT, H)
        assert last["k"] * DT < t_land
        if caught:
            ks = out["catch_step"]
            s = out["catch_time_s"] - ks * DT
            ball = R.ball_position(pos[ks], vel[ks], s)
            fine, _ = W.drag_trajectory(pos[ks], vel[ks], k, s, 1, substeps=64)
            assert np.linalg.norm(ball - fine[1]) < 1e-4
            assert out["min_distance_m"] < R.PAPER["catch_radius"]
        else:
            # the last target against the dragged path sampled every 0.5 ms
            fine, _ = W.drag_trajectory(p0, v0, k, DT / 20, int(t_land / (DT / 20)), substeps=1)
            d = np.min(np.linalg.norm(fine - out["last_target"], axis=1))
            assert d > R.PAPER["catch_radius"] + 1e-3
            assert out["cause"] == R.CAUSE_BAD_PREDICTION


def test_bad_arguments():
    p0 = np.array([3.6, 0.0, 1.1])
    v0 = np.array([-5.0, 0.0, 3.0])
    z = np.zeros((H, 3))
    with pytest.raises(ValueError):
        W.simulate_episode_world(p0, v0, "nope", z, None, 40.0, 2.0, 20)
    with pytest.raises(ValueError):
        W.simulate_episode_world(p0, v0, "fused", z, None, 40.0, 2.0, 20, release_estimate=np.zeros(6))
    with pytest.raises(ValueError):
        W.simulate_episode_world(p0, v0, "classical", z, None, 40.0, 2.0, 20, drop_p=1.0)
    with pytest.raises(ValueError):
        W.fit_release([0.01], [[0, 0, 0]], prior=(np.zeros(6), -np.ones(6), np.ones(3)))
