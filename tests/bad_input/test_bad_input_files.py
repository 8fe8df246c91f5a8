"""Bad input through model files, sweep files, the CLI and result/chunk files: a clear error before any work.

Nothing here trains a model: model files are built from hand-made
:class:`rals_jax.TrainedModels` objects (``train_models`` is replaced by a function
that fails the test, so a refusal is known to come before any training).
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil

import numpy as np
import pytest
from flax import serialization

import rals_jax
from rals_jax.cli.main import _out_path, main
from rals_jax.engine.grid import Grid, evaluate_grid
from rals_jax.engine.results import load_results, save_results
from rals_jax.estimate.anticipation import HEADS, Scaler, TrainedModels
from rals_jax.estimate.datasets import PAPER_SPLITS
from rals_jax.estimate.model_io import config_hash, load_models, save_models
from rals_jax.experiments.sweep import MODEL_DEFAULTS, _training_key_data, models_for, parse_sweep

CFG = rals_jax.paper()
SEED = 3
#: What models_for trains for MODEL_DEFAULTS (train_models' options) plus the key of SEED.
DEFAULT_OPTIONS = {
    "optimizer": "lbfgs",
    "max_iter": 5000,
    "patience": 250,
    "sizes": list(PAPER_SPLITS),
    "learning_rate": 0.01,
    "memory_size": 10,
    "loop": "flat",
}


def fake_trained(config=CFG, snrs=(40.0,), hidden=5, seeds=1, kind="model2", options=None) -> TrainedModels:
    """A TrainedModels of the right shapes and finite values (random weights): for file plumbing, not predictions."""
    heads = HEADS[kind]
    grid = (len(snrs), 1, seeds, len(heads))
    n_in, n_out = 6 * config.static.memory, heads[0][1] - heads[0][0]
    rng = np.random.default_rng(0)
    params = {
        "params": {
            "hidden": {"kernel": rng.normal(size=(*grid, n_in, hidden)), "bias": np.zeros((*grid, hidden))},
            "out": {"kernel": rng.normal(size=(*grid, hidden, n_out)), "bias": np.zeros((*grid, n_out))},
        }
    }
    n = len(snrs)
    scaler = Scaler(-np.ones((n, n_in)), np.ones((n, n_in)), -np.ones((n, 6)), np.ones((n, 6)))
    metrics = {k: np.zeros((*grid[:3], 3)) for k in ("train_mse", "val_mse", "test_mse")}
    curves = {
        "train_loss": np.zeros((*grid, 4)),
        "val_loss": np.zeros((*grid, 4)),
        "stop_iter": np.zeros(grid, np.int32),
        "best_iter": np.zeros(grid, np.int32),
        "best_val": np.zeros(grid),
    }
    opts = DEFAULT_OPTIONS | {"key_data": _training_key_data(SEED)} | (options or {})
    return TrainedModels(
        kind, config, np.asarray(snrs, float), np.asarray([hidden]), np.arange(seeds), hidden, params, scaler,
        metrics, curves, opts,
    )  # fmt: skip


@pytest.fixture
def no_training(monkeypatch):
    """Any training is a test failure: every refusal must come before it."""

    def boom(*a, **k):
        raise AssertionError("train_models was called")

    monkeypatch.setattr("rals_jax.estimate.training.train_models", boom)


# --------------------------------------------------------------------------- model files


def _rewrite(path, edit) -> None:
    """Apply ``edit(body)`` to a model file's body and rewrite it with a valid checksum (a well-formed file)."""
    outer = serialization.msgpack_restore(path.read_bytes())
    body = serialization.msgpack_restore(outer["body"])
    edit(body)
    raw = serialization.msgpack_serialize(body)
    outer |= {"body": raw, "sha256": hashlib.sha256(raw).hexdigest()}
    path.write_bytes(serialization.msgpack_serialize(outer))


