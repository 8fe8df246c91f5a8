"""The grid engine (docs/model.md §10): any axes x launches in one batched call.

Every episode of a grid is one (cell, launch) pair. A cell is a method and a
value of every swept parameter (:class:`rals_jax.engine.axes.Grid`). All
episodes of the methods that share a :class:`~rals_jax.sim.methods.Program`
(the three presets share one) run through one compiled program
(:func:`rals_jax.engine.runner.sharded_core`): the swept values and whether
the method anticipates are per-episode traced inputs, so a grid of any
size compiles once per program for a given set of swept fields. The
launches and the unit noise draws are the same in every cell (common
random numbers: the noise of an episode comes from its launch index), so
cells are paired and their differences are not noise.

Episodes run in chunks of ``static.chunk`` episodes per device, ordered by
the time their ball leaves reach (each chunk's loop stops early), through
the one chunk runner (:func:`rals_jax.engine.runner.run_chunks`), which is
also what :func:`rals_jax.simulate` runs: a one-cell grid. An episode's
outcome depends only on (key, launch index, cell), so neither chunking nor
device count change it.

Reference for :func:`evaluate_grid`:

- Keys (:mod:`rals_jax.keys`, :mod:`rals_jax.engine.run_keys`): the launches
  are ``sample_launches(fold_in(key, GRID_LAUNCHES = 0), n_launches)``
  (evaluation stream), the noise draws come from ``fold_in(key, GRID_NOISE = 1)``.
- ``out_dir``: a resumable sweep (:mod:`rals_jax.engine.store`). Finished
  chunks go to ``out_dir/chunks``, the result to ``out_dir/results.nc``; a
  rerun continues where it stopped (with any ``chunk`` or ``static.chunk``).
  Chunk files and results.nc carry checksums: a damaged chunk is recomputed,
  a damaged results.nc refused.
- Several processes (:func:`rals_jax.init_processes`): every process calls
  :func:`evaluate_grid` with the same arguments. The episodes still to run
  are split among the processes in blocks of ``static.chunk`` (round robin
  over the run order), each runs its share on its own local devices, and
  every process returns the whole result (gathered with
  ``multihost_utils.process_allgather``). With ``out_dir`` on a shared
  filesystem each process writes its own chunk files and process 0 the
  manifest and results.nc; if a process dies the others stop at the next
  collective, and a rerun (with any number of processes) resumes from the
  chunk files, which are only ever whole.
- Errors: ``TypeError`` or ``ValueError`` before anything compiles, for bad
  arguments: axis values out of paper()'s ranges, a grid of more than
  :data:`~rals_jax.engine.axes.MAX_GRID_EPISODES` episodes, devices that are
  not jax devices, a results directory of another sweep or with an edited
  manifest.
- The result: an ``xarray.Dataset`` with one dim per grid axis (named by
  it, units in its attributes; the ``method`` axis is the dim
  ``method_name``, since ``sel(method=...)`` is xarray's inexact-selection
  keyword: select with ``ds.sel(method_name="rals")``), then ``launch``:
  per-episode :data:`~rals_jax.sim.outcome.OUTCOME_VARS`, the launch
  variables p0, v0 (m, m/s) and t_ground (s), and the grid, methods, world,
  configuration, key and package version as attributes. Reduce it with
  :func:`rals_jax.engine.results.summarize` and
  :func:`rals_jax.engine.results.paired_split`.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import os
import warnings
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from rals_jax.config import Config, check_params, check_seed, get_path, is_real_number
from rals_jax.distributed import sync
from rals_jax.engine.axes import (
    GRID_AXES,
    MAX_GRID_EPISODES,
    METHOD_DIM,
    Grid,
    axis_unit,
    cell_value,
    dim_name,
    field_of,
    launch_axes,
    with_value,
)
from rals_jax.engine.run_keys import calibration_noise, grid_keys
from rals_jax.engine.runner import (
    check_launches,
    chunk_size,
    devices_or_local,
    exit_times,
    release_states,
    run_chunks,
)
from rals_jax.engine.store import SweepDir, check_dir_entries, check_sweep_dir, sweep_config_hash
from rals_jax.estimate.anticipation import TrainedModels, as_predictor, make_predictor, warn_snr_mismatch
from rals_jax.sim.episode import BASE_PATHS, Cells
from rals_jax.sim.methods import PAPER_WORLD, PRESETS, Method, World, check_world, resolve_world, world_needs
from rals_jax.sim.outcome import OUTCOME_VARS, empty_outcomes, netcdf_attrs
from rals_jax.sim.stages import check_outcomes_finite, check_program
from rals_jax.world.launches import (
    EVAL_STREAM,
    Launches,
    check_key,
    check_launch_consistency,
    sample_launches,
    working_dtype,
)

#: The fields the predictor's release estimates depend on (the throw's noise and shape): cells that agree
#: on them share release states.
RELEASE_FIELDS = ("snr_db", "noise_pos_m", "noise_vel_m_s", "throw_var")


# --------------------------------------------------------------------------- models


@dataclasses.dataclass(frozen=True)
class _Predictors:
    """The predictor of a grid's predictor cells and how a cell's SNR picks its model."""

    predictor: Any  # a Predictor
    trained: TrainedModels | None  # when models= was a TrainedModels
    fixed_row: int | None  # model_snr_db's model, if given

    def row(self, snr_db: float) -> int | None:
        """The model (row of the TrainedModels) a cell at this SNR uses; None for a single model or a function."""
        if self.trained is None or len(self.trained.snr_db) == 1:
            return None
        return self.fixed_row if self.fixed_row is not None else self.trained.snr_index(snr_db)

    def stored_variance(self, model_row: int | None, config: Config, drawn_launches: bool) -> np.ndarray | None:
        """The prior variance stored with the model of ``model_row``, (6,), where it describes the cell's throws.

        The models' validation residuals (:meth:`TrainedModels.residual_variance`)
        measure the net on the throws it was trained on. They are the cell's
        prior when the cell's throws are those: the model's training SNR, the
        training configuration's sensor noise (its levels, kind and mode),
        throw variability and launch box. Elsewhere (a model used away from
        its SNR, another variability, a swept launch axis), for a predictor
        function, or for models that carry no variance: None, and the prior
        is measured on calibration launches (docs/model.md §11.5).
        """
        t = self.trained
        var = None if t is None else t.residual_variance()
        if var is None or drawn_launches:
            return None
        row = 0 if model_row is None else model_row
        params, trained = config.params, t.config.params
        if any(getattr(config.static, f) != getattr(t.config.static, f) for f in ("noise", "noise_mode")):
            return None
        same = np.isclose(float(params.snr_db), float(t.snr_db[row]), rtol=0.0, atol=1e-6) and all(
            float(getattr(params, f)) == float(getattr(trained, f)) for f in RELEASE_FIELDS if f != "snr_db"
        )
        same = same and all(
            np.array_equal(np.asarray(getattr(params.launch, f.name)), np.asarray(getattr(trained.launch, f.name)))
            for f in dataclasses.fields(params.launch)
        )
        return var[row] if same else None


def resolve_models(methods: Sequence[Method], snrs: Sequence[float], config: Config, models, model_snr_db):
    """The validated predictor for the predictor cells (None when no method needs one)."""
    if not any(m.needs_predictor for m in methods):
        if models is not None and not isinstance(models, TrainedModels) and not callable(models):
            raise TypeError(
                f"models must be a rals_jax.TrainedModels or a predictor function, got {type(models).__name__}"
            )
        return None
    names = [m.name for m in methods if m.needs_predictor]
    if models is None:
        raise ValueError(
            f"the grid has method(s) {names} that need a predictor: pass models= "
            "(a rals_jax.TrainedModels, or a predictor function)"
        )
    if isinstance(models, TrainedModels):
        for f in ("dt", "throw_samples", "memory"):
            if getattr(models.config.static, f) != getattr(config.static, f):
                raise ValueError(
                    f"the models were trained for {f} = {getattr(models.config.static, f)}, "
                    f"the grid's configuration has {f} = {getattr(config.static, f)}"
                )
        if len(models.hidden) != 1:
            raise ValueError(
                f"the models have several hidden widths {np.asarray(models.hidden).tolist()}; "
                "train (or load) one width for a grid"
            )
        fixed = None
        if model_snr_db is not None:
            fixed = models.snr_index(model_snr_db, name="model_snr_db")
        else:
            missing = models.missing_snrs(list(snrs))
            if missing:
                raise ValueError(
                    f"no model trained at SNR {missing} dB (trained: {np.asarray(models.snr_db).tolist()}); "
                    "train them, or pass model_snr_db= to use one model for every cell"
                )
        return _Predictors(make_predictor(models), models, fixed)
    if callable(models):
        if model_snr_db is not None:
            raise ValueError("model_snr_db only applies to a rals_jax.TrainedModels")
        return _Predictors(as_predictor(models), None, None)
    raise TypeError(f"models must be a rals_jax.TrainedModels or a predictor function, got {type(models).__name__}")


def _models_note(models, model_snr_db) -> str:
    if models is None:
        return "none"
    if isinstance(models, TrainedModels):
        fixed = "" if model_snr_db is None else f", fixed model of {model_snr_db} dB"
        return (
            f"{models.model}, hidden {np.asarray(models.hidden).tolist()}, "
            f"trained at {np.asarray(models.snr_db).tolist()} dB{fixed}"
        )
    return f"predictor function {getattr(models, '__name__', type(models).__name__)}"


def key_data_of(key) -> np.ndarray:
    """The raw data of a key given as an int seed (checked: [0, 2**32)) or a scalar typed PRNG key."""
    if is_real_number(key) or isinstance(key, (bool, np.bool_)):
        # Floats, bools and seeds past 32 bits are refused (jax.random.key wraps 2**32 to 0).
        key = jax.random.key(check_seed(key, "seed (key)"))
    # A typed key or a legacy uint32 (2,) PRNGKey, as simulate and sample_launches take them.
    return np.asarray(jax.random.key_data(check_key(key)))


def _method_description(m: Method) -> dict:
    return {
        "name": m.name,
        "release": m.release,
        "stages": [m.estimator.name, m.switch.name, m.catch_rule.name, m.controller.name],
    }


# --------------------------------------------------------------------------- plan


@dataclasses.dataclass
class Plan:
    """Everything a run of episodes needs, on the host: the grid engine's (and simulate's) input.

    Attributes:
      grid, config, world: what is run.
      key_data: the grid's key; seed: the int seed it came from, if any.
      noise_key_data: the key of the episodes' noise draws.
      launches: the (first) launch set, numpy leaves in the working dtype
        ``dtype``; launch_sets: every launch set (one per value of the grid's
        launch axes, else just ``launches``); cell_set: (n_cells,) the set
        each cell uses.
      methods: (n_cells,) the Method of each cell; programs: the distinct
        programs; cell_program: (n_cells,) index into programs.
      cell_values: {Params path: (n_cells, ...) SI array} per-cell traced values.
      cell_row: (n_cells,) row of ``release`` each cell uses.
      release: (rows, n_launch, 6): row 0 the truth, then one per predictor setting.
      release_var: (rows, 6) the variance of each row's estimates (truth 0;
        a predictor row's validation MSE stored with its model, or its mean
        squared residual on the calibration launches, docs/model.md §11.5),
        m^2 and (m/s)^2; None when no method starts from a prior.
      order: (n_episodes,) flat episode ids (cell * n_launch + launch) in run order,
        grouped by program.
      devices, chunk: where and in chunks of how many episodes per device it
        runs (None: the local devices, :func:`rals_jax.engine.runner.chunk_size`'s choice).
    """

    grid: Grid
    config: Config
    world: World
    key_data: np.ndarray
    seed: int | None
    noise_key_data: np.ndarray
    launches: Launches
    methods: tuple
    programs: tuple
    cell_program: np.ndarray
    cell_values: dict
    cell_row: np.ndarray
    release: np.ndarray
    order: np.ndarray
    dtype: Any
    devices: tuple | None = None
    chunk: int | None = None
    launch_sets: tuple = ()
    cell_set: np.ndarray | None = None
    release_var: np.ndarray | None = None

    def fingerprint(self) -> str:
        """Hash of what determines the outcomes (grid, methods, world, config, key, launches, release states).

        The configuration's ``static.chunk`` is left out: outcomes do not
        depend on it, so a results directory resumes with another chunk size
        (:func:`rals_jax.engine.store.sweep_config_hash`).
        """
        return self._fingerprint

    @functools.cached_property
    def _fingerprint(self) -> str:
        # Hashed once: the store, the result's attributes and the multi-process check all ask for it.
        return self._hash(sweep_config_hash(self.config))

    @functools.cached_property
    def legacy_fingerprint(self) -> str:
        """The fingerprint as rals_jax computed it before ``static.chunk`` was left out of it.

        Results directories written then hold it; they are still this sweep's
        when it matches (and their chunk size is this configuration's).
        """
        from rals_jax.estimate.model_io import config_hash, config_to_dict

        return self._hash(config_hash(config_to_dict(self.config)))

    def _hash(self, config_digest: str) -> str:
        h = hashlib.sha256()
        h.update(json.dumps(self.grid.to_dict(), sort_keys=True).encode())
        custom = [_method_description(m) for m in self.grid.methods if PRESETS.get(m.name) is not m]
        if custom or self.world != PAPER_WORLD:
            h.update(json.dumps([custom, self.world.ball.name, self.world.observer.name]).encode())
        h.update(config_digest.encode())
        sets = self.launch_sets or (self.launches,)
        for a in (self.key_data, *(x for L in sets for x in (L.p0, L.v0, L.index)), self.release):
            h.update(np.ascontiguousarray(a).tobytes())
        if self.release_var is not None:
            h.update(np.ascontiguousarray(self.release_var).tobytes())
        return h.hexdigest()

    def inputs(self, idx: np.ndarray):
        """Host inputs of the episodes ``idx`` (flat ids): (p0, v0, t_ground, index, release_est, Cells)."""
        n_l = self.grid.n_launches
        cell, li = np.divmod(idx, n_l)
        cells = Cells(values={p: v[cell] for p, v in self.cell_values.items()}, anticipate=self.anticipate[cell])
        rel = self.release[self.cell_row[cell], li]
        if self.release_var is not None:
            rel = np.concatenate([rel, self.release_var[self.cell_row[cell]]], axis=-1)
        if len(self.launch_sets) <= 1:
            L = self.launches
            return L.p0[li], L.v0[li], L.t_ground[li], L.index[li], rel, cells
        s, st = self.cell_set[cell], self.stacked_launches
        return st["p0"][s, li], st["v0"][s, li], st["t_ground"][s, li], self.launches.index[li], rel, cells

    @functools.cached_property
    def stacked_launches(self) -> dict:
        """p0 (n_sets, n, 3), v0, t_ground (n_sets, n) of the launch sets."""
        return {f: np.stack([getattr(L, f) for L in self.launch_sets]) for f in ("p0", "v0", "t_ground")}

    @functools.cached_property
    def anticipate(self) -> np.ndarray:
        return np.asarray([m.anticipates for m in self.methods], bool)

    def run(self, todo: np.ndarray):
        """Yields (episode ids, {var: numpy (m,)}) chunk by chunk, program by program (``todo`` in run order)."""
        prog_of = self.cell_program[todo // self.grid.n_launches]
        cfg = self.config
        for p, prog in enumerate(self.programs):
            ids = todo[prog_of == p]
            if ids.size:
                yield from run_chunks(
                    self.inputs, ids, self.noise_key_data, cfg.params, cfg.static, self.devices, prog, self.chunk
                )


def make_plan(
    grid: Grid,
    config: Config,
    key_data: np.ndarray,
    *,
    seed: int | None = None,
    noise_key_data: np.ndarray,
    launches: Launches | Sequence[Launches],
    cell_set: np.ndarray | None = None,
    models=None,
    world: World = PAPER_WORLD,
    release_error: np.ndarray | None = None,
    devices: Sequence | None = None,
    chunk: int | None = None,
    calibration: Sequence[Launches] | None = None,
) -> Plan:
    """Plan a run: per-cell values, release states (the predictor runs here), run order.

    ``launches``: one set shared by every cell, or one set per value of the
    grid's launch axes with ``cell_set`` (n_cells,) saying which each cell
    uses. ``calibration``: per launch set, the launches on which a fused
    method's prior variance is measured (default: drawn here from the
    configuration, for a single launch set). Everything is validated before
    this is called. The world is resolved here (:func:`rals_jax.sim.methods.resolve_world`):
    drag, latency or frame drops anywhere in the run bring in their models.
    """
    sets = tuple(L.to_host() for L in (launches if isinstance(launches, (list, tuple)) else (launches,)))
    cells = grid.cells()
    methods = tuple(grid.methods[i] for i in cells["method_index"])
    cell_set = np.zeros(grid.n_cells, np.int32) if cell_set is None else np.asarray(cell_set, np.int32)
    values = _cell_values(grid, config, cells, sets[0].p0.dtype)
    world = resolve_world(world, *world_needs(values))
    programs = tuple(dict.fromkeys(m.program(world) for m in grid.methods))
    cell_program = np.asarray([programs.index(m.program(world)) for m in methods], np.int32)
    run = _PlanRun(grid, config, key_data, noise_key_data, sets, devices, chunk)
    release, release_var, cell_row = _release_table(run, methods, values, cell_set, models, calibration, release_error)
    order = _run_order(run, methods, values, cell_program, len(programs), cell_set)
    return Plan(
        grid=grid,
        config=config,
        world=world,
        key_data=key_data,
        seed=seed,
        noise_key_data=noise_key_data,
        launches=sets[0],
        methods=methods,
        programs=programs,
        cell_program=cell_program,
        cell_values=values,
        cell_row=cell_row,
        release=release,
        order=order,
        dtype=sets[0].p0.dtype,
        devices=None if devices is None else tuple(devices),
        chunk=chunk,
        launch_sets=sets,
        cell_set=cell_set,
        release_var=release_var,
    )


@dataclasses.dataclass(frozen=True)
class _PlanRun:
    """What the steps of planning share: the grid, the configuration, the keys, the launch sets, where they run.

    ``sets``: the launch sets (numpy leaves, the working dtype); ``devices``
    and ``chunk`` as :func:`make_plan` takes them (None: the runner's choice).
    """

    grid: Grid
    config: Config
    key_data: np.ndarray
    noise_key_data: np.ndarray
    sets: tuple
    devices: Sequence | None
    chunk: int | None


def _cell_values(grid: Grid, config: Config, cells: dict, dtype) -> dict[str, np.ndarray]:
    """{Params path: (n_cells, ...) SI array}: each swept field's value per cell, every base path's too.

    The base paths (:data:`rals_jax.sim.episode.BASE_PATHS`) are always
    traced, so that the one compiled program serves any grid: an unswept one
    takes the configuration's value in every cell. ``switch_samples`` is an
    int32 count, every other value the working ``dtype``.
    """
    n_cells = grid.n_cells
    swept = {field_of(n): n for n in grid.names if n != "method" and not field_of(n).startswith("launch.")}
    values: dict[str, np.ndarray] = {}
    for path in dict.fromkeys((*BASE_PATHS, *swept)):
        if path in swept:
            name = swept[path]
            values[path] = np.stack([cell_value(name, v, dtype) for v in cells[name]])
        else:
            base = np.asarray(get_path(config.params, path))
            kind = np.int32 if path == "switch_samples" else dtype
            values[path] = np.broadcast_to(base.astype(kind), (n_cells, *base.shape)).copy()
    return values


def _release_table(
    run: _PlanRun,
    methods: tuple,
    values: dict,
    cell_set: np.ndarray,
    models: _Predictors | None,
    calibration: Sequence[Launches] | None,
    release_error: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """The release states every cell starts from: (release, release_var, cell_row).

    ``release`` (rows, n_launch, 6), m and m/s: rows 0 .. n_sets - 1 each
    launch set's true release states (plus ``release_error``), then one row
    per distinct (launch set, model, throw-noise setting) of the predictor
    cells, so that cells which would see the same estimates share one
    predictor run. ``release_var`` (rows, 6), m^2 and (m/s)^2: each row's
    prior variance (truth 0), None when no method starts from a prior.
    ``cell_row`` (n_cells,): the row each cell uses.
    """
    dtype = run.sets[0].p0.dtype
    truth = [np.concatenate([L.p0, L.v0], axis=-1) for L in run.sets]
    release = truth if release_error is None else [t + release_error.astype(dtype) for t in truth]
    cell_row = cell_set.copy()
    needs = [i for i, m in enumerate(methods) if m.needs_predictor]
    with_var = any(m.needs_prior_variance for m in methods)
    release_var = [np.zeros(6)] * len(release)
    drawn_launches = len(run.sets) > 1 or any(n.startswith("launch.") for n in run.grid.names)
    calibration_set = _calibration_source(run, calibration)
    if with_var:
        _warn_if_no_stored_variance(models)
    if needs:
        params = run.config.params
        rel_values = {
            f: values[f] if f in values else np.full(run.grid.n_cells, get_path(params, f)) for f in RELEASE_FIELDS
        }
        setting_row: dict = {}
        for i in needs:
            setting = tuple(float(rel_values[f][i]) for f in RELEASE_FIELDS)
            model_row = models.row(setting[0])
            key = (int(cell_set[i]), model_row, *setting)
            if key not in setting_row:
                s = int(cell_set[i])
                est, var = _release_row(
                    run, models, model_row, setting, s, functools.partial(calibration_set, s), with_var, drawn_launches
                )
                setting_row[key] = len(release)
                release.append(est.astype(dtype, copy=False))
                release_var.append(var)
            cell_row[i] = setting_row[key]
        from rals_jax.engine.runner import check_release_states

        check_release_states(np.stack(release[len(run.sets) :]), run.sets[0].index)
    return np.stack(release), (np.stack(release_var).astype(dtype) if with_var else None), cell_row


def _release_row(
    run: _PlanRun,
    models: _Predictors,
    model_row: int | None,
    setting: tuple,
    s: int,
    calibration: Callable[[], Launches],
    with_var: bool,
    drawn_launches: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """One predictor row of the release table: estimates (n_launch, 6) and their prior variance (6,).

    ``setting``: the cells' values of :data:`RELEASE_FIELDS`, in that order;
    ``s``: their launch set. The variance is zeros unless ``with_var`` (a
    method of the run starts from a prior), else :func:`cell_prior_variance`'s.
    """
    config = run.config
    params = config.params.replace(**dict(zip(RELEASE_FIELDS, setting, strict=True)))
    L = run.sets[s]
    est = release_states(
        run.noise_key_data,
        L.p0,
        L.v0,
        L.index,
        params,
        config.static,
        models.predictor,
        model_row,
        devices=run.devices,
        chunk=run.chunk,
    )
    if not with_var:
        return est, np.zeros(6)
    var = cell_prior_variance(
        models,
        model_row,
        run.key_data,
        config.replace(params=params),
        calibration,
        drawn_launches,
        devices=run.devices,
        chunk=run.chunk,
    )
    return est, var


def _calibration_source(run: _PlanRun, calibration: Sequence[Launches] | None) -> Callable[[int], Launches]:
    """Launch set ``s``'s calibration launches: ``calibration[s]``, or drawn from the run's key on first use.

    Drawn lazily: a cell whose model's stored variance applies needs none, and
    a fused method on several launch sets without ``calibration=`` is refused
    only when one of its cells does.
    """
    given = [calibration]

    def get(s: int) -> Launches:
        if given[0] is None:
            if len(run.sets) != 1:
                raise ValueError("a fused method on several launch sets needs calibration= launches per set")
            given[0] = (draw_calibration(run.key_data, run.config),)
        return given[0][s]

    return get


def _warn_if_no_stored_variance(models: _Predictors | None) -> None:
    """Say that the fused prior's variance will be measured: these models carry none (docs/model.md §11.5)."""
    if models is not None and models.trained is not None and models.trained.residual_variance() is None:
        warnings.warn(
            "these models carry no validation residual variance (trained before rals_jax recorded it): the fused "
            f"prior's variance is measured on {CALIBRATION_LAUNCHES} calibration launches instead (docs/model.md "
            "§11.5); retrain to use the stored one",
            UserWarning,
            stacklevel=5,  # make_plan's caller's caller, as when make_plan itself warned at stacklevel=3
        )


def _run_order(
    run: _PlanRun,
    methods: tuple,
    values: dict,
    cell_program: np.ndarray,
    n_programs: int,
    cell_set: np.ndarray,
) -> np.ndarray:
    """(n_episodes,) flat episode ids (cell * n_launch + launch) in run order, grouped by program.

    Launch by launch in order of exit time (each chunk's loop stops early);
    within a launch, the cells that search earliest first; program by
    program. The exit time is the drag-free parabola's, whatever the world:
    the order only makes chunks stop early, and a dragged flight's RK4 table
    would otherwise be integrated here as well as in the rollout.
    """
    config = run.config
    launch_order = np.stack(
        [
            np.argsort(
                exit_times(L.p0, L.v0, L.t_ground, config.params, config.static, run.devices, chunk=run.chunk),
                kind="stable",
            )
            for L in run.sets
        ]
    )
    antic = np.asarray([m.anticipates for m in methods])
    search_start = np.where(antic, config.static.first_step - 1, values["switch_samples"])
    n_l = run.grid.n_launches
    parts = []
    for p in range(n_programs):
        mine = np.flatnonzero(cell_program == p)
        cell_order = mine[np.argsort(search_start[mine], kind="stable")]
        # (launch rank, cell): each cell takes its own set's launch of that rank.
        parts.append((cell_order[None, :].astype(np.int64) * n_l + launch_order[cell_set[cell_order]].T).ravel())
    return np.concatenate(parts)


#: Launches on which a fused method's prior variance is measured (docs/model.md §11.5).
CALIBRATION_LAUNCHES = 1000


def draw_calibration(key_data: np.ndarray, config: Config) -> Launches:
    """The calibration launches of a run's key: ``CALIBRATION_LAUNCHES`` from its GRID_CALIBRATION key."""
    k = jax.random.wrap_key_data(jnp.asarray(grid_keys(key_data).calibration))
    return sample_launches(k, CALIBRATION_LAUNCHES, config, stream=EVAL_STREAM).to_host()


def prior_variance(
    key_data: np.ndarray,
    config: Config,
    predictor,
    model_row: int | None = None,
    calibration: Launches | None = None,
    devices=None,
    chunk: int | None = None,
) -> np.ndarray:
    """The fused prior's variance: the predictor's mean squared residual on the calibration launches, (6,).

    Per component, (prediction - truth)^2 averaged over the run's
    ``CALIBRATION_LAUNCHES`` calibration launches (default
    :func:`draw_calibration` of ``key_data``), their throws observed at
    ``config``'s SNR and throw variability with :func:`calibration_noise_key`
    (docs/model.md §11.5): m^2 for the position, (m/s)^2 for the velocity.
    """
    C = draw_calibration(key_data, config) if calibration is None else calibration
    est = release_states(
        calibration_noise_key(key_data),
        C.p0,
        C.v0,
        C.index,
        config.params,
        config.static,
        predictor,
        model_row,
        devices=devices,
        chunk=chunk,
    )
    truth = np.concatenate([C.p0, C.v0], axis=-1)
    return np.mean((np.asarray(est, np.float64) - truth) ** 2, axis=0)


def cell_prior_variance(
    models: _Predictors,
    model_row: int | None,
    key_data: np.ndarray,
    config: Config,
    calibration: Callable[[], Launches] | None = None,
    drawn_launches: bool = False,
    devices=None,
    chunk: int | None = None,
) -> np.ndarray:
    """A fused cell's prior variance (6,): the one stored with its model where it applies, else measured.

    :meth:`_Predictors.stored_variance` decides whether the model's validation
    MSE describes the cell's throws (``config``'s parameters); otherwise
    :func:`prior_variance` measures it on ``calibration()``'s launches (default
    :func:`draw_calibration` of ``key_data``). docs/model.md §11.5.
    """
    var = models.stored_variance(model_row, config, drawn_launches)
    if var is not None:
        return var
    C = None if calibration is None else calibration()
    return prior_variance(key_data, config, models.predictor, model_row, C, devices=devices, chunk=chunk)


def calibration_noise_key(key_data: np.ndarray) -> np.ndarray:
    """The throw-noise key of the calibration launches (never the evaluation episodes')."""
    return calibration_noise(grid_keys(key_data).calibration)


def plan_grid(
    grid,
    config,
    key,
    models=None,
    launches=None,
    model_snr_db=None,
    world: World = PAPER_WORLD,
    devices: Sequence | None = None,
    chunk: int | None = None,
) -> Plan:
    """Validate a grid's arguments (before anything compiles), then :func:`make_plan` it."""
    grid, world, devices = _check_grid_args(grid, config, world, devices, chunk)
    key_data = key_data_of(key)
    seed = int(key) if is_real_number(key) else None
    snrs = grid["snr_db"] if "snr_db" in grid.names else (float(config.params.snr_db),)
    predictors = resolve_models(grid.methods, snrs, config, models, model_snr_db)
    drawn = launch_axes(grid)
    launches = _check_given_launches(grid, config, launches, drawn)
    if predictors is not None and not isinstance(models, TrainedModels):
        _check_predictor_function(models, config, launches, snrs)
    for m in grid.methods:
        check_program(m, world, config, working_dtype())  # a user's stage of the wrong structure, named
    # Everything above is validation: nothing has been compiled yet.
    keys = grid_keys(key_data)  # the one key policy (engine/run_keys.py)
    launches, cell_set, calibration = _draw_launches(grid, config, keys, drawn, launches)
    return make_plan(
        grid,
        config,
        key_data,
        seed=seed,
        noise_key_data=keys.noise,
        launches=launches,
        cell_set=cell_set,
        models=predictors,
        world=world,
        devices=devices,
        chunk=chunk,
        calibration=calibration,
    )


def _check_grid_args(grid, config, world: World, devices: Sequence | None, chunk: int | None) -> tuple:
    """(grid, world, devices) checked: the grid (a dict made a :class:`Grid`) against ``config``, the rest.

    Refuses a grid of more than :data:`~rals_jax.engine.axes.MAX_GRID_EPISODES`
    episodes, parameters or axis values out of range, a world, device list or
    chunk size that is not one; ``devices`` comes back a tuple (or None).
    """
    if isinstance(grid, dict):
        grid = Grid.from_dict(grid)
    if not isinstance(grid, Grid):
        raise TypeError(f"grid must be a rals_jax.Grid or a dict of its axes, got {type(grid).__name__}")
    if not isinstance(config, Config):
        raise TypeError(f"config must be a rals_jax.Config, got {type(config).__name__}")
    if grid.n_episodes > MAX_GRID_EPISODES:
        # Before anything is allocated: such a grid would otherwise end in a bare MemoryError.
        raise ValueError(
            f"the grid has {grid.n_cells:,} cells x {grid.n_launches:,} launches = {grid.n_episodes:,} episodes; "
            f"at most {MAX_GRID_EPISODES:,} are allowed (fewer launches or cells, or several grids)"
        )
    check_params(config.params, config.static)
    grid.check(config)
    world = check_world(world)
    devices = None if devices is None else devices_or_local(devices)  # refuses [], names, ...
    if chunk is not None:
        chunk_size(config.static, devices, chunk)  # refuses a bad value
    return grid, world, devices


def _check_given_launches(grid: Grid, config: Config, launches: Launches | None, drawn: tuple) -> Launches | None:
    """The user's ``launches=`` checked and on the host (numpy leaves, the working dtype), or None.

    A grid that sweeps a launch axis (``drawn``) draws its own launches, one
    set per value, so it refuses given ones.
    """
    if launches is not None and drawn:
        raise ValueError(
            f"the grid sweeps {list(drawn)}, which set how the launches are drawn: it draws one set per value "
            "itself, so launches= cannot be given"
        )
    if launches is None:
        return None
    check_launches(launches)
    check_launch_consistency(launches, config)
    # The grid runs in JAX's working dtype, as simulate does (float32
    # launches widen exactly in x64 mode).
    launches = launches.to_host()
    if len(launches) != grid.n_launches:
        raise ValueError(f"got {len(launches)} launches for a grid of n_launches = {grid.n_launches}")
    return launches


def _check_predictor_function(models: Callable, config: Config, launches: Launches | None, snrs) -> None:
    """Check a user's predictor function (its output's shape and dtype) and warn for each SNR it was not made for.

    One Predictor serves every cell, whatever its SNR: a mismatch is a
    warning (:func:`rals_jax.estimate.anticipation.warn_snr_mismatch`), named
    at the caller of :func:`evaluate_grid` / :func:`plan_grid`.
    """
    from rals_jax.engine.runner import check_predictor

    check_predictor(models, config.static, None if launches is None else launches.p0.dtype)
    for snr in sorted(set(float(v) for v in snrs)):
        warn_snr_mismatch(models, snr, stacklevel=5)  # as plan_grid's stacklevel=4 before this step was split out


def _draw_launches(grid: Grid, config: Config, keys, drawn: tuple, launches: Launches | None) -> tuple:
    """(launches, cell_set, calibration): what :func:`make_plan` runs on, drawn from the grid's keys where not given.

    Without launch axes: the given launches, or ``n_launches`` from the
    launch key; cell_set and calibration None. With them (``drawn``): one set
    per combination of their values, in C order, all from the same key,
    ``cell_set`` (n_cells,) the set of each cell, and, when a method starts
    from a prior, :data:`CALIBRATION_LAUNCHES` calibration launches per set.
    """
    cell_set = None
    k_launch = jax.random.wrap_key_data(jnp.asarray(keys.launches))
    if drawn:
        cells = grid.cells()
        shape = tuple(len(grid[a]) for a in drawn)
        cell_set = np.ravel_multi_index([cells[f"{a}_index"] for a in drawn], shape).astype(np.int32)
        launches = _launch_sets(grid, config, drawn, k_launch, grid.n_launches)
    elif launches is None:
        launches = sample_launches(k_launch, grid.n_launches, config, stream=EVAL_STREAM)
    calibration = None
    if drawn and any(m.needs_prior_variance for m in grid.methods):
        k_cal = jax.random.wrap_key_data(jnp.asarray(keys.calibration))
        calibration = _launch_sets(grid, config, drawn, k_cal, CALIBRATION_LAUNCHES)
    return launches, cell_set, calibration


def _launch_sets(grid: Grid, config: Config, drawn: tuple, key, n: int) -> list:
    """n launches from ``key`` per combination of the launch axes ``drawn``' values, in C order."""
    sets = []
    for combo in np.ndindex(*(len(grid[a]) for a in drawn)):
        params = config.params
        for a, i in zip(drawn, combo, strict=True):
            params = with_value(params, a, grid[a][i])
        sets.append(sample_launches(key, n, config.replace(params=params), stream=EVAL_STREAM))
    return sets


# --------------------------------------------------------------------------- results


def _coords(grid: Grid) -> tuple[dict, dict]:
    """Coordinates of the cell dims (units in attrs); vector-valued axes get an index and a ``<name>_value``."""
    coords: dict = {}
    extra: dict = {}
    for name, values in grid.axes:
        if name == "method":
            coords[METHOD_DIM] = np.asarray([m.name for m in values], dtype=object)
            continue
        unit = axis_unit(name)
        attrs = {"units": unit} if unit else {}
        a = np.asarray(values)
        if a.ndim == 1:
            coords[name] = (name, a, attrs)
        else:
            coords[name] = (name, np.arange(a.shape[0]), {"long_name": f"index of the {name} value"})
            extra[f"{name}_value"] = ((name, "component"), a, attrs | {"long_name": f"{name} of each cell"})
    return coords, extra


def _dataset(plan: Plan, flat: dict, models_note: str):
    import xarray as xr

    from rals_jax.estimate.model_io import config_hash, config_to_dict
    from rals_jax.version import __version__

    g = plan.grid
    shape = (*g.shape, g.n_launches)
    dims = (*(dim_name(n) for n in g.names), "launch")
    data = {v: (dims, flat[v].reshape(shape), netcdf_attrs(v)) for v in OUTCOME_VARS}
    L = plan.launches
    drawn = launch_axes(g)
    if drawn:  # one set of launches per value of the launch axes
        lead = tuple(len(g[a]) for a in drawn)
        st = plan.stacked_launches
        p0, v0, tg = (st[f].reshape(*lead, *st[f].shape[1:]) for f in ("p0", "v0", "t_ground"))
    else:
        p0, v0, tg = L.p0, L.v0, L.t_ground
    data |= {
        "p0": ((*drawn, "launch", "xyz"), p0, {"long_name": "true release position", "units": "m"}),
        "v0": ((*drawn, "launch", "xyz"), v0, {"long_name": "true release velocity", "units": "m/s"}),
        "t_ground": ((*drawn, "launch"), tg, {"long_name": "landing time", "units": "s"}),
    }
    coords, extra = _coords(g)
    data |= extra
    coords |= {
        "launch": ("launch", L.index.astype(np.int64), {"long_name": "stable launch index"}),
        "xyz": np.asarray(["x", "y", "z"], dtype=object),
    }
    cfg = config_to_dict(plan.config)
    attrs = {
        "title": "rals_jax grid evaluation",
        "rals_jax_version": __version__,
        "jax_version": jax.__version__,
        "grid": json.dumps(g.to_dict(), sort_keys=True),
        "methods": json.dumps([_method_description(m) for m in g.methods]),
        "world": json.dumps({"ball": plan.world.ball.name, "observer": plan.world.observer.name}),
        "config": json.dumps(cfg, sort_keys=True),
        "config_hash": config_hash(cfg),
        "key_data": np.asarray(plan.key_data, np.int64),
        "seed": -1 if plan.seed is None else plan.seed,
        "models": models_note,
        "fingerprint": plan.fingerprint(),
    }
    return xr.Dataset(data, coords=coords, attrs=attrs)


def _store(flat: dict, idx: np.ndarray, out: dict) -> None:
    for v in OUTCOME_VARS:
        flat[v][idx] = out[v]


# --------------------------------------------------------------------------- entry point


def evaluate_grid(
    grid: Grid | dict,
    config: Config,
    key: jax.Array | int,
    models: TrainedModels | Callable | None = None,
    *,
    launches: Launches | None = None,
    model_snr_db: float | None = None,
    out_dir: str | os.PathLike | None = None,
    progress: bool = False,
    on_chunk: Callable[[int, int], None] | None = None,
    devices: Sequence | None = None,
    world: World = PAPER_WORLD,
    chunk: int | None = None,
):
    """Evaluate every cell of a grid on the same launches and noise draws.

    Keys, the resumable ``out_dir``, multi-process runs, the errors raised and
    the result's layout: the module docstring (reference), docs/grids.md (how to).

    Args:
      grid: a :class:`Grid`, or a dict of its axes (:meth:`Grid.from_dict`).
      config: the configuration of everything not swept (:func:`rals_jax.paper`).
      key: an int seed or a PRNG key.
      models: the predictor of the cells that need one (rals, fused): a :class:`rals_jax.TrainedModels`
        (each cell uses the model of its SNR) or a function ``fn((L, 6) obs) -> (6,)`` (one fixed model).
      launches: these ``n_launches`` launches instead of sampled ones.
      model_snr_db: with a ``TrainedModels``, use its model of this SNR in every cell.
      out_dir: the sweep's results directory; a rerun with it resumes where the last one stopped.
      progress: show a tqdm bar over episodes; on_chunk: ``on_chunk(done, total)`` after each chunk.
      devices: a non-empty sequence of ``jax.Device`` to shard over (default ``jax.local_devices()``).
      world: the ball model and camera (:class:`rals_jax.World`, default the paper's).
      chunk: episodes per device and chunk (default :func:`rals_jax.engine.runner.chunk_size`'s).

    Returns:
      ``xarray.Dataset``: one dim per grid axis (``method`` is ``method_name``:
      ``ds.sel(method_name="rals")``), then ``launch`` (:func:`rals_jax.engine.results.summarize`).
    """
    if on_chunk is not None and not callable(on_chunk):
        raise TypeError("on_chunk must be callable")
    if out_dir is not None:
        # Before planning, which compiles the release-state table.
        check_dir_entries(os.fspath(out_dir))
    plan = plan_grid(grid, config, key, models, launches, model_snr_db, world, devices, chunk)
    n = plan.grid.n_episodes
    flat = empty_outcomes(n, plan.dtype)
    done = np.zeros(n, bool)
    me, procs = jax.process_index(), jax.process_count()
    if procs > 1:
        _same_plan_everywhere(plan)
    store = None if out_dir is None else SweepDir(os.fspath(out_dir), plan, me, procs)
    if store is not None and (final := _resume(store, flat, done)) is not None:
        return final
    # The order holds every episode once, so the rest of it is exactly what is missing.
    todo = plan.order[~done[plan.order]]
    owner = _owners(todo.size, plan.config.static.chunk, procs)
    _run_share(plan, todo[owner == me], store, flat, n - todo.size, progress, on_chunk)
    return _finish(plan, flat, store, todo, owner, _models_note(models, model_snr_db))


def _resume(store: SweepDir, flat: dict, done: np.ndarray):
    """Read what a results directory holds: its finished result (returned), else its chunks into ``flat``.

    ``done`` (n_episodes,) marks the episodes the chunk files held. Every
    process reads the same chunks before any writes more (the two syncs).
    """
    sync("rals_jax.grid.open")  # process 0 has written the manifest and cleared stale temporaries
    final = store.finished()
    if final is not None:
        return final
    for idx, out in store.chunks():
        _store(flat, idx, out)
        done[idx] = True
    sync("rals_jax.grid.read")  # every process has read the same chunks before any writes more
    return None


def _run_share(
    plan: Plan,
    mine: np.ndarray,
    store: SweepDir | None,
    flat: dict,
    n_done: int,
    progress: bool,
    on_chunk: Callable[[int, int], None] | None,
) -> None:
    """Run this process's episodes ``mine`` (flat ids, run order) into ``flat``, chunk files and progress.

    ``n_done``: episodes already done (resumed) when it starts; each finished
    chunk goes to the store (if any), then to ``flat``, the bar and ``on_chunk``.
    """
    from tqdm import tqdm

    n = plan.grid.n_episodes
    bar = tqdm(total=n, initial=n_done, unit="ep", unit_scale=True, disable=not progress, smoothing=0.1)
    try:
        for idx, out in plan.run(mine):
            if store is not None:
                store.write_chunk(idx, out)
            _store(flat, idx, out)
            n_done += idx.size
            bar.update(idx.size)
            if on_chunk is not None:
                on_chunk(n_done, n)
    finally:
        bar.close()


def _finish(plan: Plan, flat: dict, store: SweepDir | None, todo: np.ndarray, owner: np.ndarray, note: str):
    """The result: every process's episodes gathered into ``flat``, checked, as a Dataset written to the store.

    ``todo`` (n_todo,): the episodes this run ran, ``owner`` (n_todo,) the
    process that ran each (:func:`_owners`); ``note``: the models'
    description for the attributes. With a store, results.nc exists before
    any process returns.
    """
    if jax.process_count() > 1:
        _gather(flat, todo, owner)
    _check_finite(plan, flat)
    ds = _dataset(plan, flat, note)
    if store is not None:
        store.finish(ds)
        sync("rals_jax.grid.finish")  # results.nc exists before any process returns
    return ds


def _check_finite(plan: Plan, flat: dict) -> None:
    """Refuse a NaN that a user's stage put in the outcomes, method by method (as simulate does)."""
    n_l = plan.grid.n_launches
    for m in dict.fromkeys(plan.methods):
        cells = np.flatnonzero([pm is m for pm in plan.methods])
        idx = (cells[:, None] * n_l + np.arange(n_l)).ravel()
        check_outcomes_finite(
            {f: v[idx] for f, v in flat.items()}, np.tile(plan.launches.index, cells.size), m, plan.world
        )


def _same_plan_everywhere(plan: Plan) -> None:
    """Refuse a multi-process run whose processes planned different grids (arguments, launches, models)."""
    from jax.experimental import multihost_utils

    # static.chunk is not in the fingerprint (outcomes do not depend on it), but it sets which process
    # runs which episodes (_owners): the processes must agree on it too.
    digest = hashlib.sha256(f"{plan.fingerprint()} {plan.config.static.chunk}".encode()).digest()
    mine = np.frombuffer(digest[:8], np.int64)
    every = np.asarray(multihost_utils.process_allgather(mine)).ravel()
    if not (every == every[0]).all():
        other = [i for i, f in enumerate(every) if f != every[0]]
        raise ValueError(
            f"the processes planned different grids (process(es) {other} differ from process 0: grid, "
            "configuration, key, launches or models); give every process the same arguments"
        )


def _owners(n_todo: int, block: int, processes: int) -> np.ndarray:
    """(n_todo,) process of each episode still to run: blocks of ``block`` consecutive episodes, round robin.

    Consecutive episodes in run order end at about the same time, so a
    block keeps a chunk's early stop; every process gets about 1/processes
    of each part of the order.
    """
    return ((np.arange(n_todo) // block) % processes).astype(np.int32)


def _gather(flat: dict, todo: np.ndarray, owner: np.ndarray) -> None:
    """Fill ``flat`` with every process's episodes (each process ran ``todo[owner == its index]``)."""
    from jax.experimental import multihost_utils

    # One collective: every field of the episodes that ran, as the working float (bools, the int8 cause
    # and the int16 catch step are exact in it).
    dtype = flat["catch_time_s"].dtype
    wire = np.stack([flat[v][todo].astype(dtype) for v in OUTCOME_VARS])  # (fields, n_todo)
    every = np.asarray(multihost_utils.process_allgather(wire))  # (processes, fields, n_todo)
    mine = every[owner, :, np.arange(todo.size)]  # (n_todo, fields): each episode from the process that ran it
    for j, v in enumerate(OUTCOME_VARS):
        flat[v][todo] = mine[:, j].astype(flat[v].dtype)


__all__ = ["GRID_AXES", "OUTCOME_VARS", "Grid", "Plan", "check_sweep_dir", "evaluate_grid", "make_plan", "plan_grid"]
