"""The jitted JAX rollout against the slow numpy reference, episode by episode.

Same launches, same unit noise draws, same release estimates; the reference
(rals_jax/testing/reference.py) was written from docs/model.md and docs/algorithm.md alone,
in float64 with dense-grid distance searches, so agreement is a real check.

The reference takes about 0.25 s of CPU per episode, so its outcomes for the
240 episodes compared here are a committed fixture (``fixtures/rollout_reference.npz``,
written by running this file: ``python tests/reference/test_rollout_vs_numpy_reference.py``). The
default run compares the JAX rollout with the fixture on all 240 episodes,
checks that the fixture was made from these very episodes, and re-runs the
reference live on a spread subset of them (which must reproduce the fixture
and agree with JAX). ``--runslow`` re-runs the reference on all 240 and checks
the fixture is still exactly what it computes.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rals_jax
from rals_jax.testing import reference as ref
from rals_jax.testing.compare import Tolerance, assert_outcomes_match
from rals_jax.world.sensing import observe_throw

N_PER_METHOD = 100
N_RALS = 40
SNR, VMAX_DEG, S = 40.0, 135.0, 20
NEAR = 3e-3  # m: a disagreement must come from a distance this close to a 2 cm threshold

FIXTURE = pathlib.Path(__file__).parent / "fixtures" / "rollout_reference.npz"
REF_FIELDS = ("caught", "cause", "catch_step", "catch_time_s", "start_time_s", "min_distance_m")
REF_DISCRETE = ("caught", "cause", "catch_step")
#: Episodes the reference re-runs live in the default run (about 7 s): spread over the index range of each method.
LIVE = {"classical": range(0, N_PER_METHOD, 11), "oracle": range(5, N_PER_METHOD, 11), "rals": range(2, N_RALS, 5)}
REGENERATE = "regenerate it with `python tests/reference/test_rollout_vs_numpy_reference.py` (and review the diff)"


def _last_sample_predictor(obs):
    """A crude, pure predictor: the last observed hand state as the release state."""
    return obs[-1]


def _ref_episode(args):
    p0, v0, method, z_b, est = args
    return ref.simulate_episode(p0, v0, method, z_b, SNR, np.deg2rad(VMAX_DEG), S, release_estimate=est)


def _episodes():
    """The compared episodes: JAX outcomes per method, and the reference's inputs (method, i, args) per episode."""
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
    return cfg, launches, jax_out, jobs, z_a, z_b


def _run_reference(job_args, workers=2):
    if workers == 1:
        return [_ref_episode(a) for a in job_args]
    with cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
        return list(pool.map(_ref_episode, job_args, chunksize=8))


def _inputs_record(jobs, z_b):
    """What the fixture records of the reference's inputs, to tie it to these episodes."""
    p0 = np.stack([j[2][0] for j in jobs[:N_PER_METHOD]])
    v0 = np.stack([j[2][1] for j in jobs[:N_PER_METHOD]])
    rals_est = np.stack([j[2][4] for j in jobs if j[0] == "rals"])
    # Per-episode sums and the first samples of the flight draws (the full draws are 180 kB of random bits).
    return {"in_p0": p0, "in_v0": v0, "in_rals_est": rals_est, "in_zb_sum": z_b.sum((1, 2)), "in_zb_head": z_b[:, :5]}


def _outcomes_record(ref_out):
    return {f: np.array([r[f] for r in ref_out]) for f in REF_FIELDS}


def write_fixture(path=FIXTURE):
    _, _, _, jobs, _, z_b = _episodes()
    ref_out = _run_reference([j[2] for j in jobs])
    record = {
        "method": np.array([j[0] for j in jobs]),
        "episode": np.array([j[1] for j in jobs]),
        **_inputs_record(jobs, z_b),
        **_outcomes_record(ref_out),
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **record)
    return record


@pytest.fixture(scope="module")
def fixture_record():
    with np.load(FIXTURE) as z:
        return dict(z)


@pytest.fixture(scope="module")
def paired(fixture_record):
    cfg, launches, jax_out, jobs, z_a, z_b = _episodes()
    fx = fixture_record
    ref_out = [{f: fx[f][k].item() for f in REF_FIELDS} for k in range(len(jobs))]
    return cfg, launches, jax_out, jobs, ref_out, z_a, z_b


def _assert_same_reference_outcomes(got, want, where):
    """The reference's outcomes against the fixture, under the cross-CPU rules of rals_jax.testing.compare.

    The reference computes in float64, but its inputs (launches, unit
    draws) are JAX's float32 numbers, whose last bits depend on the CPU
    that drew them (measured: the reference's distances move by up to
    1.8e-7 m under SSE4.2 code generation), and its closed loop amplifies
    them as the rollout's does.
    """
    got = {f: np.asarray(got[f]) for f in REF_FIELDS}
    want = {f: np.asarray(want[f]) for f in REF_FIELDS}
    assert_outcomes_match(got, want, Tolerance(catch_radius_m=0.02), where=f"{where} ({REGENERATE})")