def _set(*keys, value):
    def edit(body):
        d = body
        for k in keys[:-1]:
            d = d[k]
        d[keys[-1]] = value(d[keys[-1]]) if callable(value) else value

    return edit


def _nan_first(a):
    a = np.array(a, dtype=float)
    a.flat[0] = np.nan
    return a


def _drop_robot(body):
    del body["config"]["robot"]
    body["config_hash"] = config_hash(body["config"])


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (_set("params", "params", "hidden", "kernel", value=_nan_first), "params.hidden.kernel.*non-finite"),
        (_set("params", "params", "out", "bias", value=_nan_first), "params.out.bias.*non-finite"),
        (
            _set("params", "params", "hidden", "kernel", value=lambda a: np.asarray(a)[..., :3]),
            "params.hidden.kernel.*shape",
        ),
        (_set("params", "params", value=lambda p: {"hidden": p["hidden"]}), "params.params.*keys"),
        (_set("scaler", "x_min", value=_nan_first), "scaler.x_min.*non-finite"),
        (
            _set("scaler", "x_max", value=lambda a: np.asarray(a) - 1e9),
            "scaler.x_max.*must not be below.*negative range",
        ),
        (_set("scaler", "y_max", value=lambda a: np.asarray(a) * 0 - 1e9), "scaler.y_max.*must exceed"),
        (_set("scaler", "y_min", value=np.zeros((2, 6))), "scaler.y_min.*shape"),
        (_set("hidden", value=np.asarray([0])), "'hidden'.*\\[1, h_max = 5\\]"),
        (_set("hidden", value=np.asarray([6])), "'hidden'.*\\[1, h_max = 5\\]"),
        (_set("hidden", value="5"), "'hidden'.*numeric array"),
        (_set("snr_db", value=np.asarray([np.nan])), "'snr_db'.*non-finite"),
        (_set("seeds", value=np.asarray([-1])), "'seeds'.*>= 0"),
        (_set("h_max", value=5.5), "'h_max'.*integer in \\[1, 10000\\]"),
        (_set("h_max", value=0), "'h_max'.*integer in \\[1, 10000\\]"),
        (_set("model", value="model3"), "'model'.*one of"),
        (_set("options", value="{not json"), "'options'.*not JSON"),
        (_set("options", value="[1, 2]"), "'options'.*must be a map"),
        (_set("curves", "best_val", value=np.zeros(3)), "curves.best_val.*shape"),
        (_set("metrics", value={}), "'metrics'.*keys"),
        (lambda body: body.pop("scaler"), "missing field 'scaler'"),
        (_drop_robot, "field 'config' is malformed"),
        (_set("config", "static", "memory", value=3), "configuration hash mismatch"),
    ],
)
def test_bad_model_file_fields_are_a_value_error_naming_file_and_field(tmp_path, edit, match):
    path = tmp_path / "m.msgpack"
    save_models(path, fake_trained())
    load_models(path)  # the untouched file loads
    _rewrite(path, edit)
    with pytest.raises(ValueError, match=match) as err:
        load_models(path)
    assert "m.msgpack" in str(err.value)


def test_constant_input_feature_loads_but_a_constant_scaler_is_refused(tmp_path):
    def flatten(columns):
        def edit(body):
            sc = body["scaler"]
            x_min, x_max = np.asarray(sc["x_min"], float), np.array(sc["x_max"], float)
            x_max[..., columns] = x_min[..., columns]
            sc["x_max"] = x_max

        return edit

    path = tmp_path / "m.msgpack"
    save_models(path, fake_trained())
    _rewrite(path, flatten([0]))  # one constant feature: mapminmax keeps its gain at 1
    load_models(path)
    _rewrite(path, flatten(slice(None)))
    with pytest.raises(ValueError, match="scaler.x_max.*every column.*corrupt"):
        load_models(path)


