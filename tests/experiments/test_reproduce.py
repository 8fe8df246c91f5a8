"""``reproduce``: the sweep files match the paper's figure axes; a tiny run makes every PNG and a summary from data.

The tiny run (slow: its four checks run with ``--runslow``, as ``.ci/run``
does after the default run; docs/performance.md has its cost) goes through
the ``reproduce`` sub-command parser in a fresh interpreter, so it can use
``--xla_backend_optimization_level=0`` (at this size compiling is nearly all
the time; the flag must be set before JAX starts). Its numbers are then
recomputed here with numpy from the saved result files and compared with the
records of ``claims.json`` (and the Fig. 15 table of ``summary.md``).
"""

import argparse
import glob
import json
import math
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from rals_jax.cli.reproduce import add_reproduce_parser
from rals_jax.experiments.claims import CLAIMS_JSON, by_id, load_claims
from rals_jax.experiments.reproduce import (
    FIGURES,
    MODEL_FIGURES,
    MODEL_STUDIES_JSON,
    SMALL_STUDIES,
    claims_from_dir,
    small_grids,
    summary_from_dir,
)
from rals_jax.experiments.sweep import load_sweep, paper_grids

ROOT = Path(__file__).resolve().parents[2]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
N_TINY = 20  # launches per cell of the tiny run: small, it checks the plumbing, not the method

# The paper's figure axes (docs/model.md §10), written out independently of paper_grids().
S_ALL = list(range(1, 41))
SNR_ALL = [30.0 + 2.0 * i for i in range(16)]
VMAX_ALL = [45.0 + 22.5 * i for i in range(9)]
EXPECTED_AXES = {
    "fig11_12": {"snr_db": [40.0], "vmax_deg_s": [90.0, 135.0, 180.0], "switch_samples": S_ALL},
    "fig13_14": {"snr_db": SNR_ALL, "vmax_deg_s": [90.0, 135.0], "switch_samples": [20]},
    "fig15": {"snr_db": [40.0], "vmax_deg_s": VMAX_ALL, "switch_samples": [20]},
    "full": {"snr_db": SNR_ALL, "vmax_deg_s": VMAX_ALL, "switch_samples": S_ALL},
}


# --------------------------------------------------------------------------- sweep files


#: Sweep files that go beyond the paper (any-axes grids), checked in tests/engine/test_named_axes.py.
BEYOND_THE_PAPER = {
    "catch_radius",
    "beyond_snr",
    "beyond_latency",
    "beyond_drops",
    "beyond_drag",
    *(f"beyond_variability_{s}" for s in (0, 1, 2)),
}


def test_every_sweep_file_is_a_paper_slice():
    files = sorted(f for f in glob.glob(str(ROOT / "sweeps" / "*.toml")) if Path(f).stem not in BEYOND_THE_PAPER)
    names = {Path(f).stem for f in files}
    assert names == set(EXPECTED_AXES), f"sweeps/ holds {sorted(names)}, expected {sorted(EXPECTED_AXES)}"
    grids = paper_grids(1000)
    for f in files:
        sweep = load_sweep(f)
        name = Path(f).stem
        assert sweep.name == name, f"{f}: name {sweep.name!r} differs from the file name"
        want = EXPECTED_AXES[name]
        for axis, values in want.items():
            np.testing.assert_allclose(
                getattr(sweep.grid, axis), values, rtol=0, atol=1e-9, err_msg=f"{f}: {axis} is not the paper's"
            )
            np.testing.assert_allclose(
                getattr(grids[name], axis), values, rtol=0, atol=1e-9, err_msg=f"paper_grids()[{name!r}].{axis}"
            )
        assert sweep.grid.method == ("classical", "rals"), f"{f}: methods {sweep.grid.method}"
        assert sweep.grid.n_launches == 1000, f"{f}: the paper uses 1000 launches per cell"
        assert sweep.grid == grids[name], f"{f} differs from paper_grids()[{name!r}]"


def test_full_is_the_product_of_the_slices():
    g = paper_grids(1000)
    for axis in ("snr_db", "vmax_deg_s", "switch_samples"):
        union = sorted({v for k in ("fig11_12", "fig13_14", "fig15") for v in getattr(g[k], axis)})
        assert set(union) <= set(getattr(g["full"], axis)), f"full misses {axis} values of a slice"
    assert g["full"].n_cells == math.prod(len(v) for v in EXPECTED_AXES["full"].values()) * 2


