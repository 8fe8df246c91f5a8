"""The jitted JAX rollout against the slow numpy reference, episode by episode.

Same launches, same unit noise draws, same release estimates; the reference
(rals_jax/reference.py) was written from docs/model.md and docs/algorithm.md alone,
in float64 with dense-grid distance searches, so agreement is a real check.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rals_jax
from rals_jax import reference as ref
from rals_jax.noise import observe_throw

N_PER_METHOD = 100
N_RALS = 40
SNR, VMAX_DEG, S = 40.0, 135.0, 20
NEAR = 3e-3  # m: a disagreement must come from a distance this close to a 2 cm threshold


def _last_sample_predictor(obs):
    """A crude, pure predictor: the last observed hand state as the release state."""
    return obs[-1]


def _ref_episode(args):
    p0, v0, method, z_b, est = args
    return ref.simulate_episode(p0, v0, method, z_b, SNR, np.deg2rad(VMAX_DEG), S, release_estimate=est)


@pytest.fixture(scope="module")
def paired():
    # The literal candidate search, as in the reference; the fast search is
    # checked against it in test_rollout.py.
    cfg = rals_jax.paper(snr_db=SNR, vmax_deg_s=VMAX_DEG, switch_samples=S, search="full")
    launches = rals_jax.sample_launches(jax.random.key(7), N_PER_METHOD, cfg)
    key = jax.random.key(8)
    z_b = np.asarray(jax.vmap(lambda i: rals_jax.unit_noise(key, i, cfg.static)[1])(launches.index))
    z_a = np.asarray(jax.vmap(lambda i: rals_jax.unit_noise(key, i, cfg.static)[0])(launches.index))
    p0, v0 = np.asarray(launches.p0, np.float64), np.asarray(launches.v0, np.float64)
    jobs, jax_out = [], {}
    for method in ("classical", "oracle"):
        out = rals_jax.simulate(key, launches, cfg, method)
        jax_out[method] = jax.tree_util.tree_map(np.asarray, out)
        for i in range(N_PER_METHOD):
            est = None if method == "classical" else np.concatenate([p0[i], v0[i]])
            jobs.append((method, i, (p0[i], v0[i], method, z_b[i], est)))
    out = rals_jax.simulate(key, launches.take(slice(0, N_RALS)), cfg, "rals", predictor=_last_sample_predictor)
    jax_out["rals"] = jax.tree_util.tree_map(np.asarray, out)
    for i in range(N_RALS):
        # The reference gets the release estimate from its own throw synthesis
        # and noise scaling, with the same unit draws.
        throw = ref.synthesize_throw(p0[i], v0[i])
        sig_a, _ = ref.noise_sigmas(p0[i], v0[i], SNR)
        est = (throw + sig_a * z_a[i])[cfg.static.memory - 1]
        jobs.append(("rals", i, (p0[i], v0[i], "rals", z_b[i], est)))
    with cf.ProcessPoolExecutor(max_workers=2, mp_context=mp.get_context("spawn")) as pool:
        ref_out = list(pool.map(_ref_episode, [j[2] for j in jobs], chunksize=8))
    return cfg, launches, jax_out, jobs, ref_out, z_a


def test_release_estimate_inputs_match(paired):
    """The JAX noisy throw equals the reference's (float32 rounding)."""
    cfg, launches, _, _, _, z_a = paired
    for i in range(5):
        throw = rals_jax.synthesize_throw(launches.p0[i], launches.v0[i], cfg.static)
        obs = observe_throw(throw, jnp.asarray(z_a[i]), cfg.params, cfg.static)
        p0, v0 = np.asarray(launches.p0[i], np.float64), np.asarray(launches.v0[i], np.float64)
        ref_obs = ref.synthesize_throw(p0, v0) + ref.noise_sigmas(p0, v0, SNR)[0] * z_a[i]
        np.testing.assert_allclose(np.asarray(obs), ref_obs, atol=2e-5, err_msg="noisy throw differs from reference")


def test_outcomes_agree_with_reference(paired):
    _, _, jax_out, jobs, ref_out, _ = paired
    agree, disagreements = 0, []
    for (method, i, _), r in zip(jobs, ref_out, strict=True):
        o = jax.tree_util.tree_map(lambda a: a[i], jax_out[method])  # noqa: B023
        same = bool(o.caught) == bool(r["caught"]) and int(o.cause) == int(r["cause"])
        if same and bool(o.caught):
            same = abs(int(o.catch_step) - int(r["catch_step"])) <= 1
        if same:
            agree += 1
        else:
            disagreements.append((method, i, o, r))
    total = len(jobs)
    for method, i, o, r in disagreements:
        print(
            f"DISAGREE {method} #{i}: jax caught={bool(o.caught)} cause={int(o.cause)} step={int(o.catch_step)} "
            f"min_d={float(o.min_distance_m):.4f} target_err={float(o.target_error_m):.4f} | "
            f"ref caught={r['caught']} cause={r['cause']} step={r['catch_step']} min_d={r['min_distance_m']:.4f}"
        )
    print(f"agreement {agree}/{total} = {agree / total:.4f}")
    assert total >= 200
    assert agree / total >= 0.99, f"JAX and reference agree on only {agree}/{total} episodes"
    for method, i, o, r in disagreements:
        dists = [float(o.min_distance_m), float(r["min_distance_m"]), float(o.target_error_m)]
        assert min(abs(d - 0.02) for d in dists) < NEAR, f"{method} #{i} disagrees far from any threshold: {dists}"


def test_continuous_diagnostics_close(paired):
    """Where both catch, the catch times agree; start times agree exactly."""
    _, _, jax_out, jobs, ref_out, _ = paired
    for (method, i, _), r in zip(jobs, ref_out, strict=True):
        o = jax.tree_util.tree_map(lambda a: a[i], jax_out[method])  # noqa: B023
        if bool(o.caught) and r["caught"]:
            assert abs(float(o.catch_time_s) - r["catch_time_s"]) < 0.011, (method, i)
        if bool(o.caught) == bool(r["caught"]) and int(o.cause) == int(r["cause"]):
            assert abs(float(o.start_time_s) - r["start_time_s"]) < 1e-6 or method == "classical", (method, i)
