"""The closed-form ballistic flight (docs/model.md §3): the parabola, written once.

``p(t) = p0 + v0 t - g t^2/2 z``, velocity ``v0 - g t z``: the true flight of
the paper's drag-free ball and the model every estimator fits. Array forms
take (..., 3) arrays; the ``*_c`` forms take and return (x, y, z) component
tuples, which keep the episode axis the only array axis under ``vmap`` (see
:func:`rals_jax.robot.kinematics.reach_c`).
"""

from __future__ import annotations

import jax.numpy as jnp


def position_c(p, v, t, g) -> tuple:
    """Ballistic position at time t, components: p, v (x, y, z) m, m/s; t s; g m/s^2 -> (x, y, z) m."""
    return p[0] + v[0] * t, p[1] + v[1] * t, p[2] + (v[2] - 0.5 * g * t) * t


def velocity_c(v, t, g) -> tuple:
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
