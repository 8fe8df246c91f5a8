"""Every figure of the package: the paper's results (Figs. 4-15) and one simulated episode, with matplotlib.

One module, so that every figure draws a method in the same colour and under
the same name (:data:`METHOD_COLORS`, :data:`METHOD_LABELS`) and the arm with
the package's own kinematics (:func:`rals_jax.robot.kinematics.forward_kinematics`).
:func:`plot_episode` is the figure of ``rals-jax demo``: one launch under
several methods, from the per-instant traces of ``trace_episodes``.

The grid figures (Figs. 11-15) take the per-episode result of :func:`rals_jax.evaluate_grid`
(an ``xarray.Dataset`` with dims method_name, snr_db, vmax_deg_s, switch_samples,
launch) or its :func:`rals_jax.engine.results.summarize` reduction, returns a
:class:`matplotlib.figure.Figure` and, given ``path``, also writes it as a
PNG. Figures are built with :class:`~matplotlib.figure.Figure` directly (no
pyplot state, no backend switch), so they work headless and in notebooks
alike (``display(fig)``).

Rates are shown in percent of the launches of a cell, with their 95 % Wilson
score intervals as shaded bands (a reference method's, the oracle's, as
thin error bars). Grid axes a figure does not plot must have
one value in the dataset, or be fixed with ``fixed={"snr_db": 40.0}``.

The model-study figures (Figs. 5-10) take the dicts of
:func:`rals_jax.mse_vs_memory`, :func:`rals_jax.mse_vs_hidden`,
:func:`rals_jax.noisy_copies_prediction` and :func:`rals_jax.compare_baselines`
(NumPy arrays, or the same as nested lists after a JSON round trip). MSE is
in physical units (m², (m/s)²); lines are the mean over the training seeds
and the shaded bands span the lowest to the highest seed.

>>> import numpy as np, xarray as xr
>>> caught = np.zeros((2, 1, 1, 3, 10), bool); caught[1, ..., :8] = True
>>> ds = xr.Dataset(
...     {"caught": (("method_name", "snr_db", "vmax_deg_s", "switch_samples", "launch"), caught),
...      "cause": (("method_name", "snr_db", "vmax_deg_s", "switch_samples", "launch"), (~caught).astype("int8"))},
...     coords={"method_name": ["classical", "rals"], "snr_db": [40.0], "vmax_deg_s": [135.0],
...             "switch_samples": [1, 20, 40]})
>>> fig = plot_switching_time(ds)
>>> [ax.get_xlabel() for ax in fig.axes]
['switching time S (flight samples)']
"""

from __future__ import annotations

import os
import textwrap
from collections.abc import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from rals_jax.ballistics import ball_position, distance_to_path
from rals_jax.config import Config, RobotParams
from rals_jax.engine.axes import METHOD_DIM
from rals_jax.engine.results import paired_split, summarize, wilson_interval
from rals_jax.robot.kinematics import forward_kinematics

#: Cell axes of a result (the grid's, without "launch").
CELL_DIMS = (METHOD_DIM, "snr_db", "vmax_deg_s", "switch_samples")
#: Line colour of each method (in every figure, :func:`plot_episode` included).
METHOD_COLORS = {
    "classical": "tab:orange",
    "rals": "tab:blue",
    "oracle": "tab:green",
    "kalman": "tab:brown",
    "fused": "tab:purple",
    "fused_time": "tab:red",
}
#: Marker of each method's lines where a figure has at most 20 points per line.
METHOD_MARKERS = {"classical": "s", "rals": "o", "oracle": "^", "kalman": "P", "fused": "D", "fused_time": "v"}
#: Methods drawn as a dashed reference line, their intervals as error bars instead of a band.
REFERENCE_METHODS = ("oracle",)
#: Legend label of each method.
METHOD_LABELS = {
    "classical": "classical",
    "rals": "RALS",
    "oracle": "oracle (true release state)",
    "kalman": "classical, Kalman filter",
    "fused": "fused (prior + every sample)",
    "fused_time": "fused + time-aware catch point",
}
#: Axis label of each cell dimension, with units.
AXIS_LABELS = {
    "snr_db": "SNR of the observed samples (dB)",
    "vmax_deg_s": "joint-velocity limit $v_{max}$ (deg/s)",
    "switch_samples": "switching time S (flight samples)",
    "drag_k": "air drag $k$ (1/m)",
    "latency_s": "sensing latency (s)",
    "drop_p": "frame-drop probability",
    "throw_var": "throw variability level",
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


def image_formats() -> dict[str, str]:
    """The image formats a figure can be saved in: ``{extension (no dot): description}``, from matplotlib.

    Here so that the command line checks an output name without importing matplotlib itself.
    """
    from matplotlib.figure import Figure

    return Figure().canvas.get_supported_filetypes()


def small_run_note(n_launches: int | None = None) -> str:
    """The note a reduced-size run (``rals-jax reproduce --small``, CI) puts on every figure it draws.

    Args:
      n_launches: launches per grid cell of the run (None: not stated).

    Returns:
      one line for :func:`add_note` or a plot function's ``note=``.

    >>> small_run_note(20)
    "small run: 20 launches per cell, tiny training, not the paper's size; its rates are not meaningful"
    """
    if n_launches is not None and (isinstance(n_launches, bool) or int(n_launches) != n_launches or n_launches < 1):
        raise ValueError(f"n_launches must be a positive whole number of launches per cell, got {n_launches!r}")
    size = f"{int(n_launches)} launches per cell, " if n_launches is not None else ""
    return f"small run: {size}tiny training, not the paper's size; its rates are not meaningful"


def add_note(fig, note: str | None) -> None:
    """Put ``note`` on ``fig`` as the first line of its title (a no-op for None or "").

    The figure's title (``suptitle``), not a free text: the constrained
    layout keeps room for it, so the note never overlaps a panel and stays
    on the figure however it is saved or displayed.

    Args:
      fig: a :class:`matplotlib.figure.Figure`.
      note: one line of text, e.g. :func:`small_run_note`.
    """
    if note is None or note == "":
        return
    if not isinstance(note, str):
        raise TypeError(f"note must be a str (one line put above the figure's title), got {type(note).__name__}")
    old = fig.get_suptitle()
    # Setting the title again resets its size to the default: keep the figure's own.
    size = next((x.get_fontsize() for x in fig.texts if old and x.get_text() == old), 11)
    # Wrapped to the figure's width (a character is about half the font size wide), so it is not cut off.
    width = max(int(fig.get_figwidth() * 72 / (0.55 * size)), 20)
    text = "\n".join(textwrap.wrap(f"[{note}]", width))
    fig.suptitle(f"{text}\n{old}" if old else text, fontsize=size)


def _finish(fig, path: str | os.PathLike | None, dpi: int = 120, note: str | None = None):
    add_note(fig, note)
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
        if dim == METHOD_DIM:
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
    ax,
    x,
    rate,
    n: int,
    color: str,
    label: str,
    ls: str = "-",
    marker: str | None = None,
    band: bool = True,
    lw: float = 1.5,
    alpha: float = 1.0,
) -> None:
    """A rate (fraction) as a line in percent with its 95 % Wilson interval: a band, or (not ``band``) thin bars."""
    rate = np.asarray(rate, np.float64)
    lo, hi = wilson_interval(np.rint(rate * n), n)
    if band:
        ax.fill_between(x, 100 * lo, 100 * hi, color=color, alpha=0.18, lw=0)
    else:
        # A reference line keeps its interval, as thin bars that leave the other methods' bands readable.
        err = [np.maximum(100 * (rate - lo), 0.0), np.maximum(100 * (hi - rate), 0.0)]
        ax.errorbar(x, 100 * rate, yerr=err, fmt="none", ecolor=color, elinewidth=0.8, capsize=2, alpha=0.7)
    ax.plot(x, 100 * rate, ls=ls, color=color, label=label, marker=marker, ms=4 if lw < 2 else 6, lw=lw, alpha=alpha)


