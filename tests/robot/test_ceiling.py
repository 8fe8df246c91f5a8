"""The any-policy ceiling (rals_jax.robot.ceiling) against a slow numpy reference, its properties, the simulator.

The reference below is written from docs/model.md §2 (the closed-form IK,
the joint limits) and the ceiling's definition alone: float64, plain loops,
``math`` only, a fixed 0.5 ms grid over the whole flight.
"""

from __future__ import annotations

import math

import jax
import numpy as np
import pytest

import rals_jax
from rals_jax.robot import ceiling
from rals_jax.robot.ceiling import any_policy_ceiling, latest_start_time

CFG = rals_jax.paper()
G = 9.81
SHOULDER = (0.0, 0.0, 1.60)
L2 = L3 = 0.30
LOWER = tuple(math.radians(a) for a in (-150.0, -105.0, 0.0))
UPPER = tuple(math.radians(a) for a in (150.0, 105.0, 135.0))
Q0 = tuple(math.radians(a) for a in (0.0, 45.0, 90.0))
#: The reference's time step, s.
REF_STEP = 0.5e-3
#: Start times of the paper: the anticipating arm (L - T) dt and the classical switch S dt.
EARLY, LATE = -0.16, 0.20


# --------------------------------------------------------------------------- the numpy reference


def _wrap(a: float) -> float:
    """Angle in (-pi, pi]."""
    while a <= -math.pi:
        a += 2 * math.pi
    while a > math.pi:
        a -= 2 * math.pi
    return a


def ref_ik(x: float, y: float, z: float) -> list[tuple[float, float, float]]:
    """The valid IK solutions of a point (docs/model.md §2): facing it, or turned by pi and reaching back."""
    rx, ry, d = x - SHOULDER[0], y - SHOULDER[1], SHOULDER[2] - z
    rho = math.hypot(rx, ry)
    c3 = (rho * rho + d * d - L2 * L2 - L3 * L3) / (2 * L2 * L3)
    if abs(c3) > 1.0:
        return []
    q3 = math.acos(c3)
    beta = math.atan2(L3 * math.sin(q3), L2 + L3 * math.cos(q3))
    phi = math.atan2(ry, rx)
    out = []
    for q1, r in ((phi, rho), (_wrap(phi + math.pi), -rho)):
        q = (q1, _wrap(math.atan2(r, d) - beta), q3)
        if all(LOWER[i] < q[i] < UPPER[i] for i in range(3)):
            out.append(q)
    return out


def ref_distance(x: float, y: float, z: float) -> float:
    """min over valid poses of max_i |q_i - q0_i|, rad; inf if unreachable."""
    best = math.inf
    for q in ref_ik(x, y, z):
        best = min(best, max(abs(q[i] - Q0[i]) for i in range(3)))
    return best


def ref_latest(p0, v0, t_ground, vmax_rad_s, offsets=((0.0, 0.0, 0.0),)):
    """Latest start times (len(vmax), n): max over the 0.5 ms grid of t - D(t)/vmax; also the last reachable time.

    ``offsets``: points tried around the ball (the default, the ball itself;
    a cloud of points within the catch radius explains the simulator's few
    catches the point-contact ceiling calls impossible).
    """
    n = len(t_ground)
    late = np.full((len(vmax_rad_s), n), -np.inf)
    last = np.full(n, -np.inf)
    for i in range(n):
        k_max = int(math.floor(float(t_ground[i]) / REF_STEP))
        for k in range(k_max + 1):
            t = k * REF_STEP
            x = p0[i][0] + v0[i][0] * t
            y = p0[i][1] + v0[i][1] * t
            z = p0[i][2] + v0[i][2] * t - 0.5 * G * t * t
            if math.dist((x, y, z), SHOULDER) > L2 + L3 + 0.05:
                continue
            dist = min(ref_distance(x + o[0], y + o[1], z + o[2]) for o in offsets)
            if dist == math.inf:
                continue
            last[i] = t
            for j, vm in enumerate(vmax_rad_s):
                late[j, i] = max(late[j, i], t - dist / vm)
    return late, last


