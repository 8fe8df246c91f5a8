"""Throw variability (docs/model.md §4, §11.9) against independent computation.

The numpy reference below is written from the document, not from
``rals_jax.world.throws``: the swing of §11.9 (radius, start and release
angle, speed profile, duration), then the warp of §4 (rotation about z,
scale to |v0|, translation, quartic correction).
"""

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rals_jax
from rals_jax.world.sensing import observe_throw, throw_draws
from rals_jax.world.throws import VARIABILITY, varied_template

CFG = rals_jax.paper()
ST = CFG.static
#: The paper's config with noise-free throws: noisy_throws then returns the true hand path.
CLEAN = dict(noise_mode="absolute", noise_pos_m=0.0, noise_vel_m_s=0.0)
SPAN = 0.35  # s, the T = 36 samples at dt = 10 ms


def _launches(n=64, seed=0):
    return rals_jax.sample_launches(jax.random.key(seed), n, CFG)


#: One program per shape, not one small program per primitive (an unjitted vmap runs op by op).
_draws_jit = jax.jit(jax.vmap(throw_draws, in_axes=(None, 0)))
#: synthesize_throw over a batch: (n, 3), (n, 3), static, (n, 5), level -> (n, T, 6).
_synth = jax.jit(jax.vmap(rals_jax.synthesize_throw, in_axes=(0, 0, None, 0, None)), static_argnums=2)


def _draws(key, index):
    return np.asarray(_draws_jit(key, jnp.asarray(index)))


# ---------------------------------------------------------------------------
# numpy reference (float64), from docs/model.md §11.9 and §4


def np_varied_template(eps, level, n=36, span=SPAN):
    """§11.9 swing at the n instants spanning the last `span` s before release: (pos (n, 2), vel (n, 2))."""
    eps = np.asarray(eps, np.float64)
    tau = np.linspace(0.0, 1.0, n)
    s = float(level)
    radius = 0.65 * np.exp(0.10 * s * eps[0])
    phi_s = np.radians(-25.0 + 8.0 * s * eps[1])
    phi_r = np.radians(40.0 + 8.0 * s * eps[2])
    alpha = 0.1 * np.exp(0.5 * s * eps[3])
    d_s = span * np.exp(0.15 * s * eps[4])
    u_raw = 1.0 + (tau - 1.0) * span / d_s
    u = np.clip(u_raw, 0.0, 1.0)
    phi = phi_s + (phi_r - phi_s) * (alpha * u + (1 - alpha) * u**3)
    # d phi / dt = d phi / du * du / dt, du/dt = 1 / D_s; zero before the swing starts.
    dphi = np.where(u_raw >= 0.0, (phi_r - phi_s) * (alpha + 3 * (1 - alpha) * u**2) / d_s, 0.0)
    pos = radius * np.stack([np.sin(phi) - np.sin(phi_r), np.cos(phi_r) - np.cos(phi)], -1)
    vel = radius * dphi[:, None] * np.stack([np.cos(phi), np.sin(phi)], -1)
    return pos, vel


def np_warp(pos_t, vel_t, p0, v0, span=SPAN):
    """§4 warp of a plane template (u forward, w up) into a (n, 6) throw ending in (p0, v0)."""
    p0, v0 = np.asarray(p0, np.float64), np.asarray(v0, np.float64)
    n = pos_t.shape[0]
    tau = np.linspace(0.0, 1.0, n)[:, None]
    psi = math.atan2(v0[1], v0[0])
    h = np.array([math.cos(psi), math.sin(psi), 0.0])
    up = np.array([0.0, 0.0, 1.0])
    k = np.linalg.norm(v0) / np.linalg.norm(vel_t[-1])
    pos = p0 + k * (pos_t[:, :1] * h + pos_t[:, 1:] * up)
    vel = k * (vel_t[:, :1] * h + vel_t[:, 1:] * up)
    dv = v0 - vel[-1]
    pos = pos + dv * span * tau**3 * (tau - 1.0)
    vel = vel + dv * (4 * tau**3 - 3 * tau**2)
    return np.concatenate([pos, vel], -1)


# ---------------------------------------------------------------------------
# level 0 is today's template


