"""The fused estimator's prior variance: stored with the model (validation MSE per output), else measured.

docs/model.md §11.5. The stored variance is checked against a plain numpy
forward pass of the saved weights over the validation split; the engine
must use it exactly where the cell's throws are the training ones, and
measure on the calibration launches everywhere else (and for old files).
"""

import dataclasses
import os
import warnings

import jax
import numpy as np
import pytest

import rals_jax
from rals_jax.engine.grid import Grid, draw_calibration, plan_grid, prior_variance
from rals_jax.estimate.anticipation import HEADS, make_predictor
from rals_jax.estimate.datasets import make_splits
from rals_jax.estimate.model_io import load_models, save_models

CFG = rals_jax.paper()
SNRS = [30.0, 40.0]


@pytest.fixture(scope="module")
def trained(two_snr_models):
    """tests/conftest.py's tiny models at 30 and 40 dB, trained with two seeds on the paper's configuration."""
    assert two_snr_models.snr_db == SNRS
    return two_snr_models.trained


def _numpy_forward(trained, s, h, seed, x):
    """The nets of (SNR s, width h, seed) in float64 numpy: mapminmax, sigmoid layer, linear, unmap."""
    sc = {k: np.asarray(getattr(trained.scaler, k), np.float64)[s] for k in ("x_min", "x_max", "y_min", "y_max")}

    def gain(lo, hi):
        r = hi - lo
        return np.where(r > 0, 2.0 / np.where(r > 0, r, 1.0), 1.0)

    xs = (x - sc["x_min"]) * gain(sc["x_min"], sc["x_max"]) - 1.0
    p = trained.weights["params"]
    width = int(trained.hidden[h])
    out = []
    for head in range(len(HEADS[trained.model])):
        w1 = np.asarray(p["hidden"]["kernel"], np.float64)[s, h, seed, head][:, :width]
        b1 = np.asarray(p["hidden"]["bias"], np.float64)[s, h, seed, head][:width]
        w2 = np.asarray(p["out"]["kernel"], np.float64)[s, h, seed, head][:width]
        b2 = np.asarray(p["out"]["bias"], np.float64)[s, h, seed, head]
        out.append((1.0 / (1.0 + np.exp(-(xs @ w1 + b1)))) @ w2 + b2)
    ys = np.concatenate(out, axis=-1)
    return (ys + 1.0) / gain(sc["y_min"], sc["y_max"]) + sc["y_min"]


def test_stored_mse_is_the_validation_mse_of_each_output(trained, two_snr_models):
    # The very splits the models were trained and validated on.
    splits = make_splits(two_snr_models.key, CFG, SNRS, two_snr_models.sizes)
    mse = np.asarray(trained.metrics["val_component_mse"])
    assert mse.shape == (2, 1, 2, 6)
    for s, sp in enumerate(splits):
        x, y = np.asarray(sp.val.x, np.float64), np.asarray(sp.val.y, np.float64)
        for seed in range(2):
            want = ((_numpy_forward(trained, s, 0, seed, x) - y) ** 2).mean(axis=0)
            np.testing.assert_allclose(mse[s, 0, seed], want, rtol=2e-3, atol=1e-9)
            # The aggregate metric is the mean of the components it summarises.
            np.testing.assert_allclose(trained.metrics["val_mse"][s, 0, seed, 1], want[:3].mean(), rtol=2e-3)


def test_each_head_takes_the_seed_it_predicts_with(trained):
    var = trained.residual_variance()
    best = np.argmin(np.asarray(trained.curves["best_val"])[:, 0], axis=1)  # (n_snr, heads)
    mse = np.asarray(trained.metrics["val_component_mse"])[:, 0]
    for s in range(2):
        np.testing.assert_array_equal(var[s, :3], mse[s, best[s, 0], :3])
        np.testing.assert_array_equal(var[s, 3:], mse[s, best[s, 1], 3:])
    np.testing.assert_array_equal(trained.residual_variance(seed_index=1), mse[:, 1])


def test_the_file_keeps_it_and_refuses_a_bad_one(trained, tmp_path):
    path = tmp_path / "m.msgpack"
    save_models(path, trained)
    back = load_models(path)
    np.testing.assert_array_equal(back.metrics["val_component_mse"], trained.metrics["val_component_mse"])
    for bad, match in (
        (-np.asarray(trained.metrics["val_component_mse"]) - 1.0, "negative"),
        (np.asarray(trained.metrics["val_component_mse"])[..., :3], "shape"),
        (np.full((2, 1, 2, 6), np.nan), "non-finite"),
    ):
        t = dataclasses.replace(trained, metrics={**trained.metrics, "val_component_mse": bad})
        with pytest.raises(ValueError, match=match):
            save_models(tmp_path / "bad.msgpack", t)
    assert not os.path.exists(tmp_path / "bad.msgpack")


