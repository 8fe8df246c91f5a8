"""The closed-loop catching episode, written once and vmapped (docs/model.md §8-§9).

One episode is a fixed-length ``lax.scan`` over control instants
``k = L - T, ..., H - 1`` (t = k dt) with a done-mask after the catch; see
docs/algorithm.md for the order of the five operations at each instant.
Every method runs the same program: ``anticipate`` (rals, oracle) says
whether a release estimate drives the arm before the switch, and where that
estimate comes from (net or truth) is decided outside. So one compiled
function serves all methods, SNRs, vmax and S of a grid.
"""

from __future__ import annotations

import collections
import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from rals_jax.ballistics import distance_to_path, interval_min_distance_c
from rals_jax.config import Config, Params, StaticConfig, check_params
from rals_jax.estimate.anticipation import Predictor, as_predictor
from rals_jax.estimate.least_squares import LSSums, ls_estimate, ls_init, ls_update
from rals_jax.robot.catching import select_catch_point_c
from rals_jax.robot.control import integrate, joint_velocity_c
from rals_jax.robot.kinematics import ArmKin, arm_kin, reach_window
from rals_jax.world.launches import Launches, check_key, working_dtype
from rals_jax.world.sensing import flight_sigma, noisy_throw, unit_noise

METHODS = ("classical", "rals", "oracle")
#: Per-episode fields of :class:`Outcome`, as the grid engine stores them.
OUTCOME_VARS = (
    "caught",
    "cause",
    "catch_step",
    "catch_time_s",
    "min_distance_m",
    "start_time_s",
    "target_error_m",
    "has_target",
)
#: How often the sharded chunk kernel has been traced (a test counts compilations).
TRACES: collections.Counter = collections.Counter()
CAUSES = ("none", "bad_prediction", "no_time")
NONE, BAD_PREDICTION, NO_TIME = range(3)


@struct.dataclass
class Outcome:
    """Per-episode outcome (leading axis: episodes).

    Attributes:
      caught: bool.
      cause: int32 index into :data:`CAUSES` (0 when caught).
      catch_step: int32 k of the catching interval [k dt, (k+1) dt], -1 if not caught.
      catch_time_s: time of closest approach in that interval, s (-1 if not caught).
      min_distance_m: smallest ball-to-end-effector distance in flight, m.
      start_time_s: first instant the arm moved, s (-1 if it never moved).
      target_error_m: distance from the last target to the true ball path,
        m (-1 if there never was a target).
      has_target: bool, a catch point was ever selected.
    """

    caught: jnp.ndarray
    cause: jnp.ndarray
    catch_step: jnp.ndarray
    catch_time_s: jnp.ndarray
    min_distance_m: jnp.ndarray
    start_time_s: jnp.ndarray
    target_error_m: jnp.ndarray
    has_target: jnp.ndarray


@struct.dataclass
class Trace:
    """Per-instant record of one episode (leading axis: control instants).

    Attributes:
      t: (K,) instant, s. q: (K, 3) joints after the step, rad.
      target: (K, 3) target, m. has_target: (K,) bool.
      p_hat, v_hat: (K, 3) estimate in use (release state of the predicted
        parabola), m, m/s. has_estimate: (K,) bool.
    """

    t: jnp.ndarray
    q: jnp.ndarray
    target: jnp.ndarray
    has_target: jnp.ndarray
    p_hat: jnp.ndarray
    v_hat: jnp.ndarray
    has_estimate: jnp.ndarray


@struct.dataclass
class _Carry:
    # Everything a component tuple or scalar: under vmap each leaf is (episodes,).
    q: tuple
    kin: ArmKin
    target: tuple
    has_target: jnp.ndarray
    ls: LSSums
    done: jnp.ndarray
    catch_step: jnp.ndarray
    catch_time: jnp.ndarray
    min_dist: jnp.ndarray
    start_step: jnp.ndarray
    ee_prev: tuple
    pending: jnp.ndarray


def _ball(p0, v0, t, g):
    return (p0[0] + v0[0] * t, p0[1] + v0[1] * t, p0[2] + (v0[2] - 0.5 * g * t) * t)


_NEVER = -(10**6)


@struct.dataclass
class _Episode:
    """Per-episode constants of the control loop (components, scalars)."""

    p0: tuple
    v0: tuple
    rel_p: tuple
    rel_v: tuple
    sigma_b: tuple
    t_ground: jnp.ndarray
    t_exit: jnp.ndarray
    anticipate: jnp.ndarray
    s_eff: jnp.ndarray


