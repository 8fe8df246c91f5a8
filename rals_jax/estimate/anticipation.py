"""The anticipation model of RALS (docs/model.md §6, paper §4.2): architecture, scaler, predictor.

From the first L noisy phase-A samples (L, 6) the model predicts the release
state (6,) = position (m), velocity (m/s). Two variants:

- **Model 1**: one MLP 6L -> H -> 6.
- **Model 2** (the one RALS uses): two MLPs 6L -> H -> 3, one for the release
  position, one for the velocity, trained separately.

Each net has one logistic (sigmoid) hidden layer and a linear output. Inputs
and targets are mapped to [-1, 1] with MATLAB ``mapminmax`` statistics of the
training split (:class:`Scaler`); the scaler is saved with the weights.

Padding and masking: so that nets of different hidden width H can be
trained in one vmapped call, every net has ``h_max`` hidden units and a
0/1 ``mask`` of shape (h_max,) whose first H entries are 1. A masked unit's
activation is multiplied by 0 before the output layer, so it contributes
exactly nothing to the output and its weights get exactly zero gradient;
training also keeps them at exactly 0.

A net of Model 1 or 2 is one *head*; a trained model stacks its heads along
an axis: ``model1`` has 1 head (outputs 0:6), ``model2`` has 2 (0:3, 3:6).
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Callable
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from rals_jax.config import TRACED_RANGES, Config, check_int, check_real
from rals_jax.estimate.datasets import features
from rals_jax.prng import normal as prng_normal

#: Output columns of each head, per model kind.
HEADS: dict[str, tuple[tuple[int, int], ...]] = {
    "model1": ((0, 6),),
    "model2": ((0, 3), (3, 6)),
}
MODELS = tuple(HEADS)


class MLP(nn.Module):
    """One hidden sigmoid layer of ``hidden`` units (some masked), linear output.

    Attributes:
      hidden: h_max, the padded hidden width.
      out: number of outputs.
    """

    hidden: int
    out: int

    @nn.compact
    def __call__(self, x: jnp.ndarray, mask: jnp.ndarray) -> jnp.ndarray:
        """(..., n_in) scaled features, (hidden,) 0/1 mask -> (..., out) scaled outputs."""
        h = nn.sigmoid(nn.Dense(self.hidden, name="hidden")(x))
        # Multiplying by the mask (not slicing) keeps shapes static under vmap over H.
        return nn.Dense(self.out, name="out")(h * _lead(mask, h))


def _lead(a: jnp.ndarray, like: jnp.ndarray) -> jnp.ndarray:
    """``a`` with leading unit axes to the rank of ``like`` (explicit broadcasting)."""
    return a.reshape((1,) * (like.ndim - a.ndim) + a.shape)


def hidden_mask(hidden, h_max: int, dtype=None) -> jnp.ndarray:
    """(h_max,) mask, 1 for the first ``hidden`` units and 0 after (``hidden`` may be traced)."""
    dtype = jnp.zeros(()).dtype if dtype is None else dtype
    return (jnp.arange(h_max) < hidden).astype(dtype)


def init_mlp(key: jax.Array, n_in: int, h_max: int, n_out: int, hidden, dtype=None) -> dict:
    """Initial weights of one net, masked units exactly 0.

    Each hidden unit j draws its weights from ``fold_in(key, j)``, so unit j
    starts the same whatever H or h_max (a net of width 5 padded to 20 starts
    like the unpadded one). Hidden kernel ~ N(0, 1/n_in) (LeCun, inputs in
    [-1, 1]), output kernel ~ N(0, 1/H), biases 0.

    Returns:
      flax params ``{"params": {"hidden": {kernel (n_in, h_max), bias (h_max,)},
      "out": {kernel (h_max, n_out), bias (n_out,)}}}``.
    """
    dtype = jnp.zeros(()).dtype if dtype is None else dtype
    k_h, k_o = jax.random.split(key)
    units = jnp.arange(h_max)
    # rals_jax.prng.normal is jax.random.normal bit for bit; in float32 it compiles in a
    # quarter of the time (XLA CPU's rolled threefry loop costs ~1 s per draw).
    w1 = jax.vmap(lambda j: prng_normal(jax.random.fold_in(k_h, j), (n_in,), dtype))(units).T
    w2 = jax.vmap(lambda j: prng_normal(jax.random.fold_in(k_o, j), (n_out,), dtype))(units)
    mask = hidden_mask(hidden, h_max, dtype)
    h = jnp.maximum(jnp.asarray(hidden, dtype), 1.0)
    return {
        "params": {
            "hidden": {"kernel": w1 * mask[None, :] / np.sqrt(n_in), "bias": jnp.zeros((h_max,), dtype)},
            "out": {"kernel": w2 * mask[:, None] / jnp.sqrt(h), "bias": jnp.zeros((n_out,), dtype)},
        }
    }


def apply_mlp(params: dict, x: jnp.ndarray, mask: jnp.ndarray, n_out: int) -> jnp.ndarray:
    """Run one net: params of :func:`init_mlp`, (..., n_in), (h_max,) -> (..., n_out)."""
    h_max = params["params"]["hidden"]["bias"].shape[-1]
    return MLP(hidden=h_max, out=n_out).apply(params, x, mask)


@struct.dataclass
class Scaler:
    """MATLAB ``mapminmax`` to [-1, 1], per feature, from training-split statistics.

    Attributes:
      x_min, x_max: (..., 6L) feature range of the training inputs (m, m/s).
      y_min, y_max: (..., 6) range of the training targets (m, m/s).
    """

    x_min: jnp.ndarray
    x_max: jnp.ndarray
    y_min: jnp.ndarray
    y_max: jnp.ndarray

    @staticmethod
    def fit(x: jnp.ndarray, y: jnp.ndarray) -> Scaler:
        """Statistics of (n, 6L) inputs and (n, 6) targets."""
        return Scaler(x.min(0), x.max(0), y.min(0), y.max(0))

    def scale_x(self, x):
        return _to_unit(x, self.x_min, self.x_max)

    def scale_y(self, y):
        return _to_unit(y, self.y_min, self.y_max)

    def unscale_y(self, y_scaled):
        return _from_unit(y_scaled, self.y_min, self.y_max)

    def unscale_x(self, x_scaled):
        return _from_unit(x_scaled, self.x_min, self.x_max)


def _gain(lo, hi):
    # mapminmax leaves a constant feature's gain at 1 rather than dividing by 0.
    rng = hi - lo
    return jnp.where(rng > 0, 2.0 / jnp.where(rng > 0, rng, 1.0), 1.0)


def _to_unit(v, lo, hi):
    return (v - _lead(lo, v)) * _lead(_gain(lo, hi), v) - 1.0


def _from_unit(u, lo, hi):
    return (u + 1.0) / _lead(_gain(lo, hi), u) + _lead(lo, u)


def predict_scaled(head_params: dict, x_scaled: jnp.ndarray, mask: jnp.ndarray, model: str) -> jnp.ndarray:
    """All heads of one model: params with a leading head axis, (..., 6L) -> (..., 6) scaled."""
    spans = HEADS[model]
    outs = [
        apply_mlp(jax.tree.map(lambda a, i=i: a[i], head_params), x_scaled, mask, hi - lo)
        for i, (lo, hi) in enumerate(spans)
    ]
    return jnp.concatenate(outs, axis=-1)


@dataclasses.dataclass(frozen=True)
class TrainedModels:
    """A grid of trained anticipation models (output of ``train_models``).

    Grid axes, in order: SNR (n_snr), hidden width (n_hidden), seed (n_seeds).

    Attributes:
      model: "model1" or "model2".
      config: the configuration the data came from (L = ``config.static.memory``).
      snr_db: (n_snr,) training SNRs, dB.
      hidden: (n_hidden,) hidden widths H.
      seeds: (n_seeds,) seed indices (init key ``fold_in(key, seed)``).
      h_max: padded hidden width of the stored weights.
      weights: the nets' flax parameters, leaves (n_snr, n_hidden, n_seeds, n_heads, ...).
      scaler: :class:`Scaler`, leaves (n_snr, ...) (one per SNR's training split).
      metrics: ``train_mse``, ``val_mse``, ``test_mse``: (n_snr, n_hidden, n_seeds, 3)
        MSE in physical units of [all 6 outputs, position (m^2), velocity ((m/s)^2)]
        of the best-validation weights; ``val_component_mse`` (n_snr, n_hidden,
        n_seeds, 6), the validation MSE of each output (m^2, (m/s)^2): the fused
        estimator's prior variance (:meth:`residual_variance`). Files written
        before it existed lack it.
      curves: ``train_loss``, ``val_loss`` (n_snr, n_hidden, n_seeds, n_heads, max_iter + 1)
        scaled MSE per iteration (index 0 = initial weights, NaN after the
        stop); ``stop_iter``, ``best_iter`` (..., n_heads) int; ``best_val``
        (..., n_heads) scaled validation MSE of the returned weights.
      options: training hyper-parameters (optimizer, max_iter, patience, ...).
    """

    model: str
    config: Config
    snr_db: np.ndarray
    hidden: np.ndarray
    seeds: np.ndarray
    h_max: int
    weights: Any
    scaler: Scaler
    metrics: dict
    curves: dict
    options: dict = dataclasses.field(default_factory=dict)

    @property
    def memory(self) -> int:
        """L, input samples."""
        return self.config.static.memory

    def missing_snrs(self, snr_db) -> list[float]:
        """The SNRs (dB) of ``snr_db`` (a sequence) with no model trained at them, to 1e-6 dB."""
        have = np.asarray(self.snr_db, np.float64)
        return [float(s) for s in snr_db if not np.isclose(have, float(s), rtol=0.0, atol=1e-6).any()]

    def snr_index(self, snr_db: float, name: str = "snr_db") -> int:
        """Index of the model trained at ``snr_db`` (dB); ValueError if there is none.

        ``snr_db`` must be a number in :func:`rals_jax.paper`'s range (text such as
        "40" or a bool is a TypeError); ``name`` is the argument named in the message.
        """
        snr_db = _named_snr(name, snr_db)
        hit = np.flatnonzero(np.isclose(self.snr_db, float(snr_db), rtol=0.0, atol=1e-6))
        if hit.size == 0:
            raise ValueError(f"no model trained at {snr_db} dB; trained SNRs: {self.snr_db.tolist()}")
        return int(hit[0])

    def residual_variance(self, hidden_index: int = 0, seed_index: int | None = None) -> np.ndarray | None:
        """The validation MSE of each output of the nets :func:`make_predictor` picks, (n_snr, 6) m^2 and (m/s)^2.

        Per training SNR, each head's components come from the seed that head
        uses (the best validation loss per head when ``seed_index`` is None,
        as :func:`make_predictor` chooses). None when the models carry no
        ``val_component_mse`` (trained before it was recorded).
        """
        mse = self.metrics.get("val_component_mse")
        if mse is None:
            return None
        mse = np.asarray(mse, np.float64)[:, hidden_index]  # (n_snr, n_seeds, 6)
        n_snr, n_heads = mse.shape[0], len(HEADS[self.model])
        seeds = _best_seeds(self, hidden_index) if seed_index is None else np.full((n_snr, n_heads), seed_index)
        out = np.empty((n_snr, 6))
        for h, (lo, hi) in enumerate(HEADS[self.model]):
            out[:, lo:hi] = mse[np.arange(n_snr), seeds[:, h], lo:hi]
        return out


def _named_snr(name: str, snr_db) -> float:
    """``snr_db`` checked as :func:`rals_jax.paper` checks ``snr_db``, the message naming ``name``."""
    unit, lo, hi, lo_open = TRACED_RANGES["snr_db"]
    return check_real(name, snr_db, lo, hi, lo_open, unit)


#: The old name of :class:`TrainedModels`, kept so that existing code still runs.
Trained = TrainedModels


def _best_seeds(trained: TrainedModels, hidden_index: int) -> np.ndarray:
    """(n_snr, n_heads) the restart with the lowest validation loss, head by head (the heads are independent nets)."""
    return np.argmin(np.asarray(trained.curves["best_val"])[:, hidden_index], axis=1)


def _select(trained: TrainedModels, hidden_index: int, seed_index: int | None):
    """Per-SNR params (n_snr, n_heads, ...) of one hidden width and chosen seeds."""
    n_snr, n_h, n_seed = len(trained.snr_db), len(trained.hidden), len(trained.seeds)
    if not 0 <= hidden_index < n_h:
        raise ValueError(f"hidden_index must be in [0, {n_h}), got {hidden_index}")
    p = jax.tree.map(lambda a: jnp.asarray(a)[:, hidden_index], trained.weights)  # (n_snr, n_seed, n_heads, ...)
    if seed_index is None:
        best = _best_seeds(trained, hidden_index)  # (n_snr, n_heads)
        n_heads = best.shape[-1]
        rows = np.arange(n_snr)[:, None]
        heads = np.arange(n_heads)[None, :]
        return jax.tree.map(lambda a: a[rows, best, heads], p)
    if not 0 <= seed_index < n_seed:
        raise ValueError(f"seed_index must be in [0, {n_seed}) or None, got {seed_index}")
    return jax.tree.map(lambda a: a[:, seed_index], p)


@dataclasses.dataclass(frozen=True)
class MLPApply:
    """The architecture of a trained anticipation model: the static half of a :class:`Predictor`.

    Frozen and hashable, and equal for every model of the same architecture,
    so models that differ only in their weights share one compiled program.

    Attributes:
      model: "model1" or "model2" (:data:`HEADS`).
      memory: L, the input samples.
      h_max: the padded hidden width of the weights (H itself is the traced mask).
      indexed: the weights stack one model per training SNR on a leading axis,
        and the call takes the SNR's index.
    """

    model: str
    memory: int
    h_max: int
    indexed: bool = False

    def __call__(self, weights: MLPWeights, obs: jnp.ndarray, *snr_index) -> jnp.ndarray:
        """(L, 6) first noisy throw samples [p m, v m/s] (and an int SNR index, may be traced) -> (6,) release state."""
        obs = jnp.asarray(obs)
        if obs.shape != (self.memory, 6):
            raise ValueError(
                f"predictor expects the first L = {self.memory} samples, shape ({self.memory}, 6); got {obs.shape}"
            )
        if len(snr_index) != int(self.indexed):
            want = "obs and an snr_index (a model per training SNR)" if self.indexed else "obs only (one model)"
            raise TypeError(f"this predictor takes {want}, got {1 + len(snr_index)} argument(s)")
        heads, scaler = weights.heads, weights.scaler
        if self.indexed:
            s = snr_index[0]
            heads, scaler = jax.tree.map(lambda a: a[s], (heads, scaler))
        x = scaler.scale_x(features(obs, self.memory))
        return scaler.unscale_y(predict_scaled(heads, x, weights.mask, self.model))


@struct.dataclass
class MLPWeights:
    """The traced half of a trained model's :class:`Predictor` (one model, or one per SNR when indexed).

    Attributes:
      heads: flax parameters of the heads, leaves ([n_snr,] n_heads, ...).
      scaler: :class:`Scaler`, leaves ([n_snr,] 6L) and ([n_snr,] 6).
      mask: (h_max,) 0/1 hidden-unit mask, 1 for the first H units.
    """

    heads: Any
    scaler: Scaler
    mask: jnp.ndarray


@dataclasses.dataclass(frozen=True)
class StaticApply:
    """A plain predictor function as the static half of a :class:`Predictor` (its weights are empty).

    The function is a compile-time constant: whatever it closes over (weights
    included) is baked into the compiled program, and another function object
    compiles anew. It must be hashable (functions are, by identity).
    """

    fn: Callable

    def __call__(self, weights: Any, obs: jnp.ndarray, *snr_index) -> jnp.ndarray:
        return self.fn(obs, *snr_index)


@struct.dataclass
class Predictor:
    """A release-state predictor: a static ``apply`` function and a traced ``weights`` pytree.

    ``pred(obs)`` (or ``pred(obs, snr_index)`` for a model per SNR) calls
    ``apply(weights, obs[, snr_index])``: obs (L, 6) first L noisy phase-A
    samples (position m, velocity m/s) -> (6,) release position (m) and
    velocity (m/s). A Predictor is a pytree whose only leaves are ``weights``,
    so passed to a jitted function its weights are traced inputs: another
    model with an equal ``apply`` (the same architecture, :class:`MLPApply`)
    reuses the compiled program. ``jax.vmap(pred)`` predicts a batch.

    Attributes:
      apply: hashable ``apply(weights, obs, *snr_index) -> (6,)`` (static).
      weights: the nets' parameters, scaler and mask (:class:`MLPWeights`), or any pytree.
      snr_db: the SNR (dB) the model was trained at, if known: a 0-d float64
        array (:func:`make_predictor` of one training SNR), else None (a plain
        function, or a model per SNR). :func:`rals_jax.simulate` warns when it
        differs from the run's SNR. A leaf, not static, so that models trained
        at different SNRs still share one compiled program; nothing reads it
        under a transform.

    >>> import jax, jax.numpy as jnp
    >>> def scaled_last(weights, obs):  # a module-level function: hashable, shared by all weights
    ...     return weights * obs[-1]
    >>> pred = Predictor(apply=scaled_last, weights=jnp.float32(2.0))
    >>> pred(jnp.ones((20, 6))).tolist()
    [2.0, 2.0, 2.0, 2.0, 2.0, 2.0]
    >>> len(jax.tree_util.tree_leaves(pred))  # only the weights are traced
    1
    """

    apply: Callable = struct.field(pytree_node=False)
    weights: Any = ()
    snr_db: Any = None

    def __call__(self, obs: jnp.ndarray, *snr_index) -> jnp.ndarray:
        return self.apply(self.weights, obs, *snr_index)


class SNRMismatchWarning(UserWarning):
    """A predictor trained at one SNR is run at another (its release states are then off-design)."""


def warn_snr_mismatch(predictor, snr_db: float, stacklevel: int = 3) -> None:
    """Warn (:class:`SNRMismatchWarning`) when ``predictor`` knows its training SNR and it is not ``snr_db``.

    Only a :class:`Predictor` whose ``snr_db`` is set (:func:`make_predictor`
    of one training SNR) knows it; a plain function or a model per SNR never warns.
    """
    trained_at = getattr(predictor, "snr_db", None) if isinstance(predictor, Predictor) else None
    if trained_at is None:
        return
    trained_at = float(np.asarray(trained_at))
    if not np.isclose(trained_at, float(snr_db), rtol=0.0, atol=1e-6):
        warnings.warn(
            f"the predictor was trained at {trained_at:g} dB but the run's SNR is {float(snr_db):g} dB: its "
            "release states are those of a model used off its training SNR (pass the TrainedModels, or a model "
            "trained at this SNR, to use the matching one)",
            SNRMismatchWarning,
            stacklevel=stacklevel,
        )


def as_predictor(predictor: Predictor | Callable) -> Predictor:
    """A :class:`Predictor` as it is; a plain function ``fn(obs[, snr_index]) -> (6,)`` as a static one.

    A plain function becomes ``Predictor(StaticApply(fn), ())``: it is a
    compile-time constant of every program it enters (see :class:`StaticApply`).

    >>> import jax, jax.numpy as jnp
    >>> last = as_predictor(lambda obs: obs[-1])  # the last hand state as the release state
    >>> last(jnp.ones((20, 6))).shape, jax.tree_util.tree_leaves(last)
    ((6,), [])
    """
    if isinstance(predictor, Predictor):
        return predictor
    return Predictor(apply=StaticApply(predictor), weights=())


def make_predictor(
    trained: TrainedModels, snr_index: int | None = None, hidden_index: int = 0, seed_index: int | None = None
) -> Predictor:
    """A pure, jit- and vmap-friendly release-state predictor with traced weights.

    Args:
      trained: output of ``train_models``.
      snr_index: which training SNR's model to use. ``None`` with a single
        SNR means that one. ``None`` with several SNRs returns a predictor
        ``pred(obs, snr_index)`` whose second argument (an int, may be
        traced) picks the model of ``trained.snr_db[snr_index]`` — how a
        sweep uses, at each SNR, the model trained at that SNR (map dB to the
        index with ``trained.snr_index(snr_db)``).
      hidden_index: which hidden width of the grid (default the first).
      seed_index: which restart; ``None`` picks, per SNR and per head, the
        seed with the lowest validation loss.

    Returns:
      a :class:`Predictor`, called ``pred(obs)`` or ``pred(obs, snr_index)``:
      obs (L, 6) first L noisy phase-A samples (position m, velocity m/s) ->
      (6,) predicted release position (m) and velocity (m/s). Its static part
      is the architecture (:class:`MLPApply`: model kind, L, h_max, indexed),
      its weights, scaler and hidden mask are traced: two models of the same
      architecture share every compiled program. Its ``snr_db`` is the
      model's training SNR (None for a model per SNR).

    Raises:
      TypeError: ``trained`` not a :class:`TrainedModels`; an index not an integer.
      ValueError: an index outside the models' grid.
    """
    if not isinstance(trained, TrainedModels):
        raise TypeError(
            f"trained must be a rals_jax.TrainedModels (from train_models or load_models), got {type(trained).__name__}"
        )
    n_snr = len(trained.snr_db)
    if snr_index is not None:
        snr_index = check_int("snr_index", snr_index, 0, n_snr - 1, f"(the models' {n_snr} training SNRs)")
    hidden_index = check_int("hidden_index", hidden_index, 0, len(trained.hidden) - 1, "(the models' widths)")
    if seed_index is not None:
        seed_index = check_int("seed_index", seed_index, 0, len(trained.seeds) - 1, "(the models' seeds)")
    weights = _select(trained, hidden_index, seed_index)  # leaves (n_snr, n_heads, ...)
    scaler = jax.tree.map(jnp.asarray, trained.scaler)
    mask = hidden_mask(int(trained.hidden[hidden_index]), trained.h_max, jax.tree.leaves(weights)[0].dtype)
    indexed = snr_index is None and n_snr > 1
    if not indexed:
        # One model: its slice now, so the SNR it was chosen at is data, not part of the program.
        fixed = 0 if snr_index is None else int(snr_index)
        weights, scaler = jax.tree.map(lambda a: a[fixed], (weights, scaler))
    apply = MLPApply(model=trained.model, memory=trained.memory, h_max=int(trained.h_max), indexed=indexed)
    snr = None if indexed else np.asarray(trained.snr_db[fixed], np.float64)
    return Predictor(apply=apply, weights=MLPWeights(heads=weights, scaler=scaler, mask=mask), snr_db=snr)


@jax.jit
def _predict_batch(predictor: Predictor, obs_batch: jnp.ndarray) -> jnp.ndarray:
    # The predictor is an argument (its weights traced): one compile per architecture and batch shape.
    return jax.vmap(predictor)(obs_batch)


def predict_release(
    trained: TrainedModels, obs_batch, snr_index: int = 0, hidden_index: int = 0, seed_index: int | None = None
) -> jnp.ndarray:
    """Batch convenience: (n, L, 6) observations [p m, v m/s] -> (n, 6) predicted release states (m, m/s)."""
    obs_batch = jnp.asarray(obs_batch)
    if obs_batch.ndim != 3 or obs_batch.shape[1:] != (trained.memory, 6):
        raise ValueError(f"obs_batch must have shape (n, {trained.memory}, 6), got {obs_batch.shape}")
    fn = make_predictor(trained, snr_index=snr_index, hidden_index=hidden_index, seed_index=seed_index)
    return _predict_batch(fn, obs_batch)