def test_small_grids_cover_what_the_summary_needs():
    g = small_grids(N_TINY)
    assert 135.0 in g["fig15"].vmax_deg_s and 135.0 in g["fig13_14"].vmax_deg_s
    assert any(36.0 <= s <= 50.0 for s in g["fig13_14"].snr_db)
    assert all(x.n_launches == N_TINY for x in g.values())


def test_parser_defaults():
    parser = argparse.ArgumentParser()
    add_reproduce_parser(parser.add_subparsers(dest="cmd"))
    args = parser.parse_args(["reproduce", "--out", "d"])
    assert (args.out, args.launches, args.models, args.seed, args.small) == ("d", 1000, None, 0, False)
    assert args.model_studies is True
    assert callable(args.func)
    assert parser.parse_args(["reproduce", "--out", "d", "--no-model-studies"]).model_studies is False


@pytest.mark.parametrize(
    "argv, flag, accepted",
    [
        (["--max-iter", "0"], "--max-iter", "[1, 1,000,000]"),
        (["--launches", "0"], "--launches", "[1, 1,000,000,000]"),
        (["--launches", "ten"], "--launches", "[1, 1,000,000,000]"),
        (["--seed", "-1"], "--seed", "[0, 4,294,967,295]"),
    ],
)
def test_parser_refuses_bad_numbers_naming_the_flag(argv, flag, accepted, capsys):
    """A bad --launches / --seed / --max-iter is an argparse error naming the flag and its range (nothing runs)."""
    parser = argparse.ArgumentParser()
    add_reproduce_parser(parser.add_subparsers(dest="cmd"))
    with pytest.raises(SystemExit) as e:
        parser.parse_args(["reproduce", "--out", "d", *argv])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert f"argument {flag}: must be an integer in {accepted}, got {argv[1]!r}" in err


def test_parser_help_names_the_values_and_no_times():
    """The help shows N / SEED / DIR placeholders and points to docs/performance.md instead of quoting times."""
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="cmd")
    text = add_reproduce_parser(sub).format_help()
    for shown in ("--out DIR", "--launches N", "--seed SEED", "--max-iter N", "docs/performance.md"):
        assert shown in text
    assert " min " not in text and " min;" not in text and " min)" not in text


# --------------------------------------------------------------------------- tiny run


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce") / "out"
    script = textwrap.dedent(
        f"""
        import argparse, sys
        from rals_jax.cli.reproduce import add_reproduce_parser
        p = argparse.ArgumentParser()
        add_reproduce_parser(p.add_subparsers(dest="cmd"))
        args = p.parse_args(["reproduce", "--out", {str(out)!r}, "--launches", "{N_TINY}", "--small"])
        sys.exit(args.func(args))
        """
    )
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=0").strip()
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=600)
    seconds = time.perf_counter() - t0
    assert proc.returncode == 0, f"reproduce failed:\n{proc.stdout}\n{proc.stderr}"
    print(f"tiny reproduce: {seconds:.1f} s")
    return out, seconds, proc.stdout


@pytest.mark.slow  # the tiny run: one whole reproduce in a fresh interpreter
def test_tiny_run_writes_every_figure(tiny_run):
    out, _, _ = tiny_run
    for name in FIGURES + MODEL_FIGURES:
        data = (out / f"{name}.png").read_bytes()
        assert data[:8] == PNG_MAGIC and len(data) > 5000, f"{name}.png is not a drawn PNG"
    for name in ("fig11_12", "fig13_14", "fig15", "fig15_oracle"):
        assert (out / name / "results.nc").is_file(), f"no {name}/results.nc"
    assert (out / "models.msgpack").is_file()
    assert (out / MODEL_STUDIES_JSON).is_file() and not (out / "model_studies.partial.json").exists()


def _rate_text(k: int, n: int) -> str:
    """The summary's '87.3 % [85.1, 89.2]' for k of n, from the Wilson formula written out here."""
    z = 1.96
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    lo, hi = max(centre - half, 0.0), min(centre + half, 1.0)
    return f"{100 * p:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]"