def test_unreadable_model_files_and_refused_saves(tmp_path):
    with pytest.raises(ValueError, match="cannot read model file.*nope.msgpack"):
        load_models(tmp_path / "nope.msgpack")
    bad = fake_trained()
    bad.weights["params"]["hidden"]["kernel"][0, 0, 0, 0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="models for .*m.msgpack.*params.hidden.kernel.*non-finite"):
        save_models(tmp_path / "m.msgpack", bad)
    with pytest.raises(ValueError, match="is a directory"):
        save_models(tmp_path, fake_trained())
    assert os.listdir(tmp_path) == []  # neither a file nor a temporary one


# --------------------------------------------------------------------------- sweep files

TOML = """
seed = 3
[grid]
method = ["classical", "rals"]
snr_db = [40.0]
vmax_deg_s = [135.0]
switch_samples = [20]
n_launches = 5
"""


@pytest.mark.parametrize(
    ("old", "new", "match"),
    [
        ("seed = 3", "seed = 99999999999999999", "seed must be an integer in \\[0, 2\\*\\*32 - 1\\]"),
        ("seed = 3", "seed = 4294967296", "seed must be an integer in \\[0, 2\\*\\*32 - 1\\]"),
        ("seed = 3", 'seed = "3"', "seed must be an integer"),
        ("seed = 3", "seed = 3\nname = 5", "name must be a string"),
        ("seed = 3", "seed = 3\nconfig = 5", "\\[config\\] must be a table"),
        ("seed = 3", "seed = 3\nmodel = 5", "\\[model\\] must be a table"),
        ("seed = 3", "seed = 3\n[config]\nrobot = 5", "robot must be a table of rals_jax.config.make_robot"),
        ("seed = 3", "seed = 3\n[config]\nlaunch = 'box'", "launch must be a table"),
        ("seed = 3", "seed = 3\n[config]\nrobot = {bogus = 1}", "\\[config\\]: .*bogus"),
        ("seed = 3", "seed = 3\n[config]\nmemory = '20'", "\\[config\\] memory must be an integer, got '20'"),
        ("seed = 3", "seed = 3\n[config]\nthrow_samples = 36.0", "throw_samples must be an integer"),
        ("seed = 3", "seed = 3\n[config]\ncatch_radius_m = 'big'", "catch_radius_m must be a finite number"),
        ("seed = 3", "seed = 3\n[config]\ng = nan", "g must be a finite number"),
        ("seed = 3", "seed = 3\n[config]\nnoise = 1", "noise must be a string"),
        ("seed = 3", "seed = 3\n[config]\nwind = 1", "unknown \\[config\\] key"),
        ("seed = 3", "seed = 3\n[model]\nfile = 5", "file must be a path"),
        ("seed = 3", "seed = 3\n[model]\nhidden = '5'", "hidden must be an integer in \\[1, 1,000\\]"),
        ("seed = 3", "seed = 3\n[model]\nhidden = 0", "hidden must be an integer in \\[1, 1,000\\]"),
        ("seed = 3", "seed = 3\n[model]\nseeds = 1001", "seeds must be an integer in \\[1, 1,000\\]"),
        ("seed = 3", "seed = 3\n[model]\nmax_iter = 0", "max_iter must be an integer in \\[1, 1,000,000\\]"),
        ("seed = 3", "seed = 3\n[model]\npatience = true", "patience must be an integer"),
        ("seed = 3", "seed = 3\n[model]\nkind = 'model3'", "kind must be one of"),
        ("seed = 3", "seed = 3\n[model]\noptimizer = 'sgd'", "optimizer must be one of"),
        ("seed = 3", "seed = 3\n[model]\nfixed_snr_db = 'loud'", "fixed_snr_db must be a finite number"),
        ("seed = 3", "seed = 3\n[model]\nlayers = 2", "unknown key"),
        ("vmax_deg_s = [135.0]", "vmax_deg_s = {start = 0, stop = 100, step = 1e-9}", "more than 100,000 values"),
        ("vmax_deg_s = [135.0]", "vmax_deg_s = {start = 1, stop = 1e300, step = 1e-300}", "more than 100,000"),
        ("n_launches = 5", "n_launches = '5'", "n_launches must be an integer in \\[1, 1,000,000,000\\]"),
        ("n_launches = 5", "n_launches = 2_000_000_000", "n_launches must be an integer in \\[1, 1,000,000,000\\]"),
        ("n_launches = 5", "n_launches = 100_000_000", "at most 1,000,000,000"),  # 2 cells x 1e8 x 10 vmax
    ],
)
def test_bad_sweep_values_are_refused_with_the_allowed_range(old, new, match):
    text = TOML.replace(old, new)
    if "100_000_000" in new:
        text = text.replace("vmax_deg_s = [135.0]", "vmax_deg_s = {start = 10.0, stop = 100.0, step = 10.0}")
    with pytest.raises(ValueError, match=match):
        parse_sweep(text, "s.toml")