def ref_catch_duration(p0, v0, t_ground, vmax_rad_s, start, step=1e-5):
    """How long (s) the catch condition D(t) <= vmax (t - start), t >= max(start, 0), holds on one path (fine grid).

    A verdict that depends on the time grid is one where this is shorter
    than the grids' steps. ``vmax_rad_s = inf`` gives how long the path is
    reachable at all after ``max(start, 0)``.
    """
    total = 0.0
    for k in range(int(math.floor(t_ground / step)) + 1):
        t = k * step
        if t < max(start, 0.0):
            continue
        x, y = p0[0] + v0[0] * t, p0[1] + v0[1] * t
        z = p0[2] + v0[2] * t - 0.5 * G * t * t
        if math.dist((x, y, z), SHOULDER) > L2 + L3 + 0.05:
            continue
        dist = ref_distance(x, y, z)
        if dist < math.inf and (vmax_rad_s == math.inf or dist <= vmax_rad_s * (t - start)):
            total += step
    return total


def _host(launches):
    return (
        np.asarray(launches.p0, np.float64).tolist(),
        np.asarray(launches.v0, np.float64).tolist(),
        np.asarray(launches.t_ground, np.float64),
    )


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def launches():
    return rals_jax.sample_launches(jax.random.key(0), 200, CFG)


@pytest.fixture(scope="module")
def reference(launches):
    vmax = np.deg2rad([90.0, 135.0])
    return ref_latest(*_host(launches), vmax)


def _box_launches(n: int, seed: int = 0, spread: float = 1.0):
    """Launches drawn from the paper's box (and a wider one) without the validity filter: many never enter reach."""
    rng = np.random.default_rng(seed)
    pi = rng.uniform([3.5, -0.1, 0.8], [3.75, 0.1, 1.4], (n, 3))
    pf = np.concatenate([rng.uniform([-3.0, -1.0 * spread], [0.0, 1.0 * spread], (n, 2)), np.zeros((n, 1))], axis=1)
    tf = rng.uniform(0.5, 1.5, n)
    v0 = (pf - pi) / tf[:, None] + np.stack([np.zeros(n), np.zeros(n), G * tf / 2], axis=1)
    dtype = ceiling._working_dtype()
    return rals_jax.Launches(
        p0=pi.astype(dtype),
        v0=v0.astype(dtype),
        tof=tf.astype(dtype),
        t_ground=tf.astype(dtype),
        index=np.arange(n, dtype=np.int32),
    )


# --------------------------------------------------------------------------- agreement with the reference


#: A verdict may depend on the time grid only where the catch condition holds for less than this, s
#: (two steps of the 0.5 ms grids): a sliver of the path that one grid samples and the other does not.
SLIVER_S = 1e-3


def _check_verdicts(got, ref_late, launches, vmax_rad_s, start) -> int:
    """Disagreements of ``got`` with the reference at one start time; each must be a sliver. Returns the count."""
    p0, v0, tg = _host(launches)
    bad = np.flatnonzero(got != (start <= ref_late))
    for i in bad:
        duration = ref_catch_duration(p0[i], v0[i], float(tg[i]), vmax_rad_s, start)
        assert duration < SLIVER_S, (i, start, vmax_rad_s, duration)
    return len(bad)


