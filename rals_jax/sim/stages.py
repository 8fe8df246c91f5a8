"""Checks of a user's stages, before anything compiles (docs/algorithm.md, "Methods").

Two levels:

- :func:`check_stage_fields`, run when a :class:`rals_jax.Method` or
  :class:`rals_jax.World` is built: every function field of a stage is
  callable and its name is text (``CatchRule("n", None)`` is refused there,
  not deep in a rollout);
- :func:`check_program`, run by :func:`rals_jax.simulate` and
  :func:`rals_jax.trace_episodes` before the rollout compiles: each stage
  that is not one of the package's own is traced once on one episode's
  abstract inputs (``jax.eval_shape``: nothing runs or compiles), and its
  output must have the structure the rollout needs (three components, a
  bool flag, scalars of the working dtype...). A mismatch is a ValueError
  naming the method, the stage and the expected and actual structure,
  rather than a ``lax.cond`` structure error or an IndexError in the loop.

After the run, :func:`check_outcomes_finite` refuses the outcomes of a
method or world with a user's stage when a NaN reached them (a NaN target
makes ``target_error_m`` NaN), as a predictor's non-finite release state is
refused. A NaN that never reaches the scored fields cannot be seen, and
those runs are still scored as ordinary misses: NaN estimates give no
reachable catch point (``bad_prediction``), and NaN joint velocities make
every distance NaN, which the outcome reports as "no period checked"
(``min_distance_m`` -1, never caught).
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from rals_jax.config import Config
from rals_jax.estimate.kalman import FUSED, KALMAN
from rals_jax.estimate.least_squares import LEAST_SQUARES, FlightEstimator, Prior
from rals_jax.robot.catching import NEAREST_REACHABLE, TIME_AWARE, CatchRule, call_catch_rule
from rals_jax.robot.control import SATURATED_JACOBIAN, Controller
from rals_jax.robot.kinematics import arm_kin
from rals_jax.sim.switch import BUILTIN_SWITCHES, SwitchRule
from rals_jax.world.flight import DRAG, PARABOLA, BallModel
from rals_jax.world.sensing import CAMERA, LOSSY_CAMERA, Observer

#: The function fields of each stage type (``delay`` may also be None).
STAGE_FUNCTIONS: dict[type, tuple[str, ...]] = {
    FlightEstimator: ("init", "update", "estimate"),
    SwitchRule: ("select", "may_estimate"),
    CatchRule: ("select",),
    Controller: ("command",),
    BallModel: ("init", "at", "landing_time", "closest_approach", "distance_to_path", "exit_time"),
    Observer: ("init", "observe", "noise_std"),
}

#: The bool fields by which each stage type declares what it needs (checked to be bools when built).
STAGE_NEEDS: dict[type, tuple[str, ...]] = {
    FlightEstimator: ("uses_prior",),
    SwitchRule: ("uses_release",),
    CatchRule: ("uses_joints",),
}

#: The package's own stages: tested elsewhere, so not traced again on every call.
BUILTIN_STAGES = (
    *BUILTIN_SWITCHES,
    LEAST_SQUARES,
    KALMAN,
    FUSED,
    NEAREST_REACHABLE,
    TIME_AWARE,
    SATURATED_JACOBIAN,
    PARABOLA,
    DRAG,
    CAMERA,
    LOSSY_CAMERA,
)


def check_stage_fields(owner: str, field: str, stage: Any, functions: tuple[str, ...]) -> None:
    """Refuse a stage whose ``name`` is not text or one of whose ``functions`` is not callable (TypeError)."""
    kind = type(stage).__name__
    name = stage.name
    if not isinstance(name, str):
        raise TypeError(f"{owner}: {field} ({kind}) name must be text, got {type(name).__name__} {name!r}")
    for f in functions:
        fn = getattr(stage, f)
        if not callable(fn):
            raise TypeError(
                f"{owner}: {field} {kind}({name!r}) field {f!r} must be a function, got {type(fn).__name__} {fn!r}"
            )
    if isinstance(stage, Observer):
        if stage.delay is not None and not callable(stage.delay):
            raise TypeError(f"{owner}: {field} Observer({name!r}) field 'delay' must be None or a function")
        drops = stage.drops
        if isinstance(drops, (bool, np.bool_)) or not isinstance(drops, (int, np.integer)) or drops not in (0, 1):
            raise TypeError(f"{owner}: {field} Observer({name!r}) field 'drops' must be 0 or 1, got {drops!r}")
    for need in STAGE_NEEDS.get(type(stage), ()):
        if not isinstance(getattr(stage, need), (bool, np.bool_)):
            raise TypeError(f"{owner}: {field} {kind}({name!r}) field {need!r} must be a bool")


def check_composition(name: str, release: str, estimator: FlightEstimator, switch: SwitchRule) -> None:
    """Refuse, when a Method is built, stages whose declared needs do not fit together (ValueError).

    A method with a release estimate (``release`` not "none") must pass it
    on: through the switch (``switch.uses_release``) or as the estimator's
    prior (``estimator.uses_prior``). With neither, the estimate (and a
    predictor run to make it) would be silently ignored.
    """
    if release != "none" and not switch.uses_release and not estimator.uses_prior:
        raise ValueError(
            f"Method {name!r}: switch SwitchRule({switch.name!r}) does not use the release estimate "
            f"(uses_release=False) and estimator FlightEstimator({estimator.name!r}) does not read it as its "
            f"prior (uses_prior=False), so release={release!r} would be ignored; pair the switch with an "
            "estimator that uses the prior (e.g. FUSED) or use a switch that reads the release estimate (HARD_SWITCH)"
        )


# --------------------------------------------------------------------------- output structure


def _desc(tree) -> str:
    """A pytree of abstract arrays as text: ``(float32[], float32[])``."""
    try:
        return str(jax.tree_util.tree_map(lambda a: f"{a.dtype}{list(a.shape)}", tree))
    except Exception:  # noqa: BLE001  (a structure we cannot even describe)
        return repr(tree)


def _is(a, kind: str, dtype) -> bool:
    """``a`` is one abstract scalar: ``kind`` "float" (any floating), "float!" (of ``dtype``), "bool" or "int"."""
    if not isinstance(a, jax.ShapeDtypeStruct) or a.shape != ():
        return False
    if kind == "bool":
        return a.dtype == jnp.bool_
    if kind == "int":
        return jnp.issubdtype(a.dtype, jnp.integer)
    if kind == "float!":
        return a.dtype == dtype
    return jnp.issubdtype(a.dtype, jnp.floating)


def _xyz(a, dtype, exact_tuple: bool = False) -> bool:
    """Three floating scalar components; with ``exact_tuple`` a tuple of ``dtype`` scalars (what lax.cond pairs).

    Otherwise a list or a (3,) floating array is also three components (the rollout indexes them).
    """
    if exact_tuple:
        return isinstance(a, tuple) and len(a) == 3 and all(_is(c, "float!", dtype) for c in a)
    if isinstance(a, jax.ShapeDtypeStruct) and a.shape == (3,) and jnp.issubdtype(a.dtype, jnp.floating):
        return True
    return isinstance(a, (tuple, list)) and len(a) == 3 and all(_is(c, "float", dtype) for c in a)


class _Stage:
    """One stage of one method: traces its functions and names it in every message."""

    def __init__(self, owner: str, field: str, stage, dtype):
        self.label = f"{owner}: {field} {type(stage).__name__}({stage.name!r})"
        self.stage, self.dtype = stage, np.dtype(dtype)

    def run(self, fn: str, *args):
        f = call_catch_rule if fn == "select" and isinstance(self.stage, CatchRule) else getattr(self.stage, fn)
        try:
            return _eval(f, *args)
        except Exception as e:  # any failure: report it as the stage's, with what it was given
            raise ValueError(
                f"{self.label}.{fn} fails on one episode's abstract inputs (scalars of {self.dtype}): "
                f"{type(e).__name__}: {e}"
            ) from e

    def expect(self, fn: str, ok: bool, want: str, got) -> None:
        if not ok:
            raise ValueError(f"{self.label}.{fn} must return {want} (one episode's scalars), got {_desc(got)}")


class _Const:
    """An argument passed as it is (static, dt, a stage), not abstracted by ``jax.eval_shape``."""

    def __init__(self, value):
        self.value = value


def _eval(f, *args):
    """``jax.eval_shape(f, *args)`` with the :class:`_Const` arguments bound as they are."""
    dyn = [i for i, a in enumerate(args) if not isinstance(a, _Const)]

    def call(*values):
        full = [a.value if isinstance(a, _Const) else a for a in args]
        for i, v in zip(dyn, values, strict=True):
            full[i] = v
        return f(*full)

    return jax.eval_shape(call, *(args[i] for i in dyn))


def _scalar(dtype, shape=()):
    return jax.ShapeDtypeStruct(shape, dtype)


def _builtin(stage) -> bool:
    return any(stage is x or stage == x for x in BUILTIN_STAGES)


class _Abstract(NamedTuple):
    """One episode's abstract inputs of the checks (scalars of the run's working float)."""

    params: Any
    static: _Const
    dt: _Const
    dtype: np.dtype
    f: jax.ShapeDtypeStruct
    i32: jax.ShapeDtypeStruct
    b: jax.ShapeDtypeStruct
    xyz: tuple
    vec: jax.ShapeDtypeStruct


def _abstract(config: Config, dtype) -> _Abstract:
    dtype = np.dtype(dtype)
    f = _scalar(dtype)
    return _Abstract(
        params=config.params,
        static=_Const(config.static),
        dt=_Const(config.static.dt),
        dtype=dtype,
        f=f,
        i32=_scalar(jnp.int32),
        b=_scalar(jnp.bool_),
        xyz=(f, f, f),
        vec=_scalar(dtype, (3,)),
    )


def _check_ball(ball, a: _Abstract):
    """Trace a user's ball model; returns (abstract flight state, abstract landing time)."""
    params, static, dtype, f, i32, xyz = a.params, a.static, a.dtype, a.f, a.i32, a.xyz
    s = _Stage("World", "ball", ball, dtype)
    state = s.run("init", a.vec, a.vec, f, params, static)
    pv = s.run("at", state, i32, params, static)
    s.expect(
        "at",
        isinstance(pv, (tuple, list)) and len(pv) == 2 and _xyz(pv[0], dtype) and _xyz(pv[1], dtype),
        "(position (x, y, z), velocity (x, y, z)) floating components",
        pv,
    )
    t_land = s.run("landing_time", state, params, static)
    s.expect("landing_time", _is(t_land, "float", dtype), "a floating scalar (s)", t_land)
    ca = s.run("closest_approach", xyz, xyz, xyz, xyz, params, a.dt)
    s.expect(
        "closest_approach",
        isinstance(ca, (tuple, list)) and len(ca) == 2 and all(_is(c, "float", dtype) for c in ca),
        "(distance m, s) floating scalars",
        ca,
    )
    d = s.run("distance_to_path", a.vec, state, t_land, params, static)
    s.expect("distance_to_path", _is(d, "float", dtype), "a floating scalar (m)", d)
    te = s.run("exit_time", state, t_land, params, static)
    s.expect("exit_time", _is(te, "float", dtype), "a floating scalar (s)", te)
    return state, t_land


