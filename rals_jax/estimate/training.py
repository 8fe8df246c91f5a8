"""Training of the anticipation model (docs/model.md §6): one pure jitted function for a whole grid.

A *training* fits one net (one head of Model 1 or 2) full-batch on the
scaled training split with an optax optimiser — L-BFGS with its zoom
linesearch by default (the natural full-batch stand-in for the paper's
scaled conjugate gradient), Adam as an option — for at most ``max_iter``
iterations, and stops ``patience`` iterations after the best validation
loss; it returns the best-validation weights and the loss curves.

The training loop is a ``lax.while_loop`` (under ``vmap`` it runs until
the slowest training of the batch stops; finished ones are frozen by the
batching rule). By default its body is one step of the L-BFGS zoom
linesearch with a single loss-and-gradient evaluation (the "flat" loop of
:func:`head_run`, the same algorithm as ``optax.lbfgs``), so a vmapped batch
pays one evaluation per tick. :func:`train_models` runs the grid SNR x
hidden width x seed x head as **one** vmapped, jitted call (or, with
``segment``, as calls of that many iterations that drop stopped trainings
from the batch in between; see :func:`run_grid`):

- SNR: each SNR has its own data (the same launches and unit noise draws,
  scaled to that SNR) and its own scaler.
- Hidden width H: every net is padded to ``h_max`` = max(H) units and the
  unused units are masked (see :mod:`rals_jax.estimate.anticipation`), so that H is a
  traced value. Masked units contribute exactly nothing and stay exactly 0.
- Seeds: the initial weights come from ``fold_in(fold_in(key, TRAINING_INIT), seed)``
  (then ``fold_in(., head)``), on the seed *index*, never the batch
  position, and not on the SNR or H: a given seed starts from the same
  weights in every cell (common random numbers across the grid).

The input memory L sets the input width 6L and is static: a different L is
a different program (a separate compile), as are ``max_iter`` (the length
of the curves), ``h_max``, the model kind and the optimiser.

:func:`train_models`' options:

- ``h_max``: padded width (default max(hidden)); the same h_max gives the
  same trajectory for a net whatever else is in the grid.
- ``splits``: precomputed unscaled splits, one per SNR (skips data generation;
  otherwise :func:`rals_jax.estimate.datasets.make_splits` draws them from the
  training stream).
- ``loop``: the L-BFGS loop, "flat" (one loss evaluation per tick, fast under
  vmap) or "nested" (optax.lbfgs as is); the same algorithm.
- ``segment``: None (one jitted call) or run the grid in calls of this many
  iterations, dropping stopped trainings from the batch in between (the same
  result; faster for large grids whose stop iterations vary).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

try:  # zoom_linesearch's init/step/cond, driven one evaluation at a time by the "flat" loop
    from optax._src import linesearch as _linesearch
except ImportError:  # pragma: no cover - a private module; pyproject pins the optax versions it is tested with
    _linesearch = None

from rals_jax.config import Config, check_value
from rals_jax.estimate.anticipation import HEADS, MODELS, Scaler, TrainedModels, hidden_mask, init_mlp, predict_scaled
from rals_jax.estimate.datasets import PAPER_SPLITS, Splits, make_splits
from rals_jax.keys import TRAINING_INIT

OPTIMIZERS = ("lbfgs", "adam")
#: L-BFGS loop structures (see :func:`head_run`).
LOOPS = ("flat", "nested")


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
      loop: "flat" (one linesearch evaluation per while-loop tick) or
        "nested" (optax.lbfgs as is); the same algorithm, see :func:`head_run`.
    """

    model: str = "model2"
    optimizer: str = "lbfgs"
    max_iter: int = 5000
    h_max: int = 5
    learning_rate: float = 1e-2
    memory_size: int = 10
    loop: str = "flat"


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
    from rals_jax.estimate.anticipation import apply_mlp

    return jnp.mean((apply_mlp(params, x, mask, y.shape[-1]) - y) ** 2)


