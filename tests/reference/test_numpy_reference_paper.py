"""Tests of the plain-numpy reference (rals_jax/testing/reference.py) against closed forms."""

import math

import numpy as np
import pytest

from rals_jax.testing import reference as R

G = R.PAPER["g"]
DT = R.PAPER["dt"]
VMAX = np.deg2rad(135.0)


def _random_q_inside(rng):
    lo = R.PAPER_ROBOT["lower"]
    hi = R.PAPER_ROBOT["upper"]
    margin = 1e-3
    return rng.uniform(lo + margin, hi - margin)


def _launch_through(p0, point, t):
    """Velocity that takes a ball from p0 at t = 0 through `point` at time t."""
    p0 = np.asarray(p0, dtype=float)
    point = np.asarray(point, dtype=float)
    v0 = (point - p0) / t
    v0[2] += 0.5 * G * t
    return v0


# --------------------------------------------------------------------------
# Kinematics
# --------------------------------------------------------------------------


def test_q0_end_effector():
    ee = R.fk(R.PAPER_ROBOT["q0"])
    np.testing.assert_allclose(ee, [0.424, 0.0, 1.60], atol=1e-3)
    np.testing.assert_allclose(ee, [0.6 / math.sqrt(2.0), 0.0, 1.60], atol=1e-12)


def test_fk_home_pose_hangs_straight_down():
    np.testing.assert_allclose(R.fk(np.zeros(3)), [0.0, 0.0, 1.0], atol=1e-12)


def test_fk_ik_identity_random_reachable():
    rng = np.random.default_rng(0)
    n_checked = 0
    for _ in range(300):
        q = _random_q_inside(rng)
        p = R.fk(q)
        qs, valid = R.ik(p)
        assert qs.shape == (2, 3) and valid.shape == (2,)
        assert valid.any(), "FK of an in-limit pose must be reachable"
        assert R.reachable(p)
        for i in range(2):
            # both candidates are exact IK solutions whenever valid
            if valid[i]:
                np.testing.assert_allclose(R.fk(qs[i]), p, atol=1e-10)
        # the original pose is one of the two solutions (q3 > 0 branch)
        match = [np.allclose(qs[i], q, atol=1e-8) for i in range(2)]
        assert any(match)
        # r = +rho solution first: its radial reach is >= 0
        q1, q2, q3 = qs[0]
        r0 = 0.3 * math.sin(q2) + 0.3 * math.sin(q2 + q3)
        assert r0 >= -1e-12
        n_checked += 1
    assert n_checked == 300


def test_ik_unreachable_points():
    assert not R.reachable(np.array([0.0, 0.0, 0.5]))  # too far below
    assert not R.reachable(np.array([2.0, 0.0, 1.6]))  # too far sideways
    assert not R.reachable(np.array([0.0, 0.0, 2.0]))  # above the shoulder
    qs, valid = R.ik(np.array([2.0, 0.0, 1.6]))
    assert np.all(np.isfinite(qs)) and not valid.any()


def test_ik_branch_order_and_q1_range():
    p = np.array([-0.3, 0.1, 1.3])  # behind the robot
    qs, _ = R.ik(p)
    a = math.atan2(0.1, -0.3)
    assert qs[0, 0] == pytest.approx(a)
    assert -math.pi < qs[1, 0] <= math.pi
    assert qs[1, 0] == pytest.approx(a - math.pi)
    for i in range(2):
        np.testing.assert_allclose(R.fk(qs[i]), p, atol=1e-10)


def test_jacobian_vs_central_differences():
    rng = np.random.default_rng(1)
    h = 1e-6
    for _ in range(50):
        q = rng.uniform(-np.pi, np.pi, size=3)
        J = R.jacobian(q)
        J_fd = np.zeros((3, 3))
        for j in range(3):
            e = np.zeros(3)
            e[j] = h
            J_fd[:, j] = (R.fk(q + e) - R.fk(q - e)) / (2.0 * h)
        np.testing.assert_allclose(J, J_fd, atol=1e-8)


def test_manipulability_closed_form():
    q = R.PAPER_ROBOT["q0"]
    w = abs(np.linalg.det(R.jacobian(q)))
    r = 0.6 / math.sqrt(2.0)
    assert w == pytest.approx(0.3 * 0.3 * 1.0 * r, rel=1e-12)


# --------------------------------------------------------------------------
# Ballistics, throws, noise, LS
# --------------------------------------------------------------------------


