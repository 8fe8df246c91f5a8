"""Golden outcomes: the code must keep producing the episodes recorded from main, on any CPU.

``tests/golden/make_golden.py`` recorded the launches (two streams, an
offset start), a trained model's predictions and the per-episode outcomes
of classical / oracle / rals on 2000 launches at three configurations
(golden_v1.npz, on an Intel Sapphire Rapids, before the redesign), and the
same launches in a world whose controller damps everywhere
(golden_damped.npz, on an AMD Zen 5). The independent check of
*correctness* is the numpy reference (tests/reference/test_rollout_vs_numpy_reference.py);
this one guards against unintended change.

A record made on one CPU is compared with a run on another, so nothing
here is bit for bit: XLA's code differs by CPU (vector width, fused
multiply-add) and the closed loop amplifies a last-bit difference in a few
episodes. :mod:`rals_jax.testing.compare` states what such a difference
may look like (near-threshold flips in at most 0.5 % of the episodes,
floats compared where the trajectory has not diverged) and why, from
measurements; the mutation tests below show that a 1 % change of the
catch radius or of the controller's damping, a switch one sample later and
another noise key all fail it. ``--runslow`` also runs this file and the
reference fixture under an emulated older CPU, and retrains the golden
model from scratch.
"""

from __future__ import annotations

import importlib.util
import os
import pathlib
import platform
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rals_jax
from rals_jax.robot.control import Controller, joint_velocity_xyz
from rals_jax.sim.outcome import OUTCOME_VARS
from rals_jax.testing.compare import Tolerance, assert_outcomes_match, compare_outcomes
from rals_jax.world.launches import Launches

HERE = pathlib.Path(__file__).parent
_spec = importlib.util.spec_from_file_location("make_golden", HERE / "make_golden.py")
make_golden = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(make_golden)
CONFIGS = make_golden.CONFIGS
LAUNCH_FIELDS = ("p0", "v0", "tof", "t_ground", "index")
TOL = Tolerance(catch_radius_m=0.02)  # every golden configuration uses the paper's 2 cm


@pytest.fixture(scope="module")
def golden():
    with np.load(HERE / "golden_v1.npz") as z:
        return dict(z)


@pytest.fixture(scope="module")
def damped_golden():
    with np.load(HERE / "golden_damped.npz") as z:
        return dict(z)


@pytest.fixture(scope="module")
def launches(golden):
    """The recorded launches themselves: the outcome tests do not depend on the sampler's last bits."""
    return Launches(**{f: jnp.asarray(golden[f"launch_{f}"]) for f in LAUNCH_FIELDS})


@pytest.fixture(scope="module")
def trained():
    return rals_jax.load_models(HERE / "golden_model.msgpack")


def _record(golden: dict, prefix: str) -> dict:
    return {f: golden[f"{prefix}/{f}"] for f in OUTCOME_VARS}


def _run(launches, trained, name: str, method, key: int = 1, config=None):
    kw = CONFIGS[name]
    cfg = config if config is not None else rals_jax.paper(**kw)
    rals = getattr(method, "release", method) in ("rals", "predictor")
    pred = rals_jax.make_predictor(trained, snr_index=trained.snr_index(kw["snr_db"])) if rals else None
    return rals_jax.simulate(jax.random.key(key), launches, cfg, method, predictor=pred)


def _assert_launches_close(got: Launches, golden: dict, prefix: str, static) -> None:
    """The sampler's launches against the record, under the rounding another CPU may give them.

    Which candidates are valid is decided by comparing continuous
    quantities (apex, time of flight) with the launch box's edges: a
    candidate within rounding of an edge could change class on another
    CPU, so up to 0.1 % of the launch indices may differ (measured: none);
    the rest are compared index by index. p0, v0 and t_ground are drawn
    and computed in float32 with sines, square roots and erf_inv whose last
    bits depend on the CPU: rtol 1e-6 is about 8 float32 ulps (measured: 2).
    tof is the time of the reach grid's point closest to the robot's axis,
    an argmin that may pick a neighbouring grid point when two are equal to
    rounding: one grid spacing, at most t_ground / (reach_grid - 1)
    (measured: 0.41 ms under SSE4.2 code generation).
    """
    want_idx, got_idx = golden[f"{prefix}index"], np.asarray(got.index)
    common, ig, iw = np.intersect1d(got_idx, want_idx, assume_unique=True, return_indices=True)
    allowed = max(2, int(0.001 * want_idx.size))
    assert want_idx.size - common.size <= allowed, f"{want_idx.size - common.size} launch indices changed"
    t_ground = golden[f"{prefix}t_ground"][iw]
    for f in ("p0", "v0", "t_ground"):
        want = golden[f"{prefix}{f}"][iw]
        # ulps of each component's range, not of its value: y is drawn from a box around 0.
        err = np.abs(np.asarray(getattr(got, f))[ig] - want)
        bad = ~(err <= 1e-6 * (np.abs(want) + np.max(np.abs(want), axis=0)))
        assert not bad.any(), f"{prefix}{f}: {int(bad.sum())} values moved, by up to {float(err.max()):.3g}"
    spacing = t_ground / (static.reach_grid - 1)
    tof_err = np.abs(np.asarray(got.tof)[ig] - golden[f"{prefix}tof"][iw])
    worst = float(tof_err.max())
    assert np.all(tof_err <= spacing + 1e-6), f"tof moved by up to {worst:.3g} s, more than one grid spacing"