def test_long_axis_list_and_launch_override_are_bounded():
    many = ", ".join(str(float(i + 1)) for i in range(100_001))
    with pytest.raises(ValueError, match="100,001 values; at most 100,000"):
        parse_sweep(TOML.replace("[135.0]", f"[{many}]"))
    s = parse_sweep(TOML)
    with pytest.raises(ValueError, match="at most 1,000,000,000 episodes|episodes; at most"):
        s.with_launches(600_000_000)
    with pytest.raises(ValueError, match="integer >= 1"):
        s.with_launches(0)
    # Valid input is unchanged: robot / launch tables become make_robot / make_launch_box.
    t = parse_sweep(TOML + "[config]\nrobot = { links = [0.1, 0.3, 0.3] }\ncatch_radius_m = 0.03\n")
    assert float(t.config().params.catch_radius) == pytest.approx(0.03)


# --------------------------------------------------------------------------- models vs sweep


def _sweep_file(tmp_path, model: str = "", config: str = "") -> str:
    f = tmp_path / "s.toml"
    f.write_text(TOML + (f"[model]\n{model}\n" if model else "") + (f"[config]\n{config}\n" if config else ""))
    return str(f)


@pytest.mark.parametrize(
    ("model", "trained", "match"),
    [
        ("seeds = 3\nmax_iter = 10\npatience = 5", {}, "seeds: file 1 restart.*sweep 3.*max_iter: file 5000.*sweep 10"),
        ("optimizer = 'adam'", {}, "optimizer: file 'lbfgs', sweep 'adam'"),
        ("", {"kind": "model1"}, "kind: file 'model1', sweep 'model2'"),
        ("hidden = 4", {}, "hidden: file \\[5\\], sweep 4"),
        ("", {"snrs": (30.0,)}, "snr_db: file \\[30.0\\] dB lacks \\[40.0\\]"),
        ("", {"options": {"key_data": [1, 2]}}, "training key: file \\[1, 2\\]"),
        ("", {"options": {"sizes": [60, 30, 30]}}, "split sizes: file \\[60, 30, 30\\]"),
    ],
)
def test_cached_models_of_other_settings_are_refused_before_training(
    tmp_path, capsys, no_training, model, trained, match
):
    out = tmp_path / "D"
    out.mkdir()
    save_models(out / "models.msgpack", fake_trained(**trained))
    assert main(["sweep", _sweep_file(tmp_path, model), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("rals-jax: error: ") and err.count("\n") == 1, err
    assert "models.msgpack holds models trained with other settings" in err
    assert re.search(match, err), err
    assert sorted(os.listdir(out)) == ["models.msgpack"]


def test_cache_without_a_recorded_key_is_refused_and_a_matching_one_reused(tmp_path, no_training):
    out = tmp_path / "D"
    tr = fake_trained()
    old = TrainedModels(**{**tr.__dict__, "options": DEFAULT_OPTIONS})  # as written before keys were recorded
    save_models(out / "models.msgpack", old)
    with pytest.raises(ValueError, match="training key: not recorded.*pass it as --models"):
        models_for([40.0], CFG, SEED, None, str(out), log=lambda s: None)
    save_models(out / "models.msgpack", tr)
    logs = []
    got = models_for([40.0], CFG, SEED, None, str(out), log=logs.append)
    assert logs == [f"models: reusing {out / 'models.msgpack'}"] and got.model == "model2"
    with pytest.raises(ValueError, match="another seed"):
        models_for([40.0], CFG, SEED + 1, None, str(out), log=lambda s: None)


def test_explicit_model_file_must_match_what_the_sweep_states(tmp_path, capsys, no_training):
    f = tmp_path / "m.msgpack"
    save_models(f, fake_trained(options={"max_iter": 300}))
    # [model] kind = "model1" with a model2 file, max_iter stated and different, another noise: refused.
    for model, config, match in (
        ('kind = "model1"', "", "kind: file 'model2', sweep 'model1'"),
        ("max_iter = 5000", "", "max_iter: file 300, sweep 5000"),
        ("", 'noise = "uniform"', "config noise: file gaussian, sweep uniform"),
        ("", "memory = 10", "trained for another configuration.*memory"),
    ):
        assert (
            main(["sweep", _sweep_file(tmp_path, model, config), "--out", str(tmp_path / "o"), "--models", str(f)]) == 2
        )
        err = capsys.readouterr().err
        assert re.search(match, err), err
        assert not (tmp_path / "o").exists()
    # Not stated (max_iter), or evaluation-only (catch radius): the file is the model asked for.
    got = models_for([40.0], rals_jax.paper(catch_radius_m=0.03), 0, {"file": str(f)}, log=lambda s: None)
    assert got.options["max_iter"] == 300
    # A sweep with no rals cells needs no models.
    classical = tmp_path / "c.toml"
    classical.write_text(TOML.replace('"classical", "rals"', '"classical"'))
    assert main(["sweep", str(classical), "--out", str(tmp_path / "o"), "--models", "nope.msgpack"]) == 2
    assert "has no rals cells" in capsys.readouterr().err


def test_models_for_validates_its_table(no_training):
    for model, match in (
        ({"hidden": None}, "hidden must be an integer"),
        ({"max_iter": "5"}, "max_iter must be an integer"),
        ({"speed": 1}, "unknown key"),
    ):
        with pytest.raises(ValueError, match=match):
            models_for([40.0], CFG, 0, model)
    with pytest.raises(ValueError, match="seed must be an integer in \\[0, 2\\*\\*32 - 1\\]"):
        models_for([40.0], CFG, 2**32, dict(MODEL_DEFAULTS))
    with pytest.raises(ValueError, match="snrs must be finite"):
        models_for([float("nan")], CFG, 0)


# --------------------------------------------------------------------------- command line


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["bench", "--repeats", "0"], "argument --repeats: must be an integer in \\[1, 1,000\\], got '0'"),
        (["bench", "--sizes", "10", "0"], "argument --sizes: must be an integer in \\[1, 10,000,000\\]"),
        (["bench", "--ref-episodes", "0"], "argument --ref-episodes: must be an integer in \\[1, 1,000\\]"),
        (["bench", "--ref-episodes", "1001"], "argument --ref-episodes"),
        (["bench", "--grid", "--launches", "0"], "argument --launches"),
        (["bench", "--models", "m.msgpack"], "--models: only with --grid"),
        (["bench", "--grid", "--models", "nope.msgpack"], "--models: no model file"),
        (["bench", "--json", "."], "--json '.' is a directory"),
        (["demo", "--seed", "4294967296"], "argument --seed: must be an integer in \\[0, 4,294,967,295\\]"),
        (["demo", "--snr", "nan"], "argument --snr: must be a finite number"),
        (["demo", "--vmax", "0"], "argument --vmax: must be a finite number in \\(0, inf\\]"),
        (["demo", "--out", "no/such/dir/x.png"], "the folder .* does not exist"),
        (["demo", "--out", "x.bogus"], "unknown image format '.bogus'"),
        (["sweep", "s.toml", "--out", "o", "--launches", "0"], "argument --launches: must be an integer"),
        (["train", "--key", "99999999999999999"], "argument --key: must be an integer in \\[0, 4,294,967,295\\]"),
        (["train", "--hidden", "0"], "argument --hidden"),
        (["train", "--splits", "10", "0", "5"], "argument --splits"),
        (["train", "--out", "."], "'.' is a directory"),
    ],
)
def test_cli_bad_arguments_are_one_line_and_exit_2(tmp_path, monkeypatch, capsys, no_training, argv, match):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith(("rals-jax: error: ", "rals-jax train: error: ")), err
    assert re.search(match, err), err