def _coinciding(s, methods: Sequence[str], variables: Sequence[str]) -> dict[tuple[str, str], list[str]]:
    """(method, variable) -> the other methods whose line of that variable is identical in every panel.

    Two methods failing for the same cause on the same launches (e.g. the
    bad-prediction rate of classical and RALS after the switch to the same
    least-squares estimate) give identical lines; one would hide the other.
    """
    same: dict[tuple[str, str], list[str]] = {}
    for var in variables:
        vals = {m: np.asarray(s.sel({METHOD_DIM: m})[var].values) for m in methods}
        for m in methods:
            same[(m, var)] = [o for o in methods if o != m and np.array_equal(vals[m], vals[o])]
    return same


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
    note: str | None = None,
):
    """One panel per ``panel_dim`` value: rate(s) vs ``x_dim`` per method, with Wilson bands."""
    s = _fix(_summary(ds), (x_dim, panel_dim, METHOD_DIM), fixed)
    n = int(s["n"])
    methods = list(s[METHOD_DIM].values) if methods is None else list(methods)
    panels = s[panel_dim].values if panel_dim in s.dims else [None]
    fig, axes = _new_figure(len(panels), width, height)
    x = np.asarray(s[x_dim].values, np.float64)
    same = _coinciding(s, methods, list(variables))
    for ax, pv, letter in zip(axes, panels, "abcdefghijklmnopqrstuvwxyz", strict=False):
        cell = s if pv is None else s.sel({panel_dim: pv})
        for order, m in enumerate(methods):
            c = cell.sel({METHOD_DIM: m})
            color = METHOD_COLORS.get(m, "tab:gray")
            for var, (what, ls) in variables.items():
                label = METHOD_LABELS.get(m, m) + (f": {what}" if what else "")
                # A line identical to a later method's is drawn wide and pale under it, and the legend says so.
                under = [o for o in same[(m, var)] if methods.index(o) > order]
                over = [o for o in same[(m, var)] if methods.index(o) < order]
                if over:
                    label += " (coincides with " + ", ".join(METHOD_LABELS.get(o, o) for o in over) + ")"
                # The oracle is a reference ceiling: dashed, its interval as bars, so the methods' bands stay readable.
                ref = m in REFERENCE_METHODS
                _band(
                    ax,
                    x,
                    c[var].values,
                    n,
                    color,
                    label,
                    ls="--" if ref and not what else ls,
                    marker=METHOD_MARKERS.get(m, "o") if x.size <= 20 else None,
                    band=not ref,
                    lw=4.0 if under else 1.5,
                    alpha=0.55 if under else 1.0,
                )
        if pv is not None:
            ax.set_title(f"({letter}) " + PANEL_TITLES[panel_dim].format(float(pv)))
        ax.set_xlabel(AXIS_LABELS[x_dim])
        ax.grid(alpha=0.3)
        ax.set_ylim(-2, 102)
    axes[0].set_ylabel(ylabel)
    axes[0].legend(fontsize=8, loc="best")
    # The reference methods' intervals are error bars (see _band).
    intervals = ("bands and bars" if set(methods) & set(REFERENCE_METHODS) else "bands") + ": 95 % Wilson intervals"
    fig.suptitle(f"{title}\n{_context(s, (x_dim, panel_dim))}; {intervals}", fontsize=11)
    return _finish(fig, path, note=note)


# --------------------------------------------------------------------------- Figs. 11-14


#: Figs. 11 and 13: the success rate, a solid line.
SUCCESS_STYLE = {"success_rate": ("", "-")}


