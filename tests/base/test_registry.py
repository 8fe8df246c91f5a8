"""The one parameter registry (rals_jax.registry, issue #24): everything about a field is derived from it.

- every leaf of Params and StaticConfig round-trips through the configuration
  dict and changes the hash when it changes (``static.chunk`` is deliberately
  outside the sweep's hash, and only there);
- a parameter added to the registry, in a fresh interpreter, becomes a Params
  leaf, a ``paper()`` keyword, a grid axis, a sweep-file ``[config]`` key, a
  CLI number argument and part of the hash, with no other edit;
- the hashes existing model files and results directories carry are pinned.
"""

import dataclasses
import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import rals_jax
from rals_jax import registry
from rals_jax.config import (
    HI_OPEN,
    MAX_HORIZON_STEPS,
    TRACED_RANGES,
    Params,
    StaticConfig,
    config_from_dict,
    config_hash,
    config_to_dict,
    get_path,
    param_paths,
    replace_path,
)
from rals_jax.engine import axes
from rals_jax.engine.store import _legacy_config_hash, sweep_config_hash
from rals_jax.sim.episode import BASE_PATHS

CFG = rals_jax.paper()

# The hashes rals_jax computed before the registry (commit 6bcc7cb): model files and results directories
# carry them. A change here is a file-format change: every existing model file would be refused as corrupt
# (its stored configuration hash no longer validates) and every results directory as another sweep.
PAPER_HASH = "b13725174b021f419897c001d602639e16166ea14dd82f85ecff5ebe31f3625d"
PAPER_SWEEP_HASH = "fc671812dd6a3d52bd1e0c2967239148aeb3ef15bf85aafaf2c8dcb4de26ceef"
WORLD = dict(drag_k=0.1, latency_s=0.02, drop_p=0.1, prior_scale=2.0, throw_var=0.5, drag_substeps=8, chunk=100)
WORLD_HASH = "f30afb3f7641572660304ccba26ddd02eca44992b462f7b8a12aa420d3368b4f"
WORLD_SWEEP_HASH = "da029fb16b31b39df19ade1f2c3dea2e4b835e5d31b30f10ad1debea96a0af5e"
FORMAT_CHANGE = (
    "the configuration hash changed: that is a change of the model-file and results-directory format "
    "(existing files would no longer match); give the new field since=registry.LATER and a default, or bump "
    "the format version and say so in docs/algorithm.md"
)


@pytest.mark.parametrize(
    "kw, full, sweep",
    [({}, PAPER_HASH, PAPER_SWEEP_HASH), (WORLD, WORLD_HASH, WORLD_SWEEP_HASH)],
    ids=["paper", "world"],
)
def test_hashes_are_those_existing_files_carry(kw, full, sweep):
    cfg = rals_jax.paper(**kw)
    assert config_hash(config_to_dict(cfg)) == full, FORMAT_CHANGE
    assert _legacy_config_hash(cfg) == full, FORMAT_CHANGE
    assert sweep_config_hash(cfg) == sweep, FORMAT_CHANGE


def test_a_changed_hash_is_refused_not_reused(tmp_path):
    """A model file whose stored configuration no longer hashes to its recorded hash is refused, naming it."""
    from flax import serialization

    from rals_jax.estimate.model_io import load_models

    src = "tests/golden/golden_model.msgpack"
    outer = serialization.msgpack_restore(open(src, "rb").read())
    body = serialization.msgpack_restore(outer["body"])
    assert body["config_hash"] == config_hash(body["config"])  # the golden file validates as it is
    body["config_hash"] = "0" * 64  # what a format change would look like to an old file
    import hashlib

    body_bytes = serialization.msgpack_serialize(body)
    outer |= {"body": body_bytes, "sha256": hashlib.sha256(body_bytes).hexdigest()}
    bad = tmp_path / "m.msgpack"
    bad.write_bytes(serialization.msgpack_serialize(outer))
    with pytest.raises(ValueError, match="configuration hash mismatch"):
        load_models(bad)


