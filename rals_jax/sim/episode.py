"""The closed-loop catching episode: the step as a chain of stages, and its one loop driver.

One control instant k (t = k dt) of one episode, in order (docs/algorithm.md,
"The control loop"):

1. the catch check of the previous period (the ball model's closest approach);
2. the camera observes the true ball (:class:`~rals_jax.world.sensing.Observer`);
3. the flight estimator takes the sample
   (:class:`~rals_jax.estimate.least_squares.FlightEstimator`);
4. the switch rule picks the estimate in use (:class:`~rals_jax.sim.methods.SwitchRule`);
5. the catch-point rule picks a target (:class:`~rals_jax.robot.catching.CatchRule`),
   skipped for the whole batch when no episode can have an estimate;
6. the controller commands joint velocities (:class:`~rals_jax.robot.control.Controller`),
   integrated within the joint limits.

Every stage works on (x, y, z) components and scalars, so under ``vmap``
the episode axis is the only array axis (the fast path of XLA CPU). The
batch driver :func:`rollout_batch` runs the step for a whole batch with one
shared clock: a ``while_loop`` that stops as soon as every episode is over,
or (``record=True``) a ``scan`` over every instant that also returns the
per-instant :class:`Trace`. Both run the same step, and every episode's
outcome is independent of the rest of its batch.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from rals_jax import registry
from rals_jax.config import Params, StaticConfig, get_path, replace_path
from rals_jax.estimate.least_squares import Prior
from rals_jax.robot.catching import call_catch_rule
from rals_jax.robot.control import integrate
from rals_jax.robot.kinematics import ArmKin, arm_kin
from rals_jax.sim.methods import Program, World
from rals_jax.sim.outcome import BAD_PREDICTION, NO_TIME, NONE, Outcome

_NEVER = -(10**6)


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
class Cells:
    """The traced parameters of each episode's grid cell (leading axis: episodes).

    Attributes:
      values: {dotted :class:`~rals_jax.config.Params` path: (n, ...) array},
        the swept fields in SI units (``"vmax"`` rad/s, ``"robot.links"`` m).
      anticipate: (n,) bool, the method moves on a release estimate before
        the switch.
    """

    values: dict
    anticipate: jnp.ndarray

    def apply(self, params: Params) -> Params:
        """``params`` with this episode's swept values (use under vmap)."""
        for path, v in self.values.items():
            params = replace_path(params, path, v)
        return params


#: Fields every batch carries per episode, swept or not (every traced scalar
#: but gravity, :data:`rals_jax.registry.FIELDS` ``per_episode``): one compiled
#: program serves ``simulate`` and every grid over them. Sweeping a vector field
#: (``robot.links``, ...) adds it to the per-episode pytree, so that set of
#: fields compiles once more.
BASE_PATHS = tuple(f.path for f in registry.FIELDS if f.per_episode)


def uniform_cells(n: int, params: Params, anticipate, dtype, paths=BASE_PATHS) -> Cells:
    """The same cell for all n episodes: ``params``' own values of ``paths`` (traced inputs are fine)."""
    values = {}
    for p in paths:
        v = jnp.asarray(get_path(params, p), np.int32 if registry.BY_PATH[p].integer else dtype)
        values[p] = jnp.broadcast_to(v, (n, *v.shape))
    return Cells(values=values, anticipate=jnp.full((n,), anticipate, bool))


@struct.dataclass
class _Carry:
    # Everything a component tuple or scalar: under vmap each leaf is (episodes,).
    q: tuple
    kin: ArmKin
    target: tuple
    has_target: jnp.ndarray
    est: object
    done: jnp.ndarray
    catch_step: jnp.ndarray
    catch_time: jnp.ndarray
    min_dist: jnp.ndarray
    start_step: jnp.ndarray
    ee_prev: tuple
    pending: jnp.ndarray