def _check_observer(obs, ball, state, t_land, a: _Abstract) -> None:
    params, static, dtype, f = a.params, a.static, a.dtype, a.f
    s = _Stage("World", "observer", obs, dtype)
    if state is None:
        state = _eval(ball.init, a.vec, a.vec, f, params, static)
        t_land = _eval(ball.landing_time, state, params, static)
    ostate = s.run("init", _Const(ball), state, t_land, params, static)
    z = tuple(f for _ in range(3 + obs.drops))
    ys = s.run("observe", ostate, a.xyz, z, a.i32, params)
    s.expect(
        "observe",
        isinstance(ys, (tuple, list)) and len(ys) == 2 and _xyz(ys[0], dtype) and _is(ys[1], "bool", dtype),
        "(y (x, y, z) floating components, seen bool)",
        ys,
    )
    sd = s.run("noise_std", ostate)
    s.expect("noise_std", _xyz(sd, dtype), "(x, y, z) floating components (m)", sd)
    if obs.delay is not None:
        d = s.run("delay", ostate, params, static)
        s.expect("delay", _is(d, "int", dtype), "an integer scalar (samples)", d)


def _check_estimator(owner: str, est, a: _Abstract):
    """Trace a user's flight estimator; returns its abstract ``(p0, v0, ok)``."""
    params, static, dtype, xyz = a.params, a.static, a.dtype, a.xyz
    s = _Stage(owner, "estimator", est, dtype)
    prior = Prior(p=xyz, v=xyz, var_p=xyz, var_v=xyz, sigma=xyz)
    st = s.run("init", prior, params, static)
    new = s.run("update", st, a.i32, xyz, params, static)
    same = jax.tree_util.tree_structure(new) == jax.tree_util.tree_structure(st) and all(
        (x.shape, x.dtype) == (c.shape, c.dtype)
        for x, c in zip(jax.tree_util.tree_leaves(new), jax.tree_util.tree_leaves(st), strict=True)
    )
    s.expect("update", same, f"a state of init's structure, shapes and dtypes {_desc(st)}", new)
    flight = s.run("estimate", st, a.i32, params, static)
    _expect_state(s, "estimate", flight, dtype, "(p0 (x, y, z), v0 (x, y, z) floating components, ok bool)")
    return flight


