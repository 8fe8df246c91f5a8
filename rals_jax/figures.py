"""The paper's result figures (Figs. 4, 11-15), drawn from grid results with matplotlib.

Every function takes the per-episode result of :func:`rals_jax.evaluate_grid`
(an ``xarray.Dataset`` with dims method, snr_db, vmax_deg_s, switch_samples,
launch) or its :func:`rals_jax.results.summarize` reduction, returns a
:class:`matplotlib.figure.Figure` and, given ``path``, also writes it as a
PNG. Figures are built with :class:`~matplotlib.figure.Figure` directly (no
pyplot state, no backend switch), so they work headless and in notebooks
alike (``display(fig)``).

Rates are shown in percent of the launches of a cell, with their 95 % Wilson
score intervals as shaded bands. Grid axes a figure does not plot must have
one value in the dataset, or be fixed with ``fixed={"snr_db": 40.0}``.

>>> import numpy as np, xarray as xr
>>> caught = np.zeros((2, 1, 1, 3, 10), bool); caught[1, ..., :8] = True
>>> ds = xr.Dataset(
...     {"caught": (("method", "snr_db", "vmax_deg_s", "switch_samples", "launch"), caught),
...      "cause": (("method", "snr_db", "vmax_deg_s", "switch_samples", "launch"), (~caught).astype("int8"))},
...     coords={"method": ["classical", "rals"], "snr_db": [40.0], "vmax_deg_s": [135.0],
...             "switch_samples": [1, 20, 40]})
>>> fig = plot_switching_time(ds)
>>> [ax.get_xlabel() for ax in fig.axes]
['switching time S (flight samples)']
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence

import numpy as np

from rals_jax.results import paired_split, summarize, wilson_interval

#: Cell axes of a result (the grid's, without "launch").
CELL_DIMS = ("method", "snr_db", "vmax_deg_s", "switch_samples")
#: Line colour of each method (the same as :func:`rals_jax.plots.plot_episode`).
METHOD_COLORS = {"classical": "tab:orange", "rals": "tab:blue", "oracle": "tab:green"}
#: Methods drawn as a dashed reference line without an interval band.
REFERENCE_METHODS = ("oracle",)
#: Legend label of each method.
METHOD_LABELS = {"classical": "classical", "rals": "RALS", "oracle": "oracle (true release state)"}
#: Axis label of each cell dimension, with units.
AXIS_LABELS = {
    "snr_db": "SNR of the observed samples (dB)",
    "vmax_deg_s": "joint-velocity limit $v_{max}$ (deg/s)",
    "switch_samples": "switching time S (flight samples)",
}
#: Panel title format of each cell dimension.
PANEL_TITLES = {
    "snr_db": "SNR {:g} dB",
    "vmax_deg_s": "$v_{{max}}$ = {:g} deg/s",
    "switch_samples": "S = {:g} samples",
}
#: Failure causes of Figs. 12 and 14: summary variable, label, line style.
CAUSE_STYLES = {
    "bad_prediction_rate": ("bad prediction", "--"),
    "no_time_rate": ("no time", "-"),
}
#: The paper's Fig. 4 classes in drawing order, with colours and labels.
LAUNCH_CLASS_STYLES = {
    "out_of_reach": ("tab:red", "out of reach"),
    "valid": ("tab:green", "valid"),
    "too_high": ("tab:blue", "too high (apex > 3 m)"),
    "too_short": ("tab:orange", "too short (ToF < 0.4 s)"),
    "too_long": ("tab:purple", "too long (ToF > 1.2 s)"),
}


# --------------------------------------------------------------------------- helpers


def _new_figure(n_panels: int, width: float = 5.2, height: float = 4.0):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width * n_panels, height), layout="constrained")
    axes = fig.subplots(1, n_panels, sharey=True, squeeze=False)[0]
    return fig, list(axes)


def _finish(fig, path: str | os.PathLike | None, dpi: int = 120):
    if path is not None:
        path = os.fspath(path)
        if not path.lower().endswith(".png"):
            raise ValueError(f"figures are written as PNG: the path must end in .png, got {path!r}")
        folder = os.path.dirname(path)
        if folder:
            os.makedirs(folder, exist_ok=True)
        fig.savefig(path, dpi=dpi)
    return fig


def _summary(ds):
    """The per-cell summary of a result (passed through if ``ds`` already is one)."""
    if "success_rate" in ds:
        return ds
    if "caught" not in ds:
        raise ValueError("expected a grid result (with 'caught') or its summarize() output (with 'success_rate')")
    return summarize(ds)


def _fix(s, keep: Sequence[str], fixed: Mapping | None):
    """Select ``fixed`` values and squeeze every other cell axis not in ``keep`` (each must then have one value)."""
    fixed = dict(fixed or {})
    unknown = set(fixed) - set(CELL_DIMS)
    if unknown:
        raise ValueError(f"fixed= names unknown axes {sorted(unknown)}; axes are {CELL_DIMS}")
    for dim, value in fixed.items():
        if dim in keep:
            raise ValueError(f"{dim!r} is plotted by this figure; it cannot be fixed")
        have = np.asarray(s[dim].values)
        if dim == "method":
            if value not in have.tolist():
                raise ValueError(f"method {value!r} is not in the result (methods: {have.tolist()})")
            s = s.sel({dim: value})
            continue
        hit = np.isclose(have.astype(np.float64), float(value), rtol=0, atol=1e-6)
        if not hit.any():
            raise ValueError(f"{dim} = {value} is not in the result ({dim}: {have.tolist()})")
        s = s.isel({dim: int(np.argmax(hit))})
    for dim in CELL_DIMS:
        if dim in keep or dim in fixed or dim not in s.dims:
            continue
        if s.sizes[dim] != 1:
            raise ValueError(
                f"the result has {s.sizes[dim]} values of {dim} ({s[dim].values.tolist()}); "
                f"pick one with fixed={{{dim!r}: ...}}"
            )
        s = s.isel({dim: 0})
    return s


def _context(s, skip: Sequence[str]) -> str:
    """'40 dB, S = 20, 1000 launches per cell' for the axes held fixed in ``s``."""
    parts = []
    fmt = {"snr_db": "{:g} dB", "vmax_deg_s": "{:g} deg/s", "switch_samples": "S = {:g}"}
    for dim, f in fmt.items():
        if dim not in skip and dim in s.coords and s[dim].ndim == 0:
            parts.append(f.format(float(s[dim])))
    parts.append(f"{int(s['n'])} launches per cell")
    return ", ".join(parts)


def _band(
    ax, x, rate, n: int, color: str, label: str, ls: str = "-", marker: str | None = None, band: bool = True
) -> None:
    """A rate (fraction) as a line in percent with (``band``) its 95 % Wilson band."""
    rate = np.asarray(rate, np.float64)
    if band:
        lo, hi = wilson_interval(np.rint(rate * n), n)
        ax.fill_between(x, 100 * lo, 100 * hi, color=color, alpha=0.18, lw=0)
    ax.plot(x, 100 * rate, ls=ls, color=color, label=label, marker=marker, ms=4)


def _rate_panels(
    ds,
    x_dim: str,
    panel_dim: str,
    variables: Mapping[str, tuple[str, str]],
    ylabel: str,
    title: str,
    fixed,
    path,
    methods: Sequence[str] | None = None,
    width: float = 5.2,
    height: float = 4.0,
):
    """One panel per ``panel_dim`` value: rate(s) vs ``x_dim`` per method, with Wilson bands."""
    s = _fix(_summary(ds), (x_dim, panel_dim, "method"), fixed)
    n = int(s["n"])
    methods = list(s["method"].values) if methods is None else list(methods)
    panels = s[panel_dim].values if panel_dim in s.dims else [None]
    fig, axes = _new_figure(len(panels), width, height)
    x = np.asarray(s[x_dim].values, np.float64)
    for ax, pv, letter in zip(axes, panels, "abcdefghijklmnopqrstuvwxyz", strict=False):
        cell = s if pv is None else s.sel({panel_dim: pv})
        for m in methods:
            c = cell.sel({"method": m})
            color = METHOD_COLORS.get(m, "tab:gray")
            for var, (what, ls) in variables.items():
                label = METHOD_LABELS.get(m, m) + (f": {what}" if what else "")
                # The oracle is a reference ceiling: dashed, without a band, so the two methods stay readable.
                ref = m in REFERENCE_METHODS
                _band(
                    ax,
                    x,
                    c[var].values,
                    n,
                    color,
                    label,
                    ls="--" if ref and not what else ls,
                    marker="o" if x.size <= 20 else None,
                    band=not ref,
                )
        if pv is not None:
            ax.set_title(f"({letter}) " + PANEL_TITLES[panel_dim].format(float(pv)))
        ax.set_xlabel(AXIS_LABELS[x_dim])
        ax.grid(alpha=0.3)
        ax.set_ylim(-2, 102)
    axes[0].set_ylabel(ylabel)
    axes[0].legend(fontsize=8, loc="best")
    fig.suptitle(f"{title}\n{_context(s, (x_dim, panel_dim))}; bands: 95 % Wilson intervals", fontsize=11)
    return _finish(fig, path)


# --------------------------------------------------------------------------- Figs. 11-14


def plot_switching_time(ds, *, fixed: Mapping | None = None, path: str | os.PathLike | None = None):
    """Fig. 11: success rate vs switching time S, one panel per vmax, one line per method.

    Args:
      ds: grid result (or its summary) with axes switching_samples (S, samples),
        vmax_deg_s (deg/s, one panel each) and method; any other axis has one
        value or is fixed.
      fixed: axis values to select, e.g. ``{"snr_db": 40.0}`` (dB).
      path: if given, write the figure there (PNG).

    Returns:
      the Figure (y: success, % of launches; bands: 95 % Wilson intervals).
    """
    return _rate_panels(
        ds,
        "switch_samples",
        "vmax_deg_s",
        {"success_rate": ("", "-")},
        "success rate (%)",
        "Fig. 11: success vs switching time",
        fixed,
        path,
    )


def plot_failures_vs_switching(ds, *, fixed: Mapping | None = None, path: str | os.PathLike | None = None):
    """Fig. 12: failure causes (no time, bad prediction) vs switching time S, one panel per vmax.

    Args:
      ds: grid result (or its summary) over S (samples), vmax (deg/s) and method.
      fixed: axis values to select, e.g. ``{"snr_db": 40.0}`` (dB).
      path: if given, write the figure there (PNG).

    Returns:
      the Figure (y: failures of each cause, % of launches; the paper's Fig. 12
      shows the no-time rate, the solid lines).
    """
    return _rate_panels(
        ds,
        "switch_samples",
        "vmax_deg_s",
        CAUSE_STYLES,
        "failure rate (%)",
        "Fig. 12: failure causes vs switching time",
        fixed,
        path,
    )


def plot_snr(ds, *, fixed: Mapping | None = None, path: str | os.PathLike | None = None):
    """Fig. 13: success rate vs SNR, one panel per vmax, one line per method.

    Args:
      ds: grid result (or its summary) over snr_db (dB), vmax_deg_s (deg/s) and
        method; S has one value (the paper: 20 samples) or is fixed.
      fixed: axis values to select, e.g. ``{"switch_samples": 20}``.
      path: if given, write the figure there (PNG).

    Returns:
      the Figure (y: success, % of launches, with 95 % Wilson bands).
    """
    return _rate_panels(
        ds,
        "snr_db",
        "vmax_deg_s",
        {"success_rate": ("", "-")},
        "success rate (%)",
        "Fig. 13: success vs SNR",
        fixed,
        path,
    )


def plot_failures_vs_snr(ds, *, fixed: Mapping | None = None, path: str | os.PathLike | None = None):
    """Fig. 14: failure causes (bad prediction, no time) vs SNR, one panel per vmax.

    Args:
      ds: grid result (or its summary) over SNR (dB), vmax (deg/s) and method.
      fixed: axis values to select.
      path: if given, write the figure there (PNG).

    Returns:
      the Figure (y: failures of each cause, % of launches; the paper's Fig. 14
      shows the bad-prediction rate, the dashed lines).
    """
    return _rate_panels(
        ds, "snr_db", "vmax_deg_s", CAUSE_STYLES, "failure rate (%)", "Fig. 14: failure causes vs SNR", fixed, path
    )


# --------------------------------------------------------------------------- Fig. 15


def plot_joint_velocity(ds, *, fixed: Mapping | None = None, path: str | os.PathLike | None = None):
    """Fig. 15a: success rate vs the joint-velocity limit, one line per method.

    Args:
      ds: grid result (or its summary) over vmax_deg_s (deg/s) and method; SNR
        and S have one value each (the paper: 40 dB, S = 20) or are fixed.
      fixed: axis values to select.
      path: if given, write the figure there (PNG).

    Returns:
      the Figure (y: success, % of launches, with 95 % Wilson bands).
    """
    return _rate_panels(
        ds,
        "vmax_deg_s",
        "",
        {"success_rate": ("", "-")},
        "success rate (%)",
        "Fig. 15a: success vs joint-velocity limit",
        fixed,
        path,
        width=7.0,
        height=4.6,
    )


def plot_paired_split(
    ds, a: str = "rals", b: str = "classical", *, fixed: Mapping | None = None, path: str | os.PathLike | None = None
):
    """Fig. 15b: launch-by-launch split per vmax: only ``a`` caught it, only ``b``, both, neither.

    Args:
      ds: per-episode grid result over vmax_deg_s (deg/s) with methods ``a``
        and ``b`` (the same launches in every cell), or the output of
        :func:`rals_jax.results.paired_split`.
      a, b: the two methods compared (default RALS vs classical).
      fixed: values of the other axes (SNR dB, S samples) when they have several.
      path: if given, write the figure there (PNG).

    Returns:
      the Figure: stacked bars of launch counts per vmax (each bar sums to the
      launches per cell); the only-``a`` and only-``b`` counts are written on
      their segments.
    """
    split = ds if f"only_{a}" in ds else paired_split(ds, a, b)
    split = _fix(split, ("vmax_deg_s",), {k: v for k, v in (fixed or {}).items() if k != "method"})
    vm = np.asarray(split["vmax_deg_s"].values, np.float64)
    n = int(split["n"])
    la, lb = METHOD_LABELS.get(a, a), METHOD_LABELS.get(b, b)
    parts = [
        ("both", "caught by both", "0.55"),
        (f"only_{a}", f"only {la}", METHOD_COLORS.get(a, "tab:blue")),
        (f"only_{b}", f"only {lb}", METHOD_COLORS.get(b, "tab:orange")),
        ("neither", "caught by neither", "0.88"),
    ]
    fig, (ax,) = _new_figure(1, width=8.0, height=4.6)
    x = np.arange(vm.size)
    bottom = np.zeros(vm.size)
    for var, label, color in parts:
        h = np.asarray(split[var].values, np.float64).reshape(vm.size)
        ax.bar(x, h, bottom=bottom, color=color, label=label, width=0.7, edgecolor="white", lw=0.5)
        if var.startswith("only_"):
            for xi, yi, hi in zip(x, bottom, h, strict=True):
                if hi > 0:
                    ax.text(xi + 0.37, yi + hi / 2, f"{int(hi)}", ha="left", va="center", fontsize=8, color=color)
        bottom += h
    ax.set_xticks(x, [f"{v:g}" for v in vm])
    ax.set_xlabel(AXIS_LABELS["vmax_deg_s"])
    ax.set_ylabel(f"launches (of {n} per cell)")
    ax.set_ylim(0, n * 1.02)
    ax.legend(fontsize=8, loc="lower right", framealpha=0.9)
    where = []
    if "snr_db" in split.coords and split["snr_db"].ndim == 0:
        where.append(f"{float(split['snr_db']):g} dB")
    if "switch_samples" in split.coords and split["switch_samples"].ndim == 0:
        where.append(f"S = {int(split['switch_samples'])}")
    where = ", ".join(where)
    fig.suptitle(f"Fig. 15b: {la} vs {lb}, launch by launch" + (f" ({where})" if where else ""))
    return _finish(fig, path)


# --------------------------------------------------------------------------- Fig. 4


def plot_launch_classes(
    shares: Mapping[str, Mapping[str, float]],
    n_launches: int,
    *,
    paper: Mapping[str, float] | None = None,
    velocities: np.ndarray | None = None,
    codes: np.ndarray | None = None,
    class_names: Sequence[str] | None = None,
    path: str | os.PathLike | None = None,
    max_points: int = 20_000,
):
    """Fig. 4: shares of the launch classes (bars with Wilson intervals), optionally the velocity scatter.

    Args:
      shares: class name -> {"share", "low", "high"} (fractions in [0, 1]).
      n_launches: launches classified.
      paper: class name -> the paper's share (fraction), drawn as diamonds.
      velocities: (n, 2) release speeds (v0x toward the robot, v0z up), m/s,
        for the scatter panel; needs ``codes`` ((n,) class codes, indices into
        ``class_names``, default :data:`rals_jax.LAUNCH_CLASSES`).
      path: if given, write the figure there (PNG).
      max_points: at most this many points in the scatter.

    Returns:
      the Figure (y: share of launches, %).
    """
    if class_names is None:
        from rals_jax.launches import LAUNCH_CLASSES as class_names
    order = [c for c in LAUNCH_CLASS_STYLES if c in shares] + [c for c in shares if c not in LAUNCH_CLASS_STYLES]
    scatter = velocities is not None and codes is not None
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13 if scatter else 6.5, 5), layout="constrained")
    axes = fig.subplots(1, 2 if scatter else 1, squeeze=False)[0]
    if scatter:
        ax = axes[0]
        v = np.asarray(velocities)[:max_points]
        c = np.asarray(codes)[:max_points]
        for name in order:
            color, label = LAUNCH_CLASS_STYLES.get(name, ("tab:gray", name))
            m = c == list(class_names).index(name)
            ax.scatter(v[m, 0], v[m, 1], s=2, color=color, label=label, rasterized=True)
        ax.set_xlabel("horizontal release speed toward the robot $v_{0x}$ (m/s)")
        ax.set_ylabel("vertical release speed $v_{0z}$ (m/s)")
        ax.set_title(f"launch classes ({len(v)} of {n_launches} shown)")
        ax.legend(loc="upper right", markerscale=5, fontsize=8, framealpha=0.9)
    bx = axes[-1]
    xs = np.arange(len(order))
    s = np.array([100 * shares[n]["share"] for n in order])
    err = np.array([[s[i] - 100 * shares[n]["low"], 100 * shares[n]["high"] - s[i]] for i, n in enumerate(order)]).T
    colors = [LAUNCH_CLASS_STYLES.get(n, ("tab:gray", n))[0] for n in order]
    bx.bar(xs, s, color=colors, yerr=err, capsize=4, label="ours (95 % Wilson interval)")
    for i in range(len(order)):
        bx.text(xs[i], s[i] + 1.0, f"{s[i]:.1f}", ha="center", fontsize=9)
    if paper:
        px = [i for i, n in enumerate(order) if n in paper]
        bx.scatter(px, [100 * paper[order[i]] for i in px], marker="D", color="k", zorder=3, label="paper, Fig. 4")
    bx.set_xticks(xs, [LAUNCH_CLASS_STYLES.get(n, (None, n))[1].split(" (")[0] for n in order], rotation=15)
    bx.set_ylabel("share of launches (%)")
    bx.set_title(f"Fig. 4: shares of {n_launches} launches")
    bx.legend(fontsize=8)
    return _finish(fig, path)


__all__ = [
    "plot_failures_vs_snr",
    "plot_failures_vs_switching",
    "plot_joint_velocity",
    "plot_launch_classes",
    "plot_paired_split",
    "plot_snr",
    "plot_switching_time",
]