def test_matches_the_numpy_reference_launch_by_launch(launches, reference):
    ref_late, _ = reference
    vmax = np.deg2rad([90.0, 135.0])
    got = any_policy_ceiling(launches, CFG, [LATE, EARLY], [90.0, 135.0])
    assert got.shape == (2, 2, 200) and got.dtype == bool
    late = latest_start_time(launches, CFG, [90.0, 135.0])
    assert late.shape == (2, 200) and late.dtype == np.float32
    # The latest start times agree to the grid resolution on most launches. A few
    # differ by up to tens of ms: near the robot's vertical axis q1 sweeps fast, so
    # t - D(t)/vmax has narrow peaks that a 0.5 ms grid can miss (either grid).
    both = np.isfinite(ref_late) & np.isfinite(late)
    err = np.abs(late[both] - ref_late[both])
    assert np.median(err) < 1e-3, np.median(err)
    assert np.mean(err > 5e-3) < 0.03, np.sort(err)[-10:]
    # A launch reachable on one grid only grazes the workspace for less than a sliver.
    p0, v0, tg = _host(launches)
    for i in np.flatnonzero(np.isfinite(ref_late[0]) != np.isfinite(late[0])):
        assert ref_catch_duration(p0[i], v0[i], float(tg[i]), math.inf, -1.0) < SLIVER_S, i
    # Verdicts: launch by launch; a disagreement only where the catch condition holds for a sliver.
    total = 0
    for i_s, start in enumerate((LATE, EARLY)):
        for i_v in range(2):
            total += _check_verdicts(got[i_s, i_v], ref_late[i_v], launches, vmax[i_v], start)
    assert total <= 4, total  # measured: 0 of the 800 verdicts


def test_float64_matches_the_reference(launches, reference):
    ref_late, _ = reference
    vmax = np.deg2rad([90.0, 135.0])
    with jax.enable_x64(True):
        l64 = launches.to_host(np.float64)
        late = latest_start_time(l64, CFG, [90.0, 135.0])
        got = any_policy_ceiling(l64, CFG, [LATE, EARLY], [90.0, 135.0])
    assert late.dtype == np.float64
    late32 = latest_start_time(launches, CFG, [90.0, 135.0])
    both = np.isfinite(late) & np.isfinite(late32)
    assert np.median(np.abs(late[both] - late32[both])) < 1e-5
    total = 0
    for i_s, start in enumerate((LATE, EARLY)):
        for i_v in range(2):
            total += _check_verdicts(got[i_s, i_v], ref_late[i_v], launches, vmax[i_v], start)
    assert total <= 4, total


# --------------------------------------------------------------------------- properties


def test_monotone_in_vmax_and_in_an_earlier_start(launches):
    mixed = _box_launches(300, seed=1, spread=1.5)
    vmax = [45.0, 90.0, 135.0, 180.0, 225.0, 1000.0]
    starts = [0.5, 0.3, 0.2, 0.1, 0.0, -0.16, -0.3]  # later to earlier
    for batch in (launches, mixed):
        got = any_policy_ceiling(batch, CFG, starts, vmax).astype(int)
        assert got.shape == (7, 6, len(batch))
        assert (np.diff(got, axis=1) >= 0).all()  # faster never loses a launch
        assert (np.diff(got, axis=0) >= 0).all()  # earlier never loses a launch
        late = latest_start_time(batch, CFG, vmax)
        assert (late[1:] >= late[:-1]).all()


def test_a_path_that_never_enters_the_workspace_is_never_catchable():
    # Throws 1.5 times as wide as the paper's: many pass the robot by.
    mixed = _box_launches(300, seed=2, spread=1.5)
    p0, v0, tg = _host(mixed)
    _, last = ref_latest(p0, v0, tg, [1.0])
    got = any_policy_ceiling(mixed, CFG, [-10.0, 0.0], [36_000.0])[:, 0]
    late = latest_start_time(mixed, CFG, 36_000.0)
    never = ~np.isfinite(last)
    assert 30 < never.sum() < 270, never.sum()  # both kinds are well represented
    for i in np.flatnonzero(never & got[0]):  # only a graze the 0.5 ms reference steps over
        assert ref_catch_duration(p0[i], v0[i], float(tg[i]), math.inf, -1.0) < SLIVER_S, i
    assert (got[0] == np.isfinite(late)).all()
    assert (never & got[0]).sum() <= 2
    # A ball thrown 2 m to the side of the robot, and one straight down far in front of it.
    far = rals_jax.Launches(
        p0=np.array([[3.6, 2.0, 1.2], [3.0, 0.0, 1.2]], np.float32),
        v0=np.array([[-6.0, 0.0, 4.0], [0.0, 0.0, 0.0]], np.float32),
        tof=np.ones(2, np.float32),
        t_ground=np.array([1.0, 0.49], np.float32),
        index=np.arange(2, dtype=np.int32),
    )
    assert not any_policy_ceiling(far, CFG, -10.0, 36_000.0).any()
    assert (latest_start_time(far, CFG, 36_000.0) == -np.inf).all()


