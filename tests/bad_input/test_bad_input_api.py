"""Bad input in the library API (low-level functions, model files, simulation, user stages): a clear error.

Each refusal is a TypeError or ValueError whose message names the argument
and what is accepted, raised before anything compiles; calls that used to
give a raw JAX or attribute error, or a silently wrong (NaN, clamped)
result. Cheap: nothing here compiles a rollout.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rals_jax

CFG = rals_jax.paper()
KEY = jax.random.key(1)
NAN = math.nan


def _launches(n: int = 8) -> rals_jax.Launches:
    """n hand-made launches (no sampler): valid shapes and dtypes, t_ground the ground time of p0, v0."""
    dtype = jnp.zeros(()).dtype
    p0 = np.tile([3.6, 0.0, 1.1], (n, 1)) + 0.01 * np.arange(n)[:, None]
    v0 = np.tile([-5.0, 0.0, 3.0], (n, 1))
    t_ground = (v0[:, 2] + np.sqrt(v0[:, 2] ** 2 + 2 * 9.81 * p0[:, 2])) / 9.81
    return rals_jax.Launches(
        p0=jnp.asarray(p0, dtype),
        v0=jnp.asarray(v0, dtype),
        tof=jnp.full((n,), 0.6, dtype),
        t_ground=jnp.asarray(t_ground, dtype),
        index=jnp.arange(n, dtype=jnp.int32),
    )


LAUNCHES = _launches()


@pytest.fixture
def nothing_compiles(monkeypatch):
    """simulate's jitted entry points raise if reached: a refusal must come first."""
    from rals_jax.engine import simulate as sim_mod

    def trip(*a, **k):
        raise AssertionError("the run was reached: the bad input was not refused up front")

    # simulate reaches the release states only through make_plan (engine/grid.py).
    for name in ("_trace_jit", "make_plan"):
        monkeypatch.setattr(sim_mod, name, trip)


_POS = jnp.ones((5, 3))

# --------------------------------------------------------------------------- low-level functions

BAD_LOW_LEVEL = [
    (lambda: rals_jax.forward_kinematics(jnp.zeros(3), "x"), TypeError, "robot must be a rals_jax.RobotParams"),
    (lambda: rals_jax.forward_kinematics(jnp.array([0.3, 0.5])), ValueError, r"q must be a \(\.\.\., 3\).*\(2,\)"),
    (lambda: rals_jax.forward_kinematics("q"), TypeError, r"q must be a \(\.\.\., 3\)"),
    (lambda: rals_jax.jacobian(jnp.zeros((4, 2))), ValueError, r"q must be a \(\.\.\., 3\).*\(4, 2\)"),
    (lambda: rals_jax.inverse_kinematics(jnp.zeros(2)), ValueError, r"p must be a \(\.\.\., 3\).*\(2,\)"),
    (lambda: rals_jax.inverse_kinematics(jnp.zeros(3), robot=1), TypeError, "robot must be"),
    (lambda: rals_jax.is_reachable(jnp.zeros(4)), ValueError, r"p must be a \(\.\.\., 3\).*\(4,\)"),
    (lambda: rals_jax.is_reachable(jnp.zeros(3, bool)), TypeError, "p must be.*real numbers.*bool"),
    (
        lambda: rals_jax.synthesize_throws(jnp.zeros((8, 2)), jnp.zeros((8, 3)), CFG),
        ValueError,
        r"p0 must be an \(n, 3\)",
    ),
    (lambda: rals_jax.synthesize_throws(jnp.zeros((8, 3)), jnp.zeros((7, 3)), CFG), ValueError, "same shape"),
    (lambda: rals_jax.synthesize_throws(jnp.zeros((8, 3)), jnp.zeros((8, 3)), None), TypeError, "config must be"),
    (lambda: rals_jax.synthesize_throw(jnp.zeros(2), jnp.zeros(3), CFG.static), ValueError, r"shape \(3,\)"),
    (lambda: rals_jax.noisy_throws(KEY, {"p0": 1}, CFG), TypeError, "launches must be a rals_jax.Launches"),
    (lambda: rals_jax.noisy_throws(0, LAUNCHES, CFG), TypeError, "key must be one PRNG key"),
    (
        lambda: rals_jax.noisy_throws(KEY, LAUNCHES.replace(p0=LAUNCHES.p0[:, :2]), CFG),
        ValueError,
        r"p0 must be an \(n, 3\)",
    ),
    (
        lambda: rals_jax.noisy_throws(KEY, LAUNCHES.replace(index=LAUNCHES.index[:3]), CFG),
        ValueError,
        r"launches.index must be \(8,\) integers",
    ),
    (lambda: rals_jax.noisy_throws(KEY, LAUNCHES, CFG.static), TypeError, "config must be a rals_jax.Config"),
    (lambda: rals_jax.noisy_throws(KEY, LAUNCHES, CFG, snr_db=NAN), ValueError, r"snr_db .*\[-100, 300\] dB.*nan"),
    (lambda: rals_jax.noisy_throws(KEY, LAUNCHES, CFG, snr_db=-1000), ValueError, r"snr_db .*\[-100, 300\]"),
    (lambda: rals_jax.noisy_throws(KEY, LAUNCHES, CFG, snr_db="40"), TypeError, "snr_db must be a number"),
    (lambda: rals_jax.fit_parabola(_POS, dt=0), ValueError, r"dt must be a finite number in \[0.0001, 1\] s, got 0"),
    (lambda: rals_jax.fit_parabola(_POS, dt=-0.01), ValueError, "dt must be a finite number"),
    (lambda: rals_jax.fit_parabola(_POS, dt=True), TypeError, "dt must be a number"),
    (lambda: rals_jax.fit_parabola(_POS, g=NAN), ValueError, r"g must be a finite number in \(0, 100\] m/s\^2"),
    (lambda: rals_jax.fit_parabola(_POS, g=0.0), ValueError, "g must be a finite number"),
]


