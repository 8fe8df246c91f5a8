"""The any-policy ceiling: could *any* joint-velocity-bounded motion catch the ball? (issue #11)

For a launch, a start time t_s and a joint-velocity limit vmax, the question
is: can the arm, at rest at q0 at time t_s and moving each joint
independently at up to vmax (rad/s) within the joint limits, be at some
point of the ball's true path at the instant the ball is there? No
controller, estimate or catch-point rule enters: it is an upper bound on
what the catching methods of docs/model.md §9 can do with that start time
and vmax (up to the two small approximations named below).

**Definition** (every choice stated):

- *The arm* is the kinematic arm of docs/model.md §2/§8: no dynamics and no
  acceleration limit, the same limit vmax on every joint, the open
  joint-limit box ``lower < q < upper``. It is at rest at q0 (inside the
  box) at time ``t_s`` (s, relative to the release; negative means the arm
  starts before the release, as an anticipating arm does from the L-th
  throw sample, t = (L - T) dt = -0.16 s with the paper's defaults).
- *Time to a pose.* A pose q* is reachable by time t iff
  ``max_i |q*_i - q0_i| <= vmax (t - t_s)``. Necessary: each joint moves at
  most vmax (t - t_s) in that time. Sufficient: the straight segment from
  q0 to q* in joint space, run at ``q_dot = (q* - q0) / T``,
  ``T = max_i |q*_i - q0_i| / vmax``, keeps every joint at or below vmax,
  and it stays inside the joint limits because the limit box is convex and
  both ends lie in it; after arriving the arm holds still. Joint angles are
  positions on an interval of the real line (a joint cannot pass through a
  limit), so ``|q*_i - q0_i|`` is the plain difference, not an angle
  difference modulo 2 pi.
- *The poses of a point.* The inverse kinematics of docs/model.md §2 and
  docs/algorithm.md ("Kinematics"): the elbow branch q3 = arccos(c3) in
  [0, pi] (the limits put q3 in [0, 180 deg], so the other elbow never
  counts), and two solutions, facing the point (r = +rho,
  q1 = atan2(y, x)) or turned half a revolution and reaching backwards
  (r = -rho, q1 = atan2(y, x) + pi, q2 mirrored: ``q2 = atan2(-rho, d) -
  beta``). Each angle is taken as its representative in ``[lower,
  lower + 2 pi)`` (a limit interval spans at most 2 pi, so that is the only
  candidate), and a solution counts when all three lie strictly inside the
  limits: the same test as :func:`rals_jax.robot.kinematics.is_reachable`
  (which compares angles modulo 2 pi); for the paper's limits, all inside
  (-180, 180) deg, this is exactly :func:`inverse_kinematics`'s validity.
  ``D(t)`` is the smaller ``max_i |q*_i - q0_i|`` of the valid solutions of
  the ball position b(t) (rad); there is none when b(t) is not reachable.
- *Catchable* iff some instant t in ``[max(t_s, 0), t_end]`` has a valid
  pose with ``D(t) <= vmax (t - t_s)``, where b(t) is the true parabola
  (:mod:`rals_jax.ballistics`) and t_end is the earlier of the landing
  (t_ground) and the ball leaving the reachable workspace for good. The
  ball counts only after the release (before it, it is in the thrower's
  hand). Equivalently, with the **latest start time**
  ``t_late = max_t (t - D(t) / vmax)`` over the reachable instants
  t in [0, t_ground]: catchable iff ``t_s <= t_late`` (``D >= 0`` makes
  ``t >= t_s`` automatic). :func:`latest_start_time` returns t_late
  (-inf for a path that never enters the workspace), and
  :func:`any_policy_ceiling` compares it with the start times.
- *The time grid.* t runs over a fixed number of points (``grid``, static,
  default :data:`GRID` = 1024) spread evenly over the launch's reach window
  (:func:`rals_jax.robot.kinematics.reach_window`: the times the parabola
  is within l2 + l3 of the shoulder, outside which nothing is reachable),
  intersected with [0, t_ground]. The paper's launch box gives windows of
  at most about 0.52 s (docs/model.md §3), so the step is at most
  0.52 s / 1023 = 0.5 ms. The grid depends only on the launch, not on t_s
  or vmax, so the result is exactly monotone in both. A finite grid can
  only miss instants, so t_late is a lower bound of its continuous value
  that converges as the step shrinks: between two grid points
  ``t - D/vmax`` changes by at most ``step (1 + |dD/dt| / vmax)``, which is
  large only where q1 sweeps fast (the ball passing close to the robot's
  vertical axis), so a few launches' t_late come out tens of ms low there.
  Verdicts converge fast: halving the step (2047 points, a superset of the
  1024) changed at most 2 of the 2000 paper launches per cell at
  90/135/180 deg/s and starts 0.2, 0, -0.16 s (tests/robot/test_ceiling.py checks
  at most 3 of 1000).
- *The catch radius is ignored*: the reached point must lie exactly on the
  path. A real catch (docs/model.md §8) only needs the end effector within
  ``catch_radius`` (2 cm) of the ball, so a simulated method can, rarely,
  catch a launch this function calls uncatchable (the ball passing within
  2 cm of the workspace but never inside it, or 2 cm of slack saving the
  last few milliseconds). In that sense it is a slightly conservative
  ceiling: exact for point contact, a hair low for a 2 cm hand. Measured on
  the 2000 paper launches: nothing the oracle method catches (it starts at
  -0.16 s) is uncatchable from -0.16 s at 90, 135 or 180 deg/s; compared
  with each method's own first move instead, 1, 1 and 3 catches (classical
  and oracle starting at 0.2 s) lie up to 48 ms beyond t_late, and a 2 cm
  hand explains each (tests/robot/test_ceiling.py).

**Computation.** Everything runs in JAX's default float dtype (float32, or
float64 under ``jax.enable_x64``); launches are cast to it on the host. The
kernel is one jitted, vmapped function of a fixed-size chunk of
:data:`CHUNK` launches (the last chunk padded with copies of its last
launch), so one compiled program serves every number of launches (one per
dtype, ``grid``, ``chunk`` and number of vmax values); the chunks are a
plain host loop on the default device. ``D`` is computed once per launch
and grid point and reduced for every vmax at once; the comparison with the
start times is on the host.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from rals_jax.ballistics import position_xyz
from rals_jax.config import TRACED_RANGES, Config, Params, check_int, check_params
from rals_jax.robot.kinematics import reach_window_xyz

#: Time points per launch (static): spread over the reach window, at most
#: 0.5 ms apart for the paper's launch box.
GRID = 1024
#: Accepted range of ``grid``.
GRID_RANGE = (16, 65_536)
#: Launches per kernel call (static): one compiled program serves every n.
CHUNK = 1024
#: Accepted range of ``chunk``.
CHUNK_RANGE = (1, 2**20)
#: The most grid points one kernel call may hold (chunk x grid, 2**24: about
#: 64 MB per float32 array).
MAX_POINTS = 2**24
#: How often the kernel has been traced (a test counts compilations).
TRACES: dict = {"kernel": 0}


def _working_dtype() -> np.dtype:
    return np.dtype(jax.dtypes.canonicalize_dtype(jnp.float64))


def _representative(a, lo):
    """The angle a + 2 pi k in [lo, lo + 2 pi)."""
    return lo + jnp.mod(a - lo, 2 * jnp.pi)


def pose_distance_xyz(x, y, z, robot):
    """Joint-space distance from q0 to the nearest valid IK pose of points (components, any shape).

    ``D = min over valid solutions of max_i |q*_i - q0_i|`` (rad), +inf where
    no solution lies strictly inside the joint limits (the module docstring
    says which solutions count).
    """
    l2, l3 = robot.links[1], robot.links[2]
    sh, lo, hi, q0 = robot.shoulder, robot.lower, robot.upper, robot.q0
    rx, ry, d = x - sh[0], y - sh[1], sh[2] - z
    rho = jnp.sqrt(rx * rx + ry * ry)
    c3 = (rho * rho + d * d - l2 * l2 - l3 * l3) / (2 * l2 * l3)
    exists = jnp.abs(c3) <= 1.0
    q3 = jnp.arccos(jnp.clip(c3, -1.0, 1.0))
    beta = jnp.arctan2(l3 * jnp.sin(q3), l2 + l3 * jnp.cos(q3))
    phi = jnp.arctan2(ry, rx)
    q3r = _representative(q3, lo[2])
    ok3 = exists & (q3r > lo[2]) & (q3r < hi[2])
    e3 = jnp.abs(q3r - q0[2])
    best = jnp.full_like(x, jnp.inf)
    for q1, q2 in ((phi, jnp.arctan2(rho, d) - beta), (phi + jnp.pi, jnp.arctan2(-rho, d) - beta)):
        q1r, q2r = _representative(q1, lo[0]), _representative(q2, lo[1])
        ok = ok3 & (q1r > lo[0]) & (q1r < hi[0]) & (q2r > lo[1]) & (q2r < hi[1])
        dist = jnp.maximum(jnp.maximum(jnp.abs(q1r - q0[0]), jnp.abs(q2r - q0[1])), e3)
        best = jnp.where(ok, jnp.minimum(best, dist), best)
    return best


def _one_launch(p0, v0, t_ground, params: Params, vmax, grid: int):
    """Latest start time of one launch for each vmax: (m,) s, -inf if never reachable."""
    p = (p0[0], p0[1], p0[2])
    v = (v0[0], v0[1], v0[2])
    t_lo, t_hi = reach_window_xyz(p, v, params)
    t_lo = jnp.maximum(t_lo, 0.0)
    t_hi = jnp.minimum(t_hi, t_ground)
    has_window = t_hi >= t_lo
    t_lo = jnp.where(has_window, t_lo, 0.0)
    t_hi = jnp.where(has_window, t_hi, 0.0)
    ts = t_lo + (t_hi - t_lo) * jnp.linspace(0.0, 1.0, grid, dtype=p0.dtype)
    dist = pose_distance_xyz(*position_xyz(p, v, ts, params.g), params.robot)
    dist = jnp.where(has_window, dist, jnp.inf)
    # t - D/vmax for every vmax (m, grid); -inf where unreachable.
    late = ts[None, :] - dist[None, :] / vmax[:, None]
    return jnp.max(late, axis=1)


@functools.partial(jax.jit, static_argnames=("grid",))
def _kernel(p0, v0, t_ground, params: Params, vmax, grid: int):
    TRACES["kernel"] += 1
    fn = jax.vmap(_one_launch, in_axes=(0, 0, 0, None, None, None))
    return fn(p0, v0, t_ground, params, vmax, grid).T


def _cast_params(params: Params, dtype) -> Params:
    """Every floating leaf of ``params`` as a host array of ``dtype`` (integers kept)."""

    def cast(x):
        a = np.asarray(x)
        return a.astype(dtype) if a.dtype.kind == "f" else a

    return jax.tree_util.tree_map(cast, params)


def _check_launches(launches) -> int:
    for name in ("p0", "v0", "t_ground"):
        a = getattr(launches, name, None)
        if not (hasattr(a, "shape") and hasattr(a, "dtype")):
            raise TypeError(
                f"launches must be a rals_jax.Launches (from sample_launches) with array fields p0, v0, t_ground; "
                f"got {type(launches).__name__} whose {name} is {type(a).__name__}"
            )
    shape = tuple(launches.t_ground.shape)
    if len(shape) != 1 or shape[0] == 0:
        raise ValueError(f"launches.t_ground must have shape (n,) with n >= 1, got {shape}")
    n = shape[0]
    for name, want in (("p0", (n, 3)), ("v0", (n, 3)), ("t_ground", (n,))):
        a = getattr(launches, name)
        if tuple(a.shape) != want:
            raise ValueError(f"launches.{name} must have shape {want}, got {tuple(a.shape)}")
        if not jnp.issubdtype(a.dtype, jnp.floating):
            raise TypeError(f"launches.{name} must be a floating array (m, m/s, s), got {a.dtype}")
        finite = np.isfinite(np.asarray(a))
        if not finite.all():
            raise ValueError(f"launches.{name} must be finite: {int((~finite).sum())} NaN/inf value(s)")
    return n


def _real_array(name: str, v, unit: str) -> np.ndarray:
    """``v`` as a float64 array of real numbers (not bools, text or None), else TypeError."""
    if v is None or isinstance(v, (str, bytes)):
        raise TypeError(f"{name} must be a real number or an array of them ({unit}), got {type(v).__name__} {v!r}")
    try:
        a = np.asarray(v)
    except Exception:  # noqa: BLE001 (ragged lists and the like)
        raise TypeError(f"{name} must be a real number or an array of them ({unit}), got {v!r}") from None
    if a.dtype.kind not in "iuf" or a.dtype == np.bool_:
        raise TypeError(f"{name} must be a real number or an array of them ({unit}), got dtype {a.dtype}: {v!r}")
    if a.size == 0:
        raise ValueError(f"{name} must not be empty")
    return a.astype(np.float64)


def _vmax_rad_s(config: Config, vmax_deg_s) -> np.ndarray:
    if vmax_deg_s is None:
        return np.asarray(float(config.params.vmax))
    a = _real_array("vmax_deg_s", vmax_deg_s, "deg/s")
    _, lo, hi, _ = TRACED_RANGES["vmax_deg_s"]
    bad = ~(np.isfinite(a) & (a > lo) & (a <= hi))
    if bad.any():
        raise ValueError(f"vmax_deg_s must be finite numbers in ({lo:g}, {hi:g}] deg/s, got {a[bad].ravel()[0]!r}")
    return np.deg2rad(a)


def _check_common(launches, config: Config, grid, chunk) -> tuple[int, int, int]:
    n = _check_launches(launches)
    if not isinstance(config, Config):
        raise TypeError(f"config must be a rals_jax.Config (from rals_jax.paper), got {type(config).__name__}")
    check_params(config.params, config.static)
    grid = check_int("grid", grid, *GRID_RANGE)
    chunk = check_int("chunk", chunk, *CHUNK_RANGE)
    if grid * chunk > MAX_POINTS:
        raise ValueError(f"grid * chunk must be at most {MAX_POINTS} (points per kernel call), got {grid} * {chunk}")
    return n, grid, chunk


def _latest(launches, config: Config, vmax: np.ndarray, n: int, grid: int, chunk: int) -> np.ndarray:
    """Latest start times (vmax.size, n), s, in the working dtype."""
    dtype = _working_dtype()
    params = _cast_params(config.params, dtype)
    vm = np.asarray(vmax.reshape(-1), dtype)
    p0 = np.asarray(launches.p0).astype(dtype)
    v0 = np.asarray(launches.v0).astype(dtype)
    tg = np.asarray(launches.t_ground).astype(dtype)
    pending = []
    for start in range(0, n, chunk):
        m = min(chunk, n - start)
        rows = np.minimum(np.arange(start, start + chunk), n - 1)  # pad with the last launch
        pending.append((m, _kernel(p0[rows], v0[rows], tg[rows], params, vm, grid)))
    return np.concatenate([np.asarray(out)[:, :m] for m, out in pending], axis=1)


def latest_start_time(launches, config: Config, vmax_deg_s=None, *, grid: int = GRID, chunk: int = CHUNK):
    """The latest start time from which each launch is catchable by some vmax-bounded motion, s.

    ``t_late = max over reachable instants t in [0, t_ground] of t - D(t) / vmax``
    (module docstring): the arm at rest at q0 from time t_s can be on the
    true path in time iff ``t_s <= t_late``.

    Args:
      launches: a :class:`rals_jax.Launches` (any object with (n, 3) ``p0``,
        ``v0`` and (n,) ``t_ground`` finite floating arrays), n >= 1.
      config: the configuration (robot, g; ``config.params.vmax`` when
        ``vmax_deg_s`` is None).
      vmax_deg_s: joint-velocity limit(s), deg/s, each in (0, 36000]: a
        number or an array of any shape; default the configuration's.
      grid: time points per launch (static), in [16, 65536].
      chunk: launches per kernel call (static), in [1, 2**20]; the result
        does not depend on it.

    Returns:
      numpy array of shape ``np.shape(vmax_deg_s) + (n,)`` (``(n,)`` for
      the default), in JAX's default float dtype; -inf for a launch whose
      path never enters the reachable workspace.

    Raises:
      TypeError, ValueError: bad arguments, before anything compiles.
    """
    n, grid, chunk = _check_common(launches, config, grid, chunk)
    vmax = _vmax_rad_s(config, vmax_deg_s)
    return _latest(launches, config, vmax, n, grid, chunk).reshape(vmax.shape + (n,))


def any_policy_ceiling(
    launches, config: Config, start_time_s, vmax_deg_s=None, *, grid: int = GRID, chunk: int = CHUNK
) -> np.ndarray:
    """Whether any joint-velocity-bounded motion from q0, started at ``start_time_s``, can catch each launch.

    The definition, its argument and its approximations are in the module
    docstring: catchable iff some instant t >= max(t_s, 0) of the true path
    has a pose inside the joint limits with ``max_i |q*_i - q0_i| <=
    vmax (t - t_s)`` (point contact: the catch radius is ignored).

    Args:
      launches: a :class:`rals_jax.Launches` (any object with (n, 3) ``p0``,
        ``v0`` and (n,) ``t_ground`` finite floating arrays), n >= 1.
      config: the configuration (robot, g; ``config.params.vmax`` when
        ``vmax_deg_s`` is None).
      start_time_s: when the arm starts, s relative to the release (negative:
        before it): a finite number or an array of any shape. The paper's
        classical arm starts at S dt = 0.2 s, the anticipating one at
        (L - T) dt = -0.16 s.
      vmax_deg_s: joint-velocity limit(s), deg/s, each in (0, 36000]: a
        number or an array of any shape; default the configuration's.
      grid, chunk: as in :func:`latest_start_time`.

    Returns:
      bool numpy array of shape ``np.shape(start_time_s) + np.shape(vmax_deg_s) + (n,)``
      (``(n,)`` for scalars; e.g. ``(n_start, n_vmax, n)`` for two 1-D arrays).

    Raises:
      TypeError, ValueError: bad arguments (wrong launches or config type,
        a non-finite start time, a vmax outside (0, 36000] deg/s), before
        anything compiles.

    >>> import jax, rals_jax                                              # doctest: +SKIP
    >>> cfg = rals_jax.paper()                                            # doctest: +SKIP
    >>> launches = rals_jax.sample_launches(jax.random.key(0), 2000, cfg)  # doctest: +SKIP
    >>> any_policy_ceiling(launches, cfg, [0.2, -0.16], [90, 135, 180]).mean(-1)  # doctest: +SKIP
    """
    n, grid, chunk = _check_common(launches, config, grid, chunk)
    start = _real_array("start_time_s", start_time_s, "s")
    if not np.isfinite(start).all():
        raise ValueError(f"start_time_s must be finite, got {start[~np.isfinite(start)].ravel()[0]!r}")
    vmax = _vmax_rad_s(config, vmax_deg_s)
    late = _latest(launches, config, vmax, n, grid, chunk)  # (m, n)
    dtype = late.dtype
    start = start.astype(dtype)
    out = start.reshape(-1, 1, 1) <= late[None, :, :]
    return out.reshape(start.shape + vmax.shape + (n,))
