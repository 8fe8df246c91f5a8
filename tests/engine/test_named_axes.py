"""Any traced parameter as a grid axis: cells equal per-cell simulate, dims and units, files, bad axes."""

import jax
import numpy as np
import pytest

import rals_jax
from rals_jax.config import make_robot
from rals_jax.engine.axes import Grid, axis_names
from rals_jax.engine.grid import evaluate_grid
from rals_jax.engine.results import format_summary, load_results, save_results, summarize
from rals_jax.engine.runner import TRACES
from rals_jax.experiments.sweep import parse_sweep

DISCRETE = ("caught", "cause", "catch_step", "has_target")
CONTINUOUS = ("catch_time_s", "min_distance_m", "start_time_s", "target_error_m")
N = 96
CFG = rals_jax.paper(chunk=128)


def _noise_key(seed):
    return jax.random.fold_in(jax.random.key(seed), 1)


def _same(cell, out, atol=1e-6):
    for v in DISCRETE:
        np.testing.assert_array_equal(cell[v].values, np.asarray(getattr(out, v)), err_msg=v)
    for v in CONTINUOUS:
        np.testing.assert_allclose(cell[v].values, np.asarray(getattr(out, v)), rtol=1e-5, atol=atol, err_msg=v)


@pytest.fixture(scope="module")
def radius_vmax():
    grid = Grid(
        axes={"method": ["classical", "oracle"], "catch_radius": [0.01, 0.04], "vmax_deg_s": [90.0, 180.0]},
        n_launches=N,
    )
    return evaluate_grid(grid, CFG, 7)


def test_catch_radius_by_vmax_equals_per_cell_simulate(radius_vmax):
    ds = radius_vmax
    assert ds["caught"].dims == ("method_name", "catch_radius", "vmax_deg_s", "launch")
    assert ds["catch_radius"].attrs["units"] == "m" and ds["vmax_deg_s"].attrs["units"] == "deg/s"
    launches = rals_jax.sample_launches(jax.random.fold_in(jax.random.key(7), 0), N, CFG)
    for method in ("classical", "oracle"):
        for r in (0.01, 0.04):
            for vm in (90.0, 180.0):
                cfg = rals_jax.paper(chunk=128, catch_radius_m=r, vmax_deg_s=vm)
                out = rals_jax.simulate(_noise_key(7), launches, cfg, method)
                _same(ds.sel({"method_name": method, "catch_radius": r, "vmax_deg_s": vm}), out)
    # The axis does something: a larger radius catches at least as often, launch by launch is not
    # guaranteed (the arm moves the same way), but in total it must catch more here.
    rate = ds["caught"].mean("launch")
    assert float(rate.sel({"catch_radius": 0.04}).mean()) > float(rate.sel({"catch_radius": 0.01}).mean())


def test_vector_axis_robot_links_round_trips(tmp_path):
    links = [(0.10, 0.30, 0.30), (0.10, 0.36, 0.34)]
    grid = Grid(axes={"method": ["oracle"], "robot.links": links}, n_launches=N)
    ds = evaluate_grid(grid, CFG, 3)
    assert ds["caught"].dims == ("method_name", "robot.links", "launch")
    np.testing.assert_allclose(ds["robot.links_value"].values, np.asarray(links))
    assert ds["robot.links_value"].attrs["units"] == "m"
    launches = rals_jax.sample_launches(jax.random.fold_in(jax.random.key(3), 0), N, CFG)
    for i, lk in enumerate(links):
        cfg = rals_jax.paper(chunk=128, robot=make_robot(links=lk))
        _same(
            ds.isel({"robot.links": i}).sel({"method_name": "oracle"}),
            rals_jax.simulate(_noise_key(3), launches, cfg, "oracle"),
        )
    path = tmp_path / "links.nc"
    save_results(ds, path)
    back = load_results(path)
    np.testing.assert_array_equal(back["caught"].values, ds["caught"].values)
    np.testing.assert_allclose(back["robot.links_value"].values, np.asarray(links))
    assert "robot.links" in format_summary(ds)


def test_axes_form_of_the_paper_axes_equals_the_paper_form():
    paper_form = Grid(("classical", "oracle"), (30.0, 40.0), (135.0,), (10,), n_launches=N)
    axes_form = Grid(
        axes={"switch_samples": [10], "method": ["classical", "oracle"], "snr_db": [30.0, 40.0]}, n_launches=N
    )
    a = evaluate_grid(paper_form, CFG, 11)
    b = evaluate_grid(axes_form, CFG, 11)
    assert b["caught"].dims == ("switch_samples", "method_name", "snr_db", "launch")
    for v in (*DISCRETE, *CONTINUOUS):
        np.testing.assert_array_equal(
            a[v].isel({"vmax_deg_s": 0}).transpose("switch_samples", "method_name", "snr_db", "launch").values,
            b[v].values,
            err_msg=v,
        )
    s = summarize(b)
    assert set(s["success_rate"].dims) == {"switch_samples", "method_name", "snr_db"}