# Slow tier (7 s); test_noisy_throws_at_level_zero_are_todays_throws keeps level 0 in the default tier.
@pytest.mark.slow
def test_level_zero_is_the_template_bit_for_bit_whatever_the_draws():
    la = _launches(32)
    eps = 3.0 * jax.random.normal(jax.random.key(7), (32, 5))
    # Bit for bit within one kind of program (an op-by-op call, or one jitted batch): XLA rounds the
    # same formulas differently across programs (vmapped op by op vs jitted: up to 1.4e-6 m apart).
    for level in (0.0, jnp.float32(0.0), 0):
        for i in range(4):
            np.testing.assert_array_equal(
                np.asarray(rals_jax.synthesize_throw(la.p0[i], la.v0[i], ST, eps[i], level)),
                np.asarray(rals_jax.synthesize_throw(la.p0[i], la.v0[i], ST)),
            )
    plain = jax.jit(jax.vmap(lambda p, v: rals_jax.synthesize_throw(p, v, ST)))(la.p0, la.v0)
    # The level is traced: one jitted function, level 0 and level 1 from the same program.
    f = jax.jit(jax.vmap(lambda p, v, e, lv: rals_jax.synthesize_throw(p, v, ST, e, lv), in_axes=(0, 0, 0, None)))
    for level in (0.0, jnp.float32(0.0), 0):
        np.testing.assert_array_equal(np.asarray(f(la.p0, la.v0, eps, level)), np.asarray(plain))
    assert not np.array_equal(np.asarray(f(la.p0, la.v0, eps, 1.0)), np.asarray(plain))


def _todays_noisy_throws(key, la, cfg):
    """``noisy_throws`` as it was before throw variability (commit 7726487): the template, then the noise."""

    def one(p0, v0, index):
        throw = rals_jax.synthesize_throw(p0, v0, cfg.static)
        return observe_throw(throw, rals_jax.unit_noise(key, index, cfg.static)[0], cfg.params, cfg.static)

    return np.asarray(jax.jit(jax.vmap(one))(la.p0, la.v0, la.index))


@pytest.mark.parametrize(
    "cfg", [CFG, rals_jax.paper(snr_db=20.0), rals_jax.paper(**CLEAN)], ids=["40dB", "20dB", "clean"]
)
def test_noisy_throws_at_level_zero_are_todays_throws(cfg):
    la = _launches()  # the file's usual 64: the clean case shares its compiled throws with the tests below
    key = jax.random.key(3)
    new = np.asarray(rals_jax.noisy_throws(key, la, cfg.replace_params(throw_var=0.0)))
    np.testing.assert_array_equal(new, np.asarray(rals_jax.noisy_throws(key, la, cfg)))
    today = _todays_noisy_throws(key, la, cfg)
    # Measured on 48 launches: 14 % of the entries differ from the pre-variability program by one float32 ulp
    # (at most 9.5e-7 m, at x ~ 4 m): the same formulas, compiled into another program.
    np.testing.assert_allclose(new, today, rtol=2.5e-7, atol=2.5e-7)
    # Independently: truth + rms(truth per channel) 10^(-SNR/20) z (§5), z the launch's unit draws.
    truth = np.asarray(rals_jax.synthesize_throws(la.p0, la.v0, CFG)).astype(np.float64)
    z_a = np.stack([np.asarray(rals_jax.unit_noise(key, i, ST)[0]) for i in np.asarray(la.index)])
    if cfg.static.noise_mode == "snr":
        sigma = np.sqrt(np.mean(truth**2, axis=1, keepdims=True)) * 10 ** (-cfg.params.snr_db / 20)
    else:
        sigma = 0.0
    np.testing.assert_allclose(new, truth + sigma * z_a, rtol=0, atol=3e-6)


def test_noisy_throws_at_level_zero_are_todays_throws_to_one_ulp():
    """Level 0 selects the template's own arithmetic, but XLA fuses the combined program differently.

    Measured on 48 launches: 14 % of the entries differ by one float32 ulp (at most 9.5e-7 m
    or m/s); the golden outcomes (tests/golden/test_golden.py) hold.
    """
    la = _launches()
    key = jax.random.key(3)
    got = np.asarray(rals_jax.noisy_throws(key, la, CFG))
    want = _todays_noisy_throws(key, la, CFG)
    # One ulp of the largest intermediate (positions of ~4 m: 4.8e-7), not of each entry.
    np.testing.assert_allclose(got, want, rtol=0, atol=2e-6)


