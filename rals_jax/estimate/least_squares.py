"""Estimating the flight from noisy samples (docs/model.md §7).

Least squares on every flight sample seen so far, model
``p(t) = p0 + v0 t - g t^2/2 z`` with known gravity: separable per axis, two
unknowns each. Flight samples come at t_j = j dt (j = 1, 2, ...), so the time
sums of the normal equations are closed forms of the sample count n; only the
position sums are carried, updated in O(1) per sample (the paper's
"recursive estimation through least squares"). For float32 accuracy time is
measured from the first sample and positions from the first observation:
least squares is shift-equivariant, so this changes nothing but rounding.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from rals_jax.config import Params, StaticConfig


@struct.dataclass
class LSSums:
    """Running sums of one episode (each field a tuple of x, y, z components).

    Attributes:
      y_ref: first observation, gravity-corrected, m.
      sy: sum of (corrected observation - y_ref), m.
      sty: sum of tau (corrected observation - y_ref), tau = t - dt, m s.
    """

    y_ref: tuple
    sy: tuple
    sty: tuple


def ls_init(dtype) -> LSSums:
    """Empty sums."""
    z = jnp.zeros((), dtype)
    return LSSums(y_ref=(z, z, z), sy=(z, z, z), sty=(z, z, z))


def ls_update(s: LSSums, j, y: tuple, dt: float, g) -> LSSums:
    """Add flight sample j >= 1 (observed position y, components) at t = j dt."""
    t = j * dt
    tau = t - dt
    yc = (y[0], y[1], y[2] + 0.5 * g * t * t)
    first = j == 1
    y_ref = tuple(jnp.where(first, yc[i], s.y_ref[i]) for i in range(3))
    dy = tuple(yc[i] - y_ref[i] for i in range(3))
    return LSSums(
        y_ref=y_ref,
        sy=tuple(s.sy[i] + dy[i] for i in range(3)),
        sty=tuple(s.sty[i] + tau * dy[i] for i in range(3)),
    )


def ls_estimate(s: LSSums, n, dt: float):
    """Release state fitted to samples 1..n.

    Returns:
      (p0, v0, ok): components of position (m) and velocity (m/s) at t = 0,
      and whether n >= 2 (the fit needs two samples).
    """
    n = jnp.asarray(n)
    ok = n >= 2
    nf = jnp.maximum(n, 2).astype(s.sy[0].dtype)
    # With tau_j = (j - 1) dt: sum tau, sum tau^2 and the determinant in closed form.
    st = dt * nf * (nf - 1) / 2
    stt = dt * dt * (nf - 1) * nf * (2 * nf - 1) / 6
    det = dt * dt * nf * nf * (nf * nf - 1) / 12
    v = tuple((nf * s.sty[i] - st * s.sy[i]) / det for i in range(3))
    a = tuple((stt * s.sy[i] - st * s.sty[i]) / det for i in range(3))
    p0 = tuple(s.y_ref[i] + a[i] - v[i] * dt for i in range(3))
    return p0, v, ok


class FlightEstimator(NamedTuple):
    """A flight estimator as an ``(init, update, estimate)`` triple (optax's pattern), one episode.

    - ``init(dtype) -> state``: the empty state (a pytree of scalars);
    - ``update(state, k, y, params, static) -> state``: add flight sample
      k >= 1, observed at t = k dt (y: (x, y, z) components, m);
    - ``estimate(state, k, params, static) -> (p0, v0, ok)``: the release
      state at t = 0 of the fitted flight after samples 1..k, components m
      and m/s, and whether it is defined (``ok`` bool).

    Pure and elementwise: under ``vmap`` every leaf is a scalar per episode.
    ``params`` is the traced :class:`rals_jax.config.Params` (``g`` m/s^2),
    ``static`` the :class:`rals_jax.config.StaticConfig` (``dt`` s).
    """

    name: str
    init: Callable
    update: Callable
    estimate: Callable


def _ls_update(s: LSSums, k, y: tuple, params: Params, static: StaticConfig) -> LSSums:
    return ls_update(s, k, y, static.dt, params.g)


def _ls_estimate(s: LSSums, k, params: Params, static: StaticConfig):
    return ls_estimate(s, k, static.dt)


#: Known-g least squares on every sample so far, O(1) per sample (the paper's estimator).
LEAST_SQUARES = FlightEstimator("least_squares", ls_init, _ls_update, _ls_estimate)


def fit_parabola(positions: jnp.ndarray, dt: float = 0.01, g: float = 9.81):
    """Known-g least squares of flight samples at t = dt, 2 dt, ..., n dt.

    Uses the same O(1) running sums as the rollout.

    Args:
      positions: (n, 3) observed ball positions, n >= 2, m.
      dt: sample period, s.
      g: gravity, m/s^2.

    Returns:
      p0 (3,) m and v0 (3,) m/s at t = 0.
    """
    positions = jnp.asarray(positions)
    if positions.ndim != 2 or positions.shape[1] != 3 or positions.shape[0] < 2:
        raise ValueError(f"positions must have shape (n >= 2, 3), got {positions.shape}")

    def body(s, x):
        j, y = x
        return ls_update(s, j, (y[0], y[1], y[2]), dt, g), None

    n = positions.shape[0]
    js = jnp.arange(1, n + 1)
    s, _ = jax.lax.scan(body, ls_init(positions.dtype), (js, positions))
    p0, v0, _ = ls_estimate(s, n, dt)
    return jnp.stack(p0), jnp.stack(v0)