def exit_time(p0, v0, t_ground, params: Params):
    """Time after which the true ball can no longer be caught, s.

    The end effector never leaves the ball of radius l2 + l3 about the
    shoulder, so a ball outside that ball grown by the catch radius (tested
    on its bounding box: x, y slabs and a floor in z, see
    :func:`rals_jax.robot.kinematics.reach_window_c`) is out of reach for good: x and
    y move linearly and z only falls once below the floor. Capped at
    t_ground. Arrays (..., 3) -> (...).
    """
    grown = params.replace(
        robot=params.robot.replace(links=params.robot.links + jnp.array([0.0, 0.0, 1.0]) * params.catch_radius)
    )
    _, t_hi = reach_window(p0, v0, grown)
    return jnp.minimum(t_hi, t_ground)


def _may_search(ep: _Episode, k):
    """Episode(s) that may have a release estimate at instant k: anticipating, or past the switch."""
    return ep.anticipate | (k >= ep.s_eff)


def _active(ep: _Episode, k, dt: float):
    """The episode runs at instant k: before release always, after it until the ball is out of reach."""
    return (k < 0) | (k.astype(ep.t_exit.dtype) * dt < ep.t_exit)


def _check_pending(ep: _Episode, c: _Carry, k, params: Params, static: StaticConfig) -> _Carry:
    """Step 5 of instant k - 1: the catch check over [(k-1) dt, k dt].

    It runs at the start of instant k (and once after the loop) rather than
    at the end of k - 1: the end pose then comes out of the loop carry, a
    materialised buffer, where XLA CPU would otherwise recompute its sines in
    every fusion that reads it. The outcome is the same.
    """
    dt, g = static.dt, params.g
    kp = k - 1
    tp = kp.astype(ep.t_ground.dtype) * dt
    ball = _ball(ep.p0, ep.v0, tp, g)
    ball_v = (ep.v0[0], ep.v0[1], ep.v0[2] - g * tp)
    dist, s = interval_min_distance_c(ball, ball_v, c.ee_prev, c.kin.ee, g, dt)
    caught = c.pending & (dist < params.catch_radius)
    return c.replace(
        done=c.done | caught,
        catch_step=jnp.where(caught, kp, c.catch_step),
        catch_time=jnp.where(caught, tp + s, c.catch_time),
        min_dist=jnp.where(c.pending, jnp.minimum(c.min_dist, dist), c.min_dist),
        pending=jnp.zeros_like(c.pending),
    )


def _step(ep: _Episode, c: _Carry, k, z, params: Params, static: StaticConfig, need_search=None):
    """One control instant k of one episode: steps 1-5 of docs/algorithm.md.

    Step 5 (the catch check of this instant's interval) is left pending and
    done by :func:`_check_pending` at the next instant. ``need_search``: ()
    bool, whether any episode of the batch may select a catch point at k
    (default: this one may); computed outside the vmap it keeps the search
    skip a real branch.

    Returns:
      (new carry, (p_hat, v_hat, has_est) the estimate in use).
    """
    dt, g = static.dt, params.g
    c = _check_pending(ep, c, k, params, static)
    t = k.astype(ep.t_ground.dtype) * dt
    ball = _ball(ep.p0, ep.v0, t, g)
    y = tuple(ball[i] + ep.sigma_b[i] * z[i] for i in range(3))
    ls = jax.tree_util.tree_map(lambda a, b: jnp.where(k >= 1, a, b), ls_update(c.ls, k, y, dt, g), c.ls)
    p_ls, v_ls, ls_ok = ls_estimate(ls, k, dt)
    use_ls = ls_ok & (k >= ep.s_eff)
    has_est = use_ls | ep.anticipate
    p_hat = tuple(jnp.where(use_ls, p_ls[i], ep.rel_p[i]) for i in range(3))
    v_hat = tuple(jnp.where(use_ls, v_ls[i], ep.rel_v[i]) for i in range(3))

    def search(args):
        cand, found, _ = select_catch_point_c(*args, params, static)
        return cand, found

    def skip(args):
        return args[3], jnp.zeros_like(has_est)

    # Classical before S has no estimate: skip the search. An episode that
    # searches without an estimate drops the result (found & has_est below),
    # so searching for the whole batch when any member needs it changes nothing.
    if need_search is None:
        need_search = _may_search(ep, k)
    cand, found = jax.lax.cond(need_search, search, skip, (p_hat, v_hat, k, c.kin.ee))
    found = found & has_est
    target = tuple(jnp.where(found, cand[i], c.target[i]) for i in range(3))
    has_target = c.has_target | found
    qd = joint_velocity_c(c.kin, target, has_target, params, dt)
    q_next = integrate(c.q, qd, params, dt)
    kin_next = arm_kin(q_next, params.robot)
    # The ball is in the hand before release and gone after landing.
    check = (k >= 0) & (t < ep.t_ground) & ~c.done & _active(ep, k, dt)
    moving = (qd[0] != 0) | (qd[1] != 0) | (qd[2] != 0)
    new = _Carry(
        q=q_next,
        kin=kin_next,
        target=target,
        has_target=has_target,
        ls=ls,
        done=c.done,
        catch_step=c.catch_step,
        catch_time=c.catch_time,
        min_dist=c.min_dist,
        start_step=jnp.where(moving & (c.start_step == _NEVER), k, c.start_step),
        ee_prev=c.kin.ee,
        pending=check,
    )
    # After the catch, and once the ball is out of reach, nothing changes.
    frozen = c.done | ~_active(ep, k, dt)
    out = jax.tree_util.tree_map(lambda a, b: jnp.where(frozen, a, b), c, new)
    return out, (p_hat, v_hat, has_est)


