"""Throw variability study (docs/throw_variability.md; the world of docs/model.md §11.9).

For each variability level s: train Model 2 (hidden 5, the paper's splits)
at 40 dB on throws of level s, report its test MSE, then evaluate classical,
RALS, fused, fused_time and the oracle at 90 / 135 / 180 deg/s (one grid per
level: method x throw_var x vmax_deg_s, one compile), S = 20, 40 dB on
launches whose throws have level s; plus the cross case, the net trained at
s = 0 on throws of s = 2. The joint-velocity limit does not enter training.
Every level uses the same training key (the same training launches and
noise draws: only the swings differ) and the same evaluation seed (the
same launches and flight noise: paired across s).

Run ``python -m rals_jax.experiments.variability --figure F --json J``.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from rals_jax.config import Config, paper
from rals_jax.engine import stats
from rals_jax.engine.axes import METHOD_DIM, Grid
from rals_jax.engine.grid import evaluate_grid
from rals_jax.engine.results import paired_split, summarize
from rals_jax.estimate.anticipation import TrainedModels, predict_release
from rals_jax.estimate.datasets import make_splits
from rals_jax.estimate.training import PAPER_SPLITS, train_models
from rals_jax.fileio import to_json
from rals_jax.version import __version__

#: Variability levels of the study (0 the template, 1 medium, 2 high).
LEVELS = (0.0, 1.0, 2.0)
#: Methods evaluated at every level (docs/model.md §11.7).
METHODS = ("classical", "rals", "fused", "fused_time", "oracle")
SNR_DB = 40.0
#: Joint-velocity limits of the evaluation, deg/s (those of the project's other studies).
VMAXES = (90.0, 135.0, 180.0)
#: The vmax of the training config and of the per-level table, deg/s (training does not depend on it).
VMAX_DEG_S = 135.0
#: The paired comparisons of the compact table: (a, b) -> a's success rate minus b's.
PAIRS = (("rals", "classical"), ("fused", "rals"))
SWITCH_SAMPLES = 20
HIDDEN = 5
#: Training iteration cap (the paper's 5000; training stops 250 iterations after the best validation loss).
MAX_ITER = 5000
#: The (train level, evaluation level) of the mismatched net: the world varies and the net does not know it.
CROSS = (0.0, 2.0)


def study_config(level: float) -> Config:
    """The study's configuration at variability ``level`` s: 40 dB, 135 deg/s, S = 20, L = 20."""
    return paper(snr_db=SNR_DB, vmax_deg_s=VMAX_DEG_S, switch_samples=SWITCH_SAMPLES, throw_var=float(level))


def train_level(
    level: float,
    seed: int = 0,
    max_iter: int = MAX_ITER,
    sizes: Sequence[int] = PAPER_SPLITS,
    optimizer: str = "lbfgs",
) -> TrainedModels:
    """Model 2 (hidden 5) trained at 40 dB on throws of level ``level``.

    Args:
      level: throw variability s (dimensionless, [0, 5]).
      seed: training key ``jax.random.key(seed)``; the same at every level, so
        the training launches and noise draws are shared and only the swings differ.
      max_iter: L-BFGS iteration cap (patience 250, the paper's).
      sizes: (train, validation, test) launches (paper: 1500, 1000, 500).
      optimizer: "lbfgs" (the study's) or "adam" (compiles faster: tiny runs).

    Returns:
      the :class:`TrainedModels` (one SNR, one width, one seed).
    """
    return train_models(
        jax.random.key(seed),
        study_config(level),
        snr_db=SNR_DB,
        hidden=HIDDEN,
        model="model2",
        optimizer=optimizer,
        max_iter=max_iter,
        sizes=sizes,
    )