@pytest.mark.parametrize("call, exc, match", BAD_LOW_LEVEL, ids=[str(i) for i in range(len(BAD_LOW_LEVEL))])
def test_low_level_functions_refuse_bad_input(call, exc, match):
    with pytest.raises(exc, match=match):
        call()


def test_low_level_functions_accept_what_they_document():
    q0 = jnp.deg2rad(jnp.array([0.0, 45.0, 90.0]))
    np.testing.assert_allclose(np.asarray(rals_jax.forward_kinematics(q0)), [0.42426, 0.0, 1.6], atol=1e-4)
    # Integer inputs are taken as JAX's default float (a list too).
    assert rals_jax.is_reachable([[3, 0, 1]]).shape == (1,)
    assert rals_jax.inverse_kinematics([0, 0, 1])[0].dtype == jnp.zeros(()).dtype
    p, v = rals_jax.fit_parabola(_POS, dt=np.float64(0.01), g=np.float32(9.81))
    assert p.shape == v.shape == (3,)


# --------------------------------------------------------------------------- model files


def _model_file(tmp_path, version=None):
    """A valid model file (random weights, the paper's configuration), optionally with another format version."""
    from test_bad_input_files import fake_trained  # the file tests' fake models

    from rals_jax.estimate.model_io import save_models

    path = tmp_path / "m.msgpack"
    save_models(path, fake_trained())
    if version is not None:
        from flax import serialization

        outer = serialization.msgpack_restore(path.read_bytes())
        path.write_bytes(serialization.msgpack_serialize(outer | {"version": version}))
    return path


def _unwritable(tmp_path, monkeypatch):
    """save_models into a folder where no file can be created (as when it is read-only; root ignores chmod)."""
    import rals_jax.fileio as fileio

    def refuse(prefix="", suffix="", dir=None):
        raise PermissionError(13, "Permission denied", f"{dir}/{prefix}abc{suffix}")

    monkeypatch.setattr(fileio.tempfile, "mkstemp", refuse)
    from test_bad_input_files import fake_trained

    rals_jax.save_models(tmp_path / "ro" / "m.msgpack", fake_trained())


BAD_MODEL_FILES = [
    (
        lambda p, m: rals_jax.load_models(_model_file(p), memory="20"),
        TypeError,
        r"memory must be an integer in \[1, 999\]",
    ),
    (lambda p, m: rals_jax.load_models(_model_file(p), memory=20.0), TypeError, "memory must be an integer"),
    (lambda p, m: rals_jax.load_models(_model_file(p), memory=True), TypeError, "memory must be an integer"),
    (lambda p, m: rals_jax.load_models(_model_file(p), memory=0), ValueError, r"memory must be an integer in \[1"),
    (
        lambda p, m: rals_jax.load_models(_model_file(p), memory=10),
        ValueError,
        "trained for memory L = 20, expected L = 10",
    ),
    (
        lambda p, m: rals_jax.load_models(_model_file(p), config={"memory": 20}),
        TypeError,
        "config must be a rals_jax.Config",
    ),
    (lambda p, m: rals_jax.load_models(None), TypeError, "path must be a file name"),
    (lambda p, m: rals_jax.load_models(_model_file(p, version=True)), ValueError, "format version True"),
    (lambda p, m: rals_jax.load_models(_model_file(p, version=2)), ValueError, "format version 2"),
    (lambda p, m: rals_jax.save_models(p / "m.msgpack", None), TypeError, "trained must be a rals_jax.TrainedModels"),
    (lambda p, m: rals_jax.save_models(None, None), TypeError, "path must be a file name"),
    (_unwritable, ValueError, r"cannot write model file '[^']*ro/m\.msgpack': Permission denied$"),
]


