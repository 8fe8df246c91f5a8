"""``rals-jax reproduce``: every result figure of the paper and a table of its claims against ours.

One call trains (or loads) Model 2 at the SNRs the figures need, evaluates
the paper's three grid slices (docs/model.md §10: Figs. 11/12, 13/14, 15) resumably,
classifies the Fig. 4 launches, runs the model studies of Figs. 5-10
(:mod:`rals_jax.experiments.studies`), draws every figure and writes ``summary.md``: for
each headline claim of docs/model.md §10 and of the model studies the paper's value
next to ours (95 % Wilson intervals, or the spread over training seeds),
computed from the saved data, and a plain statement where we disagree and
why. The comparison itself is data: one :class:`rals_jax.experiments.claims.Claim` record
per claim, saved to ``claims.json``, from which those tables and paragraphs
are rendered.

Layout of ``out_dir``::

    models.msgpack            the trained models (reused on a rerun)
    fig11_12/results.nc       per-episode results of each slice (resumable while running)
    fig13_14/results.nc
    fig15/results.nc
    fig15_oracle/results.nc   the oracle (true release state) on the Fig. 15 slice
    fig04.json                Fig. 4 launch-class shares
    model_studies.json        Figs. 5-10: every study's MSE per split and seed, the noisy-copy predictions
                              (model_studies.partial.json while it runs: finished studies, reused on a rerun)
    fig04.png fig11.png fig12.png fig13.png fig14.png fig15a.png fig15b.png
    fig05.png fig06.png fig07_08.png fig09_10.png model_baselines.png
    summary.md                the paper's claims against ours, rendered from ...
    claims.json               ... these records (rals_jax.experiments.claims.Claim), with the numbers each rests on
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Mapping

import numpy as np

from rals_jax.config import Config, paper
from rals_jax.engine.axes import METHOD_DIM
from rals_jax.engine.grid import Grid, evaluate_grid
from rals_jax.engine.results import load_results, paired_split, wilson_interval
from rals_jax.estimate.anticipation import TrainedModels
from rals_jax.experiments.claims import (
    CLAIMS_JSON,
    SLICES,
    Claim,
    build_claims,
    by_id,
    cell_counts,
    in_section,
    model_study_claims,
    render_paragraphs,
    render_table,
    write_claims,
)
from rals_jax.experiments.sweep import models_for, paper_grids
from rals_jax.fileio import atomic_write, to_json
from rals_jax.sim.outcome import CAUSES

#: Every PNG a reproduce run writes from the grids and Fig. 4.
FIGURES = ("fig04", "fig11", "fig12", "fig13", "fig14", "fig15a", "fig15b")
#: The PNGs of the model studies (Figs. 5-10 and the baselines), written unless they are switched off.
MODEL_FIGURES = ("fig05", "fig06", "fig07_08", "fig09_10", "model_baselines")
#: The model studies' data file in ``out_dir``.
MODEL_STUDIES_JSON = "model_studies.json"
#: Model-study settings at the paper's sizes (§4.2): 3000 episodes at 40 dB split 1500 / 1000 / 500
#: (train / validation / test), at most 5000 iterations, early stopping 250 iterations after the best
#: validation loss; L = 5..30 samples (Figs. 5, 9, 10), H = 2..20 units (Fig. 6), 500 noisy copies (Figs. 7, 8).
PAPER_STUDIES = {
    "sizes": [1500, 1000, 500],
    "snr_db": 40.0,
    "optimizer": "lbfgs",
    "max_iter": 5000,
    "patience": 250,
    "seeds": 3,
    "memories": [5, 10, 15, 20, 25, 30],
    "hidden": list(range(2, 21)),
    "hidden_rals": 5,
    "copies": 500,
}
#: Tiny model studies for ``small=True`` runs (CI): one L, one H, Adam (it compiles faster than L-BFGS).
SMALL_STUDIES = PAPER_STUDIES | {
    "sizes": [75, 50, 25],
    "optimizer": "adam",
    "max_iter": 20,
    "patience": 10,
    "seeds": 2,
    "memories": [20],
    "hidden": [5],
    "copies": 50,
}
#: The paper's Fig. 4 caption (10 000 launches), fractions.
PAPER_FIG4 = {"valid": 0.054, "too_high": 0.389, "out_of_reach": 0.333, "too_short": 0.224}
#: Fig. 4 set-up: release point (m) and the velocity box v0x ~ U(0, 20), v0z ~ U(0, 10) m/s.
FIG4_RELEASE_M = (3.75, 0.0, 1.1)
FIG4_VMAX_M_S = (20.0, 10.0)
#: Tiny training for ``small=True`` runs (CI): the curves are then meaningless.
SMALL_TRAINING = {"max_iter": 30, "patience": 10}
#: Fixed values of the slices: Figs. 13-15 switch at S = 20 samples, Figs. 11/12/15 use 40 dB.
S_FIXED, SNR_FIXED_DB = 20, 40.0


def small_grids(n_launches: int = 20) -> dict[str, Grid]:
    """Reduced slices for quick runs: S = 1, 14, 27, 40; SNR 30..60 step 10 dB; vmax 45, 135, 225 deg/s."""
    methods = ("classical", "rals")
    return {
        "fig11_12": Grid(methods, (SNR_FIXED_DB,), (90.0, 135.0, 180.0), (1, 14, 27, 40), n_launches),
        "fig13_14": Grid(methods, (30.0, 40.0, 50.0, 60.0), (90.0, 135.0), (S_FIXED,), n_launches),
        "fig15": Grid(methods, (SNR_FIXED_DB,), (45.0, 135.0, 225.0), (S_FIXED,), n_launches),
    }


# --------------------------------------------------------------------------- data


def launch_class_shares(config: Config, n_launches: int, seed: int = 0) -> dict:
    """Fig. 4: classify launches from (3.75, 0, 1.1) m with v0x ~ U(0, 20), v0z ~ U(0, 10) m/s.

    Args:
      config: the configuration (its validity limits: apex 3 m, ToF 0.4-1.2 s).
      n_launches: launches drawn (the paper: 10 000).
      seed: NumPy seed of the velocity draws.

    Returns:
      ``{"n_launches", "seed", "classes": {name: {"count", "share", "low",
      "high", "paper"}}}`` (fractions; 95 % Wilson interval), plus the numpy
      arrays ``"velocities"`` (n, 2) m/s and ``"codes"`` (n,) under those keys.
    """
    from rals_jax.world.launches import LAUNCH_CLASSES, classify_launches

    rng = np.random.default_rng(seed)
    v = rng.uniform([0.0, 0.0], FIG4_VMAX_M_S, size=(n_launches, 2))
    p0 = np.tile(np.asarray(FIG4_RELEASE_M), (n_launches, 1))
    v0 = np.stack([-v[:, 0], np.zeros(n_launches), v[:, 1]], axis=1)  # toward the robot (-x), up (+z)
    codes = np.asarray(classify_launches(p0, v0, config))
    counts = np.bincount(codes, minlength=len(LAUNCH_CLASSES))
    lo, hi = wilson_interval(counts, n_launches)
    classes = {
        name: {
            "count": int(counts[i]),
            "share": float(counts[i] / n_launches),
            "low": float(lo[i]),
            "high": float(hi[i]),
            "paper": PAPER_FIG4.get(name),
        }
        for i, name in enumerate(LAUNCH_CLASSES)
    }
    return {"n_launches": int(n_launches), "seed": int(seed), "classes": classes, "velocities": v, "codes": codes}


def _resolve_models(models, snrs: list[float], cfg: Config, out_dir: str, seed: int, training: Mapping, log):
    """TrainedModels covering ``snrs`` (dB): given, from the given file, cached in out_dir, or trained anew."""
    if isinstance(models, TrainedModels):
        missing = models.missing_snrs(snrs)
        if missing:
            raise ValueError(f"the models have no net trained at SNR {missing} dB (needed: {snrs})")
        tr = models
    else:
        if models is not None and not isinstance(models, (str, os.PathLike)):
            raise TypeError(
                f"models must be None, a model file path or a rals_jax.TrainedModels, got {type(models).__name__}"
            )
        spec = dict(training) | {"file": None if models is None else os.fspath(models)}
        tr = models_for(snrs, cfg, seed, spec, out_dir, log)
    if len(np.asarray(tr.hidden)) > 1:
        raise ValueError(f"reproduce uses one hidden width; the models have {np.asarray(tr.hidden).tolist()}")
    return tr


# --------------------------------------------------------------------------- numbers


def _pct(k: int, n: int) -> str:
    """'87.3 % [85.1, 89.2]': the rate in percent with its 95 % Wilson interval."""
    lo, hi = wilson_interval(k, n)
    return f"{100 * k / n:.1f} % [{100 * float(lo):.1f}, {100 * float(hi):.1f}]"


def _reachable_time_s(p0, v0, t_ground, config: Config, step_s: float = 1e-3) -> np.ndarray:
    """Time each true ball path spends in the arm's reachable workspace, s (on a ``step_s`` grid).

    Args:
      p0, v0: (n, 3) release states, m and m/s; t_ground: (n,) landing times, s.
    """
    import jax.numpy as jnp

    from rals_jax.robot.kinematics import is_reachable

    p0, v0, t_ground = (np.asarray(a, np.float64) for a in (p0, v0, t_ground))
    ts = np.arange(0.0, float(t_ground.max()) + step_s, step_s)
    drop = np.array([0.0, 0.0, -0.5 * float(config.params.g)])
    p = p0[:, None] + v0[:, None] * ts[None, :, None] + drop * ts[None, :, None] ** 2
    inside = np.asarray(is_reachable(jnp.asarray(p, jnp.float32), config.params.robot)) & (ts <= t_ground[:, None])
    return inside.sum(axis=1) * step_s


def _fixed_axes(ds, *varied: str) -> str:
    """'40 dB, S = 20': the grid axes of a result other than ``varied``, from its coordinates."""
    parts = []
    for axis, fmt in (("snr_db", "{} dB"), ("vmax_deg_s", "{} deg/s"), ("switch_samples", "S = {}")):
        if axis not in varied and axis in ds.coords:
            parts.append(fmt.format(", ".join(f"{v:g}" for v in np.asarray(ds[axis].values).reshape(-1))))
    return ", ".join(parts)


def bad_prediction_note(ds, config: Config) -> str | None:
    """One sentence on the bad-prediction failures of a result (Fig. 15), checked on its own launches.

    In Fig. 15 the bad-prediction rate is the same in every cell: the same
    launches fail that way for both methods at every vmax. The note says how
    many, whether they are the same launches everywhere, and how long their
    true paths stay in the reachable workspace against the median launch.

    Args:
      ds: a grid result with ``cause``, ``p0``, ``v0``, ``t_ground``.
      config: its configuration (robot, g).

    Returns:
      the sentence, or None when no episode failed by bad prediction.
    """
    bad = np.asarray(ds["cause"].values == CAUSES.index("bad_prediction")).reshape(-1, ds.sizes["launch"])
    if not bad.any():
        return None
    n = ds.sizes["launch"]
    ids = np.flatnonzero(bad.any(axis=0))
    span_ms = 1000 * _reachable_time_s(ds["p0"].values, ds["v0"].values, ds["t_ground"].values, config)
    counts = bad.sum(axis=1)
    if (bad == bad[0]).all():
        head = (
            f"Bad prediction is the same {len(ids)} launches ({100 * len(ids) / n:.1f} % of {n}) in all "
            f"{bad.shape[0]} cells, both methods and every vmax: "
        )
    else:
        head = (
            f"Bad prediction is {counts.min()}-{counts.max()} launches per cell, {len(ids)} different ones "
            "over the cells: "
        )
    return (
        head + f"their true paths stay in the reachable workspace for at most {span_ms[ids].max():.0f} ms of "
        f"flight (median launch: {np.median(span_ms):.0f} ms), so the least-squares estimate, the same for "
        "both methods after the switch whatever vmax, has a reachable candidate at only a few instants or "
        f"none, and the last target is one fixed from an early estimate more than "
        f"{100 * float(config.params.catch_radius):g} cm (the catch radius) off the path, or there never is one "
        "(docs/model.md §8, §9); a faster arm cannot change that."
    )


def build_summary(
    results: Mapping, fig4: Mapping | None, config: Config, model_studies: Mapping | None = None
) -> tuple[str, list[Claim]]:
    """The markdown of ``summary.md`` (less the size banner) and the records of ``claims.json`` it shows.

    The claims are :mod:`rals_jax.experiments.claims` records built from ``results``
    (slice name -> Dataset), ``fig4`` (:func:`launch_class_shares`) and
    ``model_studies`` (:func:`run_model_studies`; each adds its section when
    given); their tables and explanations are rendered from the records
    alone. The per-figure tables below them list the cells' rates.
    """
    claims = build_claims(results, fig4, config, model_studies)
    ds11, ds13, ds15 = (results[k] for k in SLICES)
    lines = _headline_lines(ds15, claims)
    # Details per figure: the rates of every cell (the Fig. 15 gains are the gain_over_vmax record's cells).
    lines += _fig15_lines(ds15, results.get("fig15_oracle"), claims, config)
    lines += _fig13_lines(ds13)
    lines += _fig11_lines(ds11, claims)
    if fig4 is not None:
        release = ", ".join(f"{x:g}" for x in FIG4_RELEASE_M)
        lines += ["", f"## Fig. 4: launch classes ({fig4['n_launches']} launches, release at ({release}) m)", ""]
        lines += render_table(in_section(claims, "fig04"), header=("class", "paper", "ours"), verdicts=False)
    if model_studies is not None:
        lines += ["", _model_studies_section(model_studies, in_section(claims, "model_studies")).rstrip("\n")]
    return "\n".join(lines) + "\n", claims


def _headline_lines(ds15, claims: list[Claim]) -> list[str]:
    """summary.md's title, what the numbers are, the headline claims and the explained disagreements."""
    n = ds15.sizes["launch"]
    lines = [
        "# Reproduction of the paper's results",
        "",
        f"{n} launches per cell (the same launches in every cell), seed {int(ds15.attrs.get('seed', -1))}; "
        f"models: {ds15.attrs.get('models', '?')}. Rates are % of the launches of a cell with 95 % Wilson "
        "score intervals in brackets; gains are RALS minus classical in points with a paired 95 % interval "
        "(launch by launch). All numbers below are computed from the result files next to this one.",
        "",
        "## Headline claims (docs/model.md §10)",
        "",
        *render_table(in_section(claims, "headline")),
        "",
        "## Where we disagree, and why",
        "",
    ]
    explained = render_paragraphs(in_section(claims, "explanation"))
    if explained:
        lines.append("\n\n".join(explained))
    return lines


