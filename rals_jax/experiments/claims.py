"""The paper's claims against ours, as records (``claims.json``) and the markdown rendered from them.

Each claim the reproduction checks is one frozen :class:`Claim`: what the
paper says, our number with its 95 % interval where there is one, a
:class:`Verdict` with a short qualifier, and ``evidence``, the numbers the
verdict rests on (cell coordinates, counts, rates, per-seed MSEs). One
builder function per claim computes a record from the saved data (the
:func:`rals_jax.evaluate_grid` results of the figure slices, the Fig. 4
shares of ``fig04.json``, the model studies of ``model_studies.json``);
the arithmetic and the thresholds are here, in code and in the documented
constants below, and no builder writes prose.

The words live in one place, the template tables :data:`CLAIM_TEXT`,
:data:`OURS`, :data:`QUALIFIERS`, :data:`PROSE` and :data:`ITEMS`: Python
format strings filled with a record's fields (its evidence, ``ours``,
``low``, ``high``, ...). :func:`render_table` turns a list of records into
a markdown table (one row per record) and :func:`render_paragraphs` the
explanations of where we disagree, so every number of ``summary.md`` is a
number of a record. A template part whose fields are None (a cell that was
not run, say) is left out rather than printed empty.

Units: rates, shares and gains are in percent / percentage points (``unit``
says which); rates come as ``{"k", "n", "rate", "low", "high"}`` with the
95 % Wilson interval; model-study MSEs are in m² and (m/s)², the spread over
training seeds as ``{"mean", "min", "max"}``.
"""

from __future__ import annotations

import json
import os
import string
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import TYPE_CHECKING, Any

import numpy as np

from rals_jax.engine import stats
from rals_jax.engine.axes import METHOD_DIM
from rals_jax.engine.stats import ceiling_successes, wilson_interval
from rals_jax.estimate.anticipation import HEADS
from rals_jax.fileio import to_json, write_json

if TYPE_CHECKING:  # only for the annotations: xarray is imported by the results the callers pass
    import xarray as xr

    from rals_jax.config import Config

#: The grid slices of the paper's figures (docs/model.md §10), the keys of the results the builders read.
SLICES = ("fig11_12", "fig13_14", "fig15")
#: Names of the methods in the summary.
METHOD_NAMES = {"classical": "classical", "rals": "RALS", "oracle": "oracle"}
#: ``claims.json``'s format tag and version (bump the version when a field changes meaning).
FORMAT = "rals_jax.claims"
FORMAT_VERSION = 1
#: The records' file in a reproduce directory.
CLAIMS_JSON = "claims.json"

# --------------------------------------------------------------------------- thresholds
# In percent, so that the fractions below (x / 100) are the same doubles as the literals 0.9, 0.8, ...

#: Fig. 13b: the vmax (deg/s) of the paper's "at 135 deg/s" statements.
CLAIM_VMAX_DEG_S = 135.0
#: Fig. 13b: "RALS stays above 90 % for 36-50 dB": the floor (%) and the SNR band (dB).
RALS_FLOOR_PCT = 90.0
RALS_BAND_DB = (36.0, 50.0)
#: Fig. 13b: "the classical method reaches about 80 %"; within this many points of it agrees.
CLASSICAL_PAPER_PCT = 80.0
CLASSICAL_TOLERANCE_PTS = 5.0
#: Fig. 15: "about +10 to +12 points" over the vmax range (the paper's values, points) ...
PAPER_GAIN_VMAX_PTS = (10.0, 12.0)
#: ... and a median gain in this range (points) agrees.
GAIN_VMAX_AGREE_PTS = (8.0, 14.0)
#: Fig. 13: "an average leverage of 20 %"; a mean gain within the tolerance (points) agrees.
GAIN_OVERALL_PTS = 20.0
GAIN_OVERALL_TOLERANCE_PTS = 5.0
#: Fig. 11: "the highest success rate comes with a switch in the first 10-20 samples" (flight samples).
PAPER_BEST_SWITCH = (10, 20)
#: Fig. 11: "RALS's success is almost constant until the 20th sample": the S (flight samples) it is checked to.
FLAT_UNTIL_S = 20
#: The paper's figure of each grid slice (what a record built from some of the slices cites).
SLICE_FIGURES = {"fig11_12": "11", "fig13_14": "13", "fig15": "15"}
#: RALS counts as limited by reach, not prediction, when it is within this many points of the oracle.
ORACLE_GAP_PTS = 2.0
#: The gains count as inflated by a weak baseline when the classical rate at S = 20 is below this (%)
#: (and the median Fig. 15 gain is above :data:`GAIN_VMAX_AGREE_PTS`).
WEAK_BASELINE_PCT = 75.0
#: Fig. 5: train, validation and test count as close when they differ from train by at most this fraction.
OVERFIT_GAP = 0.2
#: Fig. 6: "the error hardly improves beyond H = 5": H = 5 within this factor of the best MSE agrees, and
#: the knee is the smallest H within it.
KNEE_FACTOR = 2.0
#: Fig. 6: the hidden widths the paper tries, H in [2, 20].
PAPER_HIDDEN_RANGE = (2, 20)


def ceiling_rates(ds: xr.Dataset, config: Config, start_times_s, vmax_deg_s: float) -> list[dict]:
    """The any-policy ceiling on a result's own launches: :func:`rate` per start time (s), at ``vmax_deg_s``.

    :func:`rals_jax.robot.ceiling.any_policy_ceiling`: the share of the
    launches for which some joint-velocity-bounded motion from q0, starting
    at that time, reaches a point of the true path in time.
    """
    starts = [float(t) for t in start_times_s]
    ok = ceiling_successes(ds, config, np.asarray(starts), float(vmax_deg_s))
    v = float(vmax_deg_s)
    return [rate(int(row.sum()), int(row.size), start_s=t, vmax_deg_s=v) for t, row in zip(starts, ok, strict=True)]


# --------------------------------------------------------------------------- the record


class Verdict(StrEnum):
    """Whether our data agree with a claim of the paper (a ``str``, so it is its value in JSON)."""

    YES = "yes"
    MOSTLY = "mostly"  # not everywhere, but nowhere significantly against
    PARTLY = "partly"  # one half of a two-part claim holds
    WITHIN = "within"  # our estimate misses the paper's value, our 95 % interval does not
    NO = "no"
    LARGER = "larger"  # ours is larger than the paper's
    SMALLER = "smaller"  # ours is smaller than the paper's
    NA = "n/a"  # the data cannot decide (one L, one H, or an explanation whose premise does not hold)
    NOT_RUN = "not run"  # the cells or the study the claim needs are not in the data
    NONE = "none"  # no verdict: not a claim of the paper, or the paper gives no criterion


#: How a verdict and its qualifier read in the "agrees?" column.
VERDICT_TEXT = {
    Verdict.YES: ("yes", "yes, {q}"),
    Verdict.MOSTLY: ("mostly", "mostly ({q})"),
    Verdict.PARTLY: ("partly", "partly: {q}"),
    Verdict.WITHIN: ("within the interval", "within the interval ({q})"),
    Verdict.NO: ("no", "no: {q}"),
    Verdict.LARGER: ("no: larger", "no: larger ({q})"),
    Verdict.SMALLER: ("no: smaller", "no: smaller ({q})"),
    Verdict.NA: ("n/a", "n/a ({q})"),
    Verdict.NOT_RUN: ("not run", "not run ({q})"),
    Verdict.NONE: ("—", "— ({q})"),
}


