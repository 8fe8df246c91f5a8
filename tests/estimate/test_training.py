"""Training: early stopping, convergence, vmapped == alone (float64), the paper-size accuracy bound."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rals_jax.config import paper
from rals_jax.estimate.datasets import make_splits
from rals_jax.estimate.training import early_stop_init, early_stop_update, train_models

SIZES = (300, 200, 100)


@pytest.fixture(scope="module")
def cfg():
    return paper(memory=10)


@pytest.fixture(scope="module")
def splits40(cfg):
    return make_splits(jax.random.key(0), cfg, [40.0, 30.0], SIZES)


def test_early_stop_picks_best_iterate_of_a_contrived_curve():
    # Validation curve: falls to its minimum at iteration 6, bumps, a near-tie
    # (equal, not lower) at 9, then rises: the best is 6, the stop 6 + patience.
    val = jnp.array([5.0, 4.0, 3.0, 2.5, 2.0, 1.5, 1.0, 1.2, 1.1, 1.0, 1.3, 1.4, 1.5, 1.6, 1.7, 1.8])
    patience = 4

    def step(state, it):
        new = early_stop_update(state, it, val[it], {"w": jnp.float32(it)}, patience)
        # Once done the training loop stops: freeze the state like the while_loop does.
        new = jax.tree.map(lambda n, o: jnp.where(state.done, o, n), new, state)
        return new, new.done

    s0 = early_stop_init(val[0], {"w": jnp.float32(0)})
    final, done = jax.lax.scan(step, s0, jnp.arange(1, val.shape[0]))
    assert int(final.best_iter) == 6 and float(final.best_val) == 1.0
    assert float(final.best_params["w"]) == 6.0, "must return the weights of the best-validation iterate"
    first_done = 1 + int(np.argmax(np.asarray(done)))
    assert first_done == 6 + patience, f"must stop {patience} iterations after the best, stopped at {first_done}"
    # A NaN loss never becomes the best.
    s = early_stop_update(s0, 1, jnp.nan, {"w": jnp.float32(1)}, patience)
    assert int(s.best_iter) == 0


# Slow tier: 10 s of training; the early-stop checks above and the golden model's retraining (slow) cover it.
@pytest.mark.slow
def test_training_beats_predict_the_mean(splits40, cfg):
    tr = train_models(jax.random.key(0), cfg, 40.0, hidden=5, max_iter=250, patience=50, splits=splits40[:1])
    val = splits40[0].val
    mean_mse = float(np.mean((np.asarray(val.y) - np.asarray(splits40[0].train.y).mean(0)) ** 2))
    got = float(tr.metrics["val_mse"][0, 0, 0, 0])
    assert got < 0.05 * mean_mse, f"val MSE {got:.3g} not well below the predict-the-mean baseline {mean_mse:.3g}"
    c = tr.curves
    stop, best = int(c["stop_iter"].max()), c["best_iter"]
    assert np.all(np.isnan(c["val_loss"][..., stop + 1 :])), "curves must be NaN-padded after the stop"
    v = c["val_loss"][0, 0, 0]  # (heads, iters)
    for h in range(v.shape[0]):
        b = int(best[0, 0, 0, h])
        assert np.isclose(np.nanmin(v[h]), v[h, b]) and np.isclose(c["best_val"][0, 0, 0, h], v[h, b])


@pytest.mark.slow
def test_model2_paper_accuracy_at_40db():
    """The real thing: paper data size (3000), L = 20, H = 5, L-BFGS, 5000/250.

    Bounds (physical units): release position RMS error < 1.6 cm, i.e. MSE
    < 2.5e-4 m^2, below the 2 cm catch radius, so the anticipated catch point
    is useful; velocity RMS error < 0.1 m/s, MSE < 1e-2 (m/s)^2, which over the
    ~0.3 s from release to a typical catch moves the predicted ball < 3 cm.
    (Measured: about 7e-5 m^2 and 3e-3 (m/s)^2.) And both must beat
    predict-the-mean by far.
    """
    c = paper()
    tr = train_models(jax.random.key(0), c, 40.0)
    _, pos, vel = tr.metrics["test_mse"][0, 0, 0]
    assert pos < 2.5e-4, f"Model 2 test position MSE {pos:.3g} m^2 above bound 2.5e-4"
    assert vel < 1e-2, f"Model 2 test velocity MSE {vel:.3g} (m/s)^2 above bound 1e-2"
    assert int(tr.curves["stop_iter"].max()) <= 5000


def _assert_same_training(a, b, what):
    for u, v in zip(jax.tree.leaves(a.weights), jax.tree.leaves(b.weights), strict=True):
        assert u.dtype == np.float64
        np.testing.assert_allclose(u, v, rtol=1e-7, atol=1e-9, err_msg=what)
    np.testing.assert_array_equal(a.curves["stop_iter"], b.curves["stop_iter"], err_msg=what)
    np.testing.assert_allclose(a.curves["val_loss"], b.curves["val_loss"], rtol=1e-7, atol=1e-12, err_msg=what)


#: One float64 training serves the vmapped-grid, flat-loop and segmented-run checks (one compile, one
#: run): two SNRs of 8 members each (2 widths x 2 seeds x 2 heads) whose stop iterations differ. h_max is
#: given so that a net trained alone (one width) has the grid's padded shape.
SHARED = dict(hidden=[2, 4], seeds=[0, 1], max_iter=60, patience=4, h_max=4)
SNRS = [40.0, 30.0]


@pytest.fixture(scope="module")
def flat64(splits40, cfg):
    """The shared float64 training, one call, the default (flat) loop."""
    with jax.enable_x64(True):
        sp = [jax.tree.map(lambda a: jnp.asarray(a, jnp.float64), s) for s in splits40]
        return sp, train_models(jax.random.key(5), cfg, SNRS, splits=sp, loop="flat", **SHARED)


@pytest.mark.slow  # float64 trainings (55 s of compiles for the three checks)
def test_vmapped_grid_equals_runs_alone(flat64, cfg):
    """A grid cell and the same training run alone give the same weights.

    In float64: L-BFGS amplifies rounding, and a batched matmul may sum in
    another order than an unbatched one, so in float32 the two trajectories
    drift apart at the 1e-3 level after some tens of iterations. In float64
    the same drift stays far below the tolerance, which a real difference
    (another key, another mask, data of another SNR) would exceed by orders
    of magnitude.
    """
    sp, grid = flat64
    kw = {k: v for k, v in SHARED.items() if k not in ("hidden", "seeds")}
    with jax.enable_x64(True):
        for i, j, k in ((0, 0, 0), (1, 1, 1)):
            alone = train_models(
                jax.random.key(5),
                cfg,
                float(grid.snr_db[i]),
                int(grid.hidden[j]),
                [int(grid.seeds[k])],
                splits=sp[i : i + 1],
                **kw,
            )
            for a, b in zip(jax.tree.leaves(grid.weights), jax.tree.leaves(alone.weights), strict=True):
                assert a.dtype == np.float64
                np.testing.assert_allclose(
                    a[i, j, k], b[0, 0, 0], rtol=1e-7, atol=1e-9, err_msg=f"grid cell {(i, j, k)} != alone"
                )
            np.testing.assert_array_equal(grid.curves["stop_iter"][i, j, k], alone.curves["stop_iter"][0, 0, 0])
    # float64 works when the user enables it, and every output is finite.
    assert all(np.all(np.isfinite(v)) for v in grid.metrics.values())
    # Masked (padded) units stay exactly zero: H = 2 of h_max = 4.
    w1 = grid.weights["params"]["hidden"]["kernel"]
    assert np.all(w1[:, 0, :, :, :, 2:] == 0.0), "masked hidden units must stay exactly 0"
    assert np.any(w1[:, 1, :, :, :, 2:] != 0.0), "the H = 4 nets use their units 3 and 4"


@pytest.mark.slow  # float64 trainings (55 s of compiles for the three checks)
def test_flat_loop_equals_optax_lbfgs(flat64, cfg):
    """The "flat" loop (one loss evaluation per tick) is optax.lbfgs + zoom linesearch.

    The reference is ``loop="nested"``: optax's own ``lbfgs().update`` with
    its linesearch while loop. In float64 both follow the same iterates.
    """
    sp, flat = flat64
    with jax.enable_x64(True):
        ref = train_models(jax.random.key(5), cfg, SNRS, splits=sp, loop="nested", **SHARED)
    assert flat.options["loop"] == "flat" and ref.options["loop"] == "nested"
    _assert_same_training(flat, ref, "flat loop != optax lbfgs")
    assert np.all(flat.curves["stop_iter"] > 5), "the comparison must cover several linesearches"


@pytest.mark.slow  # float64 trainings (55 s of compiles for the three checks)
def test_segmented_run_with_compaction_equals_one_call(flat64, cfg, monkeypatch):
    """Segments of 6 iterations, stopped trainings dropped in between == one call."""
    from rals_jax.estimate import training

    widths = []
    run = training._grid_run_jit

    def spy(c, *a, **k):
        widths.append(int(c.it.shape[1]))
        return run(c, *a, **k)

    sp, one = flat64
    assert one.options["loop"] == "flat"  # the one-call run is the default loop
    with jax.enable_x64(True):
        monkeypatch.setattr(training, "_grid_run_jit", spy)
        seg = train_models(jax.random.key(5), cfg, SNRS, splits=sp, segment=6, **SHARED)
    stops = one.curves["stop_iter"]
    assert stops.min() < stops.max(), f"stop iterations must differ for compaction to matter: {stops.ravel()}"
    assert min(widths) < max(widths) == 8, f"stopped trainings must be dropped from the batch; widths {widths}"
    _assert_same_training(seg, one, "segmented != one call")