def _expect_state(s, fn: str, out, dtype, want: str) -> None:
    """``out`` must be (p, v, flag): two (x, y, z) floating triples and a bool (an estimate, a selection)."""
    ok = isinstance(out, (tuple, list)) and len(out) == 3
    ok = ok and _xyz(out[0], dtype) and _xyz(out[1], dtype) and _is(out[2], "bool", dtype)
    s.expect(fn, ok, want, out)


def _check_switch(owner: str, sw, flight, a: _Abstract) -> None:
    dtype, xyz, b = a.dtype, a.xyz, a.b
    s = _Stage(owner, "switch", sw, dtype)
    sel = s.run("select", flight, (xyz, xyz), b, a.i32, a.params)
    _expect_state(s, "select", sel, dtype, "(p (x, y, z), v (x, y, z) floating components, has bool)")
    may = s.run("may_estimate", b, a.i32, a.params)
    s.expect("may_estimate", _is(may, "bool", dtype), "a bool scalar", may)


def _check_catch_rule(owner: str, rule, a: _Abstract) -> None:
    dtype, xyz = a.dtype, a.xyz
    s = _Stage(owner, "catch_rule", rule, dtype)
    out = s.run("select", _Const(rule), xyz, xyz, a.i32, xyz, a.params, a.static, xyz)
    # lax.cond pairs it with the "no search" branch (the end effector, a tuple, and a bool).
    s.expect(
        "select",
        isinstance(out, tuple)
        and len(out) == 2
        and _xyz(out[0], dtype, exact_tuple=True)
        and _is(out[1], "bool", dtype),
        f"a tuple (target: a tuple of 3 {dtype} scalars (x, y, z) m, found: a bool scalar)",
        out,
    )