@dataclass(frozen=True)
class Claim:
    """One claim of the paper against our data.

    Attributes:
      id: stable identifier (``"rals_above_90"``, ``"fig04_valid"``, ...).
      section: where the summary shows it: ``"headline"`` (the headline table), ``"explanation"`` (a
        paragraph of "Where we disagree, and why", printed when its verdict is yes or, for the classical
        method at S = 20, yes or no), ``"fig11"`` (a paragraph under the Fig. 11 table), ``"fig04"``
        (the Fig. 4 table), ``"model_studies"`` (the model-study table).
      figure: the paper's figure(s) it is about.
      statement: the claim, as the table's first column shows it.
      paper: the paper's value, as text.
      ours: our number in ``unit`` (None where no single number sums it up).
      low, high: its 95 % interval (Wilson for rates, paired normal for gains) or the lowest and highest
        training seed (model studies); None where there is none.
      unit: of ``ours``, ``low`` and ``high``.
      verdict: a :class:`Verdict`.
      qualifier: a short text that goes with the verdict ("not monotonically", "1.2 to 2.6 points below").
      evidence: the numbers the verdict rests on (JSON types only; treat it as read-only).
    """

    id: str
    section: str
    figure: str
    statement: str
    paper: str
    ours: float | None
    low: float | None
    high: float | None
    unit: str
    verdict: Verdict
    qualifier: str = ""
    evidence: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """The record as JSON types (the verdict as its value)."""
        return {
            "id": self.id,
            "section": self.section,
            "figure": self.figure,
            "statement": self.statement,
            "paper": self.paper,
            "ours": self.ours,
            "low": self.low,
            "high": self.high,
            "unit": self.unit,
            "verdict": self.verdict.value,
            "qualifier": self.qualifier,
            "evidence": self.evidence,
        }

    @classmethod
    def from_dict(cls, d: Mapping) -> Claim:
        """The record from :meth:`to_dict`'s dict (e.g. read back from ``claims.json``)."""
        return cls(**(dict(d) | {"verdict": Verdict(d["verdict"]), "evidence": dict(d["evidence"])}))


def write_claims(path: str | os.PathLike, claims: Sequence[Claim]) -> None:
    """Write the records to ``path`` (``claims.json``) atomically."""
    write_json(
        path, {"format": FORMAT, "format_version": FORMAT_VERSION, "claims": [c.to_dict() for c in claims]}, indent=1
    )


def load_claims(path: str | os.PathLike) -> list[Claim]:
    """Read the records of a ``claims.json``; a file of another format or version is refused."""
    with open(path, encoding="utf-8") as f:
        d = json.load(f)
    if d.get("format") != FORMAT or d.get("format_version") != FORMAT_VERSION:
        raise ValueError(
            f"{os.fspath(path)} is not a {FORMAT} file of version {FORMAT_VERSION} "
            f"(format {d.get('format')!r}, version {d.get('format_version')!r})"
        )
    return [Claim.from_dict(c) for c in d["claims"]]


# --------------------------------------------------------------------------- numbers from the data


def cell_counts(ds: xr.Dataset, method: str, **at: float) -> tuple[int, int]:
    """(successes, launches) of one cell; ``at`` selects axis values (other axes must have one value)."""
    c = ds["caught"].sel({METHOD_DIM: method} | at)
    c = c.squeeze([d for d in c.dims if d != "launch"])
    if c.ndim != 1:
        raise ValueError(f"cell {method} {at} is not a single cell (dims {c.dims})")
    v = np.asarray(c.values, bool)
    return int(v.sum()), int(v.size)


def rate(k: int, n: int, **coords: Any) -> dict:
    """``{"k", "n", "rate", "low", "high"}`` (percent, 95 % Wilson interval) plus ``coords``."""
    lo, hi = wilson_interval(k, n)
    return to_json(coords) | {
        "k": int(k),
        "n": int(n),
        "rate": 100 * k / n,
        "low": 100 * float(lo),
        "high": 100 * float(hi),
    }


def _cell_rate(ds: xr.Dataset, method: str, **at: float) -> dict:
    """:func:`rate` of one cell, with its method and every axis value (the squeezed ones too)."""
    k, n = cell_counts(ds, method, **at)
    coords = {"method": method}
    for d in ("snr_db", "vmax_deg_s", "switch_samples"):
        if d in ds.coords:
            coords[d] = at[d] if d in at else ds[d].values.reshape(-1)[0]
    return rate(k, n, **coords)


def paired_gain(ca: np.ndarray, cb: np.ndarray) -> tuple[float, float, float]:
    """(gain, low, high) in points of success(a) - success(b): :func:`rals_jax.engine.stats.paired_gain`, ddof 1."""
    gain, low, high = stats.paired_gain(ca, cb, ddof=1)
    return 100 * gain, 100 * low, 100 * high


def cell_gains(ds: xr.Dataset, slice_name: str | None = None) -> list[dict]:
    """RALS - classical per cell of a result: axis values, ``gain``, ``low``, ``high`` (points), rates, ``n``."""
    out = []
    rest = [d for d in ("snr_db", "vmax_deg_s", "switch_samples") if d in ds.dims]
    ra = ds["caught"].sel({METHOD_DIM: "rals"}).transpose(*rest, "launch")
    cl = ds["caught"].sel({METHOD_DIM: "classical"}).transpose(*rest, "launch")
    for idx in np.ndindex(*[ds.sizes[d] for d in rest]):
        a, b = np.asarray(ra.values[idx], bool), np.asarray(cl.values[idx], bool)
        g, lo, hi = paired_gain(a, b)
        cell = {d: ds[d].values[i].item() for d, i in zip(rest, idx, strict=True)}
        cell |= {"gain": g, "low": lo, "high": hi, "rals": a.mean(), "classical": b.mean(), "n": a.size}
        out.append(to_json(({} if slice_name is None else {"slice": slice_name}) | cell))
    return out


def _near(values, lo: float, hi: float) -> np.ndarray:
    v = np.asarray(values, np.float64)
    return (v >= lo - 1e-6) & (v <= hi + 1e-6)


def _has(ds: xr.Dataset | None, axis: str, value: float) -> bool:
    return ds is not None and value in ds[axis].values


def _slices(results: Mapping[str, xr.Dataset]) -> list[str]:
    """The grid slices of :data:`SLICES` in ``results``, in that order (at least one)."""
    names = [name for name in SLICES if name in results]
    if not names:
        raise ValueError(f"results hold none of the slices {SLICES}: {sorted(results)}")
    return names


def _figures_text(names: Sequence[str]) -> str:
    """'Figs. 11, 13, 15' (or 'Fig. 13'): the paper's figures of some slices."""
    nums = [SLICE_FIGURES[name] for name in names]
    return ("Fig. " if len(nums) == 1 else "Figs. ") + ", ".join(nums)


def _axis_values(ds: xr.Dataset, axis: str) -> list:
    """The values of one grid axis as JSON numbers (ints for switch_samples)."""
    kind = int if axis == "switch_samples" else float
    return [kind(v) for v in np.asarray(ds[axis].values).reshape(-1)]


def _claim(
    kind: str,
    verdict: Verdict,
    evidence: Mapping,
    ours: float | None = None,
    low: float | None = None,
    high: float | None = None,
    qualifier: str | None = None,
    suffix: str = "",
) -> Claim:
    """A record of ``kind`` (:data:`CLAIM_TEXT`), its texts filled from ``evidence``; ``qualifier`` a key of
    :data:`QUALIFIERS`; ``suffix`` appended to the id (``fig04_<class>``)."""
    section, figure, statement, paper, unit = CLAIM_TEXT[kind]
    ev = to_json(evidence)

    def f(template: str, default: str = "") -> str:
        return _fill(template, ev) or default

    def num(x: float | None) -> float | None:
        return None if x is None else float(x)

    return Claim(
        id=kind + (f"_{suffix}" if suffix else ""),
        section=section,
        figure=f(figure),
        statement=f(statement),
        paper=f(paper, "n/a"),
        ours=num(ours),
        low=num(low),
        high=num(high),
        unit=f(unit),
        verdict=verdict,
        qualifier="" if qualifier is None else f(QUALIFIERS[qualifier]),
        evidence=ev,
    )


# --------------------------------------------------------------------------- headline claims (docs/model.md §10)