def test_t_ground_and_sampler():
    rng = np.random.default_rng(2)
    for _ in range(20):
        p0, v0, t_f = R.sample_uniform_launch(rng.random(8))
        assert 3.5 <= p0[0] <= 3.75 and -0.1 <= p0[1] <= 0.1 and 0.8 <= p0[2] <= 1.4
        assert R.t_ground(p0, v0) == pytest.approx(t_f, abs=1e-12)
        land = R.ball_position(p0, v0, t_f)
        assert land[2] == pytest.approx(0.0, abs=1e-12)
        assert -3.0 <= land[0] <= 0.0 and -1.0 <= land[1] <= 1.0


def test_throw_ends_exactly_in_release_state():
    rng = np.random.default_rng(3)
    for _ in range(10):
        p0, v0, _ = R.sample_uniform_launch(rng.random(8))
        throw = R.synthesize_throw(p0, v0)
        assert throw.shape == (36, 6)
        np.testing.assert_allclose(throw[-1, :3], p0, atol=1e-12)
        np.testing.assert_allclose(throw[-1, 3:], v0, atol=1e-12)


def test_throw_velocity_is_derivative_and_starts_smoothly():
    p0 = np.array([3.6, 0.05, 1.1])
    v0 = np.array([-5.0, 0.3, 4.0])
    throw = R.synthesize_throw(p0, v0)
    # central differences of positions vs the analytic velocity (interior rows)
    fd = (throw[2:, :3] - throw[:-2, :3]) / (2.0 * DT)
    mid = throw[1:-1, 3:]
    assert np.max(np.abs(fd - mid)) < 0.05 * np.max(np.abs(mid))
    # the template's hand starts nearly at rest and speeds up
    speed = np.linalg.norm(throw[:, 3:], axis=1)
    assert speed[0] < 0.2 * speed[-1]


def test_noise_sigmas_closed_form():
    p0 = np.array([3.6, 0.0, 1.0])
    v0 = _launch_through(p0, [0.0, 0.0, 0.0], 1.0)  # lands at t = 1.0
    sA, sB = R.noise_sigmas(p0, v0, 40.0)
    assert sA.shape == (6,) and sB.shape == (3,)
    throw = R.synthesize_throw(p0, v0)
    np.testing.assert_allclose(sA, np.sqrt(np.mean(throw**2, axis=0)) * 1e-2, rtol=1e-12)
    n = int(math.floor(R.t_ground(p0, v0) / DT))
    ks = np.arange(n + 1) * DT
    pos = np.array([R.ball_position(p0, v0, t) for t in ks])
    np.testing.assert_allclose(sB, np.sqrt(np.mean(pos**2, axis=0)) * 1e-2, rtol=1e-12)
    # y stays 0 in this launch: no noise in y
    assert sB[1] == 0.0
    # SNR only scales
    sA2, sB2 = R.noise_sigmas(p0, v0, 20.0)
    np.testing.assert_allclose(sA2, 10.0 * sA, rtol=1e-12)
    np.testing.assert_allclose(sB2, 10.0 * sB, rtol=1e-12)


def test_noiseless_ls_fit_recovers_parabola():
    p0 = np.array([3.62, -0.04, 1.23])
    v0 = np.array([-4.1, 0.2, 3.9])
    for n in (2, 3, 17, 100):
        times = np.arange(1, n + 1) * DT
        pos = np.array([R.ball_position(p0, v0, t) for t in times])
        p_hat, v_hat = R.fit_parabola(times, pos)
        np.testing.assert_allclose(p_hat, p0, atol=1e-9)
        np.testing.assert_allclose(v_hat, v0, atol=1e-7)


# --------------------------------------------------------------------------
# Launch classification
# --------------------------------------------------------------------------


def test_classify_hand_made_launches():
    p0 = np.array([3.6, 0.0, 1.1])
    # too high: apex 1.1 + 100/19.62 >> 3
    code, tof = R.classify_launch(p0, np.array([-5.0, 0.0, 10.0]))
    assert code == 1 and math.isnan(tof)
    # out of reach: a lob that lands far in front of the robot
    code, tof = R.classify_launch(p0, np.array([-1.0, 0.0, 3.0]))
    assert code == 2 and math.isnan(tof)
    # out of reach: passes well to the side
    code, tof = R.classify_launch(p0, _launch_through(p0, [0.0, 1.5, 1.4], 0.8))
    assert code == 2
    # too short: crosses the robot axis at z ~ 1.35 after 0.3375 s
    v_fast = _launch_through(np.array([3.6, 0.0, 1.3]), [0.4, 0.0, 1.4], 0.3)
    code, tof = R.classify_launch(np.array([3.6, 0.0, 1.3]), v_fast)
    assert code == 3 and tof == pytest.approx(0.3375, abs=2e-3)
    # valid: crosses the axis at (0, 0, 1.35) at t = 0.8
    code, tof = R.classify_launch(p0, _launch_through(p0, [0.0, 0.0, 1.35], 0.8))
    assert code == 0 and tof == pytest.approx(0.8, abs=1.5e-3)
    # too long: crosses the axis at (0, 0, 1.1) at t = 1.22 (apex 2.93 < 3)
    v_slow = _launch_through(p0, [0.0, 0.0, 1.1], 1.22)
    assert p0[2] + v_slow[2] ** 2 / (2 * G) < 3.0
    code, tof = R.classify_launch(p0, v_slow)
    assert code == 4 and tof == pytest.approx(1.22, abs=1.5e-3)


