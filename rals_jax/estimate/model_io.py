"""Saving and loading trained anticipation models (msgpack, no pickle).

File layout: a msgpack map (``flax.serialization``)

    {"format": "rals_jax.anticipation", "version": 1, "sha256": <hex>, "body": <bytes>}

where ``body`` is itself a msgpack map with the weights, the scaler, the
configuration as a plain dict (static fields, scalar params, robot, launch
box), a hash of that dict, the grid axes, metrics, curves and training
options. The checksum covers ``body``, so a truncated or corrupted file
is reported as such instead of loading garbage; every field is then
checked (:func:`check_trained`: kinds, ranges, shapes, finite weights and
scaler), so a well-formed file with bad content is a ValueError naming the
file and the field. Writes are atomic: a temporary file in the same
folder, then ``os.replace``.

Training settings: ``options`` (JSON) holds what :func:`rals_jax.estimate.training.train_models`
was called with (optimizer, max_iter, patience, split sizes, ...); files
written by ``rals-jax sweep`` / ``train`` also record the training key as
``options["key_data"]`` (the key's uint32 words). That is a new optional
entry of the same map, so the format stays version 1 and older files load
unchanged; a file without ``key_data`` is accepted wherever the key is not
compared (an explicit model file) and refused as a sweep directory's cached
``models.msgpack`` (:func:`rals_jax.experiments.sweep.models_for` says so).

Prior variance: ``metrics["val_component_mse"]`` (every file trained since
it was added) holds the validation MSE of each output, the fused
estimator's prior variance. It is optional in the same way: a file without
it loads, and a fused method then measures its prior on calibration
launches and says so (docs/model.md §11.5).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from typing import Any

import jax
import numpy as np
from flax import serialization

from rals_jax.config import MAX_THROW_SAMPLES, Config, check_int, config_from_dict, config_hash, config_to_dict
from rals_jax.estimate.anticipation import HEADS, Scaler, TrainedModels
from rals_jax.fileio import atomic_write, remove_stale_temps_of

FORMAT = "rals_jax.anticipation"
VERSION = 1
#: Largest padded hidden width a file may hold (a bound on what a file can make us allocate).
MAX_HIDDEN = 10_000
#: Static fields that fix what the model's inputs mean; a file must match them.
COMPAT_FIELDS = ("dt", "throw_samples", "memory")
# config_to_dict, config_hash and config_from_dict (imported above) live in rals_jax.config, derived from
# rals_jax.registry: the engine needs them before any model file. They stay importable from here.


def _np_tree(t):
    return jax.tree.map(np.asarray, t)


def save_models(path: str | os.PathLike, trained: TrainedModels) -> None:
    """Write ``trained`` to ``path`` atomically (msgpack; see the module docstring).

    Raises:
      TypeError: ``path`` not a file name (str or os.PathLike), ``trained`` not a
        :class:`rals_jax.TrainedModels`.
      ValueError: ``path`` is a directory or cannot be written (the message
        names ``path``, not the temporary file), or ``trained`` fails
        :func:`check_trained` (a file :func:`load_models` would refuse is never written).
    """
    path = _path(path)
    if not isinstance(trained, TrainedModels):
        raise TypeError(
            f"trained must be a rals_jax.TrainedModels (from train_models or load_models), got {type(trained).__name__}"
        )
    if os.path.isdir(path):
        raise ValueError(f"model file {path!r} is a directory; give a file name (e.g. models.msgpack)")
    check_trained(trained, f"models for {path!r}")
    try:
        options = json.dumps(trained.options, sort_keys=True)
    except (TypeError, ValueError) as e:
        raise ValueError(f"models for {path!r}: field 'options' is not JSON-serialisable ({e})") from None
    cfg = config_to_dict(trained.config)
    body = {
        "config": cfg,
        "config_hash": config_hash(cfg),
        "model": trained.model,
        "snr_db": np.asarray(trained.snr_db, np.float64),
        "hidden": np.asarray(trained.hidden, np.int64),
        "seeds": np.asarray(trained.seeds, np.int64),
        "h_max": int(trained.h_max),
        "params": _np_tree(trained.weights),  # the file keeps its key
        "scaler": {k: np.asarray(getattr(trained.scaler, k)) for k in ("x_min", "x_max", "y_min", "y_max")},
        "metrics": _np_tree(trained.metrics),
        "curves": _np_tree(trained.curves),
        "options": options,
    }
    body_bytes = serialization.msgpack_serialize(body)
    blob = serialization.msgpack_serialize(
        {"format": FORMAT, "version": VERSION, "sha256": hashlib.sha256(body_bytes).hexdigest(), "body": body_bytes}
    )

    def write(tmp: str) -> None:
        with open(tmp, "wb") as f:
            f.write(blob)

    try:
        # A write killed earlier (SIGKILL, power loss) left its temporary file: a later save of this path removes it.
        remove_stale_temps_of(path, ".msgpack")
        atomic_write(path, write, ".msgpack", named=True)
    except OSError as e:
        # atomic_write's error names its temporary file in the folder; name the path the caller gave.
        raise ValueError(f"cannot write model file {path!r}: {e.strerror or e}") from None


def _path(path) -> str:
    """A model file's path as str; a TypeError naming ``path`` for anything but str or os.PathLike."""
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path must be a file name (str or os.PathLike), got {type(path).__name__} {path!r}")
    return os.fspath(path)