def _fig15_lines(ds15, oracle, claims: list[Claim], config: Config) -> list[str]:
    """The Fig. 15 table: per vmax the rates, the paired gain and split, the bad-prediction shares (and the oracle)."""
    lines = ["", f"## Fig. 15: success vs joint-velocity limit ({_fixed_axes(ds15, 'vmax_deg_s')})", ""]
    head = (
        "| vmax (deg/s) | classical | RALS | gain (points) | only RALS | only classical | both | neither | "
        "bad pred. classical | bad pred. RALS |"
    )
    if oracle is not None:
        head += " oracle |"
    lines += [head, "|" + "---|" * (head.count("|") - 1)]
    split = paired_split(ds15, "rals", "classical").squeeze()
    bad_code = CAUSES.index("bad_prediction")
    for c in by_id(claims)["gain_over_vmax"].evidence["cells"]:
        vm = c["vmax_deg_s"]
        sp = split.sel({"vmax_deg_s": vm})
        bad = {
            m: np.asarray(ds15["cause"].sel({METHOD_DIM: m, "vmax_deg_s": vm}).values == bad_code)
            for m in ("classical", "rals")
        }
        row = (
            f"| {vm:g} | {_pct(*cell_counts(ds15, 'classical', vmax_deg_s=vm))} | "
            f"{_pct(*cell_counts(ds15, 'rals', vmax_deg_s=vm))} | {c['gain']:+.1f} [{c['low']:+.1f}, "
            f"{c['high']:+.1f}] | {int(sp['only_rals'])} | {int(sp['only_classical'])} | {int(sp['both'])} | "
            f"{int(sp['neither'])} | {100 * bad['classical'].mean():.1f} % | {100 * bad['rals'].mean():.1f} % |"
        )
        if oracle is not None:
            row += f" {_pct(*cell_counts(oracle, 'oracle', vmax_deg_s=vm))} |"
        lines.append(row)
    note = bad_prediction_note(ds15, config)
    if note is not None:
        lines += ["", note]
    return lines


