"""The resumable results directory of a grid (``evaluate_grid(..., out_dir=...)``).

``manifest.json`` says which sweep the directory holds, ``chunks/cNNNNNN.npz``
hold finished episodes while the sweep runs, ``results.nc`` the result at
the end. Every file is written atomically (a temporary file renamed into
place), so a killed run leaves only whole files and stale temporaries,
which the next run deletes.

Every chunk file carries a SHA-256 checksum of its episode ids and outcomes,
and ``results.nc`` one of its contents (:func:`rals_jax.engine.results.save_results`):
a damaged or edited chunk is recomputed, a damaged or edited results.nc is
refused, and the manifest's fields must all match the sweep's plan.
"""

from __future__ import annotations

import glob
import hashlib
import json
import os
from typing import Any

import numpy as np

from rals_jax.fileio import atomic_write, hash_array, remove_stale_temps
from rals_jax.sim.outcome import CAUSES, OUTCOME_VARS, SCHEMA

MANIFEST = "manifest.json"


def sweep_config_hash(config) -> str:
    """The configuration's hash as a sweep records it: ``config_hash`` less ``static.chunk``.

    The chunk size (episodes per device and call) never changes an outcome,
    so a sweep resumed with another one is the same sweep. Resuming then just
    works: every chunk file stores the ids of its episodes, so files of any
    chunk boundaries merge, and only the episodes none holds run, in chunks
    of the new size. Which static fields are left out: ``outcome_free`` in
    :data:`rals_jax.registry.STATIC`.
    """
    from rals_jax.config import outcome_config_hash

    return outcome_config_hash(config)


def _legacy_config_hash(config) -> str:
    """The configuration's hash as manifests recorded it before ``static.chunk`` was left out."""
    from rals_jax.config import config_hash, config_to_dict

    return config_hash(config_to_dict(config))


def manifest_identity(grid, config, seed: int | None) -> dict:
    """What a manifest records about the sweep, apart from the outcome fingerprint (JSON values)."""
    return json.loads(json.dumps({"grid": grid.to_dict(), "config_hash": sweep_config_hash(config), "seed": seed}))


def chunk_checksum(fingerprint: str, idx: np.ndarray, out: dict) -> str:
    """SHA-256 (hex) of a chunk file's contents: its sweep's fingerprint, episode ids and outcome arrays."""
    h = hashlib.sha256(fingerprint.encode())
    hash_array(h, "idx", idx)
    for v in OUTCOME_VARS:
        hash_array(h, v, out[v])
    return h.hexdigest()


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


def check_dir_entries(out_dir: str) -> None:
    """A path that exists must be a directory whose known entries have the right kind (file / directory)."""
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        raise ValueError(f"{out_dir} is an existing file, not a results directory; give a directory (--out)")
    for name, is_dir in _DIR_ENTRIES.items():
        p = os.path.join(out_dir, name)
        if os.path.exists(p) and os.path.isdir(p) != is_dir:
            raise ValueError(f"{p} must be a {'directory' if is_dir else 'file'}; move it away or use a new --out")


def check_sweep_dir(out_dir: str | os.PathLike, grid, config, seed: int | None) -> None:
    """Refuse, before any work (training included), a directory that holds another sweep's results.

    Also refused: a path that is a file, or whose manifest.json, results.nc,
    chunks, ... are of the wrong kind. The full check (the outcome
    fingerprint, which needs the models) runs when :func:`evaluate_grid`
    opens the directory.
    """
    out_dir = os.fspath(out_dir)
    check_dir_entries(out_dir)
    have = _read_manifest(out_dir)
    if have is None:
        return
    want = manifest_identity(grid, config, seed)
    # A directory written before static.chunk was left out of the hash records the full configuration's.
    legacy = want | {"config_hash": _legacy_config_hash(config)}
    if all(any(have.get(k) != v for k, v in w.items()) for w in (want, legacy)):
        raise ValueError(f"{out_dir} holds another sweep (grid, configuration or seed differ); use a new --out")