def rals_beats_classical(results: Mapping[str, xr.Dataset]) -> Claim:
    """RALS beats the classical method everywhere (Figs. 11, 13, 15): the sign of every cell's paired gain.

    ``results``: slice name -> grid result, for the slices of :data:`SLICES` it holds (a notebook of one
    figure passes its one slice; reproduce all three).
    """
    names = _slices(results)
    cells = [c for name in names for c in cell_gains(results[name], name)]
    higher = sum(c["gain"] > 0 for c in cells)
    lower = [c for c in cells if c["gain"] < 0]
    sig_lower = [c for c in lower if c["high"] < 0]
    worst = min(cells, key=lambda c: c["gain"])
    verdict, q = (
        (Verdict.YES, None)
        if not lower
        else ((Verdict.MOSTLY, "no_significant_loss") if not sig_lower else (Verdict.NO, None))
    )
    ev = {
        "slices": names,
        "figures": _figures_text(names),
        "n_cells": len(cells),
        "higher": higher,
        "equal": len(cells) - higher - len(lower),
        "lower": len(lower),
        "significantly_lower": len(sig_lower),
        "worst": worst,
        "cells": cells,
    }
    return _claim("rals_beats_classical", verdict, ev, worst["gain"], worst["low"], worst["high"], q)


def rals_above_90(ds13: xr.Dataset) -> Claim:
    """Fig. 13b: at 135 deg/s, S = 20, RALS stays above 90 % for 36-50 dB: the lowest rate in the band."""
    snr = np.asarray(ds13["snr_db"].values, np.float64)
    band = snr[_near(snr, *RALS_BAND_DB)]
    ev = {"floor_pct": RALS_FLOOR_PCT, "band_db": list(RALS_BAND_DB), "vmax_deg_s": CLAIM_VMAX_DEG_S}
    ev |= {"switch_samples": _axis_values(ds13, "switch_samples")}
    if not band.size or not _has(ds13, "vmax_deg_s", CLAIM_VMAX_DEG_S):
        return _claim("rals_above_90", Verdict.NOT_RUN, ev)
    cells = [_cell_rate(ds13, "rals", snr_db=float(s), vmax_deg_s=CLAIM_VMAX_DEG_S) for s in band]
    lowest = min(cells, key=lambda c: c["k"] / c["n"])
    highest = max(cells, key=lambda c: c["k"] / c["n"])
    floor = RALS_FLOOR_PCT / 100
    ev |= {
        "lowest": lowest,
        "highest": highest,
        "above": sum(c["k"] / c["n"] > floor for c in cells),
        "n_snrs": len(cells),
        "band_low_db": float(band.min()),
        "band_high_db": float(band.max()),
        "below_highest_pts": RALS_FLOOR_PCT - 100 * highest["k"] / highest["n"],
        "below_lowest_pts": RALS_FLOOR_PCT - 100 * lowest["k"] / lowest["n"],
        "cells": cells,
    }
    if lowest["k"] / lowest["n"] > floor:
        verdict, q = Verdict.YES, None
    elif float(wilson_interval(lowest["k"], lowest["n"])[1]) >= floor:  # the exact bound, not the % copy
        verdict, q = Verdict.WITHIN, None
    else:
        verdict, q = Verdict.NO, "points_below"
    return _claim("rals_above_90", verdict, ev, lowest["rate"], lowest["low"], lowest["high"], q)


def classical_about_80(ds13: xr.Dataset) -> Claim:
    """Fig. 13b: the classical method reaches about 80 % only at high SNR (135 deg/s, S = 20): its highest SNR."""
    ev = {"paper_pct": CLASSICAL_PAPER_PCT, "tolerance_pts": CLASSICAL_TOLERANCE_PTS, "vmax_deg_s": CLAIM_VMAX_DEG_S}
    ev |= {"switch_samples": _axis_values(ds13, "switch_samples")}
    if not _has(ds13, "vmax_deg_s", CLAIM_VMAX_DEG_S):
        return _claim("classical_about_80", Verdict.NOT_RUN, ev)
    snr = np.asarray(ds13["snr_db"].values, np.float64)
    cells = [_cell_rate(ds13, "classical", snr_db=float(s), vmax_deg_s=CLAIM_VMAX_DEG_S) for s in snr]
    at_high = _cell_rate(ds13, "classical", snr_db=float(snr.max()), vmax_deg_s=CLAIM_VMAX_DEG_S)
    best = max(cells, key=lambda c: c["k"] / c["n"])
    ok = abs(at_high["k"] / at_high["n"] - CLASSICAL_PAPER_PCT / 100) <= CLASSICAL_TOLERANCE_PTS / 100
    ev |= {"at_high_snr": at_high, "best": best, "cells": cells}
    verdict, q = (Verdict.YES, None) if ok else (Verdict.NO, "see_below")
    return _claim("classical_about_80", verdict, ev, at_high["rate"], at_high["low"], at_high["high"], q)


def gain_over_vmax(ds15: xr.Dataset) -> Claim:
    """Fig. 15: RALS gains about 10-12 points over the vmax range (40 dB, S = 20): the median cell gain."""
    cells = cell_gains(ds15, "fig15")
    med = float(np.median(np.array([c["gain"] for c in cells])))
    lo, hi = GAIN_VMAX_AGREE_PTS
    verdict = Verdict.YES if lo <= med <= hi else (Verdict.LARGER if med > hi else Verdict.SMALLER)
    vm = _axis_values(ds15, "vmax_deg_s")
    ev = {
        "smallest": min(cells, key=lambda c: c["gain"]),
        "largest": max(cells, key=lambda c: c["gain"]),
        "median": med,
        "paper_pts": list(PAPER_GAIN_VMAX_PTS),
        "agree_pts": list(GAIN_VMAX_AGREE_PTS),
        "vmax_low": min(vm),
        "vmax_high": max(vm),
        "cells": cells,
    }
    return _claim("gain_over_vmax", verdict, ev, med)


def gain_overall(results: Mapping[str, xr.Dataset]) -> Claim:
    """Fig. 13 text: an average leverage of about 20 points: the mean gain over Fig. 13, the largest anywhere.

    ``results``: slice name -> grid result; ``"fig13_14"`` is needed, the largest gain is over every slice of
    :data:`SLICES` it holds.
    """
    g13 = cell_gains(results["fig13_14"], "fig13_14")
    mean = float(np.array([c["gain"] for c in g13]).mean())
    best = max((c for name in _slices(results) for c in cell_gains(results[name], name)), key=lambda c: c["gain"])
    if abs(mean - GAIN_OVERALL_PTS) <= GAIN_OVERALL_TOLERANCE_PTS:
        verdict = Verdict.YES
    else:
        verdict = Verdict.LARGER if mean > GAIN_OVERALL_PTS else Verdict.SMALLER
    ev = {"n_cells": len(g13), "mean_fig13": mean, "largest": best, "paper_pts": GAIN_OVERALL_PTS, "cells": g13}
    return _claim("gain_overall", verdict, ev, mean)


# --------------------------------------------------------------------------- explanations (where we disagree)


def classical_at_switch(ds15: xr.Dataset, ds11: xr.Dataset | None, oracle: xr.Dataset | None, config: Config) -> Claim:
    """The classical method at 135 deg/s, 40 dB, S = 20 (Fig. 15 data) against the paper's about 80 %.

    ``ds11`` (the Fig. 11 slice) and ``oracle`` (the oracle on the Fig. 15
    slice) may be None; their sentences are then left out.

    Its evidence holds what the explanation quotes: RALS in the same cell,
    the classical method switching at the first S of Fig. 11, the oracle,
    the switch and lead times (s, from ``config``) and the any-policy
    ceiling on the slice's own launches for an arm that starts at the switch
    and for one that starts at the lead time before release
    (:func:`ceiling_rates`).
    """
    v = CLAIM_VMAX_DEG_S
    S = int(np.asarray(ds15["switch_samples"].values).reshape(-1)[0])
    snr = float(np.asarray(ds15["snr_db"].values).reshape(-1)[0])
    if not _has(ds15, "vmax_deg_s", v):
        ev = {"paper_pct": CLASSICAL_PAPER_PCT, "vmax_deg_s": v, "snr_db": snr, "switch_samples": S}
        return _claim("classical_at_switch", Verdict.NOT_RUN, ev)
    dt = float(config.static.dt)
    classical = _cell_rate(ds15, "classical", vmax_deg_s=v)
    lead = (config.static.throw_samples - config.static.memory) * dt
    late, early = ceiling_rates(ds15, config, (S * dt, -lead), v)
    ev = {
        "paper_pct": CLASSICAL_PAPER_PCT,
        "tolerance_pts": CLASSICAL_TOLERANCE_PTS,
        "vmax_deg_s": v,
        "snr_db": snr,
        "switch_samples": S,
        "classical": classical,
        "rals": _cell_rate(ds15, "rals", vmax_deg_s=v),
        "classical_first_switch": (
            _cell_rate(ds11, "classical", vmax_deg_s=v, switch_samples=int(np.min(ds11["switch_samples"].values)))
            if _has(ds11, "vmax_deg_s", v)
            else None
        ),
        "oracle": _cell_rate(oracle, "oracle", vmax_deg_s=v) if _has(oracle, "vmax_deg_s", v) else None,
        "switch_after_s": S * dt,
        "lead_s": lead,
        "ceiling_late": late,
        "ceiling_early": early,
    }
    ok = abs(classical["k"] / classical["n"] - CLASSICAL_PAPER_PCT / 100) <= CLASSICAL_TOLERANCE_PTS / 100
    verdict = Verdict.YES if ok else Verdict.NO
    return _claim("classical_at_switch", verdict, ev, classical["rate"], classical["low"], classical["high"])


