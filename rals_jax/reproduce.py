"""``rals-jax reproduce``: every result figure of the paper and a table of its claims against ours.

One call trains (or loads) Model 2 at the SNRs the figures need, evaluates
the paper's three grid slices (docs/model.md §10: Figs. 11/12, 13/14, 15) resumably,
classifies the Fig. 4 launches, runs the model studies of Figs. 5-10
(:mod:`rals_jax.studies`), draws every figure and writes ``summary.md``: for
each headline claim of docs/model.md §10 and of the model studies the paper's value
next to ours (95 % Wilson intervals, or the spread over training seeds),
computed from the saved data, and a plain statement where we disagree and
why.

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
    summary.md
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from collections.abc import Callable, Mapping

import numpy as np

from rals_jax._io import atomic_write
from rals_jax.anticipation import Trained
from rals_jax.config import Config, paper
from rals_jax.grid import Grid, evaluate_grid
from rals_jax.results import load_results, paired_split, wilson_interval
from rals_jax.rollout import CAUSES
from rals_jax.sweep import models_for, paper_grids

#: The grid slices of the paper's figures, in the order they run.
SLICES = ("fig11_12", "fig13_14", "fig15")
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
#: Names of the methods in the summary.
METHOD_NAMES = {"classical": "classical", "rals": "RALS", "oracle": "oracle"}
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
    from rals_jax.launches import LAUNCH_CLASSES, classify_launches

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
    """A Trained covering ``snrs`` (dB): the given one, the given file, the cached out_dir/models.msgpack, or new."""
    if isinstance(models, Trained):
        missing = models.missing_snrs(snrs)
        if missing:
            raise ValueError(f"the models have no net trained at SNR {missing} dB (needed: {snrs})")
        tr = models
    else:
        if models is not None and not isinstance(models, (str, os.PathLike)):
            raise TypeError(
                f"models must be None, a model file path or a rals_jax.Trained, got {type(models).__name__}"
            )
        spec = dict(training) | {"file": None if models is None else os.fspath(models)}
        tr = models_for(snrs, cfg, seed, spec, out_dir, log)
    if len(np.asarray(tr.hidden)) > 1:
        raise ValueError(f"reproduce uses one hidden width; the models have {np.asarray(tr.hidden).tolist()}")
    return tr


# --------------------------------------------------------------------------- numbers


def _cell(ds, method: str, **at) -> tuple[int, int]:
    """(successes, launches) of one cell; ``at`` selects axis values (other axes must have one value)."""
    c = ds["caught"].sel({"method": method} | at)
    c = c.squeeze([d for d in c.dims if d != "launch"])
    if c.ndim != 1:
        raise ValueError(f"cell {method} {at} is not a single cell (dims {c.dims})")
    v = np.asarray(c.values, bool)
    return int(v.sum()), int(v.size)


def _pct(k: int, n: int) -> str:
    """'87.3 % [85.1, 89.2]': the rate in percent with its 95 % Wilson interval."""
    lo, hi = wilson_interval(k, n)
    return f"{100 * k / n:.1f} % [{100 * float(lo):.1f}, {100 * float(hi):.1f}]"


def _paired_gain(ca: np.ndarray, cb: np.ndarray) -> tuple[float, float, float]:
    """(gain, low, high) in points of success(a) - success(b), paired 95 % normal interval over launches."""
    ca, cb = np.asarray(ca, bool), np.asarray(cb, bool)
    n = ca.size
    d = ca.astype(np.float64) - cb.astype(np.float64)
    mean = d.mean()
    half = 1.96 * d.std(ddof=1) / math.sqrt(n) if n > 1 else float("nan")
    return 100 * mean, 100 * (mean - half), 100 * (mean + half)


def _gains(ds) -> list[dict]:
    """RALS - classical per cell of a result: axis values, gain (points), paired interval, rates."""
    out = []
    rest = [d for d in ("snr_db", "vmax_deg_s", "switch_samples") if d in ds.dims]
    ra = ds["caught"].sel({"method": "rals"}).transpose(*rest, "launch")
    cl = ds["caught"].sel({"method": "classical"}).transpose(*rest, "launch")
    for idx in np.ndindex(*[ds.sizes[d] for d in rest]):
        a, b = np.asarray(ra.values[idx], bool), np.asarray(cl.values[idx], bool)
        g, lo, hi = _paired_gain(a, b)
        cell = {d: ds[d].values[i].item() for d, i in zip(rest, idx, strict=True)}
        out.append(cell | {"gain": g, "low": lo, "high": hi, "rals": a.mean(), "classical": b.mean(), "n": a.size})
    return out


def _where(c: Mapping) -> str:
    return f"{c['snr_db']:g} dB, {c['vmax_deg_s']:g} deg/s, S = {c['switch_samples']}"


def _near(values, lo: float, hi: float) -> np.ndarray:
    v = np.asarray(values, np.float64)
    return (v >= lo - 1e-6) & (v <= hi + 1e-6)


def _reachable_time_s(p0, v0, t_ground, config: Config, step_s: float = 1e-3) -> np.ndarray:
    """Time each true ball path spends in the arm's reachable workspace, s (on a ``step_s`` grid).

    Args:
      p0, v0: (n, 3) release states, m and m/s; t_ground: (n,) landing times, s.
    """
    import jax.numpy as jnp

    from rals_jax.kinematics import is_reachable

    p0, v0, t_ground = (np.asarray(a, np.float64) for a in (p0, v0, t_ground))
    ts = np.arange(0.0, float(t_ground.max()) + step_s, step_s)
    drop = np.array([0.0, 0.0, -0.5 * float(config.params.g)])
    p = p0[:, None] + v0[:, None] * ts[None, :, None] + drop * ts[None, :, None] ** 2
    inside = np.asarray(is_reachable(jnp.asarray(p, jnp.float32), config.params.robot)) & (ts <= t_ground[:, None])
    return inside.sum(axis=1) * step_s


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
        "none, and the last target is one fixed from an early estimate more than 2 cm off the path, or "
        "there never is one (docs/model.md §8, §9); a faster arm cannot change that."
    )


def summarize_claims(
    results: Mapping, fig4: Mapping | None, config: Config, model_studies: Mapping | None = None
) -> str:
    """The markdown of ``summary.md``, every number computed from ``results`` (slice name -> Dataset).

    ``fig4`` (:func:`launch_class_shares`) and ``model_studies``
    (:func:`run_model_studies`) add their sections when given.
    """
    ds11, ds13, ds15 = (results[k] for k in SLICES)
    oracle = results.get("fig15_oracle")
    dt = float(config.static.dt)
    lead_s = (config.static.throw_samples - config.static.memory) * dt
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
        "| claim | paper | ours | agrees? |",
        "|---|---|---|---|",
    ]

    # 1. RALS beats the classical method everywhere.
    cells = [(name, c) for name in SLICES for c in _gains(results[name])]
    higher = sum(c["gain"] > 0 for _, c in cells)
    lower = [(name, c) for name, c in cells if c["gain"] < 0]
    sig_lower = [(name, c) for name, c in lower if c["high"] < 0]
    worst_name, worst = min(cells, key=lambda nc: nc[1]["gain"])
    ours = (
        f"RALS higher in {higher} of {len(cells)} cells of the three slices, equal in "
        f"{len(cells) - higher - len(lower)}, lower in {len(lower)} "
        f"({len(sig_lower)} significantly); smallest gain {worst['gain']:+.1f} points "
        f"[{worst['low']:+.1f}, {worst['high']:+.1f}] at {_where(worst)} ({worst_name})"
    )
    verdict = "yes" if not lower else ("mostly (no cell significantly worse)" if not sig_lower else "no")
    lines.append(f"| RALS beats the classical method everywhere (Figs. 11, 13, 15) | everywhere | {ours} | {verdict} |")

    # 2. At 135 deg/s, RALS stays above 90 % for 36-50 dB (Fig. 13b, S = 20).
    snr = np.asarray(ds13["snr_db"].values, np.float64)
    band = snr[_near(snr, 36.0, 50.0)]
    if band.size and 135.0 in ds13["vmax_deg_s"].values:
        ks = [(_cell(ds13, "rals", snr_db=s, vmax_deg_s=135.0), s) for s in band]
        (k_min, n_min), s_min = min(ks, key=lambda t: t[0][0] / t[0][1])
        (k_max, n_max), s_max = max(ks, key=lambda t: t[0][0] / t[0][1])
        above = sum(k / nn > 0.9 for (k, nn), _ in ks)
        ours = (
            f"lowest {_pct(k_min, n_min)} at {s_min:g} dB, highest {_pct(k_max, n_max)} at {s_max:g} dB; "
            f"above 90 % at {above} of {len(ks)} SNRs in {band.min():g}-{band.max():g} dB"
        )
        hi_min = float(wilson_interval(k_min, n_min)[1])
        if k_min / n_min > 0.9:
            verdict = "yes"
        elif hi_min >= 0.9:
            verdict = "within the interval"
        else:
            verdict = f"no: {90 - 100 * k_max / n_max:.1f} to {90 - 100 * k_min / n_min:.1f} points below"
        lines.append(f"| RALS at 135 deg/s, S = 20, 36-50 dB (Fig. 13b) | above 90 % | {ours} | {verdict} |")

    # 3. The classical method reaches about 80 % only at high SNR (Fig. 13b, 135 deg/s).
    if 135.0 in ds13["vmax_deg_s"].values:
        s_hi = float(snr.max())
        k, nn = _cell(ds13, "classical", snr_db=s_hi, vmax_deg_s=135.0)
        rates = [(_cell(ds13, "classical", snr_db=s, vmax_deg_s=135.0), s) for s in snr]
        (kb, nb), s_best = max(rates, key=lambda t: t[0][0] / t[0][1])
        ours = f"{_pct(k, nn)} at {s_hi:g} dB; best {_pct(kb, nb)} at {s_best:g} dB"
        verdict = "yes" if abs(k / nn - 0.8) <= 0.05 else "no: see below"
        lines.append(
            f"| classical at 135 deg/s, S = 20, high SNR (Fig. 13b) | about 80 %, only at high SNR | {ours} | "
            f"{verdict} |"
        )

    # 4. RALS gains about 10-12 points over the whole vmax range (Fig. 15, 40 dB, S = 20).
    g15 = _gains(ds15)
    gains = np.array([c["gain"] for c in g15])
    gmin, gmax = min(g15, key=lambda c: c["gain"]), max(g15, key=lambda c: c["gain"])
    ours = (
        f"{gmin['gain']:+.1f} [{gmin['low']:+.1f}, {gmin['high']:+.1f}] points at {gmin['vmax_deg_s']:g} deg/s "
        f"to {gmax['gain']:+.1f} [{gmax['low']:+.1f}, {gmax['high']:+.1f}] at {gmax['vmax_deg_s']:g} deg/s; "
        f"median {np.median(gains):+.1f}"
    )
    med = float(np.median(gains))
    verdict = "yes" if 8.0 <= med <= 14.0 else ("no: larger" if med > 14.0 else "no: smaller")
    lines.append(
        f"| RALS gain over the vmax range 45-225 deg/s (Fig. 15) | about +10 to +12 points | {ours} | {verdict} |"
    )

    # 5. Up to 20 points overall (Fig. 13 text: an average leverage of 20 %).
    g13 = np.array([c["gain"] for c in _gains(ds13)])
    best_name, best = max(cells, key=lambda nc: nc[1]["gain"])
    ours = (
        f"mean {g13.mean():+.1f} points over the {g13.size} cells of Fig. 13; largest {best['gain']:+.1f} "
        f"[{best['low']:+.1f}, {best['high']:+.1f}] at {_where(best)} ({best_name})"
    )
    verdict = "yes" if abs(g13.mean() - 20.0) <= 5.0 else ("no: larger" if g13.mean() > 20.0 else "no: smaller")
    lines.append(f"| RALS gain overall (Fig. 13: average leverage) | up to / about +20 points | {ours} | {verdict} |")

    # Where we disagree: the classical method at S = 20.
    lines += ["", "## Where we disagree, and why", ""]
    if 135.0 in ds15["vmax_deg_s"].values:
        kc, nc = _cell(ds15, "classical", vmax_deg_s=135.0)
        kr, nr = _cell(ds15, "rals", vmax_deg_s=135.0)
        if abs(kc / nc - 0.8) <= 0.05:
            lines.append(
                f"**The classical method at S = 20.** We measure {_pct(kc, nc)} at 135 deg/s, 40 dB, in line "
                "with the paper's about 80 %."
            )
        else:
            s_lo = int(np.min(ds11["switch_samples"].values))
            early = (
                f" Starting at the first flight samples instead (S = {s_lo}, Fig. 11 data, 135 deg/s, 40 dB) it "
                f"catches {_pct(*_cell(ds11, 'classical', vmax_deg_s=135.0, switch_samples=s_lo))}."
                if 135.0 in ds11["vmax_deg_s"].values
                else ""
            )
            orc = (
                f" The oracle (RALS's early start with the true release state) catches "
                f"{_pct(*_cell(oracle, 'oracle', vmax_deg_s=135.0))} at 135 deg/s."
                if oracle is not None and 135.0 in oracle["vmax_deg_s"].values
                else ""
            )
            lines.append(
                f"**The classical method at S = 20.** The paper reports about 80 % for the classical method at "
                f"135 deg/s and S = 20 (high SNR). We measure {_pct(kc, nc)} at 40 dB (RALS: {_pct(kr, nr)})."
                + early
                + " In this geometry an arm that starts moving only after S = 20 flight samples "
                f"({S_FIXED * dt:.2f} s after release) at 135 deg/s can reach a point of the true ball path in "
                "time for only 55-70 % of the valid launches, by a one-off estimate of the ceiling for *any* "
                "policy that starts then (docs/model.md §10 says how it was computed; the package does not "
                "compute it yet), so the paper's ≈ 80 % cannot be reproduced under its own stated setup; its "
                f"numbers fit an arm that starts near the release instant. Starting {lead_s:.2f} s *before* "
                "release, as RALS does, lifts that estimated ceiling to 86-98 %, in line with the paper's RALS "
                "figures." + orc + " We did not bend the physics toward the paper."
            )
            if oracle is not None and 135.0 in oracle["vmax_deg_s"].values:
                ko, no = _cell(oracle, "oracle", vmax_deg_s=135.0)
                if abs(ko / no - kr / nr) <= 0.02 and kr / nr < 0.9:
                    lines.append(
                        f"\n**RALS just below 90 % at 135 deg/s.** RALS is within {100 * abs(ko / no - kr / nr):.1f} "
                        "points of the oracle there (perfect knowledge of the release state, the same early "
                        "start): reaching the ball in time, not the net's predictions, keeps it below the paper's "
                        "> 90 % in this geometry."
                    )
            if kc / nc < 0.75 and med > 14.0:
                lines.append(
                    f"\n**The size of the gain.** With a classical baseline {100 * (0.8 - kc / nc):.0f} points "
                    "below the paper's at S = 20, our RALS gains are larger than the paper's: a median of "
                    f"{med:+.1f} points over the vmax range of Fig. 15 against its +10 to +12, and "
                    f"{g13.mean():+.1f} on average over Fig. 13 against its +20."
                )

    # Details per figure.
    lines += ["", "## Fig. 15: success vs joint-velocity limit (40 dB, S = 20)", ""]
    head = (
        "| vmax (deg/s) | classical | RALS | gain (points) | only RALS | only classical | both | neither | "
        "bad pred. classical | bad pred. RALS |"
    )
    if oracle is not None:
        head += " oracle |"
    lines += [head, "|" + "---|" * (head.count("|") - 1)]
    split = paired_split(ds15, "rals", "classical").squeeze()
    bad_code = CAUSES.index("bad_prediction")
    for c in g15:
        vm = c["vmax_deg_s"]
        sp = split.sel({"vmax_deg_s": vm})
        bad = {
            m: np.asarray(ds15["cause"].sel({"method": m, "vmax_deg_s": vm}).values == bad_code)
            for m in ("classical", "rals")
        }
        row = (
            f"| {vm:g} | {_pct(*_cell(ds15, 'classical', vmax_deg_s=vm))} | {_pct(*_cell(ds15, 'rals', vmax_deg_s=vm))}"
            f" | {c['gain']:+.1f} [{c['low']:+.1f}, {c['high']:+.1f}] | {int(sp['only_rals'])} | "
            f"{int(sp['only_classical'])} | {int(sp['both'])} | {int(sp['neither'])} | "
            f"{100 * bad['classical'].mean():.1f} % | {100 * bad['rals'].mean():.1f} % |"
        )
        if oracle is not None:
            row += f" {_pct(*_cell(oracle, 'oracle', vmax_deg_s=vm))} |"
        lines.append(row)
    note = bad_prediction_note(ds15, config)
    if note is not None:
        lines += ["", note]

    lines += ["", "## Fig. 13: success vs SNR (S = 20)", ""]
    vms = [float(v) for v in ds13["vmax_deg_s"].values]
    head = "| SNR (dB) | " + " | ".join(f"classical {v:g} deg/s | RALS {v:g} deg/s" for v in vms) + " |"
    lines += [head, "|" + "---|" * (1 + 2 * len(vms))]
    for s in snr:
        cells_txt = [f"{_pct(*_cell(ds13, m, snr_db=s, vmax_deg_s=v))}" for v in vms for m in ("classical", "rals")]
        lines.append(f"| {s:g} | " + " | ".join(cells_txt) + " |")

    lines += ["", "## Fig. 11: success vs switching time S (40 dB)", ""]
    vms = [float(v) for v in ds11["vmax_deg_s"].values]
    S_all = [int(v) for v in ds11["switch_samples"].values]
    shown = S_all if len(S_all) <= 9 else [s for s in S_all if s in (1, 5, 10, 15, 20, 25, 30, 35, 40)]
    head = "| S (samples) | " + " | ".join(f"classical {v:g} deg/s | RALS {v:g} deg/s" for v in vms) + " |"
    lines += [head, "|" + "---|" * (1 + 2 * len(vms))]
    for S in shown:
        cells_txt = [
            f"{_pct(*_cell(ds11, m, vmax_deg_s=v, switch_samples=S))}" for v in vms for m in ("classical", "rals")
        ]
        lines.append(f"| {S} | " + " | ".join(cells_txt) + " |")
    flat = []
    for v in vms:
        r = [_cell(ds11, "rals", vmax_deg_s=v, switch_samples=S) for S in S_all if S <= 20]
        if r:
            rates = [100 * k / nn for k, nn in r]
            flat.append(f"{v:g} deg/s: {min(rates):.1f}-{max(rates):.1f} %")
    best = []
    for v in vms:
        for m in ("classical", "rals"):
            r = [_cell(ds11, m, vmax_deg_s=v, switch_samples=S)[0] for S in S_all]
            best.append(f"{METHOD_NAMES[m]} {v:g} deg/s: S = {S_all[int(np.argmax(r))]}")
    lines.append(
        "\nPaper: the highest success rate comes with a switch in the first 10-20 flight samples. Ours, the S of "
        "the highest success: " + "; ".join(best) + "."
    )
    if flat:
        lines.append(
            "\nPaper: RALS's success is almost constant until the 20th sample. Ours, the range of RALS's "
            "success over S ≤ 20: " + "; ".join(flat) + "."
        )

    if fig4 is not None:
        lines += ["", f"## Fig. 4: launch classes ({fig4['n_launches']} launches, release at (3.75, 0, 1.1) m)", ""]
        lines += ["| class | paper | ours |", "|---|---|---|"]
        for name, c in fig4["classes"].items():
            p = "n/a" if c["paper"] is None else f"{100 * c['paper']:.1f} %"
            lines.append(f"| {name} | {p} | {_pct(c['count'], fig4['n_launches'])} |")
    if model_studies is not None:
        lines += ["", summarize_model_studies(model_studies).rstrip("\n")]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- model studies (Figs. 5-10)


def _jsonable(value):
    """NumPy / JAX arrays and scalars in nested dicts -> lists and Python numbers."""
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if hasattr(value, "tolist"):
        return value.tolist()
    return value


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
      :mod:`rals_jax.studies`; the copies' ``true`` (6,) and ``pred``
      (copies, 6) in m and m/s.
    """
    import jax

    import rals_jax

    out_dir = os.fspath(out_dir)
    st = dict(PAPER_STUDIES if settings is None else settings) | {"seed": int(seed)}
    unknown = set(st) - set(PAPER_STUDIES) - {"seed"}
    if unknown:
        raise ValueError(f"unknown model-study setting(s) {sorted(unknown)}; settings are {sorted(PAPER_STUDIES)}")
    st = _jsonable(st)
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
    key = jax.random.key(int(seed))
    snr, h, seeds = float(st["snr_db"]), int(st["hidden_rals"]), int(st["seeds"])
    kw = {"sizes": tuple(st["sizes"]), "max_iter": st["max_iter"], "patience": st["patience"]}
    kw["optimizer"] = st["optimizer"]

    def copies(model: str) -> dict:
        # The predictor uses, per head, the restart with the lowest validation loss.
        t = rals_jax.train_models(key, cfg, snr, hidden=h, seeds=seeds, model=model, **kw)
        c = rals_jax.noisy_copies_prediction(jax.random.key(int(seed) + 1), t, n_copies=st["copies"], snr_db=snr)
        return c | {"noise": "uniform"}

    jobs = {
        "memory_model1": lambda: rals_jax.mse_vs_memory(
            key, cfg, st["memories"], model="model1", snr_db=snr, hidden=h, seeds=seeds, **kw
        ),
        "memory_model2": lambda: rals_jax.mse_vs_memory(
            key, cfg, st["memories"], model="model2", snr_db=snr, hidden=h, seeds=seeds, **kw
        ),
        "hidden_model1": lambda: rals_jax.mse_vs_hidden(
            key, cfg, st["hidden"], model="model1", snr_db=snr, seeds=seeds, **kw
        ),
        "copies_model1": lambda: copies("model1"),
        "copies_model2": lambda: copies("model2"),
        "baselines": lambda: rals_jax.compare_baselines(key, cfg, snr, model="model2", hidden=h, seeds=seeds, **kw),
    }
    for name, job in jobs.items():
        if name in state["studies"]:
            log(f"model studies: {name} reused from {partial}")
            continue
        t = time.perf_counter()
        result = _jsonable(job())
        state["studies"][name] = result | {"seconds": time.perf_counter() - t}
        atomic_write(partial, lambda tmp: _write(tmp, json.dumps(state)), ".json")
        log(f"model studies: {name} in {time.perf_counter() - t:.1f} s")
    atomic_write(final, lambda tmp: _write(tmp, json.dumps(state)), ".json")
    os.remove(partial)
    return state