def _init_carry(robot, dtype) -> _Carry:
    q0 = tuple(jnp.asarray(robot.q0[i], dtype) for i in range(3))
    kin0 = arm_kin(q0, robot)
    return _Carry(
        q=q0,
        kin=kin0,
        target=kin0.ee,
        has_target=jnp.array(False),
        ls=ls_init(dtype),
        done=jnp.array(False),
        catch_step=jnp.array(-1, jnp.int32),
        catch_time=jnp.array(-1.0, dtype),
        min_dist=jnp.array(jnp.inf, dtype),
        start_step=jnp.array(_NEVER, jnp.int32),
        ee_prev=kin0.ee,
        pending=jnp.array(False),
    )


def _make_episode(p0, v0, t_ground, release_est, anticipate, params: Params, static: StaticConfig) -> _Episode:
    sigma_b = flight_sigma(p0, v0, t_ground, params, static)
    return _Episode(
        p0=(p0[0], p0[1], p0[2]),
        v0=(v0[0], v0[1], v0[2]),
        rel_p=(release_est[0], release_est[1], release_est[2]),
        rel_v=(release_est[3], release_est[4], release_est[5]),
        sigma_b=(sigma_b[0], sigma_b[1], sigma_b[2]),
        t_ground=t_ground,
        t_exit=exit_time(p0, v0, t_ground, params),
        anticipate=jnp.asarray(anticipate),
        s_eff=jnp.maximum(params.switch_samples, 2),
    )


def _noise_at(z_b, k):
    """Unit noise of flight sample k (z_b[k - 1]); zeros before the flight."""
    row = jax.lax.dynamic_index_in_dim(z_b, jnp.clip(k - 1, 0, z_b.shape[-2] - 1), axis=-2, keepdims=False)
    row = jnp.where(k >= 1, row, 0.0)
    return (row[..., 0], row[..., 1], row[..., 2])


def _finish(ep: _Episode, c: _Carry, p0, v0, params: Params, static: StaticConfig) -> Outcome:
    dt = static.dt
    target = jnp.stack(c.target)
    err = distance_to_path(target, p0, v0, ep.t_ground, params.g)
    bad = ~c.has_target | (err > params.catch_radius)
    cause = jnp.where(c.done, NONE, jnp.where(bad, BAD_PREDICTION, NO_TIME)).astype(jnp.int32)
    moved = c.start_step != _NEVER
    return Outcome(
        caught=c.done,
        cause=cause,
        catch_step=c.catch_step,
        catch_time_s=c.catch_time,
        min_distance_m=jnp.where(jnp.isfinite(c.min_dist), c.min_dist, -1.0),
        start_time_s=jnp.where(moved, c.start_step.astype(p0.dtype) * dt, -1.0),
        target_error_m=jnp.where(c.has_target, err, -1.0),
        has_target=c.has_target,
    )


def simulate_episode(
    p0, v0, t_ground, z_b, release_est, anticipate, params: Params, static: StaticConfig, record: bool = False
):
    """One catching episode (docs/algorithm.md, "The control loop").

    A fixed-length scan over every control instant; the state is frozen
    after the catch and once the ball is out of reach. (The batched path of
    :func:`simulate` runs the same step with an early stop.)

    Args:
      p0, v0: (3,) true release state, m, m/s.
      t_ground: () landing time, s.
      z_b: (H, 3) unit noise of the flight samples.
      release_est: (6,) release state used before the switch (rals/oracle), m, m/s.
      anticipate: () bool, move from the L-th throw sample on release_est.
      params, static: the configuration.
      record: also return the per-instant :class:`Trace` (static).

    Returns:
      :class:`Outcome` of this episode (scalars), and the trace if recorded.
    """
    dt = static.dt
    ep = _make_episode(p0, v0, t_ground, release_est, anticipate, params, static)
    ks = jnp.arange(static.first_step, static.horizon_steps, dtype=jnp.int32)

    def step(c: _Carry, k):
        out, (p_hat, v_hat, has_est) = _step(ep, c, k, _noise_at(z_b, k), params, static)
        if not record:
            return out, None
        return out, Trace(
            t=k.astype(p0.dtype) * dt,
            q=jnp.stack(out.q),
            target=jnp.stack(out.target),
            has_target=out.has_target,
            p_hat=jnp.stack(p_hat),
            v_hat=jnp.stack(v_hat),
            has_estimate=has_est,
        )

    c, trace = jax.lax.scan(step, _init_carry(params.robot, p0.dtype), ks)
    c = _check_pending(ep, c, jnp.array(static.horizon_steps, jnp.int32), params, static)
    outcome = _finish(ep, c, p0, v0, params, static)
    return (outcome, trace) if record else outcome