def net_errors(models: TrainedModels, level: float, seed: int = 0, sizes: Sequence[int] = PAPER_SPLITS) -> dict:
    """Test-split errors of ``models`` on throws of level ``level``.

    The test split is the one :func:`train_level` (same ``seed`` and ``sizes``)
    makes at ``level``: the held-out launches of training, with throws of that level.

    Returns:
      dict with ``pos`` and ``vel``: (mean, low, high) of the MSE per
      component, m^2 and (m/s)^2 (mean over the test launches and the three
      axes, as ``TrainedModels.metrics["test_mse"]``); low/high a 95 %
      normal interval of that mean over launches; ``n`` the test launches.
    """
    test = make_splits(jax.random.key(seed), study_config(level), [SNR_DB], sizes)[0].test
    n, mem = test.x.shape[0], models.memory
    x = jnp.asarray(test.x)
    obs = jnp.concatenate([x[:, : 3 * mem].reshape(n, mem, 3), x[:, 3 * mem :].reshape(n, mem, 3)], axis=-1)
    err2 = (np.asarray(predict_release(models, obs), np.float64) - np.asarray(test.y, np.float64)) ** 2
    out = {"n": int(n)}
    for name, cols in (("pos", slice(0, 3)), ("vel", slice(3, 6))):
        per = err2[:, cols].mean(axis=1)  # (n,) per launch
        mean, half = float(per.mean()), float(1.96 * per.std(ddof=1) / np.sqrt(n))
        out[name] = (mean, mean - half, mean + half)
    return out


def paired_gain(ds, a: str, b: str) -> dict:
    """Paired comparison of methods ``a`` and ``b`` in one cell (``ds`` with only the method and launch dims left).

    Returns:
      dict: ``counts`` (``only_<a>``, ``only_<b>``, ``both``, ``neither``),
      ``gain`` a's minus b's success rate (fraction) and ``gain_ci`` its 95 %
      paired (normal, McNemar-type) interval (b_ − c_)/n ± 1.96·√(b_ + c_ − (b_ − c_)²/n)/n:
      :func:`rals_jax.engine.stats.paired_gain` with ddof 0, as docs/throw_variability.md states it.
    """
    split = paired_split(ds, a, b).squeeze()
    counts = {k: int(split[k]) for k in (f"only_{a}", f"only_{b}", "both", "neither")}
    caught = ds["caught"].squeeze()
    gain, low, high = stats.paired_gain(caught.sel({METHOD_DIM: a}).values, caught.sel({METHOD_DIM: b}).values, ddof=0)
    return {"counts": counts, "gain": gain, "gain_ci": (low, high)}


def level_grid(level: float, n_launches: int = 1000, vmaxes: Sequence[float] = VMAXES) -> Grid:
    """The grid of one level: :data:`METHODS` x throw_var = [level] x vmax_deg_s = ``vmaxes`` (deg/s)."""
    axes = {"method": list(METHODS), "throw_var": [float(level)], "vmax_deg_s": [float(v) for v in vmaxes]}
    return Grid(axes=axes, n_launches=n_launches)