@pytest.mark.parametrize("call, exc, match", BAD_MODEL_FILES, ids=[str(i) for i in range(len(BAD_MODEL_FILES))])
def test_model_files_refuse_bad_arguments(tmp_path, monkeypatch, call, exc, match):
    with pytest.raises(exc, match=match):
        call(tmp_path, monkeypatch)


def test_model_files_accept_numpy_integer_memory(tmp_path):
    t = rals_jax.load_models(_model_file(tmp_path), config=CFG, memory=np.int64(20))
    assert t.memory == 20


# --------------------------------------------------------------------------- user stages and simulate's arguments


def _target_two(p, v, k, ee, params, static):
    return (p[0], p[1]), jnp.array(True)


def _found_int(p, v, k, ee, params, static):
    return p, jnp.array(1, jnp.int32)


def _target_list(p, v, k, ee, params, static):
    return list(p), jnp.array(True)


def _command_two(kin, target, has_target, params, dt):
    return target[0], target[1]


def _estimate_pair(state, k, params, static):
    return state.y_ref, state.sy


def _update_grows(state, j, y, params, static):
    return (state, state)


def _ball(**kw):
    from rals_jax.world.flight import PARABOLA

    return PARABOLA._replace(name="mine", **kw)


def _world(**kw):
    return rals_jax.World(_ball(**kw))


def _undefined(state, t_land, params, static):
    raise NameError("name 'undefined_name' is not defined")


def _user_method(**kw):
    return rals_jax.Method("mine", **kw)


_LS = rals_jax.LEAST_SQUARES._replace(name="mine")
_NEAREST = rals_jax.CatchRule("nearest", lambda p, v, k, ee, params, static: (ee, jnp.array(False)))

BAD_STAGES = [
    # Refused when the Method / World is built.
    (
        lambda: rals_jax.CatchRule("n", None),
        None,
        TypeError,
        "catch_rule CatchRule\\('n'\\) field 'select' must be a function",
    ),
    (lambda: rals_jax.CatchRule(3, _found_int), None, TypeError, "catch_rule \\(CatchRule\\) name must be text"),
    (lambda: rals_jax.Controller("c", "x"), None, TypeError, "controller Controller\\('c'\\) field 'command'"),
    (lambda: _LS._replace(update=None), None, TypeError, "estimator FlightEstimator\\('mine'\\) field 'update'"),
    (
        lambda: rals_jax.World(rals_jax.world.flight.BallModel("x", None, None, None, None, None, None)),
        "world",
        TypeError,
        "World: ball BallModel\\('x'\\) field 'init' must be a function",
    ),
    (lambda: rals_jax.World(observer="camera"), "world", TypeError, "World.observer a sensing.Observer"),
    (lambda: rals_jax.World(observer=rals_jax.CAMERA._replace(drops=2)), "world", TypeError, "'drops' must be 0 or 1"),
    # Refused by simulate before the rollout compiles: the output structure.
    (
        lambda: rals_jax.CatchRule("two", _target_two),
        None,
        ValueError,
        r"catch_rule CatchRule\('two'\)\.select must return a tuple \(target: a tuple of 3 float(32|64) scalars",
    ),
    (lambda: rals_jax.CatchRule("int", _found_int), None, ValueError, r"CatchRule\('int'\)\.select.*'int32\[\]'"),
    (lambda: rals_jax.CatchRule("list", _target_list), None, ValueError, r"CatchRule\('list'\)\.select must return"),
    (
        lambda: rals_jax.Controller("two", _command_two),
        None,
        ValueError,
        r"controller Controller\('two'\)\.command must return 3 joint velocities",
    ),
    (
        lambda: _LS._replace(estimate=_estimate_pair),
        None,
        ValueError,
        r"estimator FlightEstimator\('mine'\)\.estimate must return \(p0 \(x, y, z\), v0",
    ),
    (lambda: _LS._replace(update=_update_grows), None, ValueError, r"\.update must return a state of init's structure"),
    (
        lambda: _world(landing_time=lambda s, p, st: (s.t_ground, s.t_ground)),
        "world",
        ValueError,
        r"World: ball BallModel\('mine'\)\.landing_time must return a floating scalar",
    ),
    (
        lambda: _world(at=lambda s, k, p, st: s.p0),
        "world",
        ValueError,
        r"BallModel\('mine'\)\.at must return \(position",
    ),
    (
        lambda: _world(exit_time=_undefined),
        "world",
        ValueError,
        r"BallModel\('mine'\)\.exit_time fails on one episode's abstract inputs.*NameError",
    ),
]