# ---------------------------------------------------------------------------
# every throw ends in its release state


@pytest.mark.parametrize("level", [0.0, 0.5, 1.0, 2.0])
def test_every_throw_ends_exactly_in_its_release_state(level):
    la = _launches(64)
    key = jax.random.key(11)
    clean = np.asarray(rals_jax.noisy_throws(key, la, rals_jax.paper(throw_var=level, **CLEAN)))
    np.testing.assert_array_equal(clean[:, -1, :3], np.asarray(la.p0))
    np.testing.assert_array_equal(clean[:, -1, 3:], np.asarray(la.v0))
    assert np.all(np.isfinite(clean))
    # Before the final overwrite the formulas give it too (float64, up to rounding).
    with jax.enable_x64(True):
        p0, v0 = jnp.asarray(la.p0, jnp.float64), jnp.asarray(la.v0, jnp.float64)
        eps = jnp.asarray(_draws(key, la.index), jnp.float64)
        th = np.asarray(_synth(p0, v0, ST, eps, level))
    eps, p0, v0 = (np.asarray(a, np.float64) for a in (eps, p0, v0))  # the reference is numpy's alone
    for i in range(8):
        pos_t, vel_t = np_varied_template(eps[i], level)
        ref = np_warp(pos_t, vel_t, p0[i], v0[i])
        np.testing.assert_allclose(ref[-1], np.concatenate([p0[i], v0[i]]), rtol=0, atol=1e-12)
        np.testing.assert_allclose(th[i], ref, rtol=0, atol=1e-12)


# ---------------------------------------------------------------------------
# velocities are the derivative of positions

#: Dense sampling of the same 0.35 s span: dt = 0.35 s / 700, T = 701.
DENSE = rals_jax.paper(dt=SPAN / 700, throw_samples=701).static
#: Largest |central difference - velocity| over 20 launches x levels {0, 1, 2} (float64), except the
#: samples within one step of a short swing's start: measured 5.7e-5 (s = 0), 7.2e-5 (s = 1),
#: 9.1e-5 m/s (s = 2), the O(dt^2) truncation; the bound is about 2x the largest.
FD_TOL = 2e-4  # m/s


@pytest.mark.parametrize("level", [0.0, 1.0, 2.0])
def test_velocity_is_the_time_derivative_of_position(level):
    assert math.isclose((DENSE.throw_samples - 1) * DENSE.dt, SPAN, rel_tol=1e-12)
    la = _launches(20, seed=1)
    eps = _draws(jax.random.key(5), la.index)
    with jax.enable_x64(True):
        th = np.asarray(
            _synth(
                jnp.asarray(la.p0, jnp.float64),
                jnp.asarray(la.v0, jnp.float64),
                DENSE,
                jnp.asarray(eps, jnp.float64),
                level,
            )
        )
    dt = DENSE.dt
    fd = (th[:, 2:, :3] - th[:, :-2, :3]) / (2 * dt)
    err = np.abs(fd - th[:, 1:-1, 3:]).max(axis=-1)  # (n, T - 2), m/s
    # A shorter swing starts from rest at angular speed alpha (phi_r - phi_s) / D_s: the velocity steps
    # there (§11.9: "velocity 0 before the swing"), and a central difference that straddles the step is
    # off by up to half of it. Those samples are left out, and the step is checked below.
    tau = np.linspace(0.0, 1.0, DENSE.throw_samples)[1:-1]
    d_s = SPAN * np.exp(VARIABILITY["duration_log_sd"] * level * eps[:, 4])
    start = 1.0 - d_s / SPAN  # tau at which the swing starts (u = 0); > 0: within the span
    near = (np.abs(tau[None, :] - start[:, None]) <= 1.0 / 700) & (start[:, None] > 0)
    assert near.sum(axis=1).max() <= 2
    assert err[~near].max() < FD_TOL, err[~near].max()
    short = np.flatnonzero(start > 0)
    assert (short.size > 0) == (level > 0)
    jumps = []
    for i in short:
        j = int(np.ceil(start[i] * 700 - 1e-9))  # first sample with u >= 0 (sample index of the dense throw)
        before, after = th[i, j - 1, 3:], th[i, j, 3:]
        # Before: only the warp's correction polynomial, which is smooth and small there.
        jumps.append(np.linalg.norm(after - before))
    if level > 0:
        # Measured with these 20 launches: steps up to 0.87 m/s (s = 1) and 4.1 m/s (s = 2) within 0.5 ms.
        assert max(jumps) > 100 * FD_TOL


