"""The saturated Jacobian controller (SPEC §8)."""

from __future__ import annotations

import jax.numpy as jnp

from rals_jax.config import Params
from rals_jax.kinematics import jacobian


def _det3(a):
    return (
        a[0, 0] * (a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1])
        - a[0, 1] * (a[1, 0] * a[2, 2] - a[1, 2] * a[2, 0])
        + a[0, 2] * (a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0])
    )


def _solve_spd3(a, b):
    """a^-1 b for a symmetric positive-definite 3x3 (adjugate; no LAPACK call per episode)."""
    c00 = a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]
    c01 = a[0, 2] * a[2, 1] - a[0, 1] * a[2, 2]
    c02 = a[0, 1] * a[1, 2] - a[0, 2] * a[1, 1]
    c11 = a[0, 0] * a[2, 2] - a[0, 2] * a[2, 0]
    c12 = a[0, 2] * a[1, 0] - a[0, 0] * a[1, 2]
    c22 = a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]
    det = a[0, 0] * c00 + a[0, 1] * c01 + a[0, 2] * c02
    adj = jnp.stack(
        [jnp.stack([c00, c01, c02]), jnp.stack([c01, c11, c12]), jnp.stack([c02, c12, c22])]
    )
    det = jnp.where(jnp.abs(det) > 1e-30, det, 1e-30)
    return adj @ b / det


def joint_velocity(q, target, has_target, params: Params, dt: float):
    """Joint velocity command toward a target, for one episode.

    e = target - p. If there is no target or |e| < hold_tol: zero. Else
    ``qd* = J^T (J J^T + lambda^2 I)^-1 e/|e|`` (damped least squares, with
    lambda^2 = lambda0^2 (1 - (w/w0)^2) when the manipulability w = |det J|
    is below w0, zero above: the exact inverse away from singularities, never
    a NaN at one); scaled so the largest joint speed equals vmax (the
    direction is kept); then shortened so the linear end-effector step
    |J qd| dt does not pass the target.

    Args:
      q: (3,) joint angles, rad.
      target: (3,) target position, m.
      has_target: () bool.
      params: traced parameters (vmax rad/s, hold_tol m, robot).
      dt: control period, s.

    Returns:
      (3,) joint velocity, rad/s, with max |qd_i| <= vmax.
    """
    from rals_jax.kinematics import forward_kinematics

    robot = params.robot
    jac = jacobian(q, robot)
    e = target - forward_kinematics(q, robot)
    dist = jnp.sqrt(jnp.sum(e * e))
    move = has_target & (dist >= params.hold_tol)
    u = e / jnp.where(move, dist, 1.0)
    w = jnp.abs(_det3(jac))
    lam2 = jnp.where(w < robot.dls_w0, robot.dls_lambda**2 * (1.0 - (w / robot.dls_w0) ** 2), 0.0)
    a = jac @ jac.T + lam2 * jnp.eye(3, dtype=q.dtype)
    qd = jac.T @ _solve_spd3(a, u)
    peak = jnp.max(jnp.abs(qd))
    ok = move & (peak > 1e-12)
    qd = qd * (params.vmax / jnp.where(ok, peak, 1.0))
    lin = jnp.sqrt(jnp.sum((jac @ qd) ** 2)) * dt
    qd = qd * jnp.where(lin > dist, dist / jnp.where(lin > 0, lin, 1.0), 1.0)
    return jnp.where(ok, qd, 0.0)


def control_step(q, target, has_target, params: Params, dt: float):
    """One control period: ``q <- clip(q + qd dt, lower, upper)``.

    Returns:
      (q_next (3,) rad, qd (3,) rad/s).
    """
    qd = joint_velocity(q, target, has_target, params, dt)
    robot = params.robot
    q_next = jnp.clip(q + qd * dt, robot.lower, robot.upper)
    return q_next, qd