def _optimizer(spec: TrainSpec):
    if spec.optimizer == "lbfgs":
        return optax.lbfgs(memory_size=spec.memory_size)
    return optax.adam(spec.learning_rate)


# The zoom linesearch of optax.lbfgs (optax 0.2.9 defaults: 20 steps, initial
# step 1), taken apart into its init / step / continue functions so that
# the "flat" loop can drive it one evaluation at a time.
_ZOOM = dict(
    max_linesearch_steps=20,
    max_stepsize=None,
    tol=0.0,
    increase_factor=2.0,
    slope_rtol=1e-4,
    curv_rtol=0.9,
    approx_dec_rtol=1e-6,
    interval_threshold=1e-5,
)


def _zoom_one_eval_step(step_ls, value_and_grad):
    """optax's zoom linesearch step with ONE loss-and-gradient evaluation.

    optax's step is ``lax.cond(interval_found, zoom, search)``, each branch
    evaluating the loss and gradient at its own trial step. Under ``vmap``
    the predicate is batched, the cond becomes a select and both branches
    run: two evaluations per step. Both branches choose their trial stepsize
    from the state alone, before evaluating, and store it in
    ``state.stepsize``. So we run the step once with a stand-in evaluation
    (value -inf, gradient 0, which passes both Wolfe tests, so the safe-step
    fallback is not taken and ``stepsize`` is the trial), evaluate once at
    that trial, and run the step again with the evaluation replaced by the
    result: the branch that is kept gets exactly the values it would have
    computed. (Only if the linesearch's initial slope is NaN, i.e. the
    training has diverged, can the two differ.)
    """

    def step(s):
        dtype = s.value.dtype

        def stand_in(p):
            return jnp.asarray(-jnp.inf, dtype), optax.tree.zeros_like(p)

        probe = step_ls(s, value_and_grad_fn=stand_in, fn_kwargs={})
        value, grad = value_and_grad(optax.tree.add_scale(s.params, probe.stepsize, s.updates))
        return step_ls(s, value_and_grad_fn=lambda p: (value, grad), fn_kwargs={})

    return step


class HeadCarry(NamedTuple):
    """The state of one training between iterations (a pytree; resumable).

    Attributes:
      it: () int iterations done.
      params: current weights.
      opt_state: optimiser state ("flat" L-BFGS: (L-BFGS memory, zoom state of the next linesearch)).
      value, grad: training loss and gradient at ``params``.
      es: :class:`EarlyStop`.
      train_loss, val_loss: (max_iter + 1,) curves, NaN where not reached.
    """

    it: jnp.ndarray
    params: Any
    opt_state: Any
    value: jnp.ndarray
    grad: Any
    es: EarlyStop
    train_loss: jnp.ndarray
    val_loss: jnp.ndarray


def _losses(x_train, y_train, x_val, y_val, hidden, spec: TrainSpec):
    mask = hidden_mask(hidden, spec.h_max, x_train.dtype)

    def loss_train(p):
        return _mse(p, x_train, y_train, mask)

    def loss_val(p):
        return _mse(p, x_val, y_val, mask)

    return loss_train, loss_val


def _flat(spec: TrainSpec) -> bool:
    if spec.optimizer == "lbfgs" and spec.loop == "flat" and _linesearch is None:  # pragma: no cover
        raise ImportError('loop="flat" needs optax._src.linesearch (optax 0.2.x); use loop="nested"')
    return spec.optimizer == "lbfgs" and spec.loop == "flat"


