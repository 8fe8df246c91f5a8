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