def _per_vmax(ds, x_dim: str, variables: Mapping, title: str, fixed, path, note: str | None):
    """Figs. 11-14: :func:`_rate_panels` of ``variables`` vs ``x_dim``, one panel per vmax."""
    ylabel = "success rate (%)" if variables is SUCCESS_STYLE else "failure rate (%)"
    return _rate_panels(ds, x_dim, "vmax_deg_s", variables, ylabel, title, fixed, path, note=note)


def plot_switching_time(
    ds, *, fixed: Mapping | None = None, path: str | os.PathLike | None = None, note: str | None = None
):
    """Fig. 11: success rate vs switching time S, one panel per vmax, one line per method.

    Args:
      ds: grid result (or its summary) with axes switching_samples (S, samples),
        vmax_deg_s (deg/s, one panel each) and method; any other axis has one
        value or is fixed.
      fixed: axis values to select, e.g. ``{"snr_db": 40.0}`` (dB).
      path: if given, write the figure there (PNG).
      note: a line above the title, e.g. :func:`small_run_note` (None: no note).

    Returns:
      the Figure (y: success, % of launches; bands: 95 % Wilson intervals).
    """
    return _per_vmax(ds, "switch_samples", SUCCESS_STYLE, "Fig. 11: success vs switching time", fixed, path, note)


def plot_failures_vs_switching(
    ds, *, fixed: Mapping | None = None, path: str | os.PathLike | None = None, note: str | None = None
):
    """Fig. 12: failure causes (no time, bad prediction) vs switching time S, one panel per vmax.

    Args:
      ds: grid result (or its summary) over S (samples), vmax (deg/s) and method.
      fixed: axis values to select, e.g. ``{"snr_db": 40.0}`` (dB).
      path: if given, write the figure there (PNG).
      note: a line above the title, e.g. :func:`small_run_note` (None: no note).

    Returns:
      the Figure (y: failures of each cause, % of launches; the paper's Fig. 12
      shows the no-time rate, the solid lines). A line identical to an
      earlier method's (classical and RALS fail by bad prediction on the same
      launches once both use the least-squares estimate) is drawn over a wide
      pale copy of it, and its legend entry says that they coincide.

    >>> import numpy as np, xarray as xr
    >>> cause = np.full((2, 1, 1, 2, 10), 2, "int8"); cause[..., :2] = 1; cause[1, ..., 5:] = 0
    >>> dims = ("method_name", "snr_db", "vmax_deg_s", "switch_samples", "launch")
    >>> ds = xr.Dataset({"caught": (dims, cause == 0), "cause": (dims, cause)},
    ...     coords={"method_name": ["classical", "rals"], "snr_db": [40.0], "vmax_deg_s": [135.0],
    ...             "switch_samples": [1, 20]})
    >>> legend = plot_failures_vs_switching(ds).axes[0].get_legend()
    >>> [t.get_text() for t in legend.get_texts()][2]
    'RALS: bad prediction (coincides with classical)'
    """
    return _per_vmax(ds, "switch_samples", CAUSE_STYLES, "Fig. 12: failure causes vs switching time", fixed, path, note)


def plot_snr(ds, *, fixed: Mapping | None = None, path: str | os.PathLike | None = None, note: str | None = None):
    """Fig. 13: success rate vs SNR, one panel per vmax, one line per method.

    Args:
      ds: grid result (or its summary) over snr_db (dB), vmax_deg_s (deg/s) and
        method; S has one value (the paper: 20 samples) or is fixed.
      fixed: axis values to select, e.g. ``{"switch_samples": 20}``.
      path: if given, write the figure there (PNG).
      note: a line above the title, e.g. :func:`small_run_note` (None: no note).

    Returns:
      the Figure (y: success, % of launches, with 95 % Wilson bands).
    """
    return _per_vmax(ds, "snr_db", SUCCESS_STYLE, "Fig. 13: success vs SNR", fixed, path, note)


def plot_failures_vs_snr(
    ds, *, fixed: Mapping | None = None, path: str | os.PathLike | None = None, note: str | None = None
):
    """Fig. 14: failure causes (bad prediction, no time) vs SNR, one panel per vmax.

    Args:
      ds: grid result (or its summary) over SNR (dB), vmax (deg/s) and method.
      fixed: axis values to select.
      path: if given, write the figure there (PNG).
      note: a line above the title, e.g. :func:`small_run_note` (None: no note).

    Returns:
      the Figure (y: failures of each cause, % of launches; the paper's Fig. 14
      shows the bad-prediction rate, the dashed lines).
    """
    return _per_vmax(ds, "snr_db", CAUSE_STYLES, "Fig. 14: failure causes vs SNR", fixed, path, note)


# --------------------------------------------------------------------------- Fig. 15


