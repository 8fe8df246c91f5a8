"""Sweep files (TOML) and ``rals-jax sweep``: a named grid, the models it needs, a results directory.

A sweep file::

    name = "fig15"
    description = "Paper Fig. 15: success vs joint-velocity limit"
    seed = 0                       # grid key (launches, noise); training key too

    [grid]
    method = ["classical", "rals"]
    snr_db = [40.0]                # dB
    vmax_deg_s = { start = 45.0, stop = 225.0, step = 22.5 }   # inclusive range, deg/s
    switch_samples = [20]          # samples
    n_launches = 1000

    [model]                        # for rals cells (optional section)
    kind = "model2"                # or "model1"
    hidden = 5
    seeds = 1                      # restarts; the best validation loss is kept
    max_iter = 5000
    patience = 250
    # fixed_snr_db = 40.0          # one model for every cell, instead of one per SNR
    # file = "models.msgpack"      # load instead of training (relative to the sweep file)

    [config]                       # keyword overrides of rals_jax.paper()
    # catch_radius_m = 0.02

Any axis is a list or an inclusive ``{start, stop, step}`` range.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from typing import Any

import numpy as np

from rals_jax._io import atomic_write
from rals_jax.config import Config, paper
from rals_jax.grid import GRID_AXES, Grid, check_sweep_dir

#: Keys of the [model] table, with defaults.
MODEL_DEFAULTS = {
    "kind": "model2",
    "hidden": 5,
    "seeds": 1,
    "max_iter": 5000,
    "patience": 250,
    "fixed_snr_db": None,
    "file": None,
}
#: fold_in tag of the training key derived from the sweep seed.
TRAIN_TAG = 2


@dataclasses.dataclass(frozen=True)
class Sweep:
    """A parsed sweep file.

    Attributes:
      name, description: labels.
      grid: the :class:`rals_jax.Grid`.
      seed: PRNG seed of the grid (and of the training of its models).
      model: the [model] table with defaults filled in.
      config_overrides: keyword arguments of :func:`rals_jax.paper`.
      path: the file it came from (None if built in code).
    """

    name: str
    description: str
    grid: Grid
    seed: int = 0
    model: dict = dataclasses.field(default_factory=lambda: dict(MODEL_DEFAULTS))
    config_overrides: dict = dataclasses.field(default_factory=dict)
    path: str | None = None

    def config(self) -> Config:
        """The sweep's configuration (validated by :func:`rals_jax.paper`)."""
        return paper(**self.config_overrides)

    def with_launches(self, n: int) -> Sweep:
        """The same sweep with ``n`` launches per cell."""
        return dataclasses.replace(self, grid=Grid(**{**self.grid.to_dict(), "n_launches": n}))


def _expand(name: str, value: Any, where: str) -> list:
    if isinstance(value, dict):
        extra = set(value) - {"start", "stop", "step"}
        if extra or not {"start", "stop", "step"} <= set(value):
            raise ValueError(f"{where}: range for {name!r} needs exactly start, stop, step; got {sorted(value)}")
        start, stop, step = (value[k] for k in ("start", "stop", "step"))
        for k, v in (("start", start), ("stop", stop), ("step", step)):
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise ValueError(f"{where}: {name}.{k} must be a number, got {v!r}")
        if step <= 0 or stop < start:
            raise ValueError(f"{where}: range for {name!r} needs step > 0 and stop >= start")
        n = int(math.floor((stop - start) / step + 1e-9)) + 1
        vals = [start + i * step for i in range(n)]
        if all(isinstance(v, int) for v in (start, stop, step)):
            return [int(v) for v in vals]
        return [round(float(v), 9) for v in vals]
    if isinstance(value, list):
        return value
    return [value]


