"""The study of docs/beyond.md: its sweep files, and its functions on a tiny grid (rals_jax.experiments.beyond)."""

from pathlib import Path

import numpy as np
import pytest

from rals_jax.experiments import beyond
from rals_jax.experiments.sweep import load_sweep, model_snrs

SWEEPS = Path(__file__).resolve().parents[2] / "sweeps"


@pytest.mark.parametrize("axis", list(beyond.KNOBS))
def test_sweep_file_is_the_study_grid(axis):
    """sweeps/beyond_<knob>.toml parses and holds study_sweep's grid, seed and [model] (Model 2, H = 5)."""
    k = beyond.KNOBS[axis]
    s = load_sweep(SWEEPS / f"beyond_{k.short}.toml")
    want = beyond.study_sweep(axis)
    assert s.grid == want.grid and s.seed == want.seed
    assert {m.name for m in s.grid.methods} == set(beyond.STUDY_METHODS)
    assert tuple(s.grid["vmax_deg_s"]) == beyond.STUDY_VMAX and tuple(s.grid["switch_samples"]) == (20,)
    assert s.grid.n_launches == 1000
    assert {key: s.model[key] for key in beyond.STUDY_MODEL} == beyond.STUDY_MODEL
    assert s.config_overrides == {}  # every other knob at the paper's default
    assert model_snrs(s) == (list(k.levels) if axis == "snr_db" else [40.0])


def test_study_runs_on_a_tiny_grid(tmp_path):
    """run_study -> load_study -> tables and figures, on 4 launches at two SNRs (classical and oracle: no model).

    The paper's world and two methods sharing one program keep it to one rollout compile.
    """
    study = beyond.run_study(
        None,
        tmp_path,
        4,
        knobs=("snr_db",),
        levels={"snr_db": (20.0, 40.0)},
        vmax_deg_s=(135.0,),
        methods=("classical", "oracle"),
        log=lambda _: None,
        chunk=16,
    )
    ds = study["results"]["snr_db"]
    assert ds["caught"].shape == (2, 2, 1, 1, 4)
    back = beyond.load_study(tmp_path)
    assert np.array_equal(back["results"]["snr_db"]["caught"].values, ds["caught"].values)
    assert back["ceiling"] == study["ceiling"] and study["ceiling"]["n"] == 4
    lines = beyond.results_table(back["results"]).splitlines()
    assert len(lines) == 4 and "paper defaults" in lines[2] and "20 dB" in lines[3]
    assert beyond.default_cells_agree(back["results"]) == {"snr_db": True}
    paths = beyond.draw_figures(back, tmp_path / "fig")
    assert [Path(p).name for p in paths] == ["beyond_snr.png", "beyond_causes.png"]  # no fused: no split figure
    assert all(Path(p).stat().st_size > 5000 for p in paths)
    assert "ceiling" in beyond.tables_markdown(back)
    # rals-jax reproduce --beyond's summary section is these tables under its own heading.
    from rals_jax.experiments.reproduce import beyond_section

    section = beyond_section(back)
    assert section.startswith("## Beyond the paper") and "### Success % [95 % CI]" in section
    assert lines[2] in section and "\n## " not in section[3:]


def _fake_results(n=10):
    """A result of every study method over latency (0, 100 ms) and drag (0, light ball): caught by a fixed pattern."""
    import xarray as xr

    out = {}
    for axis, levels in (("latency_s", [0.0, 0.1]), ("drag_k", [0.0, 0.0452])):
        shape = (len(beyond.STUDY_METHODS), 2, 1, 1, n)
        caught = np.zeros(shape, bool)
        for i in range(len(beyond.STUDY_METHODS)):
            caught[i, :, :, :, : 2 * i] = True  # method i catches launches 0 .. 2i - 1
        dims = ("method_name", axis, "vmax_deg_s", "switch_samples", "launch")
        coords = {
            "method_name": list(beyond.STUDY_METHODS),
            axis: levels,
            "vmax_deg_s": [135.0],
            "switch_samples": [20],
        }
        out[axis] = xr.Dataset(
            {"caught": (dims, caught), "cause": (dims, np.where(caught, 0, 2).astype("int8"))}, coords=coords
        )
    return out


def test_tables_render_every_method():
    """results_table / causes_table name the five methods; split_table counts fused vs rals per level."""
    res = _fake_results()
    table = beyond.results_table(res).splitlines()
    assert len(table) == 2 + 3  # paper defaults, latency 100 ms, light ball
    for m in beyond.STUDY_METHODS:
        assert beyond.METHOD_STYLE[m][2] in table[0]
    assert "100 ms" in table[3] and "light ball" in table[4]
    # classical catches none, rals 2, fused 4, fused_time 6, oracle 8 of 10.
    assert table[2].split("|")[2].strip().startswith("0.0 [") and table[2].split("|")[6].strip().startswith("80.0 [")
    assert "0.0 / 100.0" in beyond.causes_table(res)  # classical: no bad prediction, all no time
    split = beyond.split_table(res).splitlines()
    assert len(split) == 2 + 4
    for row in split[2:]:  # only fused, only rals, both, neither
        assert [int(v) for v in row.split("|")[3:7]] == [2, 0, 2, 6]


def test_ceiling_not_drawn_on_drag():
    """The any-policy ceiling assumes the drag-free path: only the drag knob is marked invalid."""
    assert [a for a, k in beyond.KNOBS.items() if not k.ceiling_valid] == ["drag_k"]
    with pytest.raises(ValueError, match="unknown knob"):
        beyond.study_grid("throw_variability")


def test_figures_say_what_they_compare_and_carry_a_note(tmp_path, monkeypatch):
    """Each figure's title starts with the methods it compares; a note (a small run's) goes above it.

    Synthetic results (no simulation): only matplotlib runs.
    """
    from rals_jax.experiments import figures

    res = _fake_results()
    note = figures.small_run_note(10)
    every = "classical, RALS, fused, fused + time-aware and oracle"
    assert beyond.compared(beyond.STUDY_METHODS) == every and beyond.compared(["rals"]) == "RALS"
    fig = beyond.plot_knob(res["drag_k"], "drag_k", note=note)
    title = fig.get_suptitle()
    # The note is wrapped to the one-panel figure's width: compare without the line breaks.
    assert title.startswith("[small run: 10 launches per cell") and note in title.replace("\n", " ")
    assert f"{every}: success rate vs air-drag coefficient k (1/m)" in title.replace("\n", " ")
    assert "small run" not in beyond.plot_knob(res["latency_s"], "latency_s").get_suptitle()
    title = beyond.plot_causes(res, note=note).get_suptitle()
    assert title.splitlines()[0] == f"[{note}]" and title.splitlines()[1].startswith(f"{every}: failure causes")
    title = beyond.plot_split(res, note=note).get_suptitle()
    assert title.splitlines()[0] == f"[{note}]" and title.splitlines()[1].startswith("fused vs RALS, launch by launch")
    # draw_figures hands the note to every figure it writes.
    seen = []
    add_note = figures.add_note
    monkeypatch.setattr(figures, "add_note", lambda fig, text: (seen.append(text), add_note(fig, text)))
    paths = beyond.draw_figures({"results": res}, tmp_path, note=note)
    assert len(paths) == 4 and seen == [note] * 4 and all(Path(p).is_file() for p in paths)