def plot_joint_velocity(
    ds, *, fixed: Mapping | None = None, path: str | os.PathLike | None = None, note: str | None = None
):
    """Fig. 15a: success rate vs the joint-velocity limit, one line per method.

    Args:
      ds: grid result (or its summary) over vmax_deg_s (deg/s) and method; SNR
        and S have one value each (the paper: 40 dB, S = 20) or are fixed.
      fixed: axis values to select.
      path: if given, write the figure there (PNG).
      note: a line above the title, e.g. :func:`small_run_note` (None: no note).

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
        note=note,
    )


def split_bars(ax, x: np.ndarray, counts: dict, parts, fontsize: float = 8) -> None:
    """Stacked bars of a paired split at positions ``x``: ``parts`` (var, label, colour) bottom to top.

    ``counts``: {var: launches per bar} (any shape of ``x``'s size); the
    "only" parts get their count written beside the bar.
    """
    bottom = np.zeros(x.size)
    for var, label, color in parts:
        h = np.asarray(counts[var], np.float64).reshape(x.size)
        ax.bar(x, h, bottom=bottom, color=color, label=label, width=0.7, edgecolor="white", lw=0.5)
        if var.startswith("only_"):
            for xi, yi, hi in zip(x, bottom, h, strict=True):
                if hi > 0:
                    ax.text(
                        xi + 0.37, yi + hi / 2, f"{int(hi)}", ha="left", va="center", fontsize=fontsize, color=color
                    )
        bottom += h


def plot_paired_split(
    ds,
    a: str = "rals",
    b: str = "classical",
    *,
    fixed: Mapping | None = None,
    path: str | os.PathLike | None = None,
    note: str | None = None,
):
    """Fig. 15b: launch-by-launch split per vmax: only ``a`` caught it, only ``b``, both, neither.

    Args:
      ds: per-episode grid result over vmax_deg_s (deg/s) with methods ``a``
        and ``b`` (the same launches in every cell), or the output of
        :func:`rals_jax.engine.results.paired_split`.
      a, b: the two methods compared (default RALS vs classical).
      fixed: values of the other axes (SNR dB, S samples) when they have several.
      path: if given, write the figure there (PNG).
      note: a line above the title, e.g. :func:`small_run_note` (None: no note).

    Returns:
      the Figure: stacked bars of launch counts per vmax (each bar sums to the
      launches per cell); the only-``a`` and only-``b`` counts are written on
      their segments.
    """
    split = ds if f"only_{a}" in ds else paired_split(ds, a, b)
    split = _fix(split, ("vmax_deg_s",), {k: v for k, v in (fixed or {}).items() if k != METHOD_DIM})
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
    split_bars(ax, x, {v: split[v].values for v, _, _ in parts}, parts, fontsize=8)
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
    return _finish(fig, path, note=note)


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
    note: str | None = None,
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
      note: a line above the title, e.g. :func:`small_run_note` (None: no note).
      max_points: at most this many points in the scatter.

    Returns:
      the Figure (y: share of launches, %).
    """
    if class_names is None:
        from rals_jax.world.launches import LAUNCH_CLASSES as class_names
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
    return _finish(fig, path, note=note)


# --------------------------------------------------------------------------- Figs. 5-10

#: Columns of an MSE triple [all 6 outputs, position, velocity] (see :mod:`rals_jax.experiments.studies`).
MSE_COLUMNS = {"all": 0, "position": 1, "velocity": 2}
#: Axis label of each MSE column, with units.
MSE_LABELS = {
    "all": "MSE, mean of 6 outputs (m² and (m/s)²)",
    "position": "position MSE (m²)",
    "velocity": "velocity MSE ((m/s)²)",
}
#: Label of each data split.
SPLIT_LABELS = {"train": "train", "val": "validation", "test": "test"}
#: Axis label of the input memory L.
MEMORY_LABEL = "input memory L (phase-A samples, 10 ms each)"
#: Axis labels of the six release-state components (Figs. 7, 8).
STATE_LABELS = ("$x_p$ (m)", "$y_p$ (m)", "$z_p$ (m)", "$v_{xp}$ (m/s)", "$v_{yp}$ (m/s)", "$v_{zp}$ (m/s)")
#: Colour and legend label of each model (Figs. 7-10).
MODEL_STYLES = {"model1": ("tab:blue", "Model 1"), "model2": ("tab:orange", "Model 2")}


def _seed_band(ax, x, mse, column: int, label: str, **kw):
    """Mean over seeds as a line with markers, lowest-highest seed as a band; ``mse`` (n_x, seeds, 3)."""
    m = np.asarray(mse, np.float64)[..., column]
    if m.ndim != 2 or m.shape[0] != len(x):
        raise ValueError(f"expected MSE of shape ({len(x)}, seeds, 3), got {np.shape(mse)}")
    line = ax.plot(x, m.mean(1), marker="o", ms=4, label=label, **kw)[0]
    ax.fill_between(x, m.min(1), m.max(1), color=line.get_color(), alpha=0.2, lw=0)
    return line


def _integer_axis(ax, x) -> None:
    from matplotlib.ticker import MaxNLocator

    if len(x) <= 12:  # few values: tick exactly those (L = 5, 10, ..., 30)
        ax.set_xticks(np.asarray(x))
    else:
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    if len(x) == 1:  # one point: give it some room instead of a zero-width axis
        ax.set_xlim(float(x[0]) - 1.0, float(x[0]) + 1.0)


def _where_text(**parts) -> str:
    fmt = {"hidden": "H = {}", "memory": "L = {}", "snr_db": "{:g} dB"}
    return ", ".join(fmt[k].format(v) for k, v in parts.items() if v is not None)


def plot_mse_vs_memory(
    study: Mapping,
    *,
    column: str = "all",
    model_name: str = "Model 1",
    hidden: int | None = None,
    snr_db: float | None = None,
    title: str = "Fig. 5",
    path: str | os.PathLike | None = None,
    note: str | None = None,
):
    """Fig. 5: train, validation and test MSE vs input memory L, one line per split.

    Args:
      study: :func:`rals_jax.mse_vs_memory` output: ``memory`` (n_L,) samples,
        ``train``/``val``/``test`` (n_L, seeds, 3) MSE [all, pos, vel].
      column: which MSE, ``"all"`` (the 6-output mean, Fig. 5), ``"position"``
        (m²) or ``"velocity"`` ((m/s)²).
      model_name, hidden, snr_db, title: for the title (H units, dB).
      path: if given, write the figure there (PNG).
      note: a line above the title, e.g. :func:`small_run_note` (None: no note).

    Returns:
      the Figure (log y; lines: mean over seeds, bands: lowest-highest seed).
    """
    where = _where_text(hidden=hidden, snr_db=snr_db)
    fig = _mse_vs(study, "memory", column, MEMORY_LABEL, f"{title}: {model_name} MSE vs memory ({where})")
    return _finish(fig, path, note=note)


def plot_mse_vs_hidden(
    study: Mapping,
    *,
    column: str = "all",
    chosen: int | None = 5,
    memory: int | None = None,
    snr_db: float | None = None,
    path: str | os.PathLike | None = None,
    note: str | None = None,
):
    """Fig. 6: train, validation and test MSE of Model 1 vs hidden width H.

    Args:
      study: :func:`rals_jax.mse_vs_hidden` output: ``hidden`` (n_H,) units,
        ``train``/``val``/``test`` (n_H, seeds, 3) MSE [all, pos, vel].
      column: ``"all"`` (Fig. 6), ``"position"`` (m²) or ``"velocity"`` ((m/s)²).
      chosen: the paper's choice (H = 5), marked by a dotted line (None: no mark).
      memory, snr_db: for the title (L samples, dB).
      path: if given, write the figure there (PNG).
      note: a line above the title, e.g. :func:`small_run_note` (None: no note).

    Returns:
      the Figure (log y; lines: mean over seeds, bands: lowest-highest seed).
    """
    title = f"Fig. 6: Model 1 MSE vs hidden width ({_where_text(memory=memory, snr_db=snr_db)})"
    fig = _mse_vs(study, "hidden", column, "hidden units H", title, mark=chosen, mark_label=f"the paper's H = {chosen}")
    return _finish(fig, path, note=note)


def _mse_vs(study: Mapping, x_key: str, column: str, xlabel: str, title: str, mark=None, mark_label: str = ""):
    """Figs. 5, 6: train / validation / test MSE vs ``study[x_key]`` (log y, seed bands); dotted line at ``mark``."""
    col = _column(column)
    x = np.asarray(study[x_key])
    fig, (ax,) = _new_figure(1, 6.0, 4.2)
    for split, label in SPLIT_LABELS.items():
        _seed_band(ax, x, study[split], col, label)
    if mark is not None:
        ax.axvline(mark, color="gray", ls=":", lw=1, label=mark_label)
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    _integer_axis(ax, x)
    ax.set_ylabel(MSE_LABELS[column])
    ax.grid(alpha=0.3, which="both")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8, title=f"{_n_seeds(study)} seeds: mean, band min-max", title_fontsize=8)
    return fig