def _check_controller(owner: str, ctl, a: _Abstract) -> None:
    s = _Stage(owner, "controller", ctl, a.dtype)
    kin = jax.eval_shape(lambda qq, robot: arm_kin(qq, robot), a.xyz, a.params.robot)
    qd = s.run("command", kin, a.xyz, a.b, a.params, a.dt)
    s.expect("command", _xyz(qd, a.dtype), "3 joint velocities (q1, q2, q3), floating scalars, rad/s", qd)


def check_may_estimate(method, config: Config, dtype) -> None:
    """Refuse a switch whose ``may_estimate`` is False where ``select`` has an estimate (ValueError).

    ``may_estimate`` lets the rollout skip the catch-point search for a
    whole batch, so a False where ``has`` is True would silently drop that
    episode's target. It is checked (not trusted) for a method with a user's
    switch or estimator, on one noise-free flight with every sample
    received (one small compiled scan), at every instant of the horizon, with the method's own
    release kind (no prior, an exact one for "truth", a finite one for
    "predictor"). A necessary check, not a proof: another flight may still
    reach a state this one does not.
    """
    est, sw = method.estimator, method.switch
    static = config.static
    ks = np.arange(static.first_step, static.horizon_steps, dtype=np.int32)
    broken = np.asarray(_broken_promise(est, sw, method.release, static, np.dtype(dtype).name)(config.params, ks))
    if broken.any():
        k = int(ks[np.flatnonzero(broken)[0]])
        raise ValueError(
            f"Method {method.name!r}: switch SwitchRule({sw.name!r}).may_estimate is False at instant {k} "
            f"where its select has an estimate (from estimator FlightEstimator({est.name!r}), release="
            f"{method.release!r}); the rollout would skip the catch-point search there. may_estimate must be "
            "True whenever select's has can be"
        )


@functools.cache
def _broken_promise(est, sw, release: str, static, dtype: str):
    """``fn(params, ks (K,)) -> (K,) bool``: select has an estimate and may_estimate is False, per instant."""

    def run(params, ks):
        c = lambda x: jnp.asarray(x, dtype)  # noqa: E731
        p0, v0 = (c(0.0), c(0.0), c(1.5)), (c(1.0), c(0.5), c(3.0))
        var = c({"none": np.inf, "truth": 0.0, "predictor": 1e-2}[release])
        anticipate = jnp.asarray(release != "none")
        prior = Prior(p=p0, v=v0, var_p=(var,) * 3, var_v=(var,) * 3, sigma=(c(1e-2),) * 3)

        def body(state, k):
            t = k.astype(dtype) * static.dt
            y = tuple(p0[i] + v0[i] * t - (0.5 * params.g * t * t if i == 2 else 0.0) for i in range(3))
            fresh = est.update(state, k, y, params, static)
            state = jax.tree_util.tree_map(lambda a, b: jnp.where(k >= 1, a, b), fresh, state)
            has = sw.select(est.estimate(state, k, params, static), (p0, v0), anticipate, k, params)[2]
            return state, has & ~sw.may_estimate(anticipate, k, params)

        return jax.lax.scan(body, est.init(prior, params, static), ks)[1]

    return jax.jit(run)


