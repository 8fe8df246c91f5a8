"""Bad input for grids and their results: each refused with a message naming it, before anything compiles.

The results-directory cases run the store with test_bad_input_files.py's
stand-in simulation (``fast``): no episode kernel is compiled here.
"""

import gc
import json
import math
import warnings

import numpy as np
import pytest
from test_bad_input_files import GRID, SMALL, _interrupted, fast  # noqa: F401 (fast is a fixture)

import rals_jax
from rals_jax.engine.grid import Grid, evaluate_grid, plan_grid
from rals_jax.engine.results import format_summary, load_results, paired_split, save_results, summarize
from rals_jax.engine.runner import TRACES
from rals_jax.engine.store import chunk_checksum

CFG = rals_jax.paper(chunk=8)

# --------------------------------------------------------------------------- grids


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 1.0, 20.0, True, "20"])
def test_switch_samples_must_be_integers_as_paper_says(bad):
    # paper() refuses 20.0 (an int S is a count of samples); a grid takes the same rule, and nan / inf
    # no longer end in int()'s own ValueError / OverflowError.
    with pytest.raises(TypeError, match=r"grid axis 'switch_samples' must be an integer in \[1, "):
        Grid(switch_samples=(bad,))
    with pytest.raises(TypeError, match=r"grid axis 'switch_samples' must be an integer"):
        Grid(axes={"method": ["classical"], "switch_samples": [20, bad]})
    with pytest.raises(TypeError, match="switch_samples must be an integer"):
        rals_jax.paper(switch_samples=bad)
    assert Grid(switch_samples=(np.int64(20), 5)).switch_samples == (20, 5)


def test_axis_typo_suggests_the_closest_name():
    with pytest.raises(ValueError, match=r"unknown grid axis 'catch_radius_m' \(did you mean 'catch_radius'\?\)"):
        Grid(axes={"method": ["classical"], "catch_radius_m": [0.02]})
    with pytest.raises(ValueError, match=r"unknown grid axis 'robot.link' \(did you mean 'robot.links'\?\)"):
        Grid(axes={"method": ["classical"], "robot.link": [(0.4, 0.4, 0.4)]})
    with pytest.raises(ValueError, match=r"unknown grid axis 'zzz'; valid axes: method, vmax_deg_s"):
        Grid(axes={"method": ["classical"], "zzz": [1.0]})
    with pytest.raises(ValueError, match=r"unknown grid field\(s\): \['snr'\] \(did you mean 'snr_db' for 'snr'\?\)"):
        Grid.from_dict({"method": ["classical"], "snr": [40.0]})


@pytest.mark.parametrize(
    ("devices", "error", "match"),
    [
        ([], ValueError, "devices must name at least one device"),
        (["cpu"], TypeError, "devices must be jax devices .*not names.*'cpu'"),
        ("cpu", TypeError, "devices must be a sequence of jax devices"),
        (3, TypeError, "devices must be a sequence of jax devices"),
    ],
)
def test_bad_devices_are_refused_before_compiling(devices, error, match):
    import jax

    before = dict(TRACES)
    with pytest.raises(error, match=match):
        evaluate_grid(Grid(axes={"method": ["classical"]}, n_launches=8), CFG, 0, devices=devices)
    assert dict(TRACES) == before
    dev = jax.local_devices()[0]
    with pytest.raises(ValueError, match="devices lists a device more than once"):
        plan_grid(Grid(axes={"method": ["classical"]}, n_launches=8), CFG, 0, devices=[dev, dev])


def test_a_grid_too_large_to_hold_is_refused_with_its_size():
    grid = Grid(axes={"method": ["classical", "oracle"], "snr_db": [30.0, 40.0]}, n_launches=2_500_000_000)
    before = dict(TRACES)
    with pytest.raises(
        ValueError,
        match=r"4 cells x 2,500,000,000 launches = 10,000,000,000 episodes; at most 1,000,000,000 are allowed",
    ):
        evaluate_grid(grid, CFG, 0)
    assert dict(TRACES) == before


