"""The jitted rollout in the less kind world (docs/model.md §11) against the numpy reference, episode by episode.

rals_jax/testing/reference_world.py was written from docs/model.md alone,
without reading the JAX code, in float64 with dense-grid distance searches
and a brute-force time-aware target search. Both sides get the same
launches, the same unit noise and frame-drop draws, the same predictor and
(for the fused methods) a prior variance: JAX measures it itself on its
calibration launches, the test measures it again with the reference's own
throw synthesis and noise, and hands that to the reference.

The default run checks one world with every knob on (tennis-ball drag,
30 ms latency, 20 % frame drops) for fused_time (every new stage at once) on
a few launches; ``--runslow`` checks all six methods on more launches, and
the paper's world for the new methods.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp

import jax
import numpy as np
import pytest

import rals_jax
from rals_jax.engine.grid import CALIBRATION_LAUNCHES, calibration_noise_key, draw_calibration
from rals_jax.testing import reference as ref
from rals_jax.testing import reference_world as rw
from rals_jax.world.flight import TENNIS_BALL_K
from rals_jax.world.sensing import drop_uniforms

SNR, VMAX_DEG, S = 40.0, 135.0, 20
NEAR = 3e-3  # m: a disagreement must come from a distance this close to the 2 cm threshold
METHODS = ("classical", "rals", "oracle", "kalman", "fused", "fused_time")
WORLDS = {
    "all_knobs": {"drag_k": TENNIS_BALL_K, "latency_s": 0.03, "drop_p": 0.2},
    "paper": {"drag_k": 0.0, "latency_s": 0.0, "drop_p": 0.0},
}


def _last_sample(obs):
    """A crude, pure predictor: the last observed hand state as the release state."""
    return obs[-1]


def _ref_throw_obs(p0, v0, z_a):
    sig_a, _ = ref.noise_sigmas(p0, v0, SNR)
    return ref.synthesize_throw(p0, v0) + sig_a * z_a


def _ref_calibration_var(key, cfg) -> np.ndarray:
    """The predictor's mean squared residual on the run's calibration launches, from the reference's throws."""
    key_data = np.asarray(jax.random.key_data(key))
    cal = draw_calibration(key_data, cfg)
    noise = jax.random.wrap_key_data(calibration_noise_key(key_data))
    z_a = np.asarray(jax.vmap(lambda i: rals_jax.unit_noise(noise, i, cfg.static)[0])(cal.index), np.float64)
    p0, v0 = np.asarray(cal.p0, np.float64), np.asarray(cal.v0, np.float64)
    res = np.stack(
        [_ref_throw_obs(p0[i], v0[i], z_a[i])[cfg.static.memory - 1] - np.r_[p0[i], v0[i]] for i in range(len(p0))]
    )
    assert len(p0) == CALIBRATION_LAUNCHES
    return np.mean(res**2, axis=0)


def _ref_episode(args):
    return rw.simulate_episode_world(*args[0], **args[1])