def plot_model_comparison(
    model1: Mapping,
    model2: Mapping,
    *,
    hidden: int | None = None,
    snr_db: float | None = None,
    path: str | os.PathLike | None = None,
    note: str | None = None,
):
    """Figs. 9, 10: Model 2's position and velocity MSE vs memory L, against Model 1.

    One panel per quantity (position m², velocity (m/s)²): Model 2's train,
    validation and test MSE, Model 1's test MSE on the same outputs (dashed)
    and Model 1's overall test MSE (all 6 outputs, the paper's Fig. 5
    comparison; dotted).

    Args:
      model1, model2: :func:`rals_jax.mse_vs_memory` outputs over the same L
        (``memory`` (n_L,), ``train``/``val``/``test`` (n_L, seeds, 3)).
      hidden, snr_db: for the titles (units, dB).
      path: if given, write the figure there (PNG).
      note: a line above the title, e.g. :func:`small_run_note` (None: no note).

    Returns:
      the Figure (log y; lines: mean over seeds, bands: lowest-highest seed).
    """
    x = np.asarray(model2["memory"])
    if not np.array_equal(np.asarray(model1["memory"]), x):
        raise ValueError(f"the two studies have different L: {np.asarray(model1['memory'])} and {x}")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 4.4), layout="constrained")
    axes = fig.subplots(1, 2)
    for ax, column, fig_no in ((axes[0], "position", 9), (axes[1], "velocity", 10)):
        col = MSE_COLUMNS[column]
        for split, label in SPLIT_LABELS.items():
            _seed_band(ax, x, model2[split], col, f"Model 2, {label}")
        _seed_band(ax, x, model1["test"], col, f"Model 1, test (its {column} outputs)", color="k", ls="--")
        _seed_band(ax, x, model1["test"], MSE_COLUMNS["all"], "Model 1, test (all 6, Fig. 5)", color="0.5", ls=":")
        ax.set_yscale("log")
        ax.set_xlabel(MEMORY_LABEL)
        _integer_axis(ax, x)
        ax.set_ylabel(f"{MSE_LABELS[column]}; dotted: all 6")
        ax.grid(alpha=0.3, which="both")
        ax.set_title(f"Fig. {fig_no}: Model 2 {column} net vs Model 1", fontsize=10)
        ax.legend(fontsize=7)
    fig.suptitle(
        f"MSE vs memory ({_where_text(hidden=hidden, snr_db=snr_db)}); {_n_seeds(model2)} seeds: mean, band min-max",
        fontsize=11,
    )
    return _finish(fig, path, note=note)


def plot_noisy_copies(
    copies: Mapping[str, Mapping],
    *,
    snr_db: float | None = None,
    noise: str = "uniform",
    bins: int = 30,
    path: str | os.PathLike | None = None,
    note: str | None = None,
):
    """Figs. 7 (position, top row) and 8 (velocity, bottom row): predictions from noisy copies of one throw.

    Args:
      copies: model name (``"model1"``, ``"model2"``) -> the output of
        :func:`rals_jax.noisy_copies_prediction`: ``true`` (6,) release state,
        ``pred`` (n_copies, 6) predictions; position m, velocity m/s.
      snr_db, noise: for the title (dB, the noise distribution of the copies).
      bins: histogram bins per panel.
      path: if given, write the figure there (PNG).
      note: a line above the title, e.g. :func:`small_run_note` (None: no note).

    Returns:
      the Figure: one histogram panel per release-state component, one
      histogram per model (its standard deviation over the copies in the
      legend), the true value as a black line.
    """
    if not copies:
        raise ValueError("copies is empty")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 6.8), layout="constrained")
    axes = fig.subplots(2, 3)
    first = next(iter(copies.values()))
    true = np.asarray(first["true"], np.float64)
    n = np.asarray(first["pred"]).shape[0]
    for j, ax in enumerate(axes.flat):
        for m, c in copies.items():
            color, label = MODEL_STYLES.get(m, ("tab:gray", m))
            p = np.asarray(c["pred"], np.float64)[:, j]
            ax.hist(p, bins=bins, alpha=0.55, color=color, label=f"{label}: sd {p.std():.3g}")
        ax.axvline(true[j], color="k", lw=1.5, label="true release state")
        ax.set_xlabel("predicted " + STATE_LABELS[j])
        ax.set_ylabel("noisy copies")
        ax.legend(fontsize=7)
    where = "" if snr_db is None else f", {snr_db:g} dB"
    fig.suptitle(
        f"Figs. 7 (top, position) and 8 (bottom, velocity): predictions from {n} noisy copies of one throw "
        f"({noise} noise{where})",
        fontsize=11,
    )
    return _finish(fig, path, note=note)


