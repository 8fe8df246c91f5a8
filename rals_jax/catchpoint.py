"""Catch-point selection (SPEC §8).

Candidates are the estimated ball positions at the future control instants
``m dt``, ``m`` in ``[max(k + 1, 1), k + lookahead]``, that are reachable; the
target is the candidate closest to the current end effector (the paper's
rule), the first instant on ties.

The literal search ("full") tests every lookahead instant, every step:
120 reachability tests per episode-step, which dominates the rollout. The
default ("fast") gives the same answer with ~23 tests:

1. the analytic window where the parabola can be reachable at all (x and y
   within l2 + l3 of the shoulder, linear in t; z above shoulder - (l2 + l3),
   quadratic in t) cuts the instants to N, typically 20-40;
2. a coarse pass tests ``coarse`` instants spread evenly (stride s) over the
   window;
3. a fine pass tests the ``fine`` instants around the best coarse one.

When the reachable instants form one interval longer than the stride and
the distance to the end effector is unimodal on it (the normal case: a
parabola arc against a point), the answer equals the full search as long as
s - 1 <= (fine - 1)/2, i.e. N <= 64 with the defaults. It can differ when
the reachable set is thinner than the stride, or split in two (a ball
passing through the hole of the reach shell); the cross-check against the
numpy reference measures how often (docs/performance.md).
"""

from __future__ import annotations

import jax.numpy as jnp

from rals_jax.config import Params, StaticConfig
from rals_jax.kinematics import is_reachable
from rals_jax.launches import ball_position, reach_window


def _evaluate(p_hat0, v_hat0, m, valid, ee, params: Params, static: StaticConfig):
    t = m.astype(p_hat0.dtype) * static.dt
    pts = ball_position(p_hat0, v_hat0, t, params.g)
    ok = valid & is_reachable(pts, params.robot)
    d2 = jnp.sum((pts - ee) ** 2, axis=-1)
    # Ties resolve to the earliest instant: d2 plus a tiny increasing key is
    # not needed, argmin already returns the first minimum in index order.
    return pts, jnp.where(ok, d2, jnp.inf), ok


def select_catch_point(p_hat0, v_hat0, k, ee, params: Params, static: StaticConfig):
    """Target for one episode at control instant k.

    Args:
      p_hat0, v_hat0: (3,) estimated release state (parabola through it at t = 0), m, m/s.
      k: () int, current control instant (t = k dt).
      ee: (3,) current end-effector position, m.

    Returns:
      (target (3,) m, found bool, m_target int): the chosen candidate and
      its absolute instant (meaningful only where found).
    """
    m_lo = jnp.maximum(k + 1, 1)
    m_hi = k + static.lookahead_steps
    if static.search == "full":
        m = k + 1 + jnp.arange(static.lookahead_steps)
        pts, d2, ok = _evaluate(p_hat0, v_hat0, m, m >= m_lo, ee, params, static)
        j = jnp.argmin(d2)
        return pts[j], jnp.any(ok), m[j]

    t_a, t_b = reach_window(p_hat0, v_hat0, params)
    dt = static.dt
    big = 1_000_000.0
    m_a = jnp.maximum(jnp.ceil(jnp.clip(t_a / dt, -big, big) - 1e-4).astype(jnp.int32), m_lo)
    m_b = jnp.minimum(jnp.floor(jnp.clip(t_b / dt, -big, big) + 1e-4).astype(jnp.int32), m_hi)
    n = m_b - m_a + 1
    stride = jnp.maximum((n + static.coarse - 1) // static.coarse, 1)
    mc = m_a + stride * jnp.arange(static.coarse)
    _, d2c, okc = _evaluate(p_hat0, v_hat0, mc, mc <= m_b, ee, params, static)
    best_c = mc[jnp.argmin(d2c)]
    h = (static.fine - 1) // 2
    mf = best_c + jnp.arange(-h, h + 1)
    pts, d2, ok = _evaluate(p_hat0, v_hat0, mf, (mf >= m_a) & (mf <= m_b) & jnp.any(okc), ee, params, static)
    j = jnp.argmin(d2)
    return pts[j], jnp.any(ok), mf[j]
