"""Training of the anticipation model (SPEC §6): one pure jitted function for a whole grid.

A *training* fits one net (one head of Model 1 or 2) full-batch on the
scaled training split with an optax optimiser — L-BFGS with its zoom
linesearch by default (the natural full-batch stand-in for the paper's
scaled conjugate gradient), Adam as an option — for at most ``max_iter``
iterations, and stops ``patience`` iterations after the best validation
loss; it returns the best-validation weights and the loss curves.

The training loop is a ``lax.while_loop`` (under ``vmap`` it runs until
the slowest training of the batch stops; finished ones are frozen by the
batching rule). :func:`train_models` runs the grid SNR x hidden width x
seed x head as **one** vmapped, jitted call:

- SNR: each SNR has its own data (the same launches and unit noise draws,
  scaled to that SNR) and its own scaler.
- Hidden width H: every net is padded to ``h_max`` = max(H) units and the
  unused units are masked (see :mod:`rals_jax.anticipation`), so that H is a
  traced value. Masked units contribute exactly nothing and stay exactly 0.
- Seeds: the initial weights come from ``fold_in(fold_in(key, INIT_TAG), seed)``
  (then ``fold_in(., head)``), on the seed *index*, never the batch
  position, and not on the SNR or H: a given seed starts from the same
  weights in every cell (common random numbers across the grid).

The input memory L sets the input width 6L and is static: a different L is
a different program (a separate compile), as are ``max_iter`` (the length
of the curves), ``h_max``, the model kind and the optimiser.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from rals_jax.anticipation import HEADS, MODELS, Scaler, Trained, hidden_mask, init_mlp, predict_scaled
from rals_jax.config import Config
from rals_jax.datasets import PAPER_SPLITS, Splits, make_splits

OPTIMIZERS = ("lbfgs", "adam")
#: fold_in tag of the weight-initialisation keys (distinct from the dataset's tags).
INIT_TAG = 11


@dataclasses.dataclass(frozen=True)
class TrainSpec:
    """Static training settings (each value is its own compile).

    Attributes:
      model: "model1" or "model2".
      optimizer: "lbfgs" or "adam".
      max_iter: iteration cap; the curves have max_iter + 1 entries.
      h_max: padded hidden width.
      learning_rate: Adam step size (unused by L-BFGS, whose linesearch sets the step).
      memory_size: L-BFGS history length.
    """

    model: str = "model2"
    optimizer: str = "lbfgs"
    max_iter: int = 5000
    h_max: int = 5
    learning_rate: float = 1e-2
    memory_size: int = 10


class EarlyStop(NamedTuple):
    """Early-stopping bookkeeping (a pytree).

    Attributes:
      best_val: () lowest validation loss so far.
      best_iter: () int iteration that reached it.
      best_params: the weights at that iteration.
      done: () bool, ``patience`` iterations have passed since the best.
    """

    best_val: jnp.ndarray
    best_iter: jnp.ndarray
    best_params: Any
    done: jnp.ndarray


def early_stop_init(val_loss, params) -> EarlyStop:
    """State after iteration 0 (the initial weights count as a candidate)."""
    return EarlyStop(jnp.asarray(val_loss), jnp.asarray(0, jnp.int32), params, jnp.asarray(False))


def early_stop_update(state: EarlyStop, it, val_loss, params, patience) -> EarlyStop:
    """Record iteration ``it``'s validation loss; pure, jit/vmap friendly.

    The best iterate is the first one with the strictly lowest loss (a NaN
    loss never counts as better). ``done`` turns true once ``patience``
    iterations have passed without improvement, i.e. at it = best_iter + patience.
    """
    better = val_loss < state.best_val
    best_iter = jnp.where(better, jnp.asarray(it, jnp.int32), state.best_iter)
    return EarlyStop(
        best_val=jnp.where(better, val_loss, state.best_val),
        best_iter=best_iter,
        best_params=jax.tree.map(lambda n, o: jnp.where(better, n, o), params, state.best_params),
        done=(jnp.asarray(it, jnp.int32) - best_iter) >= patience,
    )


class HeadResult(NamedTuple):
    """Result of one training (one head).

    Attributes:
      params: best-validation weights.
      train_loss, val_loss: (max_iter + 1,) scaled MSE per iteration, NaN after the stop.
      stop_iter: () int iterations run.
      best_iter: () int iteration of the returned weights.
      best_val: () scaled validation MSE of the returned weights.
    """

    params: Any
    train_loss: jnp.ndarray
    val_loss: jnp.ndarray
    stop_iter: jnp.ndarray
    best_iter: jnp.ndarray
    best_val: jnp.ndarray


def _mse(params, x, y, mask):
    from rals_jax.anticipation import apply_mlp

    return jnp.mean((apply_mlp(params, x, mask, y.shape[-1]) - y) ** 2)


def _optimizer(spec: TrainSpec):
    if spec.optimizer == "lbfgs":
        return optax.lbfgs(memory_size=spec.memory_size)
    return optax.adam(spec.learning_rate)


def train_head(key, x_train, y_train, x_val, y_val, hidden, patience, spec: TrainSpec) -> HeadResult:
    """Train one net full-batch with early stopping (pure; vmap it for grids).

    Args:
      key: init key of this net.
      x_train, x_val: (n, 6L) scaled inputs; y_train, y_val: (n, n_out) scaled targets.
      hidden: () int H (traced), 1 <= H <= spec.h_max.
      patience: () int, iterations after the best validation loss before stopping.
      spec: static settings.
    """
    dtype = x_train.dtype
    mask = hidden_mask(hidden, spec.h_max, dtype)
    params = init_mlp(key, x_train.shape[-1], spec.h_max, y_train.shape[-1], hidden, dtype)

    def loss_train(p):
        return _mse(p, x_train, y_train, mask)

    def loss_val(p):
        return _mse(p, x_val, y_val, mask)

    opt = _optimizer(spec)
    nan = jnp.full((spec.max_iter + 1,), jnp.nan, dtype)
    value, grad = jax.value_and_grad(loss_train)(params)
    va0 = loss_val(params)
    # The carry holds the training loss and gradient at the current weights:
    # the L-BFGS linesearch already evaluated them at the accepted step, so we
    # read them from its state instead of calling optax.value_and_grad_from_state,
    # whose lax.cond would evaluate the loss twice under vmap.
    carry = (
        jnp.asarray(0, jnp.int32),
        params,
        opt.init(params),
        value,
        grad,
        early_stop_init(va0, params),
        nan.at[0].set(value),
        nan.at[0].set(va0),
    )

    def cond(c):
        it, es = c[0], c[5]
        return (it < spec.max_iter) & ~es.done

    def body(c):
        it, p, state, value, grad, es, tr, va = c
        if spec.optimizer == "lbfgs":
            updates, state = opt.update(grad, state, p, value=value, grad=grad, value_fn=loss_train)
            p = optax.apply_updates(p, updates)
            value, grad = optax.tree.get(state, "value"), optax.tree.get(state, "grad")
        else:
            updates, state = opt.update(grad, state, p)
            p = optax.apply_updates(p, updates)
            value, grad = jax.value_and_grad(loss_train)(p)
        it = it + 1
        v = loss_val(p)
        es = early_stop_update(es, it, v, p, patience)
        return it, p, state, value, grad, es, tr.at[it].set(value), va.at[it].set(v)

    it, _, _, _, _, es, tr, va = jax.lax.while_loop(cond, body, carry)
    return HeadResult(es.best_params, tr, va, it, es.best_iter, es.best_val)


class GridData(NamedTuple):
    """Scaled data of every SNR (leading axis n_snr); targets split per head.

    Attributes:
      x_train, x_val: (n_snr, n, 6L); y_train, y_val: (n_snr, n_heads, n, n_out).
    """

    x_train: jnp.ndarray
    y_train: jnp.ndarray
    x_val: jnp.ndarray
    y_val: jnp.ndarray


def _train_grid(key, data: GridData, hidden, seeds, patience, spec: TrainSpec) -> HeadResult:
    """Every (SNR, H, seed, head) training; result leaves (n_snr, n_h, n_seed, n_heads, ...)."""
    k_init = jax.random.fold_in(key, INIT_TAG)
    n_heads = len(HEADS[spec.model])

    def cell(x_tr, y_tr, x_va, y_va, h, seed):
        k_seed = jax.random.fold_in(k_init, seed)
        keys = jax.vmap(lambda j: jax.random.fold_in(k_seed, j))(jnp.arange(n_heads))
        return jax.vmap(train_head, in_axes=(0, None, 0, None, 0, None, None, None))(
            keys, x_tr, y_tr, x_va, y_va, h, patience, spec
        )

    over_seed = jax.vmap(cell, in_axes=(None, None, None, None, None, 0))
    over_h = jax.vmap(over_seed, in_axes=(None, None, None, None, 0, None))
    over_snr = jax.vmap(over_h, in_axes=(0, 0, 0, 0, None, None))
    return over_snr(data.x_train, data.y_train, data.x_val, data.y_val, hidden, seeds)


train_grid = jax.jit(_train_grid, static_argnames=("spec",))


def _split_heads(y, model):
    return jnp.stack([y[..., lo:hi] for lo, hi in HEADS[model]], axis=-3)


def _eval_metrics(params, scaler: Scaler, x, y, hidden, h_max: int, model: str):
    """(..., 3) physical MSE [all, pos, vel] of grid params on one split per SNR."""

    def one(p, sc, xs, ys, h):
        pred = sc.unscale_y(predict_scaled(p, sc.scale_x(xs), hidden_mask(h, h_max, xs.dtype), model))
        err = (pred - ys) ** 2
        return jnp.stack([err.mean(), err[:, :3].mean(), err[:, 3:].mean()])

    over_seed = jax.vmap(one, in_axes=(0, None, None, None, None))
    over_h = jax.vmap(over_seed, in_axes=(0, None, None, None, 0))
    return jax.vmap(over_h, in_axes=(0, 0, 0, 0, None))(params, scaler, x, y, hidden)


_eval_metrics_jit = jax.jit(_eval_metrics, static_argnames=("h_max", "model"))


def _as_list(v, name) -> list:
    if isinstance(v, (str, bytes)):
        raise ValueError(f"{name} must be a number or a sequence of numbers, got {v!r}")
    if np.ndim(v) == 0:
        return [v]
    out = list(np.asarray(v).reshape(-1))
    if not out:
        raise ValueError(f"{name} must not be empty")
    return out


def _int_list(v, name, lo) -> list[int]:
    out = []
    for x in _as_list(v, name):
        if isinstance(x, bool) or not float(x).is_integer() or int(x) < lo:
            raise ValueError(f"{name} must be integer(s) >= {lo}, got {v!r}")
        out.append(int(x))
    return out


def _check_positive_int(v, name, lo=1) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
        raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")
    return int(v)


def check_train_args(snr_db, hidden, seeds, model, optimizer, max_iter, patience, learning_rate, memory_size, h_max):
    """Validate :func:`train_models`' arguments (no tracing); returns them normalised.

    Returns:
      (snrs list[float], hidden list[int], seed indices list[int], max_iter, patience, h_max, memory_size).
    """
    if model not in MODELS:
        raise ValueError(f"unknown model {model!r}; choose one of {MODELS}")
    if optimizer not in OPTIMIZERS:
        raise ValueError(f"unknown optimizer {optimizer!r}; choose one of {OPTIMIZERS}")
    snrs = [float(s) for s in _as_list(snr_db, "snr_db")]
    if not all(np.isfinite(snrs)):
        raise ValueError(f"snr_db must be finite, got {snr_db!r}")
    hs = _int_list(hidden, "hidden", 1)
    seed_ids = list(range(_check_positive_int(seeds, "seeds"))) if np.ndim(seeds) == 0 else _int_list(seeds, "seeds", 0)
    max_iter = _check_positive_int(max_iter, "max_iter")
    patience = _check_positive_int(patience, "patience")
    h_max = max(hs) if h_max is None else _check_positive_int(h_max, "h_max")
    if h_max < max(hs):
        raise ValueError(f"h_max ({h_max}) must be >= the largest hidden width ({max(hs)})")
    if not (isinstance(learning_rate, (int, float)) and learning_rate > 0):
        raise ValueError(f"learning_rate must be > 0, got {learning_rate!r}")
    memory_size = _check_positive_int(memory_size, "memory_size")

    return snrs, hs, seed_ids, max_iter, patience, h_max, memory_size


def train_models(
    key: jax.Array,
    config: Config,
    snr_db: float | Sequence[float] = 40.0,
    hidden: int | Sequence[int] = 5,
    seeds: int | Sequence[int] = 1,
    model: str = "model2",
    optimizer: str = "lbfgs",
    max_iter: int = 5000,
    patience: int = 250,
    *,
    sizes: Sequence[int] = PAPER_SPLITS,
    learning_rate: float = 1e-2,
    memory_size: int = 10,
    h_max: int | None = None,
    splits: Sequence[Splits] | None = None,
) -> Trained:
    """Train a grid of anticipation models (SNR x H x seed) in one vmapped call.

    Args:
      key: PRNG key: data from :func:`rals_jax.datasets.make_splits` (training
        stream), initial weights from ``fold_in(key, INIT_TAG)``.
      config: configuration; L = ``config.static.memory`` (static: another L
        is another compile).
      snr_db: training SNR(s), dB; each SNR gets its own data and scaler.
      hidden: hidden width(s) H >= 1 (padded to ``h_max`` and masked).
      seeds: number of restarts (indices 0..n-1) or explicit seed indices.
      model: "model1" (6L -> H -> 6) or "model2" (two nets 6L -> H -> 3).
      optimizer: "lbfgs" (optax L-BFGS + zoom linesearch) or "adam".
      max_iter: iteration cap per training (paper: 5000).
      patience: stop this many iterations after the best validation loss (paper: 250).
      sizes: (train, val, test) split sizes (paper: 1500, 1000, 500).
      learning_rate: Adam step size.
      memory_size: L-BFGS history.
      h_max: padded width (default max(hidden)); the same h_max gives the
        same trajectory for a net whatever else is in the grid.
      splits: precomputed unscaled splits, one per SNR (skips data generation).

    Returns:
      :class:`rals_jax.anticipation.Trained` with grid axes (SNR, H, seed).
    """
    snrs, hs, seed_ids, max_iter, patience, h_max, memory_size = check_train_args(
        snr_db, hidden, seeds, model, optimizer, max_iter, patience, learning_rate, memory_size, h_max
    )
    if splits is None:
        splits = make_splits(key, config, snrs, sizes)
    elif len(splits) != len(snrs):
        raise ValueError(f"got {len(splits)} splits for {len(snrs)} SNRs")
    n_in = 6 * config.static.memory
    for s in splits:
        for part in s:
            if part.x.ndim != 2 or part.x.shape[1] != n_in or part.y.shape != (part.x.shape[0], 6):
                raise ValueError(
                    f"splits must hold (n, 6L = {n_in}) inputs and (n, 6) targets; got {part.x.shape}, {part.y.shape}"
                )

    scalers = [Scaler.fit(s.train.x, s.train.y) for s in splits]
    scaler = jax.tree.map(lambda *a: jnp.stack(a), *scalers)
    data = GridData(
        x_train=jnp.stack([sc.scale_x(s.train.x) for sc, s in zip(scalers, splits, strict=True)]),
        y_train=jnp.stack([_split_heads(sc.scale_y(s.train.y), model) for sc, s in zip(scalers, splits, strict=True)]),
        x_val=jnp.stack([sc.scale_x(s.val.x) for sc, s in zip(scalers, splits, strict=True)]),
        y_val=jnp.stack([_split_heads(sc.scale_y(s.val.y), model) for sc, s in zip(scalers, splits, strict=True)]),
    )
    spec = TrainSpec(model, optimizer, max_iter, h_max, float(learning_rate), memory_size)
    hidden_arr = jnp.asarray(hs, jnp.int32)
    res = train_grid(key, data, hidden_arr, jnp.asarray(seed_ids, jnp.int32), jnp.asarray(patience, jnp.int32), spec)

    metrics = {}
    for name, part in (("train_mse", 0), ("val_mse", 1), ("test_mse", 2)):
        x = jnp.stack([s[part].x for s in splits])
        y = jnp.stack([s[part].y for s in splits])
        metrics[name] = np.asarray(_eval_metrics_jit(res.params, scaler, x, y, hidden_arr, h_max, model))
    curves = {
        "train_loss": np.asarray(res.train_loss),
        "val_loss": np.asarray(res.val_loss),
        "stop_iter": np.asarray(res.stop_iter),
        "best_iter": np.asarray(res.best_iter),
        "best_val": np.asarray(res.best_val),
    }
    return Trained(
        model=model,
        config=config,
        snr_db=np.asarray(snrs, np.float64),
        hidden=np.asarray(hs, np.int64),
        seeds=np.asarray(seed_ids, np.int64),
        h_max=h_max,
        params=jax.tree.map(np.asarray, res.params),
        scaler=jax.tree.map(np.asarray, scaler),
        metrics=metrics,
        curves=curves,
        options={
            "optimizer": optimizer,
            "max_iter": max_iter,
            "patience": patience,
            "sizes": [int(p.x.shape[0]) for p in splits[0]],
            "learning_rate": float(learning_rate),
            "memory_size": memory_size,
        },
    )
