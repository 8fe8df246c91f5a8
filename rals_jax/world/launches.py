"""Launches: the ballistic release states and their validity (docs/model.md §3).

Sampling is rejection by launch index: launch i of a stream is the first
valid attempt a = 0, 1, 2, ... of the draws keyed
``fold_in(fold_in(fold_in(key, stream), i), a)``, whatever n, the batch or
the device count. The draws are float32 in every dtype mode, so a float64
run (``jax.enable_x64``) sees the same unit draws as a float32 one.
"""

from __future__ import annotations

import collections
import functools
import numbers

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from rals_jax.ballistics import ball_position, ground_time
from rals_jax.config import Config, LaunchBox, Params, StaticConfig, check_int
from rals_jax.keys import EVAL_STREAM
from rals_jax.prng import uniform
from rals_jax.robot.kinematics import is_reachable, reach_window

LAUNCH_CLASSES = ("valid", "too_high", "out_of_reach", "too_short", "too_long")
VALID, TOO_HIGH, OUT_OF_REACH, TOO_SHORT, TOO_LONG = range(5)


#: Attempts per launch before sampling gives up. A launch needs more with
#: probability (1 - p)^4096 at acceptance p: 1e-18 at p = 1 % (the paper's
#: box accepts about 1 draw in 3). Bounds the time a box without valid
#: launches takes to fail.
MAX_ATTEMPTS = 4096
#: Launches per :func:`sample_launches` call: the result takes 36 bytes a
#: launch in float32 (3.6 GB at the cap); draw more with ``start``.
MAX_LAUNCHES = 10**8
#: Launch indices are int32 (:attr:`Launches.index`).
MAX_INDEX = 2**31 - 1
#: Launch indices per device and kernel call. Fixed, so one compiled program
#: serves every n (idle slots pad the last call); results never depend on it.
CHUNK = 4096
#: Indices one iteration of the rejection loop works on, per device: the
#: first SLOTS unfinished ones of the chunk (fewer wastes less at the end of
#: a chunk, more spends less per-iteration overhead).
SLOTS = 256
#: Slack of the cheap pre-tests, m and s: they reject only attempts this far
#: past a bound, so rounding differences between them and the full check
#: (about 1e-6 m in float32) can never reject an attempt it would accept.
_PRETEST_SLACK = 1e-3
#: Pieces of the reach window in the sphere pre-test (its bound is loose by
#: at most g e^2 / 2, 5 mm for the paper box's longest window).
_SPHERE_SEGMENTS = 8
#: How often the sampling kernel has been traced (a test counts compilations).
TRACES: collections.Counter = collections.Counter()


def working_dtype() -> np.dtype:
    """JAX's default float dtype: float32, or float64 under ``jax.enable_x64``."""
    return np.dtype(jax.dtypes.canonicalize_dtype(jnp.float64))


@struct.dataclass
class Launches:
    """A batch of launches.

    Attributes:
      p0: (n, 3) release position, m.
      v0: (n, 3) release velocity, m/s.
      tof: (n,) time of flight to the catch point (docs/model.md §3), s.
      t_ground: (n,) time the ball reaches z = 0, s.
      index: (n,) int32 stable launch index; per-episode randomness is
        derived from it, never from the batch position.
    """

    p0: jnp.ndarray
    v0: jnp.ndarray
    tof: jnp.ndarray
    t_ground: jnp.ndarray
    index: jnp.ndarray

    def __len__(self) -> int:
        return int(self.index.shape[0])

    def take(self, idx: np.ndarray | slice) -> Launches:
        """A sub-batch (host-side indexing)."""
        return jax.tree_util.tree_map(lambda a: a[idx], self)

    def cast(self, dtype=None) -> Launches:
        """These launches with float fields in ``dtype`` (default :func:`working_dtype`), index int32.

        :func:`rals_jax.simulate` runs in the working dtype and casts its
        launches with this: float32 launches in x64 mode widen exactly,
        float64 ones in float32 mode round to nearest.
        """
        dtype = working_dtype() if dtype is None else np.dtype(dtype)
        if all(getattr(self, f).dtype == dtype for f in ("p0", "v0", "tof", "t_ground")) and (
            self.index.dtype == np.int32
        ):
            return self
        return Launches(
            p0=jnp.asarray(self.p0, dtype),
            v0=jnp.asarray(self.v0, dtype),
            tof=jnp.asarray(self.tof, dtype),
            t_ground=jnp.asarray(self.t_ground, dtype),
            index=jnp.asarray(self.index, jnp.int32),
        )

    def to_host(self, dtype=None) -> Launches:
        """Like :meth:`cast`, with numpy leaves cast on the host.

        No device operation runs, so no batch size compiles anything (an
        eager cast on the device compiles once per shape). numpy rounds
        float64 to float32 to nearest, as XLA does.
        """
        dtype = working_dtype() if dtype is None else np.dtype(dtype)
        floats = {f: np.asarray(getattr(self, f)).astype(dtype, copy=False) for f in ("p0", "v0", "tof", "t_ground")}
        return Launches(**floats, index=np.asarray(self.index).astype(np.int32, copy=False))


