"""The grid engine: cells equal independent per-cell simulations, one compile, bounded chunks, files, bad input.

(Several devices: tests/engine/test_devices.py.)
"""

import json
import os
import signal
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rals_jax
from rals_jax.engine.grid import Grid, evaluate_grid
from rals_jax.engine.results import format_summary, load_results, paired_split, save_results, summarize, wilson_interval
from rals_jax.engine.runner import TRACES

DISCRETE = ("caught", "cause", "catch_step", "has_target")
CONTINUOUS = ("catch_time_s", "min_distance_m", "start_time_s", "target_error_m")


@pytest.fixture(scope="module")
def trained(two_snr_models):
    """Tiny Model 2 nets at two SNRs (quality is irrelevant here: only that each cell uses its own)."""
    return two_snr_models.trained


@pytest.fixture(scope="module")
def grid_ds(trained):
    grid = Grid(
        method=("classical", "rals", "oracle"),
        snr_db=(40.0, 30.0),
        vmax_deg_s=(90.0, 180.0),
        switch_samples=(5, 20),
        n_launches=120,
    )
    return evaluate_grid(grid, rals_jax.paper(chunk=128), 3, trained)


def _cell(ds, **where):
    return ds.sel(where)


def test_every_cell_equals_its_own_simulation(grid_ds, trained):
    key = jax.random.key(3)
    cfg0 = rals_jax.paper()
    launches = rals_jax.sample_launches(jax.random.fold_in(key, 0), 120, cfg0)
    np.testing.assert_array_equal(grid_ds["p0"].values, np.asarray(launches.p0))
    k_noise = jax.random.fold_in(key, 1)
    checked = 0
    for method in ("classical", "rals", "oracle"):
        for snr, vmax, s in [(40.0, 90.0, 5), (30.0, 180.0, 20), (30.0, 90.0, 20)]:
            cfg = rals_jax.paper(snr_db=snr, vmax_deg_s=vmax, switch_samples=s)
            pred = rals_jax.make_predictor(trained, snr_index=trained.snr_index(snr)) if method == "rals" else None
            ref = rals_jax.simulate(k_noise, launches, cfg, method, predictor=pred)
            cell = _cell(grid_ds, method_name=method, snr_db=snr, vmax_deg_s=vmax, switch_samples=s)
            for v in DISCRETE:
                np.testing.assert_array_equal(cell[v].values, np.asarray(getattr(ref, v)), err_msg=f"{method} {v}")
            for v in CONTINUOUS:
                np.testing.assert_allclose(cell[v].values, np.asarray(getattr(ref, v)), atol=1e-6, err_msg=v)
            checked += 1
    assert checked == 9
    # The cells really differ (the swept values reach the rollout) ...
    c = grid_ds["caught"]
    assert c.sel(method_name="oracle").sum() > c.sel(method_name="classical").sum()
    assert c.sel({"vmax_deg_s": 180.0}).sum() > c.sel({"vmax_deg_s": 90.0}).sum()
    # ... and each rals cell used the model of its own SNR, not one fixed model.
    r = grid_ds["target_error_m"].sel({"method_name": "rals", "switch_samples": 20, "vmax_deg_s": 90.0})
    assert not np.array_equal(r.sel(snr_db=40.0).values, r.sel(snr_db=30.0).values)


def test_one_fixed_model_when_asked(trained):
    grid = Grid(method=("rals",), snr_db=(30.0, 40.0), vmax_deg_s=(135.0,), switch_samples=(20,), n_launches=60)
    ds = evaluate_grid(grid, rals_jax.paper(), 1, trained, model_snr_db=40.0)
    key = jax.random.key(1)
    launches = rals_jax.sample_launches(jax.random.fold_in(key, 0), 60, rals_jax.paper())
    pred = rals_jax.make_predictor(trained, snr_index=trained.snr_index(40.0))
    # The same fixed model run alone at 30 dB: simulate says it was trained at another SNR.
    with pytest.warns(rals_jax.SNRMismatchWarning, match="trained at 40 dB but the run's SNR is 30 dB"):
        ref = rals_jax.simulate(jax.random.fold_in(key, 1), launches, rals_jax.paper(snr_db=30.0), "rals", pred)
    np.testing.assert_array_equal(ds["caught"].sel(snr_db=30.0).values.ravel(), np.asarray(ref.caught))
    assert "fixed model of 40.0 dB" in ds.attrs["models"]