def test_golden_model_file_still_loads():
    from rals_jax.estimate.model_io import load_models

    tr = load_models("tests/golden/golden_model.msgpack")
    assert tr.config.static == CFG.static


# --------------------------------------------------------------------------- every leaf


#: A valid other value of each leaf of the robot and the launch box (SI); their checks are make_robot's and
#: make_launch_box's, across leaves.
PART_CHANGES = {
    "robot.base": (0.1, 0.0, 1.7),
    "robot.links": (0.1, 0.35, 0.3),
    "robot.lower": (-2.6, -1.8, 0.05),
    "robot.upper": (2.6, 1.8, 2.3),
    "robot.q0": (0.1, 0.8, 1.5),
    "robot.dls_lambda": 0.06,
    "robot.dls_w0": 0.004,
    "launch.release_lo": (3.55, -0.1, 0.8),
    "launch.release_hi": (3.75, 0.15, 1.4),
    "launch.landing_lo": (-2.5, -1.0),
    "launch.landing_hi": (0.0, 1.1),
    "launch.tf_lo": 0.55,
    "launch.tf_hi": 1.4,
    "launch.apex_max": 2.9,
    "launch.tof_min": 0.45,
    "launch.tof_max": 1.1,
}


def _changed(path: str, value):
    """A valid value of the leaf at ``path`` other than ``value`` (SI): a scalar moves toward its upper bound."""
    f = registry.BY_PATH[path]
    if f.part is not None:
        return np.asarray(PART_CHANGES[path], float) if f.shape else PART_CHANGES[path]
    if f.integer:
        return int(value) + 1
    paper_value = f.from_si(float(value))
    return 0.5 * (paper_value + min(f.hi, paper_value + 1.0)) * f.scale


def _rebuilt(params):
    """``params`` through the public checks (paper()'s, make_robot's, make_launch_box's)."""
    rals_jax.config.check_params(params, CFG.static)
    for name in param_paths(params):
        axes.check_axis_value(name, np.asarray(get_path(params, name)).tolist(), CFG.replace(params=params))
    return CFG.replace(params=params)


def _same_dict(a: dict, b: dict) -> None:
    """Equal configuration dicts; floats to 1e-15 (the joint limits go through degrees and back, 1 ulp)."""
    assert a.keys() == b.keys()
    for k in a:
        if isinstance(a[k], dict):
            _same_dict(a[k], b[k])
        elif isinstance(a[k], str):
            assert a[k] == b[k], k
        else:
            np.testing.assert_allclose(a[k], b[k], rtol=1e-15, atol=0, err_msg=k)


@pytest.mark.parametrize("path", list(param_paths(CFG.params)))
def test_every_params_leaf_round_trips_and_is_hashed(path):
    assert path in registry.BY_PATH, f"Params leaf {path} has no registry entry"
    cfg = _rebuilt(replace_path(CFG.params, path, _changed(path, get_path(CFG.params, path))))
    back = config_from_dict(json.loads(json.dumps(config_to_dict(cfg))))
    np.testing.assert_allclose(np.asarray(get_path(back.params, path)), np.asarray(get_path(cfg.params, path)))
    _same_dict(config_to_dict(back), config_to_dict(cfg))
    assert config_hash(config_to_dict(cfg)) != PAPER_HASH
    assert sweep_config_hash(cfg) != PAPER_SWEEP_HASH


STATIC_CHANGES = {
    "dt": 0.02,
    "throw_samples": 40,
    "memory": 10,
    "horizon_steps": 160,
    "lookahead_steps": 100,
    "reach_grid": 256,
    "noise": "uniform",
    "noise_mode": "absolute",
    "search": "full",
    "coarse": 8,
    "fine": 3,
    "attempts": 4,
    "chunk": 1024,
    "drag_substeps": 8,
}