@pytest.mark.slow  # the tiny run: one whole reproduce in a fresh interpreter
def test_summary_numbers_come_from_the_saved_data(tiny_run):
    from rals_jax.engine.results import load_results

    out, _, _ = tiny_run
    text = (out / "summary.md").read_text()
    ds = load_results(out / "fig15" / "results.nc")
    methods = list(ds["method_name"].values)
    caught = np.asarray(ds["caught"].values, bool)  # (method, snr, vmax, S, launch)
    iv = int(np.flatnonzero(np.isclose(ds["vmax_deg_s"].values, 135.0))[0])
    rals = caught[methods.index("rals"), 0, iv, 0]
    classical = caught[methods.index("classical"), 0, iv, 0]
    assert rals.size == N_TINY
    # The Fig. 15 row at 135 deg/s: both rates, the gain and the paired split, recomputed with numpy.
    row = next(line for line in text.splitlines() if line.startswith("| 135 |"))
    cols = [c.strip() for c in row.strip("|").split("|")]
    assert cols[1] == _rate_text(int(classical.sum()), N_TINY), row
    assert cols[2] == _rate_text(int(rals.sum()), N_TINY), row
    assert cols[3].startswith(f"{100 * (rals.mean() - classical.mean()):+.1f} "), row
    split = [int((rals & ~classical).sum()), int((~rals & classical).sum()), int((rals & classical).sum())]
    split.append(int((~rals & ~classical).sum()))
    assert [int(c) for c in cols[4:8]] == split, row
    # The disagreement paragraph's record holds the classical rate at 135 deg/s; the headline one the Fig. 13 cells.
    claims = by_id(load_claims(out / CLAIMS_JSON))
    rec = claims["classical_at_switch"]
    assert (rec.evidence["classical"]["k"], rec.evidence["classical"]["n"]) == (int(classical.sum()), N_TINY)
    assert f"{rec.ours:.1f} % [{rec.low:.1f}, {rec.high:.1f}]" == _rate_text(int(classical.sum()), N_TINY)
    ds13 = load_results(out / "fig13_14" / "results.nc")
    c13 = np.asarray(ds13["caught"].values, bool)
    m13 = list(ds13["method_name"].values)
    gain = (c13[m13.index("rals")].mean(-1) - c13[m13.index("classical")].mean(-1)).mean()
    rec = claims["gain_overall"]
    assert rec.ours == pytest.approx(100 * gain) and rec.evidence["n_cells"] == c13[0].size // N_TINY


@pytest.mark.slow  # the tiny run: one whole reproduce in a fresh interpreter
def test_model_study_numbers_come_from_the_saved_data(tiny_run):
    out, _, _ = tiny_run
    text = (out / "summary.md").read_text()
    assert "## Model studies (Figs. 5–10)" in text
    ms = json.loads((out / MODEL_STUDIES_JSON).read_text())
    assert ms["settings"] == json.loads(json.dumps(SMALL_STUDIES | {"seed": 0})), "the tiny run used other settings"
    studies = ms["studies"]
    # Figs. 7, 8: the spread of Model 1's predictions over the noisy copies, recomputed from the raw predictions.
    pred = np.asarray(studies["copies_model1"]["pred"], np.float64)  # (copies, 6), m and m/s
    assert pred.shape == (SMALL_STUDIES["copies"], 6)
    sd = np.sqrt(((pred - pred.sum(0) / len(pred)) ** 2).sum(0) / len(pred))  # population sd, written out
    claims = by_id(load_claims(out / CLAIMS_JSON))
    rec = claims["fig07_08_velocity_noise"]
    pos, vel = rec.evidence["model1_position_sd_mm"], rec.evidence["model1_velocity_sd_mm_s"]
    np.testing.assert_allclose(pos, 1000 * sd[:3], rtol=5e-3, err_msg="Model 1 position sd (mm) in claims.json")
    np.testing.assert_allclose(vel, 1000 * sd[3:], rtol=5e-3, err_msg="Model 1 velocity sd (mm/s) in claims.json")
    # Fig. 5: Model 1's test MSE (all 6 outputs) at the one L of the tiny run, the mean over its seeds.
    test = np.asarray(studies["memory_model1"]["test"], np.float64)  # (n_L, seeds, 3)
    assert test.shape == (1, SMALL_STUDIES["seeds"], 3) and np.isfinite(test).all()
    (at,) = claims["fig05_mse_falls_with_L"].evidence["by_L"]
    assert at["L"] == SMALL_STUDIES["memories"][0]
    seeds = test[0, :, 0]
    np.testing.assert_allclose([at["mean"], at["min"], at["max"]], [seeds.mean(), seeds.min(), seeds.max()], rtol=5e-3)