def head_init(key, x_train, y_train, x_val, y_val, hidden, spec: TrainSpec) -> HeadCarry:
    """Initial weights, losses and optimiser state of one training (iteration 0)."""
    dtype = x_train.dtype
    params = init_mlp(key, x_train.shape[-1], spec.h_max, y_train.shape[-1], hidden, dtype)
    loss_train, loss_val = _losses(x_train, y_train, x_val, y_val, hidden, spec)
    value, grad = jax.value_and_grad(loss_train)(params)
    va0 = loss_val(params)
    if _flat(spec):
        lbfgs = optax.scale_by_lbfgs(memory_size=spec.memory_size)
        init_ls, _, _ = _linesearch.zoom_linesearch(**_ZOOM)
        direction, lb_state = lbfgs.update(grad, lbfgs.init(params), params)
        ls = init_ls(optax.tree.scale(-1.0, direction), params, value=value, grad=grad, initial_guess_strategy="one")
        opt_state = (lb_state, ls)
    else:
        opt_state = _optimizer(spec).init(params)
    nan = jnp.full((spec.max_iter + 1,), jnp.nan, dtype)
    # The carry holds the training loss and gradient at the current weights:
    # the L-BFGS linesearch already evaluated them at the accepted step, so we
    # read them from its state instead of calling optax.value_and_grad_from_state,
    # whose lax.cond would evaluate the loss twice under vmap.
    return HeadCarry(
        jnp.asarray(0, jnp.int32),
        params,
        opt_state,
        value,
        grad,
        early_stop_init(va0, params),
        nan.at[0].set(value),
        nan.at[0].set(va0),
    )


def head_run(c: HeadCarry, x_train, y_train, x_val, y_val, hidden, patience, until, spec: TrainSpec) -> HeadCarry:
    """Run one training on from ``c`` until it stops or has done ``until`` iterations.

    Pure and resumable: running to ``until = a`` and then on to ``b`` gives
    the same carry as running to ``b`` at once (the state is just carried).

    Loops (``spec.loop``, L-BFGS only):

    - "nested": optax's ``lbfgs`` update as is; each iteration runs the zoom
      linesearch's own while loop. Under ``vmap`` every iteration then costs
      the *largest* number of linesearch steps in the batch (in a large batch
      some training nearly always needs more than the one most need alone),
      and each step evaluates the loss twice (see :func:`_zoom_one_eval_step`).
    - "flat" (default): the same algorithm, the same arithmetic, but the while
      loop's body is *one linesearch step* with one loss-and-gradient
      evaluation; when a linesearch ends, the step is taken, the validation
      loss and early stopping are updated and the next L-BFGS direction and
      linesearch are set up. A batch pays one evaluation per tick.
    """
    loss_train, loss_val = _losses(x_train, y_train, x_val, y_val, hidden, spec)
    stop = jnp.minimum(jnp.asarray(until, jnp.int32), spec.max_iter)

    def cond(c):
        return (c.it < stop) & ~c.es.done

    def finish(c, p, state, value, grad):
        it = c.it + 1
        v = loss_val(p)
        es = early_stop_update(c.es, it, v, p, patience)
        return HeadCarry(it, p, state, value, grad, es, c.train_loss.at[it].set(value), c.val_loss.at[it].set(v))

    body = _flat_body if _flat(spec) else _nested_body
    return jax.lax.while_loop(cond, body(loss_train, finish, spec), c)


def _nested_body(loss_train, finish, spec: TrainSpec):
    """:func:`head_run`'s "nested" loop body: one optimiser update (optax.lbfgs's own linesearch, or Adam).

    ``finish(c, p, state, value, grad)`` records the iteration (validation loss, early stop, curves).
    """

    def body_nested(c):
        opt = _optimizer(spec)
        if spec.optimizer == "lbfgs":
            updates, state = opt.update(c.grad, c.opt_state, c.params, value=c.value, grad=c.grad, value_fn=loss_train)
            p = optax.apply_updates(c.params, updates)
            value, grad = optax.tree.get(state, "value"), optax.tree.get(state, "grad")
        else:
            updates, state = opt.update(c.grad, c.opt_state, c.params)
            p = optax.apply_updates(c.params, updates)
            value, grad = jax.value_and_grad(loss_train)(p)
        return finish(c, p, state, value, grad)

    return body_nested


