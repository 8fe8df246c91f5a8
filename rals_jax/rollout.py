"""The closed-loop catching episode, written once and vmapped (SPEC §8-§9).

One episode is a fixed-length ``lax.scan`` over control instants
``k = L - T, ..., H - 1`` (t = k dt) with a done-mask after the catch; see
docs/algorithm.md for the order of the five operations at each instant.
Every method runs the same program: ``anticipate`` (rals, oracle) says
whether a release estimate drives the arm before the switch, and where that
estimate comes from (net or truth) is decided outside. So one compiled
function serves all methods, SNRs, vmax and S of a grid.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from rals_jax.catchpoint import select_catch_point
from rals_jax.config import Config, Params, StaticConfig
from rals_jax.control import control_step
from rals_jax.estimation import LSState, jax_tree_where, ls_estimate, ls_init, ls_update
from rals_jax.kinematics import forward_kinematics
from rals_jax.launches import Launches, ball_position
from rals_jax.noise import flight_sigma, observe_throw, unit_noise
from rals_jax.throws import synthesize_throw

METHODS = ("classical", "rals", "oracle")
CAUSES = ("none", "bad_prediction", "no_time")
NONE, BAD_PREDICTION, NO_TIME = range(3)

Predictor = Callable[[jnp.ndarray], jnp.ndarray]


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
class _Carry:
    q: jnp.ndarray
    ee: jnp.ndarray
    target: jnp.ndarray
    has_target: jnp.ndarray
    ls: LSState
    done: jnp.ndarray
    catch_step: jnp.ndarray
    catch_time: jnp.ndarray
    min_dist: jnp.ndarray
    start_step: jnp.ndarray


def interval_min_distance(ball_p, ball_v, ee0, ee1, g, dt):
    """Closest approach over one control period.

    The ball moves on its parabola from (ball_p, ball_v), the end effector
    linearly from ee0 to ee1, for s in [0, dt]. The relative motion is
    ``D(s) = D0 + w s - g s^2/2 z``; the minimiser of the linear part is
    refined by one Newton step on d|D|^2/ds and compared with both ends.

    Returns:
      (distance m, s of the minimum in [0, dt] s).
    """
    d0 = ball_p - ee0
    w = ball_v - (ee1 - ee0) / dt
    acc = jnp.zeros_like(d0).at[2].set(-g)

    def rel(s):
        return d0 + w * s + 0.5 * acc * s * s

    ww = jnp.sum(w * w)
    s_lin = jnp.clip(-jnp.sum(d0 * w) / jnp.where(ww > 0, ww, 1.0), 0.0, dt)
    dd = rel(s_lin)
    vel = w + acc * s_lin
    f1 = jnp.sum(dd * vel)
    f2 = jnp.sum(vel * vel) + jnp.sum(dd * acc)
    s_nt = jnp.clip(s_lin - f1 / jnp.where(f2 > 0, f2, 1.0), 0.0, dt)
    cands = jnp.stack([jnp.zeros_like(dt * ww), s_nt, jnp.full_like(ww, dt)])
    dist = jnp.sqrt(jax.vmap(lambda s: jnp.sum(rel(s) ** 2))(cands))
    j = jnp.argmin(dist)
    return dist[j], cands[j]


def distance_to_path(point, p0, v0, t_ground, g):
    """Distance from a point to the ball's true path over [0, t_ground], m.

    Newton on d|b(t) - point|^2/dt from the time the (linear) x matches,
    compared with both ends of the flight.
    """

    def f(t):
        return jnp.sum((ball_position(p0, v0, t, g) - point) ** 2)

    df = jax.grad(f)
    ddf = jax.grad(df)
    vx = v0[0]
    t = jnp.where(jnp.abs(vx) > 1e-6, (point[0] - p0[0]) / jnp.where(jnp.abs(vx) > 1e-6, vx, 1.0), 0.5 * t_ground)
    t = jnp.clip(t, 0.0, t_ground)
    for _ in range(4):
        h = ddf(t)
        t = jnp.clip(t - df(t) / jnp.where(h > 0, h, 1.0), 0.0, t_ground)
    return jnp.sqrt(jnp.minimum(jnp.minimum(f(t), f(jnp.zeros_like(t))), f(t_ground)))


def simulate_episode(
    p0, v0, t_ground, z_b, release_est, anticipate, params: Params, static: StaticConfig
) -> Outcome:
    """One catching episode.

    Args:
      p0, v0: (3,) true release state, m, m/s.
      t_ground: () landing time, s.
      z_b: (H, 3) unit noise of the flight samples.
      release_est: (6,) release state used before the switch (rals/oracle), m, m/s.
      anticipate: () bool, move from the L-th throw sample on release_est.
      params, static: the configuration.

    Returns:
      :class:`Outcome` of this episode (scalars).
    """
    dt = static.dt
    dtype = p0.dtype
    g = params.g
    robot = params.robot
    sigma_b = flight_sigma(p0, v0, t_ground, params, static)
    s_eff = jnp.maximum(params.switch_samples, 2)
    q0 = jnp.asarray(robot.q0, dtype)
    ee0 = forward_kinematics(q0, robot)
    first = static.first_step
    ks = jnp.arange(first, static.horizon_steps, dtype=jnp.int32)
    # Row for instant k is z_b[k - 1] (flight sample k); zeros before release.
    zs = jnp.concatenate([jnp.zeros((1 - first, 3), dtype), z_b[: static.horizon_steps - 1]], axis=0)

    def step(c: _Carry, x):
        k, z = x
        t = k.astype(dtype) * dt
        y = ball_position(p0, v0, t, g) + sigma_b * z
        ls = ls_update(c.ls, t, y, g, use=k >= 1)
        p_ls, v_ls, ls_ok = ls_estimate(ls)
        use_ls = ls_ok & (k >= s_eff)
        has_est = use_ls | anticipate
        p_hat = jnp.where(use_ls, p_ls, release_est[:3])
        v_hat = jnp.where(use_ls, v_ls, release_est[3:])
        cand, found, _ = select_catch_point(p_hat, v_hat, k, c.ee, params, static)
        found = found & has_est
        target = jnp.where(found, cand, c.target)
        has_target = c.has_target | found
        q_next, qd = control_step(c.q, target, has_target, params, dt)
        ee_next = forward_kinematics(q_next, robot)
        # The ball is in the hand before release and gone after landing.
        in_flight = (k >= 0) & (t < t_ground)
        b_p = ball_position(p0, v0, t, g)
        b_v = v0 - jnp.zeros_like(v0).at[2].set(g * t)
        dist, s = interval_min_distance(b_p, b_v, c.ee, ee_next, g, dt)
        check = in_flight & ~c.done
        caught_now = check & (dist < params.catch_radius)
        moved = jnp.any(qd != 0) & (c.start_step == -(10**6))
        new = _Carry(
            q=q_next,
            ee=ee_next,
            target=target,
            has_target=has_target,
            ls=ls,
            done=c.done | caught_now,
            catch_step=jnp.where(caught_now, k, c.catch_step),
            catch_time=jnp.where(caught_now, t + s, c.catch_time),
            min_dist=jnp.where(check, jnp.minimum(c.min_dist, dist), c.min_dist),
            start_step=jnp.where(moved, k, c.start_step),
        )
        # After the catch nothing changes.
        return jax_tree_where(c.done, c, new), None

    init = _Carry(
        q=q0,
        ee=ee0,
        target=ee0,
        has_target=jnp.array(False),
        ls=ls_init(dtype),
        done=jnp.array(False),
        catch_step=jnp.array(-1, jnp.int32),
        catch_time=jnp.array(-1.0, dtype),
        min_dist=jnp.array(jnp.inf, dtype),
        start_step=jnp.array(-(10**6), jnp.int32),
    )
    c, _ = jax.lax.scan(step, init, (ks, zs))
    err = distance_to_path(c.target, p0, v0, t_ground, g)
    bad = ~c.has_target | (err > params.catch_radius)
    cause = jnp.where(c.done, NONE, jnp.where(bad, BAD_PREDICTION, NO_TIME)).astype(jnp.int32)
    moved = c.start_step > -(10**6)
    return Outcome(
        caught=c.done,
        cause=cause,
        catch_step=c.catch_step,
        catch_time_s=c.catch_time,
        min_distance_m=jnp.where(jnp.isfinite(c.min_dist), c.min_dist, -1.0),
        start_time_s=jnp.where(moved, c.start_step.astype(dtype) * dt, -1.0),
        target_error_m=jnp.where(c.has_target, err, -1.0),
        has_target=c.has_target,
    )


def release_estimates(key, p0, v0, index, params: Params, static: StaticConfig, predictor: Predictor | None):
    """Release states from the predictor applied to the first L noisy throw samples.

    Args:
      key: noise key; p0, v0: (n, 3); index: (n,) stable launch indices.

    Returns:
      (n, 6) predicted release states.
    """

    def one(p, v, i):
        throw = synthesize_throw(p, v, static)
        z_a, _ = unit_noise(key, i, static, p.dtype)
        obs = observe_throw(throw, z_a, params, static)
        return predictor(obs[: static.memory])

    return jax.vmap(one)(p0, v0, index)


def _simulate_core(key, p0, v0, t_ground, index, release_est, anticipate, params, static):
    def one(p, v, tg, i, r):
        _, z_b = unit_noise(key, i, static, p.dtype)
        return simulate_episode(p, v, tg, z_b, r, anticipate, params, static)

    return jax.vmap(one)(p0, v0, t_ground, index, release_est)


def _simulate_method(key, launches: Launches, release_error, params, static, method, predictor):
    truth = jnp.concatenate([launches.p0, launches.v0], axis=-1)
    if method == "rals":
        est = release_estimates(key, launches.p0, launches.v0, launches.index, params, static, predictor)
    else:
        est = truth + release_error
    anticipate = jnp.array(method != "classical")
    return _simulate_core(key, launches.p0, launches.v0, launches.t_ground, launches.index, est, anticipate, params, static)


_simulate_jit = jax.jit(_simulate_method, static_argnames=("static", "method", "predictor"))


def _check_launches(launches: Launches) -> None:
    if not isinstance(launches, Launches):
        raise TypeError(f"launches must be a rals_jax.Launches (from sample_launches), got {type(launches).__name__}")
    n = launches.index.shape[0]
    shapes = {"p0": (n, 3), "v0": (n, 3), "tof": (n,), "t_ground": (n,), "index": (n,)}
    for name, shape in shapes.items():
        got = tuple(getattr(launches, name).shape)
        if got != shape:
            raise ValueError(f"launches.{name} must have shape {shape}, got {got}")
    if n == 0:
        raise ValueError("launches is empty")


def simulate(
    key: jax.Array,
    launches: Launches,
    config: Config,
    method: str = "classical",
    predictor: Predictor | None = None,
    release_error=None,
) -> Outcome:
    """Simulate a batch of catching episodes in one jitted, vmapped call.

    Args:
      key: the noise key; with the same key and launches every method sees
        the same noise draws (per launch index).
      launches: from :func:`rals_jax.sample_launches`.
      config: configuration (:func:`rals_jax.paper`).
      method: "classical", "rals" or "oracle".
      predictor: for "rals", a pure function (L, 6) noisy throw samples ->
        (6,) release state [p m, v m/s]; it is vmapped over episodes.
      release_error: for "oracle", an error added to the true release state,
        broadcastable to (n, 6) (m, m/s); default none.

    Returns:
      :class:`Outcome` with leading axis n.
    """
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose one of {METHODS}")
    _check_launches(launches)
    if method == "rals":
        if predictor is None or not callable(predictor):
            raise ValueError('method "rals" needs a predictor: fn((L, 6) noisy samples) -> (6,) release state')
    elif predictor is not None:
        raise ValueError(f"a predictor is only used by method 'rals', not {method!r}")
    n = launches.index.shape[0]
    if release_error is None:
        release_error = np.zeros((1, 6))
    else:
        if method != "oracle":
            raise ValueError("release_error is only used by method 'oracle'")
        release_error = np.asarray(release_error, dtype=np.float64)
        try:
            np.broadcast_to(release_error, (n, 6))
        except ValueError:
            raise ValueError(f"release_error must broadcast to ({n}, 6), got shape {release_error.shape}") from None
        if not np.all(np.isfinite(release_error)):
            raise ValueError("release_error must be finite")
    dtype = launches.p0.dtype
    return _simulate_jit(
        key, launches, jnp.asarray(release_error, dtype), config.params, config.static, method, predictor
    )