#: Rows of the baseline figure: key of :func:`rals_jax.compare_baselines`'s output, label.
BASELINE_ROWS = {
    "mlp_best_val": "Model 2 MLP\n(best-validation seed)",
    "ridge": "ridge regression",
    "mean": "predict the\ntraining mean",
    "extrapolate_ca": "extrapolate,\nconstant acceleration",
    "extrapolate_cv": "extrapolate,\nconstant velocity",
}


def plot_baselines(
    baselines: Mapping,
    *,
    memory: int | None = None,
    snr_db: float | None = None,
    n_test: int | None = None,
    path: str | os.PathLike | None = None,
    note: str | None = None,
):
    """The net against simple release-state predictors on the same test split (not in the paper).

    Args:
      baselines: :func:`rals_jax.compare_baselines` output: ``mlp`` (seeds, 3)
        and ``mlp_best_val``, ``ridge``, ``mean``, ``extrapolate_ca``,
        ``extrapolate_cv`` (3,) test MSE [all, pos, vel].
      memory, snr_db, n_test: for the title (L samples, dB, test episodes).
      path: if given, write the figure there (PNG).
      note: a line above the title, e.g. :func:`small_run_note` (None: no note).

    Returns:
      the Figure: position (m²) and velocity ((m/s)²) test MSE per predictor,
      log y; the MLP's error bar spans its training seeds.
    """
    rows = [k for k in BASELINE_ROWS if k in baselines]
    pos, vel = MSE_COLUMNS["position"], MSE_COLUMNS["velocity"]
    fig, (ax,) = _new_figure(1, 10.0, 4.4)
    x = np.arange(len(rows))
    w = 0.38
    mse = np.array([np.asarray(baselines[k], np.float64) for k in rows])  # (rows, 3)
    ax.bar(x - w / 2, mse[:, pos], w, label="position (m²)")
    ax.bar(x + w / 2, mse[:, vel], w, label="velocity ((m/s)²)")
    if "mlp" in baselines and "mlp_best_val" in rows:
        mlp = np.asarray(baselines["mlp"], np.float64)  # (seeds, 3)
        i = rows.index("mlp_best_val")
        best = mse[i]
        ax.errorbar(
            [i - w / 2, i + w / 2],
            [best[pos], best[vel]],
            yerr=[
                [best[pos] - mlp[:, pos].min(), best[vel] - mlp[:, vel].min()],
                [mlp[:, pos].max() - best[pos], mlp[:, vel].max() - best[vel]],
            ],
            fmt="none",
            color="k",
            capsize=4,
            label=f"MLP: range over {mlp.shape[0]} seeds",
        )
    ax.set_yscale("log")
    ax.set_xticks(x, [BASELINE_ROWS[k] for k in rows], fontsize=8)
    ax.set_ylabel("test MSE of the release state (m² or (m/s)²)")
    ax.grid(alpha=0.3, axis="y", which="both")
    where = _where_text(memory=memory, snr_db=snr_db)
    tests = "" if n_test is None else f", {n_test} test episodes"
    ax.set_title(f"Release-state predictors on the same test split ({where}{tests}; not in the paper)", fontsize=10)
    ax.legend(fontsize=8)
    return _finish(fig, path, note=note)


def _column(column: str) -> int:
    if column not in MSE_COLUMNS:
        raise ValueError(f"column must be one of {sorted(MSE_COLUMNS)}, got {column!r}")
    return MSE_COLUMNS[column]


def _n_seeds(study: Mapping) -> int:
    return int(np.shape(study["test"])[1])


# --------------------------------------------------------------------------- one episode (rals-jax demo)

#: Error floor of the log-scale error panel, mm (an exact prediction is drawn there).
ERROR_FLOOR_MM = 0.1


def arm_points(q: np.ndarray, robot: RobotParams) -> np.ndarray:
    """Base, shoulder, elbow and end-effector positions of joint angles q.

    The elbow is the end effector of the same arm with l3 = 0, both from
    :func:`rals_jax.robot.kinematics.forward_kinematics`.

    Args:
      q: (..., 3) joint angles, rad.
      robot: :class:`rals_jax.config.RobotParams`.

    Returns:
      (..., 4, 3) positions, m.
    """
    q = jnp.asarray(q)
    elbow = forward_kinematics(q, robot.replace(links=jnp.asarray(robot.links) * jnp.array([1.0, 1.0, 0.0])))
    ee = forward_kinematics(q, robot)
    fixed = jnp.stack([jnp.asarray(robot.base, q.dtype), jnp.asarray(robot.shoulder, q.dtype)])
    fixed = jnp.broadcast_to(fixed, q.shape[:-1] + (2, 3))
    return np.asarray(jnp.concatenate([fixed, elbow[..., None, :], ee[..., None, :]], axis=-2), np.float64)


