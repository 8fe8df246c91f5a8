"""The paper's central claim: anticipation (RALS, trained Model 2) catches more than the classical method.

Both checks are in the slow tier (``--runslow``): a small Model 2 (300
training episodes, at most 300 L-BFGS iterations) must already beat
classical by the 10 points required, so the claim does not hinge on the
paper-size training; and the paper's sizes (1500/1000/500 episodes, 5000
iterations, patience 250).
"""

import jax
import numpy as np
import pytest

import rals_jax

SMALL_TRAINING = dict(sizes=(300, 100, 100), max_iter=300, patience=50)


@pytest.mark.parametrize(
    "training",
    # Both slow (14 s and more of training): in the default tier the golden RALS outcomes (golden/test_golden.py)
    # hold a trained model's catches episode by episode.
    [
        pytest.param(SMALL_TRAINING, id="small_model", marks=pytest.mark.slow),
        pytest.param({}, id="paper_size", marks=pytest.mark.slow),
    ],
)
def test_rals_beats_classical_with_a_trained_model(training):
    cfg = rals_jax.paper(snr_db=40.0, switch_samples=20)
    trained = rals_jax.train_models(jax.random.key(0), cfg, snr_db=40.0, hidden=5, seeds=1, model="model2", **training)
    predictor = rals_jax.make_predictor(trained)
    launches = rals_jax.sample_launches(jax.random.key(0), 1000, cfg)
    key = jax.random.key(1)
    for vmax in (90.0, 135.0):
        c = rals_jax.paper(snr_db=40.0, vmax_deg_s=vmax, switch_samples=20)
        rate = {
            m: float(np.mean(np.asarray(rals_jax.simulate(key, launches, c, m, predictor=p).caught)))
            for m, p in (("classical", None), ("rals", predictor), ("oracle", None))
        }
        print(f"vmax {vmax} deg/s: " + ", ".join(f"{m} {r:.3f}" for m, r in rate.items()))
        # 1000 paired launches: a 10-point gap is far beyond sampling noise (se of a rate ~ 0.016).
        assert rate["rals"] > rate["classical"] + 0.10, f"RALS does not beat classical at {vmax} deg/s: {rate}"
        # The net cannot do better than the truth by more than noise.
        assert rate["rals"] <= rate["oracle"] + 0.03
