"""Saving and loading trained anticipation models (msgpack, no pickle).

File layout: a msgpack map (``flax.serialization``)

    {"format": "rals_jax.anticipation", "version": 1, "sha256": <hex>, "body": <bytes>}

where ``body`` is itself a msgpack map with the weights, the scaler, the
configuration as a plain dict (static fields, scalar params, robot, launch
box), a hash of that dict, the grid axes, metrics, curves and training
options. The checksum covers ``body``, so a truncated or corrupted file
is reported as such instead of loading garbage. Writes are atomic: a
temporary file in the same folder, then ``os.replace``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
from typing import Any

import jax
import numpy as np
from flax import serialization

from rals_jax._io import atomic_write
from rals_jax.anticipation import HEADS, Scaler, Trained
from rals_jax.config import Config, make_launch_box, make_robot, paper

FORMAT = "rals_jax.anticipation"
VERSION = 1
#: Static fields that fix what the model's inputs mean; a file must match them.
COMPAT_FIELDS = ("dt", "throw_samples", "memory")
_SCALARS = ("snr_db", "vmax", "switch_samples", "noise_pos_m", "noise_vel_m_s", "catch_radius", "hold_tol", "g")


def config_to_dict(config: Config) -> dict:
    """Plain-JSON form of a configuration: static fields, scalar params, robot, launch box (SI)."""
    p = config.params
    as_list = lambda a: [float(v) for v in np.asarray(a).reshape(-1)]  # noqa: E731
    return {
        "static": dataclasses.asdict(config.static),
        "params": {k: float(getattr(p, k)) for k in _SCALARS},
        "robot": {k: as_list(getattr(p.robot, k)) for k in ("base", "links", "lower", "upper", "q0")}
        | {"dls_lambda": float(p.robot.dls_lambda), "dls_w0": float(p.robot.dls_w0)},
        "launch": {f.name: as_list(getattr(p.launch, f.name)) for f in dataclasses.fields(p.launch)},
    }


def config_hash(cfg_dict: dict) -> str:
    """SHA-256 of the canonical JSON of :func:`config_to_dict`'s output."""
    return hashlib.sha256(json.dumps(cfg_dict, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def config_from_dict(d: dict) -> Config:
    """Inverse of :func:`config_to_dict`."""
    r, lb, p = d["robot"], d["launch"], d["params"]
    robot = make_robot(
        base=r["base"],
        links=r["links"],
        lower_deg=np.rad2deg(r["lower"]),
        upper_deg=np.rad2deg(r["upper"]),
        q0_deg=np.rad2deg(r["q0"]),
        dls_lambda=r["dls_lambda"],
        dls_w0=r["dls_w0"],
    )
    launch = make_launch_box(**{k: (v[0] if len(v) == 1 else v) for k, v in lb.items()})
    return paper(
        snr_db=p["snr_db"],
        vmax_deg_s=math.degrees(p["vmax"]),
        switch_samples=int(p["switch_samples"]),
        noise_pos_m=p["noise_pos_m"],
        noise_vel_m_s=p["noise_vel_m_s"],
        catch_radius_m=p["catch_radius"],
        hold_tol_m=p["hold_tol"],
        g=p["g"],
        robot=robot,
        launch=launch,
        **d["static"],
    )


def _np_tree(t):
    return jax.tree.map(np.asarray, t)


def save_models(path: str | os.PathLike, trained: Trained) -> None:
    """Write ``trained`` to ``path`` atomically (msgpack; see the module docstring)."""
    cfg = config_to_dict(trained.config)
    body = {
        "config": cfg,
        "config_hash": config_hash(cfg),
        "model": trained.model,
        "snr_db": np.asarray(trained.snr_db, np.float64),
        "hidden": np.asarray(trained.hidden, np.int64),
        "seeds": np.asarray(trained.seeds, np.int64),
        "h_max": int(trained.h_max),
        "params": _np_tree(trained.params),
        "scaler": {k: np.asarray(getattr(trained.scaler, k)) for k in ("x_min", "x_max", "y_min", "y_max")},
        "metrics": _np_tree(trained.metrics),
        "curves": _np_tree(trained.curves),
        "options": json.dumps(trained.options, sort_keys=True),
    }
    body_bytes = serialization.msgpack_serialize(body)
    blob = serialization.msgpack_serialize(
        {"format": FORMAT, "version": VERSION, "sha256": hashlib.sha256(body_bytes).hexdigest(), "body": body_bytes}
    )

    def write(tmp: str) -> None:
        with open(tmp, "wb") as f:
            f.write(blob)

    atomic_write(path, write, ".msgpack")


def _restore(data: bytes, what: str) -> Any:
    try:
        return serialization.msgpack_restore(data)
    except Exception as e:  # msgpack raises several types on bad input
        raise ValueError(f"{what} is not a valid msgpack payload (truncated or corrupt file?): {e}") from None


def load_models(path: str | os.PathLike, config: Config | None = None, memory: int | None = None) -> Trained:
    """Read a file written by :func:`save_models`.

    Args:
      path: the model file.
      config: if given, the file must have been trained for a configuration
        with the same ``dt``, ``throw_samples`` and ``memory`` (the fields that
        fix what the inputs mean).
      memory: if given, the file's L must equal it.

    Returns:
      the :class:`rals_jax.anticipation.Trained`, with the configuration stored in the file.

    Raises:
      ValueError: not a model file, unsupported version, truncated/corrupt
        file, or a file made for another configuration / L.
    """
    path = os.fspath(path)
    with open(path, "rb") as f:
        data = f.read()
    outer = _restore(data, f"model file {path!r}")
    if not isinstance(outer, dict) or outer.get("format") != FORMAT:
        raise ValueError(f"{path!r} is not a rals_jax anticipation model file")
    if outer.get("version") != VERSION:
        raise ValueError(f"{path!r} has format version {outer.get('version')!r}; this rals_jax reads version {VERSION}")
    body_bytes = outer.get("body")
    if not isinstance(body_bytes, bytes) or hashlib.sha256(body_bytes).hexdigest() != outer.get("sha256"):
        raise ValueError(f"{path!r} is corrupt: checksum mismatch")
    body = _restore(body_bytes, f"body of {path!r}")
    try:
        cfg = body["config"]
        if config_hash(cfg) != body["config_hash"]:
            raise ValueError(f"{path!r} is corrupt: configuration hash mismatch")
        stored = config_from_dict(cfg)
        _check_compat(path, stored, config, memory)
        trained = Trained(
            model=str(body["model"]),
            config=stored,
            snr_db=np.asarray(body["snr_db"], np.float64).reshape(-1),
            hidden=np.asarray(body["hidden"], np.int64).reshape(-1),
            seeds=np.asarray(body["seeds"], np.int64).reshape(-1),
            h_max=int(body["h_max"]),
            params=body["params"],
            scaler=Scaler(**body["scaler"]),
            metrics=body["metrics"],
            curves=body["curves"],
            options=json.loads(body["options"]),
        )
    except (KeyError, TypeError) as e:
        raise ValueError(f"{path!r} is missing or has malformed field {e}") from None
    _check_shapes(path, trained)
    return trained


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


def _check_shapes(path, t: Trained) -> None:
    if t.model not in HEADS:
        raise ValueError(f"{path!r}: unknown model kind {t.model!r}")
    grid = (len(t.snr_db), len(t.hidden), len(t.seeds), len(HEADS[t.model]))
    n_in = 6 * t.memory
    try:
        w1 = np.asarray(t.params["params"]["hidden"]["kernel"])
        w2 = np.asarray(t.params["params"]["out"]["kernel"])
    except (KeyError, TypeError):
        raise ValueError(f"{path!r}: weights have an unexpected structure") from None
    if w1.shape != (*grid, n_in, t.h_max) or w2.shape[:-1] != (*grid, t.h_max):
        raise ValueError(
            f"{path!r}: weight shapes {w1.shape}, {w2.shape} do not match grid {grid}, 6L = {n_in}, h_max = {t.h_max}"
        )
    if np.asarray(t.scaler.x_min).shape != (grid[0], n_in):
        raise ValueError(f"{path!r}: scaler shape {np.asarray(t.scaler.x_min).shape} != {(grid[0], n_in)}")
