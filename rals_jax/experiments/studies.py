"""The paper's anticipation studies (§4.2, Figs. 5-10) and honest baselines.

Every study returns plain data (NumPy arrays in dicts) and trains several
seeds (restarts); MSE triples are in physical units, ordered
[all 6 outputs, position (m^2), velocity ((m/s)^2)]:

- :func:`mse_vs_memory` — MSE vs input memory L (Fig. 5 for Model 1, use
  ``[..., 0]``; Figs. 9 and 10 for Model 2, ``[..., 1]`` and ``[..., 2]``).
  Each L is its own compile (the input width is 6L).
- :func:`mse_vs_hidden` — MSE vs hidden width H (Fig. 6), one vmapped call.
- :func:`noisy_copies_prediction` — predicted release states from many noisy
  copies of one reference throw (Figs. 7, 8; the paper uses uniform noise at
  40 dB: pass ``paper(noise="uniform")``).
- :func:`compare_baselines` — the MLP's test MSE next to predict-the-mean,
  ridge regression on the same scaled features, and extrapolation of the
  last observed samples.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from rals_jax.config import Config, paper
from rals_jax.estimate.anticipation import Scaler, TrainedModels, predict_release
from rals_jax.estimate.datasets import (
    PAPER_SPLITS,
    Split,
    Splits,
    dataset_from_launches,
    split_dataset,
    training_launches,
)
from rals_jax.estimate.training import train_models
from rals_jax.keys import DATASET_NOISE, EVAL_STREAM
from rals_jax.world.launches import Launches, sample_launches
from rals_jax.world.sensing import noisy_throws


def with_memory(config: Config, memory: int) -> Config:
    """A copy of ``config`` with input memory L = ``memory``."""
    return config.replace(static=dataclasses.replace(config.static, memory=int(memory)))


def _metrics_dict(trained: TrainedModels, axis_name: str, axis_values) -> dict:
    return {
        axis_name: np.asarray(axis_values),
        "train": trained.metrics["train_mse"],
        "val": trained.metrics["val_mse"],
        "test": trained.metrics["test_mse"],
        "stop_iter": trained.curves["stop_iter"],
    }


def mse_vs_memory(
    key: jax.Array,
    config: Config | None = None,
    memories: Sequence[int] = (5, 10, 15, 20, 25, 30),
    model: str = "model2",
    snr_db: float = 40.0,
    hidden: int = 5,
    seeds: int = 3,
    sizes: Sequence[int] = PAPER_SPLITS,
    **train_kw,
) -> dict:
    """MSE vs input memory L (paper Figs. 5, 9, 10); the launches are shared by every L.

    Returns:
      ``memory`` (n_L,), and ``train``/``val``/``test`` (n_L, seeds, 3) MSE
      [all, pos, vel], ``stop_iter`` (n_L, seeds, n_heads).
    """
    config = paper() if config is None else config
    memories = [int(m) for m in memories]
    if not memories:
        raise ValueError("memories must not be empty")
    for m in memories:
        if not 1 <= m < config.static.throw_samples:
            raise ValueError(f"each memory L must satisfy 1 <= L < T = {config.static.throw_samples}, got {m}")
    launches = training_launches(key, sum(sizes), config)
    out = {"memory": np.asarray(memories), "train": [], "val": [], "test": [], "stop_iter": []}
    for m in memories:
        cfg = with_memory(config, m)
        sp = split_dataset(*dataset_from_launches(key, launches, cfg, snr_db), sizes)
        t = train_models(key, cfg, snr_db, hidden, seeds, model, splits=[sp], **train_kw)
        for name, k in (("train", "train_mse"), ("val", "val_mse"), ("test", "test_mse")):
            out[name].append(t.metrics[k][0, 0])
        out["stop_iter"].append(t.curves["stop_iter"][0, 0])
    return {k: np.stack(v) if isinstance(v, list) else v for k, v in out.items()}


def mse_vs_hidden(
    key: jax.Array,
    config: Config | None = None,
    hidden: Sequence[int] = tuple(range(2, 21)),
    model: str = "model1",
    snr_db: float = 40.0,
    seeds: int = 3,
    sizes: Sequence[int] = PAPER_SPLITS,
    **train_kw,
) -> dict:
    """MSE vs hidden width H (paper Fig. 6), all widths and seeds in one vmapped call.

    Returns:
      ``hidden`` (n_H,), ``train``/``val``/``test`` (n_H, seeds, 3), ``stop_iter``.
    """
    config = paper() if config is None else config
    t = train_models(key, config, snr_db, list(hidden), seeds, model, sizes=sizes, **train_kw)
    d = _metrics_dict(t, "hidden", t.hidden)
    return {k: (v[0] if k != "hidden" else v) for k, v in d.items()}


def copies_of_throw(p0, v0, n: int) -> Launches:
    """``n`` copies of one launch with distinct indices 0..n-1 (so each copy gets its own noise)."""
    p0, v0 = jnp.asarray(p0), jnp.asarray(v0)
    return Launches(
        p0=jnp.broadcast_to(p0, (n, 3)),
        v0=jnp.broadcast_to(v0, (n, 3)),
        tof=jnp.zeros((n,), p0.dtype),
        t_ground=jnp.zeros((n,), p0.dtype),
        index=jnp.arange(n, dtype=jnp.int32),
    )


def noisy_copies_prediction(
    key: jax.Array,
    trained: TrainedModels,
    config: Config | None = None,
    n_copies: int = 500,
    snr_db: float = 40.0,
    launch_index: int = 0,
    snr_index: int | None = None,
) -> dict:
    """Release states predicted from noisy copies of one reference throw (paper Figs. 7, 8).

    The reference throw is launch ``launch_index`` of the evaluation stream
    (never seen in training). Its ``n_copies`` noisy observations differ
    only in their noise draws.

    Args:
      key: PRNG key (the launch and the noise).
      trained: the model(s) to apply.
      config: noise settings; default ``paper(noise="uniform")`` with the model's L.
      n_copies: noisy copies.
      snr_db: phase-A SNR of the copies, dB.
      launch_index: which evaluation launch is the reference.
      snr_index: which training SNR's model; default the one closest to ``snr_db``.

    Returns:
      ``true`` (6,) release state, ``pred`` (n_copies, 6) predictions,
      ``mean``/``std`` (6,), ``mse`` (3,) [all, pos, vel]; m and m/s.
    """
    config = paper(noise="uniform", memory=trained.memory) if config is None else config
    if config.static.memory != trained.memory:
        raise ValueError(f"config has L = {config.static.memory} but the model was trained for L = {trained.memory}")
    ref = sample_launches(key, 1, config, stream=EVAL_STREAM, start=int(launch_index))
    copies = copies_of_throw(ref.p0[0], ref.v0[0], int(n_copies))
    obs = noisy_throws(jax.random.fold_in(key, DATASET_NOISE), copies, config, snr_db=snr_db)[:, : trained.memory]
    if snr_index is None:
        snr_index = int(np.argmin(np.abs(trained.snr_db - snr_db)))
    pred = np.asarray(predict_release(trained, obs, snr_index=snr_index))  # weights traced: no compile per model
    true = np.concatenate([np.asarray(ref.p0[0]), np.asarray(ref.v0[0])])
    err = (pred - true) ** 2
    return {
        "true": true,
        "pred": pred,
        "mean": pred.mean(0),
        "std": pred.std(0),
        "mse": np.array([err.mean(), err[:, :3].mean(), err[:, 3:].mean()]),
    }


def _mse3(pred, y) -> np.ndarray:
    err = (np.asarray(pred, np.float64) - np.asarray(y, np.float64)) ** 2
    return np.array([err.mean(), err[:, :3].mean(), err[:, 3:].mean()])


def mean_baseline(splits: Splits) -> np.ndarray:
    """Test MSE [all, pos, vel] of predicting the training-target mean."""
    return _mse3(np.broadcast_to(np.asarray(splits.train.y).mean(0), splits.test.y.shape), splits.test.y)


def ridge_baseline(splits: Splits, lambdas: Sequence[float] = tuple(10.0 ** np.arange(-6, 3))) -> dict:
    """Ridge (linear least squares) regression on the same [-1, 1]-scaled features and targets.

    The regularisation is chosen on the validation split; the bias is not
    penalised. Solved in float64 with NumPy.

    Returns:
      ``test`` (3,) MSE [all, pos, vel] in physical units, ``val`` (3,), ``lambda``.
    """
    sc = Scaler.fit(splits.train.x, splits.train.y)

    def design(part: Split):
        xs = np.asarray(sc.scale_x(part.x), np.float64)
        return np.concatenate([xs, np.ones((xs.shape[0], 1))], axis=1)

    a_tr, y_tr = design(splits.train), np.asarray(sc.scale_y(splits.train.y), np.float64)
    gram, rhs = a_tr.T @ a_tr, a_tr.T @ y_tr
    reg = np.eye(gram.shape[0])
    reg[-1, -1] = 0.0
    best = None
    for lam in lambdas:
        w = np.linalg.solve(gram + lam * reg, rhs)
        pred = np.asarray(sc.unscale_y(jnp.asarray(design(splits.val) @ w, splits.val.y.dtype)))
        val = _mse3(pred, splits.val.y)
        if best is None or val[0] < best[0][0]:
            best = (val, lam, w)
    val, lam, w = best
    pred = np.asarray(sc.unscale_y(jnp.asarray(design(splits.test) @ w, splits.test.y.dtype)))
    return {"test": _mse3(pred, splits.test.y), "val": val, "lambda": float(lam)}


def extrapolate_release(x: np.ndarray, config: Config, constant_acceleration: bool = True) -> np.ndarray:
    """Extrapolate the last observed sample to the release, T - L samples later.

    From the last observed position p and velocity v (sample L), with the
    acceleration a from the finite difference of the last two observed
    velocities: p_rel = p + v t + a t^2 / 2, v_rel = v + a t, t = (T - L) dt
    (a = 0 for the constant-velocity variant). Needs L >= 2 for a.

    Args:
      x: (n, 6L) features (positions then velocities, unscaled).
      config: for T, L and dt.

    Returns:
      (n, 6) predicted release position (m) and velocity (m/s).
    """
    s = config.static
    n, mem = x.shape[0], s.memory
    pos = np.asarray(x[:, : 3 * mem], np.float64).reshape(n, mem, 3)
    vel = np.asarray(x[:, 3 * mem :], np.float64).reshape(n, mem, 3)
    t = (s.throw_samples - mem) * s.dt
    a = (vel[:, -1] - vel[:, -2]) / s.dt if (constant_acceleration and mem >= 2) else np.zeros_like(vel[:, -1])
    return np.concatenate([pos[:, -1] + vel[:, -1] * t + 0.5 * a * t * t, vel[:, -1] + a * t], axis=1)


def compare_baselines(
    key: jax.Array,
    config: Config | None = None,
    snr_db: float = 40.0,
    model: str = "model2",
    hidden: int = 5,
    seeds: int = 3,
    sizes: Sequence[int] = PAPER_SPLITS,
    **train_kw,
) -> dict:
    """Test MSE [all, pos, vel] of the MLP next to simple baselines, on the same splits.

    Returns:
      ``mlp`` (seeds, 3) per restart, ``mlp_best_val`` (3,) the restart chosen
      on validation, ``mean``, ``ridge``, ``extrapolate_ca`` (constant
      acceleration), ``extrapolate_cv`` (constant velocity): (3,) each;
      ``ridge_lambda``.
    """
    config = paper() if config is None else config
    launches = training_launches(key, sum(sizes), config)
    sp = split_dataset(*dataset_from_launches(key, launches, config, snr_db), sizes)
    t = train_models(key, config, snr_db, hidden, seeds, model, splits=[sp], **train_kw)
    mlp = t.metrics["test_mse"][0, 0]
    best = int(np.argmin(t.metrics["val_mse"][0, 0, :, 0]))
    ridge = ridge_baseline(sp)
    return {
        "mlp": mlp,
        "mlp_best_val": mlp[best],
        "mean": mean_baseline(sp),
        "ridge": ridge["test"],
        "ridge_lambda": ridge["lambda"],
        "extrapolate_ca": _mse3(extrapolate_release(np.asarray(sp.test.x), config, True), sp.test.y),
        "extrapolate_cv": _mse3(extrapolate_release(np.asarray(sp.test.x), config, False), sp.test.y),
    }