def _fig13_lines(ds13) -> list[str]:
    """The Fig. 13 table: success of both methods per SNR and vmax."""
    lines = ["", f"## Fig. 13: success vs SNR ({_fixed_axes(ds13, 'snr_db', 'vmax_deg_s')})", ""]
    vms = [float(v) for v in ds13["vmax_deg_s"].values]
    head = "| SNR (dB) | " + " | ".join(f"classical {v:g} deg/s | RALS {v:g} deg/s" for v in vms) + " |"
    lines += [head, "|" + "---|" * (1 + 2 * len(vms))]
    for s in np.asarray(ds13["snr_db"].values, np.float64):
        cells_txt = [_pct(*cell_counts(ds13, m, snr_db=s, vmax_deg_s=v)) for v in vms for m in ("classical", "rals")]
        lines.append(f"| {s:g} | " + " | ".join(cells_txt) + " |")
    return lines


def _fig11_lines(ds11, claims: list[Claim]) -> list[str]:
    """The Fig. 11 table: success of both methods per S (at most nine of them) and vmax, and its claims' text."""
    lines = ["", f"## Fig. 11: success vs switching time S ({_fixed_axes(ds11, 'switch_samples', 'vmax_deg_s')})", ""]
    vms = [float(v) for v in ds11["vmax_deg_s"].values]
    S_all = [int(v) for v in ds11["switch_samples"].values]
    shown = S_all if len(S_all) <= 9 else [s for s in S_all if s in (1, 5, 10, 15, 20, 25, 30, 35, 40)]
    head = "| S (samples) | " + " | ".join(f"classical {v:g} deg/s | RALS {v:g} deg/s" for v in vms) + " |"
    lines += [head, "|" + "---|" * (1 + 2 * len(vms))]
    for S in shown:
        cells_txt = [
            _pct(*cell_counts(ds11, m, vmax_deg_s=v, switch_samples=S)) for v in vms for m in ("classical", "rals")
        ]
        lines.append(f"| {S} | " + " | ".join(cells_txt) + " |")
    lines += ["\n" + p for p in render_paragraphs(in_section(claims, "fig11"))]
    return lines