@struct.dataclass
class CellParams:
    """The traced parameters a grid varies, one value per episode (leading axis: episodes).

    Attributes:
      snr_db: (n,) dB. vmax: (n,) rad/s. switch_samples: (n,) int32 S.
      anticipate: (n,) bool, the method moves on a release estimate before
        the switch (rals, oracle).
    """

    snr_db: jnp.ndarray
    vmax: jnp.ndarray
    switch_samples: jnp.ndarray
    anticipate: jnp.ndarray

    def apply(self, params: Params) -> Params:
        """``params`` with this episode's swept values (use under vmap)."""
        return params.replace(snr_db=self.snr_db, vmax=self.vmax, switch_samples=self.switch_samples)


def uniform_cells(n: int, params: Params, anticipate, dtype, xp=jnp) -> CellParams:
    """The same cell for all n episodes (what :func:`simulate` runs); ``xp=np`` builds host arrays."""
    return CellParams(
        snr_db=xp.full((n,), params.snr_db, dtype),
        vmax=xp.full((n,), params.vmax, dtype),
        switch_samples=xp.full((n,), params.switch_samples, np.int32),
        anticipate=xp.full((n,), anticipate, bool),
    )


def _simulate_batch(p0, v0, t_ground, z_b, release_est, cells: CellParams, params: Params, static: StaticConfig):
    """A batch of episodes with one shared clock and an early stop.

    The loop over control instants is outside the vmap, so the instant k is
    one scalar for the batch: the search skip in :func:`_step` stays a real
    branch, and the loop stops as soon as every episode of the batch is over.
    Each episode has its own swept parameters (``cells``), so one compiled
    program serves every cell of a grid.
    """
    dt = static.dt

    def make(p, v, tg, r, cell):
        return _make_episode(p, v, tg, r, cell.anticipate, cell.apply(params), static)

    eps = jax.vmap(make)(p0, v0, t_ground, release_est, cells)
    n = p0.shape[0]
    init = jax.vmap(lambda _: _init_carry(params.robot, p0.dtype))(jnp.arange(n))
    step = jax.vmap(
        lambda ep, c, z, cell, k, need: _step(ep, c, k, z, cell.apply(params), static, need)[0],
        in_axes=(0, 0, 0, 0, None, None),
    )

    def cond(state):
        k, c = state
        return (k < static.horizon_steps) & jnp.any(~c.done & jax.vmap(_active, in_axes=(0, None, None))(eps, k, dt))

    def body(state):
        k, c = state
        need = jnp.any(_may_search(eps, k))
        return k + 1, step(eps, c, _noise_at(z_b, k), cells, k, need)

    k, c = jax.lax.while_loop(cond, body, (jnp.array(static.first_step, jnp.int32), init))
    final = jax.vmap(lambda ep, c, cell: _check_pending(ep, c, k, cell.apply(params), static))(eps, c, cells)
    return jax.vmap(lambda ep, c, p, v, cell: _finish(ep, c, p, v, cell.apply(params), static))(
        eps, final, p0, v0, cells
    )


def release_estimates(key, p0, v0, index, params: Params, static: StaticConfig, predictor: Callable):
    """Release states from the predictor applied to the first L noisy throw samples.

    Args:
      key: noise key; p0, v0: (n, 3); index: (n,) stable launch indices.

    Returns:
      (n, 6) predicted release states.
    """

    def one(p, v, i):
        return predictor(noisy_throw(key, p, v, i, params, static)[: static.memory])

    return jax.vmap(one)(p0, v0, index)


def simulate_core(key, p0, v0, t_ground, index, release_est, cells: CellParams, params: Params, static: StaticConfig):
    """The batched rollout on per-episode arrays (the grid engine's kernel; jit it).

    Args:
      key: noise key; index: (n,) stable launch indices (the noise draws).
      p0, v0: (n, 3) true release state, m, m/s. t_ground: (n,) s.
      release_est: (n, 6) release state used before the switch, m, m/s.
      cells: per-episode swept parameters.

    Returns:
      :class:`Outcome` (n,).
    """
    z_b = jax.vmap(lambda i: unit_noise(key, i, static, p0.dtype)[1])(index)
    return _simulate_batch(p0, v0, t_ground, z_b, release_est, cells, params, static)


