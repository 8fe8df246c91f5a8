"""The study "does anticipation still win in a less kind world?" (docs/beyond.md).

Four one-knob sweeps of the world of docs/model.md §11, each against the
paper's defaults (40 dB, no latency, no frame drops, no drag, S = 20):

- ``snr_db``: the SNR of the observed samples, 10 … 60 dB;
- ``latency_s``: the sensing latency, 0 … 100 ms;
- ``drop_p``: the frame-drop probability, 0 … 30 %;
- ``drag_k``: quadratic air drag off / tennis ball / light ball (1/m).

Each runs the methods :data:`STUDY_METHODS` (classical, rals, fused,
fused_time, oracle; docs/model.md §11.7) at vmax 90 / 135 / 180 deg/s on the
same launches and noise (paired cells). The files ``sweeps/beyond_*.toml``
define the same grids (:func:`study_sweep` builds them in code; a test
checks that they agree). Throw variability (a human thrower's spread) is
not implemented in the package and is not part of the study.

The any-policy ceiling (:func:`rals_jax.any_policy_ceiling`) bounds every
method on the drag-free path; it is drawn only on the panels whose world has
``drag_k = 0`` (SNR, latency, drops), never on the drag panels.

Run the whole study from a model file (Model 2, H = 5, at 10 … 60 dB)::

    python -m rals_jax.experiments.beyond --models models.msgpack --out runs/beyond --figures docs/figures
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from rals_jax.config import Config, paper
from rals_jax.engine.axes import METHOD_DIM, Grid
from rals_jax.engine.results import paired_split, summarize
from rals_jax.engine.stats import ceiling_successes, wilson_interval
from rals_jax.experiments import figures

#: The methods of the study, in drawing and table order (presets, docs/model.md §11.7).
STUDY_METHODS = ("classical", "rals", "fused", "fused_time", "oracle")
#: Joint-velocity limits of the study, deg/s (one figure panel each).
STUDY_VMAX = (90.0, 135.0, 180.0)
#: The switching time of every cell, flight samples (the paper's S = 20).
STUDY_S = 20
#: The vmax of the results table and the paired split, deg/s.
TABLE_VMAX = 135.0
#: The [model] table of the sweep files: the paper's Model 2 with H = 5, one restart.
STUDY_MODEL = {"kind": "model2", "hidden": 5, "seeds": 1}
#: Line colour, marker and label of each method in the study's figures (those of every figure).
METHOD_STYLE = {
    m: (figures.METHOD_COLORS[m], figures.METHOD_MARKERS[m], figures.METHOD_LABELS[m])
    for m in ("classical", "rals", "fused", "fused_time", "oracle")
}
#: Short method names for the figures' titles (the legends carry :data:`METHOD_STYLE`'s longer labels).
TITLE_NAMES = {
    "classical": "classical",
    "rals": "RALS",
    "fused": "fused",
    "fused_time": "fused + time-aware",
    "oracle": "oracle",
    "kalman": "Kalman",
}


def compared(methods: Sequence[str]) -> str:
    """The methods of a figure as one phrase for its title, in drawing order.

    >>> compared(["classical", "rals", "fused", "fused_time", "oracle"])
    'classical, RALS, fused, fused + time-aware and oracle'
    """
    names = [TITLE_NAMES.get(str(m), str(m)) for m in methods]
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


@dataclasses.dataclass(frozen=True)
class Knob:
    """One world knob of the study.

    Attributes:
      axis: the grid axis (a traced Params field, SI units: dB, s, probability, 1/m).
      short: the sweep's short name (``sweeps/beyond_<short>.toml``).
      levels: the swept values, in the axis's SI unit.
      default: the paper's value of the field.
      hardest: the level of the least kind world (lowest SNR, else highest value).
      label: x-axis label, with the displayed unit.
      scale: factor from the axis unit to the displayed one (s -> ms: 1000).
      unit: the displayed unit.
      ceiling_valid: the any-policy ceiling (drag-free path) bounds every level.
    """

    axis: str
    short: str
    levels: tuple[float, ...]
    default: float
    hardest: float
    label: str
    scale: float
    unit: str
    ceiling_valid: bool

    def describe(self, value: float) -> str:
        """A level in words with its unit: '10 dB', '100 ms', '30 %', 'k = 0.0452 1/m (light ball)'."""
        v = float(value) * self.scale
        if self.axis == "drag_k":
            name = DRAG_NAMES.get(round(float(value), 6))
            return f"k = {float(value):g} 1/m" + (f" ({name})" if name else "")
        return f"{v:g} {self.unit}"


#: Names of the drag levels (k in 1/m, docs/model.md §11.1).
DRAG_NAMES = {0.0: "no drag", 0.0198: "tennis ball", 0.0452: "light ball"}

#: The four knobs, in the study's order.
KNOBS: dict[str, Knob] = {
    k.axis: k
    for k in (
        Knob("snr_db", "snr", (10.0, 20.0, 30.0, 40.0, 50.0, 60.0), 40.0, 10.0, "SNR of the observed samples (dB)",
             1.0, "dB", True),
        Knob("latency_s", "latency", (0.0, 0.02, 0.04, 0.06, 0.08, 0.1), 0.0, 0.1, "sensing latency (ms)",
             1000.0, "ms", True),
        Knob("drop_p", "drops", (0.0, 0.05, 0.1, 0.2, 0.3), 0.0, 0.3, "frame-drop probability (%)",
             100.0, "%", True),
        Knob("drag_k", "drag", (0.0, 0.0198, 0.0452), 0.0, 0.0452, "air-drag coefficient k (1/m)",
             1.0, "1/m", False),
    )
}  # fmt: skip


def _knob(axis: str) -> Knob:
    if axis not in KNOBS:
        raise ValueError(f"unknown knob {axis!r}; the study's knobs are {tuple(KNOBS)}")
    return KNOBS[axis]


def study_grid(
    axis: str,
    n_launches: int = 1000,
    *,
    levels: Sequence[float] | None = None,
    vmax_deg_s: Sequence[float] = STUDY_VMAX,
    methods: Sequence[str] = STUDY_METHODS,
) -> Grid:
    """The grid of one knob: method x knob x vmax (deg/s) x S (= 20), ``n_launches`` per cell."""
    k = _knob(axis)
    lv = k.levels if levels is None else tuple(float(v) for v in levels)
    axes = {
        "method": tuple(methods),
        axis: lv,
        "vmax_deg_s": tuple(float(v) for v in vmax_deg_s),
        "switch_samples": (STUDY_S,),
    }
    return Grid(axes=axes, n_launches=n_launches)


def study_sweep(axis: str, n_launches: int = 1000, model_file: str | None = None, **grid_kw):
    """The :class:`rals_jax.experiments.sweep.Sweep` of ``sweeps/beyond_<short>.toml`` (seed 0, Model 2, H = 5).

    Args:
      axis: a knob of :data:`KNOBS`. n_launches: launches per cell.
      model_file: a model file to load (as ``rals-jax sweep --models``), or None to train.
      grid_kw: ``levels``, ``vmax_deg_s``, ``methods`` of :func:`study_grid`.
    """
    from rals_jax.experiments.sweep import MODEL_DEFAULTS, Sweep

    k = _knob(axis)
    model = dict(MODEL_DEFAULTS) | STUDY_MODEL | {"file": model_file}
    return Sweep(
        name=f"beyond_{k.short}",
        description=f"Beyond the paper (docs/beyond.md): success vs {k.label}",
        grid=study_grid(axis, n_launches, **grid_kw),
        seed=0,
        model=model,
        model_keys=tuple(sorted(STUDY_MODEL)),
    )


def _save_summary(ds, out_dir: str) -> None:
    s = summarize(ds)
    cols = ["successes", "success_rate", "success_low", "success_high", "bad_prediction_rate", "no_time_rate"]
    s[cols].to_dataframe()[cols].to_csv(os.path.join(out_dir, "summary.csv"))


def run_study(
    models,
    out_dir: str | os.PathLike | None = None,
    n_launches: int = 1000,
    *,
    knobs: Sequence[str] = tuple(KNOBS),
    levels: Mapping[str, Sequence[float]] | None = None,
    vmax_deg_s: Sequence[float] = STUDY_VMAX,
    methods: Sequence[str] = STUDY_METHODS,
    config: Config | None = None,
    seed: int = 0,
    progress: bool = False,
    log: Callable[[str], None] = print,
    chunk: int | None = None,
) -> dict:
    """Evaluate the study's grids and the any-policy ceiling.

    Args:
      models: what the rals / fused cells use: a model file path (Model 2
        covering every SNR of the SNR sweep, and 40 dB), a
        :class:`rals_jax.TrainedModels`, or a predictor ``fn((L, 6)) -> (6,)``;
        None only if no method needs one.
      out_dir: results folder (``<knob>/results.nc`` + ``summary.csv`` per knob,
        resumable, and ``ceiling.json``), or None to keep everything in memory.
      n_launches: launches per cell (the study: 1000).
      knobs: which knobs to run (default all four, :data:`KNOBS`).
      levels: per knob, other levels than the study's (axis SI units).
      vmax_deg_s: joint-velocity limits, deg/s. methods: preset names.
      config: the configuration of everything not swept (default :func:`rals_jax.paper`).
      seed: grid seed (launches and noise; the same in every knob, so all cells are paired).
      progress: show evaluate_grid's progress bar. log: where the one-line notes go.
      chunk: episodes per device and chunk (default the backend's); outcomes do not depend on it.

    Returns:
      ``{"results": {axis: xarray.Dataset}, "ceiling": dict}`` (:func:`ceiling_rates`, on the shared launches).
    """
    from rals_jax.engine.grid import evaluate_grid
    from rals_jax.estimate.model_io import load_models

    cfg = paper() if config is None else config
    if isinstance(models, (str, os.PathLike)):
        models = load_models(os.fspath(models), config=cfg)
    levels = dict(levels or {})
    results = {}
    for axis in knobs:
        grid = study_grid(axis, n_launches, levels=levels.get(axis), vmax_deg_s=vmax_deg_s, methods=methods)
        where = None if out_dir is None else os.path.join(os.fspath(out_dir), KNOBS[axis].short)
        if where is not None:
            os.makedirs(where, exist_ok=True)
        log(f"beyond: {axis} {grid.shape} x {n_launches} launches" + (f" -> {where}" if where else ""))
        ds = evaluate_grid(grid, cfg, seed, models, out_dir=where, progress=progress, chunk=chunk)
        if where is not None:
            _save_summary(ds, where)
        results[axis] = ds
    first = next(iter(results.values()))
    ceiling = ceiling_rates(first, cfg, vmax_deg_s)
    if out_dir is not None:
        with open(os.path.join(os.fspath(out_dir), "ceiling.json"), "w", encoding="utf-8") as f:
            json.dump(ceiling, f, indent=1)
    return {"results": results, "ceiling": ceiling}


def load_study(out_dir: str | os.PathLike, config: Config | None = None) -> dict:
    """Read a :func:`run_study` folder back: ``{"results": {axis: Dataset}, "ceiling": dict}`` (knobs present only).

    Also reads a folder of ``rals-jax sweep sweeps/beyond_<short>.toml --out DIR/<short>``
    runs; the ceiling is then computed (``config``: default :func:`rals_jax.paper`)
    and written as ``ceiling.json``.
    """
    from rals_jax.engine.results import load_results

    out_dir = os.fspath(out_dir)
    results = {}
    for axis, k in KNOBS.items():
        path = os.path.join(out_dir, k.short, "results.nc")
        if os.path.isfile(path):
            results[axis] = load_results(path)
    if not results:
        raise ValueError(f"{out_dir!r} holds no study results (<knob>/results.nc)")
    path = os.path.join(out_dir, "ceiling.json")
    if os.path.isfile(path):
        with open(path, encoding="utf-8") as f:
            ceiling = json.load(f)
    else:  # a folder of `rals-jax sweep` runs: compute it on their (shared) launches, and keep it
        first = next(iter(results.values()))
        cfg = config if config is not None else paper()
        ceiling = ceiling_rates(first, cfg, [float(v) for v in first["vmax_deg_s"].values])
        with open(path, "w", encoding="utf-8") as f:
            json.dump(ceiling, f, indent=1)
    return {"results": results, "ceiling": ceiling}


def start_times(config: Config) -> dict[str, float]:
    """When the arm can first move, s after release: ``anticipating`` ((L - T) dt) and ``classical`` (S dt)."""
    st = config.static
    return {
        "anticipating": (st.memory - st.throw_samples) * st.dt,
        "classical": STUDY_S * st.dt,
    }


def ceiling_rates(ds, config: Config, vmax_deg_s: Sequence[float] = STUDY_VMAX) -> dict:
    """The any-policy ceiling on the launches of a result, for both start times, per vmax.

    Valid only for a drag-free world (it uses the parabola of the true
    release state); latency, drops and SNR do not change it (it knows the
    true path).

    Returns:
      ``{"n": launches, "vmax_deg_s": [...], "<start>": {"start_time_s": t,
      "rate": [...], "low": [...], "high": [...]}}`` for start in
      ``anticipating`` / ``classical`` (fractions, Wilson 95 %).
    """
    starts = start_times(config)
    vm = [float(v) for v in vmax_deg_s]
    ok = ceiling_successes(ds, config, [starts["anticipating"], starts["classical"]], vm)  # (2, nv, n)
    n = ok.shape[-1]
    out: dict = {"n": int(n), "vmax_deg_s": vm}
    for i, name in enumerate(("anticipating", "classical")):
        k = ok[i].sum(-1)
        lo, hi = wilson_interval(k, n)
        out[name] = {
            "start_time_s": float(starts[name]),
            "rate": (k / n).tolist(),
            "low": np.asarray(lo).tolist(),
            "high": np.asarray(hi).tolist(),
        }
    return out


# --------------------------------------------------------------------------- tables


def _cell(s, method: str, axis: str, value: float, vmax: float):
    sel = s.sel({METHOD_DIM: method, "vmax_deg_s": vmax}).sel({axis: value}, method="nearest")
    return sel.squeeze()


def _pct(c) -> str:
    return f"{100 * float(c.success_rate):.1f} [{100 * float(c.success_low):.1f}, {100 * float(c.success_high):.1f}]"


def _rows(results: Mapping) -> list[tuple[str, str, float]]:
    """(row label, axis, level): the paper defaults, then the hardest level of each knob present."""
    rows = []
    base = next((a for a in results if KNOBS[a].default in _levels(results[a], a)), None)
    if base is not None:
        rows.append(("paper defaults (40 dB, 0 ms, 0 % drops, no drag)", base, KNOBS[base].default))
    for axis, ds in results.items():
        k = KNOBS[axis]
        lv = _levels(ds, axis)
        hard = min(lv) if axis == "snr_db" else max(lv)
        rows.append((f"{k.short}: {k.describe(hard)}", axis, hard))
    return rows


def _levels(ds, axis: str) -> list[float]:
    return [float(v) for v in ds[axis].values]


def _methods(results: Mapping) -> list[str]:
    return [str(m) for m in next(iter(results.values()))[METHOD_DIM].values]


def results_table(results: Mapping, vmax_deg_s: float = TABLE_VMAX) -> str:
    """Markdown: success % [95 % Wilson CI] per method at the paper defaults and at each knob's hardest level.

    Args:
      results: {axis: grid result} (:func:`run_study`'s ``"results"``).
      vmax_deg_s: the joint-velocity limit of the table, deg/s.
    """
    methods = _methods(results)
    n = int(next(iter(results.values())).sizes["launch"])
    head = f"| world (vmax {vmax_deg_s:g} deg/s, S = {STUDY_S}, {n} launches) | "
    head += " | ".join(METHOD_STYLE.get(m, ("", "", m))[2] for m in methods) + " |"
    lines = [head, "|---" * (len(methods) + 1) + "|"]
    for label, axis, level in _rows(results):
        s = summarize(results[axis])
        cells = [_pct(_cell(s, m, axis, level, vmax_deg_s)) for m in methods]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def causes_table(results: Mapping, vmax_deg_s: float = TABLE_VMAX) -> str:
    """Markdown: failure causes (bad prediction % / no time %, of all launches) per method and world.

    Rows as :func:`results_table`.
    """
    methods = _methods(results)
    head = f"| world (vmax {vmax_deg_s:g} deg/s): bad prediction % / no time % | "
    head += " | ".join(METHOD_STYLE.get(m, ("", "", m))[2] for m in methods) + " |"
    lines = [head, "|---" * (len(methods) + 1) + "|"]
    for label, axis, level in _rows(results):
        s = summarize(results[axis])
        cells = []
        for m in methods:
            c = _cell(s, m, axis, level, vmax_deg_s)
            cells.append(f"{100 * float(c.bad_prediction_rate):.1f} / {100 * float(c.no_time_rate):.1f}")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def split_table(results: Mapping, a: str = "fused", b: str = "rals", vmax_deg_s: float = TABLE_VMAX) -> str:
    """Markdown: the paired split of ``a`` against ``b`` (only a / only b / both / neither) per knob level.

    Counts are launches of one cell (the same launches and noise in both methods).
    """
    lines = [
        f"| knob | level | only {a} | only {b} | both | neither | {a} − {b} (points) |",
        "|---|---|---|---|---|---|---|",
    ]
    for axis, ds in results.items():
        k = KNOBS[axis]
        sp = paired_split(ds.sel({"vmax_deg_s": vmax_deg_s}), a, b)
        n = int(sp["n"])
        for lv in _levels(ds, axis):
            c = sp.sel({axis: lv}).squeeze()
            oa, ob = int(c[f"only_{a}"]), int(c[f"only_{b}"])
            lines.append(
                f"| {k.short} | {k.describe(lv)} | {oa} | {ob} | {int(c['both'])} | {int(c['neither'])} | "
                f"{100 * (oa - ob) / n:+.1f} |"
            )
    return "\n".join(lines)


def default_cells_agree(results: Mapping) -> dict[str, bool]:
    """Whether each knob's paper-default cells catch exactly the launches the first knob's do (per knob).

    Every knob's grid holds the paper's world at its default level, on the
    same launches and noise; only the world models differ (the lossy camera
    at zero latency and drops, RK4 at k = 0), which docs/model.md §11 says
    give the paper's episodes.
    """
    ref_axis = next(iter(results))
    ref = results[ref_axis]["caught"].sel({ref_axis: KNOBS[ref_axis].default}).values
    return {
        axis: bool(np.array_equal(ds["caught"].sel({axis: KNOBS[axis].default}).values, ref))
        for axis, ds in results.items()
    }


# --------------------------------------------------------------------------- figures


def _figure(n_panels: int, n_rows: int = 1, width: float = 4.6, height: float = 4.0, sharey: bool = True):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width * n_panels, height * n_rows), layout="constrained")
    axes = fig.subplots(n_rows, n_panels, sharey=sharey, squeeze=False)
    return fig, axes


def _suptitle(fig, *lines: str, fontsize: float = 10) -> None:
    """The figure's title, each line wrapped to the figure's width (a one-panel small run is narrow)."""
    import textwrap

    # A character is about half the font size wide, as figures.add_note reckons.
    width = max(int(fig.get_figwidth() * 72 / (0.55 * fontsize)), 20)
    fig.suptitle("\n".join("\n".join(textwrap.wrap(line, width)) for line in lines), fontsize=fontsize)


def _legend_columns(n_panels: int, most: int) -> int:
    """Legend columns under a row of ``n_panels`` panels: ``most``, fewer under one narrow panel."""
    return min(most, 2 * n_panels)


def _save(fig, path, note: str | None = None) -> None:
    figures.add_note(fig, note)
    if path is not None:
        path = os.fspath(path)
        if not path.lower().endswith(".png"):
            raise ValueError(f"figures are written as PNG: the path must end in .png, got {path!r}")
        if os.path.dirname(path):
            os.makedirs(os.path.dirname(path), exist_ok=True)
        fig.savefig(path, dpi=110)


def _x_axis(ax, k: Knob, x: np.ndarray) -> None:
    ax.set_xlabel(k.label)
    if k.axis == "drag_k":
        ax.set_xticks(x, [f"{v:g}\n{DRAG_NAMES.get(round(float(v), 6), '')}" for v in x])
    else:
        ax.set_xticks(x)


def plot_knob(
    ds,
    axis: str,
    ceiling: Mapping | None = None,
    *,
    path: str | os.PathLike | None = None,
    note: str | None = None,
):
    """Success rate (%) with 95 % Wilson bands vs one knob, one panel per vmax, one line per method.

    The title's first line names the methods compared and the knob, the
    second the fixed context (S, the other knobs, launches per cell).

    Args:
      ds: the knob's grid result (dims method, ``axis``, vmax_deg_s, switch_samples, launch).
      axis: the knob (:data:`KNOBS`).
      ceiling: :func:`ceiling_rates` of the same launches; drawn (dotted, with
        its interval in the legend) only where the knob keeps the path
        drag-free (not on the drag panels).
      path: if given, write the figure there (PNG).
      note: a line above the title, e.g. :func:`rals_jax.experiments.figures.small_run_note` (None: no note).

    Returns:
      the matplotlib Figure.
    """
    k = _knob(axis)
    s = summarize(ds).isel({"switch_samples": 0})
    n = int(s["n"])
    x = np.asarray(s[axis].values, np.float64) * k.scale
    vms = [float(v) for v in s["vmax_deg_s"].values]
    fig, axes = _figure(len(vms), height=4.6)
    for j, (ax, vm) in enumerate(zip(axes[0], vms, strict=True)):
        _knob_panel(ax, s, vm, x, k, ceiling)
        ax.set_title(f"({'abc'[j] if j < 3 else j}) $v_{{max}}$ = {vm:g} deg/s")
    axes[0][0].set_ylabel("success rate (% of launches)")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=_legend_columns(len(vms), 4), fontsize=8)
    no_ceiling = "" if k.ceiling_valid else "; no ceiling: it assumes the drag-free path"
    methods = [str(v) for v in s[METHOD_DIM].values]
    _suptitle(
        fig,
        f"{compared(methods)}: success rate vs {k.label}",
        f"S = {STUDY_S}, other knobs at the paper's defaults, {n} launches per cell; "
        f"bands: 95 % Wilson intervals{no_ceiling}",
    )
    _save(fig, path, note)
    return fig


def _knob_panel(ax, s, vm: float, x: np.ndarray, k, ceiling: Mapping | None) -> None:
    """One vmax panel of :func:`plot_knob`: each method's rate (%) and Wilson band vs the knob, and the ceilings."""
    for m in [str(v) for v in s[METHOD_DIM].values]:
        color, marker, label = METHOD_STYLE.get(m, ("tab:gray", "o", m))
        c = s.sel({METHOD_DIM: m, "vmax_deg_s": vm})
        ls = "--" if m == "oracle" else "-"
        ax.fill_between(x, 100 * c.success_low.values, 100 * c.success_high.values, color=color, alpha=0.15, lw=0)
        ax.plot(x, 100 * c.success_rate.values, ls=ls, color=color, marker=marker, ms=4, lw=1.5, label=label)
    if ceiling is not None and k.ceiling_valid and vm in ceiling["vmax_deg_s"]:
        i = ceiling["vmax_deg_s"].index(vm)
        for name, ls in (("anticipating", ":"), ("classical", "-.")):
            c = ceiling[name]
            r, lo, hi = 100 * c["rate"][i], 100 * c["low"][i], 100 * c["high"][i]
            label = f"any-policy ceiling (drag-free path), arm starting at {c['start_time_s']:+.2f} s"
            ax.axhline(r, color="0.3", ls=ls, lw=1.2, label=label)
            ax.text(x[-1], r - 1, f"{r:.1f} % [{lo:.1f}, {hi:.1f}]", ha="right", va="top", fontsize=7, color="0.3")
    _x_axis(ax, k, x)
    ax.set_ylim(-2, 102)
    ax.grid(alpha=0.3)


def _per_knob(results: Mapping, rows: int, height: float):
    """The knobs of ``results`` (one column each), the launches per cell, and the (figure, axes) for ``rows`` rows."""
    names = list(results)
    return names, int(next(iter(results.values())).sizes["launch"]), _figure(len(names), rows, width=4.2, height=height)


def plot_causes(
    results: Mapping,
    vmax_deg_s: float = TABLE_VMAX,
    *,
    path: str | os.PathLike | None = None,
    note: str | None = None,
):
    """Failure causes vs each knob at one vmax: row 1 bad prediction, row 2 no time (% of launches, Wilson bands).

    Args:
      results: {axis: grid result}. vmax_deg_s: the panel's vmax, deg/s.
      path: if given, write the figure there (PNG).
      note: a line above the title, e.g. :func:`rals_jax.experiments.figures.small_run_note` (None: no note).

    Returns:
      the matplotlib Figure.
    """
    axes_names, n, (fig, axes) = _per_knob(results, 2, 3.4)
    for j, axis in enumerate(axes_names):
        k = KNOBS[axis]
        s = summarize(results[axis]).isel({"switch_samples": 0}).sel({"vmax_deg_s": vmax_deg_s})
        x = np.asarray(s[axis].values, np.float64) * k.scale
        for i, (var, what) in enumerate((("bad_prediction_rate", "bad prediction"), ("no_time_rate", "no time"))):
            ax = axes[i][j]
            for m in [str(v) for v in s[METHOD_DIM].values]:
                color, marker, label = METHOD_STYLE.get(m, ("tab:gray", "o", m))
                r = np.asarray(s.sel({METHOD_DIM: m})[var].values, np.float64)
                lo, hi = wilson_interval(np.rint(r * n), n)
                ax.fill_between(x, 100 * lo, 100 * hi, color=color, alpha=0.15, lw=0)
                ax.plot(x, 100 * r, color=color, marker=marker, ms=4, lw=1.3, ls="--" if m == "oracle" else "-",
                        label=label)  # fmt: skip
            ax.set_ylabel(f"{what} (% of launches)")
            ax.grid(alpha=0.3)
            ax.set_ylim(-2, 102)
            _x_axis(ax, k, x)
            if i == 0:
                ax.set_title(f"({'abcd'[j] if j < 4 else j}) {k.short}")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=_legend_columns(len(axes_names), 5), fontsize=8)
    _suptitle(
        fig,
        f"{compared(_methods(results))}: failure causes (bad prediction, no time) vs each knob",
        f"vmax {vmax_deg_s:g} deg/s, S = {STUDY_S}, other knobs at the paper's defaults, {n} launches per cell; "
        "bands: 95 % Wilson intervals",
    )
    _save(fig, path, note)
    return fig


def plot_split(
    results: Mapping,
    a: str = "fused",
    b: str = "rals",
    vmax_deg_s: float = TABLE_VMAX,
    *,
    path: str | os.PathLike | None = None,
    note: str | None = None,
):
    """The paired split of ``a`` vs ``b`` per knob level at one vmax: stacked bars of launch counts.

    One panel per knob; each bar sums to the launches per cell; the only-``a``
    and only-``b`` counts are written beside their segments.

    Args:
      results: {axis: grid result}. a, b: the two methods compared (method names).
      vmax_deg_s: the panels' vmax, deg/s.
      path: if given, write the figure there (PNG).
      note: a line above the title, e.g. :func:`rals_jax.experiments.figures.small_run_note` (None: no note).

    Returns:
      the matplotlib Figure.
    """
    axes_names, n, (fig, axes) = _per_knob(results, 1, 3.8)
    ca, cb = METHOD_STYLE.get(a, ("tab:purple",))[0], METHOD_STYLE.get(b, ("tab:blue",))[0]
    la, lb = METHOD_STYLE.get(a, ("", "", a))[2], METHOD_STYLE.get(b, ("", "", b))[2]
    for j, axis in enumerate(axes_names):
        k = KNOBS[axis]
        sp = paired_split(results[axis].sel({"vmax_deg_s": vmax_deg_s}), a, b).isel({"switch_samples": 0})
        lv = _levels(results[axis], axis)
        ax = axes[0][j]
        xs = np.arange(len(lv))
        parts = (("both", "caught by both", "0.55"), (f"only_{a}", f"only {la}", ca), (f"only_{b}", f"only {lb}", cb),
                 ("neither", "caught by neither", "0.88"))  # fmt: skip
        figures.split_bars(ax, xs, {v: sp[v].values for v, _, _ in parts}, parts, fontsize=7)
        if axis == "drag_k":
            ax.set_xticks(xs, [f"{v:g}\n{DRAG_NAMES.get(round(v, 6), '')}" for v in lv])
        else:
            ax.set_xticks(xs, [f"{v * k.scale:g}" for v in lv])
        ax.set_xlabel(k.label)
        ax.set_ylim(0, n * 1.02)
        ax.set_title(f"({'abcd'[j] if j < 4 else j}) {k.short}")
    axes[0][0].set_ylabel(f"launches (of {n} per cell)")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=_legend_columns(len(axes_names), 4), fontsize=8)
    name_a, name_b = (TITLE_NAMES.get(m, m) for m in (a, b))
    _suptitle(
        fig,
        f"{name_a} vs {name_b}, launch by launch: caught by both, by only one or by neither, vs each knob",
        f"vmax {vmax_deg_s:g} deg/s, S = {STUDY_S}, other knobs at the paper's defaults, {n} launches per cell",
    )
    _save(fig, path, note)
    return fig