def rals_limited_by_reach(classical: Claim) -> Claim:
    """RALS below 90 % at 135 deg/s because reaching the ball in time limits it: within 2 points of the oracle.

    Built on :func:`classical_at_switch`'s record (its RALS and oracle cells);
    it explains that disagreement, so it applies (yes or no) only where the
    classical method disagrees with the paper and the oracle ran.
    """
    e = classical.evidence
    ev = {"floor_pct": RALS_FLOOR_PCT, "max_gap_pts": ORACLE_GAP_PTS, "rests_on": classical.id}
    ev |= {"vmax_deg_s": e["vmax_deg_s"]}
    if classical.verdict is Verdict.NOT_RUN or e["oracle"] is None:
        return _claim("rals_limited_by_reach", Verdict.NOT_RUN, ev)
    ro, rr = e["oracle"]["k"] / e["oracle"]["n"], e["rals"]["k"] / e["rals"]["n"]
    gap = 100 * abs(ro - rr)
    ev |= {"vmax_deg_s": e["vmax_deg_s"], "rals": e["rals"], "oracle": e["oracle"], "gap_pts": gap}
    if classical.verdict is not Verdict.NO:
        return _claim("rals_limited_by_reach", Verdict.NA, ev, gap, qualifier="premise")
    holds = abs(ro - rr) <= ORACLE_GAP_PTS / 100 and rr < RALS_FLOOR_PCT / 100
    return _claim("rals_limited_by_reach", Verdict.YES if holds else Verdict.NO, ev, gap)


def gain_size_from_baseline(classical: Claim, vmax: Claim, overall: Claim) -> Claim:
    """Our gains are larger than the paper's because our classical baseline is weaker (from three records)."""
    ev = {"weak_below_pct": WEAK_BASELINE_PCT, "rests_on": [classical.id, vmax.id, overall.id]}
    if classical.verdict is Verdict.NOT_RUN:
        return _claim("gain_size_from_baseline", Verdict.NOT_RUN, ev)
    c = classical.evidence["classical"]
    deficit = 100 * (CLASSICAL_PAPER_PCT / 100 - c["k"] / c["n"])
    ev |= {
        "switch_samples": classical.evidence["switch_samples"],
        "classical": c,
        "median_gain_fig15": vmax.ours,
        "mean_gain_fig13": overall.ours,
        "paper_gain_vmax_pts": list(PAPER_GAIN_VMAX_PTS),
        "paper_gain_overall_pts": GAIN_OVERALL_PTS,
    }
    if classical.verdict is not Verdict.NO:
        return _claim("gain_size_from_baseline", Verdict.NA, ev, deficit, qualifier="premise")
    holds = c["k"] / c["n"] < WEAK_BASELINE_PCT / 100 and vmax.ours > GAIN_VMAX_AGREE_PTS[1]
    return _claim("gain_size_from_baseline", Verdict.YES if holds else Verdict.NO, ev, deficit)


# --------------------------------------------------------------------------- Fig. 11 statements


def best_switch(ds11: xr.Dataset) -> Claim:
    """Fig. 11: "the highest success rate comes with a switch in the first 10-20 samples": the best S per curve."""
    S_all = [int(v) for v in ds11["switch_samples"].values]
    best = []
    for v in (float(x) for x in ds11["vmax_deg_s"].values):
        for m in ("classical", "rals"):
            r = [cell_counts(ds11, m, vmax_deg_s=v, switch_samples=S)[0] for S in S_all]
            i = int(np.argmax(r))
            best.append({"method": m, "method_name": METHOD_NAMES[m], "vmax_deg_s": v, "S": S_all[i], "k": r[i]})
    ev = {"best_by_curve": best, "switch_samples": S_all, "paper_best_switch": list(PAPER_BEST_SWITCH)}
    return _claim("best_switch", Verdict.NONE, ev)


def rals_flat_until_20(ds11: xr.Dataset) -> Claim:
    """Fig. 11: "RALS's success is almost constant until the 20th sample": its range over S <= 20 per vmax.

    The 20 is :data:`FLAT_UNTIL_S`.
    """
    S_all = [int(v) for v in ds11["switch_samples"].values]
    ranges = []
    for v in (float(x) for x in ds11["vmax_deg_s"].values):
        r = [cell_counts(ds11, "rals", vmax_deg_s=v, switch_samples=S) for S in S_all if S <= FLAT_UNTIL_S]
        if r:
            rates = [100 * k / n for k, n in r]
            ranges.append({"vmax_deg_s": v, "min": min(rates), "max": max(rates), "n_switch": len(r)})
    verdict = Verdict.NONE if ranges else Verdict.NOT_RUN
    return _claim("rals_flat_until_20", verdict, {"ranges": ranges, "flat_until": FLAT_UNTIL_S})


# --------------------------------------------------------------------------- Fig. 4


def fig04_claims(fig4: Mapping) -> list[Claim]:
    """Fig. 4: one record per launch class of a :func:`rals_jax.experiments.reproduce.launch_class_shares` result."""
    n = int(fig4["n_launches"])
    out = []
    for name, c in fig4["classes"].items():
        r = rate(int(c["count"]), n)
        ev = {"launch_class": name, "n_launches": n, "paper_pct": None if c["paper"] is None else 100 * c["paper"]}
        ev |= {"count": r["k"], "share": r}
        out.append(_claim("fig04", Verdict.NONE, ev, r["rate"], r["low"], r["high"], suffix=name))
    return out


# --------------------------------------------------------------------------- model studies (Figs. 5-10)

_ALL, _POS, _VEL = 0, 1, 2  # the columns of a model study's MSE triple


def _spread(mse_seeds) -> dict:
    """``{"mean", "min", "max"}`` over the training seeds."""
    m = np.asarray(mse_seeds, np.float64)
    return {"mean": float(m.mean()), "min": float(m.min()), "max": float(m.max())}


def _trend_evidence(L: Sequence[int], mean: np.ndarray) -> dict:
    """First and last mean over L, how many steps fall, whether it falls overall (None: one L)."""
    steps = int(np.sum(np.diff(mean) < 0))
    falls = None if len(L) < 2 else bool(mean[-1] < mean[0])
    return {
        "L_first": L[0],
        "L_last": L[-1],
        "first": float(mean[0]),
        "last": float(mean[-1]),
        "steps_lower": steps,
        "n_steps": len(L) - 1,
        "falls": falls,
        "monotonic": bool(np.all(np.diff(mean) < 0)),
    }


