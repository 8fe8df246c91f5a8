"""The grid engine (docs/model.md §10): method x SNR x vmax x S x launch in one batched call.

Every episode of a grid is one (cell, launch) pair. All episodes run through
one compiled program (:func:`rals_jax.sim.rollout.simulate_core`): the swept
values (SNR, vmax, S, whether the method anticipates) are per-episode traced
inputs, so a grid of any size compiles once per (chunk size, device count,
static configuration). The launches and the unit noise draws are the same in
every cell (common random numbers: the noise of an episode comes from its
launch index), so cells are paired and their differences are not noise.

Episodes run in host-side chunks of ``static.chunk`` episodes per device,
ordered by the time their ball leaves reach (each chunk's loop stops early),
the chunk's episode axis sharded over the local devices with
``jax.sharding`` (a ``Mesh`` over the devices, ``NamedSharding`` inputs and a
``shard_map`` so every device runs its shard's loop with its own early stop).
An episode's outcome depends only on (key, launch index, cell), so neither
chunking nor device count change it.

With ``out_dir`` the sweep is resumable: every finished chunk is written
(atomically) to ``out_dir/chunks``; a restarted sweep reads them, runs only
the episodes still missing and writes ``out_dir/results.nc``.
"""

from __future__ import annotations

import dataclasses
import functools
import glob
import hashlib
import json
import math
import os
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from rals_jax.config import Config, StaticConfig, check_params, check_seed, check_value
from rals_jax.estimate.anticipation import Trained, as_predictor, make_predictor
from rals_jax.fileio import atomic_write
from rals_jax.keys import GRID_LAUNCHES, GRID_NOISE
from rals_jax.sim.rollout import (
    CAUSES,
    METHODS,
    OUTCOME_VARS,
    CellParams,
    _check_launches,
    check_predictor,
    check_release_states,
    exit_times,
    release_states,
    run_chunks,
)
from rals_jax.world.launches import EVAL_STREAM, Launches, sample_launches

#: Cell axes of a grid, in the order of the result's dimensions (then "launch").
GRID_AXES = ("method", "snr_db", "vmax_deg_s", "switch_samples")