def _restore(data: bytes, what: str) -> Any:
    try:
        return serialization.msgpack_restore(data)
    except Exception as e:  # msgpack raises several types on bad input
        raise ValueError(f"{what} is not a valid msgpack payload (truncated or corrupt file?): {e}") from None


def _read_file(path: str) -> bytes:
    try:
        with open(path, "rb") as f:
            return f.read()
    except OSError as e:
        raise ValueError(f"cannot read model file {path!r}: {e.strerror or e}") from None


def load_models(path: str | os.PathLike, config: Config | None = None, memory: int | None = None) -> TrainedModels:
    """Read a file written by :func:`save_models`.

    Every field is checked before anything is built from it (see
    :func:`check_trained`): a bad file is a ValueError naming the file and
    the field, never a shape error later in the predictor.

    Args:
      path: the model file.
      config: if given, the file must have been trained for a configuration
        with the same ``dt``, ``throw_samples`` and ``memory`` (the fields that
        fix what the inputs mean).
      memory: if given, the file's L must equal it.

    Returns:
      the :class:`rals_jax.estimate.anticipation.TrainedModels`, with the configuration stored in the file.

    Raises:
      TypeError: ``path`` not a str or os.PathLike, ``config`` not a
        :class:`rals_jax.Config`, ``memory`` not an integer (``"20"``, 20.0
        and True are refused), before the file is read.
      ValueError: unreadable, not a model file, unsupported version (an
        integer; a boolean ``true`` is refused), truncated/corrupt file, a
        missing or malformed field, a file made for another configuration /
        L, or ``memory`` outside [1, 999].
    """
    path = _path(path)
    if config is not None and not isinstance(config, Config):
        raise TypeError(f"config must be a rals_jax.Config (rals_jax.paper()) or None, got {type(config).__name__}")
    if memory is not None:
        memory = check_int("memory", memory, 1, MAX_THROW_SAMPLES - 1, "samples (L)")
    body = _read_body(path)
    where = repr(path)
    trained = _unchecked_models(path, where, body, config, memory)
    check_trained(trained, where)
    # Checked above: these conversions cannot fail or change a value.
    return dataclasses.replace(
        trained,
        model=str(trained.model),
        snr_db=np.asarray(trained.snr_db, np.float64),
        hidden=np.asarray(trained.hidden, np.int64),
        seeds=np.asarray(trained.seeds, np.int64),
        h_max=int(trained.h_max),
    )


def _field(where: str, body: dict, name: str):
    """One field of a model file's body map; a missing one is a ValueError naming the file and the field."""
    if name not in body:
        raise ValueError(f"{where}: missing field {name!r}")
    return body[name]