def model_study_claims(studies: Mapping) -> list[Claim]:
    """The model-study records (Figs. 5-10 and the baselines), in the order of the summary's table.

    ``studies``: a :func:`rals_jax.experiments.reproduce.run_model_studies` result.
    """
    st, s = studies["settings"], studies["studies"]
    m1, m2 = s["memory_model1"], s["memory_model2"]
    L = [int(v) for v in m1["memory"]]
    t1 = np.asarray(m1["test"], np.float64)  # (n_L, seeds, 3)
    t2 = np.asarray(m2["test"], np.float64)
    tr1, va1 = np.asarray(m1["train"], np.float64), np.asarray(m1["val"], np.float64)
    h_rals, mem = int(st["hidden_rals"]), int(studies["memory_rals"])
    i_ref = L.index(mem) if mem in L else len(L) - 1
    return [
        *_fig05_claims(L, t1, tr1, va1),
        _fig06_claim(s["hidden_model1"], h_rals),
        _fig07_08_claim(s["copies_model1"], s["copies_model2"], float(st["snr_db"])),
        *_fig09_10_claims(L, t1, t2, i_ref, h_rals),
        _baselines_claim(s["baselines"], mem),
    ]


#: Model 1's linear outputs (one net, all 6): the rank its hidden width H limits.
_MODEL1_OUTPUTS = HEADS["model1"][0][1] - HEADS["model1"][0][0]


def _fig05_claims(L: list[int], t1: np.ndarray, tr1: np.ndarray, va1: np.ndarray) -> list[Claim]:
    """Fig. 5 (Model 1, test / train / validation MSE (n_L, seeds, 3)): the MSE falls with L; no over-fitting."""
    out = []
    # Fig. 5: Model 1's MSE falls with L.
    ev = _trend_evidence(L, t1[..., _ALL].mean(1)) | {
        "by_L": [{"L": x} | _spread(t1[i, :, _ALL]) for i, x in enumerate(L)]
    }
    if ev["falls"] is None:
        verdict, q = Verdict.NA, "one_L"
    elif ev["falls"]:
        verdict, q = Verdict.YES, (None if ev["monotonic"] else "not_monotonic")
    else:
        verdict, q = Verdict.NO, None
    last = _spread(t1[-1, :, _ALL])
    out.append(_claim("fig05_mse_falls_with_L", verdict, ev, last["mean"], last["min"], last["max"], q))

    # Fig. 5: train, validation and test close.
    train = tr1[..., _ALL].mean(1)
    gap_t = np.abs(t1[..., _ALL].mean(1) - train) / train
    gap_v = np.abs(va1[..., _ALL].mean(1) - train) / train
    worst = float(max(gap_t.max(), gap_v.max()))
    ev = {"test_gap_pct": 100 * gap_t.max(), "val_gap_pct": 100 * gap_v.max(), "max_gap": OVERFIT_GAP}
    ev |= {"L": L, "test_gap": gap_t, "val_gap": gap_v}
    verdict, q = (Verdict.YES, None) if worst <= OVERFIT_GAP else (Verdict.NO, "over_fitting")
    out.append(_claim("fig05_no_overfitting", verdict, ev, 100 * worst, qualifier=q))
    return out


def _fig06_claim(hid: Mapping, h_rals: int) -> Claim:
    """Fig. 6 (Model 1's MSE vs H): H = ``h_rals`` is a trade-off; the error hardly improves beyond it."""
    H = [int(v) for v in hid["hidden"]]
    th = np.asarray(hid["test"], np.float64)[..., _ALL]  # (n_H, seeds)
    mh = th.mean(1)
    best = int(np.argmin(mh))
    knee = H[int(np.argmax(mh <= KNEE_FACTOR * mh.min()))]
    n_out1 = _MODEL1_OUTPUTS
    ev = {"h_rals": h_rals, "H": H, "H_best": H[best], "best": _spread(th[best]), "knee": knee}
    ev |= {"knee_factor": KNEE_FACTOR, "by_H": [{"H": h} | _spread(th[i]) for i, h in enumerate(H)]}
    ev |= {"paper_hidden_range": list(PAPER_HIDDEN_RANGE), "model1_outputs": n_out1}
    # The rank limit (six linear outputs on H hidden units span at most H dimensions) explains the knee
    # only where the knee is at the number of outputs.
    ev |= {"rank_knee": knee if knee == n_out1 else None}
    if h_rals in H:
        i5 = H.index(h_rals)
        ratio = mh[i5] / mh[best]
        ev |= {"at_h_rals": _spread(th[i5]), "ratio": ratio}
        if len(H) == 1:
            verdict, q = Verdict.NA, "one_H"
        elif ratio <= KNEE_FACTOR:
            verdict, q = Verdict.YES, None
        else:
            verdict, q = Verdict.NO, "past_knee"
        return _claim("fig06_h5_tradeoff", verdict, ev, ratio, qualifier=q)
    return _claim("fig06_h5_tradeoff", Verdict.NOT_RUN, ev)


def _fig07_08_claim(c1: Mapping, c2: Mapping, snr_db: float) -> Claim:
    """Figs. 7, 8 (noisy copies): velocity much more affected by the noise than position, mostly x and z (Model 1)."""
    sd1, sd2 = np.asarray(c1["std"], np.float64), np.asarray(c2["std"], np.float64)
    more = bool(np.all(sd1[3:] > sd1[:3]))
    xz = int(np.argmin(sd1[3:])) == 1  # y is the least affected velocity axis, i.e. x and z the most
    ev = {"snr_db": snr_db, "n_copies": int(np.shape(c1["pred"])[0]), "velocity_more": more}
    ev |= {"x_and_z_most": xz, "model1_std": sd1, "model2_std": sd2}
    # The sds in mm and mm/s, as the table quotes them (std is in m and m/s).
    for k, sd in (("model1", sd1), ("model2", sd2)):
        ev |= {f"{k}_position_sd_mm": [1000 * v for v in sd[:3]], f"{k}_velocity_sd_mm_s": [1000 * v for v in sd[3:]]}
    verdict, q = (
        (Verdict.YES, None) if more and xz else ((Verdict.PARTLY, "not_x_and_z") if more else (Verdict.NO, None))
    )
    return _claim("fig07_08_velocity_noise", verdict, ev, qualifier=q)


