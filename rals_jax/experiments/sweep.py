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
    optimizer = "lbfgs"            # or "adam"
    max_iter = 5000
    patience = 250
    # fixed_snr_db = 40.0          # one model for every cell, instead of one per SNR
    # file = "models.msgpack"      # load instead of training (relative to the sweep file)

    [config]                       # keyword overrides of rals_jax.paper()
    # catch_radius_m = 0.02

Any axis is a list or an inclusive ``{start, stop, step}`` range. Instead
of the paper's four keys, ``[grid]`` may hold a ``[grid.axes]`` table of any
axes (:func:`rals_jax.axis_names`: ``method`` plus any traced parameter by
its path, SI units; vector fields take lists of three numbers)::

    [grid]
    n_launches = 500
    [grid.axes]
    method = ["classical", "oracle"]
    catch_radius = [0.01, 0.02, 0.04]        # m
    "robot.links" = [[0.1, 0.3, 0.3], [0.1, 0.35, 0.35]]   # m

Bad input is refused before anything is expanded, trained or compiled, with
a ValueError naming the file, the key and the allowed range: an axis has
at most :data:`MAX_AXIS_VALUES` values (a range's length is computed from
start/stop/step before it is built), a grid at most :data:`MAX_EPISODES`
episodes, ``seed`` is in [0, 2**32), the ``[model]`` integers are in
:data:`MODEL_INT_RANGES`, and ``[config]`` values have the types of
:func:`rals_jax.paper`'s keywords (``robot`` / ``launch``: tables of
:func:`rals_jax.config.make_robot` / :func:`~rals_jax.config.make_launch_box` arguments).