def _unchecked_models(path: str, where: str, body: dict, config: Config | None, memory: int | None) -> TrainedModels:
    """The TrainedModels a file's body describes, its stored config checked, its other fields not yet.

    The stored configuration is checked (and against ``config`` / ``memory``) first, since it fixes
    what every other field means; :func:`check_trained` then checks the rest.
    """
    stored = _stored_config(where, _field(where, body, "config"), _field(where, body, "config_hash"))
    _check_compat(path, stored, config, memory)
    options = _field(where, body, "options")
    try:
        options = json.loads(options) if isinstance(options, (str, bytes)) else options
    except json.JSONDecodeError as e:
        raise ValueError(f"{where}: field 'options' is not JSON ({e})") from None
    scaler = _map(where, "scaler", _field(where, body, "scaler"), _SCALER)
    return TrainedModels(
        model=_field(where, body, "model"),
        config=stored,
        snr_db=_field(where, body, "snr_db"),
        hidden=_field(where, body, "hidden"),
        seeds=_field(where, body, "seeds"),
        h_max=_field(where, body, "h_max"),
        weights=_field(where, body, "params"),
        scaler=Scaler(**scaler),
        metrics=_field(where, body, "metrics"),
        curves=_field(where, body, "curves"),
        options=options,
    )


def _read_body(path: str) -> dict:
    """The checked body map of a model file: its format, version and checksum verified."""
    outer = _restore(_read_file(path), f"model file {path!r}")
    if not isinstance(outer, dict) or outer.get("format") != FORMAT:
        raise ValueError(f"{path!r} is not a rals_jax anticipation model file")
    version = outer.get("version")
    # True == 1 in Python: a boolean is no version number.
    if isinstance(version, bool) or version != VERSION:
        raise ValueError(f"{path!r} has format version {outer.get('version')!r}; this rals_jax reads version {VERSION}")
    body_bytes = outer.get("body")
    if not isinstance(body_bytes, bytes) or hashlib.sha256(body_bytes).hexdigest() != outer.get("sha256"):
        raise ValueError(f"{path!r} is corrupt: checksum mismatch")
    body = _restore(body_bytes, f"body of {path!r}")
    if not isinstance(body, dict):
        raise ValueError(f"{path!r}: the body is not a map of fields")
    return body


def _stored_config(where: str, cfg: Any, want_hash: Any) -> Config:
    """The file's configuration, refused unless it hashes to the hash the file records (a format change too)."""
    try:
        ok = isinstance(cfg, dict) and config_hash(cfg) == want_hash
    except (TypeError, ValueError) as e:  # json.dumps of a tampered map
        raise ValueError(f"{where}: field 'config' is malformed ({e})") from None
    if not ok:
        raise ValueError(f"{where} is corrupt: configuration hash mismatch (field 'config')")
    try:
        return config_from_dict(cfg)
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as e:
        raise ValueError(f"{where}: field 'config' is malformed ({type(e).__name__}: {e})") from None


def _check_compat(path, stored: Config, config: Config | None, memory: int | None) -> None:
    if memory is not None and stored.static.memory != memory:
        raise ValueError(f"{path!r} was trained for memory L = {stored.static.memory}, expected L = {memory}")
    if config is not None:
        bad = [
            f"{k}: file {getattr(stored.static, k)} vs expected {getattr(config.static, k)}"
            for k in COMPAT_FIELDS
            if getattr(stored.static, k) != getattr(config.static, k)
        ]
        if bad:
            raise ValueError(f"{path!r} was trained for another configuration ({'; '.join(bad)})")


_SCALER = ("x_min", "x_max", "y_min", "y_max")
_METRICS = ("train_mse", "val_mse", "test_mse")
_CURVES = ("train_loss", "val_loss", "stop_iter", "best_iter", "best_val")


def _map(where: str, name: str, value, keys) -> dict:
    """``value`` as a map with exactly ``keys`` (field ``name``)."""
    if not isinstance(value, dict) or set(value) != set(keys):
        got = sorted(value) if isinstance(value, dict) else type(value).__name__
        raise ValueError(f"{where}: field {name!r} must be a map with keys {sorted(keys)}, got {got}")
    return value