def test_cli_sweep_into_an_existing_file_is_refused_before_training(tmp_path, capsys, no_training):
    out = tmp_path / "results"
    out.write_text("not a directory")
    assert main(["sweep", _sweep_file(tmp_path), "--out", str(out), "--quiet"]) == 2
    assert "is an existing file, not a results directory" in capsys.readouterr().err
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "results.nc").mkdir()
    assert main(["sweep", _sweep_file(tmp_path), "--out", str(tmp_path / "d"), "--quiet"]) == 2
    assert "results.nc must be a file" in capsys.readouterr().err


def test_cli_turns_library_type_errors_into_exit_2_and_keeps_tracebacks_for_bugs(tmp_path, monkeypatch, capsys):
    def bad(path):
        raise TypeError("grid must be a rals_jax.Grid,\n got list")

    monkeypatch.setattr("rals_jax.experiments.sweep.load_sweep", bad)
    assert main(["sweep", "s.toml", "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err == "rals-jax: error: grid must be a rals_jax.Grid, got list\n"

    def bug(path):
        raise RuntimeError("a bug")

    monkeypatch.setattr("rals_jax.experiments.sweep.load_sweep", bug)
    with pytest.raises(RuntimeError, match="a bug"):
        main(["sweep", "s.toml", "--out", str(tmp_path / "o")])
    assert main(["sweep", "-h"]) == 0


def test_demo_out_names_the_file_it_writes(tmp_path):
    assert _out_path(str(tmp_path), "demo_episode.png") == str(tmp_path / "demo_episode.png")
    assert _out_path(str(tmp_path / "ep"), "demo_episode.png") == str(tmp_path / "ep.png")
    assert _out_path(str(tmp_path / "ep.svg"), "demo_episode.png") == str(tmp_path / "ep.svg")


# --------------------------------------------------------------------------- result and chunk files

GRID = Grid(method=("classical",), snr_db=(40.0,), vmax_deg_s=(135.0,), switch_samples=(20,), n_launches=24)
SMALL = rals_jax.paper(chunk=8)


@pytest.fixture
def fast(monkeypatch):
    """evaluate_grid's store code with a stand-in for the simulation (test_grid.py checks the real one resumes).

    Compiling the episode kernel takes tens of seconds on a busy 2-core CPU;
    the store only needs outcomes that depend on the episode id, in chunks.
    Returns the keyword arguments (given launches: no sampler compile either).
    """
    import rals_jax.engine.grid as grid_mod

    def run(plan, todo, devices=None):
        for start in range(0, todo.size, 8):
            idx = todo[start : start + 8]
            yield (
                idx,
                {
                    "caught": idx % 3 == 0,
                    "cause": (idx % 3).astype(np.int8),  # a code of CAUSES (a chunk's are checked)
                    "catch_step": (idx % 7).astype(np.int16),
                    "catch_time_s": (idx * 0.01).astype(plan.dtype),
                    "min_distance_m": (idx * 0.001).astype(plan.dtype),
                    "start_time_s": (idx * 0.02).astype(plan.dtype),
                    "target_error_m": (idx * 0.003).astype(plan.dtype),
                    "has_target": idx % 2 == 0,
                },
            )

    monkeypatch.setattr(grid_mod.Plan, "run", run)
    monkeypatch.setattr(grid_mod, "exit_times", lambda p0, v0, t_ground, *a, **kw: np.zeros(len(t_ground)))
    n = GRID.n_launches
    f32 = np.float32
    launches = rals_jax.Launches(
        p0=np.tile(np.asarray([3.6, 0.0, 1.0], f32), (n, 1)),
        v0=np.tile(np.asarray([-5.0, 0.0, 3.0], f32), (n, 1)),
        tof=np.full(n, 0.7, f32),
        # The ground time of z = 1 + 3 t - g t^2 / 2 (grids check it against p0, v0).
        t_ground=np.full(n, (3.0 + np.sqrt(9.0 + 2 * 9.81 * 1.0)) / 9.81, f32),
        index=np.arange(n, dtype=np.int32),
    )
    return {"launches": launches}


class _Stop(Exception):
    pass


def _interrupted(out, kw) -> None:
    """A run stopped after its first chunk (like a killed one: chunk files, no results.nc)."""

    def stop(done, total):
        raise _Stop

    with pytest.raises(_Stop):
        evaluate_grid(GRID, SMALL, 0, out_dir=out, on_chunk=stop, **kw)
    assert list((out / "chunks").glob("c*.npz")) and not (out / "results.nc").exists()


def test_corrupt_chunks_are_recomputed_and_stale_files_cleaned(tmp_path, fast):
    whole = evaluate_grid(GRID, SMALL, 0, **fast)
    out = tmp_path / "D"
    _interrupted(out, fast)
    chunk = sorted((out / "chunks").glob("c*.npz"))[0]
    good = chunk.read_bytes()
    chunk.write_bytes(good[: len(good) // 2])  # truncated: BadZipFile inside numpy
    # Orphans of killed atomic writes, ours by name; someone else's file is left alone.
    for p in (out / ".tmp-a1.nc", out / ".tmp-b2.msgpack", out / "chunks" / ".tmp-c3.npz", out / "notes.tmp"):
        p.write_bytes(b"")
    with pytest.warns(RuntimeWarning, match="c000000.npz: corrupt chunk file .*recomputed"):
        ds = evaluate_grid(GRID, SMALL, 0, out_dir=out, **fast)
    np.testing.assert_array_equal(ds["caught"].values, whole["caught"].values)
    np.testing.assert_array_equal(ds["cause"].values, whole["cause"].values)
    assert sorted(os.listdir(out)) == ["chunks", "manifest.json", "notes.tmp", "results.nc"]
    assert os.listdir(out / "chunks") == []
    # Killed after results.nc was written: the rerun reads it back and drops the chunk files left.
    chunk.write_bytes(good)
    (out / ".tmp-d4.json").write_bytes(b"")
    again = evaluate_grid(GRID, SMALL, 0, out_dir=out, **fast)
    np.testing.assert_array_equal(again["caught"].values, whole["caught"].values)
    assert os.listdir(out / "chunks") == [] and not (out / ".tmp-d4.json").exists()
    # A corrupt results.nc names itself and says what to do.
    (out / "results.nc").write_bytes(b"CDF\x01 truncated")
    with pytest.raises(ValueError, match="results.nc' is not a readable netCDF file.*delete .*results.nc"):
        evaluate_grid(GRID, SMALL, 0, out_dir=out, **fast)


def test_malformed_chunk_is_recomputed_and_a_deleted_dir_gets_its_manifest_back(tmp_path, fast):
    whole = evaluate_grid(GRID, SMALL, 0, **fast)
    out = tmp_path / "D"
    _interrupted(out, fast)
    chunk = sorted((out / "chunks").glob("c*.npz"))[0]
    with np.load(chunk) as z:
        parts = {k: z[k] for k in z.files}
    np.savez(chunk, **(parts | {"idx": parts["idx"] + 10**6}))  # readable, ids out of range
    with pytest.warns(RuntimeWarning, match="episode ids are not in"):
        evaluate_grid(GRID, SMALL, 0, out_dir=out, **fast)
    # The directory deleted during a run comes back with its manifest.
    shutil.rmtree(out)
    calls = []

    def delete_once(done, total):
        if not calls:
            shutil.rmtree(out)
        calls.append(done)

    ds = evaluate_grid(GRID, SMALL, 0, out_dir=out, on_chunk=delete_once, **fast)
    assert (out / "manifest.json").is_file() and (out / "results.nc").is_file()
    np.testing.assert_array_equal(ds["caught"].values, whole["caught"].values)
    np.testing.assert_array_equal(
        evaluate_grid(GRID, SMALL, 0, out_dir=out, **fast)["caught"].values, whole["caught"].values
    )
    # A manifest that is JSON but not a map is refused by name.
    (out / "manifest.json").write_text("[1, 2]")
    with pytest.raises(ValueError, match="manifest.json is not a sweep manifest"):
        evaluate_grid(GRID, SMALL, 0, out_dir=out, **fast)


def test_results_files_bad_paths_and_contents(tmp_path, fast):
    ds = evaluate_grid(GRID, SMALL, 0, **fast)
    with pytest.raises(ValueError, match="no results file .*missing.nc"):
        load_results(tmp_path / "missing.nc")
    with pytest.raises(ValueError, match="is a directory"):
        (tmp_path / "d.nc").mkdir()
        save_results(ds, tmp_path / "d.nc")
    save_results(ds.drop_vars("cause"), tmp_path / "part.nc")
    with pytest.raises(ValueError, match="part.nc' is not a complete grid result.*cause"):
        load_results(tmp_path / "part.nc")
    assert sorted(os.listdir(tmp_path)) == ["d.nc", "part.nc"]


def test_evaluate_grid_refuses_a_file_as_out_dir_before_planning(tmp_path, monkeypatch):
    import rals_jax.engine.grid as grid_mod

    def no_plan(*args, **kwargs):
        raise AssertionError("planned (and compiled) before checking out_dir")

    monkeypatch.setattr(grid_mod, "plan_grid", no_plan)
    f = tmp_path / "results"
    f.write_text("not a directory")
    g = grid_mod.Grid(("classical",), (40.0,), (135.0,), (20,), 4)
    with pytest.raises(ValueError, match="is an existing file, not a results directory"):
        grid_mod.evaluate_grid(g, rals_jax.paper(), 0, out_dir=f)


def test_a_killed_model_write_leaves_nothing_behind_after_the_next_save(tmp_path):
    """A write killed mid-way (SIGKILL: no cleanup runs) leaves its temporary file; the next save of the path removes
    it, but not a fresh one (another process may be writing it) nor another file's."""
    import os
    import time

    from rals_jax.fileio import STALE_AFTER_S, temp_prefix

    path = tmp_path / "models.msgpack"
    orphan = tmp_path / f"{temp_prefix(path)}abc123.msgpack"
    fresh = tmp_path / f"{temp_prefix(path)}def456.msgpack"
    other = tmp_path / f"{temp_prefix(tmp_path / 'other.msgpack')}ghi789.msgpack"
    for p in (orphan, fresh, other):
        p.write_bytes(b"half a model")
    old = time.time() - 2 * STALE_AFTER_S
    os.utime(orphan, (old, old))
    os.utime(other, (old, old))
    rals_jax.save_models(path, fake_trained())
    assert rals_jax.load_models(path).snr_db is not None
    assert not orphan.exists() and fresh.exists() and other.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([path.name, fresh.name, other.name])
