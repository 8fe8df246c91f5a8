"""Record golden per-episode outcomes and launches from the current code.

Run from the repository root: ``python tests/golden/make_golden.py``. It
writes ``tests/golden/golden_v1.npz`` and ``tests/golden/golden_model.msgpack``;
``python tests/golden/make_golden.py --damped`` writes ``tests/golden/golden_damped.npz``
(the launches of golden_v1 in a world whose controller damps everywhere).
The fixture pins today's behaviour so that refactors can be held to it
(``tests/golden/test_golden.py``); regenerate it only when a result is meant to
change, and say why in the commit.

The committed fixture was recorded on main 0ef298e, before the redesign
(this script then read the fields from ``rals_jax.rollout.OUTCOME_VARS``;
only that import path has changed since).
"""

from __future__ import annotations

import pathlib

import jax
import numpy as np

import rals_jax
import rals_jax.sim.outcome

HERE = pathlib.Path(__file__).parent
N = 2000
CONFIGS = {
    "c40_135_s20": dict(snr_db=40.0, vmax_deg_s=135.0, switch_samples=20),
    "c30_90_s10": dict(snr_db=30.0, vmax_deg_s=90.0, switch_samples=10),
    "c50_180_s30": dict(snr_db=50.0, vmax_deg_s=180.0, switch_samples=30),
}
FIELDS = rals_jax.sim.outcome.OUTCOME_VARS
#: How the golden model was trained (tests/golden/test_golden.py retrains it this way to catch training drift).
TRAINING = dict(snr_db=[30.0, 40.0, 50.0], hidden=5, seeds=1, max_iter=300, patience=50)
TRAINING_KEY = 2


def main() -> None:
    out: dict[str, np.ndarray] = {}
    base = rals_jax.paper()
    lau = rals_jax.sample_launches(jax.random.key(0), N, base)
    for f in ("p0", "v0", "tof", "t_ground", "index"):
        out[f"launch_{f}"] = np.asarray(getattr(lau, f))
    # Other streams and offsets, for the sampler's own golden test.
    tr = rals_jax.sample_launches(jax.random.key(3), 300, base, stream=1, start=1000)
    for f in ("p0", "v0", "tof", "t_ground", "index"):
        out[f"train_launch_{f}"] = np.asarray(getattr(tr, f))

    trained = rals_jax.train_models(jax.random.key(TRAINING_KEY), base, **TRAINING)
    rals_jax.save_models(HERE / "golden_model.msgpack", trained)
    trained = rals_jax.load_models(HERE / "golden_model.msgpack")
    obs = rals_jax.noisy_throws(jax.random.key(5), lau.take(slice(0, 200)), base)
    out["model_obs"] = np.asarray(obs[:, : base.static.memory])
    out["model_pred_40"] = np.asarray(rals_jax.predict_release(trained, out["model_obs"], snr_index=1))

    key = jax.random.key(1)
    for name, kw in CONFIGS.items():
        cfg = rals_jax.paper(**kw)
        snr_index = trained.snr_index(kw["snr_db"])
        pred = rals_jax.make_predictor(trained, snr_index=snr_index)
        for method in ("classical", "oracle", "rals"):
            o = rals_jax.simulate(key, lau, cfg, method, predictor=pred if method == "rals" else None)
            for f in FIELDS:
                out[f"{name}/{method}/{f}"] = np.asarray(getattr(o, f))
            print(name, method, float(np.mean(o.caught)))
    np.savez_compressed(HERE / "golden_v1.npz", **out)


#: A world whose controller damps everywhere the arm works (dls_w0 ten times the paper's 0.005 m^3): with the
#: paper's robot the damped least-squares term acts only next to a singularity, in a handful of the golden
#: episodes, so a change of the damping would go unseen. Recorded on main 7d5793b (no result had changed since
#: golden_v1), on an AMD Zen 5.
DAMPED = dict(snr_db=40.0, vmax_deg_s=135.0, switch_samples=20)
DAMPED_W0 = 0.05


def damped_config():
    return rals_jax.paper(**DAMPED, robot=rals_jax.make_robot(dls_w0=DAMPED_W0))


def record_damped() -> None:
    lau = rals_jax.sample_launches(jax.random.key(0), N, rals_jax.paper())
    out = {}
    for method in ("classical", "oracle"):
        o = rals_jax.simulate(jax.random.key(1), lau, damped_config(), method)
        for f in FIELDS:
            out[f"damped/{method}/{f}"] = np.asarray(getattr(o, f))
        print("damped", method, float(np.mean(o.caught)))
    np.savez_compressed(HERE / "golden_damped.npz", **out)


if __name__ == "__main__":
    import sys

    record_damped() if "--damped" in sys.argv[1:] else main()