def test_launches_unchanged(golden):
    base = rals_jax.paper()
    _assert_launches_close(rals_jax.sample_launches(jax.random.key(0), 2000, base), golden, "launch_", base.static)
    tr = rals_jax.sample_launches(jax.random.key(3), 300, base, stream=1, start=1000)
    _assert_launches_close(tr, golden, "train_launch_", base.static)


def test_model_predictions_unchanged(golden, trained):
    """The stored model's predictions (m, m/s) as recorded.

    A forward pass of the small MLP sums its products in an order that
    depends on the CPU's vector width; the predictions moved by up to
    1.7e-6 across the CPUs measured. 2e-5 (m or m/s) is ten times that and
    still a thousandth of the model's own error (about 0.02 m, 0.1 m/s).
    """
    pred = rals_jax.predict_release(trained, golden["model_obs"], snr_index=1)
    np.testing.assert_allclose(np.asarray(pred), golden["model_pred_40"], rtol=0, atol=2e-5)


@pytest.mark.parametrize("name", sorted(CONFIGS))
@pytest.mark.parametrize("method", ["classical", "oracle", "rals"])
def test_outcomes_unchanged(golden, launches, trained, name, method):
    out = _run(launches, trained, name, method)
    assert_outcomes_match(out, _record(golden, f"{name}/{method}"), TOL, where=f"{name}/{method}")


@pytest.mark.parametrize("method", ["classical", "oracle"])
def test_damped_outcomes_unchanged(damped_golden, launches, trained, method):
    """A world where the controller's damping acts on every step (make_golden.DAMPED_W0)."""
    out = _run(launches, trained, "c40_135_s20", method, config=make_golden.damped_config())
    assert_outcomes_match(out, _record(damped_golden, f"damped/{method}"), TOL, where=f"damped/{method}")


def _damping_times(factor: float) -> Controller:
    """The paper's controller with one line changed: the damping lambda scaled by ``factor``."""

    def command(kin, target, has_target, params, dt):
        robot = params.robot.replace(dls_lambda=params.robot.dls_lambda * factor)
        return joint_velocity_xyz(kin, target, has_target, params.replace(robot=robot), dt)

    return Controller(f"damping_x{factor}", command)


#: Each mutation: (golden record, configuration name, method, noise key, config or None for the record's own).
MUTATIONS = {
    "catch radius +1 %": ("golden", "c40_135_s20", "classical", 1, dict(catch_radius_m=0.0202)),
    "switch one sample later": ("golden", "c40_135_s20", "classical", 1, dict(switch_samples=21)),
    "another noise key": ("golden", "c40_135_s20", "classical", 2, {}),
    "controller damping +1 %": ("damped", "c40_135_s20", "classical", 1, None),
}


@pytest.mark.parametrize("mutation", sorted(MUTATIONS))
def test_golden_comparison_catches_real_changes(golden, damped_golden, launches, trained, mutation):
    """Each change is one the comparison must not excuse as another CPU's rounding."""
    record, name, method, key, change = MUTATIONS[mutation]
    if record == "golden":
        cfg = rals_jax.paper(**{**CONFIGS[name], **change})
        want = _record(golden, f"{name}/{method}")
    else:
        cfg = make_golden.damped_config()
        method = rals_jax.Method("classical_damping_x1.01", controller=_damping_times(1.01))
        want = _record(damped_golden, "damped/classical")
    c = compare_outcomes(_run(launches, trained, name, method, key=key, config=cfg), want, TOL)
    assert not c.ok, f"{mutation} passed the golden comparison: {c.summary()}"