def evaluate_level(
    models: TrainedModels,
    level: float,
    n_launches: int = 1000,
    seed: int = 1,
    vmaxes: Sequence[float] = VMAXES,
    chunk: int | None = None,
) -> dict:
    """Success of :data:`METHODS` on ``n_launches`` launches with throws of level ``level``, at each vmax.

    One grid (method x throw_var = [level] x vmax_deg_s = ``vmaxes``): one
    compile, the same launches and flight noise in every cell.

    Args:
      models: the nets of rals, fused and fused_time (trained at 40 dB).
      level: throw variability s of the evaluation throws. Fused's prior
        variance is the nets' stored validation MSE where they were trained
        on this level, else (the cross row) measured on calibration throws
        of the level (docs/model.md §11.5).
      n_launches: launches (the same for every level with the same ``seed``).
      seed: :func:`rals_jax.evaluate_grid`'s seed.
      vmaxes: joint-velocity limits, deg/s; must hold :data:`VMAX_DEG_S`.
      chunk: episodes per device and chunk (default the backend's); outcomes do not depend on it.

    Returns:
      dict: ``n``; ``by_vmax`` {vmax: cell}, each cell with ``success``
      {method: (low, rate, high)} (fractions, 95 % Wilson),
      ``bad_prediction`` {method: rate} and, per pair (a, b) of :data:`PAIRS`,
      ``"<a>-<b>"``: :func:`paired_gain`; at :data:`VMAX_DEG_S`, the table's fields at the
      top level (``success``, ``bad_prediction``, ``paired``, ``gain``, ``gain_ci``).
    """
    vmaxes = [float(v) for v in vmaxes]
    if VMAX_DEG_S not in vmaxes:
        raise ValueError(f"vmaxes must hold the table's {VMAX_DEG_S:g} deg/s, got {vmaxes}")
    ds = evaluate_grid(level_grid(level, n_launches, vmaxes), study_config(level), seed, models=models, chunk=chunk)
    summ = summarize(ds)
    by_vmax = {}
    for v in vmaxes:
        cell_ds = ds.sel({"vmax_deg_s": v})
        success, bad = {}, {}
        for m in METHODS:
            cell = summ.sel({METHOD_DIM: m, "vmax_deg_s": v}).squeeze()
            success[m] = (float(cell["success_low"]), float(cell["success_rate"]), float(cell["success_high"]))
            bad[m] = float(cell["bad_prediction_rate"])
        out = {"success": success, "bad_prediction": bad}
        for a, b in PAIRS:
            out[f"{a}-{b}"] = paired_gain(cell_ds, a, b)
        by_vmax[v] = out
    main = by_vmax[VMAX_DEG_S]
    rc = main["rals-classical"]
    return {
        "n": int(ds.sizes["launch"]),
        "by_vmax": by_vmax,
        "success": main["success"],
        "bad_prediction": main["bad_prediction"],
        "paired": rc["counts"],
        "gain": rc["gain"],
        "gain_ci": rc["gain_ci"],
    }


def run_study(
    seed: int = 0,
    levels: Sequence[float] = LEVELS,
    max_iter: int = MAX_ITER,
    n_launches: int = 1000,
    sizes: Sequence[int] = PAPER_SPLITS,
    cross: tuple[float, float] | None = CROSS,
    eval_seed: int = 1,
    log=None,
    vmaxes: Sequence[float] = VMAXES,
    optimizer: str = "lbfgs",
    chunk: int | None = None,
) -> dict:
    """The whole study: a row per level, then the cross row.

    Args:
      seed: training key seed (every level). levels: the s values.
      max_iter, sizes, optimizer / n_launches, eval_seed, vmaxes, chunk: :func:`train_level` / :func:`evaluate_level`.
      cross: (s_train, s_eval) of the mismatched net (s_train in ``levels``), or None.
      log: optional ``print``-like callable for progress.

    Returns:
      dict with ``setup`` (the settings) and ``rows``: per row ``label``, ``train_level``,
      ``eval_level``, ``test_mse_pos`` (m^2), ``test_mse_vel`` ((m/s)^2), ``test``
      (:func:`net_errors`), ``stop_iter`` (per head), ``train_s`` / ``eval_s`` (wall
      seconds) and the :func:`evaluate_level` fields.
    """
    say = log or (lambda *a: None)
    models, rows = {}, []

    def row(s_train, s_eval, label):
        t = time.perf_counter()
        ev = evaluate_level(models[s_train], s_eval, n_launches, eval_seed, vmaxes, chunk)
        eval_s = time.perf_counter() - t
        te = net_errors(models[s_train], s_eval, seed, sizes)
        r = {
            "label": label,
            "train_level": float(s_train),
            "eval_level": float(s_eval),
            "test_mse_pos": te["pos"][0],
            "test_mse_vel": te["vel"][0],
            "test": te,
            "stop_iter": np.asarray(models[s_train].curves["stop_iter"]).ravel().tolist(),
            "train_s": train_s[s_train],
            "eval_s": eval_s,
            **ev,
        }
        say(f"{label}: {json.dumps(to_json(r, key=_json_key, drop=('models',)))}")
        rows.append(r)

    train_s = {}
    for s in levels:
        t = time.perf_counter()
        models[s] = train_level(s, seed, max_iter, sizes, optimizer)
        train_s[s] = time.perf_counter() - t
        row(s, s, f"s = {s:g}")
    if cross is not None:
        row(cross[0], cross[1], f"net of s = {cross[0]:g} on s = {cross[1]:g}")
    setup = _study_setup(levels, vmaxes, max_iter, optimizer, sizes, seed, eval_seed, n_launches)
    return {"setup": setup, "rows": rows, "models": models}


