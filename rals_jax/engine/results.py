"""Reductions, tables and files of grid results (``xarray.Dataset`` from :func:`rals_jax.evaluate_grid`).

Rates are over the launches of a cell; intervals are 95 % Wilson score
intervals (good coverage near 0 and 1, unlike the normal approximation).
The paired split compares two methods launch by launch: with common random
numbers, "only A caught it" and "only B caught it" are the informative counts
(paper Fig. 15b).
"""

from __future__ import annotations

import hashlib
import os

import numpy as np

from rals_jax.engine.axes import METHOD_DIM
from rals_jax.engine.stats import wilson_interval
from rals_jax.fileio import atomic_write, hash_array
from rals_jax.sim.outcome import BAD_PREDICTION, NO_TIME

FORMAT = "rals_jax.grid"
FORMAT_VERSION = 1


def _check_result(ds, fn: str, needs: tuple[str, ...] = ("caught", "cause")) -> None:
    """Refuse anything but a grid result Dataset (before any reduction fails on it in its own words)."""
    import xarray as xr

    what = "a grid result: the xarray.Dataset of rals_jax.evaluate_grid or load_results"
    if not isinstance(ds, xr.Dataset):
        raise TypeError(f"{fn} expects {what}, got {type(ds).__name__}")
    missing = [v for v in needs if v not in ds.data_vars]
    if missing:
        raise ValueError(f"{fn} expects {what}; this Dataset has no variable(s) {missing}")
    if "launch" not in ds["caught"].dims:
        raise ValueError(f"{fn} expects {what}; its 'caught' has no 'launch' dim (dims {ds['caught'].dims})")


def summarize(ds, z: float = 1.96):
    """Per-cell rates of a grid result.

    Returns:
      Dataset over the cell dims with ``n`` (launches), ``successes``,
      ``success_rate`` and its Wilson ``success_low`` / ``success_high``,
      ``bad_prediction_rate``, ``no_time_rate`` (fractions in [0, 1]).
    """
    import xarray as xr

    _check_result(ds, "summarize")
    caught = ds["caught"].astype(bool)
    n = caught.sizes["launch"]
    k = caught.sum("launch")
    lo, hi = wilson_interval(k.values, n, z)
    out = xr.Dataset(
        {
            "n": ((), n),
            "successes": k,
            "success_rate": k / n,
            "success_low": (k.dims, lo),
            "success_high": (k.dims, hi),
            "bad_prediction_rate": (ds["cause"] == BAD_PREDICTION).mean("launch"),
            "no_time_rate": (ds["cause"] == NO_TIME).mean("launch"),
        },
        coords=k.coords,
    )
    out.attrs = {"interval": f"Wilson score, z = {z}"}
    return out


def paired_split(ds, a: str = "rals", b: str = "classical"):
    """Launch-by-launch comparison of methods ``a`` and ``b`` (paper Fig. 15b).

    ``ds`` is a grid result with the ``method_name`` dim (:data:`METHOD_DIM`).

    Returns:
      Dataset over the other cell dims with counts ``only_<a>``, ``only_<b>``,
      ``both``, ``neither`` (they sum to the launches per cell) and ``n``.
    """
    _check_result(ds, "paired_split", ("caught",))
    if METHOD_DIM not in ds.dims:
        raise ValueError(f"paired_split needs a grid result with a {METHOD_DIM!r} dim; its dims: {tuple(ds.dims)}")
    methods = list(ds[METHOD_DIM].values)
    for m in (a, b):
        if m not in methods:
            raise ValueError(f"method {m!r} is not in the result (methods: {methods})")
    if a == b:
        raise ValueError("compare two different methods")
    ca = ds["caught"].sel({METHOD_DIM: a}).astype(bool)
    cb = ds["caught"].sel({METHOD_DIM: b}).astype(bool)
    out = (ca & ~cb).sum("launch").to_dataset(name=f"only_{a}")
    out[f"only_{b}"] = (~ca & cb).sum("launch")
    out["both"] = (ca & cb).sum("launch")
    out["neither"] = (~ca & ~cb).sum("launch")
    out["n"] = ca.sizes["launch"]
    return out