@pytest.mark.parametrize("fn", [summarize, format_summary, paired_split])
def test_reductions_say_they_expect_a_grid_result(fn):
    import xarray as xr

    name = fn.__name__
    with pytest.raises(TypeError, match=f"{name} expects a grid result: the xarray.Dataset of rals_jax.evaluate_grid"):
        fn({"caught": 1})
    with pytest.raises(ValueError, match=rf"{name} expects a grid result.*no variable\(s\) \['caught'"):
        fn(xr.Dataset({"x": ("launch", np.zeros(3))}))


# --------------------------------------------------------------------------- results directories


def _chunk(out):
    return sorted((out / "chunks").glob("c*.npz"))[0]


def test_chunk_checksum_and_value_ranges_are_checked(tmp_path, fast):  # noqa: F811
    whole = evaluate_grid(GRID, SMALL, 0, **fast)
    out = tmp_path / "D"
    for i, (change, match) in enumerate(
        [
            (lambda p: {"caught": ~p["caught"]}, "its checksum does not match its contents"),
            (lambda p: {"cause": np.full_like(p["cause"], 99)}, r"cause outside \[0, 3\)"),
            (lambda p: {"catch_step": np.full_like(p["catch_step"], 150)}, r"catch_step outside \[-1, 150\)"),
            (lambda p: {"checksum": np.asarray("0" * 64)}, "its checksum does not match"),
        ]
    ):
        d = out / str(i)
        _interrupted(d, fast)
        parts = _load(_chunk(d))
        new = parts | change(parts)
        if i in (1, 2):  # values out of range are refused even with a checksum that matches them
            new["checksum"] = np.asarray(chunk_checksum(str(parts["fingerprint"]), parts["idx"], new))
        np.savez(_chunk(d), **new)
        with pytest.warns(RuntimeWarning, match=f"c000000.npz: corrupt chunk file .*{match}.*recomputed"):
            ds = evaluate_grid(GRID, SMALL, 0, out_dir=d, **fast)
        for v in ("caught", "cause", "catch_step"):
            np.testing.assert_array_equal(ds[v].values, whole[v].values, err_msg=f"{i} {v}")
    # A chunk written without a checksum (an older rals_jax) is recomputed too.
    d = out / "old"
    _interrupted(d, fast)
    parts = _load(_chunk(d))
    np.savez(_chunk(d), **{k: v for k, v in parts.items() if k != "checksum"})
    with pytest.warns(RuntimeWarning, match="carries no checksum"):
        evaluate_grid(GRID, SMALL, 0, out_dir=d, **fast)


def _load(path):
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def test_a_truncated_chunk_leaves_no_file_open(tmp_path, fast):  # noqa: F811
    out = tmp_path / "D"
    _interrupted(out, fast)
    chunk = _chunk(out)
    chunk.write_bytes(chunk.read_bytes()[:100])
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        evaluate_grid(GRID, SMALL, 0, out_dir=out, **fast)
        gc.collect()
    assert any("corrupt chunk file" in str(w.message) for w in seen)
    leaks = [str(w.message) for w in seen if issubclass(w.category, ResourceWarning) and "c000000" in str(w.message)]
    assert leaks == []


def test_an_edited_manifest_is_refused_though_its_fingerprint_matches(tmp_path, fast):  # noqa: F811
    out = tmp_path / "D"
    _interrupted(out, fast)
    manifest = out / "manifest.json"
    good = json.loads(manifest.read_text())
    for field, value in [("seed", 7), ("n_episodes", 1), ("grid", {"n_launches": 3}), ("extra", 1)]:
        manifest.write_text(json.dumps(good | {field: value}))
        with pytest.raises(ValueError, match=rf"manifest.json: field\(s\) \['{field}'\] do not match this sweep"):
            evaluate_grid(GRID, SMALL, 0, out_dir=out, **fast)
    manifest.write_text(json.dumps(good))
    evaluate_grid(GRID, SMALL, 0, out_dir=out, **fast)