def _study_setup(levels, vmaxes, max_iter, optimizer, sizes, seed, eval_seed, n_launches) -> dict:
    """The settings of a :func:`run_study` run, as its result's ``setup`` records them."""
    return {
        "levels": [float(s) for s in levels],
        "methods": list(METHODS),
        "snr_db": SNR_DB,
        "vmax_deg_s": VMAX_DEG_S,
        "vmaxes": [float(v) for v in vmaxes],
        "switch_samples": SWITCH_SAMPLES,
        "hidden": HIDDEN,
        "model": "model2",
        "max_iter": int(max_iter),
        "optimizer": optimizer,
        "sizes": [int(v) for v in sizes],
        "seed": int(seed),
        "eval_seed": int(eval_seed),
        "n_launches": int(n_launches),
        "version": __version__,
    }


def study_json(study: dict) -> dict:
    """:func:`run_study`'s result as plain JSON data (the models left out; float keys as text)."""
    return to_json(study, key=_json_key, drop=("models",))


def _json_key(k):
    """A float key as text (``0.5`` -> ``"0.5"``, ``1.0`` -> ``"1"``), as the study's JSON has always named levels."""
    return f"{k:g}" if isinstance(k, float) else k


def table_markdown(study: dict) -> str:
    """The study at :data:`VMAX_DEG_S` as a markdown table: test MSE, success (95 % Wilson), the paired gain."""
    head = (
        "| case | test MSE pos (m²) | test MSE vel ((m/s)²) | "
        + " | ".join(f"{m} (%)" for m in METHODS)
        + " | gain rals − classical (pp) | only rals / only classical / both / neither |"
    )
    lines = [head, "|" + "---|" * (len(METHODS) + 5)]
    for r in study["rows"]:
        cells = [
            f"{100 * r['success'][m][1]:.1f} [{100 * r['success'][m][0]:.1f}, {100 * r['success'][m][2]:.1f}]"
            for m in METHODS
        ]
        p = r["paired"]
        lo, hi = r["gain_ci"]
        lines.append(
            f"| {r['label']} | {_mse_cell(r['test']['pos'])} | {_mse_cell(r['test']['vel'], sci=False)} | "
            + " | ".join(cells)
            + f" | {100 * r['gain']:+.1f} [{100 * lo:+.1f}, {100 * hi:+.1f}]"
            + f" | {p['only_rals']} / {p['only_classical']} / {p['both']} / {p['neither']} |"
        )
    return "\n".join(lines)


def _mse_cell(mle, sci: bool = True) -> str:
    """'1.07e-04 [0.94, 1.20]' (interval in units of the leading factor), or '0.148 [0.128, 0.167]' (3 digits)."""
    mean, lo, hi = mle
    if not sci:
        return f"{mean:.3g} [{lo:.3g}, {hi:.3g}]"
    exp = int(np.floor(np.log10(abs(mean)))) if mean else 0
    f = 10.0**exp
    return f"{mean:.2e} [{lo / f:.2f}, {hi / f:.2f}]"


