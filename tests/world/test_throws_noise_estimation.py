"""Throw synthesis (§4), noise (§5) and least squares (§7) against closed forms."""

import jax
import jax.numpy as jnp
import numpy as np

import rals_jax
from rals_jax.testing import reference as ref
from rals_jax.world.sensing import flight_sigma, observe_throw, snr_scale, throw_sigma
from rals_jax.world.throws import template

CFG = rals_jax.paper()
ST = CFG.static


def _launches(n=200, seed=0):
    return rals_jax.sample_launches(jax.random.key(seed), n, CFG)


def test_throws_end_exactly_in_release_state():
    la = _launches()
    th = rals_jax.synthesize_throws(la.p0, la.v0, CFG)
    assert th.shape == (200, 36, 6)
    np.testing.assert_array_equal(np.asarray(th[:, -1, :3]), np.asarray(la.p0))
    np.testing.assert_array_equal(np.asarray(th[:, -1, 3:]), np.asarray(la.v0))
    # The formulas themselves end there too (not only the final overwrite).
    with jax.enable_x64(True):
        p0, v0 = jnp.asarray(la.p0[:5], jnp.float64), jnp.asarray(la.v0[:5], jnp.float64)
        th64 = jax.jit(jax.vmap(lambda p, v: rals_jax.synthesize_throw(p, v, ST)))(p0, v0)
        np.testing.assert_allclose(np.asarray(th64[:, -2, :3]), np.asarray(p0 - v0 * 0.01), atol=0.01)


def test_throw_velocity_is_the_derivative_and_smooth():
    la = _launches(20)
    with jax.enable_x64(True):
        fine = ST.__class__(dt=0.0005, throw_samples=701, memory=20)  # same throw, 0.5 ms samples
        th = np.asarray(
            jax.jit(jax.vmap(lambda p, v: rals_jax.synthesize_throw(p, v, fine)))(
                jnp.asarray(la.p0, jnp.float64), jnp.asarray(la.v0, jnp.float64)
            )
        )
    fd = (th[:, 2:, :3] - th[:, :-2, :3]) / (2 * 0.0005)
    np.testing.assert_allclose(fd, th[:, 1:-1, 3:], atol=2e-3, err_msg="velocity is not d(position)/dt")
    acc = np.diff(th[:, :, 3:], axis=1) / 0.0005
    jerk = np.abs(np.diff(acc, axis=1)).max()
    assert jerk < 1.0, "acceleration jumps: the throw is not C2"


def test_template_shape():
    pos, vel = (np.asarray(a) for a in template(ST))
    speed = np.linalg.norm(vel, axis=1)
    assert np.all(np.diff(speed) > 0), "the hand must speed up monotonically"
    assert pos[0, 0] < 0 and pos[0, 1] < 0, "the hand starts behind and below the release point"
    assert vel[-1, 1] > 0, "rising at release"
    assert 5.0 < speed[-1] < 7.0
    # Below the virtual shoulder all along: an arc of radius 0.65 m about it.
    shoulder = np.array([-0.65 * np.sin(np.radians(40)), 0.65 * np.cos(np.radians(40))])
    np.testing.assert_allclose(np.linalg.norm(pos - shoulder, axis=1), 0.65, atol=1e-6)
    assert np.all(pos[:, 1] < shoulder[1])


def test_throw_matches_reference():
    la = _launches(30)
    th = np.asarray(rals_jax.synthesize_throws(la.p0, la.v0, CFG))
    for i in range(30):
        r = ref.synthesize_throw(np.asarray(la.p0[i], np.float64), np.asarray(la.v0[i], np.float64))
        np.testing.assert_allclose(th[i], r, atol=3e-5)


def test_measured_snr_within_half_db():
    la = _launches(500)
    th = rals_jax.synthesize_throws(la.p0, la.v0, CFG)
    key = jax.random.key(3)
    z_a = jax.jit(jax.vmap(lambda i: rals_jax.unit_noise(key, i, ST)[0]))(la.index)  # unit draws: any SNR
    observe = jax.jit(jax.vmap(lambda t, z, pr: observe_throw(t, z, pr, ST), in_axes=(0, 0, None)))
    sigma_b = jax.jit(jax.vmap(lambda p, v, tg, pr: flight_sigma(p, v, tg, pr, ST), in_axes=(0, 0, 0, None)))
    for snr in (30.0, 40.0, 55.0):
        params = CFG.params.replace(snr_db=snr)
        obs = observe(th, z_a, params)
        # Pooled over episodes, per channel: signal power over noise power.
        sig_pow = jnp.sum(th**2, axis=(0, 1))
        noise_pow = jnp.sum((obs - th) ** 2, axis=(0, 1))
        measured = 10 * np.log10(np.asarray(sig_pow / noise_pow))
        assert np.all(np.abs(measured - snr) < 0.5), f"phase A SNR {measured} for requested {snr} dB"
        # Phase B: against the reference's sigma (rms over the flight samples).
        sig_b = sigma_b(la.p0, la.v0, la.t_ground, params)
        for i in range(0, 500, 97):
            _, rs = ref.noise_sigmas(np.asarray(la.p0[i], np.float64), np.asarray(la.v0[i], np.float64), snr)
            np.testing.assert_allclose(np.asarray(sig_b[i]), rs, rtol=2e-3)


