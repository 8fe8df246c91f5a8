"""Estimating the flight from noisy samples (SPEC §7).

Least squares on every flight sample seen so far, model
``p(t) = p0 + v0 t - g t^2/2 z`` with known gravity: separable per axis, two
unknowns each. The normal-equation sums are updated in O(1) per sample (the
paper's "recursive estimation through least squares"). For float32
accuracy the sums are kept relative to the first sample (time and position):
least squares is shift-equivariant, so this changes nothing but rounding.
"""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct


@struct.dataclass
class LSState:
    """Running least-squares sums, all relative to the first sample.

    Attributes:
      n: number of samples.
      t_ref: time of the first sample, s.
      y_ref: (3,) first sample (gravity-corrected), m.
      st, stt: sums of tau and tau^2 (tau = t - t_ref), s, s^2.
      sy, sty: (3,) sums of y' and tau y' (y' = gravity-corrected sample minus y_ref).
    """

    n: jnp.ndarray
    t_ref: jnp.ndarray
    y_ref: jnp.ndarray
    st: jnp.ndarray
    stt: jnp.ndarray
    sy: jnp.ndarray
    sty: jnp.ndarray


def ls_init(dtype) -> LSState:
    """Empty sums."""
    z = jnp.zeros((), dtype)
    return LSState(n=z, t_ref=z, y_ref=jnp.zeros(3, dtype), st=z, stt=z, sy=jnp.zeros(3, dtype), sty=jnp.zeros(3, dtype))


def ls_update(state: LSState, t: jnp.ndarray, y: jnp.ndarray, g, use: jnp.ndarray = True) -> LSState:
    """Add one sample y (3,) at time t (s) when ``use`` is true; O(1)."""
    yc = y + jnp.zeros_like(y).at[2].set(0.5 * g * t * t)
    first = state.n == 0
    t_ref = jnp.where(first, t, state.t_ref)
    y_ref = jnp.where(first, yc, state.y_ref)
    tau = t - t_ref
    dy = yc - y_ref
    new = LSState(
        n=state.n + 1,
        t_ref=t_ref,
        y_ref=y_ref,
        st=state.st + tau,
        stt=state.stt + tau * tau,
        sy=state.sy + dy,
        sty=state.sty + tau * dy,
    )
    return jax_tree_where(use, new, state)


def ls_estimate(state: LSState):
    """The fitted release state.

    Returns:
      p0 (3,) m and v0 (3,) m/s at t = 0, and ok (bool): at least two samples.
    """
    ok = state.n >= 2
    det = state.n * state.stt - state.st * state.st
    det = jnp.where(ok & (det > 0), det, 1.0)
    a = (state.stt * state.sy - state.st * state.sty) / det
    v = (state.n * state.sty - state.st * state.sy) / det
    p0 = state.y_ref + a - v * state.t_ref
    return p0, v, ok


def fit_parabola(t: jnp.ndarray, y: jnp.ndarray, g: float = 9.81):
    """Batch known-g least squares through the running sums.

    Args:
      t: (n,) sample times, s.
      y: (n, 3) observed positions, m.

    Returns:
      p0 (3,) m and v0 (3,) m/s at t = 0.
    """
    state = ls_init(y.dtype)
    for i in range(t.shape[0]):
        state = ls_update(state, t[i], y[i], g)
    p0, v0, _ = ls_estimate(state)
    return p0, v0


def jax_tree_where(c, a, b):
    """Elementwise select between two pytrees of the same structure."""
    import jax

    return jax.tree_util.tree_map(lambda x, y: jnp.where(c, x, y), a, b)