def _episodes(world: str, n: int, methods=METHODS):
    knobs = WORLDS[world]
    cfg = rals_jax.paper(snr_db=SNR, vmax_deg_s=VMAX_DEG, switch_samples=S, search="full", chunk=128, **knobs)
    launches = rals_jax.sample_launches(jax.random.key(21), n, cfg)
    key = jax.random.key(22)
    z_a = np.asarray(jax.vmap(lambda i: rals_jax.unit_noise(key, i, cfg.static)[0])(launches.index), np.float64)
    z_b = np.asarray(jax.vmap(lambda i: rals_jax.unit_noise(key, i, cfg.static)[1])(launches.index), np.float64)
    u = np.asarray(jax.vmap(lambda i: drop_uniforms(key, i, cfg.static))(launches.index), np.float64)
    p0, v0 = np.asarray(launches.p0, np.float64), np.asarray(launches.v0, np.float64)
    var = _ref_calibration_var(key, cfg) if {"fused", "fused_time"} & set(methods) else None
    jax_out, jobs = {}, []
    for m in methods:
        pred = _last_sample if m in ("rals", "fused", "fused_time") else None
        jax_out[m] = jax.tree_util.tree_map(np.asarray, rals_jax.simulate(key, launches, cfg, m, predictor=pred))
        for i in range(n):
            est = None
            if m == "oracle":
                est = np.r_[p0[i], v0[i]]
            elif pred is not None:
                est = _ref_throw_obs(p0[i], v0[i], z_a[i])[cfg.static.memory - 1]
            kw = dict(
                release_estimate=est,
                release_var=var if m.startswith("fused") else None,
                drag_k=knobs["drag_k"],
                latency_s=knobs["latency_s"],
                drop_p=knobs["drop_p"],
                substeps=cfg.static.drag_substeps,
            )
            args = (p0[i], v0[i], m, z_b[i], u[i], SNR, np.deg2rad(VMAX_DEG), S)
            jobs.append((m, i, (args, kw)))
    args = [j[2] for j in jobs]
    if len(jobs) <= 40:  # starting two interpreters costs more than a few episodes
        return jax_out, jobs, [_ref_episode(a) for a in args]
    with cf.ProcessPoolExecutor(max_workers=2, mp_context=mp.get_context("spawn")) as pool:
        return jax_out, jobs, list(pool.map(_ref_episode, args, chunksize=4))


def _check(jax_out, jobs, ref_out, min_agree=0.95):
    agree, bad = 0, []
    for (m, i, _), r in zip(jobs, ref_out, strict=True):
        o = jax.tree_util.tree_map(lambda a: a[i], jax_out[m])  # noqa: B023
        same = bool(o.caught) == bool(r["caught"]) and int(o.cause) == int(r["cause"])
        if same and bool(o.caught):
            same = abs(int(o.catch_step) - int(r["catch_step"])) <= 1
        if same:
            agree += 1
            if bool(o.caught):
                assert abs(float(o.catch_time_s) - r["catch_time_s"]) < 0.011, (m, i)
        else:
            bad.append((m, i, o, r))
    for m, i, o, r in bad:
        print(
            f"DISAGREE {m} #{i}: jax caught={bool(o.caught)} cause={int(o.cause)} min_d={float(o.min_distance_m):.4f} "
            f"target_err={float(o.target_error_m):.4f} | ref caught={r['caught']} cause={r['cause']} "
            f"min_d={r['min_distance_m']:.4f}"
        )
    print(f"agreement {agree}/{len(jobs)}")
    assert agree / len(jobs) >= min_agree, f"JAX and the reference agree on {agree}/{len(jobs)} episodes"
    for m, i, o, r in bad:
        d = [float(o.min_distance_m), float(r["min_distance_m"]), float(o.target_error_m)]
        assert min(abs(x - 0.02) for x in d) < NEAR, f"{m} #{i} disagrees far from any threshold: {d}"
    return agree


#: The default run: the method that uses every new stage (the fused filter with the calibrated prior, the
#: time-aware rule) in the world with every knob on; one compile (``--runslow``: all six methods).
DEFAULT_METHODS = ("fused_time",)


def test_a_world_with_every_knob_agrees_with_the_reference():
    jax_out, jobs, ref_out = _episodes("all_knobs", 12, DEFAULT_METHODS)
    _check(jax_out, jobs, ref_out)
    # Not vacuous: the episodes catch and miss.
    caught = np.concatenate([jax_out[m].caught for m in DEFAULT_METHODS])
    assert caught.any() and not caught.all()


@pytest.mark.slow
def test_every_method_with_every_knob_agrees_with_the_reference():
    _check(*_episodes("all_knobs", 40), min_agree=0.97)


@pytest.mark.slow
def test_the_new_methods_in_the_paper_world_agree_with_the_reference():
    _check(*_episodes("paper", 40, ("kalman", "fused", "fused_time")), min_agree=0.97)