def draw_model_studies(studies: Mapping, out_dir: str | os.PathLike) -> dict[str, str]:
    """Write the PNGs of :data:`MODEL_FIGURES` from a :func:`run_model_studies` result; returns name -> path."""
    from rals_jax import figures

    st, s = studies["settings"], studies["studies"]
    snr, h, mem = float(st["snr_db"]), int(st["hidden_rals"]), int(studies["memory_rals"])
    png = {name: os.path.join(os.fspath(out_dir), f"{name}.png") for name in MODEL_FIGURES}
    figures.plot_mse_vs_memory(s["memory_model1"], hidden=h, snr_db=snr, path=png["fig05"])
    figures.plot_mse_vs_hidden(s["hidden_model1"], chosen=h, memory=mem, snr_db=snr, path=png["fig06"])
    cp = {m: s[f"copies_{m}"] for m in ("model1", "model2")}
    figures.plot_noisy_copies(cp, snr_db=snr, path=png["fig07_08"])
    figures.plot_model_comparison(s["memory_model1"], s["memory_model2"], hidden=h, snr_db=snr, path=png["fig09_10"])
    figures.plot_baselines(
        s["baselines"], memory=mem, snr_db=snr, n_test=int(st["sizes"][2]), path=png["model_baselines"]
    )
    return png


