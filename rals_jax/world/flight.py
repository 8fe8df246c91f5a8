"""The ball model: the true flight of the ball (docs/model.md §3), as a stage.

A :class:`BallModel` answers every question the simulator asks of the true
flight, so a flight other than the paper's parabola (air drag, spin) is a
new value of this type, not an edit of the step:

- ``state(p0, v0, t, params) -> (position, velocity)``: the ball at time t
  after release, (x, y, z) components, m and m/s;
- ``closest_approach(ball_p, ball_v, ee0, ee1, params, dt) -> (distance m,
  s)``: the smallest ball-to-end-effector distance over one control period
  [0, dt] s, the ball starting from (ball_p, ball_v) and the end effector
  moving linearly from ee0 to ee1 (components);
- ``distance_to_path(point (3,), p0 (3,), v0 (3,), t_ground, params) -> m``:
  a point's distance to the whole true path over [0, t_ground];
- ``exit_time(p0 (3,), v0 (3,), t_ground, params) -> s``: a time after which
  the ball can never again be caught (the rollout stops simulating it).

Every function is elementwise in the episode: under ``vmap`` the inputs are
scalars or (3,) arrays of one episode. ``params`` is the traced
:class:`rals_jax.config.Params` (gravity ``params.g`` m/s^2, the robot, the
catch radius).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax.numpy as jnp

from rals_jax.ballistics import distance_to_path, interval_min_distance_xyz, position_xyz, velocity_xyz
from rals_jax.config import Params
from rals_jax.robot.kinematics import reach_window


class BallModel(NamedTuple):
    """The true flight (see the module docstring for each function's contract)."""

    name: str
    state: Callable
    closest_approach: Callable
    distance_to_path: Callable
    exit_time: Callable


def _state(p0, v0, t, params: Params):
    return position_xyz(p0, v0, t, params.g), velocity_xyz(v0, t, params.g)


def _closest(ball_p, ball_v, ee0, ee1, params: Params, dt: float):
    return interval_min_distance_xyz(ball_p, ball_v, ee0, ee1, params.g, dt)


def _to_path(point, p0, v0, t_ground, params: Params):
    return distance_to_path(point, p0, v0, t_ground, params.g)


def parabola_exit_time(p0, v0, t_ground, params: Params):
    """Time after which the ball on its parabola can no longer be caught, s.

    The end effector never leaves the ball of radius l2 + l3 about the
    shoulder, so a ball outside that ball grown by the catch radius (tested
    on its bounding box: x, y slabs and a floor in z, see
    :func:`rals_jax.robot.kinematics.reach_window_xyz`) is out of reach for
    good: x and y move linearly and z only falls once below the floor.
    Capped at t_ground. Arrays (..., 3) -> (...).
    """
    grown = params.replace(
        robot=params.robot.replace(links=params.robot.links + jnp.array([0.0, 0.0, 1.0]) * params.catch_radius)
    )
    _, t_hi = reach_window(p0, v0, grown)
    return jnp.minimum(t_hi, t_ground)


#: The paper's drag-free ball: p(t) = p0 + v0 t - g t^2/2 z, in closed form.
PARABOLA = BallModel("parabola", _state, _closest, _to_path, parabola_exit_time)

__all__ = ["PARABOLA", "BallModel", "parabola_exit_time"]