@pytest.mark.slow  # the tiny run: one whole reproduce in a fresh interpreter
def test_summary_is_rebuilt_from_the_directory(tiny_run):
    out, _, _ = tiny_run
    assert summary_from_dir(out) == (out / "summary.md").read_text()
    assert claims_from_dir(out) == load_claims(out / CLAIMS_JSON)


# --------------------------------------------------------------------------- figures


def _synthetic(rng):
    import xarray as xr

    shape = (2, 1, 3, 4, 50)
    caught = rng.random(shape) < np.linspace(0.2, 0.9, 4)[:, None]  # one rate per S
    cause = np.where(caught, 0, rng.integers(1, 3, shape)).astype(np.int8)
    dims = ("method_name", "snr_db", "vmax_deg_s", "switch_samples", "launch")
    coords = {"method_name": ["classical", "rals"], "snr_db": [40.0], "vmax_deg_s": [90.0, 135.0, 180.0]}
    coords |= {"switch_samples": [1, 10, 20, 40]}
    return xr.Dataset({"caught": (dims, caught), "cause": (dims, cause)}, coords=coords)


def test_figure_lines_are_the_rates_of_the_data(tmp_path):
    from rals_jax.experiments import figures

    ds = _synthetic(np.random.default_rng(0))
    caught, cause = ds["caught"].values, ds["cause"].values
    fig = figures.plot_switching_time(ds, path=tmp_path / "f11.png")
    assert (tmp_path / "f11.png").read_bytes()[:8] == PNG_MAGIC
    assert len(fig.axes) == 3 and all("deg/s" in ax.get_title() for ax in fig.axes)
    for j, ax in enumerate(fig.axes):
        lines = {ln.get_label(): ln for ln in ax.get_lines()}
        np.testing.assert_allclose(lines["RALS"].get_xdata(), [1, 10, 20, 40])
        np.testing.assert_allclose(lines["RALS"].get_ydata(), 100 * caught[1, 0, j].mean(-1), err_msg="RALS line")
        np.testing.assert_allclose(lines["classical"].get_ydata(), 100 * caught[0, 0, j].mean(-1))
    fig = figures.plot_failures_vs_switching(ds)
    lines = {ln.get_label(): ln for ln in fig.axes[1].get_lines()}
    np.testing.assert_allclose(lines["classical: no time"].get_ydata(), 100 * (cause[0, 0, 1] == 2).mean(-1))
    np.testing.assert_allclose(lines["RALS: bad prediction"].get_ydata(), 100 * (cause[1, 0, 1] == 1).mean(-1))
    with pytest.raises(ValueError, match="pick one"):
        figures.plot_joint_velocity(ds)  # 4 values of S and none chosen
    fig = figures.plot_joint_velocity(ds, fixed={"switch_samples": 20})
    rals = next(ln for ln in fig.axes[0].get_lines() if ln.get_label() == "RALS")
    np.testing.assert_allclose(rals.get_ydata(), 100 * caught[1, 0, :, 2].mean(-1))


def test_paired_split_bars_sum_to_the_launches():
    from rals_jax.experiments import figures

    ds = _synthetic(np.random.default_rng(1))
    fig = figures.plot_paired_split(ds, fixed={"switch_samples": 10})
    ax = fig.axes[0]
    heights = np.array([p.get_height() for p in ax.patches]).reshape(4, 3)  # both, only rals, only cl., neither
    c = ds["caught"].values[:, 0, :, 1]
    np.testing.assert_array_equal(heights[0], (c[0] & c[1]).sum(-1))
    np.testing.assert_array_equal(heights[1], (c[1] & ~c[0]).sum(-1))
    np.testing.assert_array_equal(heights.sum(0), [50, 50, 50])