# ---------------------------------------------------------------------------
# numpy reimplementation of varied_template


@pytest.mark.parametrize("level", [0.0, 0.7, 1.0, 2.0, 5.0])
def test_varied_template_matches_a_numpy_reimplementation(level):
    eps = np.array(jax.random.normal(jax.random.key(2), (40, 5)))
    eps[0] = [0, 0, 0, 0, 3.0]  # a long swing
    eps[1] = [0, 0, 0, 0, -3.0]  # a short one
    eps[2] = [-3, 3, -3, 3, -3]
    for e in eps:
        pos, vel = (np.asarray(a) for a in varied_template(ST, jnp.asarray(e, jnp.float32), level))
        assert pos.dtype == np.float32 and pos.shape == (36, 2) and vel.shape == (36, 2)
        rpos, rvel = np_varied_template(e, level)
        # float32 rounding: a few ulps (1.2e-7) of the largest terms of the formulas. With alpha far from
        # 0.1 (level 5, |e3| = 3: alpha = 181) alpha u and (1 - alpha) u^3 nearly cancel.
        rad = 0.65 * np.exp(0.1 * level * e[0])
        alpha = 0.1 * np.exp(0.5 * level * e[3])
        span_phi = abs(np.radians(65.0 + 8.0 * level * (e[2] - e[1]))) * (alpha + 3 * abs(1 - alpha))
        d_s = SPAN * np.exp(0.15 * level * e[4])
        ulp = 1.2e-7
        np.testing.assert_allclose(pos, rpos, rtol=0, atol=16 * ulp * rad * (4 + span_phi))
        np.testing.assert_allclose(vel, rvel, rtol=0, atol=16 * ulp * rad * span_phi * (4 + span_phi) / d_s)
    # Level 0 of the varied formulas is the §4 template (up to rounding).
    tpos, tvel = np_varied_template(np.zeros(5), 0.0)
    pos0, vel0 = varied_template(ST, jnp.asarray(eps[2]), 0.0)
    np.testing.assert_allclose(np.asarray(pos0), tpos, atol=1e-6)
    np.testing.assert_allclose(np.asarray(vel0), tvel, atol=1e-5)


def test_the_whole_varied_throw_matches_the_numpy_warp():
    la = _launches(seed=2)  # 64 launches (one compiled program with the tests above); every 4th is checked
    key = jax.random.key(9)
    eps = _draws(key, la.index)
    for level in (1.0, 2.0):
        th = np.asarray(rals_jax.noisy_throws(key, la, rals_jax.paper(throw_var=level, **CLEAN)))
        for i in range(0, 64, 4):
            ref = np_warp(*np_varied_template(eps[i], level), np.asarray(la.p0[i]), np.asarray(la.v0[i]))
            np.testing.assert_allclose(th[i, :, :3], ref[:, :3], rtol=0, atol=2e-5)  # m, float32 near x ~ 4 m
            np.testing.assert_allclose(th[i, :, 3:], ref[:, 3:], rtol=0, atol=1e-4)  # m/s


# ---------------------------------------------------------------------------
# the swing varies with the level; the draws are per launch, common across levels