@pytest.mark.parametrize("name", [f.name for f in dataclasses.fields(StaticConfig)])
def test_every_static_field_round_trips_and_is_hashed(name):
    cfg = rals_jax.paper(**{name: STATIC_CHANGES[name]})
    back = config_from_dict(json.loads(json.dumps(config_to_dict(cfg))))
    assert back.static == cfg.static
    assert config_hash(config_to_dict(cfg)) != PAPER_HASH
    outcome_free = {s.name for s in registry.STATIC if s.outcome_free}
    # static.chunk never changes an outcome: deliberately outside the sweep's hash (and only it is).
    assert (sweep_config_hash(cfg) == PAPER_SWEEP_HASH) == (name in outcome_free) == (name == "chunk")


def test_the_registry_describes_params_and_static_config_exactly():
    paths = param_paths(CFG.params)
    assert list(paths) == [f.path for f in registry.FIELDS]
    assert all(paths[f.path] == f.shape for f in registry.FIELDS)
    assert [s.name for s in registry.STATIC] == [f.name for f in dataclasses.fields(StaticConfig)]
    first = [f.path for f in registry.scalars() if f.since == registry.FIRST]
    later = [f.path for f in registry.scalars() if f.since != registry.FIRST]
    assert [f.name for f in dataclasses.fields(Params)] == [*first, "robot", "launch", *later]
    # A later field has a default in Params (code that builds one without it still works); a first one none.
    assert all(f.default is dataclasses.MISSING for f in dataclasses.fields(Params) if f.name not in later)
    # Defaults: paper()'s (paper units) are Params' (SI).
    for f in registry.scalars():
        assert get_path(CFG.params, f.path) == pytest.approx(f.si_default), f.path
        assert type(get_path(CFG.params, f.path)) is (int if f.integer else float), f.path
    # The integer's grid bound is the horizon's own.
    assert registry.BY_PATH["switch_samples"].hi == MAX_HORIZON_STEPS


def test_derived_tables_match_the_registry():
    assert set(TRACED_RANGES) == {f.arg for f in registry.scalars() if not f.integer}
    assert HI_OPEN == {"drop_p"}
    assert TRACED_RANGES["vmax_deg_s"] == ("deg/s", 0.0, 36_000.0, True)
    assert set(axes.UNITS) == set(param_paths(CFG.params)) and axes.UNITS["vmax"] == "rad/s"
    assert axes.ALIASES == {"vmax_deg_s": ("vmax", np.pi / 180.0, "deg/s")}
    # Every traced scalar is a per-episode input but gravity, which shapes the launches.
    assert set(BASE_PATHS) == {f.path for f in registry.scalars() if f.path != "g"} | {
        "robot.dls_lambda",
        "robot.dls_w0",
    }
    assert [n for n in axes.axis_names() if axes.sets_launches(n)] == [
        "g",
        *(f"launch.{f.leaf}" for f in registry.leaves("launch")),
    ]
    import inspect

    sig = inspect.signature(rals_jax.paper).parameters
    assert [n for n in sig if n != "overrides"] == [
        *(f.arg for f in registry.scalars() if f.since == registry.FIRST),
        "robot",
        "launch",
        *(f.arg for f in registry.scalars() if f.since != registry.FIRST),
    ]
    assert all(sig[f.arg].default == f.default for f in registry.scalars())


# --------------------------------------------------------------------------- one entry is enough

