"""Anticipation model: features, scaler, masking, predictor, persistence, input checks."""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rals_jax.config import paper
from rals_jax.estimate.anticipation import Scaler, apply_mlp, hidden_mask, init_mlp, make_predictor, predict_release
from rals_jax.estimate.datasets import features, make_dataset, split_dataset, training_launches
from rals_jax.estimate.model_io import load_models, save_models
from rals_jax.estimate.training import train_models
from rals_jax.world.launches import EVAL_STREAM, sample_launches
from rals_jax.world.sensing import noisy_throws

SMALL = (60, 30, 30)  # tiny splits: these tests check plumbing, not accuracy
L_SMALL = 5


@pytest.fixture(scope="module")
def cfg():
    return paper(memory=L_SMALL)


@pytest.fixture(scope="module")
def tiny(cfg):
    """A small 2-SNR x 2-H x 2-seed grid, few iterations.

    Adam, which compiles in about half the time of L-BFGS: these tests check the
    predictor, persistence and masking plumbing, not the optimiser (tests/estimate/test_training.py).
    """
    return train_models(
        jax.random.key(3),
        cfg,
        snr_db=[40.0, 30.0],
        hidden=[2, 4],
        seeds=2,
        optimizer="adam",
        max_iter=20,
        patience=5,
        sizes=SMALL,
    )


def test_features_follow_eq9_layout():
    obs = jnp.arange(36 * 6, dtype=jnp.float32).reshape(36, 6)
    x = features(obs, 3)
    want = np.concatenate([np.asarray(obs[:3, :3]).ravel(), np.asarray(obs[:3, 3:]).ravel()])
    np.testing.assert_array_equal(np.asarray(x), want, err_msg="features must be L positions, then L velocities")


def test_dataset_targets_are_training_stream_release_states(cfg):
    key = jax.random.key(0)
    x, y = make_dataset(key, 8, cfg, 40.0)
    assert x.shape == (8, 6 * L_SMALL) and y.shape == (8, 6)
    tr = training_launches(key, 8, cfg)
    np.testing.assert_array_equal(np.asarray(y), np.concatenate([tr.p0, tr.v0], -1), err_msg="target != (p0, v0)")
    ev = sample_launches(key, 8, cfg, stream=EVAL_STREAM)
    assert not np.allclose(np.asarray(ev.p0), np.asarray(tr.p0)), "training launches must differ from evaluation ones"
    # The features are the first L noisy samples; at a huge SNR they approach the noiseless throw.
    x_clean, _ = make_dataset(key, 8, cfg, 200.0)
    obs = noisy_throws(key, tr, cfg, snr_db=200.0)
    np.testing.assert_allclose(np.asarray(x_clean), np.asarray(features(obs, L_SMALL)), atol=1e-5)
    s = split_dataset(x, y, (4, 2, 2))
    assert s.train.x.shape == (4, 6 * L_SMALL) and s.test.y.shape == (2, 6)


def test_dataset_rejects_bad_inputs(cfg):
    with pytest.raises(ValueError, match="positive integer"):
        make_dataset(jax.random.key(0), 0, cfg, 40.0)
    with pytest.raises(ValueError, match="snr_db"):
        make_dataset(jax.random.key(0), 4, cfg, "loud")


def test_scaler_round_trip_and_range():
    rng = np.random.default_rng(0)
    x = jnp.asarray(rng.normal(3.0, 2.0, (50, 7)), jnp.float32).at[:, 4].set(1.5)  # one constant feature
    y = jnp.asarray(rng.normal(-1.0, 0.1, (50, 6)), jnp.float32)
    sc = Scaler.fit(x, y)
    xs = sc.scale_x(x)
    col = np.delete(np.asarray(xs), 4, axis=1)
    np.testing.assert_allclose(col.min(0), -1.0, atol=1e-6, err_msg="training min must map to -1")
    np.testing.assert_allclose(col.max(0), 1.0, atol=1e-6, err_msg="training max must map to +1")
    assert np.all(np.isfinite(np.asarray(xs))), "a constant feature must not divide by zero"
    np.testing.assert_allclose(np.asarray(sc.unscale_x(xs)), np.asarray(x), rtol=1e-6, atol=1e-5)
    np.testing.assert_allclose(np.asarray(sc.unscale_y(sc.scale_y(y))), np.asarray(y), rtol=1e-6, atol=1e-6)