def _below(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per L: every seed of ``a`` (n_L, seeds) below every seed of ``b``."""
    return a.max(1) < b.min(1)


def _fig09_10_claims(L: list[int], t1: np.ndarray, t2: np.ndarray, i_ref: int, h_rals: int) -> list[Claim]:
    """Figs. 9, 10 (Model 2 vs Model 1 test MSE (n_L, seeds, 3)): below Model 1; position falls with L, velocity not."""
    out = []
    n_L, n_out1 = len(L), _MODEL1_OUTPUTS
    # Figs. 9, 10: Model 2's position and velocity MSE below Model 1's overall MSE (every seed below every seed).
    pos_all, vel_all = _below(t2[..., _POS], t1[..., _ALL]), _below(t2[..., _VEL], t1[..., _ALL])
    misses = [
        {"output": what, "L": [x for x, ok in zip(L, ok_L, strict=True) if not ok]}
        for what, ok_L in (("position", pos_all), ("velocity", vel_all))
        if not ok_L.all()
    ]
    ev = {"n_L": n_L, "position_below": int(pos_all.sum()), "velocity_below": int(vel_all.sum()), "L_ref": L[i_ref]}
    ev |= {"position_ref": _spread(t2[i_ref, :, _POS]), "velocity_ref": _spread(t2[i_ref, :, _VEL])}
    ev |= {"model1_ref": _spread(t1[i_ref, :, _ALL]), "misses": misses, "n_pairs": 2 * n_L}
    ev |= {"model1_velocity_ref": _spread(t1[i_ref, :, _VEL]), "h_rals": h_rals}
    ev |= {"model2_outputs_per_net": [b - a for a, b in HEADS["model2"]], "model1_outputs": n_out1}
    # Velocity lower at every L but position not: where the rank argument (fewer outputs per net) fits.
    ev |= {"velocity_only": True if (vel_all.all() and not pos_all.all()) else None}
    verdict, q = (Verdict.YES, None) if not misses else (Verdict.NO, "misses")
    out.append(_claim("fig09_10_model2_below_model1", verdict, ev, int(pos_all.sum() + vel_all.sum()), qualifier=q))
    pos_own, vel_own = _below(t2[..., _POS], t1[..., _POS]), _below(t2[..., _VEL], t1[..., _VEL])
    ev = {"n_L": n_L, "position_below": int(pos_own.sum()), "velocity_below": int(vel_own.sum()), "L_ref": L[i_ref]}
    ev |= {"model1_position_ref": _spread(t1[i_ref, :, _POS]), "model1_velocity_ref": _spread(t1[i_ref, :, _VEL])}
    ev |= {"n_pairs": 2 * n_L}
    out.append(_claim("model2_below_model1_own_outputs", Verdict.NONE, ev, int(pos_own.sum() + vel_own.sum())))

    # Figs. 9, 10: Model 2's position MSE falls with L, its velocity MSE does not.
    for kind, col in (("fig09_position_falls_with_L", _POS), ("fig10_velocity_flat_in_L", _VEL)):
        ev = _trend_evidence(L, t2[..., col].mean(1))
        last = _spread(t2[-1, :, col])
        if ev["falls"] is None:
            verdict, q = Verdict.NA, "one_L"
        elif col == _POS:
            verdict, q = (Verdict.YES, None) if ev["falls"] else (Verdict.NO, None)
        else:
            verdict, q = (Verdict.NO, "falls_too") if ev["falls"] else (Verdict.YES, None)
        out.append(_claim(kind, verdict, ev, last["mean"], last["min"], last["max"], q))
    return out


def _baselines_claim(b: Mapping, mem: int) -> Claim:
    """The MLP next to simple baselines at L = ``mem`` (not in the paper)."""
    mlp, ridge, mean = (np.asarray(b[k], np.float64) for k in ("mlp_best_val", "ridge", "mean"))
    ev = {
        "L": mem,
        "mlp_best_val": mlp,
        "ridge": ridge,
        "mean": mean,
        "ridge_over_mlp_velocity": ridge[_VEL] / mlp[_VEL],
    }
    return _claim("baselines", Verdict.NONE, ev, ridge[_VEL] / mlp[_VEL])


# --------------------------------------------------------------------------- all records


def build_claims(
    results: Mapping[str, xr.Dataset], fig4: Mapping | None, config: Config, model_studies: Mapping | None = None
) -> list[Claim]:
    """Every record of a reproduce run, from its saved data.

    Args:
      results: slice name (:data:`SLICES`, and optionally ``"fig15_oracle"``) -> grid result Dataset.
      fig4: the Fig. 4 shares (``fig04.json``), or None.
      config: the configuration of the grids (its dt, throw and memory lengths).
      model_studies: the model studies (``model_studies.json``), or None.

    Returns:
      the headline, explanation and Fig. 11 records, then Fig. 4's and the model studies' where given.
    """
    ds11, ds13, ds15 = (results[k] for k in SLICES)
    vmax, overall = gain_over_vmax(ds15), gain_overall(results)
    classical = classical_at_switch(ds15, ds11, results.get("fig15_oracle"), config)
    claims = [rals_beats_classical(results), rals_above_90(ds13), classical_about_80(ds13), vmax, overall]
    claims += [classical, rals_limited_by_reach(classical), gain_size_from_baseline(classical, vmax, overall)]
    claims += [best_switch(ds11), rals_flat_until_20(ds11)]
    if fig4 is not None:
        claims += fig04_claims(fig4)
    if model_studies is not None:
        claims += model_study_claims(model_studies)
    return claims


# --------------------------------------------------------------------------- the words

#: kind -> (section, figure, statement, paper, unit); templates filled from the evidence.
CLAIM_TEXT = {
    "rals_beats_classical": (
        "headline",
        "{figures}",
        "RALS beats the classical method everywhere ({figures})",
        "everywhere",
        "points",
    ),
    "rals_above_90": (
        "headline",
        "Fig. 13b",
        "RALS at {vmax_deg_s:g} deg/s, S = {switch_samples:list}, {band_db[0]:g}-{band_db[1]:g} dB (Fig. 13b)",
        "above {floor_pct:g} %",
        "%",
    ),
    "classical_about_80": (
        "headline",
        "Fig. 13b",
        "classical at {vmax_deg_s:g} deg/s, S = {switch_samples:list}, high SNR (Fig. 13b)",
        "about {paper_pct:g} %, only at high SNR",
        "%",
    ),
    "gain_over_vmax": (
        "headline",
        "Fig. 15",
        "RALS gain over the vmax range {vmax_low:g}-{vmax_high:g} deg/s (Fig. 15)",
        "about +{paper_pts[0]:g} to +{paper_pts[1]:g} points",
        "points",
    ),
    "gain_overall": (
        "headline",
        "Fig. 13",
        "RALS gain overall (Fig. 13: average leverage)",
        "up to / about +{paper_pts:g} points",
        "points",
    ),
    "classical_at_switch": (
        "explanation",
        "Figs. 13b, 15",
        "the classical method at {vmax_deg_s:g} deg/s, {snr_db:g} dB, S = {switch_samples} (Fig. 15 data)",
        "about {paper_pct:g} %",
        "%",
    ),
    "rals_limited_by_reach": (
        "explanation",
        "Figs. 13b, 15",
        "RALS's shortfall at {vmax_deg_s:g} deg/s comes from reaching the ball in time, not from its predictions: "
        "within {max_gap_pts:g} points of the oracle (not in the paper)",
        "above {floor_pct:g} %",
        "points from the oracle",
    ),
    "gain_size_from_baseline": (
        "explanation",
        "Figs. 13, 15",
        "our gains are larger than the paper's because our classical baseline is weaker (not in the paper)",
        "—",
        "points below the paper's classical rate",
    ),
    "best_switch": (
        "fig11",
        "Fig. 11",
        "the highest success rate comes with a switch in the first {paper_best_switch[0]}-{paper_best_switch[1]} "
        "flight samples",
        "S = {paper_best_switch[0]}-{paper_best_switch[1]}",
        "",
    ),
    "rals_flat_until_20": (
        "fig11",
        "Fig. 11",
        "RALS's success is almost constant until the {flat_until}th sample",
        "almost constant",
        "",
    ),
    "fig04": ("fig04", "Fig. 4", "{launch_class}", "{paper_pct:.1f} %", "%"),
    "fig05_mse_falls_with_L": (
        "model_studies",
        "Fig. 5",
        "Model 1's MSE decreases as L grows (Fig. 5)",
        "decreases",
        "all-6 test MSE at the largest L",
    ),
    "fig05_no_overfitting": (
        "model_studies",
        "Fig. 5",
        "train, validation and test curves close, no over-fitting (Fig. 5)",
        "close",
        "% largest relative difference from train",
    ),
    "fig06_h5_tradeoff": (
        "model_studies",
        "Fig. 6",
        "H = {h_rals} is a trade-off: the error hardly improves beyond it (Fig. 6, H in [{paper_hidden_range[0]}, "
        "{paper_hidden_range[1]}])",
        "H = {h_rals}",
        "× the best test MSE",
    ),
    "fig07_08_velocity_noise": (
        "model_studies",
        "Figs. 7, 8",
        "velocity predictions much more affected by noise than position, particularly x and z (Figs. 7, 8; "
        "{snr_db:g} dB uniform noise)",
        "velocity ≫ position, x and z",
        "",
    ),
    "fig09_10_model2_below_model1": (
        "model_studies",
        "Figs. 5, 9, 10",
        "Model 2's position and velocity MSE significantly lower than Model 1's overall error (Figs. 9, 10 vs Fig. 5)",
        "lower at every L",
        "of {n_pairs} (L, output) pairs",
    ),
    "model2_below_model1_own_outputs": (
        "model_studies",
        "Figs. 5, 9, 10",
        "the same against Model 1's own position / velocity outputs (not in the paper: m² with m², (m/s)² with (m/s)²)",
        "—",
        "of {n_pairs} (L, output) pairs",
    ),
    "fig09_position_falls_with_L": (
        "model_studies",
        "Fig. 9",
        "Model 2's position MSE decreases as L grows (Fig. 9)",
        "decreases",
        "m² test MSE at the largest L",
    ),
    "fig10_velocity_flat_in_L": (
        "model_studies",
        "Fig. 10",
        "Model 2's velocity MSE does not decrease with L (Fig. 10)",
        "does not decrease",
        "(m/s)² test MSE at the largest L",
    ),
    "baselines": (
        "model_studies",
        "—",
        "the net beats simple predictors on the same test split (not in the paper; L = {L})",
        "—",
        "× the MLP's velocity MSE (ridge)",
    ),
}

_TREND = (
    "{first:.3g} at L = {L_first} to {last:.3g} at L = {L_last}; lower than the previous L at {steps_lower} of "
    "{n_steps} steps"
)
_ONE_L = "{first:.3g} at L = {L_first} (one L only: no trend)"

#: kind -> the "ours" column: a template, or {verdict value: template} with "*" for the others. A record
#: that was not run shows "—" unless it has its own "not run" template.
OURS = {
    "rals_beats_classical": (
        "RALS higher in {higher} of {n_cells} cells of {slices:list}, equal in {equal}, lower in {lower} "
        "({significantly_lower} significantly); smallest gain {worst[gain]:+.1f} points [{worst[low]:+.1f}, "
        "{worst[high]:+.1f}] at {worst:where} ({worst[slice]})"
    ),
    "rals_above_90": (
        "lowest {lowest:pct} at {lowest[snr_db]:g} dB, highest {highest:pct} at {highest[snr_db]:g} dB; above "
        "{floor_pct:g} % at {above} of {n_snrs} SNRs in {band_low_db:g}-{band_high_db:g} dB"
    ),
    "classical_about_80": "{at_high_snr:pct} at {at_high_snr[snr_db]:g} dB; best {best:pct} at {best[snr_db]:g} dB",
    "gain_over_vmax": (
        "{smallest:gain} points at {smallest[vmax_deg_s]:g} deg/s to {largest:gain} at {largest[vmax_deg_s]:g} "
        "deg/s; median {median:+.1f}"
    ),
    "gain_overall": (
        "mean {mean_fig13:+.1f} points over the {n_cells} cells of Fig. 13; largest {largest:gain} at "
        "{largest:where} ({largest[slice]})"
    ),
    "classical_at_switch": "{classical:pct}",
    "rals_limited_by_reach": "{gap_pts:.1f} points from the oracle",
    "gain_size_from_baseline": "{ours:.0f} points below the paper's classical rate",
    "best_switch": "{best_by_curve}",
    "rals_flat_until_20": "{ranges}",
    "fig04": "{share:pct}",
    "fig05_mse_falls_with_L": {"n/a": _ONE_L + " ({by_L})", "*": "test MSE (all 6) from " + _TREND + " ({by_L})"},
    "fig05_no_overfitting": (
        "largest relative difference from train over L: test {test_gap_pct:.1f} %, validation {val_gap_pct:.1f} %"
    ),
    "fig06_h5_tradeoff": {
        "not run": "best {best:mse} at H = {H_best} (H = {h_rals} not run)",
        "*": (
            "test MSE (all 6) {at_h_rals:mse} at H = {h_rals}; best {best:mse} at H = {H_best} (H = {h_rals} is "
            "{ratio:.1f} × the best); smallest H within {knee_factor:g} × of the best: {knee}"
        ),
    },
    "fig07_08_velocity_noise": (
        "Model 1, sd over {n_copies} noisy copies: position (x, y, z) {model1_position_sd_mm:list3g} mm, "
        "velocity {model1_velocity_sd_mm_s:list3g} mm/s (Model 2: position (x, y, z) "
        "{model2_position_sd_mm:list3g} mm, velocity {model2_velocity_sd_mm_s:list3g} mm/s)"
    ),
    "fig09_10_model2_below_model1": (
        "every seed below every seed of Model 1 (all 6) at {position_below} of {n_L} L (position) and "
        "{velocity_below} of {n_L} (velocity); at L = {L_ref}: position {position_ref:mse} m², velocity "
        "{velocity_ref:mse} (m/s)², Model 1 all 6 {model1_ref:mse}"
    ),
    "model2_below_model1_own_outputs": (
        "Model 2 lower for every seed at {position_below} of {n_L} L (position) and {velocity_below} of {n_L} "
        "(velocity); at L = {L_ref} Model 1: position {model1_position_ref:mse} m², velocity "
        "{model1_velocity_ref:mse} (m/s)²"
    ),
    "fig09_position_falls_with_L": {"n/a": _ONE_L, "*": "position test MSE from " + _TREND},
    "fig10_velocity_flat_in_L": {"n/a": _ONE_L, "*": "velocity test MSE from " + _TREND},
    "baselines": (
        "Model 2 MLP (best-validation seed) position {mlp_best_val[1]:.3g} m², velocity {mlp_best_val[2]:.3g} "
        "(m/s)²; ridge regression on the same features {ridge[1]:.3g} m², {ridge[2]:.3g} (m/s)² (velocity: "
        "ridge's MSE {ridge_over_mlp_velocity:.2g} × the MLP's); predicting the training mean {mean[1]:.3g} m², "
        "{mean[2]:.3g} (m/s)²"
    ),
}

#: Qualifier templates (the keys the builders pick), filled from the evidence.
QUALIFIERS = {
    "no_significant_loss": "no cell significantly worse",
    "points_below": "{below_highest_pts:.1f} to {below_lowest_pts:.1f} points below",
    "see_below": "see below",
    "not_monotonic": "not monotonically",
    "one_L": "one L",
    "one_H": "one H",
    "over_fitting": "over-fitting",
    "past_knee": "the error keeps falling past H = {h_rals}, to H = {knee}",
    "not_x_and_z": "velocity more, but not mostly x and z",
    "misses": "{misses}",
    "falls_too": "it falls too",
    "premise": "the classical method agrees with the paper here",
}

#: Evidence fields that are lists of dicts: each item's template and the separator between items.
ITEMS = {
    "by_L": ("L = {L}: {mean:.3g} [{min:.3g}, {max:.3g}]", "; "),
    "misses": ("{output} not at L = {L:list}", "; "),
    "best_by_curve": ("{method_name} {vmax_deg_s:g} deg/s: S = {S}", "; "),
    "ranges": ("{vmax_deg_s:g} deg/s: {min:.1f}-{max:.1f} %", "; "),
}

#: kind -> {verdict value: paragraph as a list of parts}; a part whose fields are None is left out, and a
#: verdict without a template prints no paragraph.
PROSE = {
    "classical_at_switch": {
        "yes": [
            "**The classical method at S = {switch_samples}.** We measure {classical:pct} at {vmax_deg_s:g} deg/s, "
            "{classical[snr_db]:g} dB, in line with the paper's about {paper_pct:g} %."
        ],
        "no": [
            "**The classical method at S = {switch_samples}.** The paper reports about {paper_pct:g} % for the "
            "classical method at {vmax_deg_s:g} deg/s and S = {switch_samples} (high SNR). We measure "
            "{classical:pct} at {classical[snr_db]:g} dB (RALS: {rals:pct}).",
            " Starting at the first flight samples instead (S = {classical_first_switch[switch_samples]}, Fig. 11 "
            "data, {classical_first_switch[vmax_deg_s]:g} deg/s, {classical_first_switch[snr_db]:g} dB) it catches "
            "{classical_first_switch:pct}.",
            " In this geometry an arm that starts moving only after S = {switch_samples} flight samples "
            "({switch_after_s:.2f} s after release) at {vmax_deg_s:g} deg/s can reach a point of the true ball path "
            "in time for only {ceiling_late:pct} of these launches: the ceiling for *any* policy that starts then "
            "(rals_jax.any_policy_ceiling: every joint at up to {vmax_deg_s:g} deg/s from q0, within the joint "
            "limits, to a point of the true path), so the paper's ≈ {paper_pct:g} % cannot be reproduced under its "
            "own stated setup; its numbers fit an arm that starts near the release instant. Starting "
            "{lead_s:.2f} s *before* release, as RALS does, lifts the ceiling to {ceiling_early:pct}, in line with "
            "the paper's RALS figures.",
            " The oracle (RALS's early start with the true release state) catches {oracle:pct} at "
            "{oracle[vmax_deg_s]:g} deg/s.",
            " We did not bend the physics toward the paper.",
        ],
    },
    "rals_limited_by_reach": {
        "yes": [
            "**RALS just below {floor_pct:g} % at {vmax_deg_s:g} deg/s.** RALS is within {gap_pts:.1f} points of "
            "the oracle there (perfect knowledge of the release state, the same early start): reaching the ball in "
            "time, not the net's predictions, keeps it below the paper's > {floor_pct:g} % in this geometry."
        ]
    },
    "gain_size_from_baseline": {
        "yes": [
            "**The size of the gain.** With a classical baseline {ours:.0f} points below the paper's at S = "
            "{switch_samples}, our RALS gains are larger than the paper's: a median of {median_gain_fig15:+.1f} "
            "points over the vmax range of Fig. 15 against its +{paper_gain_vmax_pts[0]:g} to "
            "+{paper_gain_vmax_pts[1]:g}, and {mean_gain_fig13:+.1f} on average over Fig. 13 against its "
            "+{paper_gain_overall_pts:g}."
        ]
    },
    "fig06_h5_tradeoff": {
        "no": [
            "**Fig. 6: H = {h_rals} is not where the error levels off.** The test MSE (all 6) is {at_h_rals:mse} "
            "at H = {h_rals} against the best {best:mse} at H = {H_best} ({ratio:.1f} × the best); the smallest "
            "H within {knee_factor:g} × of the best is {knee}.",
            " That knee is the number of Model 1's linear outputs, {rank_knee}: with H < {rank_knee} hidden units "
            "its {rank_knee} predictions are confined to an H-dimensional affine subspace, while the "
            "{rank_knee} release-state numbers vary independently. The paper's curve may look flatter because "
            "its MSE is on scaled targets, but the rank limit holds in any units.",
        ]
    },
    "fig09_10_model2_below_model1": {
        "no": [
            "**Figs. 9, 10: Model 2 below Model 1, not at every L.** Not below for every seed: {qualifier}.",
            " Model 2's velocity MSE is below Model 1's overall MSE at every L (at L = {L_ref}: {velocity_ref:mse} "
            "(m/s)² against Model 1's own velocity output {model1_velocity_ref:mse}), its position MSE is not: "
            "what the rank argument of Fig. 6 predicts{velocity_only:blank}: Model 2's velocity net has "
            "H = {h_rals} hidden units for {model2_outputs_per_net[1]} outputs, where Model 1 has {h_rals} for "
            "{model1_outputs}.",
        ]
    },
    "fig10_velocity_flat_in_L": {
        "no": [
            "**Fig. 10: velocity.** Unlike the paper's Fig. 10, Model 2's velocity MSE falls with L too, from "
            "{first:.3g} (m/s)² at L = {L_first} to {last:.3g} at L = {L_last}: in our synthetic throws the "
            "hand's path is a smooth warp that later samples pin down ever better."
        ]
    },
    "best_switch": {"none": ["Paper: {statement}. Ours, the S of the highest success: {best_by_curve}."]},
    "rals_flat_until_20": {
        "none": ["Paper: {statement}. Ours, the range of RALS's success over S ≤ {flat_until}: {ranges}."]
    },
}


class _Formatter(string.Formatter):
    """``str.format`` with the summary's number formats as format specs.

    ``pct``: a rate dict as '87.3 % [85.1, 89.2]'; ``gain``: a gain dict as
    '+7.6 [+6.0, +9.2]'; ``where``: a cell's coordinates as '40 dB, 180 deg/s,
    S = 1'; ``mse``: a seed spread as '0.0226 [0.0219, 0.0235]'; ``list3g``: a
    list of numbers as '11.2, 2.26, 2.15'; ``list``: a list as '5, 10'; ``blank``: nothing (a field used only
    so that a None value leaves its template part out).
    """

    def format_field(self, value: Any, format_spec: str) -> str:
        if format_spec == "pct":
            return f"{value['rate']:.1f} % [{value['low']:.1f}, {value['high']:.1f}]"
        if format_spec == "gain":
            return f"{value['gain']:+.1f} [{value['low']:+.1f}, {value['high']:+.1f}]"
        if format_spec == "where":
            return f"{value['snr_db']:g} dB, {value['vmax_deg_s']:g} deg/s, S = {value['switch_samples']}"
        if format_spec == "mse":
            return f"{value['mean']:.3g} [{value['min']:.3g}, {value['max']:.3g}]"
        if format_spec == "list3g":
            return ", ".join(f"{v:.3g}" for v in value)
        if format_spec == "list":
            return ", ".join(str(v) for v in value)
        if format_spec == "blank":  # a flag: prints nothing, but a None value leaves its part out
            return ""
        return super().format_field(value, format_spec)


_FMT = _Formatter()


def _fields(template: str) -> set[str]:
    """The top-level field names a template uses ('worst' of '{worst[gain]:+.1f}')."""
    names = set()
    for _, name, _, _ in _FMT.parse(template):
        if name:
            names.add(name.split("[", 1)[0].split(".", 1)[0])
    return names


def _fill(template: str, fields: Mapping) -> str | None:
    """``template`` filled from ``fields``; None when a field it uses is None (missing ones raise KeyError)."""
    values = {}
    for name in _fields(template):
        v = fields[name]
        if v is None:
            return None
        if name in ITEMS and isinstance(v, list):
            item, sep = ITEMS[name]
            v = sep.join(_FMT.format(item, **x) for x in v)
        values[name] = v
    return _FMT.format(template, **values)


def _record_fields(claim: Claim) -> dict:
    """A record's evidence and its own fields, what its templates may use."""
    own = {k: getattr(claim, k) for k in ("statement", "paper", "ours", "low", "high", "unit", "qualifier")}
    return dict(claim.evidence) | own


def _kind(claim: Claim) -> str:
    return "fig04" if claim.section == "fig04" else claim.id


def ours_text(claim: Claim) -> str:
    """The "ours" column of a record (:data:`OURS`)."""
    t = OURS[_kind(claim)]
    not_run = claim.verdict is Verdict.NOT_RUN
    if isinstance(t, Mapping):
        t = t.get(claim.verdict.value) or (None if not_run else t["*"])
    elif not_run:
        t = None
    return "—" if t is None else (_fill(t, _record_fields(claim)) or "—")


def verdict_text(claim: Claim) -> str:
    """The "agrees?" column of a record: its verdict and qualifier (:data:`VERDICT_TEXT`)."""
    bare, with_q = VERDICT_TEXT[claim.verdict]
    return with_q.format(q=claim.qualifier) if claim.qualifier else bare


def render_table(
    claims: Iterable[Claim], header: Sequence[str] = ("claim", "paper", "ours", "agrees?"), verdicts: bool = True
) -> list[str]:
    """The markdown table of ``claims``, one row per record: statement, paper, ours (and the verdict).

    Args:
      claims: the records, in row order.
      header: the column titles (three when ``verdicts`` is False).
      verdicts: add the "agrees?" column.

    Returns:
      the table's lines.
    """
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for c in claims:
        cols = [c.statement, c.paper, ours_text(c)] + ([verdict_text(c)] if verdicts else [])
        lines.append("| " + " | ".join(cols) + " |")
    return lines


def render_paragraphs(claims: Iterable[Claim]) -> list[str]:
    """The paragraphs of ``claims`` (:data:`PROSE`) whose verdict has one, in order."""
    out = []
    for c in claims:
        parts = PROSE.get(_kind(c), {}).get(c.verdict.value)
        if parts:
            fields = _record_fields(c)
            out.append("".join(p for p in (_fill(t, fields) for t in parts) if p is not None))
    return out


def by_id(claims: Iterable[Claim]) -> dict[str, Claim]:
    """The records keyed by id."""
    return {c.id: c for c in claims}


def in_section(claims: Iterable[Claim], section: str) -> list[Claim]:
    """The records of one ``section``, in order."""
    return [c for c in claims if c.section == section]


__all__ = [
    "ceiling_rates",
    "CLAIMS_JSON",
    "Claim",
    "Verdict",
    "build_claims",
    "by_id",
    "cell_counts",
    "cell_gains",
    "fig04_claims",
    "in_section",
    "load_claims",
    "model_study_claims",
    "ours_text",
    "paired_gain",
    "rate",
    "render_paragraphs",
    "render_table",
    "verdict_text",
    "write_claims",
]