def test_the_spread_of_the_swing_grows_with_the_level_and_draws_are_common():
    la = _launches(400, seed=3)
    key = jax.random.key(4)
    eps = _draws(key, la.index)
    # Unit normals per launch (mean 0, sd 1 within sampling error of 2000 draws).
    assert abs(eps.mean()) < 0.1 and abs(eps.std() - 1) < 0.06
    first, chord_sd, dev = {}, {}, {}
    for level in (0.0, 0.5, 1.0, 2.0):
        cfg = rals_jax.paper(throw_var=level, **CLEAN)
        clean = np.asarray(rals_jax.noisy_throws(key, la, cfg))
        first[level] = clean[:, 0, :3]
        # The swing's chord (first sample to release point) in units of the launch's scale k = |v0| / 5.9 m/s:
        # exactly the same for every launch at level 0, spread by the swing's own draws above it.
        chord = np.linalg.norm(clean[:, 0, :3] - np.asarray(la.p0), axis=1) / np.linalg.norm(np.asarray(la.v0), axis=1)
        chord_sd[level] = chord.std()
        dev[level] = np.sqrt(np.mean(np.sum((first[level] - first[0.0]) ** 2, axis=1)))  # m
        # Same launch index -> same e0..e4 at every level (throw_draws), whatever the batch order.
        perm = np.random.default_rng(0).permutation(400)
        shuffled = np.asarray(rals_jax.noisy_throws(key, la.take(perm), cfg))
        np.testing.assert_array_equal(shuffled, clean[perm], err_msg=f"level {level}")
        # The swing is the one of the launch's own draws at this level (one throw at a time, float32 rounding).
        for i in perm[:6]:
            one = rals_jax.synthesize_throw(la.p0[i], la.v0[i], ST, throw_draws(key, la.index[i]), level)
            np.testing.assert_allclose(np.asarray(one), clean[i], rtol=0, atol=3e-6)
        # Another batch size is another program: equal up to float32 rounding (measured: up to 1.4e-6, a few ulps).
        sub = perm[:50]
        np.testing.assert_allclose(
            np.asarray(rals_jax.noisy_throws(key, la.take(sub), cfg)), clean[sub], rtol=0, atol=3e-6
        )
    assert chord_sd[0.0] < 1e-6 and dev[0.0] == 0.0
    assert chord_sd[0.0] < chord_sd[0.5] < chord_sd[1.0] < chord_sd[2.0]
    assert 0 < dev[0.5] < dev[1.0] < dev[2.0]
    assert not np.array_equal(eps, _draws(jax.random.key(5), la.index))  # another key, other draws


def test_draws_are_a_function_of_key_and_index_only():
    key = jax.random.key(6)
    a = _draws(key, np.arange(10))
    b = _draws(key, np.arange(10)[::-1])[::-1]
    np.testing.assert_array_equal(a, b)
    assert a.shape == (10, 5) and len(set(map(tuple, a))) == 10


# ---------------------------------------------------------------------------
# long and short swings (§11.9)


def test_long_and_short_swings():
    level = 2.0
    long_e = jnp.array([0, 0, 0, 0, 3.0], jnp.float32)
    short_e = jnp.array([0, 0, 0, 0, -3.0], jnp.float32)
    d_long, d_short = SPAN * math.exp(0.15 * 2 * 3), SPAN * math.exp(-0.15 * 2 * 3)  # 0.86 s, 0.142 s
    tau = np.linspace(0.0, 1.0, 36)
    pos_t, vel_t = (np.asarray(a) for a in varied_template(ST, jnp.zeros(5), 0.0))
    # Long: the swing began 0.86 - 0.35 s before the first sample, so the hand is already moving there,
    # faster than the template's first sample, and past the template's start angle.
    pos_l, vel_l = (np.asarray(a) for a in varied_template(ST, long_e, level))
    u0 = 1 - SPAN / d_long
    assert 0.5 < u0 < 0.7
    assert np.linalg.norm(vel_l[0]) > 4 * np.linalg.norm(vel_t[0])  # 0.90 vs 0.21 m/s
    assert np.all(np.diff(np.linalg.norm(vel_l, axis=1)) > 0)
    # Short: at rest at its start pose until u = 0 (tau = 1 - D_s / 0.35 s = 0.593: samples 0..20), velocity 0.
    pos_s, vel_s = (np.asarray(a) for a in varied_template(ST, short_e, level))
    rest = tau < 1 - d_short / SPAN - 1e-6
    assert rest.sum() == 21 and rest[:21].all()
    assert np.all(vel_s[rest] == 0.0)
    np.testing.assert_array_equal(pos_s[rest], np.broadcast_to(pos_s[0], pos_s[rest].shape))
    np.testing.assert_allclose(pos_s[0], pos_t[0], atol=1e-6)  # the start pose is the template's (e1 = 0)
    # It then swings through the same angles in 0.142 s: release speed 0.35 / 0.142 = 2.46x the template's.
    ratio = np.linalg.norm(vel_s[-1]) / np.linalg.norm(vel_t[-1])
    np.testing.assert_allclose(ratio, SPAN / d_short, rtol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(vel_l[-1]) / np.linalg.norm(vel_t[-1]), SPAN / d_long, rtol=1e-5)
    # After the warp the resting samples move with the correction polynomial only: dv (4 tau^3 - 3 tau^2),
    # since the scaled template's velocity is 0 there (scale k = |v0| / release speed of this swing).
    la = _launches(4, seed=4)
    th = np.asarray(rals_jax.synthesize_throw(la.p0[0], la.v0[0], ST, short_e, level))
    k = np.linalg.norm(np.asarray(la.v0[0])) / np.linalg.norm(vel_s[-1])
    psi = math.atan2(float(la.v0[0, 1]), float(la.v0[0, 0]))
    v_rel = k * np.array([vel_s[-1, 0] * math.cos(psi), vel_s[-1, 0] * math.sin(psi), vel_s[-1, 1]])
    dv = np.asarray(la.v0[0]) - v_rel
    np.testing.assert_allclose(th[rest, 3:], dv * (4 * tau[rest, None] ** 3 - 3 * tau[rest, None] ** 2), atol=1e-5)


