"""The saturated Jacobian controller (docs/model.md §8).

Written in scalar components (see :func:`rals_jax.robot.kinematics.reach_xyz` for
why); :func:`joint_velocity` and :func:`control_step` are the array-level
views of one episode.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax.numpy as jnp

from rals_jax.config import Params
from rals_jax.robot.kinematics import ArmKin, arm_kin, components, jacobian_xyz


def _det(a):
    return (
        a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
        - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
        + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
    )


def joint_velocity_xyz(kin: ArmKin, target: tuple, has_target, params: Params, dt: float) -> tuple:
    """Joint velocity command toward a target (components), rad/s.

    e = target - p. With no target or |e| < hold_tol: zero. Else
    ``qd* = J^T (J J^T + lambda^2 I)^-1 e/|e|`` (damped least squares:
    lambda^2 = lambda0^2 (1 - (w/w0)^2) when the manipulability w = |det J| is
    below w0, zero above, so the exact inverse away from singularities and
    never a NaN at one), scaled so the largest joint speed equals vmax (the
    direction is kept), then shortened so that the linear end-effector step
    |J qd| dt does not pass the target. The inverse of the symmetric 3x3 is
    written out (adjugate): a LAPACK call per episode would dominate.
    """
    robot = params.robot
    jac = jacobian_xyz(kin, robot)
    e = tuple(target[i] - kin.ee[i] for i in range(3))
    dist = jnp.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2)
    move = has_target & (dist >= params.hold_tol)
    inv = 1.0 / jnp.where(move, dist, 1.0)
    u = tuple(ei * inv for ei in e)
    w = jnp.abs(_det(jac))
    lam2 = jnp.where(w < robot.dls_w0, robot.dls_lambda**2 * (1.0 - (w / robot.dls_w0) ** 2), 0.0)
    a = [[sum(jac[i][k] * jac[j][k] for k in range(3)) for j in range(3)] for i in range(3)]
    for i in range(3):
        a[i][i] = a[i][i] + lam2
    c00 = a[1][1] * a[2][2] - a[1][2] * a[2][1]
    c01 = a[0][2] * a[2][1] - a[0][1] * a[2][2]
    c02 = a[0][1] * a[1][2] - a[0][2] * a[1][1]
    c11 = a[0][0] * a[2][2] - a[0][2] * a[2][0]
    c12 = a[0][2] * a[1][0] - a[0][0] * a[1][2]
    c22 = a[0][0] * a[1][1] - a[0][1] * a[1][0]
    det_a = a[0][0] * c00 + a[0][1] * c01 + a[0][2] * c02
    det_a = jnp.where(det_a > 1e-30, det_a, 1e-30)
    adj = ((c00, c01, c02), (c01, c11, c12), (c02, c12, c22))
    x = tuple(sum(adj[i][j] * u[j] for j in range(3)) / det_a for i in range(3))
    qd = tuple(sum(jac[k][i] * x[k] for k in range(3)) for i in range(3))
    peak = jnp.maximum(jnp.maximum(jnp.abs(qd[0]), jnp.abs(qd[1])), jnp.abs(qd[2]))
    ok = move & (peak > 1e-12)
    scale = params.vmax / jnp.where(ok, peak, 1.0)
    # J qd* = (A - lambda^2 I) x = u - lambda^2 x: the linear step without another product.
    lin = jnp.sqrt(sum((u[i] - lam2 * x[i]) ** 2 for i in range(3))) * scale * dt
    scale = scale * jnp.where(lin > dist, dist / jnp.where(lin > 0, lin, 1.0), 1.0)
    scale = jnp.where(ok, scale, 0.0)
    return tuple(qdi * scale for qdi in qd)


class Controller(NamedTuple):
    """A joint-velocity controller, one episode at one control instant.

    ``command(kin, target, has_target, params, dt) -> qd``: from the arm's
    current :class:`rals_jax.robot.kinematics.ArmKin` (pose, end effector,
    the sines and cosines), the target ((x, y, z) components, m) and whether
    there is one, the joint velocities (3 components, rad/s) held over the
    next period dt s. The robot then integrates them within its joint limits
    (:func:`integrate`). Pure and elementwise in the episode.
    """

    name: str
    command: Callable


#: The paper's controller: damped least squares toward the target, saturated at vmax.
SATURATED_JACOBIAN = Controller("saturated_jacobian", joint_velocity_xyz)


def integrate(q: tuple, qd: tuple, params: Params, dt: float) -> tuple:
    """q + qd dt, stopped at the joint limits (a joint at its limit does not pass it)."""
    lo, hi = params.robot.lower, params.robot.upper
    return tuple(jnp.clip(q[i] + qd[i] * dt, lo[i], hi[i]) for i in range(3))


def joint_velocity(q, target, has_target, params: Params, dt: float) -> jnp.ndarray:
    """Array view of :func:`joint_velocity_xyz` for one episode: q (3,) rad, target (3,) m -> (3,) rad/s."""
    kin = arm_kin(components(jnp.asarray(q)), params.robot)
    return jnp.stack(joint_velocity_xyz(kin, components(jnp.asarray(target)), has_target, params, dt), axis=-1)


def control_step(q, target, has_target, params: Params, dt: float):
    """One control period for one episode.

    Returns:
      (q_next (3,) rad, qd (3,) rad/s).
    """
    qd = joint_velocity(q, target, has_target, params, dt)
    q_next = integrate(components(jnp.asarray(q)), components(qd), params, dt)
    return jnp.stack(q_next, axis=-1), qd
