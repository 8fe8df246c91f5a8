"""rals_jax.ballistics.distance_to_path against a dense float64 search of the parabola."""

import jax
import jax.numpy as jnp
import numpy as np

import rals_jax
from rals_jax.ballistics import distance_to_path

G = 9.81


def _dense_distance(point, p0, v0, t_ground, n=200_001):
    """min over t in [0, t_ground] of |b(t) - point| on a grid of n times, float64 (an upper bound)."""
    t = np.linspace(0.0, t_ground, n)
    b = p0[None, :] + v0[None, :] * t[:, None]
    b[:, 2] -= 0.5 * G * t**2
    return np.sqrt(np.min(np.sum((b - point) ** 2, axis=1)))


def test_distance_to_the_path_is_the_dense_minimum():
    cfg = rals_jax.paper()
    la = rals_jax.sample_launches(jax.random.key(3), 40, cfg)
    p0, v0, tg = (np.asarray(a, np.float64) for a in (la.p0, la.v0, la.t_ground))
    rng = np.random.default_rng(0)
    # Points near each path (a few cm to tens of cm off it, at random times) and some beyond its ends.
    s = rng.uniform(-0.1, 1.1, size=40)
    t = np.clip(s, 0.0, 1.0) * tg
    on = p0 + v0 * t[:, None]
    on[:, 2] -= 0.5 * G * t**2
    points = on + rng.normal(scale=0.1, size=(40, 3)) + np.where(s[:, None] > 1.0, v0 * 0.2, 0.0)
    got = jax.jit(jax.vmap(lambda q, a, b, c: distance_to_path(q, a, b, c, G)))(
        jnp.asarray(points, jnp.float32), la.p0, la.v0, la.t_ground
    )
    want = np.array([_dense_distance(points[i], p0[i], v0[i], tg[i]) for i in range(40)])
    assert want.min() > 1e-3 and want.max() > 0.1, "the points must lie off the paths, some far"
    # Dense sampling overestimates by at most |b'| dt / 2 (well under a micrometre here); float32 adds ~1e-6 m.
    np.testing.assert_allclose(np.asarray(got), want, rtol=0, atol=5e-6)
