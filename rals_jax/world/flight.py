"""The ball model: the true flight of the ball (docs/model.md §3, §11.1), as a stage.

A :class:`BallModel` answers every question the simulator asks of the true
flight, so a flight other than the paper's parabola is a new value of this
type, not an edit of the step:

- ``init(p0 (3,), v0 (3,), t_ground, params, static) -> state``: the
  per-episode flight (a pytree), from the true release state (m, m/s) and
  the launch's drag-free landing time (s);
- ``at(state, k, params, static) -> (position, velocity)``: the ball at
  t = k dt, (x, y, z) components, m and m/s; ``k`` int32, 0 <= k <= H, a
  scalar or an array (then every component has k's shape);
- ``landing_time(state, params, static) -> s``: when the ball reaches z = 0;
- ``closest_approach(ball_p, ball_v, ee0, ee1, params, dt) -> (distance m,
  s)``: the smallest ball-to-end-effector distance over one control period
  [0, dt] s, the ball starting from (ball_p, ball_v) and the end effector
  moving linearly from ee0 to ee1 (components);
- ``distance_to_path(point (3,), state, t_land, params, static) -> m``: a
  point's distance to the true path between release and landing;
- ``exit_time(state, t_land, params, static) -> s``: a time after which the
  ball can never again be caught (the rollout stops simulating it).

Every function is elementwise in the episode: under ``vmap`` the inputs are
one episode's. ``params`` is the traced :class:`rals_jax.config.Params`
(gravity ``params.g`` m/s^2, ``params.drag_k`` 1/m, the robot, the catch
radius), ``static`` the :class:`rals_jax.config.StaticConfig`.

Two models: :data:`PARABOLA`, the paper's drag-free ball in closed form,
and :data:`DRAG`, quadratic air drag integrated with RK4. The engine picks
DRAG by itself wherever a run has ``drag_k`` > 0 (:func:`ball_for`).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from rals_jax.ballistics import distance_to_path, interval_min_distance_xyz, position_xyz, velocity_xyz
from rals_jax.config import Config, Params, StaticConfig, paper
from rals_jax.robot.kinematics import components, reach_window, reach_xyz


class BallModel(NamedTuple):
    """The true flight (see the module docstring for each function's contract)."""

    name: str
    init: Callable
    at: Callable
    landing_time: Callable
    closest_approach: Callable
    distance_to_path: Callable
    exit_time: Callable


# ----------------------------------------------------------------------------- the parabola


class _Release(NamedTuple):
    p0: tuple
    v0: tuple
    t_ground: jnp.ndarray


def _parabola_init(p0, v0, t_ground, params: Params, static: StaticConfig) -> _Release:
    return _Release(components(p0), components(v0), t_ground)


def _parabola_at(s: _Release, k, params: Params, static: StaticConfig):
    t = k.astype(s.t_ground.dtype) * static.dt
    return position_xyz(s.p0, s.v0, t, params.g), velocity_xyz(s.v0, t, params.g)


def _parabola_landing(s: _Release, params: Params, static: StaticConfig):
    return s.t_ground


def _closest(ball_p, ball_v, ee0, ee1, params: Params, dt: float):
    return interval_min_distance_xyz(ball_p, ball_v, ee0, ee1, params.g, dt)


def _parabola_to_path(point, s: _Release, t_land, params: Params, static: StaticConfig):
    return distance_to_path(point, jnp.stack(s.p0), jnp.stack(s.v0), t_land, params.g)


def parabola_exit_time(p0, v0, t_ground, params: Params):
    """Time after which the ball on its parabola can no longer be caught, s.

    The end effector never leaves the ball of radius l2 + l3 about the
    shoulder, so a ball outside that ball grown by the catch radius (tested
    on its bounding box: x, y slabs and a floor in z, see
    :func:`rals_jax.robot.kinematics.reach_window_xyz`) is out of reach for
    good: x and y move linearly and z only falls once below the floor.
    Capped at t_ground. Arrays (..., 3) -> (...).
    """
    _, t_hi = reach_window(p0, v0, _grown(params))
    return jnp.minimum(t_hi, t_ground)


def _grown(params: Params) -> Params:
    """``params`` with l3 grown by the catch radius: the reach ball of every point within catching distance."""
    return params.replace(
        robot=params.robot.replace(links=params.robot.links + jnp.array([0.0, 0.0, 1.0]) * params.catch_radius)
    )


def _parabola_exit(s: _Release, t_land, params: Params, static: StaticConfig):
    return parabola_exit_time(jnp.stack(s.p0), jnp.stack(s.v0), t_land, params)


#: The paper's drag-free ball: p(t) = p0 + v0 t - g t^2/2 z, in closed form.
PARABOLA = BallModel(
    "parabola",
    _parabola_init,
    _parabola_at,
    _parabola_landing,
    _closest,
    _parabola_to_path,
    _parabola_exit,
)


# ----------------------------------------------------------------------------- quadratic drag


def drag_k(mass_kg: float, diameter_m: float, cd: float, air_density: float = 1.2) -> float:
    """The quadratic-drag constant k = rho C_d A / (2 m), A = pi d^2 / 4, in 1/m (docs/model.md §11.1).

    >>> round(drag_k(0.057, 0.066, 0.55), 4)  # a tennis ball
    0.0198
    """
    for name, v in (("mass_kg", mass_kg), ("diameter_m", diameter_m), ("cd", cd), ("air_density", air_density)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
    return air_density * cd * math.pi * diameter_m**2 / 4.0 / (2.0 * mass_kg)


#: A tennis ball (57 g, 66 mm, C_d 0.55) in air of 1.2 kg/m^3, 1/m.
TENNIS_BALL_K = drag_k(0.057, 0.066, 0.55)
#: A light ball of the tennis ball's size and drag coefficient, 25 g, 1/m.
LIGHT_BALL_K = drag_k(0.025, 0.066, 0.55)


def tennis_ball(**overrides) -> Config:
    """The paper's configuration with a tennis ball's air drag (k = :data:`TENNIS_BALL_K`); ``paper()``'s keywords."""
    return paper(**{"drag_k": TENNIS_BALL_K, **overrides})


class _Table(NamedTuple):
    # The ball at every control instant k = 0 .. H: components, each (H + 1,).
    p: tuple
    v: tuple


def _accel(v: tuple, g, k) -> tuple:
    speed = jnp.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    return (-k * speed * v[0], -k * speed * v[1], -g - k * speed * v[2])


def _rk4(p: tuple, v: tuple, h: float, g, k):
    """One classic RK4 step of dp/dt = v, dv/dt = a(v) (a does not depend on p)."""

    def add(a, b, c):
        return tuple(a[i] + c * b[i] for i in range(3))

    a1 = _accel(v, g, k)
    v2 = add(v, a1, 0.5 * h)
    a2 = _accel(v2, g, k)
    v3 = add(v, a2, 0.5 * h)
    a3 = _accel(v3, g, k)
    v4 = add(v, a3, h)
    a4 = _accel(v4, g, k)
    p_new = tuple(p[i] + h / 6.0 * (v[i] + 2.0 * v2[i] + 2.0 * v3[i] + v4[i]) for i in range(3))
    v_new = tuple(v[i] + h / 6.0 * (a1[i] + 2.0 * a2[i] + 2.0 * a3[i] + a4[i]) for i in range(3))
    return p_new, v_new


def drag_table(p0, v0, params: Params, static: StaticConfig) -> _Table:
    """The dragged flight at every control instant, RK4 with ``static.drag_substeps`` sub-steps per dt.

    Args:
      p0, v0: (3,) release state, m and m/s.

    Returns:
      the ball's position (m) and velocity (m/s) at t = k dt, k = 0 .. H:
      (x, y, z) tuples of (H + 1,) arrays.
    """
    n_sub = static.drag_substeps
    h = static.dt / n_sub

    def period(state, _):
        p, v = state
        for _ in range(n_sub):
            p, v = _rk4(p, v, h, params.g, params.drag_k)
        return (p, v), (p, v)

    start = (components(p0), components(v0))
    _, (ps, vs) = jax.lax.scan(period, start, None, length=static.horizon_steps)
    cat = lambda a, b: jnp.concatenate([a[None], b])  # noqa: E731
    return _Table(tuple(cat(start[0][i], ps[i]) for i in range(3)), tuple(cat(start[1][i], vs[i]) for i in range(3)))


def _drag_init(p0, v0, t_ground, params: Params, static: StaticConfig) -> _Table:
    return drag_table(p0, v0, params, static)


def _drag_at(s: _Table, k, params: Params, static: StaticConfig):
    i = jnp.clip(k, 0, static.horizon_steps)
    return tuple(jnp.take(c, i) for c in s.p), tuple(jnp.take(c, i) for c in s.v)


def _drag_landing(s: _Table, params: Params, static: StaticConfig):
    z = s.p[2]
    below = z < 0
    # The first instant below the ground; none within the horizon lands "at" H dt.
    k1 = jnp.argmax(below)
    hit = jnp.any(below)
    z0, z1 = z[jnp.maximum(k1 - 1, 0)], z[k1]
    frac = z0 / jnp.where(z0 - z1 > 0, z0 - z1, 1.0)
    t = (jnp.maximum(k1 - 1, 0).astype(z.dtype) + frac) * static.dt
    return jnp.where(hit, t, static.horizon_steps * static.dt)


def _drag_to_path(point, s: _Table, t_land, params: Params, static: StaticConfig):
    # The closest approach of each period's parabola (docs/model.md §11.1) to the fixed point.
    pt = tuple(point[i] for i in range(3))
    d, _ = interval_min_distance_xyz(s.p, s.v, pt, pt, params.g, static.dt)
    t0 = jnp.arange(static.horizon_steps + 1, dtype=d.dtype) * static.dt
    return jnp.min(jnp.where(t0 < t_land, d, jnp.inf))


def _drag_exit(s: _Table, t_land, params: Params, static: StaticConfig):
    # The box of parabola_exit_time at every instant; drag keeps each
    # coordinate monotone as the parabola does (x, y) or falling once below
    # the floor (z), so the box is entered and left once: exit two periods
    # after the last instant inside (docs/model.md §11.1).
    robot = _grown(params).robot
    sh = robot.shoulder
    reach = robot.links[1] + robot.links[2]
    x, y, z = s.p
    inside = (jnp.abs(x - sh[0]) <= reach) & (jnp.abs(y - sh[1]) <= reach) & (z >= sh[2] - reach)
    k = jnp.arange(static.horizon_steps + 1)
    last = jnp.max(jnp.where(inside, k, -2))
    return jnp.minimum(t_land, (last + 2).astype(x.dtype) * static.dt)


#: Quadratic air drag a = -g z - k |v| v (k = ``params.drag_k``), integrated with RK4 (docs/model.md §11.1).
DRAG = BallModel("drag", _drag_init, _drag_at, _drag_landing, _closest, _drag_to_path, _drag_exit)


def exit_time_of(ball: BallModel, p0, v0, t_ground, params: Params, static: StaticConfig):
    """The exit time (s) of one launch (p0, v0 (3,), t_ground s) under the ball model ``ball``."""
    state = ball.init(p0, v0, t_ground, params, static)
    return ball.exit_time(state, ball.landing_time(state, params, static), params, static)


def path_reachable(launches, config) -> np.ndarray:
    """Whether each launch's true path still has a reachable point (docs/model.md §11.1), (n,) bool.

    The ball at 1 ms steps of its flight (ten points per control period on
    the period's parabola, up to the landing time) under ``config.params.drag_k`` (the RK4 flight where it is
    > 0, the parabola otherwise), tested with the arm's reachability. Launches
    are drawn and validated drag-free (§3) and a grid does not redraw the ones
    drag moves out of reach: this counts them.

    Args:
      launches: a :class:`rals_jax.Launches` ((n, 3) p0 m, v0 m/s, (n,) t_ground s).
      config: the configuration (robot, g, drag_k, horizon).
    """
    params, static = config.params, config.static
    ball = DRAG if float(params.drag_k) > 0 else PARABOLA
    p0, v0, tg = (jnp.asarray(a) for a in (launches.p0, launches.v0, launches.t_ground))
    return np.asarray(_reachable_kernel(ball, static)(p0, v0, tg, params))


_SUB = 10


@functools.cache
def _reachable_kernel(ball: BallModel, static: StaticConfig):
    k = jnp.arange(static.horizon_steps + 1, dtype=jnp.int32)

    # Ten points per period on the period's parabola (as the catch check moves the ball): 1 ms apart.
    frac = jnp.arange(_SUB) / _SUB

    def one(p0, v0, tg, params):
        state = ball.init(p0, v0, tg, params, static)
        t_land = ball.landing_time(state, params, static)
        p, v = ball.at(state, k, params, static)
        s = frac[None, :].astype(p[0].dtype) * static.dt
        col = lambda c: jnp.broadcast_to(c, k.shape)[:, None]  # noqa: E731  (the parabola's vx, vy are constants)
        x, y, z = position_xyz(tuple(map(col, p)), tuple(map(col, v)), s, params.g)
        t = k[:, None].astype(x.dtype) * static.dt + s
        return jnp.any(reach_xyz(x, y, z, params.robot) & (t <= t_land))

    return jax.jit(jax.vmap(one, in_axes=(0, 0, 0, None)))


def ball_for(ball: BallModel, drag: bool) -> BallModel:
    """The ball model a run uses: the paper's parabola becomes :data:`DRAG` where ``drag`` (some drag_k > 0)."""
    return DRAG if drag and ball is PARABOLA else ball


__all__ = [
    "DRAG",
    "LIGHT_BALL_K",
    "PARABOLA",
    "TENNIS_BALL_K",
    "BallModel",
    "ball_for",
    "drag_k",
    "drag_table",
    "exit_time_of",
    "parabola_exit_time",
    "path_reachable",
    "tennis_ball",
]