def check_program(method, world, config: Config, dtype) -> None:
    """Refuse, before the rollout compiles, a user's stage whose output does not fit the rollout.

    Each stage of ``method`` and ``world`` that is not one of
    :data:`BUILTIN_STAGES` is traced with ``jax.eval_shape`` on one
    episode's abstract inputs (scalars of ``dtype``, the run's working
    float), in the order of the control loop, and its outputs are checked
    against the stage's contract (the docstrings of
    :class:`~rals_jax.world.flight.BallModel`,
    :class:`~rals_jax.world.sensing.Observer`,
    :class:`~rals_jax.estimate.least_squares.FlightEstimator`,
    :class:`~rals_jax.sim.switch.SwitchRule`,
    :class:`~rals_jax.robot.catching.CatchRule`,
    :class:`~rals_jax.robot.control.Controller`). With a user's switch or
    estimator, :func:`check_may_estimate` then checks the switch's promise.

    Raises:
      ValueError: a stage fails on those inputs, or returns another structure,
        shape or dtype; the message names the method, the stage and both structures.
    """
    a = _abstract(config, dtype)
    owner = f"Method {method.name!r}"
    state = t_land = None
    if not _builtin(world.ball):
        state, t_land = _check_ball(world.ball, a)
    if not _builtin(world.observer):
        _check_observer(world.observer, world.ball, state, t_land, a)
    flight = ((a.f,) * 3, (a.f,) * 3, a.b)
    if not _builtin(method.estimator):
        flight = _check_estimator(owner, method.estimator, a)
    if not _builtin(method.switch):
        _check_switch(owner, method.switch, flight, a)
    if not _builtin(method.catch_rule):
        _check_catch_rule(owner, method.catch_rule, a)
    if not _builtin(method.controller):
        _check_controller(owner, method.controller, a)
    if not (_builtin(method.estimator) and _builtin(method.switch)):
        check_may_estimate(method, config, a.dtype)


def user_stages(method, world) -> list[str]:
    """The stages of ``method`` and ``world`` that are not the package's own, as ``"field Kind('name')"``."""
    stages = {
        "ball": world.ball,
        "observer": world.observer,
        "estimator": method.estimator,
        "switch": method.switch,
        "catch_rule": method.catch_rule,
        "controller": method.controller,
    }
    return [f"{field} {type(s).__name__}({s.name!r})" for field, s in stages.items() if not _builtin(s)]


#: The floating outcome fields a NaN of a stage reaches (distances and times).
_FLOAT_OUTCOMES = ("catch_time_s", "min_distance_m", "start_time_s", "target_error_m")


def check_outcomes_finite(outcomes, index, method, world) -> None:
    """Refuse outcomes with a NaN when ``method`` or ``world`` has a user's stage (see the module docstring).

    Args:
      outcomes: {field: (n,) array} (an :class:`~rals_jax.sim.outcome.Outcome`'s fields).
      index: (n,) stable launch indices, the first bad one named.

    Raises:
      ValueError: naming the user's stages, the count and the first launch.
    """
    users = user_stages(method, world)
    if not users:
        return
    bad = np.zeros(np.shape(index), bool)
    for f in _FLOAT_OUTCOMES:
        bad |= np.isnan(np.asarray(outcomes[f], np.float64))
    if bad.any():
        first = int(np.asarray(index)[np.flatnonzero(bad)[0]])
        raise ValueError(
            f"Method {method.name!r}: a NaN from a user's stage ({', '.join(users)}) reached the outcome of "
            f"{int(bad.sum())} of {bad.size} episodes (first: launch index {first}); a NaN target "
            "would be scored as an ordinary miss, so no outcome is returned"
        )


__all__ = [
    "BUILTIN_STAGES",
    "STAGE_FUNCTIONS",
    "STAGE_NEEDS",
    "check_composition",
    "check_may_estimate",
    "check_outcomes_finite",
    "check_program",
    "check_stage_fields",
    "user_stages",
]