def _mse_text(mse_seeds: np.ndarray) -> str:
    """'0.0226 [0.0219, 0.0235]': the mean over seeds with the lowest and highest seed."""
    m = np.asarray(mse_seeds, np.float64)
    return f"{m.mean():.3g} [{m.min():.3g}, {m.max():.3g}]"


def _trend(x, mean, what: str) -> tuple[str, bool | None]:
    """'from A at L = 5 to B at L = 30, lower at 4 of 5 steps', and whether it falls overall (None: one point)."""
    if len(x) < 2:
        return f"{mean[0]:.3g} at L = {x[0]} (one L only: no trend)", None
    steps = int(np.sum(np.diff(mean) < 0))
    falls = bool(mean[-1] < mean[0])
    return (
        f"{what} {mean[0]:.3g} at L = {x[0]} to {mean[-1]:.3g} at L = {x[-1]}; "
        f"lower than the previous L at {steps} of {len(x) - 1} steps",
        falls,
    )


def summarize_model_studies(studies: Mapping) -> str:
    """The "Model studies (Figs. 5-10)" section of ``summary.md``, every number from :func:`run_model_studies`."""
    st, s = studies["settings"], studies["studies"]
    ALL, POS, VEL = 0, 1, 2
    m1, m2, hid = s["memory_model1"], s["memory_model2"], s["hidden_model1"]
    L = [int(v) for v in m1["memory"]]
    t1 = np.asarray(m1["test"], np.float64)  # (n_L, seeds, 3)
    t2 = np.asarray(m2["test"], np.float64)
    tr1, va1 = np.asarray(m1["train"], np.float64), np.asarray(m1["val"], np.float64)
    h_rals, mem = int(st["hidden_rals"]), int(studies["memory_rals"])
    lines = [
        "## Model studies (Figs. 5–10)",
        "",
        f"{sum(st['sizes'])} episodes at {st['snr_db']:g} dB split {' / '.join(map(str, st['sizes']))} "
        f"(train / validation / test), {st['optimizer']}, at most {st['max_iter']} iterations, early stopping "
        f"{st['patience']} iterations after the best validation loss, {st['seeds']} seeds (restarts) per point, "
        f"H = {h_rals} and L = {mem} where not varied. MSE is in physical units (m² for position, (m/s)² for "
        'velocity, "all 6" their mean over the six outputs): the mean over the seeds with the lowest and highest '
        "seed in brackets. The paper's MSE is most likely on [−1, 1]-scaled targets, so compare shapes and "
        f"orderings, not values. All numbers below are computed from {MODEL_STUDIES_JSON}.",
        "",
        "| claim | paper | ours | agrees? |",
        "|---|---|---|---|",
    ]

    # Fig. 5: Model 1's MSE falls with L; train, validation and test close.
    mean1 = t1[..., ALL].mean(1)
    text, falls = _trend(L, mean1, "test MSE (all 6) from")
    if falls is None:
        verdict = "n/a (one L)"
    elif falls:
        verdict = "yes" if np.all(np.diff(mean1) < 0) else "yes, not monotonically"
    else:
        verdict = "no"
    at = [f"L = {x}: {_mse_text(t1[i, :, ALL])}" for i, x in enumerate(L)]
    lines.append(f"| Model 1's MSE decreases as L grows (Fig. 5) | decreases | {text} ({'; '.join(at)}) | {verdict} |")
    gap_t = np.abs(t1[..., ALL].mean(1) - tr1[..., ALL].mean(1)) / tr1[..., ALL].mean(1)
    gap_v = np.abs(va1[..., ALL].mean(1) - tr1[..., ALL].mean(1)) / tr1[..., ALL].mean(1)
    worst = float(max(gap_t.max(), gap_v.max()))
    verdict = "yes" if worst <= 0.2 else "no: over-fitting"
    lines.append(
        "| train, validation and test curves close, no over-fitting (Fig. 5) | close | largest relative "
        f"difference from train over L: test {100 * gap_t.max():.1f} %, validation {100 * gap_v.max():.1f} % | "
        f"{verdict} |"
    )

    # Fig. 6: H = 5 is a trade-off; the error hardly improves beyond it.
    H = [int(v) for v in hid["hidden"]]
    th = np.asarray(hid["test"], np.float64)[..., ALL]  # (n_H, seeds)
    mh = th.mean(1)
    best = int(np.argmin(mh))
    knee = H[int(np.argmax(mh <= 2 * mh.min()))]
    if h_rals in H:
        i5 = H.index(h_rals)
        ratio = mh[i5] / mh[best]
        text = (
            f"test MSE (all 6) {_mse_text(th[i5])} at H = {h_rals}; best {_mse_text(th[best])} at H = {H[best]} "
            f"(H = {h_rals} is {ratio:.1f} × the best); smallest H within 2 × of the best: {knee}"
        )
        if len(H) == 1:
            verdict = "n/a (one H)"
        elif ratio <= 2.0:
            verdict = "yes"
        else:
            verdict = f"no: the error keeps falling past H = {h_rals}, to H = {knee}"
    else:
        text, verdict = f"best {_mse_text(th[best])} at H = {H[best]} (H = {h_rals} not run)", "n/a"
    lines.append(
        f"| H = {h_rals} is a trade-off: the error hardly improves beyond it (Fig. 6, H in [2, 20]) | "
        f"H = {h_rals} | {text} | {verdict} |"
    )

    # Figs. 7, 8: velocity much more affected by the noise than position, particularly x and z (Model 1).
    c1, c2 = s["copies_model1"], s["copies_model2"]
    n_copies = int(np.shape(c1["pred"])[0])

    def spread(c) -> tuple[np.ndarray, str]:
        sd = np.asarray(c["std"], np.float64)
        return sd, (
            f"position (x, y, z) {', '.join(f'{1000 * v:.3g}' for v in sd[:3])} mm, "
            f"velocity {', '.join(f'{1000 * v:.3g}' for v in sd[3:])} mm/s"
        )

    sd1, txt1 = spread(c1)
    sd2, txt2 = spread(c2)
    more = bool(np.all(sd1[3:] > sd1[:3]))
    xz = int(np.argmin(sd1[3:])) == 1  # y is the least affected velocity axis, i.e. x and z the most
    verdict = "yes" if more and xz else ("partly: velocity more, but not mostly x and z" if more else "no")
    lines.append(
        "| velocity predictions much more affected by noise than position, particularly x and z (Figs. 7, 8; "
        f"{st['snr_db']:g} dB uniform noise) | velocity ≫ position, x and z | Model 1, sd over {n_copies} noisy "
        f"copies: {txt1} (Model 2: {txt2}) | {verdict} |"
    )

    # Figs. 9, 10: Model 2's position and velocity MSE below Model 1's overall MSE; position falls with L, velocity not.
    def lower(a: np.ndarray, b: np.ndarray) -> int:
        """L values where every seed of ``a`` (n_L, seeds) is below every seed of ``b``."""
        return int(np.sum(a.max(1) < b.min(1)))

    n_L = len(L)
    i20 = L.index(mem) if mem in L else n_L - 1
    pos_all, vel_all = lower(t2[..., POS], t1[..., ALL]), lower(t2[..., VEL], t1[..., ALL])
    misses = []
    for what, col in (("position", POS), ("velocity", VEL)):
        above = [str(x) for x, ok in zip(L, t2[..., col].max(1) < t1[..., ALL].min(1), strict=True) if not ok]
        if above:
            misses.append(f"{what} not at L = {', '.join(above)}")
    verdict = "yes" if not misses else "no: " + "; ".join(misses)
    lines.append(
        "| Model 2's position and velocity MSE significantly lower than Model 1's overall error (Figs. 9, 10 vs "
        f"Fig. 5) | lower at every L | every seed below every seed of Model 1 (all 6) at {pos_all} of {n_L} L "
        f"(position) and {vel_all} of {n_L} (velocity); at L = {L[i20]}: position {_mse_text(t2[i20, :, POS])} m², "
        f"velocity {_mse_text(t2[i20, :, VEL])} (m/s)², Model 1 all 6 {_mse_text(t1[i20, :, ALL])} | {verdict} |"
    )
    pos_own, vel_own = lower(t2[..., POS], t1[..., POS]), lower(t2[..., VEL], t1[..., VEL])
    lines.append(
        "| the same against Model 1's own position / velocity outputs (not in the paper: m² with m², (m/s)² "
        f"with (m/s)²) | — | Model 2 lower for every seed at {pos_own} of {n_L} L (position) and {vel_own} of "
        f"{n_L} (velocity); at L = {L[i20]} Model 1: position {_mse_text(t1[i20, :, POS])} m², velocity "
        f"{_mse_text(t1[i20, :, VEL])} (m/s)² | — |"
    )
    text, falls = _trend(L, t2[..., POS].mean(1), "position test MSE from")
    verdict = "n/a (one L)" if falls is None else ("yes" if falls else "no")
    lines.append(f"| Model 2's position MSE decreases as L grows (Fig. 9) | decreases | {text} | {verdict} |")
    text, falls = _trend(L, t2[..., VEL].mean(1), "velocity test MSE from")
    verdict = "n/a (one L)" if falls is None else ("no: it falls too" if falls else "yes")
    lines.append(
        f"| Model 2's velocity MSE does not decrease with L (Fig. 10) | does not decrease | {text} | {verdict} |"
    )

    # Baselines: not in the paper.
    b = s["baselines"]
    mlp, ridge, mean = (np.asarray(b[k], np.float64) for k in ("mlp_best_val", "ridge", "mean"))
    lines.append(
        f"| the net beats simple predictors on the same test split (not in the paper; L = {mem}) | — | Model 2 MLP "
        f"(best-validation seed) position {mlp[POS]:.3g} m², velocity {mlp[VEL]:.3g} (m/s)²; ridge regression on "
        f"the same features {ridge[POS]:.3g} m², {ridge[VEL]:.3g} (m/s)² (velocity: ridge's "
        f"MSE {ridge[VEL] / mlp[VEL]:.2g} × the MLP's); predicting the training mean "
        f"{mean[POS]:.3g} m², {mean[VEL]:.3g} (m/s)² | — |"
    )
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- entry point