def draw_figures(
    study: Mapping, folder: str | os.PathLike, prefix: str = "beyond_", *, note: str | None = None
) -> list[str]:
    """Write every figure of the study into ``folder``; returns the PNG paths.

    ``<prefix><short>.png`` per knob (:func:`plot_knob`), ``<prefix>causes.png``
    (:func:`plot_causes`) and ``<prefix>split.png`` (:func:`plot_split`, fused vs rals),
    the last two at :data:`TABLE_VMAX` when the results hold it (else their first vmax).
    ``note`` (e.g. :func:`rals_jax.experiments.figures.small_run_note`) goes above every title.
    """
    folder = os.fspath(folder)
    results = study["results"]
    paths = []
    for axis, ds in results.items():
        p = os.path.join(folder, f"{prefix}{KNOBS[axis].short}.png")
        plot_knob(ds, axis, study.get("ceiling"), path=p, note=note)
        paths.append(p)
    vms = [float(v) for v in next(iter(results.values()))["vmax_deg_s"].values]
    vm = TABLE_VMAX if TABLE_VMAX in vms else vms[0]
    methods = _methods(results)
    p = os.path.join(folder, f"{prefix}causes.png")
    plot_causes(results, vm, path=p, note=note)
    paths.append(p)
    if "fused" in methods and "rals" in methods:
        p = os.path.join(folder, f"{prefix}split.png")
        plot_split(results, "fused", "rals", vm, path=p, note=note)
        paths.append(p)
    return paths