def _flat_body(loss_train, finish, spec: TrainSpec):
    """:func:`head_run`'s "flat" loop body: one zoom-linesearch step (one loss-and-gradient evaluation).

    When the linesearch ends the step is taken and recorded (``finish``) and the next L-BFGS
    direction and linesearch are set up; otherwise only the linesearch state advances.
    """

    def body_flat(c):
        lbfgs = optax.scale_by_lbfgs(memory_size=spec.memory_size)
        init_ls, step_ls, cond_ls = _linesearch.zoom_linesearch(**_ZOOM)
        lb_state, ls = c.opt_state
        ls = _zoom_one_eval_step(step_ls, jax.value_and_grad(loss_train))(ls)
        ended = ~cond_ls(ls)
        # What optax.lbfgs does when its linesearch loop ends: the step, then
        # (next iteration) the L-BFGS direction from the new gradient.
        p = optax.apply_updates(c.params, optax.tree.scale(ls.stepsize, ls.updates))
        direction, lb_next = lbfgs.update(ls.grad, lb_state, p)
        ls_next = init_ls(
            optax.tree.scale(-1.0, direction),
            p,
            value=ls.value,
            grad=ls.grad,
            prev_stepsize=ls.stepsize,
            initial_guess_strategy="one",
        )
        done_it = finish(c, p, (lb_next, ls_next), ls.value, ls.grad)
        going = c._replace(opt_state=(lb_state, ls))
        return jax.tree.map(lambda a, b: jnp.where(ended, a, b), done_it, going)

    return body_flat


def head_result(c: HeadCarry) -> HeadResult:
    """The :class:`HeadResult` of a carry: best-validation weights, loss curves, iteration counts."""
    return HeadResult(c.es.best_params, c.train_loss, c.val_loss, c.it, c.es.best_iter, c.es.best_val)


class GridData(NamedTuple):
    """Scaled data of every SNR (leading axis n_snr); targets split per head.

    Attributes:
      x_train, x_val: (n_snr, n, 6L); y_train, y_val: (n_snr, n_heads, n, n_out).
    """

    x_train: jnp.ndarray
    y_train: jnp.ndarray
    x_val: jnp.ndarray
    y_val: jnp.ndarray


class Members(NamedTuple):
    """The trainings of one SNR as a flat member axis: index arrays (m,).

    Member order is (H, seed, head), row-major, so the flat axis reshapes to
    (n_h, n_seed, n_heads).
    """

    hidden: jnp.ndarray
    seed: jnp.ndarray
    head: jnp.ndarray


def _members(hidden, seeds, n_heads) -> Members:
    h, s, k = np.meshgrid(np.arange(len(hidden)), np.arange(len(seeds)), np.arange(n_heads), indexing="ij")
    return Members(
        jnp.asarray(np.asarray(hidden)[h.ravel()], jnp.int32),
        jnp.asarray(np.asarray(seeds)[s.ravel()], jnp.int32),
        jnp.asarray(k.ravel(), jnp.int32),
    )


def _grid_init(key, data: GridData, mem: Members, spec: TrainSpec) -> HeadCarry:
    """Carries of every training, leaves (n_snr, m, ...); the inputs x are shared by an SNR's members."""
    k_init = jax.random.fold_in(key, TRAINING_INIT)

    def member(x_tr, y_tr, x_va, y_va, h, seed, head):
        k = jax.random.fold_in(jax.random.fold_in(k_init, seed), head)
        return head_init(k, x_tr, y_tr[head], x_va, y_va[head], h, spec)

    over_m = jax.vmap(member, in_axes=(None, None, None, None, 0, 0, 0))
    return jax.vmap(over_m, in_axes=(0, 0, 0, 0, None, None, None))(
        data.x_train, data.y_train, data.x_val, data.y_val, *mem
    )