@functools.cache
def sharded_core(devices: tuple, static: StaticConfig):
    """:func:`simulate_core` jitted with its episode axis sharded over ``devices``.

    A ``Mesh`` over the devices and a ``shard_map``: every device runs the
    batched loop on its own shard, with its own early stop, and nothing is
    communicated. Returns ``(fn, sharding)``: ``fn(key_data, p0, v0, t_ground,
    index, release_est, cells, params)`` and the ``NamedSharding`` its
    per-episode inputs should have (episodes divisible by the device count).
    """
    mesh = Mesh(np.asarray(devices), ("ep",))

    def run(key_data, p0, v0, t_ground, index, release_est, cells, params):
        TRACES["grid"] += 1
        key = jax.random.wrap_key_data(key_data)
        return simulate_core(key, p0, v0, t_ground, index, release_est, cells, params, static)

    ep, rep = P("ep"), P()
    sharded = jax.shard_map(run, mesh=mesh, in_specs=(rep, ep, ep, ep, ep, ep, ep, rep), out_specs=ep, check_vma=False)
    return jax.jit(sharded), NamedSharding(mesh, ep)


def run_chunks(make_inputs, todo: np.ndarray, key_data, params: Params, static: StaticConfig, devices=None):
    """Run episodes chunk by chunk through :func:`sharded_core`, two chunks in flight.

    Args:
      make_inputs: ``fn(ids (m,)) -> (p0, v0, t_ground, index, release_est, cells)``
        host arrays of those episodes.
      todo: (n,) episode ids in run order; chunks are consecutive runs of
        ``static.chunk`` ids per device (the last one padded).
      key_data: the noise key's raw data.
      devices: devices to shard over (default ``jax.local_devices()``).

    Yields:
      (ids (m,), {field: numpy (m,)} of :data:`OUTCOME_VARS`) per chunk.
    """
    devices = tuple(jax.local_devices() if devices is None else devices)
    kernel, sharding = sharded_core(devices, static)
    size = static.chunk * len(devices)
    key_data = jnp.asarray(key_data)
    inflight: collections.deque = collections.deque()

    def fetch():
        idx, m, out = inflight.popleft()
        host = jax.device_get(out)
        return idx, {v: np.asarray(getattr(host, v))[:m] for v in OUTCOME_VARS}

    for start in range(0, todo.size, size):
        idx = todo[start : start + size]
        m = idx.size
        padded = np.concatenate([idx, np.full(size - m, idx[-1])]) if m < size else idx
        args = jax.device_put(make_inputs(padded), sharding)
        inflight.append((idx, m, kernel(key_data, *args, params)))
        if len(inflight) > 1:
            yield fetch()
    while inflight:
        yield fetch()


def _pad_rows(a: np.ndarray, size: int) -> np.ndarray:
    """``a`` (m, ...) with copies of its last row appended up to ``size`` rows (m <= size)."""
    m = a.shape[0]
    return a if m == size else np.concatenate([a, np.repeat(a[-1:], size - m, axis=0)])


def _map_chunks(call, per_episode: tuple, size: int, sharding) -> tuple:
    """Run ``call(*chunk)`` on fixed-size chunks of per-episode host arrays; numpy outputs, padding dropped.

    Every chunk has ``size`` rows (the last one padded with copies of its last
    row), so one compiled program serves any number of episodes. All chunks
    are dispatched before the first result is fetched.

    Args:
      call: ``fn(*arrays (size, ...)) -> tuple of (size, ...)`` arrays.
      per_episode: host arrays with a leading axis of n episodes.
      size: rows per chunk (``static.chunk`` per device).
      sharding: where a chunk's inputs go (episode axis over the devices).

    Returns:
      the outputs concatenated over chunks, (n, ...) numpy arrays.
    """
    n = per_episode[0].shape[0]
    pending = []
    for start in range(0, n, size):
        chunk = tuple(_pad_rows(a[start : start + size], size) for a in per_episode)
        pending.append((min(size, n - start), call(*jax.device_put(chunk, sharding))))
    parts = [(m, jax.device_get(out)) for m, out in pending]
    return tuple(np.concatenate([np.asarray(o[i])[:m] for m, o in parts]) for i in range(len(parts[0][1])))


@functools.cache
def sharded_exit_times(devices: tuple, static: StaticConfig) -> tuple[Callable, NamedSharding]:
    """:func:`exit_time` of a chunk of launches, its episode axis sharded over ``devices``.

    Returns ``(fn, sharding)``: ``fn(p0 (m, 3), v0 (m, 3), t_ground (m,), params) -> (t_exit (m,),)``
    with m = ``static.chunk`` per device (``static`` sets only that shape).
    """
    mesh = Mesh(np.asarray(devices), ("ep",))

    def run(p0, v0, t_ground, params):
        TRACES["exit"] += 1
        return (jax.vmap(exit_time, in_axes=(0, 0, 0, None))(p0, v0, t_ground, params),)

    ep, rep = P("ep"), P()
    sharded = jax.shard_map(run, mesh=mesh, in_specs=(ep, ep, ep, rep), out_specs=(ep,), check_vma=False)
    return jax.jit(sharded), NamedSharding(mesh, ep)