def test_unknown_and_unsweepable_axes_are_refused_with_the_valid_names():
    with pytest.raises(ValueError, match="unknown grid axis 'catch_radius_m'.*catch_radius") as e:
        Grid(axes={"method": ["classical"], "catch_radius_m": [0.02]})
    assert "robot.links" in str(e.value) and "vmax_deg_s" in str(e.value)
    with pytest.raises(ValueError, match="needs a 'method' axis"):
        Grid(axes={"catch_radius": [0.02]})
    with pytest.raises(ValueError, match="same field"):
        Grid(axes={"method": ["classical"], "vmax": [2.0], "vmax_deg_s": [90.0]})
    with pytest.raises(ValueError, match="values of 3"):
        Grid(axes={"method": ["classical"], "robot.links": [0.3]})
    names = set(axis_names())
    assert names >= {"method", "snr_db", "vmax_deg_s", "switch_samples", "catch_radius", "robot.links", "g"}
    assert names >= {"launch.tf_hi", "launch.release_lo", "launch.landing_hi"}


@pytest.mark.parametrize(
    "axis, value, paper_kw, match",
    [
        ("catch_radius", 0.0, {"catch_radius_m": 0.0}, "catch_radius_m must be"),
        ("catch_radius", 2.0, {"catch_radius_m": 2.0}, "catch_radius_m must be"),
        ("vmax_deg_s", -5.0, {"vmax_deg_s": -5.0}, "vmax_deg_s must be"),
        ("hold_tol", 0.0, {"hold_tol_m": 0.0}, "hold_tol_m must be"),
        ("snr_db", 400.0, {"snr_db": 400.0}, "snr_db must be"),
        ("switch_samples", 151, {"switch_samples": 151}, "switch_samples"),
        ("robot.links", (0.1, -0.3, 0.3), {"robot": "links"}, "link lengths must be > 0"),
        ("robot.q0", (0.0, 3.0, 1.0), {"robot": "q0"}, "q0 .* must lie strictly inside the joint limits"),
        ("g", 0.0, {"g": 0.0}, "g must be"),
        ("launch.tf_hi", 0.3, {"launch": "tf_hi"}, "flight time range must satisfy"),
        ("launch.release_lo", (3.8, -0.1, 0.8), {"launch": "release_lo"}, "release box inverted"),
    ],
)
def test_a_value_paper_refuses_is_refused_the_same_way_before_compiling(axis, value, paper_kw, match):
    # paper() (or make_robot) refuses it with this message ...
    with pytest.raises(ValueError, match=match):
        if "launch" in paper_kw:
            from rals_jax.config import make_launch_box

            make_launch_box(**{paper_kw["launch"]: value})
        elif "robot" in paper_kw:
            field = paper_kw["robot"]
            deg = np.degrees(value) if field == "q0" else value
            make_robot(**{("q0_deg" if field == "q0" else field): deg})
        else:
            rals_jax.paper(**paper_kw)
    # ... and so does the grid, before any kernel is traced.
    before = dict(TRACES)
    with pytest.raises(ValueError, match=match):
        evaluate_grid(Grid(axes={"method": ["classical"], axis: [value]}, n_launches=4), CFG, 0)
    assert dict(TRACES) == before


def test_sweep_file_with_grid_axes():
    text = """
name = "radius"
seed = 1
[grid]
n_launches = 50
[grid.axes]
method = ["classical"]
catch_radius = { start = 0.01, stop = 0.03, step = 0.01 }
"robot.links" = [[0.1, 0.3, 0.3]]
"""
    sweep = parse_sweep(text)
    assert sweep.grid.names == ("method", "catch_radius", "robot.links")
    assert sweep.grid["catch_radius"] == (0.01, 0.02, 0.03)
    assert Grid.from_dict(sweep.grid.to_dict()) == sweep.grid
    with pytest.raises(ValueError, match="unknown grid axis 'radius'"):
        parse_sweep(text.replace("catch_radius =", "radius ="))
    with pytest.raises(ValueError, match="catch_radius_m must be"):
        parse_sweep(text.replace("stop = 0.03", "stop = 3.0").replace("step = 0.01", "step = 1.0"))