def reproduce(
    out_dir: str | os.PathLike,
    launches: int = 1000,
    seed: int = 0,
    models: Trained | str | os.PathLike | None = None,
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
) -> dict:
    """Reproduce the paper's Figs. 4-15 and write ``out_dir/summary.md``.

    Args:
      out_dir: results directory (created; a rerun reuses the models and
        finished slices, and resumes an interrupted one).
      launches: launches per grid cell (the paper: 1000); overrides the grids'.
      seed: grid key (launches, noise) and training key.
      models: a :class:`rals_jax.Trained` or a model file covering the SNRs
        of the grids; None trains Model 2 (H = 5) into ``out_dir/models.msgpack``
        (or reuses it).
      log: progress messages.
      small: reduced axes (:func:`small_grids`) and tiny training (CI size).
      grids: slice name -> :class:`rals_jax.Grid` for ``"fig11_12"``,
        ``"fig13_14"``, ``"fig15"``, overriding the paper's (or the small) ones.
      training: overrides of the ``[model]`` table when training (``max_iter``,
        ``patience``, ``hidden``, ``seeds``, ``kind``).
      fig4_launches: launches classified for Fig. 4 (default 100 000; small 2000).
      oracle: also run the oracle on the Fig. 15 slice (a dashed line in Fig. 15a).
      progress: show progress bars.
      model_studies: run the model studies of Figs. 5-10
        (:func:`run_model_studies`; about 4 min at the paper's sizes on a
        2-core CPU, reused from ``model_studies.json`` on a rerun). False skips
        them; a ``model_studies.json`` already in ``out_dir`` is still drawn
        and summarised (as :func:`summary_from_dir` does).
      studies: overrides of the model-study settings (:data:`PAPER_STUDIES`,
        or :data:`SMALL_STUDIES` when ``small``).

    Returns:
      ``{"results": {slice: Dataset}, "fig4": shares dict, "model_studies":
      the studies or None, "figures": {name: png path}, "summary": summary.md
      path, "seconds": wall time}``.
    """
    from rals_jax import figures

    t0 = time.perf_counter()
    out_dir = os.fspath(out_dir)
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
    cfg = paper()
    os.makedirs(out_dir, exist_ok=True)
    snrs = sorted({s for g in chosen.values() for s in g.snr_db})
    train = (dict(SMALL_TRAINING) if small else {}) | dict(training or {})
    trained = _resolve_models(models, snrs, cfg, out_dir, seed, train, log)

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

    n4 = fig4_launches if fig4_launches is not None else (2000 if small else 100_000)
    fig4 = launch_class_shares(cfg, int(n4), seed)
    saved = {k: v for k, v in fig4.items() if k not in ("velocities", "codes")}
    atomic_write(os.path.join(out_dir, "fig04.json"), lambda tmp: _write(tmp, json.dumps(saved, indent=1)), ".json")

    ms = None
    if model_studies:
        t = time.perf_counter()
        settings = dict(SMALL_STUDIES if small else PAPER_STUDIES) | dict(studies or {})
        ms = run_model_studies(out_dir, seed, settings, log)
        log(f"model studies: {time.perf_counter() - t:.1f} s")
    else:
        ms = _read_json(os.path.join(out_dir, MODEL_STUDIES_JSON))

    png = {name: os.path.join(out_dir, f"{name}.png") for name in FIGURES}
    ds15 = results["fig15"]
    if oracle:
        import xarray as xr

        ds15 = xr.concat(
            [results["fig15"], results["fig15_oracle"]],
            dim="method",
            data_vars="minimal",
            coords="minimal",
            compat="override",
            join="exact",
        )
    draw = [
        (
            "fig04",
            lambda p: figures.plot_launch_classes(
                fig4["classes"],
                fig4["n_launches"],
                paper=PAPER_FIG4,
                velocities=fig4["velocities"],
                codes=fig4["codes"],
                path=p,
            ),
        ),
        ("fig11", lambda p: figures.plot_switching_time(results["fig11_12"], path=p)),
        ("fig12", lambda p: figures.plot_failures_vs_switching(results["fig11_12"], path=p)),
        ("fig13", lambda p: figures.plot_snr(results["fig13_14"], path=p)),
        ("fig14", lambda p: figures.plot_failures_vs_snr(results["fig13_14"], path=p)),
        ("fig15a", lambda p: figures.plot_joint_velocity(ds15, path=p)),
        ("fig15b", lambda p: figures.plot_paired_split(results["fig15"], path=p)),
    ]
    for name, fn in draw:
        fn(png[name])
    if ms is not None:
        png |= draw_model_studies(ms, out_dir)
    log(f"figures: {', '.join(os.path.basename(p) for p in png.values())}")

    text = size_banner(results) + summarize_claims(results, fig4, cfg, ms)
    summary = os.path.join(out_dir, "summary.md")
    atomic_write(summary, lambda tmp: _write(tmp, text), ".md")
    log(f"wrote {summary}")
    return {
        "results": results,
        "fig4": fig4,
        "model_studies": ms,
        "figures": png,
        "summary": summary,
        "seconds": time.perf_counter() - t0,
    }