def _array(where: str, name: str, value, kinds: str, shape: tuple | None = None, finite: bool = True) -> np.ndarray:
    """``value`` as a numeric array of dtype kind in ``kinds`` (and ``shape``, finite), else a ValueError naming it."""
    try:
        a = np.asarray(value)
    except (TypeError, ValueError):
        a = np.asarray(None)
    if a.dtype.kind not in kinds or a.dtype == np.bool_:
        raise ValueError(f"{where}: field {name!r} must be a numeric array ({kinds!r} dtype), got {a.dtype}")
    if shape is not None and a.shape != shape:
        raise ValueError(f"{where}: field {name!r} has shape {a.shape}, expected {shape}")
    if finite and a.dtype.kind == "f" and not np.all(np.isfinite(a)):
        raise ValueError(f"{where}: field {name!r} has non-finite (NaN or inf) values")
    return a


def check_trained(t: TrainedModels, where: str = "the models") -> None:
    """Check every field of a :class:`TrainedModels` (kinds, ranges, shapes, finite values); ValueError names the field.

    :func:`load_models` runs it on every file and :func:`save_models` before
    writing one (so a file that would be refused is never written). Checked:
    ``model`` a known kind; ``h_max`` an integer in [1, :data:`MAX_HIDDEN`];
    ``snr_db`` (n_snr,) finite, distinct; ``hidden`` (n_hidden,) integers in
    [1, h_max]; ``seeds`` (n_seeds,) distinct integers >= 0; the weights
    (``params``) and the scaler of the shapes the grid and L give, finite,
    each scaler range max > min; ``metrics`` (n_snr, n_hidden, n_seeds, 3);
    ``curves`` led by (n_snr, n_hidden, n_seeds, n_heads), ``best_val``
    finite; the optional ``metrics.val_component_mse`` (n_snr, n_hidden,
    n_seeds, 6) finite and >= 0; ``options`` a map.
    """
    grid, n_in, n_out = _check_grid(t, where)
    _check_weights(t, where, grid, n_in, n_out)
    _check_scaler(t, where, grid[0], n_in)
    _check_metrics_curves(t, where, grid)
    if not isinstance(t.options, dict):
        raise ValueError(f"{where}: field 'options' must be a map, got {type(t.options).__name__}")


def _check_grid(t: TrainedModels, where: str) -> tuple[tuple[int, int, int, int], int, int]:
    """``model``, ``h_max`` and the grid axes; returns the grid (n_snr, n_hidden, n_seeds, n_heads), n_in, n_out."""
    if not isinstance(t.model, str) or t.model not in HEADS:
        raise ValueError(f"{where}: field 'model' must be one of {tuple(HEADS)}, got {t.model!r}")
    h_max = t.h_max
    if isinstance(h_max, (bool, np.bool_)) or not isinstance(h_max, (int, np.integer)) or not 1 <= h_max <= MAX_HIDDEN:
        raise ValueError(f"{where}: field 'h_max' must be an integer in [1, {MAX_HIDDEN}], got {h_max!r}")
    snr = _array(where, "snr_db", t.snr_db, "fiu")
    hidden = _array(where, "hidden", t.hidden, "iu")
    seeds = _array(where, "seeds", t.seeds, "iu")
    for name, a in (("snr_db", snr), ("hidden", hidden), ("seeds", seeds)):
        if a.ndim != 1 or a.size == 0:
            raise ValueError(f"{where}: field {name!r} must be a non-empty 1-D array, got shape {a.shape}")
    if len(np.unique(np.round(snr.astype(np.float64), 6))) != snr.size:
        raise ValueError(f"{where}: field 'snr_db' has repeated SNRs {snr.tolist()}")
    if np.any(hidden < 1) or np.any(hidden > h_max):
        raise ValueError(f"{where}: field 'hidden' must hold widths in [1, h_max = {h_max}], got {hidden.tolist()}")
    if np.any(seeds < 0) or len(np.unique(seeds)) != seeds.size:
        raise ValueError(f"{where}: field 'seeds' must hold distinct indices >= 0, got {seeds.tolist()}")
    heads = HEADS[t.model]
    grid = (snr.size, hidden.size, seeds.size, len(heads))
    n_in, n_out = 6 * t.memory, heads[0][1] - heads[0][0]
    return grid, n_in, n_out