def test_an_edited_results_file_fails_its_checksum(tmp_path, fast):  # noqa: F811
    out = tmp_path / "D"
    ds = evaluate_grid(GRID, SMALL, 0, out_dir=out, **fast)
    back = load_results(out / "results.nc")
    assert back.attrs["checksum"].startswith("sha256:")
    # Edit one outcome and keep every attribute, as a hand edit of the file would.
    edited = back.copy(deep=True)
    edited["caught"][0, 0, 0, 0, 0] = ~edited["caught"][0, 0, 0, 0, 0]
    edited.to_netcdf(out / "results.nc", engine="netcdf4")
    with pytest.raises(ValueError, match="results.nc': its checksum does not match its contents"):
        load_results(out / "results.nc")
    with pytest.raises(ValueError, match="checksum does not match its contents.*delete .*results.nc to recompute"):
        evaluate_grid(GRID, SMALL, 0, out_dir=out, **fast)
    save_results(ds, out / "results.nc")  # a good file again
    np.testing.assert_array_equal(evaluate_grid(GRID, SMALL, 0, out_dir=out, **fast)["caught"], ds["caught"])


def test_a_sweep_resumes_with_another_chunk_size(tmp_path, fast):  # noqa: F811
    # Outcomes do not depend on static.chunk, so it is not part of the sweep's fingerprint.
    whole = evaluate_grid(GRID, SMALL, 0, **fast)
    out = tmp_path / "D"
    _interrupted(out, fast)
    other = rals_jax.paper(chunk=16)
    ds = evaluate_grid(GRID, other, 0, out_dir=out, **fast)
    np.testing.assert_array_equal(ds["caught"].values, whole["caught"].values)
    from rals_jax.engine.store import check_sweep_dir

    check_sweep_dir(out, GRID, other, 0)  # the pre-training check agrees


def test_reproduce_out_onto_a_file_is_a_clear_error_on_stderr(tmp_path, capsys):
    from rals_jax.cli.reproduce import run_reproduce

    f = tmp_path / "a_file"
    f.write_text("")
    args = type("A", (), {"out": str(f), "launches": 8, "seed": 0, "models": None, "small": True})()
    args.max_iter, args.progress, args.model_studies, args.beyond = None, False, False, False
    assert run_reproduce(args) == 2
    io = capsys.readouterr()
    assert "is an existing file, not a directory" in io.err and "error" not in io.out


def test_a_directory_written_before_chunk_left_the_fingerprint_still_resumes(tmp_path, fast):  # noqa: F811
    from rals_jax.estimate.model_io import config_hash, config_to_dict

    whole = evaluate_grid(GRID, SMALL, 0, **fast)
    plan = plan_grid(GRID, SMALL, 0, launches=fast["launches"])
    assert plan.legacy_fingerprint != plan.fingerprint()
    out = tmp_path / "D"
    _interrupted(out, fast)
    manifest = out / "manifest.json"
    legacy = {"fingerprint": plan.legacy_fingerprint, "config_hash": config_hash(config_to_dict(SMALL))}
    manifest.write_text(json.dumps(json.loads(manifest.read_text()) | legacy))
    from rals_jax.engine.store import check_sweep_dir

    check_sweep_dir(out, GRID, SMALL, 0)  # the pre-training check accepts its config_hash too
    with pytest.raises(ValueError, match="holds another sweep"):
        check_sweep_dir(out, GRID, SMALL, 1)
    ds = evaluate_grid(GRID, SMALL, 0, out_dir=out, **fast)
    np.testing.assert_array_equal(ds["caught"].values, whole["caught"].values)
    # Its results.nc as the older rals_jax wrote it: that fingerprint, no checksum, the dim ``method``.
    old = load_results(out / "results.nc").rename({"method_name": "method"})
    old.attrs = {k: v for k, v in old.attrs.items() if k != "checksum"} | {"fingerprint": plan.legacy_fingerprint}
    old.to_netcdf(out / "results.nc", engine="netcdf4")
    back = evaluate_grid(GRID, SMALL, 0, out_dir=out, **fast)
    np.testing.assert_array_equal(
        back["caught"].sel(method_name="classical"), whole["caught"].sel(method_name="classical")
    )
    # With another chunk size the legacy fingerprint (which held static.chunk) is another sweep's, as it was.
    with pytest.raises(ValueError, match="holds another sweep"):
        evaluate_grid(GRID, rals_jax.paper(chunk=16), 0, out_dir=out, **fast)