def test_with_a_huge_vmax_catchable_iff_the_path_is_reachable_after_the_start():
    mixed = _box_launches(300, seed=3, spread=1.5)
    p0, v0, tg = _host(mixed)
    _, last = ref_latest(p0, v0, tg, [1.0])  # the last reachable instant (0.5 ms grid)
    starts = [-1.0, 0.0, 0.3, 0.5, 0.7]
    got = any_policy_ceiling(mixed, CFG, starts, 36_000.0)
    # At 36 000 deg/s the longest joint move (300 deg of q1) takes 8.3 ms.
    for i_s, start in enumerate(starts):
        assert not got[i_s][last < start - 1e-3].any(), start
        sure = last > max(start, 0.0) + 0.012
        miss = np.flatnonzero(sure & ~got[i_s])
        for i in miss:  # reachable after the start only for a sliver
            assert ref_catch_duration(p0[i], v0[i], float(tg[i]), math.inf, start) < SLIVER_S + 0.012, (start, i)
        assert len(miss) <= 2, (start, miss)


def test_the_time_grid_has_converged():
    many = rals_jax.sample_launches(jax.random.key(0), 1000, CFG)
    starts, vmax = [LATE, 0.0, EARLY], [90.0, 135.0, 180.0]
    coarse = any_policy_ceiling(many, CFG, starts, vmax)
    fine = any_policy_ceiling(many, CFG, starts, vmax, grid=2 * ceiling.GRID - 1)  # half the step, a superset
    changed = (coarse != fine).sum(axis=-1)
    assert (changed <= 3).all(), changed  # at most 0.3 % of launches per cell (measured <= 3 of 2000)
    assert (coarse & ~fine).sum() <= 1  # the finer grid contains the coarse one (up to rounding)


# --------------------------------------------------------------------------- the simulator stays below it

#: Launches of the 2000 evaluation launches (key 0) that a simulated method
#: catches although the point-contact ceiling, from the method's own start
#: time, says no (measured when this test was written); the 2 cm catch radius
#: explains each.
RADIUS_CASES = (370, 769, 1774, 1817)


def _radius_cloud(r: float) -> tuple:
    """The ball itself and points at r/2 and r along 26 directions (a sampled 2 cm hand)."""
    dirs = [(a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1) if (a, b, c) != (0, 0, 0)]
    out = [(0.0, 0.0, 0.0)]
    for d in dirs:
        n = math.sqrt(sum(x * x for x in d))
        out += [tuple(s * x / n for x in d) for s in (0.5 * r, r)]
    return tuple(out)


@pytest.fixture(scope="module")
def with_cases(launches):
    extra = [rals_jax.sample_launches(jax.random.key(0), 1, CFG, start=i) for i in RADIUS_CASES]
    parts = [launches, *extra]
    return jax.tree_util.tree_map(lambda *a: np.concatenate([np.asarray(x) for x in a]), *parts)


@pytest.mark.parametrize("vmax_deg_s", [90.0, 135.0, 180.0])
def test_no_simulated_catch_beyond_the_ceiling(with_cases, vmax_deg_s):
    cfg = rals_jax.paper(vmax_deg_s=vmax_deg_s)
    late = latest_start_time(with_cases, cfg)
    early = any_policy_ceiling(with_cases, cfg, (CFG.static.memory - CFG.static.throw_samples) * CFG.static.dt)
    p0, v0, tg = _host(with_cases)
    explained = 0
    for method in ("oracle", "classical"):
        out = rals_jax.simulate(jax.random.key(1), with_cases, cfg, method)
        caught, started = np.asarray(out.caught), np.asarray(out.start_time_s)
        if method == "oracle":
            # The anticipating oracle starts at -0.16 s: nothing it catches is beyond the ceiling from then.
            assert not (caught & ~early).any(), np.flatnonzero(caught & ~early)
        # Per launch, from the method's own first move: a catch beyond the point-contact
        # ceiling must be within reach of a 2 cm hand (the catch radius) in time.
        for i in np.flatnonzero(caught & (started > late)):
            hand, _ = ref_latest([p0[i]], [v0[i]], tg[i : i + 1], [math.radians(vmax_deg_s)], _radius_cloud(0.0199))
            assert started[i] <= hand[0, 0] + 1e-6, (method, i, started[i], late[i], hand[0, 0])
            explained += 1
    assert explained <= 6, explained  # measured: 1, 1 and 3 at 90, 135 and 180 deg/s