def summarize_claims(
    results: Mapping, fig4: Mapping | None, config: Config, model_studies: Mapping | None = None
) -> str:
    """The markdown of ``summary.md`` (less the size banner), every number from the data (:func:`build_summary`)."""
    return build_summary(results, fig4, config, model_studies)[0]


# --------------------------------------------------------------------------- model studies (Figs. 5-10)


def _read_json(path: str) -> dict | None:
    if not os.path.exists(path):
        return None
    with open(path, encoding="utf-8") as f:
        return json.load(f)


def run_model_studies(
    out_dir: str | os.PathLike,
    seed: int = 0,
    settings: Mapping | None = None,
    log: Callable[[str], None] = print,
) -> dict:
    """Compute the model studies of Figs. 5-10 through the public API and save them to ``model_studies.json``.

    Six studies, each on the same episodes (the training stream of ``seed``):
    ``memory_model1`` / ``memory_model2`` (:func:`rals_jax.mse_vs_memory`,
    Figs. 5, 9, 10), ``hidden_model1`` (:func:`rals_jax.mse_vs_hidden`, Fig. 6),
    ``copies_model1`` / ``copies_model2`` (:func:`rals_jax.train_models` then
    :func:`rals_jax.noisy_copies_prediction` on the best-validation seed,
    Figs. 7, 8) and ``baselines`` (:func:`rals_jax.compare_baselines`). Each
    finished study is saved to ``model_studies.partial.json`` at once, so an
    interrupted run resumes; a finished ``model_studies.json`` with the same
    settings is returned as is.

    Args:
      out_dir: the reproduce directory.
      seed: PRNG seed (data and initial weights: ``key(seed)``; noise of the copies: ``key(seed + 1)``).
      settings: :data:`PAPER_STUDIES` (default) or a variant (e.g. :data:`SMALL_STUDIES`).
      log: progress messages.

    Returns:
      ``{"settings", "memory_rals", "studies": {name: dict of lists}}``: MSE
      triples [all 6, position m², velocity (m/s)²] with shapes as in
      :mod:`rals_jax.experiments.studies`; the copies' ``true`` (6,) and ``pred``
      (copies, 6) in m and m/s.
    """
    out_dir = os.fspath(out_dir)
    st = dict(PAPER_STUDIES if settings is None else settings) | {"seed": int(seed)}
    unknown = set(st) - set(PAPER_STUDIES) - {"seed"}
    if unknown:
        raise ValueError(f"unknown model-study setting(s) {sorted(unknown)}; settings are {sorted(PAPER_STUDIES)}")
    st = to_json(st)
    final = os.path.join(out_dir, MODEL_STUDIES_JSON)
    partial = final.replace(".json", ".partial.json")
    done = _read_json(final)
    if done is not None and done.get("settings") == st:
        log(f"model studies: reusing {final}")
        return done
    if done is not None:
        log(f"model studies: {final} has other settings; recomputing")
    cfg = paper()
    state = _read_json(partial)
    if state is None or state.get("settings") != st:
        state = {"settings": st, "memory_rals": int(cfg.static.memory), "studies": {}}
    for name, job in _study_jobs(st, cfg, int(seed)).items():
        if name in state["studies"]:
            log(f"model studies: {name} reused from {partial}")
            continue
        t = time.perf_counter()
        result = to_json(job())
        state["studies"][name] = result | {"seconds": time.perf_counter() - t}
        atomic_write(partial, lambda tmp: _write(tmp, json.dumps(state)), ".json")
        log(f"model studies: {name} in {time.perf_counter() - t:.1f} s")
    atomic_write(final, lambda tmp: _write(tmp, json.dumps(state)), ".json")
    os.remove(partial)
    return state