def _stage_field(stage) -> str:
    return {
        rals_jax.CatchRule: "catch_rule",
        rals_jax.Controller: "controller",
        rals_jax.FlightEstimator: "estimator",
    }[type(stage)]


@pytest.mark.parametrize("make, where, exc, match", BAD_STAGES, ids=[str(i) for i in range(len(BAD_STAGES))])
def test_user_stages_are_refused_when_built_or_before_compiling(nothing_compiles, make, where, exc, match):
    with pytest.raises(exc, match=match):
        stage = make()
        if where == "world":
            rals_jax.simulate(KEY, LAUNCHES, CFG, "classical", world=stage)
        else:
            rals_jax.simulate(KEY, LAUNCHES, CFG, _user_method(**{_stage_field(stage): stage}))


BAD_SIMULATE = [
    ({"method": "rals", "predictor": {"a": 1}}, ValueError, "needs a predictor"),
    ({"method": "oracle", "release_error": "a"}, TypeError, r"release_error must be real numbers.*\(8, 6\).*str 'a'"),
    ({"method": "oracle", "release_error": np.full(6, 1j)}, TypeError, "release_error must be real numbers.*complex"),
    ({"method": "oracle", "release_error": [[0.0] * 6, [0.0]]}, TypeError, "release_error .*ragged"),
    ({"method": "oracle", "release_error": np.ones(5)}, ValueError, r"release_error must broadcast to \(8, 6\)"),
]


@pytest.mark.parametrize("kw, exc, match", BAD_SIMULATE, ids=[str(i) for i in range(len(BAD_SIMULATE))])
def test_simulate_refuses_bad_arguments_before_compiling(nothing_compiles, kw, exc, match):
    with pytest.raises(exc, match=match):
        rals_jax.simulate(**({"key": KEY, "launches": LAUNCHES, "config": CFG} | kw))


@pytest.mark.parametrize(
    "kw, exc, match",
    [
        ({"trained": {"a": 1}}, TypeError, "trained must be a rals_jax.TrainedModels"),
        ({"snr_index": "0"}, TypeError, r"snr_index must be an integer in \[0, 0\]"),
        ({"snr_index": 1}, ValueError, r"snr_index must be an integer in \[0, 0\]"),
        ({"hidden_index": 1.0}, TypeError, "hidden_index must be an integer"),
        ({"seed_index": -1}, ValueError, r"seed_index must be an integer in \[0, 0\]"),
    ],
)
def test_make_predictor_refuses_bad_arguments(kw, exc, match):
    from test_bad_input_files import fake_trained

    with pytest.raises(exc, match=match):
        rals_jax.make_predictor(**({"trained": fake_trained()} | kw))


def test_a_user_stage_of_the_right_structure_is_accepted():
    from rals_jax.sim.stages import check_program

    check_program(_user_method(catch_rule=_NEAREST, estimator=_LS), rals_jax.World(_ball()), CFG, jnp.float32)


# --------------------------------------------------------------------------- training arguments


@pytest.mark.parametrize(
    "kw, exc, match",
    [
        ({"snr_db": [40, 40]}, ValueError, r"snr_db must hold distinct SNRs.*\[40.0, 40.0\]"),
        ({"snr_db": [40.0, 40.0000001]}, ValueError, "snr_db must hold distinct SNRs"),
        ({"seeds": [0, 0]}, ValueError, r"seeds must be distinct seed indices.*\[0, 0\]"),
        ({"snr_db": 1e6}, ValueError, r"snr_db must be a finite number in \[-100, 300\] dB"),
        ({"snr_db": [40, NAN]}, ValueError, r"snr_db must be a finite number in \[-100, 300\] dB, got nan"),
        ({"snr_db": "40"}, ValueError, "snr_db must be a number or a sequence"),
        ({"snr_db": True}, TypeError, "snr_db must be a number in"),
    ],
)
def test_train_models_refuses_bad_arguments_before_training(monkeypatch, kw, exc, match):
    from rals_jax.estimate import training

    def boom(*a, **k):
        raise AssertionError("training data was drawn: the bad argument was not refused first")

    monkeypatch.setattr(training, "make_splits", boom)
    with pytest.raises(exc, match=match):
        rals_jax.train_models(KEY, CFG, **kw)