def _plan(models, **kw):
    grid = Grid(axes={"method": ["fused"], **kw.pop("axes", {})}, n_launches=16)
    return plan_grid(grid, CFG, 3, models=models, **kw)


def test_a_cell_at_the_training_snr_uses_the_stored_variance(trained):
    plan = _plan(trained, axes={"snr_db": SNRS})
    var = trained.residual_variance()
    for cell, snr in enumerate(SNRS):
        np.testing.assert_allclose(plan.release_var[plan.cell_row[cell]], var[SNRS.index(snr)], rtol=1e-6)


def test_elsewhere_it_is_measured_on_the_calibration_launches(trained):
    # One model used at another SNR: its validation split is not the cell's throws.
    plan = _plan(trained, axes={"snr_db": [30.0]}, model_snr_db=40.0)
    key_data = np.asarray(jax.random.key_data(jax.random.key(3)))
    cfg30 = CFG.replace(params=CFG.params.replace(snr_db=30.0))
    want = prior_variance(key_data, cfg30, make_predictor(trained), 1, draw_calibration(key_data, CFG))
    np.testing.assert_allclose(plan.release_var[plan.cell_row[0]], want, rtol=1e-6)
    assert not np.allclose(want, trained.residual_variance()[1], rtol=1e-2)
    # Another throw variability than the training one: measured too.
    plan = _plan(trained, axes={"snr_db": [40.0], "throw_var": [1.0]})
    cfg_v = CFG.replace(params=CFG.params.replace(throw_var=1.0))
    want = prior_variance(key_data, cfg_v, make_predictor(trained), 1, draw_calibration(key_data, CFG))
    np.testing.assert_allclose(plan.release_var[plan.cell_row[0]], want, rtol=1e-6)
    # Another kind of sensor noise than the training one: measured.
    uni = rals_jax.paper(noise="uniform")
    plan = plan_grid(Grid(axes={"method": ["fused"], "snr_db": [40.0]}, n_launches=16), uni, 3, models=trained)
    want = prior_variance(key_data, uni, make_predictor(trained), 1, draw_calibration(key_data, uni))
    np.testing.assert_allclose(plan.release_var[plan.cell_row[0]], want, rtol=1e-6)


def test_models_without_it_load_and_say_they_measure(trained):
    old = dataclasses.replace(trained, metrics={k: v for k, v in trained.metrics.items() if k != "val_component_mse"})
    assert old.residual_variance() is None
    with pytest.warns(UserWarning, match="calibration launches"):
        plan = _plan(old, axes={"snr_db": [40.0]})
    key_data = np.asarray(jax.random.key_data(jax.random.key(3)))
    want = prior_variance(key_data, CFG, make_predictor(old), 1)
    np.testing.assert_allclose(plan.release_var[plan.cell_row[0]], want, rtol=1e-6)
    # The RALS method needs no prior: no warning.
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        plan_grid(Grid(axes={"method": ["rals"], "snr_db": [40.0]}, n_launches=16), CFG, 3, models=old)


@pytest.fixture(scope="module")
def fused_run(trained):
    """12 launches, a noise key and ``simulate``'s fused outcomes with the trained models (their 40 dB model)."""
    launches = rals_jax.sample_launches(jax.random.key(1), 12, CFG)
    key = jax.random.key(3)
    return launches, key, rals_jax.simulate(key, launches, CFG, "fused", predictor=trained)


def test_simulate_takes_trained_models_and_their_stored_prior(trained, fused_run):
    launches, key, out = fused_run
    assert out.caught.shape == (12,) and np.all(np.isfinite(np.asarray(out.min_distance_m)))
    plan = _plan(trained, axes={"snr_db": [40.0]})
    np.testing.assert_allclose(plan.release_var[plan.cell_row[0]], trained.residual_variance()[1], rtol=1e-6)
    with pytest.raises(ValueError, match="no model trained at"):
        rals_jax.simulate(
            key, launches, CFG.replace(params=CFG.params.replace(snr_db=20.0)), "fused", predictor=trained
        )


@pytest.mark.slow  # 4 s: the recorded rollout compiles for its own batch
def test_trace_episodes_takes_the_same_stored_prior_as_simulate(trained, fused_run):
    launches, key, out = fused_run
    traced, _ = rals_jax.trace_episodes(key, launches, CFG, "fused", predictor=trained)
    # Both paths take the same prior: the same outcomes, episode by episode.
    for f in ("caught", "cause", "catch_step"):
        np.testing.assert_array_equal(np.asarray(getattr(out, f)), np.asarray(getattr(traced, f)))