def _study_jobs(st: Mapping, cfg: Config, seed: int) -> dict[str, Callable[[], dict]]:
    """The six model studies of :func:`run_model_studies` as calls, by name, with the settings ``st``."""
    import jax

    from rals_jax.estimate.training import train_models
    from rals_jax.experiments.studies import compare_baselines, mse_vs_hidden, mse_vs_memory, noisy_copies_prediction

    key = jax.random.key(seed)
    snr, h, seeds = float(st["snr_db"]), int(st["hidden_rals"]), int(st["seeds"])
    kw = {"sizes": tuple(st["sizes"]), "max_iter": st["max_iter"], "patience": st["patience"]}
    kw["optimizer"] = st["optimizer"]

    def copies(model: str) -> dict:
        # The predictor uses, per head, the restart with the lowest validation loss.
        t = train_models(key, cfg, snr, hidden=h, seeds=seeds, model=model, **kw)
        c = noisy_copies_prediction(jax.random.key(seed + 1), t, n_copies=st["copies"], snr_db=snr)
        return c | {"noise": "uniform"}

    return {
        "memory_model1": lambda: mse_vs_memory(
            key, cfg, st["memories"], model="model1", snr_db=snr, hidden=h, seeds=seeds, **kw
        ),
        "memory_model2": lambda: mse_vs_memory(
            key, cfg, st["memories"], model="model2", snr_db=snr, hidden=h, seeds=seeds, **kw
        ),
        "hidden_model1": lambda: mse_vs_hidden(key, cfg, st["hidden"], model="model1", snr_db=snr, seeds=seeds, **kw),
        "copies_model1": lambda: copies("model1"),
        "copies_model2": lambda: copies("model2"),
        "baselines": lambda: compare_baselines(key, cfg, snr, model="model2", hidden=h, seeds=seeds, **kw),
    }


def draw_model_studies(studies: Mapping, out_dir: str | os.PathLike, *, note: str | None = None) -> dict[str, str]:
    """Write the PNGs of :data:`MODEL_FIGURES` from a :func:`run_model_studies` result; returns name -> path.

    ``note`` (e.g. :func:`rals_jax.experiments.figures.small_run_note`) goes above every figure's title.
    """
    from rals_jax.experiments import figures

    st, s = studies["settings"], studies["studies"]
    snr, h, mem = float(st["snr_db"]), int(st["hidden_rals"]), int(studies["memory_rals"])
    png = {name: os.path.join(os.fspath(out_dir), f"{name}.png") for name in MODEL_FIGURES}
    figures.plot_mse_vs_memory(s["memory_model1"], hidden=h, snr_db=snr, path=png["fig05"], note=note)
    figures.plot_mse_vs_hidden(s["hidden_model1"], chosen=h, memory=mem, snr_db=snr, path=png["fig06"], note=note)
    cp = {m: s[f"copies_{m}"] for m in ("model1", "model2")}
    figures.plot_noisy_copies(cp, snr_db=snr, path=png["fig07_08"], note=note)
    figures.plot_model_comparison(
        s["memory_model1"], s["memory_model2"], hidden=h, snr_db=snr, path=png["fig09_10"], note=note
    )
    figures.plot_baselines(
        s["baselines"], memory=mem, snr_db=snr, n_test=int(st["sizes"][2]), path=png["model_baselines"], note=note
    )
    return png


def _model_studies_section(studies: Mapping, claims: list[Claim]) -> str:
    """The "Model studies" section: the settings of ``studies`` and the table of its records ``claims``."""
    st = studies["settings"]
    lines = [
        "## Model studies (Figs. 5–10)",
        "",
        f"{sum(st['sizes'])} episodes at {st['snr_db']:g} dB split {' / '.join(map(str, st['sizes']))} "
        f"(train / validation / test), {st['optimizer']}, at most {st['max_iter']} iterations, early stopping "
        f"{st['patience']} iterations after the best validation loss, {st['seeds']} seeds (restarts) per point, "
        f"H = {int(st['hidden_rals'])} and L = {int(studies['memory_rals'])} where not varied. MSE is in physical "
        'units (m² for position, (m/s)² for velocity, "all 6" their mean over the six outputs): the mean over the '
        "seeds with the lowest and highest seed in brackets. The paper's MSE is most likely on [−1, 1]-scaled "
        f"targets, so compare shapes and orderings, not values. All numbers below are computed from "
        f"{MODEL_STUDIES_JSON}.",
        "",
        *render_table(claims),
    ]
    explained = render_paragraphs(claims)
    if explained:
        lines += ["", "\n\n".join(explained)]
    return "\n".join(lines) + "\n"


def summarize_model_studies(studies: Mapping) -> str:
    """The "Model studies (Figs. 5-10)" section of ``summary.md``, every number from :func:`run_model_studies`."""
    return _model_studies_section(studies, model_study_claims(studies))


# --------------------------------------------------------------------------- entry point