@pytest.mark.parametrize(
    "args, exc, match",
    [
        (("40",), TypeError, r"snr_db must be a number in \[-100, 300\] dB, got str '40'"),
        (("40", "model_snr_db"), TypeError, "model_snr_db must be a number"),
        ((True,), TypeError, "snr_db must be a number"),
        ((NAN,), ValueError, "snr_db must be a finite number"),
        ((30.0,), ValueError, r"no model trained at 30.0 dB"),
    ],
)
def test_snr_lookup_refuses_text_and_names_the_argument(args, exc, match):
    from test_bad_input_files import fake_trained

    with pytest.raises(exc, match=match):
        fake_trained().snr_index(*args)
    assert fake_trained().snr_index(np.float32(40.0)) == 0


# --------------------------------------------------------------------------- silently wrong runs refused


def _z():
    return jnp.zeros((CFG.static.horizon_steps, 3))


def _episode(**kw):
    args = {
        "p0": LAUNCHES.p0[0],
        "v0": LAUNCHES.v0[0],
        "t_ground": LAUNCHES.t_ground[0],
        "z_b": _z(),
        "release_est": jnp.zeros(6),
        "anticipate": False,
        "params": CFG.params,
        "static": CFG.static,
    } | kw
    return rals_jax.simulate_episode(**args)


_WIDE = LAUNCHES.replace(index=np.arange(2**31, 2**31 + 8, dtype=np.int64))
_LATE = LAUNCHES.replace(t_ground=LAUNCHES.t_ground + 0.1)

BAD_RUNS = [
    (
        lambda: _episode(z_b=jnp.zeros((5, 3))),
        ValueError,
        r"z_b must have shape \(horizon_steps, 3 \+ world.observer.drops\) = \(150, 3\).*\(5, 3\)",
    ),
    (lambda: _episode(z_b=jnp.zeros((150, 4))), ValueError, r"z_b must have shape .*\(150, 3\)"),
    (lambda: _episode(p0=jnp.zeros(2)), ValueError, r"p0 must have shape \(3,\) m"),
    (lambda: _episode(release_est=jnp.zeros(7)), ValueError, r"release_est must have shape \(6,\)"),
    (
        lambda: rals_jax.simulate(KEY, _WIDE, CFG),
        ValueError,
        r"launches.index must lie in \[0, 2\*\*31 - 1\].*2147483648",
    ),
    (
        lambda: rals_jax.simulate(KEY, LAUNCHES.replace(index=-LAUNCHES.index - 1), CFG),
        ValueError,
        "launches.index must lie",
    ),
    (
        lambda: rals_jax.simulate(KEY, _LATE, CFG),
        ValueError,
        r"launches.t_ground must be the ground time of p0, v0 under config.s g = 9.81 m/s\^2 \(within 0.001 s\): 8 of",
    ),
    (
        lambda: rals_jax.simulate(KEY, LAUNCHES, CFG.replace_params(g=5.0), "oracle"),
        ValueError,
        "t_ground must be the ground time .* g = 5 m/s",
    ),
    (lambda: rals_jax.trace_episodes(KEY, _LATE, CFG), ValueError, "launches.t_ground must be"),
]


@pytest.mark.parametrize("call, exc, match", BAD_RUNS, ids=[str(i) for i in range(len(BAD_RUNS))])
def test_silently_wrong_runs_are_refused_before_compiling(nothing_compiles, call, exc, match):
    with pytest.raises(exc, match=match):
        call()


class _Reached(Exception):
    pass