def _classify_one(p0, v0, params: Params, static: StaticConfig):
    g = params.g
    box = params.launch
    t_ground = ground_time(p0, v0, g)
    apex = p0[2] + jnp.maximum(v0[2], 0.0) ** 2 / (2 * g)
    t_lo, t_hi = reach_window(p0, v0, params)
    t_lo = jnp.maximum(t_lo, 0.0)
    t_hi = jnp.minimum(t_hi, t_ground)
    has_window = t_hi >= t_lo
    t_hi = jnp.where(has_window, t_hi, t_lo)
    t_lo = jnp.where(jnp.isfinite(t_lo), t_lo, 0.0)
    t_hi = jnp.where(jnp.isfinite(t_hi), t_hi, t_lo)
    frac = jnp.linspace(0.0, 1.0, static.reach_grid, dtype=p0.dtype)
    ts = t_lo + (t_hi - t_lo) * frac
    pts = ball_position(p0, v0, ts, g)
    ok = is_reachable(pts, params.robot) & has_window
    rho = jnp.where(ok, jnp.hypot(pts[:, 0], pts[:, 1]), jnp.inf)
    # argmin as two plain min-reductions (the smallest rho, then the first
    # index that has it): the same index as jnp.argmin, but faster on XLA
    # CPU, whose variadic (value, index) reduction does not vectorise.
    best = jnp.min(jnp.where(rho == jnp.min(rho), jnp.arange(static.reach_grid), static.reach_grid))
    any_ok = jnp.any(ok)
    tof = jnp.where(any_ok, ts[best], -1.0)
    code = jnp.where(
        apex > box.apex_max,
        TOO_HIGH,
        jnp.where(
            ~any_ok,
            OUT_OF_REACH,
            jnp.where(tof < box.tof_min, TOO_SHORT, jnp.where(tof > box.tof_max, TOO_LONG, VALID)),
        ),
    )
    return code.astype(jnp.int32), tof, t_ground


_classify_batch = jax.jit(jax.vmap(_classify_one, in_axes=(0, 0, None, None)), static_argnums=3)