def reproduce(
    out_dir: str | os.PathLike,
    launches: int = 1000,
    seed: int = 0,
    models: TrainedModels | str | os.PathLike | None = None,
    log: Callable[[str], None] = print,
    *,
    small: bool = False,
    grids: Mapping[str, Grid] | None = None,
    training: Mapping | None = None,
    fig4_launches: int | None = None,
    oracle: bool = True,
    progress: bool = False,
    model_studies: bool = True,
    studies: Mapping | None = None,
    beyond: bool = False,
) -> dict:
    """Reproduce the paper's Figs. 4-15 and write ``out_dir/summary.md`` and ``out_dir/claims.json``.

    Args:
      out_dir: results directory (a rerun reuses the models and finished slices, resumes the rest).
      launches: launches per grid cell (the paper: 1000). seed: grid and training key.
      models: a :class:`rals_jax.TrainedModels` or model file covering the grids' SNRs; None trains
        Model 2 (H = 5) into ``out_dir/models.msgpack`` (or reuses it).
      small: reduced axes (:func:`small_grids`), tiny training (CI size). log, progress: messages, bars.
      grids: slice name (``"fig11_12"``, ``"fig13_14"``, ``"fig15"``) -> :class:`rals_jax.Grid` overrides.
      training: ``[model]`` overrides (``max_iter``, ``patience``, ``hidden``, ``seeds``, ``kind``).
      fig4_launches: Fig. 4's launches (default 100 000; small 2000). oracle: the oracle on Fig. 15 too.
      model_studies: run the Figs. 5-10 studies (:func:`run_model_studies`, reused from
        ``model_studies.json``); False still draws an existing one. studies: their settings'
        overrides (:data:`PAPER_STUDIES`, or :data:`SMALL_STUDIES` when ``small``).
      beyond: also the study beyond the paper (docs/beyond.md, into ``out_dir/beyond``; the
        models then also cover 10 and 20 dB) and the throw-variability study.

    Returns:
      ``{"results": {slice: Dataset}, "fig4", "model_studies", "figures": {name: png path},
      "summary": summary.md path, "claims": the Claim records of claims.json, "seconds"}``.
    """
    t0 = time.perf_counter()
    out_dir = os.fspath(out_dir)
    chosen = _checked_slices(out_dir, launches, small, grids, log)
    cfg = paper()
    os.makedirs(out_dir, exist_ok=True)
    train = (dict(SMALL_TRAINING) if small else {}) | dict(training or {})
    trained = _resolve_models(models, _needed_snrs(chosen, small, beyond), cfg, out_dir, seed, train, log)
    results = _evaluate_slices(chosen, cfg, seed, trained, out_dir, oracle=oracle, progress=progress, log=log)
    n4 = fig4_launches if fig4_launches is not None else (2000 if small else 100_000)
    fig4 = _fig4(cfg, int(n4), seed, out_dir)
    # Without model_studies, an earlier run's studies are still drawn and summarised.
    ms = _model_studies(out_dir, seed, small, studies, log) if model_studies else _read_json(_studies_path(out_dir))
    # A reduced-size run says so on every figure, not only in summary.md: a PNG travels alone.
    note = _figure_note(int(launches), small)
    png = _draw_paper_figures(results, fig4, ms, out_dir, oracle=oracle, note=note)
    log(f"figures: {', '.join(os.path.basename(p) for p in png.values())}")
    text, claims = build_summary(results, fig4, cfg, ms)
    if beyond:
        text += _run_beyond(trained, out_dir, int(launches), seed, small, png, progress=progress, log=log, note=note)
    summary = _write_summary(out_dir, results, text, claims, log)
    out = dict(results=results, fig4=fig4, model_studies=ms, figures=png, summary=summary, claims=claims)
    return out | {"seconds": time.perf_counter() - t0}


def _studies_path(out_dir: str) -> str:
    return os.path.join(out_dir, MODEL_STUDIES_JSON)


def _write_summary(out_dir: str, results: dict, text: str, claims, log) -> str:
    """claims.json and summary.md (its size banner first), each written atomically; returns summary.md's path."""
    summary = os.path.join(out_dir, "summary.md")
    write_claims(os.path.join(out_dir, CLAIMS_JSON), claims)
    atomic_write(summary, lambda tmp: _write(tmp, size_banner(results) + text), ".md")
    log(f"wrote {summary} and {CLAIMS_JSON}")
    return summary


def _checked_slices(out_dir: str, launches, small: bool, grids: Mapping | None, log) -> dict[str, Grid]:
    """The three slices' grids at ``launches`` per cell, refused before any work if a request is bad."""
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        # Before any work (training, grids): os.makedirs would fail with a FileExistsError much later.
        raise ValueError(f"--out {out_dir!r} is an existing file, not a directory; give a directory (it is created)")
    if small:
        log(SMALL_BANNER.strip().replace("> ", "").replace("**", ""))
    if int(launches) != launches or launches < 1:
        raise ValueError(f"launches must be a positive integer, got {launches!r}")
    base = small_grids(int(launches)) if small else paper_grids(int(launches))
    chosen = {k: base[k] for k in SLICES} | dict(grids or {})
    unknown = set(chosen) - set(SLICES)
    if unknown:
        raise ValueError(f"unknown slice(s) {sorted(unknown)}; slices are {SLICES}")
    chosen = {k: Grid(**{**chosen[k].to_dict(), "n_launches": int(launches)}) for k in SLICES}
    for k, g in chosen.items():
        if set(g.method) != {"classical", "rals"}:
            raise ValueError(f"slice {k} must compare the methods classical and rals, got {g.method}")
    return chosen


def _needed_snrs(chosen: Mapping[str, Grid], small: bool, beyond: bool) -> list[float]:
    """The SNRs (dB) the models must cover: the slices', and the study beyond the paper's when it runs."""
    snrs = sorted({s for g in chosen.values() for s in g.snr_db})
    if beyond:
        from rals_jax.experiments import beyond as study

        extra = SMALL_BEYOND_LEVELS["snr_db"] if small else study.KNOBS["snr_db"].levels
        snrs = sorted(set(snrs) | set(extra))
    return snrs