def test_one_compile_serves_every_grid():
    cfg = rals_jax.paper(chunk=64)
    g1 = Grid(method=("classical", "oracle"), snr_db=(30.0, 50.0), vmax_deg_s=(90.0, 135.0), switch_samples=(1, 30))
    g2 = Grid(method=("oracle",), snr_db=(44.0,), vmax_deg_s=(200.0, 60.0, 70.0), switch_samples=(7,))
    before = TRACES["grid"]
    evaluate_grid(Grid(**{**g1.to_dict(), "n_launches": 40}), cfg, 0)
    first = TRACES["grid"] - before
    assert first <= 1  # 0 if an earlier test compiled this chunk shape already
    evaluate_grid({**g2.to_dict(), "n_launches": 90}, cfg, 7)  # a dict of axis values works too
    assert TRACES["grid"] - before == first


def test_chunking_and_batch_do_not_change_outcomes():
    grid = Grid(method=("classical", "oracle"), snr_db=(35.0,), vmax_deg_s=(120.0, 160.0), switch_samples=(10, 25))
    grid = Grid(**{**grid.to_dict(), "n_launches": 150})
    a = evaluate_grid(grid, rals_jax.paper(chunk=4096), 11)
    b = evaluate_grid(grid, rals_jax.paper(chunk=64), 11)
    for v in DISCRETE:
        np.testing.assert_array_equal(a[v].values, b[v].values, err_msg=v)
    for v in CONTINUOUS:
        np.testing.assert_allclose(a[v].values, b[v].values, atol=1e-6, err_msg=v)
    # Launch j's outcome does not depend on how many launches the grid has.
    small = evaluate_grid(Grid(**{**grid.to_dict(), "n_launches": 40}), rals_jax.paper(chunk=64), 11)
    np.testing.assert_array_equal(small["caught"].values, a["caught"].isel(launch=slice(0, 40)).values)


def test_reductions_match_plain_numpy(grid_ds):
    s = summarize(grid_ds)
    caught = grid_ds["caught"].values
    n = caught.shape[-1]
    np.testing.assert_array_equal(s["successes"].values, caught.sum(-1))
    np.testing.assert_allclose(s["success_rate"].values, caught.mean(-1))
    np.testing.assert_allclose(s["bad_prediction_rate"].values, (grid_ds["cause"].values == 1).mean(-1))
    np.testing.assert_allclose(s["no_time_rate"].values, (grid_ds["cause"].values == 2).mean(-1))
    # Rates of the three outcomes add up.
    np.testing.assert_allclose(s["success_rate"] + s["bad_prediction_rate"] + s["no_time_rate"], 1.0)
    # Wilson bounds are the roots of (p_hat - p)^2 = z^2 p (1 - p) / n (the score test).
    k = s["successes"].values.ravel()
    z = 1.96
    for ki, lo, hi in zip(k, s["success_low"].values.ravel(), s["success_high"].values.ravel(), strict=True):
        ph = ki / n
        roots = np.sort(np.roots([1 + z * z / n, -(2 * ph + z * z / n), ph * ph]).real)
        np.testing.assert_allclose([lo, hi], roots, atol=1e-9)
    sp = paired_split(grid_ds, "rals", "classical")
    ra = caught[list(grid_ds["method_name"].values).index("rals")]
    cl = caught[list(grid_ds["method_name"].values).index("classical")]
    np.testing.assert_array_equal(sp["only_rals"].values, (ra & ~cl).sum(-1))
    np.testing.assert_array_equal(sp["only_classical"].values, (~ra & cl).sum(-1))
    np.testing.assert_array_equal(sp["both"].values, (ra & cl).sum(-1))
    total = sp["only_rals"] + sp["only_classical"] + sp["both"] + sp["neither"]
    assert (total == n).all()
    assert "95% CI" in format_summary(grid_ds, max_rows=100)
    assert "averaged" in format_summary(grid_ds, max_rows=4)


def test_wilson_edge_cases():
    lo, hi = wilson_interval(np.array([0, 10]), 10)
    assert lo[0] == 0.0 and hi[1] == 1.0 and 0 < hi[0] < 0.35 and 0.65 < lo[1] < 1
    with pytest.raises(ValueError):
        wilson_interval(3, 0)
    with pytest.raises(ValueError):
        wilson_interval(5, 3)