def test_masked_units_contribute_exactly_nothing():
    key = jax.random.key(1)
    n_in, h, h_max = 12, 3, 8
    x = jax.random.uniform(jax.random.key(2), (10, n_in), minval=-1, maxval=1)
    mask = hidden_mask(h, h_max)
    p = init_mlp(key, n_in, h_max, 3, h)
    np.testing.assert_array_equal(np.asarray(p["params"]["hidden"]["kernel"][:, h:]), 0.0)
    # Garbage in the masked units' weights must not change the output at all.
    junk = jax.tree.map(lambda a: a, p)
    junk["params"]["hidden"]["kernel"] = p["params"]["hidden"]["kernel"].at[:, h:].set(7.0)
    junk["params"]["out"]["kernel"] = p["params"]["out"]["kernel"].at[h:].set(-5.0)
    np.testing.assert_array_equal(np.asarray(apply_mlp(p, x, mask, 3)), np.asarray(apply_mlp(junk, x, mask, 3)))
    g = jax.grad(lambda q: jnp.sum(apply_mlp(q, x, mask, 3) ** 2))(junk)
    assert np.all(np.asarray(g["params"]["hidden"]["kernel"][:, h:]) == 0.0), "masked units must get zero gradient"
    assert np.all(np.asarray(g["params"]["out"]["kernel"][h:]) == 0.0)
    # Unit j starts the same whatever h_max: padding does not change the initial net.
    p_small = init_mlp(key, n_in, h, 3, h)
    np.testing.assert_allclose(
        np.asarray(apply_mlp(p_small, x, hidden_mask(h, h), 3)), np.asarray(apply_mlp(p, x, mask, 3)), atol=1e-6
    )


def test_predictor_is_pure_vmappable_and_jittable(tiny, cfg):
    tr = training_launches(jax.random.key(9), 4, cfg)
    obs = noisy_throws(jax.random.key(9), tr, cfg, snr_db=40.0)[:, :L_SMALL]
    fn = make_predictor(tiny)  # two SNRs -> fn(obs, snr_index)
    batch = jax.jit(jax.vmap(fn, in_axes=(0, None)))(obs, 1)
    assert batch.shape == (4, 6) and np.all(np.isfinite(np.asarray(batch)))
    one = make_predictor(tiny, snr_index=1)
    np.testing.assert_allclose(np.asarray(jax.vmap(one)(obs)), np.asarray(batch), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(
        np.asarray(predict_release(tiny, obs, snr_index=1)), np.asarray(batch), rtol=1e-6, atol=1e-6
    )
    # The SNR index may be traced (a sweep picks the model trained at its SNR).
    per_snr = jax.jit(jax.vmap(lambda s: fn(obs[0], s)))(jnp.arange(2))
    assert not np.allclose(np.asarray(per_snr[0]), np.asarray(per_snr[1])), "SNR index must pick different models"
    assert tiny.snr_index(30.0) == 1
    with pytest.raises(ValueError, match="no model trained"):
        tiny.snr_index(55.0)
    with pytest.raises(ValueError, match="first L"):
        one(jnp.zeros((L_SMALL + 1, 6)))
    with pytest.raises(ValueError, match="snr_index"):
        make_predictor(tiny, snr_index=2)


def test_save_load_predict_identical(tiny, cfg, tmp_path):
    path = tmp_path / "m.msgpack"
    save_models(path, tiny)
    assert not [p for p in os.listdir(tmp_path) if p.startswith(".tmp-")], "temporary file left behind"
    back = load_models(path, config=cfg, memory=L_SMALL)
    assert back.model == tiny.model and back.h_max == tiny.h_max
    np.testing.assert_array_equal(back.snr_db, tiny.snr_db)
    for a, b in zip(jax.tree.leaves(tiny.weights), jax.tree.leaves(back.weights), strict=True):
        np.testing.assert_array_equal(a, b)
    obs = jax.random.normal(jax.random.key(5), (3, L_SMALL, 6)) + 1.0
    for s in range(2):
        np.testing.assert_array_equal(
            np.asarray(predict_release(tiny, obs, s)), np.asarray(predict_release(back, obs, s)), err_msg="reload"
        )
    np.testing.assert_array_equal(back.metrics["test_mse"], tiny.metrics["test_mse"])


def test_load_rejects_corrupt_truncated_and_foreign_files(tiny, tmp_path):
    path = tmp_path / "m.msgpack"
    save_models(path, tiny)
    blob = path.read_bytes()
    bad = tmp_path / "bad.msgpack"
    bad.write_bytes(blob[: len(blob) // 2])
    with pytest.raises(ValueError, match="truncated or corrupt"):
        load_models(bad)
    flipped = bytearray(blob)
    flipped[len(blob) // 2] ^= 0xFF
    bad.write_bytes(bytes(flipped))
    with pytest.raises(ValueError, match="corrupt"):
        load_models(bad)
    bad.write_bytes(b"not a model")
    with pytest.raises(ValueError):
        load_models(bad)
    with pytest.raises(ValueError, match="memory L = 5, expected L = 20"):
        load_models(path, memory=20)
    with pytest.raises(ValueError, match="another configuration.*memory"):
        load_models(path, config=paper())


def test_train_models_validates_before_tracing(cfg):
    key = jax.random.key(0)
    for kw, msg in (
        ({"hidden": 0}, "hidden"),
        ({"hidden": []}, "hidden"),
        ({"snr_db": []}, "snr_db"),
        ({"model": "model3"}, "unknown model"),
        ({"optimizer": "sgd"}, "unknown optimizer"),
        ({"seeds": 0}, "seeds"),
        ({"max_iter": 0}, "max_iter"),
        ({"hidden": 6, "h_max": 4}, "h_max"),
    ):
        with pytest.raises(ValueError, match=msg):
            train_models(key, cfg, sizes=SMALL, **kw)