# ---------------------------------------------------------------------------
# bad input


@pytest.mark.parametrize("value, exc", [(-0.1, ValueError), (float("nan"), ValueError), (6.0, ValueError)])
def test_bad_throw_var_is_refused(value, exc):
    with pytest.raises(exc, match="throw_var"):
        rals_jax.paper(throw_var=value)


@pytest.mark.parametrize("value", [True, "1", None, float("inf")])
def test_throw_var_of_the_wrong_type_is_refused(value):
    with pytest.raises((TypeError, ValueError), match="throw_var"):
        rals_jax.paper(throw_var=value)
    if value is True:
        with pytest.raises(TypeError, match="throw_var"):
            rals_jax.paper(throw_var=value)


def test_a_bad_throw_var_grid_axis_is_refused_before_compiling():
    from rals_jax.engine.runner import TRACES

    before = dict(TRACES)
    grid = rals_jax.Grid(axes={"method": ["classical"], "throw_var": [0.0, -1.0]}, n_launches=8)
    with pytest.raises(ValueError, match="throw_var"):
        rals_jax.evaluate_grid(grid, CFG, 0)
    assert dict(TRACES) == before


# ---------------------------------------------------------------------------
# the study's functions on a tiny size


@pytest.mark.slow  # trains nets and compiles five methods' grids
def test_variability_study_runs_on_a_tiny_size(tmp_path):
    from rals_jax.experiments import variability as tv

    sizes = (40, 20, 20)
    study = tv.run_study(seed=0, levels=(0.0,), max_iter=3, n_launches=6, sizes=sizes, cross=(0.0, 2.0))
    assert [r["label"] for r in study["rows"]] == ["s = 0", "net of s = 0 on s = 2"]
    # rals-jax reproduce --beyond's section is both tables under its heading.
    from rals_jax.experiments.reproduce import variability_section

    section = variability_section(study)
    assert section.startswith("### Throw variability") and tv.table_markdown(study) in section
    assert tv.gain_table_markdown(study) in section
    tol = 1e-12
    for r in study["rows"]:
        assert r["test_mse_pos"] > 0 and r["test_mse_vel"] > 0 and r["test"]["n"] == sizes[2]
        for m in tv.METHODS:
            lo, rate, hi = r["success"][m]
            assert -tol <= lo <= rate + tol and rate <= hi + tol and hi <= 1 + tol
        p = r["paired"]
        assert p["only_rals"] + p["only_classical"] + p["both"] + p["neither"] == r["n"] == 6
        assert r["success"]["rals"][1] - r["success"]["classical"][1] == pytest.approx(r["gain"])
        # One cell per vmax of the study; the top-level fields are the 135 deg/s cell's.
        assert list(r["by_vmax"]) == list(tv.VMAXES) == [90.0, 135.0, 180.0]
        assert r["success"] == r["by_vmax"][tv.VMAX_DEG_S]["success"]
        for cell in r["by_vmax"].values():
            assert set(cell["success"]) == set(tv.METHODS) >= {"fused_time"}
            for a, b in tv.PAIRS:
                g = cell[f"{a}-{b}"]
                assert sum(g["counts"].values()) == 6
                assert cell["success"][a][1] - cell["success"][b][1] == pytest.approx(g["gain"])
                assert g["gain_ci"][0] <= g["gain"] <= g["gain_ci"][1]
    # Same launches and flight noise at every level (§11.9 leaves the flight alone): classical and the
    # oracle do not depend on s or on the net, at every vmax.
    own, crossed = study["rows"]
    for v in tv.VMAXES:
        for m in ("classical", "oracle"):
            assert own["by_vmax"][v]["success"][m] == crossed["by_vmax"][v]["success"][m]
    # net_errors on the training level is the training's own test MSE (position, velocity).
    own = study["models"][0.0].metrics["test_mse"][0, 0, 0]
    assert study["rows"][0]["test_mse_pos"] == pytest.approx(float(own[1]), rel=1e-4)
    assert study["rows"][0]["test_mse_vel"] == pytest.approx(float(own[2]), rel=1e-4)
    text = tv.table_markdown(study)
    assert "| s = 0 |" in text and "| net of s = 0 on s = 2 |" in text and "fused_time (%)" in text
    gains = tv.gain_table_markdown(study)
    assert "rals − classical, 90 deg/s (pp)" in gains and "fused − rals, 180 deg/s (pp)" in gains
    assert len(gains.splitlines()) == 2 + len(study["rows"])
    # The JSON form: vmax keys as strings.
    dumped = json.loads(json.dumps(tv.study_json(study)))
    assert list(dumped["rows"][0]["by_vmax"]) == ["90", "135", "180"] and "models" not in dumped
    path = tv.plot_study(study, tmp_path / "fig.png")
    assert path.stat().st_size > 1000


