"""``simulate``: a batch of episodes of one method, as a one-cell grid through the one chunk runner.

:func:`simulate` plans a grid of one cell (the configuration's own SNR,
vmax and S, the given method) on the given launches, with the given key as
the noise key, and runs it through :meth:`rals_jax.engine.grid.Plan.run`,
the same fixed-shape, sharded runner every grid uses: no batch size
compiles anything new, and a grid cell equals ``simulate`` on that cell.
:func:`trace_episodes` also records every instant (for plots), and
:func:`simulate_episode` runs one episode from its arrays (jittable).

Reference for :func:`simulate`'s arguments and errors:

- launches run in JAX's default float dtype (float32, or float64 under
  ``jax.enable_x64``), cast to it first (:meth:`Launches.cast`: float32
  launches widen exactly in x64 mode, float64 ones round to float32 otherwise).
- predictor: vmapped over episodes. A :class:`Predictor` (from
  :func:`rals_jax.make_predictor`) has traced weights, so another model of the
  same architecture compiles nothing new; a plain pure function is a
  compile-time constant (each new function object compiles the release-state
  kernel anew); a :class:`rals_jax.TrainedModels` gives its model trained at
  ``config``'s SNR, and a fused method then takes its prior variance from the
  models' validation errors (docs/model.md §11.5).
- refused before anything compiles (TypeError, ValueError): key not one PRNG
  key; launches not a :class:`Launches` of (n, 3) / (n,) finite floating
  arrays and integer indices; config not a :class:`Config` or its parameters
  out of range (:func:`rals_jax.config.check_params`); an unknown method; a
  predictor that does not map one (L, 6) input to a (6,) floating state
  (:func:`rals_jax.engine.runner.check_predictor`); a user's stage whose output
  has the wrong structure (:func:`rals_jax.sim.stages.check_program`); launch
  indices outside [0, 2**31 - 1] or a ``t_ground`` that is not the ground time
  of p0, v0 under ``config``'s g
  (:func:`rals_jax.world.launches.check_launch_consistency`); a
  ``release_error`` that is not real numbers broadcastable to (n, 6).
- ValueError after the predictor ran: a non-finite predicted release state
  (:func:`rals_jax.engine.runner.check_release_states`); no outcome is returned.
- ValueError after the run, with a user's stage (not the package's own): a NaN
  in some outcome (a NaN target it returned:
  :func:`rals_jax.sim.stages.check_outcomes_finite`); no outcome is returned. A
  NaN that never reaches the scored fields cannot be seen and is scored as a
  miss (NaN estimates give no reachable target, NaN joint velocities read as
  "no period checked").
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from rals_jax.config import Config, Params, StaticConfig, check_params
from rals_jax.engine.axes import Grid
from rals_jax.engine.checks import check_launches, check_predictor
from rals_jax.engine.chunks import chunk_size
from rals_jax.engine.grid import make_plan, resolve_models
from rals_jax.engine.run_keys import simulate_keys
from rals_jax.estimate.anticipation import Predictor, TrainedModels, make_predictor, warn_snr_mismatch
from rals_jax.sim.episode import Trace, rollout_batch, uniform_cells
from rals_jax.sim.methods import (
    CLASSICAL,
    METHODS,
    PAPER_WORLD,
    Method,
    World,
    as_method,
    check_world,
    resolve_world,
    world_needs,
)
from rals_jax.sim.outcome import OUTCOME_VARS, Outcome, empty_outcomes
from rals_jax.sim.stages import check_outcomes_finite, check_program
from rals_jax.world.launches import Launches, check_key, check_launch_consistency, working_dtype
from rals_jax.world.sensing import flight_draws


def _check_call(key, launches: Launches, config: Config, method, predictor, world):
    """Every argument check of :func:`simulate` and :func:`trace_episodes`, before anything compiles.

    Returns:
      (the Method, the resolved predictor of :func:`rals_jax.engine.grid.resolve_models`, or None).
    """
    check_key(key)
    check_launches(launches)
    if not isinstance(config, Config):
        raise TypeError(f"config must be a rals_jax.Config (from rals_jax.paper), got {type(config).__name__}")
    check_params(config.params, config.static)
    check_world(world)
    if isinstance(method, str) and method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose one of {METHODS} or pass a rals_jax.Method")
    method = as_method(method)
    # A user's stage traced on one episode's abstract inputs: a wrong output structure is refused here.
    check_program(method, world, config, working_dtype())
    if not method.needs_predictor:
        if predictor is not None:
            raise ValueError(
                f"a predictor is only used by a method whose release comes from one (rals), not {method.name!r}"
            )
        check_launch_consistency(launches, config)
        return method, None
    if not isinstance(predictor, TrainedModels) and (predictor is None or not callable(predictor)):
        raise ValueError(
            f"method {method.name!r} needs a predictor: fn((L, 6) noisy samples) -> (6,) release state, "
            "or a rals_jax.TrainedModels"
        )
    snr = float(config.params.snr_db)
    warn_snr_mismatch(predictor, snr, stacklevel=4)  # named at the line that called simulate
    models = resolve_models((method,), (snr,), config, predictor, None)  # a TrainedModels: one at this SNR
    row = models.row(snr)
    # The predictor as the episodes call it (a model per SNR: the one of this SNR), on JAX's default float.
    check_predictor(models.predictor if row is None else make_predictor(models.trained, snr_index=row), config.static)
    check_launch_consistency(launches, config)
    return method, models


def _one_cell(method: Method, n: int) -> Grid:
    return Grid(axes={"method": [method]}, n_launches=n)


def _release_error(release_error, method: Method, n: int):
    if release_error is None:
        return None
    if method.release != "truth":
        raise ValueError("release_error is only used by a method whose release is the truth (oracle)")
    what = f"release_error must be real numbers (m, m/s) broadcastable to ({n}, 6)"
    if isinstance(release_error, (str, bytes)):
        raise TypeError(f"{what}, got {type(release_error).__name__} {release_error!r}")
    try:
        raw = np.asarray(release_error)
    except (TypeError, ValueError):
        raise TypeError(f"{what}, got a ragged {type(release_error).__name__}") from None
    # A complex error would lose its imaginary part in the cast, text fail in it, a bool mean nothing.
    if raw.dtype.kind not in "iuf":
        raise TypeError(f"{what}, got dtype {raw.dtype}")
    release_error = raw.astype(np.float64)
    try:
        release_error = np.broadcast_to(release_error, (n, 6))
    except ValueError:
        raise ValueError(f"release_error must broadcast to ({n}, 6), got shape {release_error.shape}") from None
    if not np.all(np.isfinite(release_error)):
        raise ValueError("release_error must be finite")
    return release_error


def simulate(
    key: jax.Array,
    launches: Launches,
    config: Config,
    method: Method | str = "classical",
    predictor: Predictor | Callable | TrainedModels | None = None,
    release_error=None,
    *,
    world: World | None = None,
    chunk: int | None = None,
) -> Outcome:
    """Simulate a batch of catching episodes, in fixed-shape chunks: one compile serves every batch size.

    Args:
      key: the noise key; same key and launches -> same noise draws per launch index, for every method.
      launches: from :func:`rals_jax.sample_launches`, cast to JAX's default float (module docstring).
      config: configuration (:func:`rals_jax.paper`).
      method: a :class:`rals_jax.Method`, or a preset's name
        (:data:`rals_jax.sim.methods.PRESETS`, docs/model.md §11.7):

        - ``"classical"``: waits for S flight samples, least squares, then moves (the paper's baseline);
        - ``"rals"``: moves from the L-th throw sample on the predictor's release state, least squares after S;
        - ``"oracle"``: the RALS mechanics on the true release state (the ceiling of anticipation);
        - ``"kalman"``: classical with the flight-only Kalman filter (least squares in recursive form);
        - ``"fused"``: the predictor's release state as the prior of a Kalman filter fed every flight sample;
        - ``"fused_time"``: ``fused`` with the time-aware catch point (docs/model.md §11.6).
      predictor: for a method whose release comes from a predictor (rals): (L, 6) noisy throw samples ->
        (6,) release state [p m, v m/s], a :class:`Predictor`, a plain pure function or a
        :class:`rals_jax.TrainedModels` (module docstring: what each compiles).
      release_error: for a method whose release is the truth (oracle), an
        error added to the true release state, broadcastable to (n, 6) (m, m/s).
      world: the ball model and camera (:class:`rals_jax.World`; None is
        :data:`rals_jax.sim.methods.PAPER_WORLD`).
      chunk: episodes per device and chunk (default from the backend,
        :func:`rals_jax.engine.runner.chunk_size`); outcomes do not depend on it.

    Returns:
      :class:`Outcome` with leading axis n.

    Raises:
      TypeError, ValueError: a bad argument, before anything compiles; after the predictor ran, a
        non-finite release state; after the run, a NaN outcome from a user's stage (module docstring).
    """
    world = PAPER_WORLD if world is None else world
    method, models = _check_call(key, launches, config, method, predictor, world)
    if chunk is not None:
        chunk_size(config.static, None, chunk)  # refuses a bad value
    host = launches.to_host()  # one working dtype: JAX's default float (Launches.cast), numpy leaves
    error = _release_error(release_error, method, len(host))
    plan = _plan(key, host, config, method, models, world, error, chunk)
    flat = empty_outcomes(len(host), host.p0.dtype)
    for idx, out in plan.run(plan.order):
        for v in OUTCOME_VARS:
            flat[v][idx] = out[v]
    check_outcomes_finite(flat, host.index, method, world)
    # The result keeps the rollout's dtypes (int32 codes), not the grid's compact storage.
    kinds = {"cause": np.int32, "catch_step": np.int32}
    # device_put, not jnp.asarray: in this jax the latter stages a small program per shape and dtype.
    return Outcome(**{v: jax.device_put(a.astype(kinds.get(v, a.dtype))) for v, a in flat.items()})


def _plan(key, host: Launches, config: Config, method: Method, models, world: World, error=None, chunk=None):
    """The one-cell plan of :func:`simulate` and :func:`trace_episodes`: release states, prior, world, cells.

    ``host``: the launches with numpy leaves in the working dtype (:meth:`Launches.to_host`).
    Keys as :func:`rals_jax.engine.run_keys.simulate_keys`: ``key`` is the noise key.
    """
    keys = simulate_keys(np.asarray(jax.random.key_data(key)))
    return make_plan(
        _one_cell(method, len(host)),
        config,
        keys.run,
        noise_key_data=keys.noise,
        launches=host,
        models=models,
        world=world,
        release_error=error,
        chunk=chunk,
    )


def _trace_kernel(prog, key_data, p0, v0, t_ground, index, est, cells, params, static):
    key = jax.random.wrap_key_data(key_data)
    z_b = jax.vmap(lambda i: flight_draws(key, i, static, prog.world.observer.drops, p0.dtype))(index)
    return rollout_batch(prog, p0, v0, t_ground, z_b, est, cells, params, static, record=True)


_trace_jit = jax.jit(_trace_kernel, static_argnames=("prog", "static"))


def trace_episodes(
    key: jax.Array,
    launches: Launches,
    config: Config,
    method: Method | str = "classical",
    predictor: Predictor | Callable | TrainedModels | None = None,
    *,
    world: World | None = None,
):
    """Like :func:`simulate`, also returning the per-instant :class:`Trace` (for plots; compiles per n).

    Arguments as :func:`simulate` (``world`` None: the paper's).

    Returns:
      (Outcome (n,), Trace (n, K)), K = ``static.n_steps`` control instants.
    """
    world = PAPER_WORLD if world is None else world
    method, models = _check_call(key, launches, config, method, predictor, world)
    # simulate's plan (release states, prior variance, world, cells), recorded in one program in launch order.
    host = launches.to_host()
    plan = _plan(key, host, config, method, models, world)
    p0, v0, t_ground, index, est, cells = plan.inputs(np.arange(len(host)))
    (prog,) = plan.programs
    args = (p0, v0, t_ground, index, est, cells, config.params, config.static)
    out, trace = _trace_jit(prog, jnp.asarray(plan.noise_key_data), *args)
    check_outcomes_finite({v: getattr(out, v) for v in OUTCOME_VARS}, index, method, world)
    return out, trace


def _check_world_fits(world: World, params: Params) -> None:
    """Refuse drag, latency or drops (concrete values) that ``world``'s paper models would ignore."""
    concrete = {}
    for f in ("drag_k", "latency_s", "drop_p"):
        try:
            concrete[f] = float(getattr(params, f))
        except (TypeError, jax.errors.ConcretizationTypeError):
            return  # traced: the caller chose the world knowingly
    want = resolve_world(world, *world_needs(concrete))
    if want != world:
        raise ValueError(
            f"drag_k = {concrete['drag_k']}, latency_s = {concrete['latency_s']}, drop_p = {concrete['drop_p']} "
            f"need world=World({want.ball.name}, {want.observer.name}) here (simulate and evaluate_grid pick it "
            "themselves)"
        )


def _check_episode_shapes(p0, v0, t_ground, z_b, release_est, static: StaticConfig, world: World) -> None:
    """Refuse (static shapes: fine under jit) arrays :func:`simulate_episode` would index out of range.

    JAX clamps an out-of-range index, so a short z_b would silently reuse its
    last row for every later flight sample.
    """
    cols = 3 + world.observer.drops
    want = {
        "p0": (jnp.shape(p0), ((3,),), "(3,) m"),
        "v0": (jnp.shape(v0), ((3,),), "(3,) m/s"),
        "t_ground": (jnp.shape(t_ground), ((),), "() s"),
        "z_b": (
            jnp.shape(z_b),
            ((static.horizon_steps, cols),),
            f"(horizon_steps, 3 + world.observer.drops) = ({static.horizon_steps}, {cols}) unit draws "
            "(rals_jax.world.sensing.flight_draws)",
        ),
        "release_est": (jnp.shape(release_est), ((6,), (12,)), "(6,) m, m/s or (12,) with its variances"),
    }
    for name, (got, shapes, what) in want.items():
        if got not in shapes:
            raise ValueError(f"{name} must have shape {what}, got {got}")


def simulate_episode(
    p0,
    v0,
    t_ground,
    z_b,
    release_est,
    anticipate,
    params: Params,
    static: StaticConfig,
    record: bool = False,
    *,
    method: Method | None = None,
    world: World | None = None,
):
    """One catching episode from its arrays (jittable, vmappable): the batch driver on a batch of one.

    Args:
      p0, v0: (3,) true release state, m, m/s.
      t_ground: () landing time, s.
      z_b: (H, C) unit draws of the flight samples
        (:func:`rals_jax.world.sensing.flight_draws` with ``world.observer.drops``).
      release_est: (6,) release state used before the switch (rals/oracle),
        m, m/s, or (12,) with its variance per component (fused).
      anticipate: () bool, move from the L-th throw sample on release_est.
      params, static: the configuration.
      record: also return the per-instant :class:`Trace` (static).
      method: the stages (default None: the classical preset's; its
        ``release`` is ignored: ``anticipate`` and ``release_est`` say it);
        world: the ball and camera, used as given (default None: the
        paper's; for drag, latency or drops pass ``World(DRAG, LOSSY_CAMERA)``).

    Returns:
      :class:`Outcome` of this episode (scalars), and the trace if recorded.

    Raises:
      ValueError: an array of another shape than the above (z_b must have all
        H rows: JAX would clamp the index and reuse the last one), or drag,
        latency or drops the world's paper models would ignore.
    """
    method = CLASSICAL if method is None else method
    world = PAPER_WORLD if world is None else world
    _check_world_fits(world, params)
    _check_episode_shapes(p0, v0, t_ground, z_b, release_est, static, world)
    one = lambda a: jnp.asarray(a)[None]  # noqa: E731
    p0 = jnp.asarray(p0)
    cells = uniform_cells(1, params, False, p0.dtype).replace(anticipate=one(jnp.asarray(anticipate, bool)))
    out = rollout_batch(
        method.program(world),
        one(p0),
        one(v0),
        one(t_ground),
        one(z_b),
        one(release_est),
        cells,
        params,
        static,
        record=record,
    )
    squeeze = lambda t: jax.tree_util.tree_map(lambda a: a[0], t)  # noqa: E731
    return tuple(squeeze(o) for o in out) if record else squeeze(out)


__all__ = ["Trace", "simulate", "simulate_episode", "trace_episodes"]