def save_results(ds, path: str | os.PathLike) -> None:
    """Write a grid result to netCDF (``.nc``) atomically.

    The file is written under a temporary name in the same folder and then
    renamed, so an interrupted save never replaces a good file.
    """
    path = os.fspath(path)
    if not path.endswith(".nc"):
        raise ValueError(f"results are saved as netCDF: the path must end in .nc, got {path!r}")
    if os.path.isdir(path):
        raise ValueError(f"results file {path!r} is a directory")
    out = ds.copy()
    attrs = {k: v for k, v in ds.attrs.items() if k != CHECKSUM}
    out.attrs = attrs | {"format": FORMAT, "format_version": FORMAT_VERSION}
    out.attrs[CHECKSUM] = content_checksum(out)
    encoding = {v: {"zlib": True, "complevel": 1} for v in out.data_vars}
    atomic_write(path, lambda tmp: out.to_netcdf(tmp, engine="netcdf4", encoding=encoding), ".nc")


def load_results(path: str | os.PathLike):
    """Read a file written by :func:`save_results` (fully loaded, file closed).

    A file written before the methods' dim was renamed ``method_name``
    (its dim is ``method``) is read with the dim renamed.

    Raises:
      ValueError: not a rals_jax grid result, or an unreadable or truncated
        file (the message names it).
    """
    import xarray as xr

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ValueError(f"no results file {path!r}")
    try:
        with xr.open_dataset(path, engine="netcdf4") as f:
            ds = f.load()
    except (OSError, ValueError, RuntimeError, KeyError, TypeError, IndexError) as e:
        # netCDF4/HDF5 report a truncated or foreign file in several ways.
        raise ValueError(f"{path!r} is not a readable netCDF file (truncated or corrupt?): {e}") from None
    if ds.attrs.get("format") != FORMAT:
        raise ValueError(f"{path!r} is not a rals_jax grid result")
    version = ds.attrs.get("format_version")
    if not isinstance(version, (int, np.integer)) or int(version) != FORMAT_VERSION:
        raise ValueError(f"{path!r} has format version {version!r}; expected {FORMAT_VERSION}")
    from rals_jax.sim.outcome import OUTCOME_VARS

    missing = [v for v in OUTCOME_VARS if v not in ds.data_vars]
    if missing:
        raise ValueError(f"{path!r} is not a complete grid result: variable(s) {missing} missing")
    # Files written before checksums were added have none, and load as they are.
    have = ds.attrs.get(CHECKSUM)
    if have is not None and have != content_checksum(ds):
        raise ValueError(
            f"{path!r}: its checksum does not match its contents (the file was edited or damaged after it was "
            "written); recompute it, or restore the file"
        )
    if "method" in ds.dims and METHOD_DIM not in ds.dims:
        # Files written before the dimension was renamed (``method`` is xarray's selection keyword).
        ds = ds.rename({"method": METHOD_DIM})
    for v in ("caught", "has_target"):
        ds[v] = ds[v].astype(bool)
    return ds


#: The attribute of a results file holding :func:`content_checksum` of what it holds.
CHECKSUM = "checksum"


def content_checksum(ds) -> str:
    """``"sha256:<hex>"`` of a result's contents: every variable and coordinate (name, dims, dtype, values)
    and its text attributes (the grid, configuration, fingerprint, ...), the checksum itself left out."""
    h = hashlib.sha256()
    for name in sorted(map(str, ds.variables)):
        var = ds.variables[name]
        h.update(f"{name}:{var.dims}:".encode())
        hash_array(h, name, var.values)
    text = {k: v for k, v in ds.attrs.items() if isinstance(v, str) and k != CHECKSUM}
    h.update(repr(sorted(text.items())).encode())
    return "sha256:" + h.hexdigest()