@struct.dataclass
class _Episode:
    """Per-episode constants of the control loop (components, scalars).

    ``t_ground`` is the true flight's landing time (the launch's own for the
    parabola); ``ball`` the ball model's state of the flight (the true
    release state is in it: nothing else reads it).
    """

    release_p: tuple
    release_v: tuple
    release_var: tuple
    ball: object
    observer: object
    t_ground: jnp.ndarray
    t_exit: jnp.ndarray
    anticipate: jnp.ndarray


def _active(ep: _Episode, k, dt: float):
    """The episode runs at instant k: before release always, after it until the ball is out of reach."""
    return (k < 0) | (k.astype(ep.t_exit.dtype) * dt < ep.t_exit)


def _check_pending(world: World, ep: _Episode, c: _Carry, k, params: Params, static: StaticConfig) -> _Carry:
    """Step 1: the catch check of the period [(k-1) dt, k dt] left pending by instant k - 1.

    It runs at the start of instant k (and once after the loop) rather than
    at the end of k - 1: the end pose then comes out of the loop carry, a
    materialised buffer, where XLA CPU would otherwise recompute its sines in
    every fusion that reads it. The outcome is the same.
    """
    dt = static.dt
    kp = k - 1
    tp = kp.astype(ep.t_ground.dtype) * dt
    ball, ball_v = world.ball.at(ep.ball, kp, params, static)
    dist, s = world.ball.closest_approach(ball, ball_v, c.ee_prev, c.kin.ee, params, dt)
    caught = c.pending & (dist < params.catch_radius)
    return c.replace(
        done=c.done | caught,
        catch_step=jnp.where(caught, kp, c.catch_step),
        catch_time=jnp.where(caught, tp + s, c.catch_time),
        min_dist=jnp.where(c.pending, jnp.minimum(c.min_dist, dist), c.min_dist),
        pending=jnp.zeros_like(c.pending),
    )


def _observe(prog: Program, ep: _Episode, c: _Carry, k, z, params: Params, static: StaticConfig):
    """Steps 2 and 3: the sample arriving at instant k, and the estimator's state once it is taken in."""
    observer = prog.world.observer
    if observer.delay is None:
        j = k
    else:
        # The sample that arrives now left the camera d instants ago (docs/model.md §11.2).
        j = k - observer.delay(ep.observer, params, static)
        z = _noise_at(z, j)
    ball, _ = prog.world.ball.at(ep.ball, j, params, static)
    y, seen = observer.observe(ep.observer, ball, z, j, params)
    fresh = prog.estimator.update(c.est, j, y, params, static)
    return jax.tree_util.tree_map(lambda a, b: jnp.where((j >= 1) & seen, a, b), fresh, c.est)