def parse_sweep(text: str, path: str | None = None) -> Sweep:
    """Parse the TOML text of a sweep file (see the module docstring).

    Raises:
      ValueError: bad TOML, unknown keys, or invalid grid values.
    """
    where = path or "<sweep>"
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{where}: not valid TOML: {e}") from None
    unknown = set(d) - {"name", "description", "seed", "grid", "model", "config"}
    if unknown:
        raise ValueError(f"{where}: unknown top-level key(s) {sorted(unknown)}")
    if "grid" not in d or not isinstance(d["grid"], dict):
        raise ValueError(f"{where}: a [grid] table is required")
    g = dict(d["grid"])
    unknown = set(g) - set(GRID_AXES) - {"n_launches"}
    if unknown:
        raise ValueError(f"{where}: unknown [grid] key(s) {sorted(unknown)}; axes are {GRID_AXES} and n_launches")
    missing = set(GRID_AXES) - set(g)
    if missing:
        raise ValueError(f"{where}: [grid] needs {sorted(missing)}")
    axes = {a: _expand(a, g[a], where) for a in GRID_AXES}
    try:
        grid = Grid(**axes, n_launches=g.get("n_launches", 1000))
    except ValueError as e:
        raise ValueError(f"{where}: {e}") from None
    model = dict(MODEL_DEFAULTS)
    m = d.get("model", {})
    unknown = set(m) - set(MODEL_DEFAULTS)
    if unknown:
        raise ValueError(f"{where}: unknown [model] key(s) {sorted(unknown)}")
    model |= m
    if model["file"] is not None and path is not None and not os.path.isabs(model["file"]):
        model["file"] = os.path.join(os.path.dirname(os.path.abspath(path)), model["file"])
    seed = d.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"{where}: seed must be a non-negative integer, got {seed!r}")
    sweep = Sweep(
        name=str(d.get("name", os.path.splitext(os.path.basename(where))[0])),
        description=str(d.get("description", "")),
        grid=grid,
        seed=seed,
        model=model,
        config_overrides=dict(d.get("config", {})),
        path=path,
    )
    try:
        cfg = sweep.config()
    except (TypeError, ValueError) as e:
        raise ValueError(f"{where}: [config]: {e}") from None
    grid.check(cfg.static)
    return sweep


def load_sweep(path: str | os.PathLike) -> Sweep:
    """Read and validate a sweep file."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ValueError(f"no sweep file {path!r}")
    with open(path, encoding="utf-8") as f:
        return parse_sweep(f.read(), path)


def model_snrs(sweep: Sweep) -> list[float]:
    """The training SNRs the sweep's rals cells need (dB); empty without rals."""
    if "rals" not in sweep.grid.method:
        return []
    fixed = sweep.model["fixed_snr_db"]
    return [float(fixed)] if fixed is not None else list(sweep.grid.snr_db)


def get_models(sweep: Sweep, out_dir: str | None = None, log=print):
    """Load or train the models the sweep needs (None when it has no rals cells); see :func:`models_for`."""
    snrs = model_snrs(sweep)
    if not snrs:
        return None
    return models_for(snrs, sweep.config(), sweep.seed, sweep.model, out_dir, log)