def _grid_run(c: HeadCarry, data: GridData, hidden, head, patience, until, spec: TrainSpec) -> HeadCarry:
    """:func:`head_run` for carries (n_snr, w, ...) with members' H and head (n_snr, w).

    x is not batched over members (``in_axes=None``), so the first layer of
    all w nets of an SNR is one (n, 6L) @ (6L, w * h_max) matmul.
    """

    def member(cm, x_tr, y_tr, x_va, y_va, h, k):
        return head_run(cm, x_tr, y_tr[k], x_va, y_va[k], h, patience, until, spec)

    over_m = jax.vmap(member, in_axes=(0, None, None, None, None, 0, 0))
    return jax.vmap(over_m)(c, data.x_train, data.y_train, data.x_val, data.y_val, hidden, head)


_grid_init_jit = jax.jit(_grid_init, static_argnames=("spec",))
_grid_run_jit = jax.jit(_grid_run, static_argnames=("spec",))
_grid_result_jit = jax.jit(jax.vmap(jax.vmap(head_result)))


def _width(n_active: int, width: int, m: int) -> int:
    """Compacted batch width: halved while at most half of it is active, never below m // 8.

    Few distinct widths, since each is a compile of its own (about 10 s on a
    2-core CPU, more than a narrow batch's tail costs to run): m, m // 2, m // 4, m // 8.
    """
    while width // 2 >= max(m // 8, 1) and n_active <= width // 2:
        width //= 2
    return width


def run_grid(key, data: GridData, hidden, seeds, patience, spec: TrainSpec, segment: int | None = None) -> HeadResult:
    """Every (SNR, H, seed, head) training; result leaves (n_snr, n_h, n_seed, n_heads, ...).

    ``segment=None``: one jitted call runs all trainings until the last stops.
    ``segment=k``: the loop runs in jitted calls of ``k`` iterations; between
    calls, on the host, the trainings that have stopped are dropped from the
    batch (its width halves when at most half remain, down to m // 8), so the batch does not
    pay at full width for the slowest training. The state is just carried:
    the result equals the one-call result (bar summation order in the
    batched matmuls, at rounding level).
    """
    n_heads = len(HEADS[spec.model])
    hidden, seeds = list(np.asarray(hidden)), list(np.asarray(seeds))
    mem = _members(hidden, seeds, n_heads)
    carry = _grid_init_jit(key, data, mem, spec)
    n_snr, m = data.x_train.shape[0], mem.head.shape[0]
    hid = jnp.broadcast_to(mem.hidden, (n_snr, m))
    head = jnp.broadcast_to(mem.head, (n_snr, m))
    if segment is None:
        carry = _grid_run_jit(carry, data, hid, head, patience, spec.max_iter, spec)
    else:
        width, until = m, 0
        while True:
            running = np.asarray((carry.it < spec.max_iter) & ~carry.es.done)
            if not running.any():
                break
            until += segment
            width = _width(int(running.sum(axis=1).max()), width, m)
            if width == m:
                carry = _grid_run_jit(carry, data, hid, head, patience, until, spec)
                continue
            # Per SNR: the running members, padded with stopped ones (which
            # the while loop leaves untouched) to the common width.
            idx = np.stack([np.concatenate([np.flatnonzero(r), np.flatnonzero(~r)])[:width] for r in running])
            sel = (np.arange(n_snr)[:, None], idx)
            sub = jax.tree.map(lambda a, sel=sel: a[sel], carry)
            sub = _grid_run_jit(sub, data, hid[sel], head[sel], patience, until, spec)
            carry = jax.tree.map(lambda a, b, sel=sel: a.at[sel].set(b), carry, sub)
    res = _grid_result_jit(carry)
    shape = (n_snr, len(hidden), len(seeds), n_heads)
    return jax.tree.map(lambda a: a.reshape(shape + a.shape[2:]), res)


def _split_heads(y, model):
    return jnp.stack([y[..., lo:hi] for lo, hi in HEADS[model]], axis=-3)