def _check_launch_arrays(p0, v0):
    try:
        p0 = np.asarray(p0, dtype=np.float64)
        v0 = np.asarray(v0, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError("p0 and v0 must be numeric arrays of shape (n, 3)") from None
    if p0.ndim == 1:
        p0 = p0[None]
    if v0.ndim == 1:
        v0 = v0[None]
    if p0.ndim != 2 or p0.shape[-1] != 3 or v0.shape != p0.shape:
        raise ValueError(f"p0 and v0 must both have shape (n, 3); got {p0.shape} and {v0.shape}")
    if not (np.all(np.isfinite(p0)) and np.all(np.isfinite(v0))):
        raise ValueError("p0 and v0 must be finite")
    return p0, v0


def _check_config(config) -> None:
    if not isinstance(config, Config):
        raise TypeError(f"config must be a rals_jax.Config (from rals_jax.paper()), got {type(config).__name__}")


def classify_launches(p0, v0, config: Config, return_tof: bool = False):
    """Label arbitrary launches with the codes of :data:`LAUNCH_CLASSES`.

    Tests, in order: apex above ``apex_max`` (too_high); no reachable point
    in flight (out_of_reach); time of flight, the time of the reachable point
    closest to the robot's vertical axis, outside [tof_min, tof_max]
    (too_short / too_long). Checked on ``static.reach_grid`` time points
    spread over the window where the parabola can be reachable.

    Args:
      p0: (n, 3) release positions, m.
      v0: (n, 3) release velocities, m/s.
      config: the configuration.
      return_tof: also return the time of flight (n,), s (-1 when none).

    Returns:
      (n,) int32 codes, and the tof when asked; computed in
      :func:`working_dtype`.
    """
    _check_config(config)
    p0, v0 = _check_launch_arrays(p0, v0)
    dtype = working_dtype()
    code, tof, _ = _classify_batch(jnp.asarray(p0, dtype), jnp.asarray(v0, dtype), config.params, config.static)
    return (code, tof) if return_tof else code


def _draw_one(key, box: LaunchBox, g, dtype=None):
    """One attempt of the box sampler (docs/model.md §3): (p0 (3,) m, v0 (3,) m/s).

    The six unit draws are float32 in every dtype mode and then cast to
    ``dtype`` (default :func:`working_dtype`), so a float64 run pairs with a
    float32 one: the same unit draws, float64 arithmetic from there on.
    """
    dtype = working_dtype() if dtype is None else dtype
    u = uniform(key, (6,)).astype(dtype)
    rl, rh = jnp.asarray(box.release_lo, dtype), jnp.asarray(box.release_hi, dtype)
    ll, lh = jnp.asarray(box.landing_lo, dtype), jnp.asarray(box.landing_hi, dtype)
    p_i = rl + u[:3] * (rh - rl)
    p_f = ll + u[3:5] * (lh - ll)
    t_f = box.tf_lo + u[5] * (box.tf_hi - box.tf_lo)
    v_xy = (p_f - p_i[:2]) / t_f
    v_z = (0.0 - p_i[2]) / t_f + 0.5 * g * t_f
    return p_i, jnp.concatenate([v_xy, v_z[None]])


def _may_enter_reach(p0, v0, t_lo, t_hi, params: Params):
    """False only if the ball stays out of reach over [t_lo, t_hi]; p0, v0 (3,), times () s.

    Every reachable point lies strictly inside the sphere of radius l2 + l3
    about the shoulder (q3 > 0). The window is cut into
    :data:`_SPHERE_SEGMENTS` pieces of half-length e; on each piece the
    parabola is its centre's tangent line minus at most g e^2 / 2 in z, so
    the line segment's distance to the shoulder minus g e^2 / 2 bounds the
    ball's distance from below. About 19 in 20 of the paper box's
    out-of-reach draws that get past the reach window fail this test.
    """
    robot = params.robot
    sh = robot.shoulder
    radius = robot.links[1] + robot.links[2]
    g = params.g
    m = _SPHERE_SEGMENTS
    e = 0.5 * (t_hi - t_lo) / m
    tc = t_lo + (2 * jnp.arange(m, dtype=p0.dtype) + 1) * e
    dx = p0[0] + v0[0] * tc - sh[0]
    dy = p0[1] + v0[1] * tc - sh[1]
    dz = p0[2] + (v0[2] - 0.5 * g * tc) * tc - sh[2]
    vz = v0[2] - g * tc
    vv = v0[0] ** 2 + v0[1] ** 2 + vz**2
    u = jnp.clip(-(dx * v0[0] + dy * v0[1] + dz * vz) / jnp.maximum(vv, 1e-12), -e, e)
    dist = jnp.sqrt((dx + v0[0] * u) ** 2 + (dy + v0[1] * u) ** 2 + (dz + vz * u) ** 2) - 0.5 * g * e**2
    return jnp.any(dist < radius + _PRETEST_SLACK)


def _may_be_valid(p0, v0, params: Params):
    """Cheap necessary condition for :func:`_classify_one` to say VALID; p0, v0 (3,).

    The apex, the reach window, its overlap with [tof_min, tof_max] (the
    time of flight lies in the window) and :func:`_may_enter_reach` cost a
    few hundred flops, against the full check's ``reach_grid``
    reachability tests; they reject 4 in 5 of the paper box's invalid
    draws. Each test carries :data:`_PRETEST_SLACK`, so it only rejects what
    the full check rejects too.
    """
    g = params.g
    box = params.launch
    eps = _PRETEST_SLACK
    t_ground = ground_time(p0, v0, g)
    apex = p0[2] + jnp.maximum(v0[2], 0.0) ** 2 / (2 * g)
    t_lo, t_hi = reach_window(p0, v0, params)
    t_lo = jnp.maximum(t_lo, 0.0)
    t_hi = jnp.minimum(t_hi, t_ground)
    return (
        (apex <= box.apex_max + eps)
        & (t_hi >= t_lo - eps)
        & (t_lo <= box.tof_max + eps)
        & (t_hi >= box.tof_min - eps)
        & _may_enter_reach(p0, v0, t_lo, t_hi, params)
    )


def _sample_chunk(key, index, live, params: Params, static: StaticConfig, slots: int = SLOTS):
    """First valid attempt of each live index, by rejection inside one ``while_loop``.

    Each iteration takes the first :data:`SLOTS` unfinished indices, draws
    their next ``static.attempts`` attempts, and runs the full check
    (:func:`_classify_one`) on the first one that passes the pre-tests
    (:func:`_may_be_valid`). Valid: the index is done with that attempt.
    Invalid: it goes on from the attempt after. Attempts are therefore
    visited in order a = 0, 1, ... and the first valid one wins, exactly as
    a one-by-one sampler would find it.

    Args:
      key: the stream's key, ``fold_in(key, stream)``.
      index: (C,) int32 launch indices.
      live: (C,) bool; idle (padding) slots cost nothing but their share of
        the loop's fixed-size work.

    Returns:
      (p0 (C, 3) m, v0 (C, 3) m/s, tof (C,) s, t_ground (C,) s, status
      (C,) int32: -1 done (or idle), >= :data:`MAX_ATTEMPTS` for an index
      that found no valid attempt (the loop stops at the first), iterations
      (1,) int32 of the loop).
    """
    TRACES["sampler"] += 1
    dtype = working_dtype()
    c = index.shape[0]

    def cond(state):
        status, _, failed, _ = state
        return ~failed & jnp.any(status >= 0)

    body = _rejection_round(key, index, params, static, min(slots, c), dtype)
    # status: the next attempt of an unfinished index, -1 once done (or idle).
    init = (
        jnp.where(live, 0, -1).astype(jnp.int32),
        jnp.zeros((c, 8), dtype),
        jnp.array(False),
        jnp.array(0, jnp.int32),
    )
    status, out, _, it = jax.lax.while_loop(cond, body, init)
    return out[:, :3], out[:, 3:6], out[:, 6], out[:, 7], status, it[None]


def _rejection_round(key, index, params: Params, static: StaticConfig, w: int, dtype):
    """One round of :func:`_sample_chunk`'s rejection loop, as the ``while_loop`` body.

    Args:
      key: the stream's key. index: (C,) int32 launch indices.
      w: slots a round, <= C. dtype: the working float dtype.

    Returns:
      ``body(state) -> state`` on ``(status (C,) int32, out (C, 8) [p0 m, v0 m/s, tof s, t_ground s],
      failed () bool, iterations () int32)``: the first ``w`` unfinished indices draw their next
      ``static.attempts`` attempts; the first that passes the pre-tests gets the full check; a valid
      one is stored and its index done (status -1), else the index resumes after it. ``failed``
      turns on once an unfinished index reaches :data:`MAX_ATTEMPTS` (the loop then stops).
    """
    c = index.shape[0]
    k = static.attempts
    rows = jnp.arange(w)
    steps = jnp.arange(k, dtype=jnp.int32)

    def draw(i, a):
        return _draw_one(jax.random.fold_in(jax.random.fold_in(key, i), a), params.launch, params.g, dtype)

    draws = jax.vmap(jax.vmap(draw, in_axes=(None, 0)))
    pretest = jax.vmap(jax.vmap(_may_be_valid, in_axes=(0, 0, None)), in_axes=(0, 0, None))
    classify = jax.vmap(_classify_one, in_axes=(0, 0, None, None))

    def body(state):
        status, out, failed, it = state
        # The first w unfinished indices; the sentinel c marks empty slots
        # (clamped in gathers, dropped by scatters).
        sel = jnp.nonzero(status >= 0, size=w, fill_value=c)[0]
        use = sel < c
        at = jnp.minimum(sel, c - 1)
        a0 = status[at]
        tries = a0[:, None] + steps[None, :]
        p, v = draws(index[at], tries)
        passes = pretest(p, v, params) & (tries < MAX_ATTEMPTS)
        j = jnp.argmax(passes, axis=1).astype(jnp.int32)
        any_pass = jnp.any(passes, axis=1)
        pc, vc = p[rows, j], v[rows, j]
        code, tof, t_ground = classify(pc, vc, params, static)
        ok = use & any_pass & (code == VALID)
        nxt = jnp.where(any_pass, a0 + j + 1, a0 + k)
        failed = failed | jnp.any(use & ~ok & (nxt >= MAX_ATTEMPTS))
        row = jnp.concatenate([pc, vc, tof[:, None], t_ground[:, None]], axis=1)
        return (
            status.at[sel].set(jnp.where(ok, -1, nxt), mode="drop"),
            out.at[jnp.where(ok, sel, c)].set(row, mode="drop"),
            failed,
            it + 1,
        )

    return body


@functools.cache
def _sampler(devices: tuple, static: StaticConfig):
    """:func:`_sample_chunk` jitted with its index axis sharded over ``devices``.

    Every device runs its own rejection loop on its shard (no communication),
    as :func:`rals_jax.engine.runner.sharded_core` does for episodes. Returns
    ``(fn(key, index, live, params), NamedSharding of the per-index inputs)``.
    """
    mesh = Mesh(np.asarray(devices), ("i",))

    def run(key, index, live, params):
        return _sample_chunk(key, index, live, params, static)

    shard, rep = P("i"), P()
    sharded = jax.shard_map(run, mesh=mesh, in_specs=(rep, shard, shard, rep), out_specs=shard, check_vma=False)
    return jax.jit(sharded), NamedSharding(mesh, shard)


def check_key(key) -> jax.Array:
    """One PRNG key as a typed key: ``jax.random.key(seed)``, or a raw uint32 (2,) ``PRNGKey(seed)``; else TypeError."""
    if isinstance(key, (jax.Array, np.ndarray)):
        typed = jnp.issubdtype(key.dtype, jax.dtypes.prng_key)
        if typed and key.shape == ():
            return key
        if not typed and key.dtype == np.uint32 and key.shape == (2,):
            return jax.random.wrap_key_data(jnp.asarray(key))
        got = f"{key.dtype} array of shape {key.shape}"
    else:
        got = f"{type(key).__name__} {key!r}"
    raise TypeError(
        f"key must be one PRNG key: jax.random.key(seed) (shape ()) or a legacy uint32 (2,) "
        f"jax.random.PRNGKey(seed), got {got}"
    )


#: How far (s) a launch's t_ground may be from the ground time of its p0, v0 under the configuration's g:
#: float32 rounding of a sampled launch is about 1e-6 s; a tenth of the paper's control period is far above it.
T_GROUND_TOL_S = 1e-3


def check_launch_consistency(launches: Launches, config: Config) -> None:
    """Refuse launches whose index or landing time the rollout would silently misread.

    - ``index`` must lie in [0, 2**31 - 1], the range
      :func:`rals_jax.sample_launches` draws (the rollout's indices are int32:
      a larger int64 index would wrap onto another launch's noise);
    - ``t_ground`` must be the time z(t) = z0 + v0z t - g t^2/2 reaches 0 for
      the launch's p0, v0 and ``config.params.g``, within :data:`T_GROUND_TOL_S`
      (the scoring and the camera's noise level read it: a wrong one scores
      every episode a bad prediction). Launches drawn under another g are refused.

    :func:`rals_jax.simulate` and :func:`rals_jax.trace_episodes` call it before anything compiles.

    Raises:
      ValueError: naming the first bad launch.
    """
    index = np.asarray(launches.index)
    bad = (index < 0) | (index > MAX_INDEX)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"launches.index must lie in [0, 2**31 - 1] (launch indices are int32, as sample_launches draws them); "
            f"{int(bad.sum())} outside, first at position {i}: {int(index[i])}"
        )
    p0, v0 = np.asarray(launches.p0, np.float64), np.asarray(launches.v0, np.float64)
    g = float(config.params.g)
    # rals_jax.ballistics.ground_time in float64 numpy (eager jnp would compile a program per shape).
    want = np.maximum((v0[:, 2] + np.sqrt(np.maximum(v0[:, 2] ** 2 + 2 * g * p0[:, 2], 0.0))) / g, 0.0)
    got = np.asarray(launches.t_ground, np.float64)
    off = np.abs(got - want) > T_GROUND_TOL_S
    if off.any():
        i = int(np.flatnonzero(off)[0])
        raise ValueError(
            f"launches.t_ground must be the ground time of p0, v0 under config's g = {g:g} m/s^2 "
            f"(within {T_GROUND_TOL_S:g} s): {int(off.sum())} of {off.size} launches differ, first launch "
            f"{int(index[i])}: t_ground {got[i]:.6g} s, ground time {want[i]:.6g} s (drawn under another g?)"
        )