# --------------------------------------------------------------------------- the same rules as simulate


class _Reached(Exception):
    """make_plan was reached: every check before it passed."""


@pytest.fixture
def stop_at_plan(monkeypatch):
    import rals_jax.engine.grid as grid_mod

    def plan(*a, **k):
        raise _Reached

    monkeypatch.setattr(grid_mod, "make_plan", plan)


def test_grids_take_keys_and_refuse_stages_and_launches_as_simulate_does(stop_at_plan):
    import jax
    from test_bad_input_api import LAUNCHES, _command_two

    from rals_jax.engine.grid import key_data_of

    # A legacy uint32 (2,) PRNGKey is the same key as jax.random.key of its seed.
    np.testing.assert_array_equal(key_data_of(jax.random.PRNGKey(3)), key_data_of(jax.random.key(3)))
    with pytest.raises(TypeError, match="key must be one PRNG key"):
        key_data_of(np.zeros(3, np.uint32))
    grid = Grid(axes={"method": ["classical"]}, n_launches=len(LAUNCHES))
    with pytest.raises(_Reached):
        evaluate_grid(grid, CFG, jax.random.PRNGKey(0), launches=LAUNCHES)
    mine = rals_jax.Method("two_joints", controller=rals_jax.Controller("two", _command_two))
    with pytest.raises(ValueError, match=r"controller Controller\('two'\)\.command must return 3 joint velocities"):
        evaluate_grid(Grid(axes={"method": [mine]}, n_launches=4), CFG, 0)
    off = LAUNCHES.replace(t_ground=LAUNCHES.t_ground + 0.1)
    with pytest.raises(ValueError, match="t_ground"):
        evaluate_grid(grid, CFG, 0, launches=off)


def test_one_predictor_for_a_grid_at_another_snr_warns_naming_both(stop_at_plan):
    from test_bad_input_files import fake_trained

    from rals_jax.estimate.anticipation import SNRMismatchWarning

    pred = rals_jax.make_predictor(fake_trained(snrs=(40.0, 30.0)), snr_index=1)  # trained at 30 dB
    grid = Grid(axes={"method": ["rals"], "snr_db": [30.0, 40.0]}, n_launches=4)
    with pytest.warns(SNRMismatchWarning, match="trained at 30 dB but the run's SNR is 40 dB") as got:
        with pytest.raises(_Reached):
            evaluate_grid(grid, CFG, 0, pred)
    assert len(got) == 1
    with pytest.raises(TypeError, match="model_snr_db"):
        evaluate_grid(grid, CFG, 0, fake_trained(snrs=(40.0, 30.0)), model_snr_db="40")


def test_axis_values_may_be_numpy_or_jax_arrays_and_scalars():
    import jax.numpy as jnp

    want = Grid(axes={"method": ["classical"], "snr_db": [30.0, 40.0], "switch_samples": [20, 30]})
    for snr, s in (
        (np.array([30.0, 40.0]), np.array([20, 30])),
        (jnp.array([30.0, 40.0]), jnp.array([20, 30])),
        ((np.float32(30), jnp.float32(40)), (jnp.int32(20), np.int64(30))),
    ):
        got = Grid(axes={"method": ["classical"], "snr_db": snr, "switch_samples": s})
        assert got["snr_db"] == want["snr_db"] and got["switch_samples"] == want["switch_samples"]
    with pytest.raises(TypeError, match="switch_samples' must be an integer"):
        Grid(axes={"method": ["classical"], "switch_samples": jnp.array([20.5])})