def test_model_study_figures_draw_the_data(tmp_path):
    from rals_jax.experiments import figures

    rng = np.random.default_rng(2)
    mem = {"memory": np.array([5, 10, 20])}
    mem |= {k: rng.uniform(0.01, 0.1, (3, 4, 3)) for k in ("train", "val", "test")}  # (n_L, seeds, 3)
    fig = figures.plot_mse_vs_memory(mem, path=tmp_path / "f5.png")
    assert (tmp_path / "f5.png").read_bytes()[:8] == PNG_MAGIC
    ax = fig.axes[0]
    assert "memory L" in ax.get_xlabel() and "m²" in ax.get_ylabel()
    line = next(ln for ln in ax.get_lines() if ln.get_label() == "test")
    np.testing.assert_allclose(line.get_ydata(), mem["test"][..., 0].mean(1), err_msg="Fig. 5 test line")
    band = ax.collections[2].get_paths()[0].vertices[:, 1]  # the test band spans the lowest..highest seed
    np.testing.assert_allclose([band.min(), band.max()], [mem["test"][..., 0].min(), mem["test"][..., 0].max()])
    fig = figures.plot_model_comparison(mem, mem | {"test": mem["test"] / 2})
    vel = {ln.get_label(): ln for ln in fig.axes[1].get_lines()}
    np.testing.assert_allclose(vel["Model 2, test"].get_ydata(), mem["test"][..., 2].mean(1) / 2)
    with pytest.raises(ValueError, match="column"):
        figures.plot_mse_vs_memory(mem, column="speed")


def test_small_run_says_so_on_every_figure(tmp_path, monkeypatch):
    """reproduce(small=True) hands figures.small_run_note(launches) to every figure it draws; a full run none.

    Everything but the wiring is stubbed (no training, simulation or drawing): the grids return synthetic
    results, the model studies are a model_studies.json already in the folder, the plot functions record
    the note they get.
    """
    from rals_jax.experiments import beyond, figures, reproduce, variability

    ds = _synthetic(np.random.default_rng(3))
    monkeypatch.setattr(reproduce, "_resolve_models", lambda *a, **k: None)
    monkeypatch.setattr(reproduce, "evaluate_grid", lambda *a, **k: ds)
    fig4 = {"n_launches": 4, "classes": {}, "velocities": None, "codes": None}
    monkeypatch.setattr(reproduce, "launch_class_shares", lambda *a: fig4)
    monkeypatch.setattr(reproduce, "build_summary", lambda *a, **k: ("", []))
    monkeypatch.setattr(reproduce, "beyond_section", lambda found: "")
    monkeypatch.setattr(reproduce, "variability_section", lambda study: "")
    monkeypatch.setattr(beyond, "run_study", lambda *a, **k: {})
    monkeypatch.setattr(variability, "run_study", lambda *a, **k: {})
    notes = {}

    def spy(name):
        def plot(*args, note=None, **kwargs):
            notes[name] = note
            return tmp_path / f"{name}.png"

        return plot

    names = [n for n in dir(figures) if n.startswith("plot_") and n != "plot_episode"]
    for name in names:
        monkeypatch.setattr(figures, name, spy(name))
    monkeypatch.setattr(beyond, "draw_figures", lambda study, folder, note=None: notes.update(beyond=note) or [])
    monkeypatch.setattr(variability, "plot_study", spy("throw_variability"))
    studies = {"settings": {"snr_db": 40.0, "hidden_rals": 5, "sizes": [3, 2, 1]}, "memory_rals": 20}
    studies["studies"] = dict.fromkeys(
        ("memory_model1", "memory_model2", "hidden_model1", "copies_model1", "copies_model2", "baselines"), {}
    )
    (tmp_path / MODEL_STUDIES_JSON).write_text(json.dumps(studies))
    kw = {"log": lambda _: None, "oracle": False, "model_studies": False, "beyond": True}
    reproduce.reproduce(tmp_path, launches=4, small=True, **kw)
    want = figures.small_run_note(4)
    assert set(notes) == {*names, "beyond", "throw_variability"} and len(names) == 12
    assert all(note == want for note in notes.values()), notes
    notes.clear()
    reproduce.reproduce(tmp_path, launches=4, **kw)
    assert len(notes) == 14 and all(note is None for note in notes.values()), notes