def test_snr_sweep_reuses_unit_draws():
    la = _launches(10)
    th = rals_jax.synthesize_throws(la.p0, la.v0, CFG)
    n30 = rals_jax.noisy_throws(jax.random.key(1), la, CFG, snr_db=30.0) - th
    n50 = rals_jax.noisy_throws(jax.random.key(1), la, CFG, snr_db=50.0) - th
    np.testing.assert_allclose(np.asarray(n30) * 10 ** (-20 / 20), np.asarray(n50), rtol=1e-3, atol=1e-6)
    assert float(snr_scale(20.0)) == np.float32(0.1)


def test_uniform_noise_same_variance():
    cfg_u = rals_jax.paper(noise="uniform")
    z = jax.jit(jax.vmap(lambda i: rals_jax.unit_noise(jax.random.key(0), i, cfg_u.static)[1]))(jnp.arange(2000))
    z = np.asarray(z)
    assert abs(z.var() - 1) < 0.01 and np.abs(z).max() <= np.sqrt(3) + 1e-6


def test_absolute_noise_mode():
    cfg_a = rals_jax.paper(noise_mode="absolute", noise_pos_m=0.01, noise_vel_m_s=0.05)
    th = rals_jax.synthesize_throw(jnp.array([3.6, 0, 1.0]), jnp.array([-5.0, 0, 3.0]), cfg_a.static)
    np.testing.assert_allclose(np.asarray(throw_sigma(th, cfg_a.params, cfg_a.static)), [0.01] * 3 + [0.05] * 3)


def test_noiseless_ls_recovers_parabola():
    rng = np.random.default_rng(0)
    for n in (2, 3, 20, 150):
        p0 = rng.uniform([3.5, -0.1, 0.8], [3.75, 0.1, 1.4])
        v0 = rng.uniform([-8, -1, 1], [-3, 1, 6])
        t = np.arange(1, n + 1) * 0.01
        y = p0 + v0 * t[:, None] - 0.5 * 9.81 * np.outer(t**2, [0, 0, 1])
        p_hat, v_hat = rals_jax.fit_parabola(jnp.asarray(y, jnp.float32))
        fitted = np.asarray(p_hat) + np.asarray(v_hat) * t[:, None]
        pos_err = max(np.abs(fitted - (p0 + v0 * t[:, None])).max(), np.abs(np.asarray(p_hat) - p0).max())
        assert pos_err < 1e-5, f"n={n}: float32 fit off by {pos_err} m"
        with jax.enable_x64(True):
            p64, v64 = rals_jax.fit_parabola(jnp.asarray(y, jnp.float64))
            np.testing.assert_allclose(np.asarray(p64), p0, atol=1e-9)
            np.testing.assert_allclose(np.asarray(v64), v0, atol=1e-7)
        rp, rv = ref.fit_parabola(t, y)
        np.testing.assert_allclose(rp, p0, atol=1e-9)


def test_noisy_ls_is_unbiased_and_matches_lstsq():
    rng = np.random.default_rng(1)
    p0, v0 = np.array([3.6, 0.0, 1.1]), np.array([-5.0, 0.2, 4.0])
    n, trials = 20, 4000
    t = np.arange(1, n + 1) * 0.01
    clean = p0 + v0 * t[:, None] - 0.5 * 9.81 * np.outer(t**2, [0, 0, 1])
    noisy = clean[None] + 0.02 * rng.standard_normal((trials, n, 3))
    p_hat, v_hat = jax.jit(jax.vmap(rals_jax.fit_parabola))(jnp.asarray(noisy, jnp.float32))
    v_hat = np.asarray(v_hat)
    se = v_hat.std(0) / np.sqrt(trials)
    assert np.all(np.abs(v_hat.mean(0) - v0) < 4 * se), "LS velocity is biased"
    for i in range(5):
        rp, rv = ref.fit_parabola(t, noisy[i])
        np.testing.assert_allclose(v_hat[i], rv, atol=2e-3)
        np.testing.assert_allclose(np.asarray(p_hat[i]), rp, atol=2e-4)