def tables_markdown(study: Mapping, vmax_deg_s: float = TABLE_VMAX) -> str:
    """Every table of the study as one markdown text (success, causes, split, ceiling, default-cell check)."""
    results = study["results"]
    parts = ["## Success % [95 % CI]", results_table(results, vmax_deg_s), "", "## Failure causes",
             causes_table(results, vmax_deg_s)]  # fmt: skip
    methods = _methods(results)
    if "fused" in methods and "rals" in methods:
        parts += ["", "## Paired split fused vs rals", split_table(results, "fused", "rals", vmax_deg_s)]
    c = study.get("ceiling")
    if c is not None:
        parts += ["", "## Any-policy ceiling (drag-free path)", "| start | " + " | ".join(
            f"{v:g} deg/s" for v in c["vmax_deg_s"]) + " |", "|---" * (len(c["vmax_deg_s"]) + 1) + "|"]  # fmt: skip
        for name in ("anticipating", "classical"):
            e = c[name]
            cells = [
                f"{100 * r:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]"
                for r, lo, hi in zip(e["rate"], e["low"], e["high"], strict=True)
            ]
            parts.append(f"| {e['start_time_s']:+.2f} s ({name}) | " + " | ".join(cells) + " |")
    agree = default_cells_agree(results)
    parts += ["", "Paper-default cells identical across knobs: " + ", ".join(f"{a}: {v}" for a, v in agree.items())]
    return "\n".join(parts) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m rals_jax.experiments.beyond --models FILE --out DIR [--launches N] [--figures DIR]``."""
    import argparse
    import time

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--models", required=True, help="model file (Model 2, H = 5, at 10..60 dB)")
    ap.add_argument("--out", required=True, help="results folder (resumable)")
    ap.add_argument("--launches", type=int, default=1000, help="launches per cell")
    ap.add_argument("--figures", default=None, help="folder for the PNG figures (default: OUT)")
    ap.add_argument("--load", action="store_true", help="load the results in OUT instead of running")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    study = load_study(args.out) if args.load else run_study(args.models, args.out, args.launches, progress=True)
    t1 = time.perf_counter()
    paths = draw_figures(study, args.figures or args.out)
    text = tables_markdown(study)
    with open(os.path.join(args.out, "tables.md"), "w", encoding="utf-8") as f:
        f.write(text)
    print(text)
    print(f"study {t1 - t0:.1f} s, figures {time.perf_counter() - t1:.1f} s: {', '.join(paths)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