def step(prog: Program, ep: _Episode, c: _Carry, k, z, params: Params, static: StaticConfig, need_search=None):
    """One control instant k of one episode: the chain of stages of the module docstring.

    The catch check of this instant's own period is left pending and done
    at the next instant (:func:`_check_pending`). ``z``: the unit draws of
    flight sample k (components: noise x, y, z, then the observer's drop
    draws), or, for an observer with a delay, the episode's every draw (H,
    C), of which the sample arriving at k takes its row. ``need_search``:
    () bool, whether any episode of the batch may select a catch point at k
    (default: this one may); computed outside the vmap it keeps the search
    skip a real branch.

    Returns:
      (new carry, (p_hat, v_hat, has_est) the estimate in use).
    """
    dt = static.dt
    c = _check_pending(prog.world, ep, c, k, params, static)
    est = _observe(prog, ep, c, k, z, params, static)
    flight = prog.estimator.estimate(est, k, params, static)
    p_hat, v_hat, has_est = prog.switch.select(flight, (ep.release_p, ep.release_v), ep.anticipate, k, params)

    def search(args):
        return call_catch_rule(prog.catch_rule, *args, params, static, c.q)

    def skip(args):
        return args[3], jnp.zeros_like(has_est)

    # An episode that searches without an estimate drops the result (found &
    # has_est below), so searching for the whole batch when any member needs
    # it changes nothing.
    if need_search is None:
        need_search = prog.switch.may_estimate(ep.anticipate, k, params)
    cand, found = jax.lax.cond(need_search, search, skip, (p_hat, v_hat, k, c.kin.ee))
    found = found & has_est
    target = tuple(jnp.where(found, cand[i], c.target[i]) for i in range(3))
    has_target = c.has_target | found
    qd = prog.controller.command(c.kin, target, has_target, params, dt)
    q_next = integrate(c.q, qd, params, dt)
    kin_next = arm_kin(q_next, params.robot)
    # The ball is in the hand before release and gone after landing.
    check = (k >= 0) & (k.astype(ep.t_ground.dtype) * dt < ep.t_ground) & ~c.done & _active(ep, k, dt)
    moving = (qd[0] != 0) | (qd[1] != 0) | (qd[2] != 0)
    new = _Carry(
        q=q_next,
        kin=kin_next,
        target=target,
        has_target=has_target,
        est=est,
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


def _prior(prog: Program, ep: _Episode, params: Params) -> Prior:
    # No release estimate: an infinite prior variance (docs/model.md §11.5).
    var = lambda v: tuple(jnp.where(ep.anticipate, v[i] * params.prior_scale, jnp.inf) for i in range(3))  # noqa: E731
    return Prior(
        p=ep.release_p,
        v=ep.release_v,
        var_p=var(ep.release_var[:3]),
        var_v=var(ep.release_var[3:]),
        sigma=prog.world.observer.noise_std(ep.observer),
    )


def _init_carry(prog: Program, ep: _Episode, params: Params, static: StaticConfig, dtype) -> _Carry:
    robot = params.robot
    q0 = tuple(jnp.asarray(robot.q0[i], dtype) for i in range(3))
    kin0 = arm_kin(q0, robot)
    return _Carry(
        q=q0,
        kin=kin0,
        target=kin0.ee,
        has_target=jnp.array(False),
        est=prog.estimator.init(_prior(prog, ep, params), params, static),
        done=jnp.array(False),
        catch_step=jnp.array(-1, jnp.int32),
        catch_time=jnp.array(-1.0, dtype),
        min_dist=jnp.array(jnp.inf, dtype),
        start_step=jnp.array(_NEVER, jnp.int32),
        ee_prev=kin0.ee,
        pending=jnp.array(False),
    )


def _make_episode(world: World, p0, v0, t_ground, release_est, anticipate, params: Params, static: StaticConfig):
    ball = world.ball
    flight = ball.init(p0, v0, t_ground, params, static)
    t_land = ball.landing_time(flight, params, static)
    # A release estimate without its variance (n, 6) is taken as exact.
    var = release_est[6:12] if release_est.shape[-1] == 12 else jnp.zeros((6,), release_est.dtype)
    return _Episode(
        release_p=(release_est[0], release_est[1], release_est[2]),
        release_v=(release_est[3], release_est[4], release_est[5]),
        release_var=tuple(var[i] for i in range(6)),
        ball=flight,
        observer=world.observer.init(ball, flight, t_land, params, static),
        t_ground=t_land,
        t_exit=ball.exit_time(flight, t_land, params, static),
        anticipate=jnp.asarray(anticipate),
    )


def _noise_at(z_b, k):
    """Unit draws of flight sample k (z_b[..., k - 1, :]) as components; zeros before the flight."""
    row = jax.lax.dynamic_index_in_dim(z_b, jnp.clip(k - 1, 0, z_b.shape[-2] - 1), axis=-2, keepdims=False)
    row = jnp.where(k >= 1, row, 0.0)
    return tuple(row[..., i] for i in range(z_b.shape[-1]))


def _finish(world: World, ep: _Episode, c: _Carry, params: Params, static: StaticConfig) -> Outcome:
    dt = static.dt
    target = jnp.stack(c.target)
    err = world.ball.distance_to_path(target, ep.ball, ep.t_ground, params, static)
    bad = ~c.has_target | (err > params.catch_radius)
    cause = jnp.where(c.done, NONE, jnp.where(bad, BAD_PREDICTION, NO_TIME)).astype(jnp.int32)
    moved = c.start_step != _NEVER
    return Outcome(
        caught=c.done,
        cause=cause,
        catch_step=c.catch_step,
        catch_time_s=c.catch_time,
        min_distance_m=jnp.where(jnp.isfinite(c.min_dist), c.min_dist, -1.0),
        start_time_s=jnp.where(moved, c.start_step.astype(ep.t_ground.dtype) * dt, -1.0),
        target_error_m=jnp.where(c.has_target, err, -1.0),
        has_target=c.has_target,
    )


def episode_constants(world: World, p0, v0, t_ground, release_est, cells: Cells, params: Params, static: StaticConfig):
    """The per-episode constants of a batch (an ``_Episode`` of (n,) leaves): the world's part of a rollout.

    The ball model's state of each flight, its landing and exit times, the
    observer's state and the release estimate as components. They depend on
    the world, not on the method, so the chunk runner compiles them once for
    every method of a configuration (:class:`rals_jax.engine.runner.ChunkKernel`).
    Arguments as :func:`rollout_batch`.
    """

    def make(p, v, tg, r, cell):
        return _make_episode(world, p, v, tg, r, cell.anticipate, cell.apply(params), static)

    return jax.vmap(make)(p0, v0, t_ground, release_est, cells)


def init_batch(prog: Program, p0, v0, t_ground, release_est, cells: Cells, params: Params, static: StaticConfig):
    """The per-episode constants and the initial state of a batch, (episodes, (n,) leaves each).

    Arguments as :func:`rollout_batch`. Returns ``(episodes, carry)``: what
    :func:`step` takes, vmapped (the benchmark times one such step).
    """
    eps = episode_constants(prog.world, p0, v0, t_ground, release_est, cells, params, static)
    return eps, initial_carry(prog, eps, cells, params, static, p0.dtype)


def initial_carry(prog: Program, eps, cells: Cells, params: Params, static: StaticConfig, dtype):
    """The loop state of every episode before its first instant ((n,) leaves)."""
    # The arm starts at q0 of the episode's own robot (a grid may sweep it).
    return jax.vmap(lambda ep, cell: _init_carry(prog, ep, cell.apply(params), static, dtype))(eps, cells)


def finish_batch(world: World, eps, carry, k, cells: Cells, params: Params, static: StaticConfig) -> Outcome:
    """The outcomes of a batch from its loop's final state: the catch check left pending, then the scoring.

    ``k``: (n,) int32, the instant each episode's loop stopped at; ``carry``
    the loop state (its ``est`` is not read). Like :func:`episode_constants`
    it depends on the world alone: one compiled program for every method.
    """

    def one(ep, c, kk, cell):
        p = cell.apply(params)
        return _finish(world, ep, _check_pending(world, ep, c, kk, p, static), p, static)

    return jax.vmap(one)(eps, carry, k, cells)


def rollout_batch(
    prog: Program,
    p0,
    v0,
    t_ground,
    z_b,
    release_est,
    cells: Cells,
    params: Params,
    static: StaticConfig,
    record: bool = False,
):
    """A batch of episodes with one shared clock: the one loop driver around :func:`step`.

    The loop over control instants is outside the vmap, so the instant k is
    one scalar for the batch: the search skip in :func:`step` stays a real
    branch. Without ``record`` a ``while_loop`` stops as soon as every
    episode of the batch is over; with it a ``scan`` runs every instant and
    records the :class:`Trace` (an episode's state is frozen once it is
    over, so both give the same outcome). Each episode has its own swept
    parameters (``cells``), so one compiled program serves every cell of a grid.

    Args:
      prog: the static stages (:meth:`rals_jax.Method.program`).
      p0, v0: (n, 3) true release state, m, m/s. t_ground: (n,) landing time, s.
      z_b: (n, H, C) unit draws of the flight samples (sample k uses z_b[:, k - 1]):
        C = 3 noise draws, then the observer's drop draws
        (:func:`rals_jax.world.sensing.flight_draws`).
      release_est: (n, 6) release state used before the switch, m, m/s; or
        (n, 12) with its variance per component after it, m^2 and (m/s)^2
        (the fused estimator's prior; (n, 6) means exact).
      cells: per-episode swept parameters and whether each anticipates.
      params, static: the configuration (cells override its fields).
      record: also return the per-instant trace (static).

    Returns:
      :class:`Outcome` (n,), and with ``record`` the :class:`Trace` (n, K).
    """
    eps, init = init_batch(prog, p0, v0, t_ground, release_est, cells, params, static)
    c, k, *trace = run_loop(prog, eps, init, z_b, cells, params, static, record)
    outcome = finish_batch(prog.world, eps, c, jnp.broadcast_to(k, (p0.shape[0],)), cells, params, static)
    return (outcome, *trace) if record else outcome


def _recorded_loop(advance, init, n: int, dtype, static: StaticConfig):
    """A ``scan`` of ``advance(k, carry)`` over every instant, recording the :class:`Trace` (n, K)."""
    dt = static.dt

    def body(c, k):
        out, (p_hat, v_hat, has_est) = advance(k, c)
        row = Trace(
            t=jnp.broadcast_to(k.astype(dtype) * dt, (n,)),
            q=jnp.stack(out.q, axis=-1),
            target=jnp.stack(out.target, axis=-1),
            has_target=out.has_target,
            p_hat=jnp.stack(p_hat, axis=-1),
            v_hat=jnp.stack(v_hat, axis=-1),
            has_estimate=has_est,
        )
        return out, row

    ks = jnp.arange(static.first_step, static.horizon_steps, dtype=jnp.int32)
    c, rows = jax.lax.scan(body, init, ks)
    return c, jax.tree_util.tree_map(lambda a: jnp.swapaxes(a, 0, 1), rows)


def run_loop(prog: Program, eps, init, z_b, cells: Cells, params: Params, static: StaticConfig, record: bool = False):
    """The control loop of a batch from its constants and initial state: :func:`step` at every instant.

    The loop over control instants is outside the vmap, so the instant k is
    one scalar for the batch (the search skip in :func:`step` stays a real
    branch). Without ``record`` a ``while_loop`` stops as soon as every
    episode is over; with it a ``scan`` runs every instant and records the
    :class:`Trace`.

    Returns:
      ``(carry, k)``, the final loop state ((n,) leaves) and the () int32
      instant it stopped at, and with ``record`` also the :class:`Trace` (n, K).
    """
    dt = static.dt
    n = eps.t_ground.shape[0]
    dtype = eps.t_ground.dtype

    one_step = jax.vmap(
        lambda ep, c, z, cell, k, need: step(prog, ep, c, k, z, cell.apply(params), static, need),
        in_axes=(0, 0, 0, 0, None, None),
    )
    may = jax.vmap(lambda ep, cell, k: prog.switch.may_estimate(ep.anticipate, k, cell.apply(params)), (0, 0, None))

    if prog.world.observer.delay is None:
        draws = lambda k: _noise_at(z_b, k)  # noqa: E731
    else:
        # Each episode's sample of instant k depends on its own delay: the step takes its own row.
        draws = lambda k: z_b  # noqa: E731

    def advance(k, c):
        need = jnp.any(may(eps, cells, k))
        return one_step(eps, c, draws(k), cells, k, need)

    if record:
        c, trace = _recorded_loop(advance, init, n, dtype, static)
        k = jnp.array(static.horizon_steps, jnp.int32)
    else:

        def cond(state):
            k, c = state
            live = ~c.done & jax.vmap(_active, in_axes=(0, None, None))(eps, k, dt)
            return (k < static.horizon_steps) & jnp.any(live)

        def body(state):
            k, c = state
            return k + 1, advance(k, c)[0]

        k, c = jax.lax.while_loop(cond, body, (jnp.array(static.first_step, jnp.int32), init))
    return (c, k, trace) if record else (c, k)


__all__ = [
    "BASE_PATHS",
    "Cells",
    "Trace",
    "episode_constants",
    "finish_batch",
    "init_batch",
    "initial_carry",
    "rollout_batch",
    "run_loop",
    "step",
    "uniform_cells",
]