def test_study_figure_names_the_methods_and_carries_a_note(tmp_path, monkeypatch):
    """plot_study's title names the methods compared, a note (a small run's) above it; a synthetic study."""
    from rals_jax.experiments import variability as tv
    from rals_jax.experiments.figures import small_run_note

    def row(train, evaluate):
        cell = {"success": {m: (0.4, 0.5, 0.6) for m in tv.METHODS}}
        test = {"pos": (1e-3, 8e-4, 1.2e-3), "vel": (1e-2, 8e-3, 1.2e-2)}
        return {"train_level": train, "eval_level": evaluate, "by_vmax": {135.0: cell}, "test": test}

    setup = {"vmaxes": (135.0,), "switch_samples": 20, "snr_db": 40.0, "n_launches": 8}
    study = {"setup": setup, "rows": [row(0.0, 0.0), row(2.0, 2.0), row(0.0, 2.0)]}
    seen = {}

    def keep(fig, *args, **kwargs):
        seen["title"] = fig.get_suptitle()

    from matplotlib.figure import Figure

    monkeypatch.setattr(Figure, "savefig", keep)  # the figure as it is written, without rendering a PNG
    note = small_run_note(8)
    assert tv.plot_study(study, tmp_path / "tv.png", note=note) == tmp_path / "tv.png"
    title = "classical, RALS, fused, fused + time-aware and oracle vs throw variability s: success rate (top)"
    assert seen["title"].startswith(f"[{note}]\n{title}")
    tv.plot_study(study, tmp_path / "plain.png")
    assert seen["title"].startswith(title)


@pytest.mark.parametrize("level", [0.0, 1.0, 2.0])
def test_sweep_files_are_the_study_levels(level):
    """sweeps/beyond_variability_<s>.toml: the variability study's grid and model at level s, as sweep files."""
    from pathlib import Path

    from rals_jax.experiments import variability
    from rals_jax.experiments.sweep import load_sweep

    assert level in variability.LEVELS
    s = load_sweep(Path(__file__).parents[2] / "sweeps" / f"beyond_variability_{level:.0f}.toml")
    assert tuple(m.name for m in s.grid.methods) == variability.METHODS
    assert tuple(s.grid["vmax_deg_s"]) == variability.VMAXES
    assert tuple(s.grid["switch_samples"]) == (variability.SWITCH_SAMPLES,)
    p = s.config().params
    assert float(p.throw_var) == level and float(p.snr_db) == variability.SNR_DB
    assert (s.model["kind"], s.model["hidden"]) == ("model2", variability.HIDDEN)