_ADD_ONE = textwrap.dedent(
    """
    import importlib, inspect, json, sys
    import rals_jax.registry as reg

    spin = reg.Field("spin", "1/s", "ball spin rate, 1/s", arg="spin_rps", lo=0.0, hi=100.0, default=0.0,
                     per_episode=True, since=reg.LATER)
    reg.FIELDS = reg.FIELDS + (spin,)
    reg.BY_PATH["spin"] = reg.BY_ARG["spin_rps"] = spin
    mods = ["rals_jax.config", "rals_jax.sim.episode", "rals_jax.engine.axes", "rals_jax.estimate.model_io",
            "rals_jax.engine.store", "rals_jax.experiments.sweep", "rals_jax.cli.main"]
    m = {name.rsplit(".", 1)[1]: importlib.reload(importlib.import_module(name)) for name in mods}
    config, axes, sweep, cli = m["config"], m["axes"], m["sweep"], m["main"]
    out = {}
    cfg = config.paper(spin_rps=2.5)
    out["leaf"] = float(cfg.params.spin)
    out["default"] = float(config.paper().params.spin)
    out["axis"] = "spin" in axes.axis_names()
    out["unit"] = axes.axis_unit("spin")
    out["base"] = "spin" in m["episode"].BASE_PATHS
    out["config_key"] = "spin_rps" in sweep._paper_keywords()
    s = sweep.parse_sweep('name = "x"\\n[grid]\\nn_launches = 10\\n[grid.axes]\\nmethod = ["classical"]\\n'
                          'spin = [0.0, 5.0]\\n[config]\\nspin_rps = 1.5\\n')
    out["sweep_axis"] = list(s.grid["spin"])
    out["sweep_config"] = float(s.config().params.spin)
    out["cli"] = cli.traced_arg("spin_rps", 1.0)("3")
    try:
        config.paper(spin_rps=101.0)
        out["refused"] = None
    except ValueError as e:
        out["refused"] = str(e)
    try:
        axes.Grid(axes={"method": ["classical"], "spin": [500.0]}).check(config.paper())
        out["axis_refused"] = None
    except ValueError as e:
        out["axis_refused"] = str(e)
    d = m["model_io"].config_to_dict(cfg)
    out["in_dict"] = d["params"].get("spin")
    out["round_trip"] = float(m["model_io"].config_from_dict(json.loads(json.dumps(d))).params.spin)
    out["hash_paper"] = m["store"].sweep_config_hash(config.paper())
    out["hash_spin"] = m["store"].sweep_config_hash(cfg)
    out["full_paper"] = config.config_hash(config.config_to_dict(config.paper()))
    print(json.dumps(out))
    """
)


def test_one_registry_entry_makes_an_axis_a_keyword_and_part_of_the_hash():
    """A throwaway field, added to the registry alone (a fresh interpreter), is everywhere it must be."""
    run = subprocess.run([sys.executable, "-c", _ADD_ONE], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    out = json.loads(run.stdout.strip().splitlines()[-1])
    assert out["leaf"] == 2.5 and out["default"] == 0.0
    assert out["axis"] and out["unit"] == "1/s" and out["base"]
    assert out["config_key"] and out["sweep_axis"] == [0.0, 5.0] and out["sweep_config"] == 1.5
    assert out["cli"] == 3.0
    assert "spin_rps" in out["refused"] and "[0, 100]" in out["refused"]
    assert "spin_rps" in out["axis_refused"]
    assert out["in_dict"] == 2.5 and out["round_trip"] == 2.5
    assert out["hash_spin"] != out["hash_paper"]
    # At its default the new field leaves the existing hashes alone (since=LATER).
    assert out["hash_paper"] == PAPER_SWEEP_HASH and out["full_paper"] == PAPER_HASH


@pytest.mark.parametrize("s", registry.STATIC, ids=[s.name for s in registry.STATIC])
def test_static_fields_are_checked_as_the_registry_says(s):
    """Below its low bound (or outside its choices) a static field is refused, naming it; at it, accepted."""
    if s.kind == "choice":
        bad, good = "none of them", s.choices[-1]
    else:
        bad, good = s.lo - (1 if s.kind == "int" else s.lo / 2), s.lo
    with pytest.raises(ValueError, match=s.name):
        StaticConfig(**{s.name: bad})
    # The fields bounded by this one move out of the way.
    kw = {s.name: good} | {"throw_samples": {"memory": 1}, "horizon_steps": {"lookahead_steps": 1}}.get(s.name, {})
    assert getattr(StaticConfig(**kw), s.name) == good
