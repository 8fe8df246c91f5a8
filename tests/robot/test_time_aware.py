"""The time-aware catch point (docs/model.md §11.6) against an independent numpy search.

The reference below is plain float64 numpy: the §11.6 definition read
literally, one candidate instant m at a time (vectorised over states only),
with the IK of docs/algorithm.md written out here (law of cosines, then
atan2(+-rho, d) - beta wrapped), itself checked against
``rals_jax.testing.reference.ik``. States are drawn around realistic throws
(release near (3.6, 0, 1.1) m at about (-5, 0, 3.5) m/s), joints anywhere
strictly inside the limits, k from -16 to 60.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rals_jax
from rals_jax.robot.catching import (
    NEAREST_REACHABLE,
    TIME_AWARE,
    CatchRule,
    select_catch_point_xyz,
    select_time_aware_xyz,
)
from rals_jax.robot.kinematics import ik_xyz, inverse_kinematics
from rals_jax.testing import reference as ref

CFG = rals_jax.paper()
P = CFG.params
DT = CFG.static.dt
LOOK = CFG.static.lookahead_steps
N = 3000


def _wrap(a):
    return np.pi - np.mod(np.pi - a, 2 * np.pi)


def _np_ik(c, robot):
    """Both IK solutions of points c (n, 3), float64: (q (n, 2, 3) rad, valid (n, 2))."""
    l2, l3 = float(robot.links[1]), float(robot.links[2])
    rel = c - np.asarray(robot.shoulder, np.float64)
    lo, hi = np.asarray(robot.lower, np.float64), np.asarray(robot.upper, np.float64)
    rho, d = np.hypot(rel[:, 0], rel[:, 1]), -rel[:, 2]
    c3 = (rho**2 + d**2 - l2**2 - l3**2) / (2 * l2 * l3)
    q3 = np.arccos(np.clip(c3, -1, 1))
    beta = np.arctan2(l3 * np.sin(q3), l2 + l3 * np.cos(q3))
    phi = np.arctan2(rel[:, 1], rel[:, 0])
    q = np.stack(
        [
            np.stack([phi, _wrap(np.arctan2(rho, d) - beta), q3], 1),
            np.stack([_wrap(phi + np.pi), _wrap(np.arctan2(-rho, d) - beta), q3], 1),
        ],
        1,
    )
    valid = (np.abs(c3) <= 1)[:, None] & np.all((q > lo) & (q < hi), -1)
    return q, valid


def brute_force(p, v, k, q, params=P, look=LOOK, dt=DT):
    """§11.6 literally, float64: every instant m in [max(k+1, 1), k+look].

    Returns (found (n,), m (n,) int, best margin (n,) s, margins (n, look) s
    of the instants k+1 .. k+look, -inf where not a candidate).
    """
    p, v, q = (np.asarray(a, np.float64) for a in (p, v, q))
    g, vmax = float(params.g), float(params.vmax)
    n = len(k)
    margins = np.full((n, look), -np.inf)
    for j in range(look):
        m = k + 1 + j
        t = m * dt
        c = p + v * t[:, None]
        c[:, 2] -= 0.5 * g * t * t
        qs, valid = _np_ik(c, params.robot)
        t_arm = np.where(valid, np.abs(qs - q[:, None, :]).max(-1) / vmax, np.inf).min(-1)
        ok = (m >= 1) & np.isfinite(t_arm)
        margins[:, j] = np.where(ok, (m - k) * dt - t_arm, -np.inf)
    j = np.argmax(margins, 1)  # first maximum: the earliest on ties
    best = margins[np.arange(n), j]
    return np.isfinite(best), k + 1 + j, best, margins


def _states(n, seed):
    rng = np.random.default_rng(seed)
    p = rng.normal([3.6, 0.0, 1.1], [0.1, 0.1, 0.15], (n, 3))
    v = rng.normal([-5.0, 0.0, 3.5], [0.7, 0.3, 0.7], (n, 3))
    lo, hi = np.asarray(P.robot.lower, np.float64), np.asarray(P.robot.upper, np.float64)
    q = rng.uniform(lo + 0.01, hi - 0.01, (n, 3))
    k = rng.integers(-16, 61, n).astype(np.int32)
    return p, v, k, q


@functools.lru_cache
def _batched(search, **kw):
    """The rule vmapped over episodes (params traced, so one compile per shape and dtype)."""
    static = rals_jax.paper(search=search, **kw).static

    def one(p, v, k, q, params):
        return select_time_aware_xyz(
            tuple(p[i] for i in range(3)),
            tuple(v[i] for i in range(3)),
            k,
            tuple(q[i] for i in range(3)),
            params,
            static,
        )

    return jax.jit(jax.vmap(one, in_axes=(0, 0, 0, 0, None)))


def _run(search, p, v, k, q, dtype=jnp.float32, **kw):
    target, found, m = _batched(search, **kw)(
        jnp.asarray(p, dtype), jnp.asarray(v, dtype), jnp.asarray(k), jnp.asarray(q, dtype), P
    )
    return np.stack([np.asarray(c) for c in target], 1), np.asarray(found), np.asarray(m)


def _margin_at(margins, k, m):
    j = m - k - 1
    inside = (j >= 0) & (j < margins.shape[1])
    return np.where(inside, margins[np.arange(len(k)), np.clip(j, 0, margins.shape[1] - 1)], -np.inf)


@pytest.fixture(scope="module")
def states():
    return _states(N, seed=11)


@pytest.fixture(scope="module")
def reference(states):
    return brute_force(*states)


@pytest.fixture(scope="module")
def full(states):
    return _run("full", *states)


def test_numpy_ik_matches_the_reference_module():
    """The test's vectorised IK is the reference's (independent numpy) IK."""
    rng = np.random.default_rng(3)
    c = np.asarray(P.robot.shoulder, np.float64) + rng.uniform(-0.65, 0.65, (400, 3))
    qs, valid = _np_ik(c, P.robot)
    for i in range(len(c)):
        rq, rv = ref.ik(c[i])
        np.testing.assert_array_equal(valid[i], rv)
        np.testing.assert_allclose(qs[i], rq, atol=1e-12)
    assert valid.any(1).sum() > 100


def test_ik_xyz_matches_inverse_kinematics():
    """ik_xyz gives the solutions and validity of inverse_kinematics, up to rounding at a limit."""
    rng = np.random.default_rng(5)
    c = np.asarray(P.robot.shoulder, np.float64) + rng.uniform(-0.65, 0.65, (20000, 3))
    c32 = jnp.asarray(c, jnp.float32)
    q_ref, v_ref = (np.asarray(a) for a in inverse_kinematics(c32, P.robot))
    qa, qb, va, vb = ik_xyz(c32[:, 0], c32[:, 1], c32[:, 2], P.robot)
    q = np.stack([np.stack([np.asarray(x) for x in qa], -1), np.stack([np.asarray(x) for x in qb], -1)], 1)
    valid = np.stack([np.asarray(va), np.asarray(vb)], 1)
    assert np.all(np.isfinite(q))
    both = valid & v_ref
    assert both.sum() > 5000
    np.testing.assert_allclose(q[both], q_ref[both], atol=2e-5)
    # Validity differs only within rounding of a joint limit.
    lo, hi = np.asarray(P.robot.lower), np.asarray(P.robot.upper)
    near = np.any((np.abs(q_ref - lo) < 1e-4) | (np.abs(q_ref - hi) < 1e-4), -1)
    assert np.all((valid == v_ref) | near)
    # And the numpy IK in float64 agrees too.
    qn, vn = _np_ik(c, P.robot)
    assert np.mean(vn == valid) > 0.999


def test_full_search_equals_the_brute_force(states, reference, full):
    """search="full": same found and instant as the float64 definition, but for float ties."""
    _, v, k, _ = states
    found_ref, m_ref, best, margins = reference
    _, found, m = full
    np.testing.assert_array_equal(found, found_ref)
    assert 0.3 < found.mean() < 0.9, "the draw should mix reachable and unreachable paths"
    same = (m == m_ref) | ~found_ref
    rate = same.mean()
    print(f"full vs brute force: {rate:.4%} identical m over {found_ref.sum()} found states")
    assert rate >= 0.995
    np.testing.assert_allclose(_margin_at(margins, k, m)[~same], best[~same], atol=1e-5)


def test_fast_search_against_the_full_search(states, reference, full):
    """search="fast" (window, 16 coarse + 5 fine): measured agreement with the full search.

    Measured on this draw (seed 11, 3000 states, 1606 with a candidate):
    95.2 % identical instant, 95.4 % within 10 ms of the best margin, 5
    found targets missed. The misses are thin or split reachable sets and
    margins with a jump: along one pass through the workspace the margin is
    not unimodal, since the best IK pose can switch (q1 half a turn apart),
    often at the last reachable instant, which a coarse stride of 2 skips.
    So the worst loss is large (1.1 s; the 99th percentile 0.68 s). With
    coarse=32 (stride 1 on these windows) it is the full search.
    """
    _, _, k, _ = states
    found_ref, _, best, margins = reference
    _, found_full, m_full = full
    _, found, m = _run("fast", *states)
    assert np.mean(found == found_full) >= 0.998
    assert not np.any(found & ~found_full), "fast found a candidate the full search did not"
    agree = (m == m_full)[found_full]
    fast_margin = _margin_at(margins, k, m)
    loss = best[found_full] - fast_margin[found_full]
    finite = np.isfinite(loss)
    print(
        f"fast vs full: {agree.mean():.4%} identical m over {found_full.sum()} found states; "
        f"found lost {np.sum(~finite)}; worst finite loss {loss[finite].max():.3f} s; "
        f"99th percentile of the loss {np.quantile(loss, 0.99):.3f} s; "
        f"{np.mean(loss <= 0.01):.4%} within 10 ms of the best"
    )
    assert agree.mean() >= 0.94
    # The fast result is a real candidate whose margin is never above the best.
    assert np.all(fast_margin[found] <= best[found] + 1e-5)
    assert np.mean(loss <= 0.01) >= 0.945
    # A stride of 1 makes the coarse pass exhaustive over the window: then the result is the full search's.
    _, _, m32 = _run("fast", *states, coarse=32)
    assert np.mean((m32 == m_full)[found_full]) >= 0.995


def test_margin_semantics_by_hand():
    """A later candidate reached in time beats a nearer one the arm cannot reach in time.

    The ball crosses in front of the arm at its home pose along +y at
    0.8 m/s, a few cm from the end effector, nearly level for 0.3 s. The
    nearest candidate (the paper's rule) is the first instant, 0.01 s away,
    which needs q1 to turn ~0.1 rad (0.04 s at 135 deg/s): a negative
    margin. The time-aware rule waits for a point the arm reaches with time
    to spare.
    """
    q0 = np.asarray(P.robot.q0, np.float64)
    ee = np.asarray(rals_jax.forward_kinematics(jnp.asarray(q0, jnp.float32)), np.float64)
    p = np.array([[ee[0] - 0.02, 0.03, ee[2] - 0.02]])
    v = np.array([[0.0, 0.8, 1.5]])
    k = np.array([0], np.int32)
    # Padded to the batch of test_nothing_reachable_is_not_found_and_finite: one compile.
    pad = _unreachable()
    pb, vb, kb, qb = (np.concatenate([x, y[: SMALL - 1]]) for x, y in zip((p, v, k, q0[None]), pad, strict=True))
    nearest = jax.jit(
        jax.vmap(lambda p, v, k, ee: select_catch_point_xyz(tuple(p), tuple(v), k, tuple(ee), P, CFG.static))
    )
    _, found_n, m_n = nearest(
        jnp.asarray(p, jnp.float32), jnp.asarray(v, jnp.float32), jnp.asarray(k), jnp.asarray(ee[None], jnp.float32)
    )
    results = {}
    for search in ("full", "fast"):
        target, found, m = _run(search, pb, vb, kb, qb)
        assert found[0] and not found[1:].any()
        results[search] = (target[0], int(m[0]))
    _, mm, best, margins = brute_force(p, v, k, q0[None])
    assert bool(found_n[0]) and int(m_n[0]) == 1, "the nearest candidate is the first instant"
    assert margins[0, 0] < 0 < best[0]
    assert results["full"][1] == results["fast"][1] == int(mm[0]) > 1
    want = ref.ball_position(p[0], v[0], int(mm[0]) * DT)
    np.testing.assert_allclose(results["fast"][0], want, atol=1e-5)
    # The rule object: called with q last, returns (target, found) and ignores ee.
    rule = jax.jit(
        jax.vmap(lambda p, v, k, ee, q: TIME_AWARE.select(tuple(p), tuple(v), k, tuple(ee), P, CFG.static, tuple(q)))
    )
    f32 = [jnp.asarray(a, jnp.float32) for a in (p, v, ee[None] + 1.0, q0[None])]
    target, found = rule(f32[0], f32[1], jnp.asarray(k), f32[2], f32[3])
    assert bool(found[0])
    np.testing.assert_allclose(np.array([np.asarray(c)[0] for c in target]), want, atol=1e-5)


def test_rule_objects():
    assert TIME_AWARE.uses_joints and TIME_AWARE.name == "time_aware"
    assert not NEAREST_REACHABLE.uses_joints
    assert CatchRule("mine", NEAREST_REACHABLE.select).uses_joints is False


SMALL = 5


def _unreachable():
    """SMALL states whose paths never enter the workspace (or are absurd)."""
    p = np.array([[10.0, 0.0, 1.0], [0.0, 0.0, 0.0], [3.6, 0.0, 1.1], [1e6, -1e6, 1e6], [0.0, 0.0, 1.6]])
    v = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [5.0, 0.0, 3.0], [1e6, 1e6, -1e6], [0.0, 0.0, 50.0]])
    q = np.tile(np.asarray(P.robot.q0, np.float64), (SMALL, 1))
    k = np.array([0, 5, -16, 30, 2], np.int32)
    return p, v, k, q


@pytest.mark.parametrize("search", ["full", "fast"])
def test_nothing_reachable_is_not_found_and_finite(search):
    target, found, m = _run(search, *_unreachable())
    assert not found.any()
    assert np.all(np.isfinite(target))
    assert m.dtype == np.int32


def test_float64(states, reference):
    """In float64 the full search is the brute force on every state, and fast agrees as in float32."""
    p, v, k, q = (a[:1000] for a in states)
    found_ref, m_ref, _, _ = (a[:1000] for a in reference)
    with jax.enable_x64(True):
        target, found, m = _run("full", p, v, k, q, jnp.float64)
        _, found_f, m_f = _run("fast", p, v, k, q, jnp.float64)
    assert target.dtype == np.float64
    np.testing.assert_array_equal(found, found_ref)
    np.testing.assert_array_equal(m[found_ref], m_ref[found_ref])
    assert np.mean((m_f == m)[found_ref]) >= 0.94