# --------------------------------------------------------------------------
# Target selection and controller
# --------------------------------------------------------------------------


def test_select_target_is_closest_reachable_candidate():
    p0 = np.array([3.6, 0.0, 1.1])
    v0 = _launch_through(p0, [0.0, 0.0, 1.35], 0.8)
    ee = R.fk(R.PAPER_ROBOT["q0"])
    k = 10
    tgt = R.select_target(p0, v0, k, ee)
    assert tgt is not None and R.reachable(tgt)
    # brute force over the same window
    best = min(
        (np.linalg.norm(R.ball_position(p0, v0, m * DT) - ee), m)
        for m in range(k + 1, k + 121)
        if R.reachable(R.ball_position(p0, v0, m * DT))
    )
    np.testing.assert_allclose(tgt, R.ball_position(p0, v0, best[1] * DT), atol=1e-15)
    # negative k: window starts at m = 1; a ball far away has no candidate
    assert R.select_target(p0, np.array([-1.0, 0.0, 3.0]), -16, ee) is None


def test_controller_step_never_exceeds_vmax_nor_overshoots():
    rng = np.random.default_rng(4)
    for _ in range(300):
        q = _random_q_inside(rng)
        ee = R.fk(q)
        # targets both far (saturated) and near (overshoot clamp)
        scale = rng.choice([0.001, 0.005, 0.02, 0.3])
        target = ee + scale * rng.standard_normal(3)
        vmax = rng.choice([np.deg2rad(45.0), VMAX, np.deg2rad(225.0)])
        q_next, qdot = R.controller_step(q, target, vmax)
        e = np.linalg.norm(target - ee)
        assert np.all(np.isfinite(q_next)) and np.all(np.isfinite(qdot))
        assert np.max(np.abs(qdot)) <= vmax * (1 + 1e-12)
        if e < R.PAPER["hold_tol"]:
            assert np.all(qdot == 0.0) and np.all(q_next == q)
            continue
        lin_step = np.linalg.norm(R.jacobian(q) @ qdot) * DT
        assert lin_step <= e * (1 + 1e-12)
        # unless the overshoot clamp is active, the fastest joint runs at vmax
        if lin_step < e * (1 - 1e-9):
            assert np.max(np.abs(qdot)) == pytest.approx(vmax, rel=1e-12)
        assert np.all(q_next >= R.PAPER_ROBOT["lower"]) and np.all(q_next <= R.PAPER_ROBOT["upper"])


def test_controller_moves_toward_target_and_singularity_is_finite():
    q0 = R.PAPER_ROBOT["q0"]
    ee = R.fk(q0)
    target = ee + np.array([0.0, -0.1, 0.05])
    q_next, _ = R.controller_step(q0, target, VMAX)
    assert np.linalg.norm(R.fk(q_next) - target) < np.linalg.norm(ee - target)
    # fully stretched (singular) pose: damped inverse, no NaN
    q_sing = np.array([0.0, 0.0, 1e-9])
    q_next, qdot = R.controller_step(q_sing, np.array([0.2, 0.0, 1.2]), VMAX)
    assert np.all(np.isfinite(q_next)) and np.all(np.isfinite(qdot))


# --------------------------------------------------------------------------
# Closest approach and catches
# --------------------------------------------------------------------------


def _pass_by_launch(offset_y=0.01, t_pass=0.505):
    ee = R.fk(R.PAPER_ROBOT["q0"])
    p0 = np.array([3.6, 0.0, 1.1])
    v0 = _launch_through(p0, ee + np.array([0.0, offset_y, 0.0]), t_pass)
    return ee, p0, v0


def test_interval_min_distance_static_ee_between_samples():
    ee, p0, v0 = _pass_by_launch()
    t_k = 0.50
    bp = R.ball_position(p0, v0, t_k)
    bv = R.ball_velocity(v0, t_k)
    # at both sample instants the ball is more than 2 cm away ...
    assert np.linalg.norm(bp - ee) > 0.02
    assert np.linalg.norm(R.ball_position(p0, v0, t_k + DT) - ee) > 0.02
    # ... but it passes within ~1 cm in between
    d, s = R.interval_min_distance(bp, bv, ee, ee)
    assert d < 0.0101 and d > 0.0095
    assert s == pytest.approx(0.005, abs=2e-4)
    # the refined minimum is no worse than a very dense brute force
    ss = np.linspace(0.0, DT, 20001)
    brute = min(np.linalg.norm(R.ball_position(bp, bv, x) - ee) for x in ss)
    assert d <= brute + 1e-12