Models (:func:`models_for`): a model file must be the model the sweep asks
for, or it is refused with the fields that differ. Always compared: the
kind, the hidden width (one), the SNRs (covered), and the configuration
the training data came from (every :func:`rals_jax.estimate.model_io.config_to_dict`
field except the grid axes and the evaluation-only ones,
:data:`EVAL_ONLY_FIELDS`; L included). An explicit file (``[model] file``,
``--models``) must also match the training-run settings (``seeds``,
``optimizer``, ``max_iter``, ``patience``) that the sweep file states; a
directory's cached ``models.msgpack`` must match all of them, defaults
included, plus the split sizes and the training key, or the sweep is
refused before any training (delete the file to retrain).
"""

from __future__ import annotations

import dataclasses
import errno
import inspect
import math
import os
import tempfile
import tomllib
from typing import Any

import numpy as np

from rals_jax.config import Config, StaticConfig, is_integer_number, is_real_number, make_launch_box, make_robot, paper
from rals_jax.engine.axes import GRID_AXES, MAX_GRID_EPISODES, Grid, check_axis_name
from rals_jax.engine.store import check_sweep_dir
from rals_jax.fileio import TMP_PREFIX, atomic_write
from rals_jax.keys import SWEEP_TRAINING

#: Keys of the [model] table, with defaults.
MODEL_DEFAULTS = {
    "kind": "model2",
    "hidden": 5,
    "seeds": 1,
    "optimizer": "lbfgs",
    "max_iter": 5000,
    "patience": 250,
    "fixed_snr_db": None,
    "file": None,
}
#: Allowed (inclusive) ranges of the [model] integers.
MODEL_INT_RANGES = {"hidden": (1, 1000), "seeds": (1, 1000), "max_iter": (1, 1_000_000), "patience": (1, 1_000_000)}
#: [model] keys of how a net was fit (compared with an explicit model file only where the sweep file states them).
RUN_KEYS = ("seeds", "optimizer", "max_iter", "patience")
#: Most values of one grid axis (a range's length is checked before it is built).
MAX_AXIS_VALUES = 100_000
#: Most episodes (cells x launches) of one sweep: the grid's own cap.
MAX_EPISODES = MAX_GRID_EPISODES
#: Seeds are in [0, SEED_LIMIT): jax.random.key keeps 32 bits of a seed, so 2**32 would be seed 0 again.
SEED_LIMIT = 2**32
#: config_to_dict fields that do not change the trained models (grid axes, evaluation-only settings).
EVAL_ONLY_FIELDS = (
    "params.snr_db",
    "params.vmax",
    "params.switch_samples",
    "params.catch_radius",
    "params.hold_tol",
    "static.chunk",
    "static.search",
    "static.coarse",
    "static.fine",
    "static.lookahead_steps",
)


@dataclasses.dataclass(frozen=True)
class Sweep:
    """A parsed sweep file.

    Attributes:
      name, description: labels.
      grid: the :class:`rals_jax.Grid`.
      seed: PRNG seed of the grid (and of the training of its models).
      model: the [model] table with defaults filled in.
      config_overrides: keyword arguments of :func:`rals_jax.paper` (``robot`` /
        ``launch`` may be tables of make_robot / make_launch_box arguments).
      path: the file it came from (None if built in code).
      model_keys: the [model] keys the sweep file states (an explicit model
        file must match those of :data:`RUN_KEYS`); None: every key of ``model``.
    """

    name: str
    description: str
    grid: Grid
    seed: int = 0
    model: dict = dataclasses.field(default_factory=lambda: dict(MODEL_DEFAULTS))
    config_overrides: dict = dataclasses.field(default_factory=dict)
    path: str | None = None
    model_keys: tuple | None = None

    def config(self) -> Config:
        """The sweep's configuration (validated by :func:`rals_jax.paper`)."""
        kw = dict(self.config_overrides)
        for name, make in (("robot", make_robot), ("launch", make_launch_box)):
            if isinstance(kw.get(name), dict):
                kw[name] = make(**kw[name])
        return paper(**kw)

    def with_launches(self, n: int) -> Sweep:
        """The same sweep with ``n`` launches per cell (1 <= n, at most :data:`MAX_EPISODES` episodes in all)."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"launches per cell must be an integer >= 1, got {n!r}")
        grid = self.grid.with_launches(int(n))
        _check_size(grid, "launches per cell")
        return dataclasses.replace(self, grid=grid)


def _check_size(grid: Grid, where: str) -> None:
    if grid.n_episodes > MAX_EPISODES:
        raise ValueError(
            f"{where}: the grid has {grid.n_cells:,} cells x {grid.n_launches:,} launches = {grid.n_episodes:,} "
            f"episodes; at most {MAX_EPISODES:,} are allowed"
        )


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
        # The length first: a tiny step must not build billions of values before a check.
        q = (stop - start) / step
        if not math.isfinite(q) or q + 1 > MAX_AXIS_VALUES:
            raise ValueError(
                f"{where}: range for {name!r} ({start} to {stop} in steps of {step}) has more than "
                f"{MAX_AXIS_VALUES:,} values; at most {MAX_AXIS_VALUES:,} per axis are allowed"
            )
        n = int(math.floor(q + 1e-9)) + 1
        vals = [start + i * step for i in range(n)]
        if all(isinstance(v, int) for v in (start, stop, step)):
            return [int(v) for v in vals]
        return [round(float(v), 9) for v in vals]
    if isinstance(value, list):
        if len(value) > MAX_AXIS_VALUES:
            raise ValueError(
                f"{where}: axis {name!r} has {len(value):,} values; at most {MAX_AXIS_VALUES:,} are allowed"
            )
        return value
    return [value]


def check_model_table(model: dict, where: str = "[model]") -> dict:
    """Validate a [model] table (defaults filled in); returns it normalised.

    Raises:
      ValueError: an unknown key, or a value of the wrong type or out of its
        range (:data:`MODEL_INT_RANGES`; kind in ``rals_jax.estimate.anticipation.MODELS``,
        optimizer in ``rals_jax.estimate.training.OPTIMIZERS``, ``fixed_snr_db`` a finite
        number of dB or absent, ``file`` a path or absent).
    """
    from rals_jax.estimate.anticipation import MODELS
    from rals_jax.estimate.training import OPTIMIZERS

    if not isinstance(model, dict):
        raise ValueError(f"{where} must be a table, got {type(model).__name__}")
    unknown = set(model) - set(MODEL_DEFAULTS)
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {sorted(unknown)}; keys are {sorted(MODEL_DEFAULTS)}")
    m = dict(MODEL_DEFAULTS) | model
    for k, choices in (("kind", MODELS), ("optimizer", OPTIMIZERS)):
        if not isinstance(m[k], str) or m[k] not in choices:
            raise ValueError(f"{where}: {k} must be one of {list(choices)}, got {m[k]!r}")
    for k, (lo, hi) in MODEL_INT_RANGES.items():
        if not is_integer_number(m[k]) or not lo <= m[k] <= hi:
            raise ValueError(f"{where}: {k} must be an integer in [{lo}, {hi:,}], got {m[k]!r}")
        m[k] = int(m[k])
    f = m["fixed_snr_db"]
    if f is not None:
        if not is_real_number(f) or not math.isfinite(f):
            raise ValueError(f"{where}: fixed_snr_db must be a finite number (dB), got {f!r}")
        m["fixed_snr_db"] = float(f)
    if m["file"] is not None:
        if not isinstance(m["file"], (str, os.PathLike)) or not os.fspath(m["file"]):
            raise ValueError(f"{where}: file must be a path (a string), got {m['file']!r}")
        m["file"] = os.fspath(m["file"])
    return m


_PAPER_TABLES = {"robot": "rals_jax.config.make_robot", "launch": "rals_jax.config.make_launch_box"}


def _paper_keywords() -> dict[str, str]:
    """paper()'s keyword arguments and their [config] kind ("float", "int" or "table"), from its signature.

    Read off the signature so that a traced field paper() gains is a [config]
    key at once (the world of docs/model.md §11 was missing from a copied list).
    """
    kinds = {}
    for name, p in inspect.signature(paper).parameters.items():
        if p.kind is inspect.Parameter.VAR_KEYWORD:
            continue  # the static overrides: StaticConfig's fields
        kinds[name] = "table" if name in _PAPER_TABLES else str(p.annotation)
    return kinds


def _check_config_table(c: Any, where: str) -> dict:
    """[config]: known :func:`rals_jax.paper` keywords with values of their types (before paper() sees them)."""
    if not isinstance(c, dict):
        raise ValueError(f"{where}: [config] must be a table of rals_jax.paper() keyword arguments, got {c!r}")
    static = {f.name: f.type for f in dataclasses.fields(StaticConfig)}
    kinds = _paper_keywords() | static
    unknown = set(c) - set(kinds)
    if unknown:
        raise ValueError(f"{where}: unknown [config] key(s) {sorted(unknown)}; keys are {sorted(kinds)}")
    for k, v in c.items():
        kind = kinds[k]
        if kind == "float" and not (is_real_number(v) and math.isfinite(v)):
            raise ValueError(f"{where}: [config] {k} must be a finite number, got {v!r}")
        # Types only: the ranges are paper()'s (docs/model.md), checked right after.
        if kind == "int" and not is_integer_number(v):
            raise ValueError(f"{where}: [config] {k} must be an integer, got {v!r}")
        if kind == "str" and not isinstance(v, str):
            raise ValueError(f"{where}: [config] {k} must be a string, got {v!r}")
        if kind == "table" and not isinstance(v, dict):
            raise ValueError(f"{where}: [config] {k} must be a table of {_PAPER_TABLES[k]}() arguments, got {v!r}")
    return dict(c)


def parse_sweep(text: str, path: str | None = None) -> Sweep:
    """Parse the TOML text of a sweep file (see the module docstring).

    Raises:
      ValueError: bad TOML, unknown keys, values of the wrong type or out of
        range, or a grid too large (all before anything is built).
    """
    where = path or "<sweep>"
    if not isinstance(text, str):
        raise TypeError(f"parse_sweep needs the TOML text as a str, got {type(text).__name__}")
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{where}: not valid TOML: {e}") from None
    unknown = set(d) - {"name", "description", "seed", "grid", "model", "config"}
    if unknown:
        raise ValueError(f"{where}: unknown top-level key(s) {sorted(unknown)}")
    for k in ("name", "description"):
        if k in d and not isinstance(d[k], str):
            raise ValueError(f"{where}: {k} must be a string, got {d[k]!r}")
    if "grid" not in d or not isinstance(d["grid"], dict):
        raise ValueError(f"{where}: a [grid] table is required")
    grid = _parse_grid(d["grid"], where)
    _check_size(grid, where)
    m = d.get("model", {})
    model = check_model_table(m, f"{where}: [model]")
    if model["file"] is not None and path is not None and not os.path.isabs(model["file"]):
        model["file"] = os.path.join(os.path.dirname(os.path.abspath(path)), model["file"])
    seed = d.get("seed", 0)
    if not is_integer_number(seed) or not 0 <= seed < SEED_LIMIT:
        raise ValueError(f"{where}: seed must be an integer in [0, 2**32 - 1], got {seed!r}")
    sweep = Sweep(
        name=str(d.get("name", os.path.splitext(os.path.basename(where))[0])),
        description=str(d.get("description", "")),
        grid=grid,
        seed=seed,
        model=model,
        config_overrides=_check_config_table(d.get("config", {}), where),
        path=path,
        model_keys=tuple(sorted(m)),
    )
    try:
        cfg = sweep.config()
    except (TypeError, ValueError) as e:
        raise ValueError(f"{where}: [config]: {e}") from None
    try:
        grid.check(cfg)
    except ValueError as e:
        raise ValueError(f"{where}: {e}") from None
    return sweep


def _parse_grid(table: dict, where: str) -> Grid:
    """The [grid] table: the paper's four axes by name, or any axes in a [grid.axes] table; and n_launches."""
    g = dict(table)
    n_launches = g.get("n_launches", 1000)
    if not is_integer_number(n_launches) or not 1 <= n_launches <= MAX_EPISODES:
        raise ValueError(f"{where}: [grid] n_launches must be an integer in [1, {MAX_EPISODES:,}], got {n_launches!r}")
    if "axes" in g:
        # [grid.axes]: any axes by name, in the file's order ("robot.links" quoted).
        unknown = set(g) - {"axes", "n_launches"}
        if unknown:
            raise ValueError(f"{where}: with [grid.axes], [grid] holds only n_launches; got {sorted(unknown)}")
        if not isinstance(g["axes"], dict):
            raise ValueError(f"{where}: [grid.axes] must be a table of axis = values")
        try:
            for name in g["axes"]:
                check_axis_name(name)
            axes = {a: _expand(a, v, where) for a, v in g["axes"].items()}
            grid = Grid(axes=axes, n_launches=n_launches)
        except (TypeError, ValueError) as e:
            raise ValueError(f"{where}: [grid.axes]: {e}") from None
    else:
        unknown = set(g) - set(GRID_AXES) - {"n_launches"}
        if unknown:
            raise ValueError(
                f"{where}: unknown [grid] key(s) {sorted(unknown)}; axes are {GRID_AXES} and n_launches "
                "(any other axis: a [grid.axes] table)"
            )
        missing = set(GRID_AXES) - set(g)
        if missing:
            raise ValueError(f"{where}: [grid] needs {sorted(missing)}")
        axes = {a: _expand(a, g[a], where) for a in GRID_AXES}
        try:
            grid = Grid(**axes, n_launches=n_launches)
        except ValueError as e:
            raise ValueError(f"{where}: {e}") from None
    return grid


