"""``rals_jax.experiments.claims``: the paper-vs-ours records, built from small synthetic grid results with known rates.

Every Dataset here has the variables and dims of :func:`rals_jax.evaluate_grid`'s
output; a cell catches its first ``k`` launches, so its rate is known, and the
expected numbers (rates, Wilson intervals, paired gains, medians, seed spreads)
are recomputed in the test with numpy, not with the module's own helpers.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from rals_jax.config import paper
from rals_jax.engine.results import wilson_interval
from rals_jax.experiments import claims as C
from rals_jax.experiments.claims import Claim, Verdict

DIMS = ("method_name", "snr_db", "vmax_deg_s", "switch_samples", "launch")
N = 100  # launches per cell


def grid_ds(methods, snr, vmax, S, k, n=N, seed=0):
    """A grid result whose cell (m, snr, vmax, S) catches its first ``k(m, snr, vmax, S)`` launches."""
    import xarray as xr

    from rals_jax.sim.outcome import CAUSES, OUTCOME_VARS

    shape = (len(methods), len(snr), len(vmax), len(S), n)
    caught = np.zeros(shape, bool)
    for i, j, l, s in np.ndindex(*shape[:-1]):
        kk = k(methods[i], snr[j], vmax[l], S[s])
        assert 0 <= kk <= n, f"a cell cannot catch {kk} of {n} launches"
        caught[i, j, l, s, :kk] = True
    data = {"caught": (DIMS, caught), "cause": (DIMS, np.where(caught, 0, CAUSES.index("no_time")).astype(np.int8))}
    for v in OUTCOME_VARS:
        if v not in data:
            data[v] = (DIMS, np.zeros(shape, bool if v == "has_target" else np.float32))
    rng = np.random.default_rng(seed)
    data |= {"p0": (("launch", "xyz"), rng.uniform(size=(n, 3)).astype(np.float32))}
    data |= {"v0": (("launch", "xyz"), rng.uniform(size=(n, 3)).astype(np.float32))}
    data |= {"t_ground": (("launch",), np.ones(n, np.float32))}
    coords = {"method_name": list(methods), "snr_db": [float(x) for x in snr], "vmax_deg_s": [float(x) for x in vmax]}
    coords |= {"switch_samples": [int(x) for x in S], "launch": np.arange(n), "xyz": ["x", "y", "z"]}
    return xr.Dataset(data, coords=coords, attrs={"seed": seed, "models": "synthetic"})


# Known counts (of N) per cell: classical falls with S and rises with vmax; RALS is flatter and higher.
def k_classical(snr, vmax, S):
    return {90.0: 30, 135.0: 52, 180.0: 66, 45.0: 10, 225.0: 77}[vmax] + (20 - S) // 2 + (1 if snr == 60.0 else 0)


def k_rals(snr, vmax, S):
    return {90.0: 60, 135.0: 88, 180.0: 94, 45.0: 26, 225.0: 95}[vmax] - (1 if snr == 50.0 else 0) - S // 20


def k_oracle(snr, vmax, S):
    return k_rals(snr, vmax, S) + 1


def counts(m, snr, vmax, S):
    return {"classical": k_classical, "rals": k_rals, "oracle": k_oracle}[m](snr, vmax, S)


AXES = {
    "fig11_12": ((40.0,), (90.0, 135.0, 180.0), (1, 14, 27, 40)),
    "fig13_14": ((30.0, 40.0, 50.0, 60.0), (90.0, 135.0), (20,)),
    "fig15": ((40.0,), (45.0, 135.0, 225.0), (20,)),
}


def results(k=counts, oracle=True, axes=AXES):
    out = {name: grid_ds(("classical", "rals"), *ax, k) for name, ax in axes.items()}
    if oracle:
        out["fig15_oracle"] = grid_ds(("oracle",), *axes["fig15"], k)
    return out


def pct_interval(k, n=N):
    lo, hi = wilson_interval(k, n)
    return 100 * k / n, 100 * float(lo), 100 * float(hi)


def paired(ka, kb, n=N):
    """Gain (points) and paired 95 % interval of 'first ka' against 'first kb' launches, written out."""
    a, b = np.arange(n) < ka, np.arange(n) < kb
    d = a.astype(float) - b.astype(float)
    half = 1.96 * np.std(d, ddof=1) / math.sqrt(n)
    return 100 * d.mean(), 100 * (d.mean() - half), 100 * (d.mean() + half)


def all_cells(axes=AXES, k=counts):
    return [(name, s, v, S) for name, (snrs, vms, Ss) in axes.items() for s in snrs for v in vms for S in Ss]


# --------------------------------------------------------------------------- headline records


def test_rals_beats_classical_from_known_counts():
    c = C.rals_beats_classical(results())
    cells = all_cells()
    gains = {cell: 100 * (k_rals(*cell[1:]) - k_classical(*cell[1:])) / N for cell in cells}
    worst = min(cells, key=lambda x: gains[x])
    assert c.evidence["n_cells"] == len(cells) == 12 + 8 + 3
    assert c.evidence["higher"] == sum(g > 0 for g in gains.values()) == len(cells)
    assert (c.evidence["lower"], c.evidence["significantly_lower"]) == (0, 0)
    np.testing.assert_allclose([c.ours, c.low, c.high], paired(k_rals(*worst[1:]), k_classical(*worst[1:])))
    w = c.evidence["worst"]
    assert (w["slice"], w["snr_db"], w["vmax_deg_s"], w["switch_samples"]) == worst
    assert (c.verdict, c.unit, c.section) == (Verdict.YES, "points", "headline")


def test_rals_beats_classical_verdicts():
    # One cell a launch worse: lower but not significantly -> mostly; 30 launches worse -> no.
    def k(delta):
        return lambda m, s, v, S: counts(m, s, v, S) if (m, v) != ("rals", 225.0) else k_classical(s, v, S) - delta

    mostly, no = C.rals_beats_classical(results(k(1))), C.rals_beats_classical(results(k(30)))
    assert (mostly.verdict, mostly.qualifier) == (Verdict.MOSTLY, "no cell significantly worse")
    assert (mostly.evidence["lower"], mostly.evidence["significantly_lower"]) == (1, 0)
    assert no.verdict is Verdict.NO and no.evidence["significantly_lower"] == 1
    np.testing.assert_allclose([no.ours, no.low, no.high], paired(77 - 30, 77))


def test_rals_above_90_lowest_cell_and_interval():
    c = C.rals_above_90(results()["fig13_14"])
    band = [40.0, 50.0]  # the SNRs of the grid in 36-50 dB
    ks = {s: k_rals(s, 135.0, 20) for s in band}
    lo_snr = min(band, key=ks.get)
    assert lo_snr == 50.0 and c.evidence["lowest"]["snr_db"] == 50.0 and c.evidence["highest"]["snr_db"] == 40.0
    np.testing.assert_allclose([c.ours, c.low, c.high], pct_interval(ks[lo_snr]))
    assert (c.evidence["above"], c.evidence["n_snrs"]) == (0, 2)
    # 86 of 100: below 90 %, but the Wilson interval reaches it.
    assert ks[lo_snr] == 86 and float(wilson_interval(86, N)[1]) >= 0.9 and c.verdict is Verdict.WITHIN


@pytest.mark.parametrize("k, n", [(950, 1000), (893, 1000), (850, 1000), (700, 1000)])
def test_rals_above_90_verdicts(k, n):
    # RALS catches k of n at 50 dB and k + 5 at 40 dB (both in the 36-50 dB band), at 135 deg/s.
    ds = grid_ds(("classical", "rals"), (40.0, 50.0), (135.0,), (20,), lambda m, s, v, S: k + 5 * (s == 40.0), n=n)
    c = C.rals_above_90(ds)
    lowest, highest = k, k + 5
    hi = float(wilson_interval(lowest, n)[1])
    want = Verdict.YES if lowest / n > 0.9 else (Verdict.WITHIN if hi >= 0.9 else Verdict.NO)
    assert c.verdict is want
    np.testing.assert_allclose([c.ours, c.low, c.high], pct_interval(lowest, n))
    assert (c.evidence["highest"]["k"], c.evidence["above"]) == (highest, (lowest / n > 0.9) + (highest / n > 0.9))
    if want is Verdict.NO:
        assert c.qualifier == f"{90 - 100 * highest / n:.1f} to {90 - 100 * lowest / n:.1f} points below"


def test_classical_about_80():
    c = C.classical_about_80(results()["fig13_14"])
    np.testing.assert_allclose([c.ours, c.low, c.high], pct_interval(k_classical(60.0, 135.0, 20)))
    assert c.evidence["at_high_snr"]["snr_db"] == 60.0 and c.evidence["best"]["snr_db"] == 60.0
    assert (c.verdict, c.qualifier) == (Verdict.NO, "see below")
    ok = C.classical_about_80(grid_ds(("classical", "rals"), (60.0,), (135.0,), (20,), lambda m, *_: 83))
    assert ok.verdict is Verdict.YES and ok.ours == 83.0
    missing = C.classical_about_80(grid_ds(("classical", "rals"), (60.0,), (90.0,), (20,), counts))
    assert missing.verdict is Verdict.NOT_RUN and missing.ours is None


@pytest.mark.parametrize("gain, want", [(11, Verdict.YES), (20, Verdict.LARGER), (5, Verdict.SMALLER)])
def test_gain_over_vmax(gain, want):
    def k(m, s, v, S):
        extra = {45.0: -3, 135.0: 0, 225.0: 4}[v]  # gains gain-3, gain, gain+4: the median is the middle one
        return 50 + (gain + extra if m == "rals" else 0)

    c = C.gain_over_vmax(grid_ds(("classical", "rals"), *AXES["fig15"], k))
    gains = [paired(50 + gain + e, 50)[0] for e in (-3, 0, 4)]
    assert c.ours == pytest.approx(np.median(gains)) and c.low is None and c.verdict is want
    np.testing.assert_allclose(
        [c.evidence["smallest"][x] for x in ("gain", "low", "high")], paired(50 + gain - 3, 50), rtol=1e-12
    )
    assert (c.evidence["smallest"]["vmax_deg_s"], c.evidence["largest"]["vmax_deg_s"]) == (45.0, 225.0)


def test_gain_overall():
    res = results()
    c = C.gain_overall(res)
    snrs, vms, _ = AXES["fig13_14"]
    g13 = [100 * (k_rals(s, v, 20) - k_classical(s, v, 20)) / N for s in snrs for v in vms]
    assert c.ours == pytest.approx(np.mean(g13)) and c.evidence["n_cells"] == len(g13)
    best = max(all_cells(), key=lambda x: k_rals(*x[1:]) - k_classical(*x[1:]))
    got = c.evidence["largest"]
    assert (got["slice"], got["snr_db"], got["vmax_deg_s"], got["switch_samples"]) == best
    assert c.verdict is (
        Verdict.LARGER if np.mean(g13) > 25 else Verdict.YES if np.mean(g13) >= 15 else Verdict.SMALLER
    )


# --------------------------------------------------------------------------- explanations


def test_explanation_records():
    res = results()
    classical = C.classical_at_switch(res["fig15"], res["fig11_12"], res["fig15_oracle"], paper())
    kc, kr, ko = k_classical(40.0, 135.0, 20), k_rals(40.0, 135.0, 20), k_oracle(40.0, 135.0, 20)
    np.testing.assert_allclose([classical.ours, classical.low, classical.high], pct_interval(kc))
    e = classical.evidence
    assert (
        e["rals"]["k"] == kr and e["oracle"]["k"] == ko and e["classical_first_switch"]["k"] == k_classical(40, 135, 1)
    )
    assert e["classical_first_switch"]["switch_samples"] == 1
    assert e["switch_after_s"] == pytest.approx(0.2) and e["lead_s"] == pytest.approx(0.16)
    assert classical.verdict is Verdict.NO
    assert (e["ceiling_late"]["start_s"], e["ceiling_early"]["start_s"]) == (pytest.approx(0.2), pytest.approx(-0.16))

    reach = C.rals_limited_by_reach(classical)
    assert reach.ours == pytest.approx(100 * abs(ko - kr) / N) and reach.verdict is Verdict.YES  # 1 point, 87 %

    vmax, overall = C.gain_over_vmax(res["fig15"]), C.gain_overall(res)
    size = C.gain_size_from_baseline(classical, vmax, overall)
    assert size.ours == pytest.approx(80 - 100 * kc / N)
    assert size.evidence["median_gain_fig15"] == vmax.ours and size.evidence["mean_gain_fig13"] == overall.ours
    assert size.verdict is (Verdict.YES if kc / N < 0.75 and vmax.ours > 14 else Verdict.NO)

    # No oracle: that sentence and the reach explanation go; a classical method at 80 % needs no explanation.
    no_orc = C.classical_at_switch(res["fig15"], res["fig11_12"], None, paper())
    assert no_orc.evidence["oracle"] is None and C.rals_limited_by_reach(no_orc).verdict is Verdict.NOT_RUN
    (par,) = C.render_paragraphs([no_orc])
    assert "oracle" not in par and par.startswith("**The classical method at S = 20.**")
    res80 = results(lambda m, s, v, S: 80 if m == "classical" else 95)
    agree = C.classical_at_switch(res80["fig15"], res80["fig11_12"], res80["fig15_oracle"], paper())
    assert agree.verdict is Verdict.YES and C.rals_limited_by_reach(agree).verdict is Verdict.NA
    (par,) = C.render_paragraphs([agree, C.rals_limited_by_reach(agree)])
    assert "in line with the paper's about 80 %" in par and "80.0 % [{1:.1f}, {2:.1f}]".format(*pct_interval(80)) in par


def _with_real_launches(ds, n=N):
    """``ds`` with the launch variables of n paper launches (the ceiling needs real geometry)."""
    import jax

    import rals_jax

    la = rals_jax.sample_launches(jax.random.key(3), n, paper())
    return ds.assign(
        p0=(("launch", "xyz"), np.asarray(la.p0)),
        v0=(("launch", "xyz"), np.asarray(la.v0)),
        t_ground=(("launch",), np.asarray(la.t_ground)),
    )


def test_the_ceiling_is_computed_on_the_slices_own_launches():
    from rals_jax.robot.ceiling import any_policy_ceiling

    res = results()
    ds15 = _with_real_launches(res["fig15"])
    classical = C.classical_at_switch(ds15, res["fig11_12"], res["fig15_oracle"], paper())
    (par,) = C.render_paragraphs([classical])
    e = classical.evidence

    class L:
        p0, v0, t_ground = ds15["p0"].values, ds15["v0"].values, ds15["t_ground"].values

    for key, start in (("ceiling_late", 0.2), ("ceiling_early", -0.16)):
        k = int(np.asarray(any_policy_ceiling(L, paper(), start, 135.0)).sum())
        assert (e[key]["k"], e[key]["n"], e[key]["vmax_deg_s"]) == (k, N, 135.0)
        assert e[key]["rate"] == pytest.approx(100 * k / N)
    assert e["ceiling_late"]["k"] <= e["ceiling_early"]["k"]  # an earlier start can only help
    assert f"only {e['ceiling_late']['rate']:.1f} %" in par and "rals_jax.any_policy_ceiling" in par
    assert f"lifts the ceiling to {e['ceiling_early']['rate']:.1f} %" in par
    assert "estimate" not in par
    # Another switch: the ceiling for an arm starting then (0.25 s), quoted with S = 25.
    ax = AXES | {"fig15": ((40.0,), (45.0, 135.0, 225.0), (25,))}
    res25 = results(axes=ax)
    other = C.classical_at_switch(
        _with_real_launches(res25["fig15"]), res25["fig11_12"], res25["fig15_oracle"], paper()
    )
    (par,) = C.render_paragraphs([other])
    assert other.evidence["ceiling_late"]["start_s"] == pytest.approx(0.25) and "S = 25" in par


# --------------------------------------------------------------------------- Fig. 11, Fig. 4


def test_fig11_records():
    ds11 = results()["fig11_12"]
    best = C.best_switch(ds11)
    S = [1, 14, 27, 40]
    for b in best.evidence["best_by_curve"]:
        ks = [counts(b["method"], 40.0, b["vmax_deg_s"], s) for s in S]
        assert b["S"] == S[int(np.argmax(ks))] and b["k"] == max(ks)
    flat = C.rals_flat_until_20(ds11)
    for r in flat.evidence["ranges"]:
        rates = [100 * k_rals(40.0, r["vmax_deg_s"], s) / N for s in (1, 14)]
        assert (r["min"], r["max"], r["n_switch"]) == (min(rates), max(rates), 2)
    late = grid_ds(("classical", "rals"), (40.0,), (90.0,), (25, 30), counts)
    assert (
        C.rals_flat_until_20(late).verdict is Verdict.NOT_RUN
        and C.render_paragraphs([C.rals_flat_until_20(late)]) == []
    )


def test_fig04_records():
    fig4 = {
        "n_launches": 400,
        "classes": {"valid": {"count": 22, "paper": 0.054}, "too_long": {"count": 0, "paper": None}},
    }
    valid, too_long = C.fig04_claims(fig4)
    assert (valid.id, too_long.id) == ("fig04_valid", "fig04_too_long")
    np.testing.assert_allclose([valid.ours, valid.low, valid.high], pct_interval(22, 400))
    assert (valid.paper, too_long.paper) == ("5.4 %", "n/a")
    assert C.ours_text(too_long) == f"0.0 % [0.0, {100 * float(wilson_interval(0, 400)[1]):.1f}]"


# --------------------------------------------------------------------------- model studies


def studies(L=(5, 10, 20), H=(2, 5, 8), seeds=3):
    """A run_model_studies-shaped dict with known MSEs: Model 1 falls with L but not monotonically."""
    nL, nH = len(L), len(H)
    base1 = np.array([0.06, 0.02, 0.03])[:nL]
    spread = 1 + 0.01 * np.arange(seeds)
    t1 = base1[:, None, None] * spread[None, :, None] * np.ones(3)  # (n_L, seeds, 3)
    t2 = t1 * np.array([1.0, 0.001, 0.2])  # Model 2: position far below, velocity below
    th = (0.1 / (np.arange(nH) + 1.0) ** 2)[:, None, None] * spread[None, :, None] * np.ones(3)
    sd1 = np.array([0.011, 0.002, 0.002, 0.063, 0.031, 0.043])
    cp = {"std": sd1.tolist(), "pred": np.zeros((40, 6)).tolist()}
    st = {"sizes": [75, 50, 25], "snr_db": 40.0, "optimizer": "adam", "max_iter": 20, "patience": 10, "seeds": seeds}
    return {
        "settings": st | {"hidden_rals": 5},
        "memory_rals": 20,
        "studies": {
            "memory_model1": {
                "memory": list(L),
                "test": t1.tolist(),
                "train": (t1 * 0.95).tolist(),
                "val": t1.tolist(),
            },
            "memory_model2": {"memory": list(L), "test": t2.tolist(), "train": t2.tolist(), "val": t2.tolist()},
            "hidden_model1": {"hidden": list(H), "test": th.tolist()},
            "copies_model1": cp,
            "copies_model2": cp,
            "baselines": {"mlp_best_val": [0.1, 0.001, 0.01], "ridge": [0.2, 0.0012, 0.05], "mean": [1.0, 0.01, 1.0]},
        },
    }


def test_model_study_records():
    s = studies()
    recs = C.by_id(C.model_study_claims(s))
    t1 = np.asarray(s["studies"]["memory_model1"]["test"])
    fig5 = recs["fig05_mse_falls_with_L"]
    last = t1[-1, :, 0]
    np.testing.assert_allclose([fig5.ours, fig5.low, fig5.high], [last.mean(), last.min(), last.max()])
    assert (fig5.verdict, fig5.qualifier) == (Verdict.YES, "not monotonically")  # 0.06, 0.02, 0.03
    gap = np.abs(t1[..., 0].mean(1) - 0.95 * t1[..., 0].mean(1)) / (0.95 * t1[..., 0].mean(1))
    assert recs["fig05_no_overfitting"].ours == pytest.approx(100 * gap.max()) and gap.max() < 0.2
    th = np.asarray(s["studies"]["hidden_model1"]["test"])[..., 0].mean(1)
    fig6 = recs["fig06_h5_tradeoff"]
    assert fig6.ours == pytest.approx(th[1] / th.min()) and fig6.evidence["H_best"] == 8
    assert fig6.verdict is Verdict.NO and fig6.evidence["knee"] == 8  # 0.1/4 is 2.25 x 0.1/9: past the 2 x knee
    noise = recs["fig07_08_velocity_noise"]
    np.testing.assert_allclose(noise.evidence["model1_velocity_sd_mm_s"], [63, 31, 43])
    assert noise.verdict is Verdict.YES  # velocity above position on every axis, y the least affected
    m21 = recs["fig09_10_model2_below_model1"]
    assert (m21.evidence["position_below"], m21.evidence["velocity_below"], m21.ours) == (3, 3, 6)
    assert m21.verdict is Verdict.YES
    assert recs["baselines"].ours == pytest.approx(0.05 / 0.01) and recs["baselines"].verdict is Verdict.NONE
    one = C.by_id(C.model_study_claims(studies(L=(20,), H=(5,))))
    assert one["fig05_mse_falls_with_L"].verdict is Verdict.NA and one["fig06_h5_tradeoff"].qualifier == "one H"
    assert C.by_id(C.model_study_claims(studies(H=(2, 8))))["fig06_h5_tradeoff"].verdict is Verdict.NOT_RUN


# --------------------------------------------------------------------------- rendering and the file


def all_records():
    fig4 = {"n_launches": 400, "classes": {"valid": {"count": 22, "paper": 0.054}}}
    return C.build_claims(results(), fig4, paper(), studies())


def test_render_table_has_one_row_per_record():
    recs = all_records()
    lines = C.render_table(recs)
    assert lines[:2] == ["| claim | paper | ours | agrees? |", "|---|---|---|---|"]
    assert len(lines) == 2 + len(recs)
    for c, row in zip(recs, lines[2:], strict=True):
        cols = [x.strip() for x in row.strip("|").split(" | ")]
        assert cols == [c.statement, c.paper, C.ours_text(c), C.verdict_text(c)]
    assert C.render_table(recs[:3], header=("a", "b", "c"), verdicts=False)[2].count(" | ") == 2


def test_rendering_reads_only_the_records(tmp_path):
    recs = all_records()
    C.write_claims(tmp_path / "claims.json", recs)
    back = C.load_claims(tmp_path / "claims.json")
    assert back == recs
    assert C.render_table(back) == C.render_table(recs)
    assert C.render_paragraphs(back) == C.render_paragraphs(recs) != []
    # A changed record changes its row: the table quotes the record, not the data behind it.
    c = C.by_id(recs)["gain_over_vmax"]
    ev = dict(c.evidence) | {"median": 12.34}
    assert "median +12.3" in C.ours_text(dataclasses.replace(c, evidence=ev))
    d = json.loads((tmp_path / "claims.json").read_text())
    assert d["format"] == C.FORMAT and {x["verdict"] for x in d["claims"]} <= {v.value for v in Verdict}
    (tmp_path / "other.json").write_text(json.dumps(d | {"format_version": 99}))
    with pytest.raises(ValueError, match="version"):
        C.load_claims(tmp_path / "other.json")


def test_summary_from_dir_writes_the_records(tmp_path):
    from rals_jax.engine.results import save_results
    from rals_jax.experiments.reproduce import claims_from_dir, summary_from_dir

    for name, ds in results().items():
        save_results(ds, tmp_path / name / "results.nc")
    fig4 = {"n_launches": 400, "seed": 0, "classes": {"valid": {"count": 22, "paper": 0.054}}}
    (tmp_path / "fig04.json").write_text(json.dumps(fig4))
    text = summary_from_dir(tmp_path, write=True)
    assert (tmp_path / "summary.md").read_text() == text
    recs = C.load_claims(tmp_path / C.CLAIMS_JSON)
    assert recs == claims_from_dir(tmp_path) and [c.section for c in recs].count("headline") == 5
    for c in C.in_section(recs, "headline") + C.in_section(recs, "fig04"):
        assert C.ours_text(c) in text  # every claim row of summary.md is its record's
    assert all(isinstance(c, Claim) for c in recs)


# --------------------------------------------------------------------------- records of part of the data


def test_records_of_one_slice():
    """A figure notebook builds the headline records from its own slice: counts, figures and texts from it."""
    res = results()
    one = C.rals_beats_classical({"fig15": res["fig15"]})
    snrs, vms, Ss = AXES["fig15"]
    assert one.evidence["n_cells"] == len(snrs) * len(vms) * len(Ss) and one.evidence["slices"] == ["fig15"]
    assert one.figure == "Fig. 15" and one.statement.endswith("(Fig. 15)") and "cells of fig15," in C.ours_text(one)
    full = C.rals_beats_classical(res)
    assert full.figure == "Figs. 11, 13, 15" and full.evidence["n_cells"] == len(all_cells())
    g13 = C.gain_overall({"fig13_14": res["fig13_14"]})
    assert g13.ours == C.gain_overall(res).ours and g13.evidence["largest"]["slice"] == "fig13_14"
    with pytest.raises(ValueError, match="none of the slices"):
        C.rals_beats_classical({"other": res["fig15"]})


def test_statements_and_paper_values_come_from_the_records():
    """Grid axes in a statement are the data's; the paper's numbers are the module's named constants."""
    ax = AXES | {"fig13_14": ((40.0, 50.0), (135.0,), (25,)), "fig15": ((38.0,), (45.0, 135.0), (25,))}
    res = results(axes=ax)
    above = C.rals_above_90(res["fig13_14"])
    assert "S = 25," in above.statement and above.evidence["switch_samples"] == [25]
    assert "S = 25," in C.classical_about_80(res["fig13_14"]).statement
    vmax = C.gain_over_vmax(res["fig15"])
    assert "45-135 deg/s" in vmax.statement
    assert vmax.paper == "about +{:g} to +{:g} points".format(*C.PAPER_GAIN_VMAX_PTS)
    assert C.gain_overall(res).paper == f"up to / about +{C.GAIN_OVERALL_PTS:g} points"
    at = C.classical_at_switch(res["fig15"], None, None, paper())
    assert "38 dB, S = 25" in at.statement and at.evidence["snr_db"] == 38.0
    best = C.best_switch(res["fig11_12"])
    assert best.paper == "S = {}-{}".format(*C.PAPER_BEST_SWITCH)
    flat = C.rals_flat_until_20(res["fig11_12"])
    assert f"until the {C.FLAT_UNTIL_S}th sample" in flat.statement
    assert all(r["n_switch"] == sum(S <= C.FLAT_UNTIL_S for S in AXES["fig11_12"][2]) for r in flat.evidence["ranges"])