def summary_from_dir(out_dir: str | os.PathLike) -> str:
    """Rebuild the summary.md text from a finished ``out_dir`` (results.nc files, fig04.json, model_studies.json)."""
    out_dir = os.fspath(out_dir)
    results = {name: load_results(os.path.join(out_dir, name, "results.nc")) for name in SLICES}
    orc = os.path.join(out_dir, "fig15_oracle", "results.nc")
    if os.path.exists(orc):
        results["fig15_oracle"] = load_results(orc)
    fig4 = None
    p4 = os.path.join(out_dir, "fig04.json")
    if os.path.exists(p4):
        with open(p4) as f:
            fig4 = json.load(f)
    return size_banner(results) + summarize_claims(
        results, fig4, paper(), _read_json(os.path.join(out_dir, MODEL_STUDIES_JSON))
    )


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


# --------------------------------------------------------------------------- command line


def add_reproduce_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``reproduce`` sub-command to an argparse ``subparsers`` object (its func returns an exit code)."""
    p = subparsers.add_parser("reproduce", help="every figure of the paper and summary.md (claims vs ours)")
    p.add_argument("--out", required=True, help="output directory (rerun to resume)")
    p.add_argument("--launches", type=int, default=1000, help="launches per grid cell (default 1000, the paper's)")
    p.add_argument("--models", default=None, help="model file covering SNR 30..60 dB (default: train, cache in --out)")
    p.add_argument("--seed", type=int, default=0, help="PRNG seed of the launches, noise and training")
    p.add_argument(
        "--small",
        action="store_true",
        help="reduced axes and tiny training, CI size (about 1.5 min on 2 cores; its verdicts are not meaningful)",
    )
    p.add_argument("--max-iter", type=int, default=None, help="training iteration cap (default 5000; small 30)")
    p.add_argument("--progress", action="store_true", help="progress bars")
    p.add_argument(
        "--no-model-studies",
        dest="model_studies",
        action="store_false",
        help="skip the model studies of Figs. 5-10 (about 4 min at full size on 2 cores; an existing "
        "model_studies.json is still drawn)",
    )
    p.set_defaults(func=run_reproduce)
    return p


def run_reproduce(args: argparse.Namespace) -> int:
    """Run ``rals-jax reproduce``; returns the exit status (2 on bad arguments)."""
    training = {} if args.max_iter is None else {"max_iter": args.max_iter}
    try:
        reproduce(
            args.out,
            launches=args.launches,
            seed=args.seed,
            models=args.models,
            small=args.small,
            training=training,
            progress=args.progress,
            model_studies=args.model_studies,
        )
    except ValueError as err:
        print(f"rals-jax reproduce: error: {err}")
        return 2
    return 0


__all__ = [
    "FIGURES",
    "MODEL_FIGURES",
    "MODEL_STUDIES_JSON",
    "PAPER_STUDIES",
    "SLICES",
    "SMALL_STUDIES",
    "add_reproduce_parser",
    "bad_prediction_note",
    "draw_model_studies",
    "launch_class_shares",
    "reproduce",
    "run_model_studies",
    "small_grids",
    "summarize_claims",
    "summarize_model_studies",
    "summary_from_dir",
]
