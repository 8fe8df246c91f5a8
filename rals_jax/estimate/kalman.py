"""Kalman filter and fused estimator of the flight (docs/model.md §11.5).

Per axis the unknown is the release state theta = (p0, v0) at t = 0; flight
sample j (t_j = j dt) measures ``y_j = p0 + v0 t_j - g t_j^2/2 [z] + eps``,
eps ~ N(0, sigma^2), and the prior is ``theta ~ N(m, diag(P_p, P_v))``.
Known g and no drag make the dynamics deterministic and linear, so the
filter's estimate is the Bayesian linear-regression posterior mean
``(L0 + A)^-1 (L0 m + b)``, ``L0 = diag(1/P_p, 1/P_v)``,
``A = sum h h^T / sigma^2``, ``b = sum h y / sigma^2``, ``h = (1, t_j)``.
``KALMAN`` is the flight-only filter (P = inf: least squares, §11.4),
``FUSED`` starts from the method's release estimate.

Formulation: an information filter on centred running moments of
residuals against a fixed reference, solved by a row-scaled 2 x 2 system.

- **Update** (O(1) per received sample): the information of the samples,
  carried as Welford's running moments of the sample times and of the
  residuals ``e_j = y_j - ref(t_j)`` against a reference path: n, the mean
  time, ``sum (t - tbar)^2`` and, per axis, the mean residual and
  ``sum (t - tbar)(e - ebar)``. Centred moments never subtract two large
  sums (raw sums lose bits to ``n sum t^2 - (sum t)^2``), so float32 keeps
  its accuracy for any set of received samples. The reference starts at the
  prior mean where the variance is finite, else (as in least squares) at
  the first received observation and zero velocity, and stays there: the
  update is a handful of multiply-adds, no solve. (Moving the reference to
  the estimate after every sample would keep the residuals at the noise
  level and shrink the float32 error further, but costs a 2 x 2 solve per
  sample, for an error already far below any noise the camera has;
  docs/performance.md compares the two.) A zero-variance component keeps the
  prior mean as reference, so it is the prior to the last bit.
- **Estimate**: the normal equations times ``sigma^2``, row i then scaled
  by ``w_i = rho_i / (1 + rho_i)`` with ``rho_i = P_i / sigma^2``, so the
  prior enters as ``u_i = 1 / (1 + rho_i)`` on the diagonal:
  ``(diag(u) + diag(w) A') delta = diag(w) b'`` (delta: the estimate minus the reference). One system
  covers the whole range: P = 0 gives u = 1, w = 0 (the row pins
  delta_i = 0: the prior, whatever the samples; the covariance form's
  strength), P = inf gives u = 0, w = 1 (the plain data row: least squares;
  the information form's strength), and any P in between is the same
  equation times a positive factor, with no inf or 0/0 in either limit. In
  the time-centred moments the determinant and numerators are expanded so
  that the data's cross term cancels symbolically: every term of the
  determinant is >= 0, none is a difference. ``rho`` is clipped to R ~
  1/sqrt(tiny) of the dtype for finite P, so ``u_p u_v`` never underflows;
  a finite prior at R is, to the dtype's rounding, as weak as the data
  make it. The definedness ``ok`` is counted (samples plus finite
  variances >= 2 per axis), not read off the determinant.

The estimate is the posterior mean at any instant, and the prior itself
before the first sample (when the prior defines it).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from flax import struct

from rals_jax.config import Params, StaticConfig
from rals_jax.estimate.least_squares import FlightEstimator, Prior


@struct.dataclass
class KalmanState:
    """The filter of one episode (each field an (x, y, z) tuple of scalars, or a scalar).

    Attributes:
      ref_p, ref_v: the reference release state whose path the residuals are
        taken against, m and m/s: the prior mean where its variance is
        finite (so the prior's mean relative to the reference is 0); else
        (position) the first received observation carried back to t = 0
        along ``ref_v``, (velocity) 0.
      u_p, w_p, u_v, w_v: the prior's row weights of the scaled normal
        equations, dimensionless in [0, 1] (module docstring; u = 0, w = 1
        for an infinite variance, u = 1, w = 0 for a zero one).
      n: () int32, samples received.
      t_mean: () mean time of the received samples, s.
      t_m2: () sum over them of (t - t_mean)^2, s^2.
      r_mean: mean residual (observation - reference path), m.
      c_tr: sum of (t - t_mean)(residual - r_mean), m s.
    """

    ref_p: tuple
    ref_v: tuple
    u_p: tuple
    w_p: tuple
    u_v: tuple
    w_v: tuple
    n: jnp.ndarray
    t_mean: jnp.ndarray
    t_m2: jnp.ndarray
    r_mean: tuple
    c_tr: tuple


def _weights(var, sigma, dtype) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Row weights (u, w) of a prior variance var (m^2 or (m/s)^2) against the noise std sigma (m)."""
    var = jnp.asarray(var, dtype)
    sigma = jnp.asarray(sigma, dtype)
    # R: u >= 1/(1 + R), so u_p u_v stays a normal number of the dtype.
    big = float(0.25 / np.sqrt(np.finfo(dtype).tiny))
    inf = jnp.isinf(var)
    # var / sigma^2 may overflow to inf for a finite var (then clipped to R);
    # var = 0 is an exact prior whatever sigma (no 0/0).
    rho = jnp.where(var == 0, 0.0, jnp.minimum(var / (sigma * sigma), big))
    u = jnp.where(inf, 0.0, 1.0 / (1.0 + rho)).astype(dtype)
    w = jnp.where(inf, 1.0, rho / (1.0 + rho)).astype(dtype)
    return u, w


def kalman_init(prior: Prior) -> KalmanState:
    """The filter before any flight sample, started from ``prior`` (§11.5; var = inf: no prior)."""
    dtype = jnp.asarray(prior.p[0]).dtype
    z = jnp.zeros((), dtype)
    uw_p = [_weights(prior.var_p[i], prior.sigma[i], dtype) for i in range(3)]
    uw_v = [_weights(prior.var_v[i], prior.sigma[i], dtype) for i in range(3)]
    # Where the variance is infinite the prior mean is meaningless (zeros for
    # a method without one) and must not enter the residuals.
    ref_p = tuple(jnp.where(uw_p[i][0] > 0, jnp.asarray(prior.p[i], dtype), z) for i in range(3))
    ref_v = tuple(jnp.where(uw_v[i][0] > 0, jnp.asarray(prior.v[i], dtype), z) for i in range(3))
    return KalmanState(
        ref_p=ref_p,
        ref_v=ref_v,
        u_p=tuple(a[0] for a in uw_p),
        w_p=tuple(a[1] for a in uw_p),
        u_v=tuple(a[0] for a in uw_v),
        w_v=tuple(a[1] for a in uw_v),
        n=jnp.zeros((), jnp.int32),
        t_mean=z,
        t_m2=z,
        r_mean=(z, z, z),
        c_tr=(z, z, z),
    )


def _solve(s: KalmanState, i: int) -> tuple[jnp.ndarray, jnp.ndarray, jnp.ndarray]:
    """Axis i: the posterior mean minus the reference, (dp m, dv m/s), and whether it is defined."""
    a = s.n.astype(s.t_mean.dtype)
    tb, b2 = s.t_mean, s.t_m2
    up, wp, uv, wv = s.u_p[i], s.w_p[i], s.u_v[i], s.w_v[i]
    rb, c = s.r_mean[i], s.c_tr[i]
    ok = s.n + (up > 0).astype(jnp.int32) + (uv > 0).astype(jnp.int32) >= 2
    # sigma^2 times the row-scaled normal equations, in residuals (the prior
    # mean is the reference where it counts, so it adds no right-hand side):
    #   [[up + wp a,   wp a tb              ], [dp]   [wp a rb           ]
    #    [wv a tb,     uv + wv (a tb^2 + b2)]] [dv] = [wv (a tb rb + c)  ]
    # with the a^2 tb^2 terms of det and numerators cancelled by hand.
    det = up * uv + up * wv * (a * tb * tb + b2) + wp * uv * a + wp * wv * a * b2
    num_p = wp * a * (uv * rb + wv * (b2 * rb - tb * c))
    num_v = wv * (up * a * tb * rb + c * (up + wp * a))
    # det > 0 whenever ok in exact arithmetic; the guard only keeps a
    # degenerate call (e.g. a repeated sample time) finite.
    det = jnp.where(ok & (det > 0), det, 1.0)
    return num_p / det, num_v / det, ok


def kalman_update(s: KalmanState, j, y: tuple, dt: float, g) -> KalmanState:
    """Add received flight sample j >= 1 (observed position y, (x, y, z) components, m) at t = j dt (s).

    ``g``: gravity, m/s^2.
    """
    dtype = s.t_mean.dtype
    t = jnp.asarray(j, jnp.int32).astype(dtype) * dt
    g = jnp.asarray(g, dtype)
    # Gravity-corrected observation: the z model is then linear in (p0, v0).
    yc = (jnp.asarray(y[0], dtype), jnp.asarray(y[1], dtype), jnp.asarray(y[2], dtype) + 0.5 * g * t * t)
    first = s.n == 0
    ref_p = tuple(jnp.where(first & (s.u_p[i] == 0), yc[i] - s.ref_v[i] * t, s.ref_p[i]) for i in range(3))
    res = tuple((yc[i] - ref_p[i]) - s.ref_v[i] * t for i in range(3))
    n = s.n + 1
    nf = n.astype(dtype)
    # Welford: deviations from the old mean times deviations from the new one.
    dt_old = t - s.t_mean
    t_mean = s.t_mean + dt_old / nf
    r_mean = tuple(s.r_mean[i] + (res[i] - s.r_mean[i]) / nf for i in range(3))
    s = s.replace(
        ref_p=ref_p,
        n=n,
        t_mean=t_mean,
        t_m2=s.t_m2 + dt_old * (t - t_mean),
        r_mean=r_mean,
        c_tr=tuple(s.c_tr[i] + dt_old * (res[i] - r_mean[i]) for i in range(3)),
    )
    return s


def kalman_estimate(s: KalmanState) -> tuple[tuple, tuple, jnp.ndarray]:
    """Posterior mean of the release state at t = 0 (§11.5).

    Returns:
      (p0, v0, ok): (x, y, z) components of position (m) and velocity (m/s),
      and whether the posterior is defined: on every axis, samples received
      plus finite prior variances (of p and of v) >= 2. Where not defined the
      values are finite and meaningless.
    """
    sol = [_solve(s, i) for i in range(3)]
    p0 = tuple(s.ref_p[i] + sol[i][0] for i in range(3))
    v0 = tuple(s.ref_v[i] + sol[i][1] for i in range(3))
    return p0, v0, sol[0][2] & sol[1][2] & sol[2][2]


def _no_prior(dtype) -> Prior:
    z = jnp.zeros((), dtype)
    inf = jnp.full((), jnp.inf, dtype)
    one = jnp.ones((), dtype)
    return Prior((z, z, z), (z, z, z), (inf, inf, inf), (inf, inf, inf), (one, one, one))


def _kalman_init(prior: Prior, params: Params, static: StaticConfig) -> KalmanState:
    return kalman_init(_no_prior(jnp.asarray(prior.p[0]).dtype))


def _fused_init(prior: Prior, params: Params, static: StaticConfig) -> KalmanState:
    return kalman_init(prior)


def _update(s: KalmanState, j, y: tuple, params: Params, static: StaticConfig) -> KalmanState:
    return kalman_update(s, j, y, static.dt, params.g)


def _estimate(s: KalmanState, k, params: Params, static: StaticConfig):
    return kalman_estimate(s)


#: The flight-only Kalman filter (no prior, P = inf): least squares in recursive form, O(1) per sample.
KALMAN = FlightEstimator("kalman", _kalman_init, _update, _estimate)

#: The Bayesian filter started from the release estimate of the episode's :class:`Prior` (§11.5).
FUSED = FlightEstimator("fused", _fused_init, _update, _estimate, uses_prior=True)