def load_sweep(path: str | os.PathLike) -> Sweep:
    """Read and validate a sweep file."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ValueError(f"no sweep file {path!r}")
    with open(path, "rb") as f:
        data = f.read()
    try:
        # TOML is UTF-8 (a leading byte-order mark, as some editors write, is allowed).
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        kind = (
            "UTF-16 text"
            if data[:2] in (b"\xff\xfe", b"\xfe\xff")
            else f"byte {data[e.start]:#04x} at offset {e.start}"
        )
        raise ValueError(f"{path}: not a UTF-8 TOML sweep file ({kind}); save it as UTF-8 text") from None
    return parse_sweep(text, path)


def model_snrs(sweep: Sweep) -> list[float]:
    """The training SNRs the sweep's rals cells need (dB); empty without rals."""
    if not any(m.needs_predictor for m in sweep.grid.methods):
        return []
    fixed = sweep.model["fixed_snr_db"]
    if fixed is not None:
        return [float(fixed)]
    return list(sweep.grid["snr_db"]) if "snr_db" in sweep.grid.names else [float(sweep.config().params.snr_db)]


def get_models(sweep: Sweep, out_dir: str | None = None, log=print):
    """Load or train the models the sweep needs (None when it has no rals cells); see :func:`models_for`."""
    snrs = model_snrs(sweep)
    if not snrs:
        return None
    asked = sweep.model if sweep.model_keys is None else sweep.model_keys
    return models_for(snrs, sweep.config(), sweep.seed, sweep.model, out_dir, log, asked=asked)