def models_for(snrs, config: Config, seed: int = 0, model: dict | None = None, out_dir: str | None = None, log=print):
    """The models at ``snrs`` (dB) as a [model] table describes them: loaded, reused or trained.

    With ``model["file"]`` the file is loaded (it must cover the SNRs and the
    hidden width). Otherwise ``out_dir/models.msgpack`` is reused if it
    covers them, else the models are trained (one vmapped call over the
    SNRs, key ``fold_in(key(seed), TRAIN_TAG)``) and saved there.

    Args:
      snrs: training SNRs, dB. config: the configuration (L, noise).
      seed: the sweep seed. model: the [model] table (defaults :data:`MODEL_DEFAULTS`).
      out_dir: cache folder, or None.
    """
    import jax

    from rals_jax.model_io import load_models, save_models
    from rals_jax.training import train_models

    m = dict(MODEL_DEFAULTS) | dict(model or {})
    snrs = [float(s) for s in snrs]

    def covers(tr) -> bool:
        return not tr.missing_snrs(snrs) and int(m["hidden"]) in tr.hidden.tolist()

    if m["file"] is not None:
        if not os.path.isfile(m["file"]):
            raise ValueError(f"no model file {os.fspath(m['file'])!r}")
        tr = load_models(m["file"], config=config)
        if not covers(tr):
            raise ValueError(
                f"{m['file']} has models for SNR {tr.snr_db.tolist()} dB, hidden {tr.hidden.tolist()}; "
                f"needed: SNR {snrs} dB, hidden {m['hidden']}"
            )
        log(f"models: loaded {m['file']}")
        return tr
    cache = None if out_dir is None else os.path.join(out_dir, "models.msgpack")
    if cache is not None and os.path.exists(cache):
        tr = load_models(cache, config=config)
        if covers(tr) and tr.model == m["kind"]:
            log(f"models: reusing {cache}")
            return tr
    log(f"models: training {m['kind']} (H = {m['hidden']}, {m['seeds']} seed(s)) at {snrs} dB ...")
    key = jax.random.fold_in(jax.random.key(seed), TRAIN_TAG)
    tr = train_models(
        key,
        config,
        snrs,
        hidden=int(m["hidden"]),
        seeds=int(m["seeds"]),
        model=m["kind"],
        max_iter=int(m["max_iter"]),
        patience=int(m["patience"]),
    )
    if cache is not None:
        os.makedirs(out_dir, exist_ok=True)
        save_models(cache, tr)
    return tr


def check_out_dir(sweep: Sweep, out_dir: str) -> None:
    """Refuse, before any training, a directory that holds another sweep's results."""
    check_sweep_dir(out_dir, sweep.grid, sweep.config(), sweep.seed)


def run_sweep(sweep: Sweep, out_dir: str, progress: bool = True, log=print, **kw):
    """Train/load models, evaluate the grid resumably into ``out_dir``, write a summary.

    Returns:
      the result ``xarray.Dataset`` (also ``out_dir/results.nc``); the
      per-cell table goes to ``out_dir/summary.csv``.
    """
    from rals_jax.grid import evaluate_grid
    from rals_jax.results import summarize

    cfg = sweep.config()
    check_out_dir(sweep, out_dir)
    models = get_models(sweep, out_dir, log)
    if models is not None and len(models.hidden) > 1:
        raise ValueError("a sweep uses one hidden width; the model file has several")
    fixed = sweep.model["fixed_snr_db"] if models is not None else None
    ds = evaluate_grid(
        sweep.grid, cfg, sweep.seed, models, model_snr_db=fixed, out_dir=out_dir, progress=progress, **kw
    )
    s = summarize(ds)
    cols = ["successes", "success_rate", "success_low", "success_high", "bad_prediction_rate", "no_time_rate"]
    table = s[cols].to_dataframe()[cols]
    atomic_write(os.path.join(out_dir, "summary.csv"), lambda tmp: table.to_csv(tmp), ".csv")
    return ds


def paper_grids(n_launches: int = 1000) -> dict[str, Grid]:
    """The paper's figure slices (docs/model.md §10) and their Cartesian product, as grids.

    The files in ``sweeps/`` define the same grids (a test checks it).
    """
    methods = ("classical", "rals")
    snrs = tuple(float(v) for v in np.arange(30.0, 61.0, 2.0))
    vmaxs = tuple(float(v) for v in np.arange(45.0, 225.1, 22.5))
    n = n_launches
    return {
        "fig11_12": Grid(methods, (40.0,), (90.0, 135.0, 180.0), tuple(range(1, 41)), n),
        "fig13_14": Grid(methods, snrs, (90.0, 135.0), (20,), n),
        "fig15": Grid(methods, (40.0,), vmaxs, (20,), n),
        "full": Grid(methods, snrs, vmaxs, tuple(range(1, 41)), n),
    }