def test_one_compile_serves_grids_over_any_scalar_axes():
    """Every traced scalar is a per-episode input already: sweeping one compiles nothing new."""
    la = rals_jax.sample_launches(jax.random.key(1), 8, CFG)
    evaluate_grid(Grid(("classical",), n_launches=8), CFG, 0, launches=la)  # the paper-form program
    before = TRACES["grid"]
    for axes in (
        {"method": ["classical", "oracle"], "catch_radius": [0.01, 0.03], "hold_tol": [0.001, 0.004]},
        {"method": ["oracle"], "noise_pos_m": [0.0], "robot.dls_lambda": [0.02, 0.08], "snr_db": [20.0]},
    ):
        evaluate_grid(Grid(axes=axes, n_launches=8), CFG, 0, launches=la)
    assert TRACES["grid"] == before, "a scalar axis recompiled the rollout"
    # robot.base: a vector field no other test of this file sweeps (its program is new here).
    base = [(0.0, 0.0, 1.7)]
    evaluate_grid(Grid(axes={"method": ["oracle"], "robot.base": base}, n_launches=8), CFG, 0, launches=la)
    once = TRACES["grid"]
    assert once == before + 1, "a vector axis compiles its set of fields once"
    base = [(0.0, 0.0, 1.72)]
    evaluate_grid(Grid(axes={"method": ["oracle"], "robot.base": base}, n_launches=8), CFG, 0, launches=la)
    assert TRACES["grid"] == once


def test_every_shipped_sweep_file_loads():
    import pathlib

    from rals_jax.experiments.sweep import load_sweep

    files = sorted((pathlib.Path(__file__).resolve().parents[2] / "sweeps").glob("*.toml"))
    assert len(files) >= 5
    for f in files:
        s = load_sweep(f)
        assert s.grid.n_episodes > 0
    radius = load_sweep(files[0].parent / "catch_radius.toml")
    assert radius.grid.names == ("method", "catch_radius", "vmax_deg_s") and radius.grid.n_cells == 24


def test_chunk_override_changes_nothing_and_bad_chunks_are_refused():
    from rals_jax.engine.runner import chunk_size

    la = rals_jax.sample_launches(jax.random.key(8), 40, CFG)
    a = rals_jax.simulate(jax.random.key(9), la, CFG, "oracle")
    b = rals_jax.simulate(jax.random.key(9), la, CFG, "oracle", chunk=16)
    for v in DISCRETE:
        np.testing.assert_array_equal(np.asarray(getattr(a, v)), np.asarray(getattr(b, v)), err_msg=v)
    g = Grid(axes={"method": ["classical"], "vmax_deg_s": [90.0, 180.0]}, n_launches=40)
    x = evaluate_grid(g, CFG, 2, launches=la)
    y = evaluate_grid(g, CFG, 2, launches=la, chunk=16)
    for v in DISCRETE:
        np.testing.assert_array_equal(x[v].values, y[v].values, err_msg=v)
    assert chunk_size(CFG.static) == CFG.static.chunk  # CPU: the configuration's chunk
    for bad in (0, -1, 2**21, 1.5, True):
        with pytest.raises(ValueError, match="chunk must be an integer"):
            rals_jax.simulate(jax.random.key(9), la, CFG, "oracle", chunk=bad)
        with pytest.raises(ValueError, match="chunk must be an integer"):
            evaluate_grid(g, CFG, 2, launches=la, chunk=bad)


def test_launch_box_and_gravity_axes_draw_one_launch_set_per_value():
    """A grid over launch.tf_hi x g equals, cell by cell, launches drawn with that box and g, then simulate."""
    from rals_jax.config import make_launch_box

    grid = Grid(axes={"method": ["classical", "oracle"], "launch.tf_hi": [1.0, 1.5], "g": [9.0, 9.81]}, n_launches=48)
    ds = evaluate_grid(grid, CFG, 4)
    assert ds["p0"].dims == ("launch.tf_hi", "g", "launch", "xyz")
    assert ds["launch.tf_hi"].attrs["units"] == "s" and ds["g"].attrs["units"] == "m/s^2"
    for tf_hi in (1.0, 1.5):
        for g in (9.0, 9.81):
            cfg = rals_jax.paper(chunk=128, g=g, launch=make_launch_box(tf_hi=tf_hi))
            la = rals_jax.sample_launches(jax.random.fold_in(jax.random.key(4), 0), 48, cfg)
            at = {"launch.tf_hi": tf_hi, "g": g}
            np.testing.assert_array_equal(ds["p0"].sel(at).values, np.asarray(la.p0))
            assert float(np.asarray(la.t_ground).max()) <= tf_hi + 1e-6
            for m in ("classical", "oracle"):
                # g traced per episode instead of a constant: the target error's Newton search on the
                # path rounds differently in float32 (measured: 1.3e-6 m once, on a 2 mm distance).
                _same(ds.sel(at | {"method_name": m}), rals_jax.simulate(_noise_key(4), la, cfg, m), atol=1e-5)
    # The sets differ (another box, another gravity).
    a, b = ({"launch.tf_hi": t, "g": 9.81} for t in (1.0, 1.5))
    assert not np.array_equal(ds["p0"].sel(a).values, ds["p0"].sel(b).values)
    with pytest.raises(ValueError, match="cannot be given"):
        evaluate_grid(grid, CFG, 4, launches=rals_jax.sample_launches(jax.random.key(0), 48, CFG))