def _training_key_data(seed: int) -> list[int]:
    """The uint32 words of the training key ``fold_in(key(seed), SWEEP_TRAINING)``."""
    import jax

    key = jax.random.fold_in(jax.random.key(seed), SWEEP_TRAINING)
    return [int(v) for v in np.asarray(jax.random.key_data(key)).reshape(-1)]


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out |= _flat(v, f"{prefix}{k}.")
        else:
            out[f"{prefix}{k}"] = v
    return out


def _same(a, b) -> bool:
    """Equal, numbers to 1e-9 relative (a file rebuilds its angles from degrees: last-bit changes)."""
    if isinstance(a, str) or isinstance(b, str) or a is None or b is None:
        return a == b
    try:
        x, y = np.asarray(a, np.float64), np.asarray(b, np.float64)
    except (TypeError, ValueError):
        return a == b
    return x.shape == y.shape and bool(np.allclose(x, y, rtol=1e-9, atol=1e-12))


def model_mismatch(tr, snrs, config: Config, model: dict, compare=(), key_data=None, sizes=None) -> list[str]:
    """What keeps ``tr`` from being the models a sweep asks for: "field: file X, sweep Y" items (empty: it is).

    Args:
      tr: the :class:`rals_jax.TrainedModels`.
      snrs: training SNRs needed, dB (``tr`` must cover them).
      config: the sweep's configuration; the training-relevant fields
        (all but :data:`EVAL_ONLY_FIELDS`) must equal the file's.
      model: the [model] table (:func:`check_model_table`); kind and hidden
        are always compared.
      compare: further [model] keys to compare (of :data:`RUN_KEYS`).
      key_data: if given, the training key's words the file must record.
      sizes: if given, the (train, val, test) split sizes the file must have.
    """
    from rals_jax.estimate.model_io import config_to_dict

    diffs = []
    if tr.model != model["kind"]:
        diffs.append(f"kind: file {tr.model!r}, sweep {model['kind']!r}")
    hidden = np.asarray(tr.hidden).tolist()
    if hidden != [model["hidden"]]:
        diffs.append(f"hidden: file {hidden}, sweep {model['hidden']}")
    missing = tr.missing_snrs(snrs)
    if missing:
        diffs.append(f"snr_db: file {np.asarray(tr.snr_db).tolist()} dB lacks {missing} dB")
    have, want = _flat(config_to_dict(tr.config)), _flat(config_to_dict(config))
    bad = [
        k for k in sorted(set(have) | set(want)) if k not in EVAL_ONLY_FIELDS and not _same(have.get(k), want.get(k))
    ]
    for k in bad[:4]:
        diffs.append(f"config {k.split('.', 1)[-1]}: file {have.get(k)}, sweep {want.get(k)}")
    if len(bad) > 4:
        diffs.append(f"config: {len(bad) - 4} more field(s)")
    opts = tr.options if isinstance(tr.options, dict) else {}
    for k in compare:
        if k == "seeds":
            got, need = np.asarray(tr.seeds).tolist(), list(range(model["seeds"]))
            if got != need:
                diffs.append(f"seeds: file {len(got)} restart(s) {got}, sweep {model['seeds']}")
        elif opts.get(k) != model[k]:
            diffs.append(f"{k}: file {opts.get(k, 'not recorded')!r}, sweep {model[k]!r}")
    if sizes is not None and opts.get("sizes") != list(sizes):
        diffs.append(f"split sizes: file {opts.get('sizes', 'not recorded')}, sweep {list(sizes)}")
    if key_data is not None and opts.get("key_data") != list(key_data):
        if "key_data" not in opts:
            diffs.append("training key: not recorded in the file (written by an older rals_jax)")
        else:
            diffs.append(f"training key: file {opts['key_data']}, sweep {list(key_data)} (another seed)")
    return diffs