def gain_table_markdown(study: dict) -> str:
    """The paired gains of :data:`PAIRS` (pp, 95 % paired interval) per case and vmax, as a markdown table."""
    vmaxes = study["setup"]["vmaxes"]
    head = "| case | " + " | ".join(f"{a} − {b}, {v:g} deg/s (pp)" for v in vmaxes for a, b in PAIRS) + " |"
    lines = [head, "|" + "---|" * (1 + len(vmaxes) * len(PAIRS))]
    for r in study["rows"]:
        cells = []
        for v in vmaxes:
            for a, b in PAIRS:
                g = r["by_vmax"][v][f"{a}-{b}"]
                lo, hi = g["gain_ci"]
                cells.append(f"{100 * g['gain']:+.1f} [{100 * lo:+.1f}, {100 * hi:+.1f}]")
        lines.append(f"| {r['label']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _yerr(mean, lo, hi):
    """Asymmetric error bars, clipped at 0 (a Wilson bound can round past the rate)."""
    mean, lo, hi = (np.atleast_1d(np.asarray(v, np.float64)) for v in (mean, lo, hi))
    return [np.maximum(mean - lo, 0.0), np.maximum(hi - mean, 0.0)]


def _success_panel(ax, rows: list, cross: list, s: np.ndarray, v: float, su: dict, handles: dict) -> None:
    """One vmax panel of :func:`plot_study`: success (%, 95 % Wilson) per method vs s; the cross case open squares."""
    from rals_jax.experiments.figures import METHOD_COLORS, METHOD_LABELS, METHOD_MARKERS

    offsets = np.linspace(-0.12, 0.12, len(METHODS))
    for j, m in enumerate(METHODS):
        lo, rate, hi = (np.array([r["by_vmax"][v]["success"][m][i] for r in rows]) * 100 for i in range(3))
        h = ax.errorbar(
            s + offsets[j],
            rate,
            yerr=_yerr(rate, lo, hi),
            marker=METHOD_MARKERS[m],
            color=METHOD_COLORS[m],
            capsize=3,
            label=METHOD_LABELS[m],
        )
        handles.setdefault(METHOD_LABELS[m], h)
    for r in cross:
        for j, m in enumerate(("rals", "fused", "fused_time")):
            lo, rate, hi = (100 * x for x in r["by_vmax"][v]["success"][m])
            label = f"{METHOD_LABELS[m]}, net of s = {r['train_level']:g} on s = {r['eval_level']:g} (open)"
            x = [r["eval_level"] + 0.25 + 0.07 * j]
            h = ax.errorbar(x, [rate], yerr=_yerr(rate, lo, hi), marker="s", mfc="none", color=METHOD_COLORS[m],
                            capsize=3, linestyle="none", label=label)  # fmt: skip
            handles.setdefault(label, h)
    ax.set_xlabel("throw variability s (evaluation throws)")
    ax.set_ylabel("success rate, % (95 % Wilson)")
    ax.set_title(f"vmax {v:g} deg/s, S = {su['switch_samples']}, {su['snr_db']:g} dB, n = {su['n_launches']}")
    ax.set_xticks(s)
    ax.set_xlim(s.min() - 0.3, s.max() + 0.5)
    ax.grid(alpha=0.3)


def _mse_panel(ax, rows: list, cross: list, s: np.ndarray, key: str, su: dict, handles: dict) -> None:
    """One MSE panel of :func:`plot_study`: the nets' test MSE ("pos" or "vel", 95 % normal) vs s, cross marked."""
    mean, lo, hi = (np.array([r["test"][key][i] for r in rows]) for i in range(3))
    h = ax.errorbar(s, mean, yerr=_yerr(mean, lo, hi), marker="o", color="k", capsize=4)
    handles.setdefault("net trained at its own s (test MSE)", h)
    for r in cross:
        m, lo_c, hi_c = r["test"][key]
        x = [r["eval_level"] + 0.05]
        h = ax.errorbar(x, [m], yerr=_yerr(m, lo_c, hi_c), marker="s", color="C3", capsize=4, linestyle="none")
        handles.setdefault(f"net of s = {r['train_level']:g} on s = {r['eval_level']:g} (test MSE)", h)
    ax.set_yscale("log")
    ax.set_xlabel("throw variability s (evaluation throws)")
    ax.set_xticks(s)
    ax.grid(alpha=0.3, which="both")


def plot_study(study: dict, path: str | Path, *, note: str | None = None) -> Path:
    """Figure: success rate vs s, one panel per vmax (every method, 95 % Wilson), then the nets' test MSE.

    The title names the methods compared. Top row: success per method vs s at each vmax, the cross case as open
    squares. Bottom row: test MSE of the release position and velocity vs s
    (95 % normal intervals), the cross case marked; the last slot holds the legend.

    Args:
      study: :func:`run_study`'s result.
      path: the PNG to write (its folder is created).
      note: a line above the figure, e.g. :func:`rals_jax.experiments.figures.small_run_note` (None: no note).

    Returns:
      the written path (PNG).
    """
    # A Figure of its own, as every figure of the package: no pyplot state, no backend switched.
    from matplotlib.figure import Figure

    from rals_jax.experiments.figures import add_note

    rows = [r for r in study["rows"] if r["train_level"] == r["eval_level"]]
    cross = [r for r in study["rows"] if r["train_level"] != r["eval_level"]]
    s = np.array([r["eval_level"] for r in rows])
    su = study["setup"]
    vmaxes = su["vmaxes"]
    ncol = max(len(vmaxes), 3)
    fig = Figure(figsize=(4.6 * ncol, 8.4))
    axes = fig.subplots(2, ncol, squeeze=False)
    handles = {}
    for k, v in enumerate(vmaxes):
        _success_panel(axes[0, k], rows, cross, s, v, su, handles)
    lows = [ax.get_ylim()[0] for ax in axes[0, : len(vmaxes)]]
    for ax in axes[0, : len(vmaxes)]:
        ax.set_ylim(min(lows), 100)
    for ax in axes[0, len(vmaxes) :]:
        ax.axis("off")
    for ax, key, unit, title in (
        (axes[1, 0], "pos", "m²", "release position"),
        (axes[1, 1], "vel", "(m/s)²", "release velocity"),
    ):
        _mse_panel(ax, rows, cross, s, key, su, handles)
        ax.set_ylabel(f"test MSE per component, {unit}")
        ax.set_title(f"Model 2 (H = 5, {su['snr_db']:g} dB), {title}")
    for ax in axes[1, 2:]:
        ax.axis("off")
    axes[1, 2].legend(list(handles.values()), list(handles.keys()), loc="center", fontsize=9, frameon=False)
    from rals_jax.experiments.beyond import compared

    fig.suptitle(
        f"{compared(METHODS)} vs throw variability s: success rate (top), the nets' test MSE (bottom); "
        f"the nets retrained at each s",
        fontsize=11,
    )
    # Before the layout, so that it keeps room for the note above the title.
    add_note(fig, note)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path


def main(argv: Sequence[str] | None = None) -> dict:
    """CLI: run the study, print the table, write the figure and (optionally) the numbers as JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--eval-seed", type=int, default=1)
    ap.add_argument("--max-iter", type=int, default=MAX_ITER)
    ap.add_argument("--n-launches", type=int, default=1000)
    ap.add_argument("--figure", default="docs/figures/throw_variability.png")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    t = time.perf_counter()
    study = run_study(a.seed, LEVELS, a.max_iter, a.n_launches, eval_seed=a.eval_seed, log=print)
    print(table_markdown(study))
    print()
    print(gain_table_markdown(study))
    print("figure:", plot_study(study, a.figure))
    if a.json:
        Path(a.json).write_text(json.dumps(study_json(study), indent=1))
    print(f"total {time.perf_counter() - t:.0f} s")
    return study


if __name__ == "__main__":
    main()
