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
import numpy as np
from flax import struct

from rals_jax.config import DT_RANGE, Params, StaticConfig, check_real, check_value


@struct.dataclass
class Prior:
    """What a flight estimator may start from, one episode (each field an (x, y, z) tuple of scalars).

    Attributes:
      p, v: the release estimate (the method's, before any flight sample), m
        and m/s; zeros when the method has none.
      var_p, var_v: its variance per axis, m^2 and (m/s)^2: ``inf`` where
        the method has no release estimate, 0 for an exact one (docs/model.md §11.5).
      sigma: the camera's noise standard deviation per axis of the flight
        samples, m (docs/model.md §5).
    """

    p: tuple
    v: tuple
    var_p: tuple
    var_v: tuple
    sigma: tuple


@struct.dataclass
class LSSums:
    """Running sums of one episode over the received samples (x, y, z tuples, or scalars).

    Attributes:
      y_ref: first received observation, gravity-corrected, m.
      sy: sum of (corrected observation - y_ref), m.
      sty: sum of tau (corrected observation - y_ref), tau = t - dt, m s.
      n: () int32, samples received.
      j_last: () int32, the last received sample.
      st, stt: sums of tau and tau^2 over the received samples, s and s^2.
    """

    y_ref: tuple
    sy: tuple
    sty: tuple
    n: jnp.ndarray
    j_last: jnp.ndarray
    st: jnp.ndarray
    stt: jnp.ndarray


def ls_init(dtype) -> LSSums:
    """Empty sums."""
    z = jnp.zeros((), dtype)
    i = jnp.zeros((), jnp.int32)
    return LSSums(y_ref=(z, z, z), sy=(z, z, z), sty=(z, z, z), n=i, j_last=i, st=z, stt=z)


def ls_update(s: LSSums, j, y: tuple, dt: float, g) -> LSSums:
    """Add received flight sample j >= 1 (observed position y, components) at t = j dt."""
    t = j * dt
    tau = t - dt
    yc = (y[0], y[1], y[2] + 0.5 * g * t * t)
    first = s.n == 0
    y_ref = tuple(jnp.where(first, yc[i], s.y_ref[i]) for i in range(3))
    dy = tuple(yc[i] - y_ref[i] for i in range(3))
    return LSSums(
        y_ref=y_ref,
        sy=tuple(s.sy[i] + dy[i] for i in range(3)),
        sty=tuple(s.sty[i] + tau * dy[i] for i in range(3)),
        n=s.n + 1,
        j_last=jnp.asarray(j, jnp.int32),
        st=s.st + tau,
        stt=s.stt + tau * tau,
    )


def ls_estimate(s: LSSums, dt: float):
    """Release state fitted to the received samples (docs/model.md §11.4).

    Returns:
      (p0, v0, ok): components of position (m) and velocity (m/s) at t = 0,
      and whether two samples were received (the fit needs two).
    """
    ok = s.n >= 2
    nf = jnp.maximum(s.n, 2).astype(s.sy[0].dtype)
    # Samples 1 .. n (the paper's case: nothing lost, the last one is the
    # n-th): the time sums and the determinant in closed form, exactly the
    # paper's arithmetic; any other set of samples: the carried sums.
    # (Both measure tau from the first sample time dt: least squares is
    # shift-equivariant, the shift only keeps float32 accurate.)
    run = s.j_last == s.n
    st = jnp.where(run, dt * nf * (nf - 1) / 2, s.st)
    stt = jnp.where(run, dt * dt * (nf - 1) * nf * (2 * nf - 1) / 6, s.stt)
    det = jnp.where(run, dt * dt * nf * nf * (nf * nf - 1) / 12, jnp.where(ok, nf * s.stt - s.st * s.st, 1.0))
    v = tuple((nf * s.sty[i] - st * s.sy[i]) / det for i in range(3))
    a = tuple((stt * s.sy[i] - st * s.sty[i]) / det for i in range(3))
    p0 = tuple(s.y_ref[i] + a[i] - v[i] * dt for i in range(3))
    return p0, v, ok