def _check_sample_args(key, n, config: Config, stream, start) -> tuple[jax.Array, int, int, int]:
    """:func:`sample_launches`'s argument checks, in its documented order: (typed key, n, start, stream)."""
    key = check_key(key)
    _check_config(config)
    if not isinstance(n, (bool, np.bool_)) and isinstance(n, numbers.Integral | np.ndarray | jax.Array):
        if np.ndim(n) == 0 and np.issubdtype(np.asarray(n).dtype, np.integer) and int(n) < 1:
            raise ValueError(f"n must be a positive integer, got {n}")
    n = check_int("n", n, 1, MAX_LAUNCHES, why=" (launches a call, 36 bytes each; draw more with start=)")
    start = check_int(
        "start", start, 0, MAX_INDEX - n, why=f" (launch indices are int32: start + n <= 2**31 - 1, n = {n})"
    )
    stream = check_int("stream", stream, 0, 2**31 - 1)
    return key, n, start, stream


def _chunk_slots(first: int, m: int, n_dev: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The kernel's inputs for launches ``first .. first + m - 1``: (index, live, pos).

    The ``m`` indices are spread evenly over the devices (each one's loop then has the same
    work); idle slots fill the rest. ``index`` (CHUNK * n_dev,) int32, ``live`` bool, and
    ``pos`` (m,): the slot of each launch, in launch order.
    """
    per_call = CHUNK * n_dev
    counts = m // n_dev + (np.arange(n_dev) < m % n_dev)
    pos = np.concatenate([d * CHUNK + np.arange(cnt) for d, cnt in enumerate(counts)])
    index = np.full(per_call, first, np.int32)
    index[pos] = first + np.arange(m, dtype=np.int32)
    live = np.zeros(per_call, bool)
    live[pos] = True
    return index, live, pos


def _store_chunk(out: dict, lo: int, pos: np.ndarray, res, start: int, stream: int) -> None:
    """Copy one chunk's results (``res`` of the kernel) into ``out`` rows ``lo .. lo + len(pos) - 1``.

    Raises:
      RuntimeError: some launch of the chunk found no valid attempt in :data:`MAX_ATTEMPTS`.
    """
    p0, v0, tof, tg, status, _ = jax.device_get(res)
    status = status[pos]
    if np.any(status != -1):
        first = start + lo + int(np.flatnonzero(status >= MAX_ATTEMPTS)[0])
        raise RuntimeError(
            f"launch box yields (almost) no valid launches: launch {first} (stream {stream}) has none "
            f"in its first {MAX_ATTEMPTS} attempts (acceptance below about 1 %?). A launch is valid when its "
            "apex is below launch.apex_max, its flight passes within the robot's reach and its time to that "
            "point is within [launch.tof_min, launch.tof_max]: check config.params.launch, the robot's reach "
            "(config.params.robot: base, links, joint limits) and gravity config.params.g; "
            "rals_jax.classify_launches counts which test refuses them"
        )
    hi = lo + pos.size
    out["p0"][lo:hi], out["v0"][lo:hi] = p0[pos], v0[pos]
    out["tof"][lo:hi], out["t_ground"][lo:hi] = tof[pos], tg[pos]


def sample_launches(key: jax.Array, n: int, config: Config, stream: int = EVAL_STREAM, start: int = 0) -> Launches:
    """Draw ``n`` valid launches by rejection, deterministic per (key, stream, index).

    Launch i (i = start .. start + n - 1) is the first valid attempt of the
    draws keyed ``fold_in(fold_in(fold_in(key, stream), i), attempt)``, so
    it does not depend on n, on the batch, on the device count or on the
    other launches. Sampling runs in fixed-size chunks of :data:`CHUNK`
    indices per local device, the rejection rounds inside one jitted loop
    per chunk (one compiled program for every n).

    Args:
      key: PRNG key.
      n: number of launches, 1 <= n <= :data:`MAX_LAUNCHES` (10**8 a call,
        3.6 GB of float32 results; draw more with ``start``).
      config: the configuration (launch box, robot, g).
      stream: 0 for evaluation, 1 for training (disjoint launches); any integer in [0, 2**31).
      start: index of the first launch, >= 0 with start + n <= 2**31 - 1 (launch indices are int32).

    Returns:
      :class:`Launches` with arrays of leading size n, floats in :func:`working_dtype`.

    Raises:
      TypeError: key is not one PRNG key, config not a Config, or n,
        start, stream not integer scalars (Python, numpy or 0-d JAX
        integers of any width are accepted; bools and floats are not).
      ValueError: n, start or stream out of range.
      RuntimeError: some launch has no valid attempt in :data:`MAX_ATTEMPTS`
        (the launch box yields almost no valid launches).
    """
    key, n, start, stream = _check_sample_args(key, n, config, stream, start)
    k_s = jax.random.fold_in(key, stream)
    devices = tuple(jax.local_devices())
    kernel, sharding = _sampler(devices, config.static)
    per_call = CHUNK * len(devices)
    dtype = working_dtype()
    out = {
        "p0": np.empty((n, 3), dtype),
        "v0": np.empty((n, 3), dtype),
        "tof": np.empty(n, dtype),
        "t_ground": np.empty(n, dtype),
    }
    inflight: collections.deque = collections.deque()
    for lo in range(0, n, per_call):
        index, live, pos = _chunk_slots(start + lo, min(per_call, n - lo), len(devices))
        index, live = jax.device_put((index, live), sharding)
        inflight.append((lo, pos, kernel(k_s, index, live, config.params)))
        # One chunk in flight behind the one being fetched: the host's copy
        # overlaps the device's work, and a failing box stops after a chunk.
        if len(inflight) > 1:
            _store_chunk(out, *inflight.popleft(), start, stream)
    while inflight:
        _store_chunk(out, *inflight.popleft(), start, stream)
    return Launches(
        p0=jnp.asarray(out["p0"]),
        v0=jnp.asarray(out["v0"]),
        tof=jnp.asarray(out["tof"]),
        t_ground=jnp.asarray(out["t_ground"]),
        index=jnp.arange(start, start + n, dtype=jnp.int32),
    )
