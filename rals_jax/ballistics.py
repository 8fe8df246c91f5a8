"""The closed-form ballistic flight (docs/model.md §3): the parabola, written once.

``p(t) = p0 + v0 t - g t^2/2 z``, velocity ``v0 - g t z``: the true flight of
the paper's drag-free ball and the model every estimator fits. Array forms
take (..., 3) arrays; the ``*_xyz`` forms take and return (x, y, z) component
tuples, which keep the episode axis the only array axis under ``vmap`` (see
:func:`rals_jax.robot.kinematics.reach_xyz`).
"""

from __future__ import annotations

import jax.numpy as jnp


def position_xyz(p, v, t, g) -> tuple:
    """Ballistic position at time t, components: p, v (x, y, z) m, m/s; t s; g m/s^2 -> (x, y, z) m."""
    return p[0] + v[0] * t, p[1] + v[1] * t, p[2] + (v[2] - 0.5 * g * t) * t


def velocity_xyz(v, t, g) -> tuple:
    """Ballistic velocity at time t, components, m/s."""
    return v[0], v[1], v[2] - g * t


def ground_time(p0: jnp.ndarray, v0: jnp.ndarray, g: float) -> jnp.ndarray:
    """Time at which z(t) = z0 + v0z t - g t^2/2 reaches 0 (0 if never above)."""
    disc = jnp.maximum(v0[..., 2] ** 2 + 2 * g * p0[..., 2], 0.0)
    return jnp.maximum((v0[..., 2] + jnp.sqrt(disc)) / g, 0.0)


def ball_position(p0: jnp.ndarray, v0: jnp.ndarray, t: jnp.ndarray, g: float) -> jnp.ndarray:
    """Ballistic position p0 + v0 t - g t^2/2 z; p0, v0 (..., 3), t (...) -> (..., 3)."""
    x = p0[..., 0] + v0[..., 0] * t
    y = p0[..., 1] + v0[..., 1] * t
    z = p0[..., 2] + (v0[..., 2] - 0.5 * g * t) * t
    return jnp.stack([x, y, z], axis=-1)


def interval_min_distance_xyz(ball_p, ball_v, ee0, ee1, g, dt):
    """Closest approach over one control period, in components.

    The ball moves on its parabola from (ball_p, ball_v), the end effector
    linearly from ee0 to ee1, for s in [0, dt]. The relative motion is
    ``D(s) = D0 + w s - g s^2/2 z``; the minimiser of the linear part is
    refined by one Newton step on d|D|^2/ds and compared with both ends.

    Returns:
      (distance m, s of the minimum in [0, dt] s).
    """
    d0 = tuple(ball_p[i] - ee0[i] for i in range(3))
    w = tuple(ball_v[i] - (ee1[i] - ee0[i]) / dt for i in range(3))

    def rel2(s):
        return d0[0] + w[0] * s, d0[1] + w[1] * s, d0[2] + (w[2] - 0.5 * g * s) * s

    ww = w[0] ** 2 + w[1] ** 2 + w[2] ** 2
    dw = d0[0] * w[0] + d0[1] * w[1] + d0[2] * w[2]
    s_lin = jnp.clip(-dw / jnp.where(ww > 0, ww, 1.0), 0.0, dt)
    dd = rel2(s_lin)
    vel = (w[0], w[1], w[2] - g * s_lin)
    f1 = dd[0] * vel[0] + dd[1] * vel[1] + dd[2] * vel[2]
    f2 = vel[0] ** 2 + vel[1] ** 2 + vel[2] ** 2 - g * dd[2]
    s_nt = jnp.clip(s_lin - f1 / jnp.where(f2 > 0, f2, 1.0), 0.0, dt)
    best, best_s = None, None
    for s in (jnp.zeros_like(s_nt), s_nt, jnp.full_like(s_nt, dt)):
        r = rel2(s)
        d2 = r[0] ** 2 + r[1] ** 2 + r[2] ** 2
        if best is None:
            best, best_s = d2, s
        else:
            better = d2 < best
            best, best_s = jnp.where(better, d2, best), jnp.where(better, s, best_s)
    return jnp.sqrt(best), best_s


def distance_to_path(point, p0, v0, t_ground, g):
    """Distance from a point to the ball's true path over [0, t_ground], m.

    Newton on d|b(t) - point|^2/dt from the time the (linear) x matches,
    compared with both ends of the flight. Points are (3,) arrays.
    """

    vx = v0[0]
    moving = jnp.abs(vx) > 1e-6
    t = jnp.where(moving, (point[0] - p0[0]) / jnp.where(moving, vx, 1.0), 0.5 * t_ground)
    t = jnp.clip(t, 0.0, t_ground)
    for _ in range(4):
        t = _newton_step(t, point, p0, v0, t_ground, g)
    f = _squared_distance
    return jnp.sqrt(
        jnp.minimum(
            jnp.minimum(f(t, point, p0, v0, g), f(jnp.zeros_like(t), point, p0, v0, g)), f(t_ground, point, p0, v0, g)
        )
    )


def _squared_distance(t, point, p0, v0, g):
    return jnp.sum((ball_position(p0, v0, t, g) - point) ** 2)


def _newton_step(t, point, p0, v0, t_ground, g):
    # Newton on f(t) = |b(t) - point|^2 / 2 in closed form: f' = r . b' and
    # f'' = |b'|^2 + r . b'' with b'' = -g z (r = b(t) - point). Written out
    # rather than by jax.grad: the same step, and half the scoring program's
    # compile (autodiff's second derivative is a long expression XLA keeps).
    r = tuple(b - q for b, q in zip(position_xyz(p0, v0, t, g), point, strict=True))
    bv = velocity_xyz(v0, t, g)
    df = r[0] * bv[0] + r[1] * bv[1] + r[2] * bv[2]
    h = bv[0] * bv[0] + bv[1] * bv[1] + bv[2] * bv[2] - g * r[2]
    return jnp.clip(t - df / jnp.where(h > 0, h, 1.0), 0.0, t_ground)