def test_save_load_round_trip_and_atomic(grid_ds, tmp_path, monkeypatch):
    path = tmp_path / "r.nc"
    save_results(grid_ds, path)
    back = load_results(path)
    for v in (*DISCRETE, *CONTINUOUS, "p0", "v0", "t_ground"):
        np.testing.assert_array_equal(back[v].values, grid_ds[v].values, err_msg=v)
    assert back["caught"].dtype == bool
    assert list(back["method_name"].values) == list(grid_ds["method_name"].values)
    assert json.loads(back.attrs["grid"])["n_launches"] == 120
    assert back.attrs["rals_jax_version"] == rals_jax.__version__
    assert json.loads(back.attrs["config"])["static"]["memory"] == 20
    # A save that dies half-way leaves the good file untouched and no stray temporary.
    import xarray as xr

    def broken(self, tmp, **kw):
        with open(tmp, "wb") as f:
            f.write(b"half")
        raise KeyboardInterrupt

    monkeypatch.setattr(xr.Dataset, "to_netcdf", broken)
    with pytest.raises(KeyboardInterrupt):
        save_results(grid_ds.isel(launch=slice(0, 3)), path)
    monkeypatch.undo()
    assert load_results(path).sizes["launch"] == 120
    assert sorted(os.listdir(tmp_path)) == ["r.nc"]
    (tmp_path / "bad.nc").write_bytes(b"not netcdf")
    with pytest.raises(ValueError, match="not a readable netCDF"):
        load_results(tmp_path / "bad.nc")


def test_method_dim_is_method_name_and_old_files_still_load(grid_ds, tmp_path):
    # ``sel(method=...)`` is xarray's inexact-selection keyword: with the dim called ``method`` the obvious
    # selection returned every method without a word.
    assert "method" not in grid_ds.dims and grid_ds.sizes["method_name"] == 3
    one = grid_ds["caught"].sel(method_name="rals")
    assert "method_name" not in one.dims and one.shape == grid_ds["caught"].shape[1:]
    # A file written before the rename (its dim is ``method``, no checksum) reads back with the new dim.
    old = grid_ds.isel(launch=slice(0, 4)).rename({"method_name": "method"})
    old.attrs |= {"format": "rals_jax.grid", "format_version": 1}
    old.to_netcdf(tmp_path / "old.nc", engine="netcdf4")
    back = load_results(tmp_path / "old.nc")
    assert "method" not in back.dims and list(back["method_name"].values) == ["classical", "rals", "oracle"]
    np.testing.assert_array_equal(back["cause"].values, grid_ds["cause"].isel(launch=slice(0, 4)).values)
    assert paired_split(back)["n"] == 4


def test_float64_grid():
    with jax.enable_x64(True):
        grid = Grid(method=("oracle",), snr_db=(40.0,), vmax_deg_s=(135.0,), switch_samples=(20,), n_launches=30)
        ds = evaluate_grid(grid, rals_jax.paper(), 2)
        assert ds["min_distance_m"].dtype == np.float64
        assert ds["p0"].dtype == np.float64
    assert jnp.zeros(()).dtype == jnp.float32


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"method": ("classical", "magic")}, "unknown method"),
        ({"snr_db": ("40",)}, "finite numbers"),
        ({"snr_db": (float("nan"),)}, "finite numbers"),
        ({"vmax_deg_s": (90.0, 0.0)}, "vmax_deg_s must be > 0"),
        ({"vmax_deg_s": (-5.0,)}, "vmax_deg_s must be > 0"),
        ({"switch_samples": ()}, "is empty"),
        ({"switch_samples": (2.5,)}, r"switch_samples. must be an integer in \[1, "),
        ({"switch_samples": (0,)}, r"switch_samples. must be an integer in \[1, "),
        ({"method": ()}, "is empty"),
        ({"snr_db": (40.0, 40.0)}, "repeated"),
        ({"n_launches": 0}, "n_launches"),
    ],
)
def test_bad_grid_is_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        Grid(**kw)


def test_bad_calls_fail_before_compiling_and_write_nothing(trained, tmp_path):
    cfg = rals_jax.paper()
    before = TRACES["grid"]
    out = tmp_path / "sweep"
    cases = [
        (Grid(switch_samples=(20, 151), method=("classical",)), None, "beyond the horizon"),
        (Grid(method=("rals",)), None, "needs? models|pass models"),
        (Grid(method=("rals",), snr_db=(40.0, 44.0)), trained, "no model trained at SNR \\[44.0\\]"),
    ]
    for grid, models, match in cases:
        with pytest.raises(ValueError, match=match):
            evaluate_grid(grid, cfg, 0, models, out_dir=out)
    other_l = rals_jax.paper(memory=10)
    with pytest.raises(ValueError, match="memory"):
        evaluate_grid(Grid(method=("rals",), snr_db=(40.0,)), other_l, 0, trained)
    with pytest.raises(TypeError):
        evaluate_grid(Grid(), cfg, "seed", trained)
    with pytest.raises(TypeError):
        evaluate_grid([("classical",)], cfg, 0)
    with pytest.raises(ValueError, match="unknown grid field"):
        evaluate_grid({"method": ["classical"], "speed": [1]}, cfg, 0)
    assert TRACES["grid"] == before
    assert not out.exists()