def _episode_end(tr, out, dt: float, t_ground: float) -> int:
    """Last instant of the episode: the catch, else the last instant the arm moved (its state is frozen after)."""
    if out.caught:
        return int(np.clip(np.searchsorted(tr.t, float(out.catch_time_s) - 1e-6 * dt), 0, len(tr.t) - 1))
    moved = np.nonzero(np.any(np.diff(tr.q, axis=0) != 0, axis=1))[0]
    last = moved[-1] + 1 if moved.size else 0
    return int(min(max(last, np.searchsorted(tr.t, 0.0)), np.searchsorted(tr.t, t_ground), len(tr.t) - 1))


def _arm_instants(tr, out, dt: float, t_ground: float) -> list[int]:
    """Four instants to draw the arm at: when it starts moving, two between, and the episode's end."""
    end = _episode_end(tr, out, dt, t_ground)
    start = int(np.searchsorted(tr.t, float(out.start_time_s) - 1e-6 * dt)) if out.start_time_s > -1 else 0
    start = min(start, end)
    return sorted({int(round(start + f * (end - start))) for f in (0.0, 1 / 3, 2 / 3, 1.0)})


def plot_episode(
    path: str | os.PathLike | None,
    config: Config,
    p0: np.ndarray,
    v0: np.ndarray,
    t_ground: float,
    traces: Mapping,
    outcomes: Mapping,
    title: str = "",
):
    """One launch under several methods: the paths, the arm, and the prediction error over time.

    Panels in reading order: top row, (a) side view (x-z) of the whole
    flight and (b) the catch-point error, the distance from the target in
    use at each instant to the true ball path (mm, log scale; the episode's
    outcome compares its last value with the catch radius to tell a bad
    prediction from no time); bottom row, (c) side view and (d) top view
    (x-y) near the robot, with the arm at four instants (faint = early; the
    legend lists the instants), and (e) the end-effector-to-ball distance
    (mm, log scale). (b) and (e) share their time axis, seconds since
    release. The predicted paths are drawn dashed in (a), (c) and (d), but
    they lie within millimetres of the true path there; (b) is where they
    differ.

    Args:
      path: image file to write (matplotlib picks the format from its extension), or None.
      config: the configuration of the episode (robot, g, dt, catch radius).
      p0, v0: (3,) true release state, m and m/s; t_ground: landing time, s.
      traces: method -> the episode's per-instant ``Trace`` from ``trace_episodes``, as numpy; read: t (K,) s,
        q (K, 3) rad, target (K, 3) m, has_target (K,), p_hat (K, 3) m, v_hat (K, 3) m/s, has_estimate (K,).
      outcomes: method -> the episode's ``Outcome``, numpy scalars; read: caught, catch_time_s (s),
        start_time_s (s).
      title: figure title.

    Returns:
      the :class:`matplotlib.figure.Figure`.
    """
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    g = float(config.params.g)
    dt = float(config.static.dt)
    radius_mm = 1000 * float(config.params.catch_radius)
    robot = config.params.robot
    base = np.asarray(robot.base, np.float64)
    p0, v0, t_ground = np.asarray(p0, np.float64), np.asarray(v0, np.float64), float(t_ground)
    ts = np.linspace(0.0, t_ground, 400)
    ball = np.asarray(ball_position(p0, v0, ts, g), np.float64)
    to_path = jax.jit(jax.vmap(lambda pt: distance_to_path(pt, jnp.asarray(p0), jnp.asarray(v0), t_ground, g)))

    # The arm at its instants, per method (drawn below), and the zoom box around the arm and the targets.
    instants = {m: _arm_instants(tr, outcomes[m], dt, t_ground) for m, tr in traces.items()}
    poses = {m: arm_points(np.asarray(tr.q)[instants[m]], robot) for m, tr in traces.items()}
    ends = {m: _episode_end(tr, outcomes[m], dt, t_ground) for m, tr in traces.items()}
    near = [base[None]] + [p.reshape(-1, 3) for p in poses.values()]
    near += [np.asarray(tr.target)[ends[m]][None] for m, tr in traces.items() if np.asarray(tr.has_target).any()]
    near = np.concatenate(near)
    lo, hi = near.min(axis=0) - 0.15, near.max(axis=0) + 0.15
    mid, half = 0.5 * (lo + hi), np.maximum(0.5 * (hi - lo), 0.35)
    box = {i: (mid[i] - half[i], mid[i] + half[i]) for i in range(3)}

    # Reading order: (a) the whole flight, (b) the error over time; (c), (d) the two views near the robot,
    # (e) the distance over time, under (b) with the same time axis.
    fig = Figure(figsize=(16, 9.6), layout="constrained")
    grid = fig.add_gridspec(2, 3, height_ratios=[1.0, 1.25])
    ax_a, ax_b = fig.add_subplot(grid[0, :2]), fig.add_subplot(grid[0, 2])
    ax_c, ax_d = fig.add_subplot(grid[1, 0]), fig.add_subplot(grid[1, 1])
    ax_e = fig.add_subplot(grid[1, 2], sharex=ax_b)
    views = {ax_a: (0, 2), ax_c: (0, 2), ax_d: (0, 1)}
    for ax, (i, j) in views.items():
        ax.plot(ball[:, i], ball[:, j], "k-", lw=2.2, label="true ball path", zorder=1)
        ax.plot(base[i], base[j], "ks", ms=6, label="robot base", zorder=4)

    for n_method, (method, tr) in enumerate(traces.items()):
        col = METHOD_COLORS.get(method, "tab:gray")
        name = METHOD_LABELS.get(method, method)
        out = outcomes[method]
        t = np.asarray(tr.t, np.float64)
        end = ends[method]
        # Later methods thinner, so a line drawn exactly over another one stays visible.
        lw = max(3.4 - 1.6 * n_method, 1.2)
        has = np.nonzero(np.asarray(tr.has_estimate))[0]
        if has.size:
            # The estimate in use when the last target was chosen (the trace
            # goes on past the episode's end with a frozen state).
            moved_target = np.nonzero(np.any(np.diff(tr.target, axis=0) != 0, axis=1))[0]
            k = moved_target[-1] + 1 if moved_target.size else has[0]
            k = max(min(k, end), has[0])
            pred = np.asarray(ball_position(tr.p_hat[k], tr.v_hat[k], ts, g), np.float64)
            for ax, (i, j) in views.items():
                ax.plot(
                    pred[:, i], pred[:, j], "--", color=col, lw=1.3, label=f"{name}: predicted path (t = {t[k]:.2f} s)"
                )
        kk = instants[method]
        for n, arm in enumerate(poses[method]):
            alpha = 0.25 + 0.75 * n / max(len(kk) - 1, 1)
            # The legend names the instants in drawing order, faint to solid: labels beside the poses,
            # which crowd together near the rest pose, would overlap.
            times = ", ".join(f"{t[m]:.2f}" for m in kk)
            label = f"{name}: arm at t = {times} s (faint to solid)" if n == len(kk) - 1 else None
            for ax, (i, j) in views.items():
                ax.plot(arm[:, i], arm[:, j], "-o", color=col, ms=3, lw=2, alpha=alpha, label=label, zorder=3)
        if np.asarray(tr.has_target).any():
            tgt = np.asarray(tr.target)[end]
            verdict = "caught" if out.caught else "missed"
            for ax, (i, j) in views.items():
                ax.plot(
                    tgt[i], tgt[j], "x", color=col, ms=10, mew=2, label=f"{name}: {verdict} (last target)", zorder=5
                )

        # (b) the catch-point error, (e) the end effector's distance to the ball, over the episode.
        on = np.asarray(tr.has_target, bool) & (np.arange(len(t)) <= end)
        if on.any():
            err_mm = 1000 * np.asarray(to_path(jnp.asarray(np.asarray(tr.target)[on])), np.float64)
            ax_b.plot(
                t[on], np.maximum(err_mm, ERROR_FLOOR_MM), "-", color=col, lw=lw, alpha=0.85, drawstyle="steps-post"
            )
        flying = (t >= 0) & (np.arange(len(t)) <= end)
        ee = np.asarray(forward_kinematics(jnp.asarray(np.asarray(tr.q)[flying]), robot), np.float64)
        b = np.asarray(ball_position(p0, v0, t[flying], g), np.float64)
        ax_e.plot(t[flying], 1000 * np.linalg.norm(ee - b, axis=1), "-", color=col, lw=lw, alpha=0.85)
        for ax in (ax_b, ax_e):
            if out.caught:
                ax.axvline(float(out.catch_time_s), color=col, lw=0.9, ls=":")

    ax_a.add_patch(
        Rectangle(
            (box[0][0], box[2][0]),
            box[0][1] - box[0][0],
            box[2][1] - box[2][0],
            fill=False,
            ls="--",
            lw=0.8,
            color="0.4",
            label="area of (c)",
        )
    )
    ax_a.set_xlim(min(ball[:, 0].min(), box[0][0]) - 0.2, max(ball[:, 0].max(), box[0][1]) + 0.2)
    ax_a.set_ylim(0.0, max(ball[:, 2].max(), box[2][1]) + 0.15)
    ax_c.set_xlim(*box[0])
    ax_c.set_ylim(*box[2])
    ax_d.set_xlim(*box[0])
    ax_d.set_ylim(*box[1])
    titles = {
        ax_a: "(a) side view, the whole flight (the dashed predicted paths lie within millimetres of it: see (b))",
        ax_c: "(c) side view near the robot; the arm at 4 instants (faint = early)",
        ax_d: "(d) top view near the robot",
    }
    for ax, (_, j) in views.items():
        ax.set_xlabel("x (m), toward the thrower")
        ax.set_ylabel("z (m)" if j == 2 else "y (m)")
        ax.grid(alpha=0.3)
        ax.set_aspect("equal")
        ax.set_title(titles[ax], fontsize=10)

    for ax in (ax_b, ax_e):
        ax.axhline(radius_mm, color="0.3", lw=1, ls="-.")
        ax.annotate(
            f"catch radius {radius_mm:g} mm",
            (0.01, radius_mm),
            xycoords=("axes fraction", "data"),
            xytext=(0, 3),
            textcoords="offset points",
            fontsize=8,
            color="0.3",
        )
        ax.axvline(0.0, color="0.5", lw=0.8)
        ax.set_yscale("log")
        ax.set_xlabel("time since release t (s); dotted: catch")
        ax.grid(alpha=0.3, which="both")
    # Room above the catch radius for its label.
    ax_b.set_ylim(ERROR_FLOOR_MM * 0.8, max(ax_b.get_ylim()[1], 3.0 * radius_mm))
    ax_b.set_ylabel("catch-point error (mm, log scale)")
    ax_b.set_title(
        "(b) prediction error: target in use to the true ball path\n"
        f"(a thin line on a thick one: the same target; {ERROR_FLOOR_MM:g} mm = exact)",
        fontsize=10,
    )
    ax_e.set_ylabel("end effector to ball (mm, log scale)")
    ax_e.set_title("(e) distance from the end effector to the ball", fontsize=10)

    handles, labels = ax_a.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=3, fontsize=8.5, frameon=False)
    fig.suptitle(title or "one episode")
    if path is not None:
        fig.savefig(os.fspath(path), dpi=110)
    return fig


__all__ = [
    "add_note",
    "arm_points",
    "plot_baselines",
    "plot_episode",
    "plot_failures_vs_snr",
    "plot_failures_vs_switching",
    "plot_joint_velocity",
    "plot_launch_classes",
    "plot_model_comparison",
    "plot_mse_vs_hidden",
    "plot_mse_vs_memory",
    "plot_noisy_copies",
    "plot_paired_split",
    "split_bars",
    "plot_snr",
    "plot_switching_time",
    "small_run_note",
]