def _is_number(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def _axis(name: str, values, kind: str) -> tuple:
    if isinstance(values, (str, bytes)) or not isinstance(values, Sequence | np.ndarray):
        values = [values]
    values = list(values.tolist() if isinstance(values, np.ndarray) else values)
    if not values:
        raise ValueError(f"grid axis {name!r} is empty")
    out = []
    for v in values:
        if kind == "method":
            if not isinstance(v, str) or v not in METHODS:
                raise ValueError(f"unknown method {v!r} in the grid; choose from {METHODS}")
            out.append(v)
        elif kind == "int":
            if not _is_number(v) or float(v) != int(v):
                raise ValueError(f"grid axis {name!r} needs integers, got {v!r}")
            out.append(int(v))
        else:
            if not _is_number(v) or not math.isfinite(float(v)):
                raise ValueError(f"grid axis {name!r} needs finite numbers, got {v!r}")
            out.append(float(v))
    if len(set(out)) != len(out):
        raise ValueError(f"grid axis {name!r} has repeated values: {out}")
    return tuple(out)


@dataclasses.dataclass(frozen=True)
class Grid:
    """A Cartesian grid of cells, each simulated on the same ``n_launches`` launches.

    Attributes:
      method: methods, from :data:`rals_jax.METHODS`.
      snr_db: SNRs, dB.
      vmax_deg_s: joint-velocity limits, deg/s (> 0).
      switch_samples: S, flight samples before the switch (1..horizon).
      n_launches: launches per cell (the same launches in every cell).
    """

    method: tuple = ("classical", "rals")
    snr_db: tuple = (40.0,)
    vmax_deg_s: tuple = (135.0,)
    switch_samples: tuple = (20,)
    n_launches: int = 1000

    def __post_init__(self) -> None:
        set_ = functools.partial(object.__setattr__, self)
        set_("method", _axis("method", self.method, "method"))
        set_("snr_db", _axis("snr_db", self.snr_db, "float"))
        set_("vmax_deg_s", _axis("vmax_deg_s", self.vmax_deg_s, "float"))
        set_("switch_samples", _axis("switch_samples", self.switch_samples, "int"))
        if any(v <= 0 for v in self.vmax_deg_s):
            raise ValueError(f"vmax_deg_s must be > 0 deg/s, got {self.vmax_deg_s}")
        if any(s < 1 for s in self.switch_samples):
            raise ValueError(f"switch_samples S must be >= 1, got {self.switch_samples}")
        n = self.n_launches
        if not _is_number(n) or float(n) != int(n) or int(n) < 1:
            raise ValueError(f"n_launches must be a positive integer, got {n!r}")
        set_("n_launches", int(n))

    @property
    def shape(self) -> tuple[int, ...]:
        """Cells per axis, in :data:`GRID_AXES` order."""
        return tuple(len(getattr(self, a)) for a in GRID_AXES)

    @property
    def n_cells(self) -> int:
        return math.prod(self.shape)

    @property
    def n_episodes(self) -> int:
        return self.n_cells * self.n_launches

    def check(self, static: StaticConfig) -> None:
        """Checks that need the static configuration (S within the horizon)."""
        bad = [s for s in self.switch_samples if s > static.horizon_steps]
        if bad:
            raise ValueError(f"switch_samples {bad} are beyond the horizon H = {static.horizon_steps} samples")

    def to_dict(self) -> dict:
        return {a: list(getattr(self, a)) for a in GRID_AXES} | {"n_launches": self.n_launches}

    @staticmethod
    def from_dict(d: dict) -> Grid:
        unknown = set(d) - set(GRID_AXES) - {"n_launches"}
        if unknown:
            raise ValueError(f"unknown grid field(s): {sorted(unknown)}")
        return Grid(**d)

    def cells(self) -> dict[str, np.ndarray]:
        """Every cell's axis values (and ``<axis>_index`` positions), flattened in C order: (n_cells,) arrays."""
        mesh = np.meshgrid(*(np.arange(n) for n in self.shape), indexing="ij")
        idx = [m.ravel() for m in mesh]
        values = {a: np.asarray(getattr(self, a))[i] for a, i in zip(GRID_AXES, idx, strict=True)}
        return values | {f"{a}_index": i for a, i in zip(GRID_AXES, idx, strict=True)}


# --------------------------------------------------------------------------- models


def _rals_predictor(grid: Grid, config: Config, models, model_snr_db):
    """(Predictor, model index per grid SNR or None for one model) for the rals cells, validated.

    A :class:`rals_jax.Trained` becomes a :class:`rals_jax.estimate.anticipation.Predictor`
    whose weights are traced: another model of the same architecture
    compiles nothing new.
    """
    if "rals" not in grid.method:
        if models is not None and not isinstance(models, Trained) and not callable(models):
            raise TypeError(f"models must be a rals_jax.Trained or a predictor function, got {type(models).__name__}")
        return None, None
    if models is None:
        raise ValueError('the grid has method "rals": pass models= (a rals_jax.Trained, or a predictor function)')
    if isinstance(models, Trained):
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
        if model_snr_db is not None:
            fixed = models.snr_index(model_snr_db)
            rows = [fixed] * len(grid.snr_db)
        else:
            missing = models.missing_snrs(grid.snr_db)
            if missing:
                raise ValueError(
                    f"no model trained at SNR {missing} dB (trained: {np.asarray(models.snr_db).tolist()}); "
                    "train them, or pass model_snr_db= to use one model for every cell"
                )
            rows = [models.snr_index(s) for s in grid.snr_db]
        if len(models.snr_db) == 1:
            return make_predictor(models), None
        return make_predictor(models), np.asarray(rows, np.int32)
    if callable(models):
        if model_snr_db is not None:
            raise ValueError("model_snr_db only applies to a rals_jax.Trained")
        return as_predictor(models), None
    raise TypeError(f"models must be a rals_jax.Trained or a predictor function, got {type(models).__name__}")


# --------------------------------------------------------------------------- kernel


@dataclasses.dataclass
class _Plan:
    """Everything a grid run needs, on the host."""

    grid: Grid
    config: Config
    key_data: np.ndarray  # the grid's key
    seed: int | None  # the int seed it came from, if any
    noise_key_data: np.ndarray  # fold_in(key, GRID_NOISE): the episodes' noise draws
    launches: Launches  # numpy leaves
    cell_params: CellParams  # (n_cells,) numpy leaves, SI units
    cell_row: np.ndarray  # (n_cells,) row of ``release`` each cell uses
    release: np.ndarray  # (1 + n_snr, n_launch, 6): row 0 the truth, row 1 + j rals at snr_db[j]
    order: np.ndarray  # (n_episodes,) flat episode ids (cell * n_launch + launch) in run order
    dtype: Any

    def fingerprint(self) -> str:
        """Hash of what determines the outcomes (grid, config, key, launches, release states)."""
        from rals_jax.estimate.model_io import config_hash, config_to_dict

        h = hashlib.sha256()
        h.update(json.dumps(self.grid.to_dict(), sort_keys=True).encode())
        h.update(config_hash(config_to_dict(self.config)).encode())
        for a in (self.key_data, self.launches.p0, self.launches.v0, self.launches.index, self.release):
            h.update(np.ascontiguousarray(a).tobytes())
        return h.hexdigest()


def _key_data(key) -> np.ndarray:
    if _is_number(key) or isinstance(key, (bool, np.bool_)):
        # Floats, bools and seeds past 32 bits are refused (jax.random.key wraps 2**32 to 0).
        key = jax.random.key(check_seed(key, "seed (key)"))
    if not (isinstance(key, jax.Array) and jnp.issubdtype(key.dtype, jax.dtypes.prng_key) and key.shape == ()):
        raise TypeError("key must be an int seed or a scalar typed PRNG key (jax.random.key)")
    return np.asarray(jax.random.key_data(key))


def _plan(grid, config, key, models, launches, model_snr_db) -> _Plan:
    if isinstance(grid, dict):
        grid = Grid.from_dict(grid)
    if not isinstance(grid, Grid):
        raise TypeError(f"grid must be a rals_jax.Grid or a dict of its axes, got {type(grid).__name__}")
    if not isinstance(config, Config):
        raise TypeError(f"config must be a rals_jax.Config, got {type(config).__name__}")
    check_params(config.params, config.static)
    grid.check(config.static)
    for axis in ("snr_db", "vmax_deg_s"):
        for v in getattr(grid, axis):
            check_value(axis, v)
    key_data = _key_data(key)
    seed = int(key) if _is_number(key) else None
    predict, rows = _rals_predictor(grid, config, models, model_snr_db)
    if launches is not None:
        _check_launches(launches)
        # The grid runs in JAX's working dtype, as simulate does (float32
        # launches widen exactly in x64 mode).
        launches = launches.to_host()
        if len(launches) != grid.n_launches:
            raise ValueError(f"got {len(launches)} launches for a grid of n_launches = {grid.n_launches}")
    if predict is not None and not isinstance(models, Trained):
        check_predictor(models, config.static, None if launches is None else launches.p0.dtype)
    # Everything above is validation: nothing has been compiled yet.
    key = jax.random.wrap_key_data(jnp.asarray(key_data))
    if launches is None:
        launches = sample_launches(jax.random.fold_in(key, GRID_LAUNCHES), grid.n_launches, config, stream=EVAL_STREAM)
    k_noise = jax.random.fold_in(key, GRID_NOISE)
    noise_key_data = np.asarray(jax.random.key_data(k_noise))
    host = launches.to_host()
    dtype = host.p0.dtype
    truth = np.concatenate([host.p0, host.v0], axis=-1)[None]
    cells = grid.cells()
    if predict is None:
        release, cell_row = truth, np.zeros(grid.n_cells, np.int32)
    else:
        # Row j is what simulate computes for "rals" at grid SNR j (the same
        # fixed-shape kernel, rollout.release_states).
        table = np.stack(
            [
                release_states(
                    noise_key_data,
                    host.p0,
                    host.v0,
                    host.index,
                    config.params.replace(snr_db=snr),
                    config.static,
                    predict,
                    None if rows is None else int(rows[j]),
                )
                for j, snr in enumerate(grid.snr_db)
            ]
        )
        check_release_states(table, host.index)
        release = np.concatenate([truth, table.astype(dtype, copy=False)], axis=0)
        cell_row = np.where(cells["method"] == "rals", 1 + cells["snr_db_index"], 0).astype(np.int32)
    t_exit = exit_times(host.p0, host.v0, host.t_ground, config.params, config.static)
    # Launch by launch in order of exit time (each chunk's loop stops early);
    # within a launch, the cells that search earliest first.
    search_start = np.where(cells["method"] == "classical", cells["switch_samples"], config.static.first_step - 1)
    cell_order = np.argsort(search_start, kind="stable")
    launch_order = np.argsort(t_exit, kind="stable")
    n_l = grid.n_launches
    order = (cell_order[None, :].astype(np.int64) * n_l + launch_order[:, None]).ravel()
    cell_params = CellParams(
        snr_db=cells["snr_db"].astype(dtype),
        vmax=np.radians(cells["vmax_deg_s"]).astype(dtype),
        switch_samples=cells["switch_samples"].astype(np.int32),
        anticipate=cells["method"] != "classical",
    )
    return _Plan(grid, config, key_data, seed, noise_key_data, host, cell_params, cell_row, release, order, dtype)


def _chunk_inputs(plan: _Plan, idx: np.ndarray):
    n_l = plan.grid.n_launches
    cell, li = np.divmod(idx, n_l)
    L = plan.launches
    cells = jax.tree_util.tree_map(lambda a: a[cell], plan.cell_params)
    rel = plan.release[plan.cell_row[cell], li]
    return L.p0[li], L.v0[li], L.t_ground[li], L.index[li], rel, cells


def _run_chunks(plan: _Plan, todo: np.ndarray, devices: Sequence | None = None):
    """Yields (episode ids, {var: numpy (m,)}) chunk by chunk (see :func:`rals_jax.sim.rollout.run_chunks`)."""
    yield from run_chunks(
        functools.partial(_chunk_inputs, plan),
        todo,
        plan.noise_key_data,
        plan.config.params,
        plan.config.static,
        devices,
    )


# --------------------------------------------------------------------------- results


def _empty_outcomes(n: int, dtype) -> dict[str, np.ndarray]:
    return {
        "caught": np.zeros(n, bool),
        "cause": np.zeros(n, np.int8),
        "catch_step": np.full(n, -1, np.int16),
        "catch_time_s": np.full(n, np.nan, dtype),
        "min_distance_m": np.full(n, np.nan, dtype),
        "start_time_s": np.full(n, np.nan, dtype),
        "target_error_m": np.full(n, np.nan, dtype),
        "has_target": np.zeros(n, bool),
    }


def _store(flat: dict, idx: np.ndarray, out: dict) -> None:
    for v in OUTCOME_VARS:
        flat[v][idx] = out[v]


def _dataset(plan: _Plan, flat: dict, models_note: str):
    import xarray as xr

    import rals_jax
    from rals_jax.estimate.model_io import config_hash, config_to_dict

    g = plan.grid
    shape = (*g.shape, g.n_launches)
    dims = (*GRID_AXES, "launch")
    attrs_of = {
        "caught": {"long_name": "ball caught"},
        "cause": {
            "long_name": "failure cause",
            "flag_values": np.arange(len(CAUSES), dtype=np.int8),
            "flag_meanings": " ".join(CAUSES),
        },
        "catch_step": {"long_name": "control instant k of the catching interval (-1: not caught)"},
        "catch_time_s": {"long_name": "time of the catch (-1: not caught)", "units": "s"},
        "min_distance_m": {"long_name": "closest ball to end-effector distance in flight", "units": "m"},
        "start_time_s": {"long_name": "first instant the arm moved (-1: never)", "units": "s"},
        "target_error_m": {"long_name": "last target to the true path (-1: no target)", "units": "m"},
        "has_target": {"long_name": "a catch point was ever selected"},
    }
    data = {v: (dims, flat[v].reshape(shape), attrs_of[v]) for v in OUTCOME_VARS}
    L = plan.launches
    data |= {
        "p0": (("launch", "xyz"), L.p0, {"long_name": "true release position", "units": "m"}),
        "v0": (("launch", "xyz"), L.v0, {"long_name": "true release velocity", "units": "m/s"}),
        "t_ground": (("launch",), L.t_ground, {"long_name": "landing time", "units": "s"}),
    }
    cfg = config_to_dict(plan.config)
    coords = {
        "method": np.asarray(g.method, dtype=object),
        "snr_db": ("snr_db", np.asarray(g.snr_db), {"units": "dB"}),
        "vmax_deg_s": ("vmax_deg_s", np.asarray(g.vmax_deg_s), {"units": "deg/s"}),
        "switch_samples": ("switch_samples", np.asarray(g.switch_samples), {"units": "samples"}),
        "launch": ("launch", L.index.astype(np.int64), {"long_name": "stable launch index"}),
        "xyz": np.asarray(["x", "y", "z"], dtype=object),
    }
    attrs = {
        "title": "rals_jax grid evaluation",
        "rals_jax_version": rals_jax.__version__,
        "jax_version": jax.__version__,
        "grid": json.dumps(g.to_dict(), sort_keys=True),
        "config": json.dumps(cfg, sort_keys=True),
        "config_hash": config_hash(cfg),
        "key_data": np.asarray(plan.key_data, np.int64),
        "seed": -1 if plan.seed is None else plan.seed,
        "models": models_note,
        "fingerprint": plan.fingerprint(),
    }
    return xr.Dataset(data, coords=coords, attrs=attrs)


def _models_note(models, model_snr_db) -> str:
    if models is None:
        return "none"
    if isinstance(models, Trained):
        fixed = "" if model_snr_db is None else f", fixed model of {model_snr_db} dB"
        return (
            f"{models.model}, hidden {np.asarray(models.hidden).tolist()}, "
            f"trained at {np.asarray(models.snr_db).tolist()} dB{fixed}"
        )
    return f"predictor function {getattr(models, '__name__', type(models).__name__)}"


# --------------------------------------------------------------------------- entry point


def evaluate_grid(
    grid: Grid | dict,
    config: Config,
    key: jax.Array | int,
    models: Trained | Callable | None = None,
    *,
    launches: Launches | None = None,
    model_snr_db: float | None = None,
    out_dir: str | os.PathLike | None = None,
    progress: bool = False,
    on_chunk: Callable[[int, int], None] | None = None,
    devices: Sequence | None = None,
):
    """Evaluate every cell of a grid on the same launches and noise draws.

    Args:
      grid: the :class:`Grid` (methods, SNRs dB, vmax deg/s, S samples, launches
        per cell), or a dict of those axis values (``Grid(**d)``).
      config: the configuration of everything not swept (:func:`rals_jax.paper`);
        its own snr/vmax/S are ignored.
      key: an int seed or a PRNG key. Launches come from
        ``sample_launches(fold_in(key, GRID_LAUNCHES = 0), n_launches)`` (evaluation stream),
        the noise draws from ``fold_in(key, GRID_NOISE = 1)`` (:mod:`rals_jax.keys`).
      models: for rals cells, a :class:`rals_jax.Trained` (each cell uses the
        model trained at its SNR) or a predictor ``fn((L, 6) obs) -> (6,)``
        (one fixed model).
      launches: use these launches instead of sampling them (``n_launches`` of them).
      model_snr_db: with a ``Trained``, use its model of this SNR for every cell.
      out_dir: resumable sweep: finished chunks go to ``out_dir/chunks``, the
        result to ``out_dir/results.nc``; a rerun continues where it stopped.
      progress: show a tqdm bar over episodes (its rate is episodes/s).
      on_chunk: called ``on_chunk(done, total)`` (episodes) after each chunk.
      devices: devices to shard over (default ``jax.local_devices()``).

    Returns:
      ``xarray.Dataset`` with dims (method, snr_db, vmax_deg_s,
      switch_samples, launch): per-episode :data:`OUTCOME_VARS`, launch
      variables p0, v0 (m, m/s), t_ground (s), and the grid, configuration,
      key and package version as attributes. Reduce it with
      :func:`rals_jax.engine.results.summarize` and :func:`rals_jax.engine.results.paired_split`.
    """
    from tqdm import tqdm

    if on_chunk is not None and not callable(on_chunk):
        raise TypeError("on_chunk must be callable")
    if out_dir is not None:
        # Before planning, which compiles the release-state table.
        _check_dir_entries(os.fspath(out_dir))
    plan = _plan(grid, config, key, models, launches, model_snr_db)
    grid = plan.grid
    note = _models_note(models, model_snr_db)
    n = grid.n_episodes
    flat = _empty_outcomes(n, plan.dtype)
    done = np.zeros(n, bool)
    store = None if out_dir is None else _SweepDir(os.fspath(out_dir), plan)
    if store is not None:
        final = store.finished()
        if final is not None:
            return final
        for idx, out in store.chunks():
            _store(flat, idx, out)
            done[idx] = True
    # The order holds every episode once, so the rest of it is exactly what is missing.
    todo = plan.order[~done[plan.order]]
    n_done = n - todo.size
    bar = tqdm(total=n, initial=n_done, unit="ep", unit_scale=True, disable=not progress, smoothing=0.1)
    try:
        for idx, out in _run_chunks(plan, todo, devices):
            if store is not None:
                store.write_chunk(idx, out)
            _store(flat, idx, out)
            n_done += idx.size
            bar.update(idx.size)
            if on_chunk is not None:
                on_chunk(n_done, n)
    finally:
        bar.close()
    ds = _dataset(plan, flat, note)
    if store is not None:
        store.finish(ds)
    return ds


MANIFEST = "manifest.json"


def _manifest_identity(grid: Grid, config: Config, seed: int | None) -> dict:
    """What a manifest records about the sweep, apart from the outcome fingerprint."""
    from rals_jax.estimate.model_io import config_hash, config_to_dict

    return {"grid": grid.to_dict(), "config_hash": config_hash(config_to_dict(config)), "seed": seed}


def _read_manifest(out_dir: str) -> dict | None:
    path = os.path.join(out_dir, MANIFEST)
    if not os.path.exists(path):
        return None
    try:
        with open(path) as f:
            have = json.load(f)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        raise ValueError(f"{path} is unreadable or corrupt (not JSON); use a new --out directory") from None
    if not isinstance(have, dict):
        raise ValueError(f"{path} is not a sweep manifest (a JSON object); use a new --out directory")
    return have


#: What a results directory may hold: name -> is it a directory.
_DIR_ENTRIES = {MANIFEST: False, "results.nc": False, "summary.csv": False, "models.msgpack": False, "chunks": True}
#: Suffixes of the temporary files (``.tmp-*``) a killed write leaves in a results directory or its chunks.
_TMP_SUFFIXES = (".npz", ".nc", ".json", ".msgpack", ".csv")


def _check_dir_entries(out_dir: str) -> None:
    """A path that exists must be a directory whose known entries have the right kind (file / directory)."""
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        raise ValueError(f"{out_dir} is an existing file, not a results directory; give a directory (--out)")
    for name, is_dir in _DIR_ENTRIES.items():
        p = os.path.join(out_dir, name)
        if os.path.exists(p) and os.path.isdir(p) != is_dir:
            raise ValueError(f"{p} must be a {'directory' if is_dir else 'file'}; move it away or use a new --out")


def check_sweep_dir(out_dir: str | os.PathLike, grid: Grid, config: Config, seed: int | None) -> None:
    """Refuse, before any work (training included), a directory that holds another sweep's results.

    Also refused: a path that is a file, or whose manifest.json, results.nc,
    chunks, ... are of the wrong kind. The full check (the outcome
    fingerprint, which needs the models) runs when :func:`evaluate_grid`
    opens the directory.
    """
    out_dir = os.fspath(out_dir)
    _check_dir_entries(out_dir)
    have = _read_manifest(out_dir)
    if have is None:
        return
    want = _manifest_identity(grid, config, seed)
    if any(have.get(k) != v for k, v in want.items()):
        raise ValueError(f"{out_dir} holds another sweep (grid, configuration or seed differ); use a new --out")


class _SweepDir:
    """A results directory: manifest.json, chunks/*.npz while running, results.nc at the end.

    Files (all written atomically): ``manifest.json`` is written whenever the
    directory is opened or (re)created without one, so a directory deleted
    during a run comes back with it; ``chunks/cNNNNNN.npz`` hold finished
    episodes. A chunk file that cannot be read or is malformed (a disk
    error, a truncated copy) is not an error: it is deleted with a
    RuntimeWarning and its episodes are recomputed (they depend only on the
    key, launch and cell, so the result is the same). A chunk of another
    sweep (its fingerprint differs) is refused. Once ``results.nc`` exists
    the chunk files are deleted, on this run or on the next. The ``.tmp-*``
    files a killed write leaves are deleted when the directory is opened and
    when the result is written (a directory is used by one run at a time).
    """

    RESULTS = "results.nc"

    def __init__(self, path: str, plan: _Plan):
        self.path, self.plan = path, plan
        self.fingerprint = plan.fingerprint()
        _check_dir_entries(path)
        have = _read_manifest(path)
        self._manifest = {"format": "rals_jax.sweep", "version": 1, "fingerprint": self.fingerprint}
        self._manifest |= {"n_episodes": plan.grid.n_episodes} | _manifest_identity(plan.grid, plan.config, plan.seed)
        if have is not None and have.get("fingerprint") != self.fingerprint:
            raise ValueError(
                f"{path} holds another sweep (different grid, configuration, key, launches or models); "
                "use a new --out directory or delete it"
            )
        self._ensure_manifest()
        self._remove_temps()
        os.makedirs(os.path.join(path, "chunks"), exist_ok=True)
        self._next = 1 + max((self._number(p) for p in self._chunk_files()), default=-1)

    def _ensure_manifest(self) -> None:
        """Write manifest.json if it is missing (a new directory, or one deleted while running)."""
        manifest = os.path.join(self.path, MANIFEST)
        if not os.path.exists(manifest):
            os.makedirs(self.path, exist_ok=True)
            text = json.dumps(self._manifest, indent=1)
            atomic_write(manifest, lambda tmp: _write_text(tmp, text), ".json")

    def _remove_temps(self) -> None:
        from rals_jax.fileio import remove_stale_temps

        for folder in (self.path, os.path.join(self.path, "chunks")):
            remove_stale_temps(folder, _TMP_SUFFIXES)

    def _chunk_files(self) -> list[str]:
        import re

        files = glob.glob(os.path.join(glob.escape(self.path), "chunks", "c*.npz"))
        return sorted(p for p in files if re.fullmatch(r"c\d+\.npz", os.path.basename(p)) and os.path.isfile(p))

    @staticmethod
    def _number(p: str) -> int:
        return int(os.path.basename(p)[1:-4])

    def _clean(self) -> None:
        """Delete the chunk files and stale temporary files once results.nc holds everything."""
        for p in self._chunk_files():
            os.unlink(p)
        self._remove_temps()

    def finished(self):
        path = os.path.join(self.path, self.RESULTS)
        if not os.path.exists(path):
            return None
        from rals_jax.engine.results import load_results

        try:
            ds = load_results(path)
        except ValueError as e:
            raise ValueError(f"{e}; delete {path} to recompute it (from the chunk files left, if any)") from None
        if ds.attrs.get("fingerprint") != self.fingerprint:
            raise ValueError(f"{path} is the result of another sweep")
        self._clean()  # a run killed after writing results.nc left them
        return ds

    def _read_chunk(self, p: str):
        """((episode ids, outcomes), None) of a chunk file, or (None, why) if it is unreadable or malformed."""
        import zipfile
        import zlib

        try:
            with np.load(p, allow_pickle=False) as z:
                fingerprint = str(z["fingerprint"])
                idx = np.asarray(z["idx"])
                out = {v: np.asarray(z[v]) for v in OUTCOME_VARS}
        except (OSError, EOFError, ValueError, KeyError, zipfile.BadZipFile, zlib.error) as e:
            return None, f"unreadable: {type(e).__name__}: {e}"
        if fingerprint != self.fingerprint:
            raise ValueError(f"{p} belongs to another sweep; delete it or use a new --out directory")
        n = self.plan.grid.n_episodes
        if idx.ndim != 1 or idx.dtype.kind not in "iu" or (idx.size and (idx.min() < 0 or idx.max() >= n)):
            return None, f"episode ids are not in [0, {n})"
        bad = [v for v in OUTCOME_VARS if out[v].shape != idx.shape]
        if bad:
            return None, f"{bad} do not have one value per episode id"
        return (idx, out), None

    def chunks(self):
        import warnings

        for p in self._chunk_files():
            got, why = self._read_chunk(p)
            if got is None:
                warnings.warn(
                    f"{p}: corrupt chunk file ({why}); deleting it, its episodes are recomputed",
                    RuntimeWarning,
                    stacklevel=3,
                )
                os.unlink(p)
                continue
            yield got

    def write_chunk(self, idx: np.ndarray, out: dict) -> None:
        self._ensure_manifest()
        path = os.path.join(self.path, "chunks", f"c{self._next:06d}.npz")
        self._next += 1

        def write(tmp):
            with open(tmp, "wb") as f:
                np.savez(f, idx=idx, fingerprint=np.asarray(self.fingerprint), **out)

        atomic_write(path, write, ".npz")

    def finish(self, ds) -> None:
        from rals_jax.engine.results import save_results

        self._ensure_manifest()
        save_results(ds, os.path.join(self.path, self.RESULTS))
        self._clean()


def _write_text(path: str, text: str) -> None:
    with open(path, "w") as f:
        f.write(text)


__all__ = ["GRID_AXES", "OUTCOME_VARS", "Grid", "check_sweep_dir", "evaluate_grid"]