def _eval_metrics(params, scaler: Scaler, x, y, hidden, h_max: int, model: str):
    """(..., 9) physical MSE of grid params on one split per SNR: [all, pos, vel], then each of the 6 outputs."""

    def one(p, sc, xs, ys, h):
        pred = sc.unscale_y(predict_scaled(p, sc.scale_x(xs), hidden_mask(h, h_max, xs.dtype), model))
        err = (pred - ys) ** 2
        return jnp.concatenate([jnp.stack([err.mean(), err[:, :3].mean(), err[:, 3:].mean()]), err.mean(axis=0)])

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
    # Each SNR in paper()'s range (a NaN, 1e6 dB or "40" is refused as paper() refuses it).
    snrs = [check_value("snr_db", s.item() if isinstance(s, np.generic) else s) for s in _as_list(snr_db, "snr_db")]
    if len(np.unique(np.round(snrs, 6))) != len(snrs):
        # A model file holds one model per SNR (check_trained): refused here, before any training.
        raise ValueError(f"snr_db must hold distinct SNRs (one model each), got {snrs}")
    hs = _int_list(hidden, "hidden", 1)
    seed_ids = list(range(_check_positive_int(seeds, "seeds"))) if np.ndim(seeds) == 0 else _int_list(seeds, "seeds", 0)
    if len(set(seed_ids)) != len(seed_ids):
        raise ValueError(f"seeds must be distinct seed indices (each a restart), got {seed_ids}")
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
    loop: str = "flat",
    segment: int | None = None,
) -> TrainedModels:
    """Train a grid of anticipation models (SNR x H x seed) in one vmapped call.

    Args:
      key: PRNG key (data from the training stream, initial weights from ``fold_in(key, TRAINING_INIT)``).
      config: configuration; L = ``config.static.memory`` (static: another L is another compile).
      snr_db: training SNR(s), dB; each SNR gets its own data and scaler.
      hidden: hidden width(s) H >= 1 (padded to ``h_max`` and masked).
      seeds: number of restarts (indices 0..n-1) or explicit seed indices.
      model: "model1" (6L -> H -> 6) or "model2" (two nets 6L -> H -> 3).
      optimizer: "lbfgs" (optax L-BFGS + zoom linesearch) or "adam".
      max_iter, patience: iteration cap, and stop this many iterations after the best validation
        loss (paper: 5000, 250).
      sizes: (train, val, test) split sizes (paper: 1500, 1000, 500).
      learning_rate, memory_size: Adam step size, L-BFGS history.
      h_max, splits, loop, segment: see the module docstring (:func:`train_models`' options).

    Returns:
      :class:`rals_jax.estimate.anticipation.TrainedModels` with grid axes (SNR, H, seed).

    Raises:
      ValueError, TypeError: before any data is drawn or trained
        (:func:`check_train_args`): an SNR outside :func:`rals_jax.paper`'s
        [-100, 300] dB or not a number, repeated SNRs or seed indices (a model
        file holds one model each), a bad width, count or option.
    """
    snrs, hs, seed_ids, max_iter, patience, h_max, memory_size = check_train_args(
        snr_db, hidden, seeds, model, optimizer, max_iter, patience, learning_rate, memory_size, h_max
    )
    splits = _checked_splits(key, config, snrs, sizes, splits)
    scaler, data = _grid_data(splits, model)
    if loop not in LOOPS:
        raise ValueError(f"unknown loop {loop!r}; choose one of {LOOPS}")
    if segment is not None:
        segment = _check_positive_int(segment, "segment")
    spec = TrainSpec(model, optimizer, max_iter, h_max, float(learning_rate), memory_size, loop)
    res = run_grid(key, data, hs, seed_ids, jnp.asarray(patience, jnp.int32), spec, segment)
    return _trained_models(config, spec, res, scaler, splits, snrs, hs, seed_ids, patience)


