"""Catch-point selection (docs/model.md §8).

Candidates are the estimated ball positions at the future control instants
``m dt``, ``m`` in ``[max(k + 1, 1), k + lookahead]``, that are reachable; the
target is the candidate closest to the current end effector (the paper's
rule), the earliest instant on ties.

The literal search (``search="full"``) tests every lookahead instant, every
step: 120 reachability tests per episode-step, which dominates the rollout.
The default (``search="fast"``) tests ``coarse + fine`` = 21:

1. the analytic window where the parabola can be reachable at all (x and y
   within l2 + l3 of the shoulder, linear in t; z above shoulder - (l2 + l3),
   quadratic in t) cuts the instants to N, typically 20-40;
2. a coarse pass tests ``coarse`` instants at a stride s = ceil(N/coarse)
   over the window;
3. a fine pass tests the ``fine`` instants centred on the best coarse one.

When the reachable instants form one interval at least s long and the
distance to the end effector is unimodal on it (a parabola arc against a
point: the normal case), the answer equals the full search whenever
s - 1 <= (fine - 1)/2, i.e. N <= 48 with the defaults (N <= 16 is tested
exhaustively). It can differ when the reachable set is thinner than the
stride, or split in two (a ball through the hole of the reach shell): rare
on the paper's throws; tests/sim/test_rollout.py and
tests/reference/test_rollout_vs_numpy_reference.py bound how often against the full search
and the numpy reference.

:func:`select_time_aware_xyz` (:data:`TIME_AWARE`, docs/model.md §11.6)
ranks the same candidates by the time margin ``T_ball - T_arm`` instead,
with the same two searches. Its margin is less regular than the distance
(the best IK pose can switch half a turn in q1 along one pass, often at the
last reachable instant), so the fast search misses more: on realistic
throws with random joints, 95 % identical instants to the full search
(tests/robot/test_time_aware.py); a larger ``coarse`` closes the gap.

All geometry is in (x, y, z) components so that under ``vmap`` the episode
axis is the only array axis (see :func:`rals_jax.robot.kinematics.reach_xyz`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import NamedTuple

import jax.numpy as jnp

from rals_jax.ballistics import position_xyz
from rals_jax.config import MAX_COARSE, Params, StaticConfig
from rals_jax.robot.kinematics import components, ik_xyz, reach_window_xyz, reach_xyz


def _candidate(p, v, m, valid, ee, params: Params, dt: float):
    x, y, z = position_xyz(p, v, m.astype(p[0].dtype) * dt, params.g)
    ok = valid & reach_xyz(x, y, z, params.robot)
    d2 = (x - ee[0]) ** 2 + (y - ee[1]) ** 2 + (z - ee[2]) ** 2
    return (x, y, z), jnp.where(ok, d2, jnp.inf), ok


def window_search(p, v, k, params: Params, static: StaticConfig, candidate: Callable):
    """The candidate search of docs/model.md §8 for any cost, one episode in components.

    ``candidate(m (n,) int32 instants, valid (n,) bool) -> (points
    components m, cost (n,), ok (n,))`` scores the estimated ball positions
    at instants m (cost inf where not a candidate). The search tests every
    lookahead instant (``search="full"``) or the analytic reach window with
    a coarse pass of ``static.coarse`` instants and a refinement of
    ``static.fine`` around the best; the least cost wins, the earliest on ties.

    Returns:
      (target components m, found bool, m_target int32 absolute instant).
    """
    dt = static.dt
    m_lo = jnp.maximum(k + 1, 1)
    m_hi = k + static.lookahead_steps
    if static.search == "full":
        m = k + 1 + jnp.arange(static.lookahead_steps, dtype=jnp.int32)
        pts, cost, ok = candidate(m, m >= m_lo)
        j = jnp.argmin(cost)
        return tuple(c[j] for c in pts), jnp.any(ok), m[j]

    t_a, t_b = reach_window_xyz(p, v, params)
    big = 1.0e6
    m_a = jnp.maximum(jnp.ceil(jnp.clip(t_a / dt, -big, big) - 1e-4).astype(jnp.int32), m_lo)
    m_b = jnp.minimum(jnp.floor(jnp.clip(t_b / dt, -big, big) + 1e-4).astype(jnp.int32), m_hi)
    n = m_b - m_a + 1
    stride = jnp.maximum((n + static.coarse - 1) // static.coarse, 1)
    # Candidates along a small array axis, reduced with argmin: unrolled as a
    # chain of scalar selects, XLA would duplicate the chain into every consumer.
    mc = m_a + stride * jnp.arange(static.coarse, dtype=jnp.int32)
    _, cc, _ = candidate(mc, mc <= m_b)
    jc = jnp.argmin(cc)
    h = (static.fine - 1) // 2
    mf = mc[jc] + jnp.arange(-h, h + 1, dtype=jnp.int32)
    valid = jnp.isfinite(cc[jc]) & (mf >= m_a) & (mf <= m_b)
    pts, cost, _ = candidate(mf, valid)
    j = jnp.argmin(cost)
    return tuple(c[j] for c in pts), jnp.isfinite(cost[j]), mf[j]


def select_catch_point_xyz(p, v, k, ee, params: Params, static: StaticConfig):
    """Target of one episode at control instant k, in components: the reachable candidate nearest ee.

    Args:
      p, v: estimated release state (parabola through it at t = 0), (x, y, z)
        components, m and m/s.
      k: () int32 control instant (t = k dt).
      ee: current end effector, components, m.

    Returns:
      (target components m, found bool, m_target int32 absolute instant).
    """
    return window_search(p, v, k, params, static, lambda m, ok: _candidate(p, v, m, ok, ee, params, static.dt))


class CatchRule(NamedTuple):
    """A catch-point rule, one episode at one control instant.

    ``select(p, v, k, ee, params, static) -> (target, found)``: from the
    estimated release state (p, v: (x, y, z) components, m and m/s, of the
    parabola through it at t = 0), the instant k (int32, t = k dt) and the
    current end effector ee (components, m), the target (components, m) and
    whether one was found (bool). Pure and elementwise in the episode.

    With ``uses_joints=True`` the simulator calls
    ``select(p, v, k, ee, params, static, q)`` instead, q the current joint
    angles as a (q1, q2, q3) tuple of scalars, rad (e.g. :data:`TIME_AWARE`,
    whose arm time is measured in joint space). The default False keeps
    ``CatchRule(name, select)`` and its six-argument call as they were.
    """

    name: str
    select: Callable
    uses_joints: bool = False


def _nearest(p, v, k, ee, params: Params, static: StaticConfig):
    target, found, _ = select_catch_point_xyz(p, v, k, ee, params, static)
    return target, found


#: The paper's rule: the reachable candidate nearest the end effector (earliest on ties).
NEAREST_REACHABLE = CatchRule("nearest_reachable", _nearest)


def call_catch_rule(rule: CatchRule, p, v, k, ee, params: Params, static: StaticConfig, q):
    """``rule.select`` as the simulator calls it: ``q`` (joints, rad) passed only where ``rule.uses_joints``.

    The one place the declared need turns into a call, for the rollout and
    for the check of a user's rule (:func:`rals_jax.sim.stages.check_program`).
    """
    extra = (q,) if rule.uses_joints else ()
    return rule.select(p, v, k, ee, params, static, *extra)


def select_catch_point(p_hat0, v_hat0, k, ee, params: Params, static: StaticConfig):
    """:func:`select_catch_point_xyz` for (3,) arrays of one episode.

    Returns:
      (target (3,) m, found bool, m_target int32).
    """
    target, found, m = select_catch_point_xyz(
        components(p_hat0), components(v_hat0), jnp.asarray(k, jnp.int32), components(ee), params, static
    )
    return jnp.stack(target, axis=-1), found, m


def _margin_candidate(p, v, m, valid, k, q, params: Params, dt: float):
    """Time margins T_ball - T_arm (s) of the candidates at instants m (docs/model.md §11.6).

    Args:
      p, v: estimated release state, components, m and m/s.
      m: (n,) int32 absolute instants; valid: (n,) bool, m inside the range.
      k: () int32 control instant; q: current joints, components, rad.

    Returns:
      (candidate components m, (n,) margin s: -inf where not a candidate, ok (n,) bool).
    """
    x, y, z = position_xyz(p, v, m.astype(p[0].dtype) * dt, params.g)
    qa, qb, va, vb = ik_xyz(x, y, z, params.robot)
    # Plain differences, no wrap: joints move inside their limits, a convex box.
    sa = jnp.maximum(jnp.maximum(jnp.abs(qa[0] - q[0]), jnp.abs(qa[1] - q[1])), jnp.abs(qa[2] - q[2]))
    sb = jnp.maximum(jnp.maximum(jnp.abs(qb[0] - q[0]), jnp.abs(qb[1] - q[1])), jnp.abs(qb[2] - q[2]))
    span = jnp.minimum(jnp.where(va, sa, jnp.inf), jnp.where(vb, sb, jnp.inf))
    # reach_xyz (the §8 candidate set) and the IK validity agree but for
    # rounding at a limit; requiring both keeps T_arm finite on every candidate.
    ok = valid & reach_xyz(x, y, z, params.robot) & (va | vb)
    t_ball = (m - k).astype(x.dtype) * dt
    margin = jnp.where(ok, t_ball - jnp.where(ok, span, 0.0) / params.vmax, -jnp.inf)
    return (x, y, z), margin, ok


def select_time_aware_xyz(p, v, k, q, params: Params, static: StaticConfig):
    """Time-aware target of one episode at control instant k (docs/model.md §11.6), in components.

    Among the §8 candidates (reachable estimated positions at instants m in
    [max(k + 1, 1), k + lookahead]) the one with the largest time margin
    ``T_ball - T_arm``, the earliest on ties: T_ball = (m - k) dt, and T_arm
    the least, over the valid IK solutions of the candidate, of
    max_i |q*_i - q_i| / vmax. ``static.search`` picks the exhaustive or the
    window + coarse-to-fine search, as in :func:`select_catch_point_xyz`.

    Args:
      p, v: estimated release state (parabola through it at t = 0), (x, y, z)
        components, m and m/s.
      k: () int32 control instant (t = k dt).
      q: current joint angles, (q1, q2, q3) components, rad.

    Returns:
      (target components m, found bool, m_target int32 absolute instant);
      the target is finite (a candidate point) even when nothing is found.
    """

    def cost(m, valid):
        # The largest margin is the least cost; inf where not a candidate, as the search expects.
        pts, margin, ok = _margin_candidate(p, v, m, valid, k, q, params, static.dt)
        return pts, -margin, ok

    return window_search(p, v, k, params, static, cost)


def _time_aware(p, v, k, ee, params: Params, static: StaticConfig, q):
    del ee  # the margin is measured in joint space, from q
    # The margin is not unimodal along the window (the best IK pose can jump
    # half a turn in q1): with the nearest rule's 16 coarse instants the fast
    # search missed the best candidate in 4.8 % of states, with twice as many
    # it matched the full search (tests/robot/test_time_aware.py).
    if static.search == "fast":
        static = dataclasses.replace(static, coarse=min(2 * static.coarse, MAX_COARSE))
    target, found, _ = select_time_aware_xyz(p, v, k, q, params, static)
    return target, found


#: The time-aware rule (docs/model.md §11.6): the candidate with the largest
#: time margin T_ball - T_arm (earliest on ties); called with the joints q.
TIME_AWARE = CatchRule("time_aware", _time_aware, uses_joints=True)