def test_model_study_paragraphs_quote_their_records():
    """The Fig. 6 rank explanation only where the knee is at Model 1's output count; Figs. 9-10 velocity-only."""
    s = studies(H=(2, 5, 6, 8))  # mean MSE 0.1, 0.025, 0.011, 0.0063: the knee (2 x the best) at H = 6
    t1 = np.asarray(s["studies"]["memory_model1"]["test"])
    s["studies"]["memory_model2"]["test"] = (t1 * np.array([1.0, 2.0, 0.2])).tolist()  # position above Model 1
    recs = C.by_id(C.model_study_claims(s))
    fig6, m21 = recs["fig06_h5_tradeoff"], recs["fig09_10_model2_below_model1"]
    assert fig6.verdict is Verdict.NO and fig6.evidence["knee"] == 6 == fig6.evidence["model1_outputs"]
    assert m21.verdict is Verdict.NO and m21.evidence["velocity_only"] is True
    paragraphs = C.render_paragraphs([fig6, m21])
    assert len(paragraphs) == 2
    assert "That knee is the number of Model 1's linear outputs, 6" in paragraphs[0]
    assert f"({fig6.ours:.1f} × the best)" in paragraphs[0]
    assert "hidden units for 3 outputs, where Model 1 has 5 for 6" in paragraphs[1]
    # Knee at H = 8 (not the output count): the rank sentence is left out, not misquoted.
    (other,) = C.render_paragraphs([C.by_id(C.model_study_claims(studies()))["fig06_h5_tradeoff"]])
    assert "That knee" not in other and "the smallest H within 2 × of the best is 8" in other