def format_summary(ds, max_rows: int = 60) -> str:
    """A plain-text table of per-cell success (with interval) and failure causes.

    Grids with more than ``max_rows`` cells are averaged over S and SNR
    (rows: method x vmax), said in the header.
    """
    _check_result(ds, "format_summary")
    s = summarize(ds)
    n_cells = int(np.prod([s.sizes[d] for d in s["successes"].dims]))
    if set(s["successes"].dims) != {METHOD_DIM, "snr_db", "vmax_deg_s", "switch_samples"}:
        return _format_cells(s, n_cells, max_rows)
    header = f"{'method':>9} {'SNR dB':>7} {'vmax deg/s':>10} {'S':>4}  {'success':>7} {'95% CI':>15} "
    header += f"{'bad pred':>8} {'no time':>8}"
    lines = []
    if n_cells <= max_rows:
        lines.append(f"{int(s['n'])} launches per cell")
        lines.append(header)
        for m in s[METHOD_DIM].values:
            for snr in s["snr_db"].values:
                for vm in s["vmax_deg_s"].values:
                    for S in s["switch_samples"].values:
                        c = s.sel({METHOD_DIM: m, "snr_db": snr, "vmax_deg_s": vm, "switch_samples": S})
                        lines.append(
                            f"{m:>9} {snr:7.1f} {vm:10.1f} {int(S):4d}  {float(c.success_rate):7.1%} "
                            f"[{float(c.success_low):5.1%}, {float(c.success_high):5.1%}] "
                            f"{float(c.bad_prediction_rate):8.1%} {float(c.no_time_rate):8.1%}"
                        )
        return "\n".join(lines)
    mean = s.mean(("snr_db", "switch_samples"))
    lines.append(f"{n_cells} cells, {int(s['n'])} launches each: success averaged over SNR and S")
    lines.append(f"{'method':>9} {'vmax deg/s':>10}  {'success':>7} {'bad pred':>8} {'no time':>8}")
    for m in mean[METHOD_DIM].values:
        for vm in mean["vmax_deg_s"].values:
            c = mean.sel({METHOD_DIM: m, "vmax_deg_s": vm})
            lines.append(
                f"{m:>9} {vm:10.1f}  {float(c.success_rate):7.1%} "
                f"{float(c.bad_prediction_rate):8.1%} {float(c.no_time_rate):8.1%}"
            )
    return "\n".join(lines)


def _format_cells(s, n_cells: int, max_rows: int) -> str:
    """format_summary of a grid over any axes: one row per cell (the first ``max_rows``)."""
    dims = list(s["successes"].dims)
    units = {d: s[d].attrs.get("units", "") for d in dims}
    head = [f"{d} ({units[d]})" if units[d] else d for d in dims]
    width = [max(10, len(h)) for h in head]
    lines = [f"{int(s['n'])} launches per cell, {n_cells} cells"]
    row = " ".join(f"{h:>{w}}" for h, w in zip(head, width, strict=True))
    lines.append(f"{row}  {'success':>7} {'95% CI':>15} {'bad pred':>8} {'no time':>8}")
    flat = s.stack(cell=dims)
    for i in range(min(n_cells, max_rows)):
        c = flat.isel(cell=i)
        vals = []
        for d, w in zip(dims, width, strict=True):
            v = c[d].values.item()
            vals.append(f"{v:>{w}.4g}" if isinstance(v, float) else f"{v!s:>{w}}")
        lines.append(
            f"{' '.join(vals)}  {float(c.success_rate):7.1%} "
            f"[{float(c.success_low):5.1%}, {float(c.success_high):5.1%}] "
            f"{float(c.bad_prediction_rate):8.1%} {float(c.no_time_rate):8.1%}"
        )
    if n_cells > max_rows:
        lines.append(f"... {n_cells - max_rows} more cells (reduce the result with rals_jax.summarize)")
    return "\n".join(lines)