def _check_weights(t: TrainedModels, where: str, grid: tuple, n_in: int, n_out: int) -> None:
    """The padded MLP weights: shapes the grid, L and h_max give, finite."""
    h_max = t.h_max
    p = _map(where, "params", t.weights, ("params",))["params"]
    p = _map(where, "params.params", p, ("hidden", "out"))
    want = {
        "hidden": {"kernel": (*grid, n_in, h_max), "bias": (*grid, h_max)},
        "out": {"kernel": (*grid, h_max, n_out), "bias": (*grid, n_out)},
    }
    for layer, leaves in want.items():
        got = _map(where, f"params.{layer}", p[layer], leaves)
        for leaf, shape in leaves.items():
            _array(where, f"params.{layer}.{leaf} (weights)", got[leaf], "f", shape)


def _check_scaler(t: TrainedModels, where: str, n_snr: int, n_in: int) -> None:
    """The per-SNR min/max scaler: shapes, finite, every range usable."""
    sc = {k: getattr(t.scaler, k) for k in _SCALER}
    for k, shape in (("x_min", (n_snr, n_in)), ("x_max", (n_snr, n_in)), ("y_min", (n_snr, 6)), ("y_max", (n_snr, 6))):
        sc[k] = _array(where, f"scaler.{k}", sc[k], "fiu", shape)
    # A constant *input* feature is legitimate (mapminmax keeps its gain at 1,
    # see anticipation._gain), but a negative range, a constant target or an
    # input scaler that is constant in every feature is a corrupt file.
    for lo, hi, allow_zero in (("x_min", "x_max", True), ("y_min", "y_max", False)):
        ok = sc[hi] >= sc[lo] if allow_zero else sc[hi] > sc[lo]
        bad = np.argwhere(~ok)
        if bad.size:
            raise ValueError(
                f"{where}: field 'scaler.{hi}' must {'not be below' if allow_zero else 'exceed'} 'scaler.{lo}' "
                f"(a {'negative' if allow_zero else 'zero or negative'} range cannot be scaled); first bad "
                f"(SNR row, column): {tuple(int(i) for i in bad[0])}"
            )
        flat = np.flatnonzero(np.all(sc[hi] == sc[lo], axis=-1))
        if flat.size:
            raise ValueError(
                f"{where}: field 'scaler.{hi}' equals 'scaler.{lo}' in every column of SNR row {int(flat[0])} "
                "(a zero range everywhere: the scaler is corrupt)"
            )


def _check_metrics_curves(t: TrainedModels, where: str, grid: tuple) -> None:
    """``metrics`` (and the optional prior variance) and the training ``curves``: shapes, finite where needed."""
    has_var = isinstance(t.metrics, dict) and "val_component_mse" in t.metrics
    m = _map(where, "metrics", t.metrics, (*_METRICS, "val_component_mse") if has_var else _METRICS)
    for k in _METRICS:
        _array(where, f"metrics.{k}", m[k], "f", (*grid[:3], 3), finite=False)
    if has_var:
        # The fused prior's variance: a negative or non-finite one would be a NaN in the filter.
        v = _array(where, "metrics.val_component_mse", m["val_component_mse"], "f", (*grid[:3], 6))
        if np.any(v < 0):
            raise ValueError(f"{where}: field 'metrics.val_component_mse' has negative mean squared errors")
    c = _map(where, "curves", t.curves, _CURVES)
    for k in ("stop_iter", "best_iter"):
        _array(where, f"curves.{k}", c[k], "iu", grid)
    _array(where, "curves.best_val", c["best_val"], "f", grid)
    for k in ("train_loss", "val_loss"):
        a = _array(where, f"curves.{k}", c[k], "f", finite=False)
        if a.shape[:-1] != grid or a.ndim != len(grid) + 1:
            raise ValueError(f"{where}: field 'curves.{k}' has shape {a.shape}, expected {grid} + (iterations,)")
