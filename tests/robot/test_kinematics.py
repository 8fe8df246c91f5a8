"""Kinematics against closed forms, finite differences and the numpy reference."""

import jax
import jax.numpy as jnp
import numpy as np

import rals_jax
from rals_jax.testing import reference as ref

ROBOT = rals_jax.paper_robot()


def _random_inside(n, seed=0, margin=1e-2):
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(ROBOT.lower) + margin, np.asarray(ROBOT.upper) - margin
    return rng.uniform(lo, hi, size=(n, 3))


def test_q0_gives_spec_start_point():
    p = rals_jax.forward_kinematics(jnp.asarray(ROBOT.q0))
    np.testing.assert_allclose(np.asarray(p), [0.3 * np.sqrt(2), 0.0, 1.60], atol=1e-6, err_msg="q0 start point")


def test_fk_matches_reference():
    q = _random_inside(200)
    p = np.asarray(rals_jax.forward_kinematics(jnp.asarray(q, jnp.float32)))
    p_ref = np.stack([ref.fk(qi) for qi in q])
    np.testing.assert_allclose(p, p_ref, atol=2e-6, err_msg="FK differs from the reference")


def test_fk_of_ik_is_identity_over_reachable_points():
    q = _random_inside(2000, seed=1)
    p = rals_jax.forward_kinematics(jnp.asarray(q, jnp.float32))
    qs, valid = rals_jax.inverse_kinematics(p)
    assert bool(jnp.all(jnp.any(valid, -1))), "a pose inside the limits must have a valid IK solution"
    back = rals_jax.forward_kinematics(qs)  # (n, 2, 3)
    err = jnp.linalg.norm(back - p[:, None, :], axis=-1)
    assert float(jnp.max(jnp.where(valid, err, 0.0))) < 2e-5, "FK(IK(p)) != p"
    # The original pose is among the valid solutions.
    dq = jnp.abs(jnp.mod(qs - jnp.asarray(q)[:, None, :] + jnp.pi, 2 * jnp.pi) - jnp.pi).max(-1)
    assert bool(jnp.all(jnp.any(valid & (dq < 1e-3), -1))), "IK lost the original pose"


def test_ik_solutions_respect_limits():
    pts = jax.random.uniform(
        jax.random.key(0), (5000, 3), minval=jnp.array([-0.7, -0.7, 0.9]), maxval=jnp.array([0.7, 0.7, 2.3])
    )
    qs, valid = rals_jax.inverse_kinematics(pts)
    lo, hi = jnp.asarray(ROBOT.lower), jnp.asarray(ROBOT.upper)
    inside = jnp.all((qs > lo[None, None, :]) & (qs < hi[None, None, :]), -1)
    assert bool(jnp.all(~valid | inside))


def test_jacobian_matches_finite_differences():
    with jax.enable_x64(True):
        q = jnp.asarray(_random_inside(50, seed=2), jnp.float64)
        jac = rals_jax.jacobian(q)
        eps = 1e-6
        fd = jnp.stack(
            [
                (rals_jax.forward_kinematics(q + eps * e[None]) - rals_jax.forward_kinematics(q - eps * e[None]))
                / (2 * eps)
                for e in jnp.eye(3, dtype=jnp.float64)
            ],
            axis=-1,
        )
        np.testing.assert_allclose(np.asarray(jac), np.asarray(fd), atol=1e-8, err_msg="analytic J vs central FD")
        auto = jax.vmap(jax.jacfwd(rals_jax.forward_kinematics))(q)
        np.testing.assert_allclose(np.asarray(jac), np.asarray(auto), atol=1e-12)


def test_manipulability_closed_form():
    q = jnp.asarray(_random_inside(100, seed=3))
    det = jnp.abs(jnp.linalg.det(rals_jax.jacobian(q)))
    r = 0.3 * jnp.sin(q[:, 1]) + 0.3 * jnp.sin(q[:, 1] + q[:, 2])
    np.testing.assert_allclose(np.asarray(det), np.asarray(0.09 * jnp.abs(jnp.sin(q[:, 2]) * r)), atol=1e-6)


def test_is_reachable_equals_ik_validity_and_reference():
    pts = jax.random.uniform(
        jax.random.key(1), (100_000, 3), minval=jnp.array([-0.7, -0.7, 0.9]), maxval=jnp.array([0.7, 0.7, 2.3])
    )
    fast = rals_jax.is_reachable(pts)
    slow = jnp.any(rals_jax.inverse_kinematics(pts)[1], -1)
    assert int(jnp.sum(fast != slow)) == 0, "trig-free reachability differs from IK"
    assert 0.1 < float(jnp.mean(fast)) < 0.5
    sub = np.asarray(pts[:500], np.float64)
    ref_ok = np.array([ref.reachable(p) for p in sub])
    assert int(np.sum(ref_ok != np.asarray(fast[:500]))) <= 1  # float32 vs float64 at the shell boundary


def test_reachability_with_other_limits():
    robot = rals_jax.make_robot(lower_deg=(-60.0, -30.0, 10.0), upper_deg=(90.0, 80.0, 120.0), q0_deg=(0, 30, 60))
    pts = jax.random.uniform(
        jax.random.key(2), (50_000, 3), minval=jnp.array([-0.7, -0.7, 0.9]), maxval=jnp.array([0.7, 0.7, 2.3])
    )
    fast = rals_jax.is_reachable(pts, robot)
    slow = jnp.any(rals_jax.inverse_kinematics(pts, robot)[1], -1)
    assert int(jnp.sum(fast != slow)) == 0