def exit_times(p0, v0, t_ground, params: Params, static: StaticConfig, devices=None) -> np.ndarray:
    """(n,) :func:`exit_time` of n launches (host arrays, m, m/s, s), in fixed-shape chunks: one compile for any n."""
    devices = tuple(jax.local_devices() if devices is None else devices)
    kernel, sharding = sharded_exit_times(devices, static)
    call = lambda p, v, tg: kernel(p, v, tg, params)  # noqa: E731
    return _map_chunks(call, (p0, v0, t_ground), static.chunk * len(devices), sharding)[0]


@functools.cache
def sharded_release(devices: tuple, static: StaticConfig, indexed: bool) -> tuple[Callable, NamedSharding]:
    """:func:`release_estimates` of a chunk of launches, its episode axis sharded over ``devices``.

    The predictor is an argument, not a constant: a :class:`Predictor`'s
    ``params`` (weights, scaler, mask) are traced inputs and its static
    ``apply`` is part of the cache key, so another model of the same
    architecture runs the same compiled program. Returns ``(fn, sharding)``:
    ``fn(key_data, p0 (m, 3), v0 (m, 3), index (m,), params, predictor,
    snr_index ()) -> (release states (m, 6),)``, m = ``static.chunk`` per
    device; ``snr_index`` is passed to the predictor when ``indexed`` (a
    model per SNR), ignored otherwise.
    """
    mesh = Mesh(np.asarray(devices), ("ep",))

    def run(key_data, p0, v0, index, params, predictor, snr_index):
        TRACES["release"] += 1
        key = jax.random.wrap_key_data(key_data)
        net = (lambda obs: predictor(obs, snr_index)) if indexed else predictor
        return (release_estimates(key, p0, v0, index, params, static, net),)

    ep, rep = P("ep"), P()
    specs = (rep, ep, ep, ep, rep, rep, rep)
    sharded = jax.shard_map(run, mesh=mesh, in_specs=specs, out_specs=(ep,), check_vma=False)
    return jax.jit(sharded), NamedSharding(mesh, ep)


def release_states(
    key_data: jax.Array | np.ndarray,
    p0,
    v0,
    index,
    params: Params,
    static: StaticConfig,
    predictor: Predictor | Callable,
    snr_index: int | None = None,
    devices=None,
) -> np.ndarray:
    """The predictor's release states for n launches, in fixed-shape chunks (one compile for any n).

    Args:
      key_data: the noise key's raw data (the throw noise, per launch index).
      p0, v0: (n, 3) host arrays, true release state, m, m/s. index: (n,) stable launch indices.
      params: the configuration's traced parameters (the SNR scales the throw noise).
      predictor: a :class:`Predictor` (weights traced) or a plain function (a constant), (L, 6) -> (6,).
      snr_index: for a predictor with a model per SNR, which one (``pred(obs, snr_index)``).
      devices: devices to shard over (default ``jax.local_devices()``).

    Returns:
      (n, 6) numpy release states [p m, v m/s].
    """
    devices = tuple(jax.local_devices() if devices is None else devices)
    kernel, sharding = sharded_release(devices, static, snr_index is not None)
    predictor = as_predictor(predictor)
    key_data, row = jax.device_put(np.asarray(key_data)), np.int32(0 if snr_index is None else snr_index)
    call = lambda p, v, i: kernel(key_data, p, v, i, params, predictor, row)  # noqa: E731
    return _map_chunks(call, (p0, v0, index), static.chunk * len(devices), sharding)[0]


def _trace_method(key, launches: Launches, est, anticipate: bool, params, static):
    def one(p, v, tg, i, r):
        _, z_b = unit_noise(key, i, static, p.dtype)
        return simulate_episode(p, v, tg, z_b, r, jnp.array(anticipate), params, static, record=True)

    return jax.vmap(one)(launches.p0, launches.v0, launches.t_ground, launches.index, est)


_trace_jit = jax.jit(_trace_method, static_argnames=("anticipate", "static"))


def _release_inputs(key, launches: Launches, params: Params, static: StaticConfig, method: str, predictor):
    """(n, 6) host release states each episode uses before the switch: the net's for rals (checked), else truth."""
    if method != "rals":
        return np.concatenate([launches.p0, launches.v0], axis=-1)
    est = release_states(jax.random.key_data(key), launches.p0, launches.v0, launches.index, params, static, predictor)
    check_release_states(est, launches.index)
    return est


def trace_episodes(key, launches: Launches, config: Config, method: str = "classical", predictor=None):
    """Like :func:`simulate`, also returning the per-instant :class:`Trace` (for plots; compiles per n).

    Returns:
      (Outcome (n,), Trace (n, K)).
    """
    _check_call(key, launches, config, method, predictor)
    host = launches.to_host()  # one working dtype: JAX's default float (Launches.cast)
    est = _release_inputs(key, host, config.params, config.static, method, predictor)
    return _trace_jit(key, host, est, method != "classical", config.params, config.static)


