"""The statistics every table, claim and figure uses: one of each (issue #24).

- :func:`wilson_interval`: the 95 % Wilson score interval of a success rate
  (good coverage near 0 and 1, unlike the normal approximation).
- :func:`paired_gain`: the difference of two methods' success rates on the
  same launches (common random numbers) with a paired normal interval; its
  ``ddof`` is a required argument, so every caller states its convention.
- :func:`ceiling_successes`: the any-policy ceiling
  (:func:`rals_jax.robot.ceiling.any_policy_ceiling`) on the launches a grid
  result stores, the numerator of every ceiling rate.

It sits in the engine layer (it reads grid results) so that the results
module, the paper pipeline and the command line share it.
"""

from __future__ import annotations

import math
import types

import numpy as np

from rals_jax.config import Config


def wilson_interval(k, n, z: float = 1.96):
    """Wilson score interval of the proportion k/n (elementwise).

    Args:
      k: successes, array-like of ints. n: trials (> 0), broadcastable to k.
      z: normal quantile (1.96 for 95 %).

    Returns:
      (low, high) arrays in [0, 1].

    >>> lo, hi = wilson_interval(50, 100)
    >>> round(float(lo), 4), round(float(hi), 4)
    (0.4038, 0.5962)
    """
    k = np.asarray(k, np.float64)
    n = np.asarray(n, np.float64)
    if np.any(n <= 0):
        raise ValueError("n must be > 0")
    if np.any((k < 0) | (k > n)):
        raise ValueError("k must satisfy 0 <= k <= n")
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return np.clip(centre - half, 0.0, 1.0), np.clip(centre + half, 0.0, 1.0)


def paired_gain(ca, cb, *, ddof: int, z: float = 1.96) -> tuple[float, float, float]:
    """success(a) - success(b) on the same launches, with its paired normal interval (fractions).

    With d = ca - cb per launch (+1: only a caught it, -1: only b), the gain
    is mean(d) and the interval mean(d) ± z · std(d, ddof) / √n. For
    b_ launches only a caught and c_ only b caught, std(d, ddof)² is
    (b_ + c_ − (b_ − c_)²/n) / (n − ddof): ``ddof=0`` is the McNemar-type
    interval of docs/throw_variability.md, ``ddof=1`` the sample standard
    deviation the claims of ``rals-jax reproduce`` use.

    Args:
      ca, cb: (n,) booleans, whether method a / b caught each launch, n >= 1.
      ddof: 0 or 1, the delta degrees of freedom of the standard deviation.
      z: normal quantile (1.96 for 95 %).

    Returns:
      (gain, low, high), fractions in [-1, 1] (low and high are NaN when
      n <= ddof).
    """
    ca, cb = np.asarray(ca, bool).ravel(), np.asarray(cb, bool).ravel()
    if ca.shape != cb.shape or ca.size == 0:
        raise ValueError(f"paired_gain needs two equal, non-empty launch vectors, got {ca.shape} and {cb.shape}")
    if ddof not in (0, 1):
        raise ValueError(f"ddof must be 0 or 1, got {ddof!r}")
    n = ca.size
    d = ca.astype(np.float64) - cb.astype(np.float64)
    mean = d.mean()
    half = z * d.std(ddof=ddof) / math.sqrt(n) if n > ddof else float("nan")
    return float(mean), float(mean - half), float(mean + half)


def ceiling_successes(ds, config: Config, start_times_s, vmax_deg_s) -> np.ndarray:
    """The any-policy ceiling on a grid result's own launches (its ``p0``, ``v0``, ``t_ground`` variables).

    Args:
      ds: a grid result (xarray.Dataset) with (n, 3) ``p0`` / ``v0`` and (n,) ``t_ground``.
      config: the configuration (robot, g).
      start_times_s: when the arm starts, s after the release: a number or a sequence.
      vmax_deg_s: joint-velocity limit(s), deg/s: a number or a sequence.

    Returns:
      bool array ``np.shape(start_times_s) + np.shape(vmax_deg_s) + (n,)``:
      whether some joint-velocity-bounded motion catches each launch.
    """
    from rals_jax.robot.ceiling import any_policy_ceiling

    launches = types.SimpleNamespace(
        p0=np.asarray(ds["p0"].values, np.float64),
        v0=np.asarray(ds["v0"].values, np.float64),
        t_ground=np.asarray(ds["t_ground"].values, np.float64),
    )
    return np.asarray(any_policy_ceiling(launches, config, start_times_s, vmax_deg_s))


__all__ = ["ceiling_successes", "paired_gain", "wilson_interval"]