RESUME_GRID = Grid(
    method=("classical", "oracle"), snr_db=(40.0,), vmax_deg_s=(90.0, 135.0), switch_samples=(10, 20), n_launches=100
)


class _Crash(Exception):
    """Stands for the process dying after some chunks were written."""


def _check_resumed(out, resumed, size):
    """A resumed sweep equals the uninterrupted one; its directory is then finished, and only that sweep's."""
    chunks = out / "chunks"
    assert not list(chunks.glob("c*.npz"))  # chunks are dropped once the result is saved
    whole = evaluate_grid(RESUME_GRID, rals_jax.paper(chunk=size), 4)
    for v in DISCRETE:
        np.testing.assert_array_equal(resumed[v].values, whole[v].values, err_msg=v)
    for v in CONTINUOUS:
        np.testing.assert_allclose(resumed[v].values, whole[v].values, atol=1e-6, err_msg=v)
    # A finished directory is read back, not recomputed; another sweep is refused.
    again = evaluate_grid(RESUME_GRID, rals_jax.paper(chunk=size), 4, out_dir=out)
    np.testing.assert_array_equal(again["caught"].values, whole["caught"].values)
    with pytest.raises(ValueError, match="another sweep"):
        evaluate_grid(RESUME_GRID, rals_jax.paper(chunk=size), 5, out_dir=out)


def test_interrupted_sweep_resumes_to_the_uninterrupted_result(tmp_path):
    """In process: the sweep dies after 3 of its 13 chunks; the rerun computes only the other 10.

    Chunks of 64, as in test_one_compile_serves_every_grid (one compile for both).
    """
    out = tmp_path / "sweep"
    size = 64
    cfg = rals_jax.paper(chunk=size)

    def die_after_three(done, total):
        if done >= 3 * size:
            raise _Crash

    with pytest.raises(_Crash):
        evaluate_grid(RESUME_GRID, cfg, 4, out_dir=out, on_chunk=die_after_three)
    chunks = out / "chunks"
    assert len(list(chunks.glob("c*.npz"))) == 3  # 800 episodes in chunks of 64: 13 chunks
    assert not (out / "results.nc").exists()
    progress = []
    resumed = evaluate_grid(RESUME_GRID, cfg, 4, out_dir=out, on_chunk=lambda done, total: progress.append(done))
    # The 3 saved chunks were read back, not run again: the rerun starts at 3 chunks done.
    assert progress == [min(k * size, 800) for k in range(4, 14)]
    assert load_results(out / "results.nc").sizes["launch"] == 100
    _check_resumed(out, resumed, size)


RESUME_SCRIPT = """
import sys, time, rals_jax
from rals_jax.engine.grid import Grid, evaluate_grid
grid = Grid(method=("classical", "oracle"), snr_db=(40.0,), vmax_deg_s=(90.0, 135.0), switch_samples=(10, 20),
            n_launches=100)
slow = sys.argv[2] == "slow"
evaluate_grid(grid, rals_jax.paper(chunk=40), 4, out_dir=sys.argv[1],
              on_chunk=(lambda done, total: time.sleep(0.4)) if slow else None)
print("finished")
"""


@pytest.mark.slow
def test_killed_sweep_resumes_to_the_uninterrupted_result(tmp_path):
    """The same with a real SIGKILL of a sweep process (a kill may land mid-write)."""
    out = tmp_path / "sweep"
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    proc = subprocess.Popen([sys.executable, "-c", RESUME_SCRIPT, str(out), "slow"], env=env)
    chunks = out / "chunks"
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        if chunks.exists() and len(list(chunks.glob("c*.npz"))) >= 3:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the sweep finished before it could be interrupted"
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    n_written = len(list(chunks.glob("c*.npz")))
    assert 3 <= n_written < 20  # 800 episodes in chunks of 40: 20 chunks
    assert not (out / "results.nc").exists()
    res = subprocess.run(
        [sys.executable, "-c", RESUME_SCRIPT, str(out), "fast"], env=env, capture_output=True, text=True, timeout=600
    )
    assert res.returncode == 0, res.stderr[-2000:]
    _check_resumed(out, load_results(out / "results.nc"), 40)
