"""The saturated Jacobian controller (§8)."""

import jax
import jax.numpy as jnp
import numpy as np

import rals_jax
from rals_jax.testing import reference as ref

CFG = rals_jax.paper()
P, DT = CFG.params, CFG.static.dt
ROBOT = P.robot


def _poses_targets(n, seed=0):
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(ROBOT.lower) + 0.05, np.asarray(ROBOT.upper) - 0.05
    q = rng.uniform(lo, hi, size=(n, 3))
    p = np.asarray(rals_jax.forward_kinematics(jnp.asarray(q, jnp.float32)))
    target = p + rng.normal(size=(n, 3)) * rng.choice([0.001, 0.01, 0.1, 0.5], size=(n, 1))
    return jnp.asarray(q, jnp.float32), jnp.asarray(target, jnp.float32), p


def test_speed_limit_direction_and_no_overshoot():
    q, target, p = _poses_targets(5000)
    # One program for every vmax (the parameters are traced, as in the rollout).
    velocities = jax.jit(jax.vmap(lambda a, b, pr: rals_jax.joint_velocity(a, b, True, pr, DT), in_axes=(0, 0, None)))
    for vmax_deg in (45.0, 135.0, 2000.0):
        params = P.replace(vmax=np.radians(vmax_deg))
        qd = np.asarray(velocities(q, target, params))
        assert np.all(np.isfinite(qd))
        assert np.all(np.abs(qd) <= np.radians(vmax_deg) * (1 + 1e-5)), "joint speed above vmax"
        e = np.asarray(target) - p
        dist = np.linalg.norm(e, axis=1)
        jac = np.asarray(rals_jax.jacobian(q))
        step = np.einsum("nij,nj->ni", jac, qd) * DT
        moving = dist >= P.hold_tol
        assert np.all(np.linalg.norm(step, axis=1)[moving] <= dist[moving] * (1 + 1e-4)), "linear step overshoots"
        assert np.all(qd[~moving] == 0), "inside the hold tolerance the arm must hold still"
        # Away from singularities the end effector heads straight at the target.
        w = np.abs(np.linalg.det(jac))
        ok = moving & (w > 0.01)
        cos = np.sum(step[ok] * e[ok], 1) / (np.linalg.norm(step[ok], axis=1) * dist[ok])
        assert np.all(cos > 1 - 1e-4), "direction not kept"
        # Unless the step was shortened, the fastest joint runs at vmax.
        full = ok & (np.linalg.norm(step, axis=1) < dist * 0.999)
        np.testing.assert_allclose(np.abs(qd[full]).max(1), np.radians(vmax_deg), rtol=1e-4)


def test_matches_reference_controller():
    q, target, _ = _poses_targets(200, seed=1)
    qn, _ = jax.vmap(lambda a, b: rals_jax.control_step(a, b, True, P, DT))(q, target)
    for i in range(200):
        r, _ = ref.controller_step(np.asarray(q[i], np.float64), np.asarray(target[i], np.float64), P.vmax)
        np.testing.assert_allclose(np.asarray(qn[i]), r, atol=2e-5, err_msg=f"pose {i}")


def test_no_nan_at_singularities_and_limits_hold():
    sing = jnp.array([[0.0, 0.0, 1e-7], [0.3, -0.7853982, 1.5707964], [0.0, 0.0, 0.0]], jnp.float32)
    target = jnp.array([[0.1, 0.0, 1.0], [0.2, 0.1, 1.3], [0.0, 0.0, 1.2]], jnp.float32)
    qd = jax.vmap(lambda a, b: rals_jax.joint_velocity(a, b, True, P, DT))(sing, target)
    assert bool(jnp.all(jnp.isfinite(qd)))
    # Driving toward unreachable targets never passes a joint limit.
    q, _, _ = _poses_targets(500, seed=2)
    far = jnp.tile(jnp.array([[-1.0, 2.0, 3.0]], jnp.float32), (500, 1))
    step = jax.jit(jax.vmap(lambda a, b: rals_jax.control_step(a, b, True, P, DT)[0]))
    for _ in range(300):
        q = step(q, far)
    assert bool(jnp.all(jnp.isfinite(q)))
    lo, hi = jnp.asarray(ROBOT.lower, jnp.float32), jnp.asarray(ROBOT.upper, jnp.float32)
    assert bool(jnp.all((q >= lo[None]) & (q <= hi[None])))


def test_converges_and_stays_at_target():
    q = jnp.asarray(ROBOT.q0, jnp.float32)
    target = jnp.array([0.3, 0.2, 1.4], jnp.float32)
    assert bool(rals_jax.is_reachable(target))
    step = jax.jit(lambda a, b: rals_jax.control_step(a, b, True, P, DT))  # one program, not 200 x its ops
    for _ in range(200):
        q, qd = step(q, target)
    p = rals_jax.forward_kinematics(q)
    assert float(jnp.linalg.norm(p - target)) < P.hold_tol
    assert bool(jnp.all(qd == 0)), "at the target the arm holds still"