def _cached(cache: str, snrs, config: Config, m: dict, seed: int):
    """The out-dir cache if it is exactly what this sweep would train; None if absent; ValueError if it differs."""
    from rals_jax.estimate.datasets import PAPER_SPLITS
    from rals_jax.estimate.model_io import load_models

    if not os.path.exists(cache):
        return None
    try:
        tr = load_models(cache)
    except ValueError as e:
        raise ValueError(f"{e}; delete it (the models are then retrained) or use a new --out") from None
    diffs = model_mismatch(tr, snrs, config, m, RUN_KEYS, _training_key_data(seed), PAPER_SPLITS)
    if diffs:
        raise ValueError(
            f"{cache} holds models trained with other settings ({'; '.join(diffs)}); delete it (the models are "
            "then retrained), use a new --out, or pass it as --models to use it as it is"
        )
    return tr


def _make_dir(out_dir: str) -> None:
    """Create the results directory (before any work), or say why it cannot be."""
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        raise ValueError(f"--out {out_dir!r} is an existing file, not a directory; give a directory")
    try:
        os.makedirs(out_dir, exist_ok=True)
    except OSError as e:
        raise ValueError(f"cannot create the results directory {out_dir!r}: {e.strerror or e}") from None
    if not os.access(out_dir, os.W_OK | os.X_OK):
        raise ValueError(f"the results directory {out_dir!r} is not writable")