def check_predictor(predictor, static: StaticConfig, dtype=None) -> None:
    """Refuse, before anything compiles, a predictor that cannot map one (L, 6) input to a (6,) release state.

    The predictor is traced once on an abstract (L, 6) input of ``dtype``
    (``jax.eval_shape``: nothing runs or compiles); its output must be one
    (6,) floating array. Its static part (a :class:`Predictor`'s ``apply``,
    or a plain function itself) is part of the compiled programs' cache key,
    so it must be hashable.

    Raises:
      TypeError: not callable, or not hashable.
      ValueError: it fails on an (L, 6) input, or returns anything but (6,) floating.
    """
    if not callable(predictor):
        raise TypeError(f"predictor must be a function (L, 6) -> (6,), got {type(predictor).__name__}")
    try:
        hash(as_predictor(predictor).apply)
    except TypeError:
        raise TypeError(
            f"predictor must be hashable (a plain function is a static argument of the jitted rollout; "
            f"a rals_jax.estimate.anticipation.Predictor needs a hashable apply), got {type(predictor).__name__}"
        ) from None
    L = static.memory
    obs = jax.ShapeDtypeStruct((L, 6), working_dtype() if dtype is None else dtype)
    try:
        out = jax.eval_shape(predictor, obs)
    except Exception as e:  # any failure: report it as the predictor's, with the input it got
        raise ValueError(
            f"the predictor fails on one ({L}, 6) {obs.dtype} input (the first L = memory = {L} noisy throw "
            f"samples [p m, v m/s]); check that it was made for memory L = {L}: {type(e).__name__}: {e}"
        ) from e
    ok = isinstance(out, jax.ShapeDtypeStruct) and out.shape == (6,) and jnp.issubdtype(out.dtype, jnp.floating)
    if not ok:
        got = jax.tree_util.tree_map(lambda a: f"{a.dtype}{list(a.shape)}", out)
        raise ValueError(
            f"the predictor must return one (6,) floating array (release state [p m, v m/s]) "
            f"for a ({L}, 6) input, got {got}"
        )


def check_release_states(est, index=None) -> None:
    """Refuse predicted release states that are not all finite (the predictor's output, n launches).

    Args:
      est: (..., n, 6) release states, m and m/s.
      index: (n,) stable launch indices, named in the message.

    Raises:
      ValueError: some state is NaN or infinite.
    """
    est = np.asarray(est)
    bad = ~np.all(np.isfinite(est), axis=-1)
    if bad.any():
        first = np.argwhere(bad)[0][-1]
        name = int(np.asarray(index)[first]) if index is not None else int(first)
        raise ValueError(
            f"the predictor predicted a non-finite release state (NaN or inf) for {int(bad.sum())} of "
            f"{bad.size} launches (first: launch index {name}); its outcome would be meaningless"
        )


def _check_call(key, launches: Launches, config: Config, method: str, predictor) -> None:
    """Every argument check of :func:`simulate` and :func:`trace_episodes`, before anything compiles."""
    check_key(key)
    _check_launches(launches)
    if not isinstance(config, Config):
        raise TypeError(f"config must be a rals_jax.Config (from rals_jax.paper), got {type(config).__name__}")
    check_params(config.params, config.static)
    if not isinstance(method, str):
        raise TypeError(f"method must be one of {METHODS}, got {type(method).__name__} {method!r}")
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose one of {METHODS}")
    if method == "rals":
        if predictor is None or not callable(predictor):
            raise ValueError('method "rals" needs a predictor: fn((L, 6) noisy samples) -> (6,) release state')
        check_predictor(predictor, config.static)  # on JAX's default float, the dtype the launches run in
    elif predictor is not None:
        raise ValueError(f"a predictor is only used by method 'rals', not {method!r}")


def _check_launches(launches: Launches) -> None:
    """Types, shapes, dtypes and finiteness of a :class:`Launches` (simulate's and evaluate_grid's)."""
    if not isinstance(launches, Launches):
        raise TypeError(f"launches must be a rals_jax.Launches (from sample_launches), got {type(launches).__name__}")
    for name in ("p0", "v0", "tof", "t_ground", "index"):
        a = getattr(launches, name)
        if not (hasattr(a, "shape") and hasattr(a, "dtype")):
            raise TypeError(f"launches.{name} must be an array, got {type(a).__name__}")
    if len(launches.index.shape) != 1:
        raise ValueError(f"launches.index must have shape (n,), got {tuple(launches.index.shape)}")
    n = launches.index.shape[0]
    if n == 0:
        raise ValueError("launches is empty")
    shapes = {"p0": (n, 3), "v0": (n, 3), "tof": (n,), "t_ground": (n,), "index": (n,)}
    for name, shape in shapes.items():
        got = tuple(getattr(launches, name).shape)
        if got != shape:
            raise ValueError(f"launches.{name} must have shape {shape}, got {got}")
    if not jnp.issubdtype(launches.index.dtype, jnp.integer):
        raise TypeError(f"launches.index must be integers (stable launch indices), got {launches.index.dtype}")
    for name in ("p0", "v0", "tof", "t_ground"):
        a = getattr(launches, name)
        if not jnp.issubdtype(a.dtype, jnp.floating):
            raise TypeError(f"launches.{name} must be a floating array (m, m/s, s), got {a.dtype}")
        # A NaN or inf launch would be scored as an ordinary miss.
        finite = np.isfinite(np.asarray(a))
        if not finite.all():
            first = int(np.argwhere(~finite)[0][0])
            raise ValueError(
                f"launches.{name} must be finite: {int((~finite).sum())} NaN/inf value(s), first at launch {first}"
            )