def _evaluate_slices(chosen, cfg: Config, seed: int, trained, out_dir: str, *, oracle: bool, progress: bool, log):
    """Each slice's result (resumable in ``out_dir/<slice>``), and the oracle on the Fig. 15 slice if asked."""
    results = {}
    for name in SLICES:
        g = chosen[name]
        t = time.perf_counter()
        results[name] = evaluate_grid(g, cfg, seed, trained, out_dir=os.path.join(out_dir, name), progress=progress)
        log(f"{name}: {g.n_episodes} episodes in {time.perf_counter() - t:.1f} s")
    if oracle:
        g15 = chosen["fig15"]
        g = Grid(("oracle",), g15.snr_db, g15.vmax_deg_s, g15.switch_samples, g15.n_launches)
        results["fig15_oracle"] = evaluate_grid(g, cfg, seed, out_dir=os.path.join(out_dir, "fig15_oracle"))
        log(f"fig15_oracle: {g.n_episodes} episodes")
    return results


def _fig4(cfg: Config, n_launches: int, seed: int, out_dir: str) -> dict:
    """:func:`launch_class_shares`, saved (without the per-launch arrays) as ``out_dir/fig04.json``."""
    fig4 = launch_class_shares(cfg, n_launches, seed)
    saved = {k: v for k, v in fig4.items() if k not in ("velocities", "codes")}
    atomic_write(os.path.join(out_dir, "fig04.json"), lambda tmp: _write(tmp, json.dumps(saved, indent=1)), ".json")
    return fig4


def _model_studies(out_dir: str, seed: int, small: bool, studies: Mapping | None, log) -> dict:
    """:func:`run_model_studies` with the paper's (or the small run's) settings and the caller's overrides."""
    t = time.perf_counter()
    settings = dict(SMALL_STUDIES if small else PAPER_STUDIES) | dict(studies or {})
    ms = run_model_studies(out_dir, seed, settings, log)
    log(f"model studies: {time.perf_counter() - t:.1f} s")
    return ms


def _figure_note(launches: int, small: bool) -> str | None:
    from rals_jax.experiments import figures

    return figures.small_run_note(launches) if small else None


def _fig15_with_oracle(results: Mapping, oracle: bool):
    """The Fig. 15 slice, with the oracle's method row appended when it ran (Fig. 15a draws it dashed)."""
    if not oracle:
        return results["fig15"]
    import xarray as xr

    return xr.concat(
        [results["fig15"], results["fig15_oracle"]],
        dim=METHOD_DIM,
        data_vars="minimal",
        coords="minimal",
        compat="override",
        join="exact",
    )


def _draw_paper_figures(results, fig4, ms, out_dir: str, *, oracle: bool, note: str | None) -> dict[str, str]:
    """Draw Figs. 4 and 11-15 (and Figs. 5-10 when the model studies are there); returns {name: png path}."""
    from rals_jax.experiments import figures

    png = {name: os.path.join(out_dir, f"{name}.png") for name in FIGURES}
    ds15 = _fig15_with_oracle(results, oracle)
    fig4_kw = {"paper": PAPER_FIG4, "velocities": fig4["velocities"], "codes": fig4["codes"]}
    draw = [
        (
            "fig04",
            lambda p: figures.plot_launch_classes(fig4["classes"], fig4["n_launches"], **fig4_kw, path=p, note=note),
        ),
        ("fig11", lambda p: figures.plot_switching_time(results["fig11_12"], path=p, note=note)),
        ("fig12", lambda p: figures.plot_failures_vs_switching(results["fig11_12"], path=p, note=note)),
        ("fig13", lambda p: figures.plot_snr(results["fig13_14"], path=p, note=note)),
        ("fig14", lambda p: figures.plot_failures_vs_snr(results["fig13_14"], path=p, note=note)),
        ("fig15a", lambda p: figures.plot_joint_velocity(ds15, path=p, note=note)),
        ("fig15b", lambda p: figures.plot_paired_split(results["fig15"], path=p, note=note)),
    ]
    for name, fn in draw:
        fn(png[name])
    if ms is not None:
        png |= draw_model_studies(ms, out_dir, note=note)
    return png


#: The small (CI) throw-variability study: few iterations and launches, one vmax.
SMALL_VARIABILITY = {
    "max_iter": 20,
    "sizes": (60, 40, 20),
    "vmaxes": (135.0,),
    # As the beyond study's small run: a chunk that pads a tiny batch less, Adam that compiles faster.
    "chunk": 64,
    "optimizer": "adam",
}


def _run_beyond(trained, out_dir: str, launches: int, seed: int, small: bool, png: dict, *, progress, log, note) -> str:
    """The studies beyond the paper (knobs, then throw variability): figures added to ``png``; summary sections."""
    from rals_jax.experiments import beyond as study
    from rals_jax.experiments import variability

    t = time.perf_counter()
    kw = {"levels": SMALL_BEYOND_LEVELS, "vmax_deg_s": (135.0,), "chunk": 64} if small else {}
    found = study.run_study(
        trained, os.path.join(out_dir, "beyond"), launches, seed=seed, progress=progress, log=log, **kw
    )
    for p in study.draw_figures(found, out_dir, note=note):
        png[os.path.splitext(os.path.basename(p))[0]] = p
    text = "\n\n" + beyond_section(found)
    # Throw variability needs nets retrained per level (docs/throw_variability.md), not a grid axis.
    tv_kw = (dict(SMALL_VARIABILITY) if small else {}) | {"n_launches": launches}
    tv = variability.run_study(seed, log=log, **tv_kw)
    tv_png = variability.plot_study(tv, os.path.join(out_dir, "throw_variability.png"), note=note)
    png["throw_variability"] = str(tv_png)
    text += "\n" + variability_section(tv)
    log(f"beyond the paper: {time.perf_counter() - t:.1f} s")
    return text