# --------------------------------------------------------------------------- API and bad input


def test_shapes_dtypes_chunks_and_one_compile(launches):
    sub = launches.take(slice(0, 13))
    assert any_policy_ceiling(sub, CFG, 0.0).shape == (13,)
    assert any_policy_ceiling(sub, CFG, [0.0, 0.1], [[90.0, 135.0, 180.0]]).shape == (2, 1, 3, 13)
    assert latest_start_time(sub, CFG).shape == (13,)
    assert latest_start_time(sub, CFG, [90.0]).shape == (1, 13)
    # The default vmax is the configuration's.
    cfg90 = rals_jax.paper(vmax_deg_s=90.0)
    np.testing.assert_array_equal(latest_start_time(sub, cfg90), latest_start_time(sub, CFG, 90.0))
    # Chunking changes nothing, and one chunk size compiles once for every n.
    before = ceiling.TRACES["kernel"]
    a = latest_start_time(launches.take(slice(0, 5)), CFG, chunk=8)
    b = latest_start_time(sub, CFG, chunk=8)
    assert ceiling.TRACES["kernel"] == before + 1
    np.testing.assert_array_equal(a, b[:5])
    np.testing.assert_array_equal(b, latest_start_time(sub, CFG))


@pytest.mark.parametrize(
    "kwargs, error",
    [
        ({"launches": {"p0": 1}}, TypeError),
        ({"launches": (1, 2, 3)}, TypeError),
        ({"launches": None}, TypeError),
        ({"config": "paper"}, TypeError),
        ({"start_time_s": math.nan}, ValueError),
        ({"start_time_s": [0.0, math.inf]}, ValueError),
        ({"start_time_s": "0.2"}, TypeError),
        ({"start_time_s": None}, TypeError),
        ({"start_time_s": True}, TypeError),
        ({"start_time_s": []}, ValueError),
        ({"vmax_deg_s": -135.0}, ValueError),
        ({"vmax_deg_s": 0.0}, ValueError),
        ({"vmax_deg_s": [90.0, math.nan]}, ValueError),
        ({"vmax_deg_s": 40_000.0}, ValueError),
        ({"vmax_deg_s": "fast"}, TypeError),
        ({"grid": 8}, ValueError),
        ({"grid": 512.0}, TypeError),
        ({"chunk": 0}, ValueError),
    ],
)
def test_bad_input_is_refused_before_anything_compiles(launches, kwargs, error):
    args = {"launches": launches.take(slice(0, 3)), "config": CFG, "start_time_s": 0.0} | kwargs
    before = ceiling.TRACES["kernel"]
    with pytest.raises(error):
        any_policy_ceiling(args.pop("launches"), args.pop("config"), args.pop("start_time_s"), **args)
    assert ceiling.TRACES["kernel"] == before


def test_bad_launch_arrays_are_refused(launches):
    sub = launches.take(slice(0, 3))
    with pytest.raises(ValueError, match="finite"):
        any_policy_ceiling(sub.replace(p0=np.where(np.eye(3, dtype=bool), np.nan, np.asarray(sub.p0))), CFG, 0.0)
    with pytest.raises(ValueError, match="shape"):
        any_policy_ceiling(sub.replace(v0=np.zeros((3, 2), np.float32)), CFG, 0.0)
    with pytest.raises(TypeError, match="floating"):
        any_policy_ceiling(sub.replace(t_ground=np.ones(3, np.int32)), CFG, 0.0)