class FlightEstimator(NamedTuple):
    """A flight estimator as an ``(init, update, estimate)`` triple (optax's pattern), one episode.

    - ``init(prior, params, static) -> state``: the state before any flight
      sample (a pytree of scalars), from the episode's :class:`Prior` (an
      estimator without a prior reads only its dtype, ``prior.p[0].dtype``);
    - ``update(state, j, y, params, static) -> state``: add received flight
      sample j >= 1, the ball at t = j dt (y: (x, y, z) components, m). It
      is called once per received sample, in order of j; a lost sample
      (docs/model.md §11.3) is never passed, and with latency sample j
      arrives at instant j + d (§11.2);
    - ``estimate(state, k, params, static) -> (p0, v0, ok)``: at control
      instant k, the release state at t = 0 of the fitted flight,
      components m and m/s, and whether it is defined (``ok`` bool).

    Pure and elementwise: under ``vmap`` every leaf is a scalar per episode.
    ``params`` is the traced :class:`rals_jax.config.Params` (``g`` m/s^2),
    ``static`` the :class:`rals_jax.config.StaticConfig` (``dt`` s).
    ``uses_prior``: the estimator reads the prior's variances, so a run
    measures them for a predictor's release estimates (calibration
    launches, docs/model.md §11.5).
    """

    name: str
    init: Callable
    update: Callable
    estimate: Callable
    uses_prior: bool = False


def _ls_init(prior: Prior, params: Params, static: StaticConfig) -> LSSums:
    return ls_init(prior.p[0].dtype)


def _ls_update(s: LSSums, j, y: tuple, params: Params, static: StaticConfig) -> LSSums:
    return ls_update(s, j, y, static.dt, params.g)


def _ls_estimate(s: LSSums, k, params: Params, static: StaticConfig):
    return ls_estimate(s, static.dt)


#: Known-g least squares on every received sample so far, O(1) per sample (the paper's estimator).
LEAST_SQUARES = FlightEstimator("least_squares", _ls_init, _ls_update, _ls_estimate)


def fit_parabola(positions: jnp.ndarray, dt: float = 0.01, g: float = 9.81, received=None):
    """Known-g least squares of flight samples at t = dt, 2 dt, ..., n dt.

    Uses the same O(1) running sums as the rollout.

    Args:
      positions: (n, 3) observed ball positions, n >= 2, m.
      dt: sample period, s.
      g: gravity, m/s^2.
      received: optional (n,) bool, the samples that arrived (at least two):
        the fit uses only those (docs/model.md §11.4).

    Returns:
      p0 (3,) m and v0 (3,) m/s at t = 0.

    Raises:
      ValueError: positions not (n >= 2, 3); dt outside [1e-4, 1] s or g
        outside (0, 100] m/s^2 (the ranges of :func:`rals_jax.paper`: a zero
        dt divides by zero, a negative one fits garbage, a NaN is NaN);
        ``received`` not (n,) bool with two samples.
      TypeError: dt or g not a real number (a bool or text).
    """
    dt = check_real("dt", dt, *DT_RANGE, unit="s")
    g = check_value("g", g)
    positions = jnp.asarray(positions)
    if positions.ndim != 2 or positions.shape[1] != 3 or positions.shape[0] < 2:
        raise ValueError(f"positions must have shape (n >= 2, 3), got {positions.shape}")

    n = positions.shape[0]
    if received is None:
        received = np.ones(n, bool)
    received = np.asarray(received)
    if received.shape != (n,) or received.dtype != bool:
        raise ValueError(f"received must be a ({n},) bool array, got {received.dtype} {received.shape}")
    if int(received.sum()) < 2:
        raise ValueError(f"the fit needs at least two received samples, got {int(received.sum())}")

    def body(s, x):
        j, y, ok = x
        new = ls_update(s, j, (y[0], y[1], y[2]), dt, g)
        return jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), new, s), None

    js = jnp.arange(1, n + 1, dtype=jnp.int32)
    s, _ = jax.lax.scan(body, ls_init(positions.dtype), (js, positions, jnp.asarray(received)))
    p0, v0, _ = ls_estimate(s, dt)
    return jnp.stack(p0), jnp.stack(v0)
