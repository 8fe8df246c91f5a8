"""Golden outcomes: the code must keep producing the episodes recorded from main.

``tests/golden/make_golden.py`` recorded, before the redesign and the
sampler rewrite, the launches (two streams, an offset start), a trained
model's predictions and per-episode outcomes of classical / oracle / rals on
2000 launches at three configurations. Discrete fields must be identical;
floats equal to float32 rounding. (The independent check of *correctness*
is the numpy reference, tests/test_rollout_reference.py; this one guards
against unintended change.)
"""

from __future__ import annotations

import pathlib

import jax
import numpy as np
import pytest

import rals_jax

HERE = pathlib.Path(__file__).parent / "golden"
CONFIGS = {
    "c40_135_s20": dict(snr_db=40.0, vmax_deg_s=135.0, switch_samples=20),
    "c30_90_s10": dict(snr_db=30.0, vmax_deg_s=90.0, switch_samples=10),
    "c50_180_s30": dict(snr_db=50.0, vmax_deg_s=180.0, switch_samples=30),
}
DISCRETE = ("caught", "cause", "catch_step", "has_target")
LAUNCH_FIELDS = ("p0", "v0", "tof", "t_ground", "index")


@pytest.fixture(scope="module")
def golden():
    with np.load(HERE / "golden_v1.npz") as z:
        return dict(z)


@pytest.fixture(scope="module")
def launches():
    return rals_jax.sample_launches(jax.random.key(0), 2000, rals_jax.paper())


@pytest.fixture(scope="module")
def trained():
    return rals_jax.load_models(HERE / "golden_model.msgpack")


def test_launches_unchanged(golden, launches):
    for f in LAUNCH_FIELDS:
        np.testing.assert_array_equal(np.asarray(getattr(launches, f)), golden[f"launch_{f}"], err_msg=f)
    tr = rals_jax.sample_launches(jax.random.key(3), 300, rals_jax.paper(), stream=1, start=1000)
    for f in LAUNCH_FIELDS:
        np.testing.assert_array_equal(np.asarray(getattr(tr, f)), golden[f"train_launch_{f}"], err_msg=f)


def test_model_predictions_unchanged(golden, trained):
    pred = rals_jax.predict_release(trained, golden["model_obs"], snr_index=1)
    np.testing.assert_allclose(np.asarray(pred), golden["model_pred_40"], rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("name", sorted(CONFIGS))
@pytest.mark.parametrize("method", ["classical", "oracle", "rals"])
def test_outcomes_unchanged(golden, launches, trained, name, method):
    kw = CONFIGS[name]
    cfg = rals_jax.paper(**kw)
    pred = rals_jax.make_predictor(trained, snr_index=trained.snr_index(kw["snr_db"])) if method == "rals" else None
    out = rals_jax.simulate(jax.random.key(1), launches, cfg, method, predictor=pred)
    for f in rals_jax.sim.outcome.OUTCOME_VARS:
        got, want = np.asarray(getattr(out, f)), golden[f"{name}/{method}/{f}"]
        if f in DISCRETE:
            changed = np.flatnonzero(got != want)
            assert changed.size == 0, f"{f}: {changed.size} episodes changed, first {changed[:10]}"
        else:
            np.testing.assert_allclose(got, want, rtol=1e-5, atol=2e-6, err_msg=f)