class SweepDir:
    """A results directory: manifest.json, chunks/*.npz while running, results.nc at the end.

    Files (all written atomically): ``manifest.json`` is written whenever the
    directory is opened or (re)created without one, so a directory deleted
    during a run comes back with it; ``chunks/cNNNNNN.npz`` hold finished
    episodes. A chunk file that cannot be read or is malformed (a disk
    error, a truncated copy) is not an error: it is deleted with a
    RuntimeWarning and its episodes are recomputed (they depend only on the
    key, launch and cell, so the result is the same); so is one whose
    checksum does not match its contents, one without a checksum (written
    by an older rals_jax) and one whose values are out of range (a cause
    outside CAUSES, a catch step outside [-1, horizon_steps)). A chunk of
    another sweep (its fingerprint differs) is refused, as is a manifest
    whose fingerprint matches but whose other fields do not (edited), and a
    results.nc whose checksum fails. Once ``results.nc`` exists
    the chunk files are deleted, on this run or on the next. The ``.tmp-*``
    files a killed write leaves are deleted when the directory is opened and
    when the result is written (a directory is used by one run at a time).
    """

    RESULTS = "results.nc"

    def __init__(self, path: str, plan: Any, process: int = 0, processes: int = 1):
        # Several processes share the directory (a shared filesystem): each
        # writes its own chunk files (``cNNNNNN-pPPP.npz``); process 0 alone
        # writes the manifest and results.nc and deletes files. The caller
        # puts a barrier after opening and after reading the chunks.
        self.path, self.plan = path, plan
        self.process, self.processes = process, processes
        self.leader = process == 0
        self.fingerprint = plan.fingerprint()
        check_dir_entries(path)
        have = _read_manifest(path)
        self._manifest = {"format": "rals_jax.sweep", "version": 1, "fingerprint": self.fingerprint}
        self._manifest |= {"n_episodes": plan.grid.n_episodes} | manifest_identity(plan.grid, plan.config, plan.seed)
        if have is not None:
            self._check_manifest(have)
        self._ensure_manifest()
        self._remove_temps()
        os.makedirs(os.path.join(path, "chunks"), exist_ok=True)
        mine = [p for p in self._chunk_files() if self._owner(p) == self.process]
        self._next = 1 + max((self._number(p) for p in mine), default=-1)

    def _ours(self, fingerprint) -> bool:
        """Whether ``fingerprint`` is this sweep's (or, written by an older rals_jax, its legacy one)."""
        return fingerprint == self.fingerprint or fingerprint == self.plan.legacy_fingerprint

    def _check_manifest(self, have: dict) -> None:
        """Refuse another sweep's manifest, and one whose fingerprint matches but whose other fields do not."""
        path = os.path.join(self.path, MANIFEST)
        if not self._ours(have.get("fingerprint")):
            raise ValueError(
                f"{self.path} holds another sweep (different grid, configuration, key, launches or models); "
                "use a new --out directory or delete it"
            )
        want = dict(self._manifest)
        if have.get("fingerprint") != self.fingerprint:  # written before static.chunk left the hashes
            want |= {"fingerprint": have["fingerprint"], "config_hash": _legacy_config_hash(self.plan.config)}
        want = json.loads(json.dumps(want))
        missing = object()
        bad = sorted(k for k in set(want) | set(have) if have.get(k, missing) != want.get(k, missing))
        if bad:
            raise ValueError(
                f"{path}: field(s) {bad} do not match this sweep although its fingerprint does (the manifest "
                "was edited or is damaged); restore it, or delete the directory or use a new --out directory"
            )

    def _ensure_manifest(self) -> None:
        """Write manifest.json if it is missing (a new directory, or one deleted while running)."""
        manifest = os.path.join(self.path, MANIFEST)
        if self.leader and not os.path.exists(manifest):
            os.makedirs(self.path, exist_ok=True)
            text = json.dumps(self._manifest, indent=1)
            atomic_write(manifest, lambda tmp: _write_text(tmp, text), ".json")

    def _remove_temps(self) -> None:
        if not self.leader:
            return
        for folder in (self.path, os.path.join(self.path, "chunks")):
            remove_stale_temps(folder, _TMP_SUFFIXES)

    def _chunk_files(self) -> list[str]:
        import re

        files = glob.glob(os.path.join(glob.escape(self.path), "chunks", "c*.npz"))
        ok = (p for p in files if re.fullmatch(r"c\d+(-p\d+)?\.npz", os.path.basename(p)) and os.path.isfile(p))
        return sorted(ok)

    @staticmethod
    def _number(p: str) -> int:
        return int(os.path.basename(p)[1:-4].split("-")[0])

    @staticmethod
    def _owner(p: str) -> int:
        """The process that wrote a chunk file (0 for the single-process name ``cNNNNNN.npz``)."""
        stem = os.path.basename(p)[:-4]
        return int(stem.split("-p")[1]) if "-p" in stem else 0

    def _clean(self) -> None:
        """Delete the chunk files and stale temporary files once results.nc holds everything."""
        if not self.leader:
            return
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
        if not self._ours(ds.attrs.get("fingerprint")):
            raise ValueError(f"{path} is the result of another sweep")
        self._clean()  # a run killed after writing results.nc left them
        return ds

    def _read_chunk(self, p: str):
        """((episode ids, outcomes), None) of a chunk file, or (None, why) if it is unreadable or malformed."""
        import zipfile
        import zlib

        try:
            # Our own file object, closed whatever np.load raises on a truncated or damaged file.
            with open(p, "rb") as f, np.load(f, allow_pickle=False) as z:
                fingerprint = str(z["fingerprint"])
                idx = np.asarray(z["idx"])
                out = {v: np.asarray(z[v]) for v in OUTCOME_VARS}
                checksum = str(z["checksum"]) if "checksum" in z.files else None
        except (OSError, EOFError, ValueError, KeyError, zipfile.BadZipFile, zlib.error) as e:
            return None, f"unreadable: {type(e).__name__}: {e}"
        if not self._ours(fingerprint):
            raise ValueError(f"{p} belongs to another sweep; delete it or use a new --out directory")
        n = self.plan.grid.n_episodes
        if idx.ndim != 1 or idx.dtype.kind not in "iu" or (idx.size and (idx.min() < 0 or idx.max() >= n)):
            return None, f"episode ids are not in [0, {n})"
        bad = [v for v in OUTCOME_VARS if out[v].shape != idx.shape]
        if bad:
            return None, f"{bad} do not have one value per episode id"
        bad = [f.name for f in SCHEMA if out[f.name].dtype.kind not in _KINDS[f.kind]]
        if bad:
            return None, f"{bad} have the wrong dtype"
        why = _out_of_range(out, self.plan.config.static.horizon_steps)
        if why:
            return None, why
        if checksum is None:
            return None, "it carries no checksum (written by an older rals_jax)"
        if checksum != chunk_checksum(fingerprint, idx, out):
            return None, "its checksum does not match its contents (edited or damaged)"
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
                if self.leader:  # every process skips it; one deletes it
                    os.unlink(p)
                continue
            yield got

    def write_chunk(self, idx: np.ndarray, out: dict) -> None:
        self._ensure_manifest()
        tag = f"-p{self.process:03d}" if self.processes > 1 else ""
        path = os.path.join(self.path, "chunks", f"c{self._next:06d}{tag}.npz")
        self._next += 1

        checksum = np.asarray(chunk_checksum(self.fingerprint, idx, out))

        def write(tmp):
            with open(tmp, "wb") as f:
                np.savez(f, idx=idx, fingerprint=np.asarray(self.fingerprint), checksum=checksum, **out)

        atomic_write(path, write, ".npz")

    def finish(self, ds) -> None:
        from rals_jax.engine.results import save_results

        if not self.leader:
            return
        self._ensure_manifest()
        save_results(ds, os.path.join(self.path, self.RESULTS))
        self._clean()


#: numpy dtype kinds of each outcome kind (:data:`rals_jax.sim.outcome.SCHEMA`).
_KINDS = {"bool": "b", "int": "iu", "float": "f"}


def _out_of_range(out: dict, horizon_steps: int) -> str | None:
    """Why a chunk's outcomes cannot be episodes' (a cause outside CAUSES, a catch step outside [-1, H)), or None."""
    cause, step = out["cause"], out["catch_step"]
    if cause.size and (cause.min() < 0 or cause.max() >= len(CAUSES)):
        return f"cause outside [0, {len(CAUSES)}) (CAUSES {CAUSES}): {sorted(set(cause.tolist()))[:5]}"
    if step.size and (step.min() < -1 or step.max() >= horizon_steps):
        return f"catch_step outside [-1, {horizon_steps}) (horizon_steps): {int(step.min())} .. {int(step.max())}"
    return None


def _write_text(path: str, text: str) -> None:
    with open(path, "w") as f:
        f.write(text)