def _trained_models(
    config: Config, spec: TrainSpec, res, scaler: Scaler, splits: Sequence[Splits], snrs, hs, seed_ids, patience: int
) -> TrainedModels:
    """The grid's result as host (numpy) :class:`TrainedModels`: weights, scalers, metrics, curves and options.

    ``options`` records the training settings a cached file is compared on
    (:func:`rals_jax.experiments.sweep.model_mismatch`).
    """
    return TrainedModels(
        model=spec.model,
        config=config,
        snr_db=np.asarray(snrs, np.float64),
        hidden=np.asarray(hs, np.int64),
        seeds=np.asarray(seed_ids, np.int64),
        h_max=spec.h_max,
        weights=jax.tree.map(np.asarray, res.params),
        scaler=jax.tree.map(np.asarray, scaler),
        metrics=_grid_metrics(res, scaler, splits, jnp.asarray(hs, jnp.int32), spec.h_max, spec.model),
        curves=_curves(res),
        options={
            "optimizer": spec.optimizer,
            "max_iter": spec.max_iter,
            "patience": patience,
            "sizes": [int(p.x.shape[0]) for p in splits[0]],
            "learning_rate": spec.learning_rate,
            "memory_size": spec.memory_size,
            "loop": spec.loop,
        },
    )


def _checked_splits(key: jax.Array, config: Config, snrs: list[float], sizes, splits) -> Sequence[Splits]:
    """The unscaled splits, one per SNR: drawn (training stream) unless given, then shape-checked.

    Every part must hold (n, 6L) inputs and (n, 6) targets [p m, v m/s]: a split made for another
    L would otherwise fail later, deep inside the traced training.
    """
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
    return splits


def _grid_data(splits: Sequence[Splits], model: str) -> tuple[Scaler, GridData]:
    """Each SNR's scaler (fitted on its training split) stacked over SNRs, and the scaled grid data.

    Returns:
      (Scaler with leading SNR axis, GridData: train / val inputs (S, n, 6L) and targets split into
      the model's heads).
    """
    scalers = [Scaler.fit(s.train.x, s.train.y) for s in splits]
    scaler = jax.tree.map(lambda *a: jnp.stack(a), *scalers)
    data = GridData(
        x_train=jnp.stack([sc.scale_x(s.train.x) for sc, s in zip(scalers, splits, strict=True)]),
        y_train=jnp.stack([_split_heads(sc.scale_y(s.train.y), model) for sc, s in zip(scalers, splits, strict=True)]),
        x_val=jnp.stack([sc.scale_x(s.val.x) for sc, s in zip(scalers, splits, strict=True)]),
        y_val=jnp.stack([_split_heads(sc.scale_y(s.val.y), model) for sc, s in zip(scalers, splits, strict=True)]),
    )
    return scaler, data


def _grid_metrics(res, scaler: Scaler, splits: Sequence[Splits], hidden_arr, h_max: int, model: str) -> dict:
    """Train / val / test MSE of the best weights, (S, H, seed, 3) each (position, velocity, total).

    Also ``val_component_mse``: the per-output validation MSE, the fused prior's variance
    (docs/model.md §11.5).
    """
    metrics = {}
    for name, part in (("train_mse", 0), ("val_mse", 1), ("test_mse", 2)):
        x = jnp.stack([s[part].x for s in splits])
        y = jnp.stack([s[part].y for s in splits])
        m = np.asarray(_eval_metrics_jit(res.params, scaler, x, y, hidden_arr, h_max, model))
        metrics[name] = m[..., :3]
        if name == "val_mse":
            metrics["val_component_mse"] = m[..., 3:]
    return metrics


def _curves(res) -> dict[str, np.ndarray]:
    """The grid's loss curves and stopping record, as numpy arrays."""
    return {
        "train_loss": np.asarray(res.train_loss),
        "val_loss": np.asarray(res.val_loss),
        "stop_iter": np.asarray(res.stop_iter),
        "best_iter": np.asarray(res.best_iter),
        "best_val": np.asarray(res.best_val),
    }