def models_for(
    snrs,
    config: Config,
    seed: int = 0,
    model: dict | None = None,
    out_dir: str | None = None,
    log=print,
    *,
    asked=(),
):
    """The models at ``snrs`` (dB) as a [model] table describes them: loaded, reused or trained.

    With ``model["file"]`` the file is loaded; it must match the table (see
    :func:`model_mismatch`: kind, hidden, SNRs, training configuration, and
    the keys of :data:`RUN_KEYS` named in ``asked``). Otherwise
    ``out_dir/models.msgpack`` is reused if it is exactly what would be
    trained (every setting, the split sizes and the training key; a cache
    that differs is refused, never silently replaced), else the models are
    trained (one vmapped call over the SNRs, key
    ``fold_in(key(seed), SWEEP_TRAINING)``, recorded in the file) and saved there.

    Args:
      snrs: training SNRs, dB. config: the configuration (L, noise).
      seed: the sweep seed, in [0, 2**32). model: the [model] table (defaults :data:`MODEL_DEFAULTS`).
      out_dir: cache folder, or None.
      asked: the [model] keys the caller states (a sweep file's; those of
        :data:`RUN_KEYS` are compared with an explicit file).

    Raises:
      ValueError: a bad table, SNR or seed, or a model file that does not
        match (all before any training).
    """
    from rals_jax.estimate.model_io import save_models

    m = check_model_table(dict(model or {}))
    snrs = _check_snrs(snrs)
    if not is_integer_number(seed) or not 0 <= seed < SEED_LIMIT:
        raise ValueError(f"seed must be an integer in [0, 2**32 - 1], got {seed!r}")
    if m["file"] is not None:
        return _load_model_file(m, snrs, config, asked, log)
    cache = None if out_dir is None else os.path.join(os.fspath(out_dir), "models.msgpack")
    if cache is not None:
        tr = _cached(cache, snrs, config, m, seed)
        if tr is not None:
            log(f"models: reusing {cache}")
            return tr
        _make_dir(os.fspath(out_dir))  # before training: a bad --out must not cost a training
    tr = _train_for_sweep(m, snrs, config, seed, log)
    if cache is not None:
        save_models(cache, tr)
    return tr


def _check_snrs(snrs) -> list[float]:
    """The training SNRs (dB) as a list of floats: one number or a 1-D sequence of finite reals."""
    snrs = list(snrs) if not isinstance(snrs, (str, bytes)) and np.ndim(snrs) == 1 else [snrs]
    if not snrs or not all(is_real_number(s) and math.isfinite(s) for s in snrs):
        raise ValueError(f"snrs must be finite numbers (dB), got {snrs!r}")
    return [float(s) for s in snrs]


def _load_model_file(m: dict, snrs: list[float], config: Config, asked, log):
    """The [model] table's ``file``, loaded and refused unless it is the model the table describes.

    Only the keys of :data:`RUN_KEYS` the caller states (``asked``) are compared: an explicit file
    is used as it is for everything the sweep does not ask for.
    """
    from rals_jax.estimate.model_io import load_models

    if not os.path.isfile(m["file"]):
        raise ValueError(f"no model file {m['file']!r}")
    tr = load_models(m["file"], config=config)
    diffs = model_mismatch(tr, snrs, config, m, [k for k in RUN_KEYS if k in set(asked)])
    if diffs:
        raise ValueError(f"model file {m['file']!r} is not the model the sweep asks for: {'; '.join(diffs)}")
    log(f"models: loaded {m['file']}")
    return tr


