"""A method is a value: a frozen composition of stages (docs/algorithm.md, "Methods").

A :class:`Method` says where the release estimate comes from before the
switch (``release``: none, the predictor, or the truth) and which stages run
at every control instant: the flight estimator
(:class:`rals_jax.estimate.least_squares.FlightEstimator`), the switch rule
(:class:`SwitchRule`: which estimate is in use), the catch-point rule
(:class:`rals_jax.robot.catching.CatchRule`) and the controller
(:class:`rals_jax.robot.control.Controller`). The world the methods are
compared in (the ball model and the camera) is a :class:`World`, shared by
every method of a grid so that cells stay paired.

``"classical"``, ``"rals"`` and ``"oracle"`` are presets (:data:`PRESETS`);
everywhere a method is taken, its name works too. The stages of a method
and the world form its :class:`Program`: the static part of one compiled
rollout. Methods that differ only in ``release`` (the three presets) share
one program, hence one compile; a method with another stage compiles its own.

A user's method needs no edit of the package::

    def earliest(p, v, k, ee, params, static): ...  # a catch rule
    mine = Method("mine", catch_rule=CatchRule("earliest", earliest))
    rals_jax.simulate(key, launches, cfg, mine)
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from rals_jax.estimate.kalman import FUSED, KALMAN
from rals_jax.estimate.least_squares import LEAST_SQUARES, FlightEstimator
from rals_jax.robot.catching import NEAREST_REACHABLE, TIME_AWARE, CatchRule
from rals_jax.robot.control import SATURATED_JACOBIAN, Controller
from rals_jax.sim.stages import STAGE_FUNCTIONS, check_composition, check_stage_fields
from rals_jax.sim.switch import HARD_SWITCH, NO_SWITCH, SwitchRule, switch_instant
from rals_jax.world.flight import PARABOLA, BallModel, ball_for
from rals_jax.world.sensing import CAMERA, Observer, observer_for

#: Where a method's release estimate comes from before the switch.
RELEASE_SOURCES = ("none", "predictor", "truth")


@dataclasses.dataclass(frozen=True)
class World:
    """The world methods are evaluated in: the true flight and the camera (static stages).

    Checked when built: ``ball`` a :class:`~rals_jax.world.flight.BallModel`
    and ``observer`` an :class:`~rals_jax.world.sensing.Observer`, each
    with a text name and callable functions (TypeError otherwise); their
    outputs are checked before a run compiles (:func:`rals_jax.sim.stages.check_program`).
    """

    ball: BallModel = PARABOLA
    observer: Observer = CAMERA

    def __post_init__(self) -> None:
        if not isinstance(self.ball, BallModel) or not isinstance(self.observer, Observer):
            raise TypeError(
                "World.ball must be a rals_jax.world.flight.BallModel and World.observer a sensing.Observer, "
                f"got {type(self.ball).__name__} and {type(self.observer).__name__}"
            )
        check_stage_fields("World", "ball", self.ball, STAGE_FUNCTIONS[BallModel])
        check_stage_fields("World", "observer", self.observer, STAGE_FUNCTIONS[Observer])


#: The paper's world: a drag-free ball seen by a noisy camera that never drops a frame.
PAPER_WORLD = World()


def resolve_world(world: World, drag: bool, lossy: bool) -> World:
    """The world a run uses: the paper's parabola and camera give way to the drag model and the lossy camera.

    ``drag``: some episode of the run has ``drag_k`` > 0; ``lossy``: some has
    ``latency_s`` > 0 or ``drop_p`` > 0 (docs/model.md §11). The models the
    user chose otherwise are kept. Every episode of a run then goes through
    the same models (a drag sweep's k = 0 cells integrate the parabola with
    RK4: equal to the closed form to rounding, which flips a borderline
    catch now and then), so the cells stay paired.
    """
    return World(ball=ball_for(world.ball, drag), observer=observer_for(world.observer, lossy))


def world_needs(values: dict) -> tuple[bool, bool]:
    """(drag, lossy) of a run from its per-episode values {field path: array}."""
    pos = lambda f: f in values and bool(np.any(np.asarray(values[f]) > 0))  # noqa: E731
    return pos("drag_k"), pos("latency_s") or pos("drop_p")


class Program(NamedTuple):
    """The static stages of one compiled rollout (hashable: a jit static argument)."""

    world: World
    estimator: FlightEstimator
    switch: SwitchRule
    catch_rule: CatchRule
    controller: Controller


@dataclasses.dataclass(frozen=True)
class Method:
    """A catching method: where its release estimate comes from, and its stages.

    Attributes:
      name: the method's name (a grid's ``method`` coordinate; unique in a grid).
      release: "none" (no estimate before the switch: classical), "predictor"
        (a trained predictor's estimate from the throw: rals) or "truth"
        (the true release state: oracle).
      estimator: the flight estimator.
      switch: which estimate is in use at each instant.
      catch_rule: the catch-point rule.
      controller: the joint-velocity controller.

    Checked when built: each stage of its type, with a text name and
    callable functions (TypeError otherwise). Before a run compiles,
    :func:`rals_jax.simulate` traces the stages that are not the package's
    own on one episode's abstract inputs and refuses an output of the wrong
    structure (:func:`rals_jax.sim.stages.check_program`); after the run, an
    outcome a user's NaN reached is refused, while NaN estimates or joint
    velocities that never reach the scored fields are ordinary misses
    (:func:`rals_jax.sim.stages.check_outcomes_finite`).
    """

    name: str
    release: str = "none"
    estimator: FlightEstimator = LEAST_SQUARES
    switch: SwitchRule = HARD_SWITCH
    catch_rule: CatchRule = NEAREST_REACHABLE
    controller: Controller = SATURATED_JACOBIAN

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise TypeError(f"Method name must be a non-empty string, got {self.name!r}")
        if self.release not in RELEASE_SOURCES:
            raise ValueError(f"Method {self.name!r}: release must be one of {RELEASE_SOURCES}, got {self.release!r}")
        for field, cls in (
            ("estimator", FlightEstimator),
            ("switch", SwitchRule),
            ("catch_rule", CatchRule),
            ("controller", Controller),
        ):
            if not isinstance(getattr(self, field), cls):
                raise TypeError(
                    f"Method {self.name!r}: {field} must be a {cls.__module__}.{cls.__name__}, "
                    f"got {type(getattr(self, field)).__name__}"
                )
            check_stage_fields(f"Method {self.name!r}", field, getattr(self, field), STAGE_FUNCTIONS[cls])
        check_composition(self.name, self.release, self.estimator, self.switch)

    @property
    def anticipates(self) -> bool:
        """It moves on a release estimate before the switch (rals, oracle)."""
        return self.release != "none"

    @property
    def needs_predictor(self) -> bool:
        return self.release == "predictor"

    @property
    def needs_prior_variance(self) -> bool:
        """Its estimator starts from the predictor's estimate with a variance (the fused estimator)."""
        return self.needs_predictor and bool(self.estimator.uses_prior)

    def program(self, world: World = PAPER_WORLD) -> Program:
        """The static stages this method runs in ``world``."""
        return Program(world, self.estimator, self.switch, self.catch_rule, self.controller)


CLASSICAL = Method("classical", release="none")
RALS = Method("rals", release="predictor")
ORACLE = Method("oracle", release="truth")
#: The classical method with the flight-only Kalman filter (least squares in recursive form, docs/model.md §11.5).
KALMAN_CLASSICAL = Method("kalman", release="none", estimator=KALMAN)
#: The predictor's release state as the prior of a filter updated with every flight sample: no switch.
FUSED_RALS = Method("fused", release="predictor", estimator=FUSED, switch=NO_SWITCH)
#: ``fused`` with the time-aware catch point (docs/model.md §11.6).
FUSED_TIME = Method("fused_time", release="predictor", estimator=FUSED, switch=NO_SWITCH, catch_rule=TIME_AWARE)
#: The named presets; every call that takes a method accepts these names (docs/model.md §11.7).
PRESETS: dict[str, Method] = {m.name: m for m in (CLASSICAL, RALS, ORACLE, KALMAN_CLASSICAL, FUSED_RALS, FUSED_TIME)}
#: The preset names: the paper's three, then those of docs/model.md §11.7.
METHODS = tuple(PRESETS)
#: The paper's methods, in its order.
PAPER_METHODS = ("classical", "rals", "oracle")


def as_method(method: Method | str) -> Method:
    """A :class:`Method` from itself or a preset's name.

    Raises:
      TypeError: neither a Method nor a string.
      ValueError: an unknown name.
    """
    if isinstance(method, Method):
        return method
    if not isinstance(method, str):
        raise TypeError(f"method must be a rals_jax.Method or one of {METHODS}, got {type(method).__name__} {method!r}")
    if method not in PRESETS:
        raise ValueError(f"unknown method {method!r}; choose one of {METHODS} or pass a rals_jax.Method")
    return PRESETS[method]


def check_world(world: World) -> World:
    """``world`` if it is a :class:`World` of a BallModel and an Observer, else a TypeError."""
    if not isinstance(world, World):
        raise TypeError(f"world must be a rals_jax.World, got {type(world).__name__}")
    if not isinstance(world.ball, BallModel) or not isinstance(world.observer, Observer):
        raise TypeError("World.ball must be a rals_jax.world.flight.BallModel and World.observer a sensing.Observer")
    return world


__all__ = [
    "CLASSICAL",
    "FUSED_RALS",
    "FUSED_TIME",
    "KALMAN_CLASSICAL",
    "PAPER_METHODS",
    "HARD_SWITCH",
    "NO_SWITCH",
    "METHODS",
    "ORACLE",
    "PAPER_WORLD",
    "PRESETS",
    "RALS",
    "RELEASE_SOURCES",
    "Method",
    "Program",
    "SwitchRule",
    "World",
    "as_method",
    "check_world",
    "resolve_world",
    "world_needs",
    "switch_instant",
]
