"""Atomic file writes: a killed or failed write never replaces a good file."""

from __future__ import annotations

import glob
import json
import os
import tempfile
from collections.abc import Callable, Iterable, Mapping
from typing import Any

#: Prefix of :func:`atomic_write`'s temporary files (hidden, so a half-written file never looks like a result).
TMP_PREFIX = ".tmp-"


def atomic_write(path: str | os.PathLike, write: Callable[[str], None], suffix: str = "", named: bool = False) -> None:
    """Call ``write(tmp)`` on a temporary path in ``path``'s folder, fsync it, then rename it over ``path``.

    The temporary file is removed if ``write`` raises (or is interrupted),
    and the result gets the usual permissions (0666 less the umask; mkstemp
    would leave 0600). With ``named``, the temporary file's name starts with
    ``path``'s (:func:`temp_prefix`), so that what a killed write left of it
    can be found again (:func:`remove_stale_temps_of`).
    """
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    prefix = temp_prefix(path) if named else TMP_PREFIX
    fd, tmp = tempfile.mkstemp(prefix=prefix, suffix=suffix, dir=folder)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    try:
        os.chmod(tmp, 0o666 & ~umask)
        write(tmp)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def temp_prefix(path: str | os.PathLike) -> str:
    """The name prefix of :func:`atomic_write`'s ``named`` temporary files for ``path``."""
    return f"{TMP_PREFIX}{os.path.basename(os.fspath(path))}-"


#: A named temporary file older than this is the remains of a killed write, not one in progress (s): a
#: write takes a fraction of a second; the margin covers a slow disk and clock steps.
STALE_AFTER_S = 600.0


def remove_stale_temps_of(path: str | os.PathLike, suffix: str = "", stale_after_s: float = STALE_AFTER_S) -> list[str]:
    """Delete ``path``'s named temporary files (:func:`temp_prefix`) left by a killed write.

    A file in a shared folder may be written by another process at the same
    moment, so only temporary files older than ``stale_after_s`` are taken.

    Returns:
      the paths removed.
    """
    folder = os.path.dirname(os.path.abspath(os.fspath(path)))
    pattern = os.path.join(glob.escape(folder), glob.escape(temp_prefix(path)) + "*" + glob.escape(suffix))
    return _unlink_matching(pattern, older_than_s=stale_after_s)


def _unlink_matching(pattern: str, older_than_s: float = 0.0) -> list[str]:
    """Delete the regular files (not links) matching the glob ``pattern`` older than ``older_than_s``; their paths."""
    import time

    removed = []
    for p in glob.glob(pattern):
        try:
            if os.path.islink(p) or not os.path.isfile(p) or time.time() - os.path.getmtime(p) < older_than_s:
                continue
            os.unlink(p)
        except FileNotFoundError:
            continue
        removed.append(p)
    return removed


def remove_stale_temps(folder: str | os.PathLike, suffixes: Iterable[str]) -> list[str]:
    """Delete the temporary files :func:`atomic_write` left in ``folder`` (``.tmp-*<suffix>``) when it was killed.

    Only our own naming with one of ``suffixes`` is touched, and only in
    ``folder`` itself. A results directory is used by one run at a time, so
    any such file there is the remains of a killed write, never one in
    progress.

    Returns:
      the paths removed.
    """
    folder = glob.escape(os.fspath(folder))
    return [p for suffix in suffixes for p in _unlink_matching(os.path.join(folder, f"{TMP_PREFIX}*{suffix}"))]


def hash_array(h: Any, name: str, a: Any) -> None:
    """Feed ``name``, the dtype, the shape and the bytes of array ``a`` to the hashlib object ``h``.

    Bools as one byte each; text (numpy ``U``/``S``, or object arrays of
    strings, as netCDF gives them back) as UTF-8 strings, so a file's text
    coordinate hashes the same whatever dtype it is read with.
    """
    import numpy as np

    a = np.asarray(a)
    if a.dtype.kind in "OUS":
        items = [x.decode() if isinstance(x, bytes) else str(x) for x in a.reshape(-1).tolist()]
        h.update(f"{name}:text:{a.shape}:".encode())
        h.update(json.dumps(items).encode())
        return
    a = np.ascontiguousarray(a)
    h.update(f"{name}:{a.dtype.str}:{a.shape}:".encode())
    h.update(a.reshape(-1).view(np.uint8))


def to_json(value: Any, *, key: Callable[[Any], Any] = str, drop: Iterable[str] = ()) -> Any:
    """``value`` with NumPy / JAX arrays and scalars as lists and Python numbers, tuples as lists, at any depth.

    The one sanitiser of the JSON files and records (claims, model studies,
    throw variability), so a record equals its JSON copy. ``key`` maps each
    mapping key (default ``str``); keys in ``drop`` are left out at every
    depth. NaN and inf stay floats (``json.dumps`` writes them as ``NaN`` /
    ``Infinity``).
    """
    drop = frozenset(drop)
    if isinstance(value, Mapping):
        return {key(k): to_json(v, key=key, drop=drop) for k, v in value.items() if k not in drop}
    if isinstance(value, (list, tuple)):
        return [to_json(v, key=key, drop=drop) for v in value]
    if hasattr(value, "tolist") and not isinstance(value, (str, bytes)):
        return to_json(value.tolist(), key=key, drop=drop)
    return value


def write_json(path: str | os.PathLike, obj: Any, indent: int = 2) -> None:
    """Write ``obj`` as JSON to ``path`` atomically (:func:`atomic_write`)."""
    text = json.dumps(obj, indent=indent)

    def write(tmp: str) -> None:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)

    atomic_write(path, write, ".json")