def _train_for_sweep(m: dict, snrs: list[float], config: Config, seed: int, log):
    """Train the table's models at ``snrs`` (dB), one vmapped call, with the sweep's training key.

    The key is ``fold_in(key(seed), SWEEP_TRAINING)``; its key data is recorded in the models'
    options so that a later run can tell whether a cached file was trained with the same key.
    """
    import jax

    from rals_jax.estimate.training import train_models

    log(f"models: training {m['kind']} (H = {m['hidden']}, {m['seeds']} seed(s)) at {snrs} dB ...")
    key = jax.random.fold_in(jax.random.key(seed), SWEEP_TRAINING)
    tr = train_models(
        key,
        config,
        snrs,
        hidden=m["hidden"],
        seeds=m["seeds"],
        model=m["kind"],
        optimizer=m["optimizer"],
        max_iter=m["max_iter"],
        patience=m["patience"],
    )
    return dataclasses.replace(tr, options=tr.options | {"key_data": _training_key_data(seed)})


def check_writable_folder(folder: str | os.PathLike, what: str, create: bool = False) -> None:
    """Refuse, before any work, a folder that cannot take the files a run writes at its end.

    Args:
      folder: the folder the files go into.
      what: how the error names it (e.g. ``"--out 'runs/x'"``).
      create: the folder may be missing (it is created later, parents
        included): then its nearest existing parent must be writable.

    Raises:
      ValueError: the folder (without ``create``) or a parent of it is
        missing or not a directory, or it is not writable (a test file
        cannot be created there: permissions, a read-only file system).
    """
    folder = os.path.abspath(os.fspath(folder))
    here = folder
    while not os.path.exists(here):
        if not create:
            raise ValueError(f"{what}: the folder {folder!r} does not exist")
        here = os.path.dirname(here)
    if not os.path.isdir(here):
        raise ValueError(f"{what}: {here!r} is not a directory")
    try:
        fd, probe = tempfile.mkstemp(prefix=f"{TMP_PREFIX}probe-", dir=here)
    except OSError as e:
        # ENOENT here means a folder that cannot hold files (/proc); its text would only mislead.
        why = "" if e.errno == errno.ENOENT else f" ({e.strerror or e})"
        raise ValueError(f"{what}: the folder {here!r} is not writable{why}") from None
    os.close(fd)
    os.unlink(probe)


def check_out_dir(sweep: Sweep, out_dir: str) -> None:
    """Refuse, before any training, a directory that is a file, holds another sweep's results or other models.

    Also refused: a directory (or the parent it would be created in) that is not writable.
    """
    out_dir = os.fspath(out_dir)
    check_sweep_dir(out_dir, sweep.grid, sweep.config(), sweep.seed)
    if not os.path.exists(out_dir) or os.path.isdir(out_dir):
        check_writable_folder(out_dir, f"--out {out_dir!r}", create=True)
    snrs = model_snrs(sweep)
    if snrs and sweep.model["file"] is None:
        m = check_model_table(dict(sweep.model))
        _cached(os.path.join(out_dir, "models.msgpack"), snrs, sweep.config(), m, sweep.seed)


def run_sweep(sweep: Sweep, out_dir: str, progress: bool = True, log=print, **kw):
    """Train/load models, evaluate the grid resumably into ``out_dir``, write a summary.

    Everything that can be checked (the sweep, the directory, a model file)
    is checked before any training or compiling.

    Returns:
      the result ``xarray.Dataset`` (also ``out_dir/results.nc``); the
      per-cell table goes to ``out_dir/summary.csv``.
    """
    from rals_jax.engine.grid import evaluate_grid
    from rals_jax.engine.results import summarize

    if not isinstance(sweep, Sweep):
        raise TypeError(f"sweep must be a rals_jax.experiments.sweep.Sweep, got {type(sweep).__name__}")
    out_dir = os.fspath(out_dir)
    cfg = sweep.config()
    check_out_dir(sweep, out_dir)
    models = get_models(sweep, out_dir, log)
    fixed = sweep.model["fixed_snr_db"] if models is not None else None
    _make_dir(out_dir)
    ds = evaluate_grid(
        sweep.grid, cfg, sweep.seed, models, model_snr_db=fixed, out_dir=out_dir, progress=progress, **kw
    )
    s = summarize(ds)
    cols = ["successes", "success_rate", "success_low", "success_high", "bad_prediction_rate", "no_time_rate"]
    table = s[cols].to_dataframe()[cols]
    import jax

    if jax.process_index() == 0:  # in a multi-process run every process has the result; process 0 writes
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