def test_fixture_is_of_these_episodes(paired, fixture_record):
    """The committed reference outcomes were computed from exactly the episodes simulated here."""
    _, _, _, jobs, _, _, z_b = paired
    fx = fixture_record
    assert [str(m) for m in fx["method"]] == [j[0] for j in jobs], REGENERATE
    np.testing.assert_array_equal(fx["episode"], [j[1] for j in jobs], err_msg=REGENERATE)
    # Other episodes would differ by 0.1-10 (m, m/s, unit draws); these may differ by the last bits of float32
    # numbers drawn on another CPU (the sum of 450 draws by about 450 of their ulps).
    atol = {"in_zb_sum": 1e-3}
    for name, value in _inputs_record(jobs, z_b).items():
        np.testing.assert_allclose(
            value, fx[name], rtol=0, atol=atol.get(name, 1e-5), err_msg=f"reference input {name}; {REGENERATE}"
        )


def test_release_estimate_inputs_match(paired):
    """The JAX noisy throw equals the reference's (float32 rounding)."""
    cfg, launches, _, _, _, z_a, _ = paired
    for i in range(5):
        throw = rals_jax.synthesize_throw(launches.p0[i], launches.v0[i], cfg.static)
        obs = observe_throw(throw, jnp.asarray(z_a[i]), cfg.params, cfg.static)
        p0, v0 = np.asarray(launches.p0[i], np.float64), np.asarray(launches.v0[i], np.float64)
        ref_obs = ref.synthesize_throw(p0, v0) + ref.noise_sigmas(p0, v0, SNR)[0] * z_a[i]
        np.testing.assert_allclose(np.asarray(obs), ref_obs, atol=2e-5, err_msg="noisy throw differs from reference")


def _check_agreement(jax_out, jobs, ref_out, min_total):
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
    assert total >= min_total
    assert agree / total >= 0.99, f"JAX and reference agree on only {agree}/{total} episodes"
    for method, i, o, r in disagreements:
        dists = [float(o.min_distance_m), float(r["min_distance_m"]), float(o.target_error_m)]
        assert min(abs(d - 0.02) for d in dists) < NEAR, f"{method} #{i} disagrees far from any threshold: {dists}"


def _check_continuous(jax_out, jobs, ref_out):
    for (method, i, _), r in zip(jobs, ref_out, strict=True):
        o = jax.tree_util.tree_map(lambda a: a[i], jax_out[method])  # noqa: B023
        if bool(o.caught) and r["caught"]:
            assert abs(float(o.catch_time_s) - r["catch_time_s"]) < 0.011, (method, i)
        if bool(o.caught) == bool(r["caught"]) and int(o.cause) == int(r["cause"]):
            assert abs(float(o.start_time_s) - r["start_time_s"]) < 1e-6 or method == "classical", (method, i)


def test_outcomes_agree_with_reference(paired):
    _, _, jax_out, jobs, ref_out, _, _ = paired
    _check_agreement(jax_out, jobs, ref_out, min_total=200)


def test_continuous_diagnostics_close(paired):
    """Where both catch, the catch times agree; start times agree exactly."""
    _, _, jax_out, jobs, ref_out, _, _ = paired
    _check_continuous(jax_out, jobs, ref_out)


def test_live_reference_reproduces_fixture_and_agrees(paired, fixture_record):
    """The reference, run now on a spread subset, computes the fixture's outcomes and agrees with JAX."""
    _, _, jax_out, jobs, _, _, _ = paired
    live = [k for k, (method, i, _) in enumerate(jobs) if i in LIVE[method]]
    assert {jobs[k][0] for k in live} == {"classical", "oracle", "rals"} and len(live) >= 24
    sub_jobs = [jobs[k] for k in live]
    ref_live = _run_reference([j[2] for j in sub_jobs], workers=1)
    want = {f: fixture_record[f][live] for f in REF_FIELDS}
    _assert_same_reference_outcomes(_outcomes_record(ref_live), want, "live reference != fixture")
    # The subset has catches and misses of each kind the methods produce, so agreement is not trivial.
    caught = np.array([r["caught"] for r in ref_live])
    assert caught.any() and not caught.all()
    _check_agreement(jax_out, sub_jobs, ref_live, min_total=24)
    _check_continuous(jax_out, sub_jobs, ref_live)


@pytest.mark.slow
def test_fixture_is_what_the_reference_computes(paired, fixture_record):
    """All 240 episodes through the reference again: the committed fixture is exactly its output."""
    _, _, _, jobs, _, _, _ = paired
    ref_out = _run_reference([j[2] for j in jobs])
    _assert_same_reference_outcomes(_outcomes_record(ref_out), fixture_record, "reference != fixture")


if __name__ == "__main__":
    rec = write_fixture()
    print(f"wrote {FIXTURE}: {len(rec['method'])} episodes, {int(rec['caught'].sum())} caught by the reference")