def _numpy_dispatched_features() -> list[str]:
    """The SIMD targets numpy dispatches to on this CPU (beyond its build's baseline), by numpy's own names."""
    try:
        from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    except ImportError:  # another numpy layout: leave numpy as it is
        return []
    return [f for f in __cpu_dispatch__ if __cpu_features__.get(f)]


def _machine_is_x86() -> bool:
    return platform.machine().lower() in ("x86_64", "amd64", "i686", "x86")


@pytest.mark.slow
@pytest.mark.skipif(not _machine_is_x86(), reason="--xla_cpu_max_isa=SSE4_2 names an x86 instruction set")
def test_golden_and_reference_under_an_older_cpu():
    """The golden and reference-fixture comparisons pass with XLA (and numpy) emulating a CPU without AVX and FMA.

    SSE4.2 code generation is the widest difference from the recording CPU
    that XLA offers on x86 (no FMA, 128-bit vectors); ARM64's NEON code
    differs from AVX-512 in the same two ways.
    """
    root = pathlib.Path(__file__).parents[2]
    env = {**os.environ, "XLA_FLAGS": (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_max_isa=SSE4_2").strip()}
    # The numpy reference too: numpy's float64 sin, cos and exp dispatch to AVX2 / AVX-512 kernels where found.
    env["NPY_DISABLE_CPU_FEATURES"] = " ".join(_numpy_dispatched_features())
    files = ["tests/golden/test_golden.py", "tests/reference/test_rollout_vs_numpy_reference.py"]
    cmd = [sys.executable, "-m", "pytest", "-q", "-n", "0", "-p", "no:cacheprovider", *files]
    r = subprocess.run(cmd, env=env, cwd=root, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, f"under SSE4_2:\n{r.stdout[-6000:]}\n{r.stderr[-3000:]}"


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(a))))


@pytest.mark.slow
def test_retrained_golden_model_matches_stored(golden, launches, trained):
    """Training drift: the golden model retrained from scratch (make_golden's recipe) behaves like the stored one.

    Training is as CPU-dependent as the rollout: an input one ulp off moves
    L-BFGS to another point, and the weights by up to about 0.2. So the
    retrained model is held to what a user sees, not to bits:

    * its predictions (m, m/s) on the recorded observations differ from the
      stored model's by at most half the stored model's own RMS error
      against the true release state, per position / velocity (measured:
      at most 0.26 of it, on an AMD Zen 5 against the Intel record), and
      its own error is at most 1.25x the stored model's (measured 1.05x);
    * its RALS success rates on the golden launches are within 1.5 points
      of the stored model's (measured: at most 0.35; 2000 paired episodes
      of which 15-21 changed).
    """
    retrained = rals_jax.train_models(
        jax.random.key(make_golden.TRAINING_KEY), rals_jax.paper(), **make_golden.TRAINING
    )
    n_obs = golden["model_obs"].shape[0]
    truth = np.concatenate([golden["launch_p0"][:n_obs], golden["launch_v0"][:n_obs]], axis=1)
    for i, snr in enumerate(make_golden.TRAINING["snr_db"]):
        new = np.asarray(rals_jax.predict_release(retrained, golden["model_obs"], snr_index=i))
        old = np.asarray(rals_jax.predict_release(trained, golden["model_obs"], snr_index=i))
        for part, cols in (("position", slice(0, 3)), ("velocity", slice(3, 6))):
            err_old, err_new = _rms(old[:, cols] - truth[:, cols]), _rms(new[:, cols] - truth[:, cols])
            drift = _rms(new[:, cols] - old[:, cols])
            assert drift <= 0.5 * err_old, f"{snr} dB {part}: retrained moved {drift:.4g}, stored error {err_old:.4g}"
            assert err_new <= 1.25 * err_old, f"{snr} dB {part}: retrained error {err_new:.4g} vs {err_old:.4g}"
    for name in sorted(CONFIGS):
        out = _run(launches, retrained, name, "rals")
        new, old = float(np.mean(out.caught)), float(np.mean(golden[f"{name}/rals/caught"]))
        assert abs(new - old) <= 0.015, f"{name}: RALS {new:.2%} with the retrained model, {old:.2%} stored"