def test_interval_min_distance_moving_ee_closed_form():
    # no gravity effect on relative motion along x if ee moves with the ball in x
    bp = np.array([0.0, 0.0, 1.5])
    bv = np.array([1.0, 0.0, 0.0])
    ee0 = np.array([0.0, 0.03, 1.5 - 0.5 * G * DT**2])
    ee1 = ee0 + np.array([DT * 1.0, 0.0, 0.0])
    d, s = R.interval_min_distance(bp, bv, ee0, ee1)
    # ball z drops by g s^2/2 (<= 0.49 mm); the ee sits at the dropped height
    assert s == pytest.approx(DT, abs=1e-6)
    assert d == pytest.approx(0.03, abs=1e-9)


def test_episode_static_arm_catches_ball_passing_within_1cm():
    ee, p0, v0 = _pass_by_launch()
    out = R.simulate_episode(p0, v0, "classical", np.zeros((150, 3)), 40.0, VMAX, switch_samples=10_000)
    assert out["caught"] is True
    assert out["catch_step"] == 50
    assert out["catch_time_s"] == pytest.approx(0.505, abs=2e-4)
    assert out["min_distance_m"] == pytest.approx(0.01, abs=5e-4)
    assert out["start_time_s"] == -1.0
    assert out["cause"] == 0
    assert out["last_target"] is None


def test_episode_static_arm_misses_ball_3cm_away_bad_prediction():
    ee, p0, v0 = _pass_by_launch(offset_y=0.03)
    out = R.simulate_episode(p0, v0, "classical", np.zeros((150, 3)), 40.0, VMAX, switch_samples=10_000)
    assert out["caught"] is False
    assert out["catch_time_s"] == -1.0 and out["catch_step"] == -1
    assert out["min_distance_m"] == pytest.approx(0.03, abs=5e-4)
    assert out["cause"] == 1  # there never was a target


def test_episode_methods_noiseless_valid_launch():
    p0 = np.array([3.6, 0.0, 1.1])
    v0 = _launch_through(p0, [0.0, 0.0, 1.35], 0.8)
    zB = np.zeros((150, 3))
    truth = np.concatenate([p0, v0])
    cl = R.simulate_episode(p0, v0, "classical", zB, 40.0, VMAX, 20)
    orc = R.simulate_episode(p0, v0, "oracle", zB, 40.0, VMAX, 20, release_estimate=truth)
    for out in (cl, orc):
        assert set(out) == {
            "caught",
            "catch_time_s",
            "catch_step",
            "min_distance_m",
            "start_time_s",
            "cause",
            "last_target",
        }
    # classical cannot move before S samples were seen
    assert cl["start_time_s"] == pytest.approx(0.20, abs=1e-12)
    # the oracle starts at the L-th throw sample, t = (L - T) dt = -0.16 s
    assert orc["start_time_s"] == pytest.approx(-0.16, abs=1e-12)
    # the oracle with the noiseless truth catches this easy launch
    assert orc["caught"] and orc["cause"] == 0
    assert orc["min_distance_m"] < 0.02
    # S = 1 acts as S = 2
    s1 = R.simulate_episode(p0, v0, "classical", zB, 40.0, VMAX, 1)
    s2 = R.simulate_episode(p0, v0, "classical", zB, 40.0, VMAX, 2)
    assert s1["start_time_s"] == s2["start_time_s"] == pytest.approx(0.02, abs=1e-12)
    assert s1["caught"] == s2["caught"] and s1["catch_step"] == s2["catch_step"]


def test_episode_bad_release_estimate_vs_no_time():
    p0 = np.array([3.6, 0.0, 1.1])
    v0 = _launch_through(p0, [0.0, 0.0, 1.35], 0.8)
    zB = np.zeros((150, 3))
    # a wildly wrong release estimate with a switch that never comes:
    # the arm heads for a point off the true path -> bad prediction
    wrong = np.concatenate([p0, _launch_through(p0, [0.3, 0.4, 1.35], 0.8)])
    out = R.simulate_episode(p0, v0, "rals", zB, 40.0, VMAX, 10_000, release_estimate=wrong)
    assert not out["caught"] and out["cause"] == 1
    # a good target but an arm far too slow -> no time
    truth = np.concatenate([p0, v0])
    out = R.simulate_episode(p0, v0, "oracle", zB, 40.0, np.deg2rad(1.0), 10_000, release_estimate=truth)
    assert not out["caught"] and out["cause"] == 2