#: The levels of the small (CI) study beyond the paper: the default and the hardest of each knob.
SMALL_BEYOND_LEVELS = {"snr_db": (40.0, 20.0), "latency_s": (0.0, 0.1), "drop_p": (0.0, 0.3), "drag_k": (0.0, 0.0452)}


def beyond_section(found: Mapping) -> str:
    """The "Beyond the paper" section of summary.md from :func:`rals_jax.experiments.beyond.run_study`'s result."""
    from rals_jax.experiments.beyond import tables_markdown

    body = tables_markdown(found).replace("\n## ", "\n### ")
    body = body[3:] if body.startswith("## ") else body
    return (
        "## Beyond the paper: does anticipation still win in a less kind world?\n\n"
        "Each knob of docs/model.md §11 swept with the others at the paper's defaults (docs/beyond.md "
        "explains the setup and reads the results; figures `beyond_*.png`).\n\n### " + body + "\n"
    )


def variability_section(study: Mapping) -> str:
    """The throw-variability part of summary.md from :func:`rals_jax.experiments.variability.run_study`."""
    from rals_jax.experiments.variability import gain_table_markdown, table_markdown

    return (
        "### Throw variability (docs/model.md §11.9; docs/throw_variability.md)\n\n"
        "Nets retrained at each level; figure `throw_variability.png`.\n\n"
        + table_markdown(study)
        + "\n\n"
        + gain_table_markdown(study)
        + "\n"
    )


def summary_from_dir(out_dir: str | os.PathLike, write: bool = False) -> str:
    """Rebuild the summary.md text from a finished ``out_dir`` (results.nc files, fig04.json, model_studies.json).

    Args:
      out_dir: a :func:`reproduce` directory.
      write: also rewrite its ``summary.md`` and ``claims.json`` (atomically) from that data.
    """
    text, claims = _summary_and_claims_from_dir(out_dir)
    if write:
        write_claims(os.path.join(os.fspath(out_dir), CLAIMS_JSON), claims)
        atomic_write(os.path.join(os.fspath(out_dir), "summary.md"), lambda tmp: _write(tmp, text), ".md")
    return text


def claims_from_dir(out_dir: str | os.PathLike) -> list[Claim]:
    """Rebuild the records of ``claims.json`` from a finished ``out_dir``'s saved data."""
    return _summary_and_claims_from_dir(out_dir)[1]


def _summary_and_claims_from_dir(out_dir: str | os.PathLike) -> tuple[str, list[Claim]]:
    out_dir = os.fspath(out_dir)
    results = {name: load_results(os.path.join(out_dir, name, "results.nc")) for name in SLICES}
    orc = os.path.join(out_dir, "fig15_oracle", "results.nc")
    if os.path.exists(orc):
        results["fig15_oracle"] = load_results(orc)
    fig4 = _read_json(os.path.join(out_dir, "fig04.json"))
    text, claims = build_summary(results, fig4, paper(), _read_json(os.path.join(out_dir, MODEL_STUDIES_JSON)))
    return size_banner(results) + text, claims


#: Put above a summary whose grids are smaller than the paper's (``--small``, CI).
SMALL_BANNER = (
    "> **Reduced-size run (`--small` / CI): the verdicts below are not meaningful.** The grids have fewer "
    "launches or cells than the paper's and the models were trained for a few iterations on a few episodes, "
    'so rates, gains and model-study verdicts (e.g. "over-fitting") reflect the tiny sizes, not the method. '
    "Run `rals-jax reproduce --out DIR` without `--small` for the paper-size comparison.\n\n"
)


def size_banner(results: Mapping) -> str:
    """:data:`SMALL_BANNER` when any slice of ``results`` is smaller than the paper's grids, else ""."""
    full = paper_grids(1000)
    for name in SLICES:
        ds = results.get(name)
        g = full[name]
        if ds is None:
            return SMALL_BANNER
        axes = {"snr_db": g.snr_db, "vmax_deg_s": g.vmax_deg_s, "switch_samples": g.switch_samples}
        if ds.sizes.get("launch", 0) < g.n_launches or any(ds.sizes.get(a, 0) < len(v) for a, v in axes.items()):
            return SMALL_BANNER
    return ""


def _write(path: str, text: str) -> None:
    with open(path, "w", encoding="utf-8") as f:
        f.write(text)


def __getattr__(name: str):
    """Deprecated aliases: the ``reproduce`` command line lives in :mod:`rals_jax.cli.reproduce` (the cli layer)."""
    if name in ("add_reproduce_parser", "run_reproduce"):
        import importlib
        import warnings

        warnings.warn(
            f"rals_jax.experiments.reproduce.{name} moved to rals_jax.cli.reproduce", DeprecationWarning, stacklevel=2
        )
        return getattr(importlib.import_module("rals_jax.cli.reproduce"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "FIGURES",
    "MODEL_FIGURES",
    "MODEL_STUDIES_JSON",
    "PAPER_STUDIES",
    "SLICES",
    "SMALL_STUDIES",
    "beyond_section",
    "variability_section",
    "bad_prediction_note",
    "build_summary",
    "claims_from_dir",
    "draw_model_studies",
    "launch_class_shares",
    "reproduce",
    "run_model_studies",
    "small_grids",
    "summarize_claims",
    "summarize_model_studies",
    "summary_from_dir",
]