def test_legacy_keys_and_integer_scalars_are_accepted(monkeypatch):
    """simulate and sample_launches take a legacy uint32 PRNGKey like a typed key; n, start any integer scalar."""
    from rals_jax.engine import simulate as sim_mod
    from rals_jax.world import launches as L

    seen = []

    def plan(grid, config, key_data, **kw):
        seen.append(np.asarray(key_data))
        raise _Reached

    monkeypatch.setattr(sim_mod, "make_plan", plan)
    for key in (jax.random.PRNGKey(3), jax.random.key(3)):
        with pytest.raises(_Reached):
            rals_jax.simulate(key, LAUNCHES, CFG)
    np.testing.assert_array_equal(seen[0], seen[1])

    def sampler(devices, static):
        raise _Reached

    monkeypatch.setattr(L, "_sampler", sampler)
    for n in (jnp.int32(8), np.int16(8), jnp.array(8, jnp.uint8)):
        with pytest.raises(_Reached):
            rals_jax.sample_launches(KEY, n, CFG, start=jnp.int64(2) if jax.config.jax_enable_x64 else jnp.int32(2))
    for n, exc in ((jnp.float32(8), TypeError), (jnp.array([8]), TypeError), (jnp.array(True), TypeError)):
        with pytest.raises(exc, match="n must be an integer"):
            rals_jax.sample_launches(KEY, n, CFG)


# --------------------------------------------------------------------------- simulate's signature, presets, SNR warning


def test_simulate_signature_is_short_and_its_docstring_lists_every_preset():
    import inspect

    from rals_jax.sim.methods import METHODS

    for fn in (rals_jax.simulate, rals_jax.trace_episodes, rals_jax.simulate_episode):
        sig = str(inspect.signature(fn))
        assert "BallModel" not in sig and "function" not in sig and len(sig) < 400, sig
    doc = rals_jax.simulate.__doc__
    for name in METHODS:
        assert f'``"{name}"``:' in doc, name


def test_a_predictor_trained_at_another_snr_warns_naming_both(monkeypatch):
    import warnings

    from test_bad_input_files import fake_trained

    from rals_jax.engine import simulate as sim_mod
    from rals_jax.estimate.anticipation import SNRMismatchWarning

    def plan(*a, **k):
        raise _Reached

    monkeypatch.setattr(sim_mod, "make_plan", plan)
    pred = rals_jax.make_predictor(fake_trained(snrs=(40.0, 30.0)), snr_index=1)
    assert float(pred.snr_db) == 30.0 and rals_jax.make_predictor(fake_trained(snrs=(40.0, 30.0))).snr_db is None
    with pytest.warns(SNRMismatchWarning, match="trained at 30 dB but the run's SNR is 40 dB") as got:
        with pytest.raises(_Reached):
            rals_jax.simulate(KEY, LAUNCHES, CFG, "rals", predictor=pred)
    assert len(got) == 1 and got[0].filename == __file__  # once, at the caller's line
    with warnings.catch_warnings():
        warnings.simplefilter("error", SNRMismatchWarning)
        for p, cfg in ((pred, rals_jax.paper(snr_db=30.0)), (lambda obs: obs[-1], CFG)):
            with pytest.raises(_Reached):
                rals_jax.simulate(KEY, LAUNCHES, cfg, "rals", predictor=p)


def _nan_target(p, v, k, ee, params, static):
    return tuple(jnp.full_like(p[0], jnp.nan) for _ in range(3)), jnp.array(True)


class _FakePlan:
    """What simulate reads of a plan: the order, and run yielding (positions, outcome fields) per chunk."""

    def __init__(self, n, nan_at):
        self.order, self.n, self.nan_at = np.arange(n), n, nan_at

    def run(self, order):
        from rals_jax.sim.outcome import empty_outcomes

        out = empty_outcomes(self.n, np.float32)
        for f in ("catch_time_s", "min_distance_m", "start_time_s", "target_error_m"):
            out[f][:] = 0.01
        out["target_error_m"][self.nan_at] = np.nan
        yield order, out


def test_a_nan_that_a_users_stage_puts_in_the_outcome_is_refused(monkeypatch):
    """Checked after the run (here a stand-in run); the package's own stages are not checked again."""
    from rals_jax.engine import simulate as sim_mod

    monkeypatch.setattr(sim_mod, "make_plan", lambda *a, **k: _FakePlan(len(LAUNCHES), 3))
    mine = _user_method(catch_rule=rals_jax.CatchRule("nan", _nan_target))
    with pytest.raises(
        ValueError,
        match=r"Method 'mine': a NaN from a user's stage \(catch_rule CatchRule\('nan'\)\) "
        r"reached the outcome of 1 of 8 episodes \(first: launch index 3\)",
    ):
        rals_jax.simulate(KEY, LAUNCHES, CFG, mine)
    assert np.isnan(rals_jax.simulate(KEY, LAUNCHES, CFG, "classical").target_error_m[3])