def simulate(
    key: jax.Array,
    launches: Launches,
    config: Config,
    method: str = "classical",
    predictor: Predictor | Callable | None = None,
    release_error=None,
) -> Outcome:
    """Simulate a batch of catching episodes, in fixed-shape chunks: one compile serves every batch size.

    Args:
      key: the noise key; with the same key and launches every method sees
        the same noise draws (per launch index).
      launches: from :func:`rals_jax.sample_launches`; run in JAX's default
        float dtype (float32, or float64 under ``jax.enable_x64``), cast to
        it first (:meth:`Launches.cast`: float32 launches widen exactly in
        x64 mode, float64 ones round to float32 otherwise).
      config: configuration (:func:`rals_jax.paper`).
      method: "classical", "rals" or "oracle".
      predictor: for "rals", (L, 6) noisy throw samples -> (6,) release
        state [p m, v m/s], vmapped over episodes: a :class:`Predictor`
        (from :func:`rals_jax.make_predictor`; its weights are traced, so
        another model of the same architecture compiles nothing new) or a
        plain pure function (a compile-time constant: each new function
        object compiles the release-state kernel anew).
      release_error: for "oracle", an error added to the true release state,
        broadcastable to (n, 6) (m, m/s); default none.

    Returns:
      :class:`Outcome` with leading axis n.

    Raises:
      TypeError, ValueError: a bad argument, before anything compiles: key
        not one PRNG key; launches not a :class:`Launches` of (n, 3) / (n,)
        finite floating arrays and integer indices; config not a :class:`Config` or
        its parameters out of range (:func:`rals_jax.config.check_params`);
        an unknown method; a predictor that does not map one (L, 6) input to
        a (6,) floating state (:func:`check_predictor`).
      ValueError: after the predictor ran, a non-finite predicted release
        state (:func:`check_release_states`); no outcome is returned.
    """
    _check_call(key, launches, config, method, predictor)
    host = launches.to_host()  # one working dtype: JAX's default float (Launches.cast), numpy leaves
    n = host.index.shape[0]
    dtype = host.p0.dtype
    if release_error is not None:
        if method != "oracle":
            raise ValueError("release_error is only used by method 'oracle'")
        release_error = np.asarray(release_error, dtype=np.float64)
        try:
            release_error = np.broadcast_to(release_error, (n, 6))
        except ValueError:
            raise ValueError(f"release_error must broadcast to ({n}, 6), got shape {release_error.shape}") from None
        if not np.all(np.isfinite(release_error)):
            raise ValueError("release_error must be finite")
    params, static = config.params, config.static
    # Every stage below runs in fixed-shape chunks (static.chunk episodes per
    # device, the last padded), so no batch size compiles anything new. The
    # release states are computed once and checked before the rollout runs.
    est = _release_inputs(key, host, params, static, method, predictor)
    if release_error is not None:
        est = est + release_error.astype(dtype)
    # Episodes that end at about the same time share a chunk, so each chunk's
    # loop stops early. Every episode's outcome is independent of the others
    # (its noise comes from its launch index), so the order changes nothing
    # but the speed. With several local devices each chunk is sharded over them.
    t_exit = exit_times(host.p0, host.v0, host.t_ground, params, static)
    order = np.argsort(t_exit, kind="stable")

    def inputs(idx):
        cells = uniform_cells(idx.size, params, method != "classical", dtype, xp=np)
        return host.p0[idx], host.v0[idx], host.t_ground[idx], host.index[idx], est[idx], cells

    flat = None
    for idx, out in run_chunks(inputs, order, jax.random.key_data(key), params, static):
        if flat is None:
            flat = {v: np.empty(n, out[v].dtype) for v in OUTCOME_VARS}
        for v in OUTCOME_VARS:
            flat[v][idx] = out[v]
    # device_put, not jnp.asarray: in this jax the latter stages a small program per shape and dtype.
    return Outcome(**{v: jax.device_put(a) for v, a in flat.items()})
