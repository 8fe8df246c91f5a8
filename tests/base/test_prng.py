"""rals_jax.prng: jax.random's float32 normal and uniform, bit for bit, in fusable ops.

The reference is ``jax.random`` itself, and the Threefry-2x32 hash is also
checked against the published known-answer vectors of Salmon et al. (SC'11,
Random123), computed here with plain Python integers.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rals_jax import prng
from rals_jax.config import StaticConfig
from rals_jax.world import sensing

SHAPES = [(1,), (5,), (7, 3, 2), (36, 6), (20, 6), (150, 3), (1001,)]
BOUNDS = [(0.0, 1.0), (-float(np.sqrt(3.0)), float(np.sqrt(3.0))), (-2.5, 0.25)]


def _keys(n=400, seed=5):
    k = jax.random.key(seed)
    return jax.vmap(lambda i: jax.random.fold_in(k, i))(jnp.arange(n))


def _rotl(x, d):
    return ((x << d) | (x >> (32 - d))) & 0xFFFFFFFF


def _threefry_python(k1, k2, x0, x1):
    """Threefry-2x32, 20 rounds, from the paper's description, on Python ints."""
    rot = ((13, 15, 26, 6), (17, 29, 16, 24))
    ks = (k1, k2, k1 ^ k2 ^ 0x1BD11BDA)
    x0, x1 = (x0 + ks[0]) & 0xFFFFFFFF, (x1 + ks[1]) & 0xFFFFFFFF
    for i in range(5):
        for r in rot[i % 2]:
            x0 = (x0 + x1) & 0xFFFFFFFF
            x1 = x0 ^ _rotl(x1, r)
        x0 = (x0 + ks[(i + 1) % 3]) & 0xFFFFFFFF
        x1 = (x1 + ks[(i + 2) % 3] + i + 1) & 0xFFFFFFFF
    return x0, x1


def test_threefry_known_answers():
    # Random123's kat_vectors for threefry2x32_20.
    cases = [
        ((0, 0), (0, 0), (0x6B200159, 0x99BA4EFE)),
        ((0xFFFFFFFF, 0xFFFFFFFF), (0xFFFFFFFF, 0xFFFFFFFF), (0x1CB996FC, 0xBB002BE7)),
        ((0x13198A2E, 0x03707344), (0x243F6A88, 0x85A308D3), (0xC4923A9C, 0x483DF7A0)),
    ]
    u = np.uint32
    for (k1, k2), (x0, x1), want in cases:
        assert _threefry_python(k1, k2, x0, x1) == want
        got = prng.threefry2x32(u(k1), u(k2), jnp.asarray([x0], jnp.uint32), jnp.asarray([x1], jnp.uint32))
        assert (int(got[0][0]), int(got[1][0])) == want


def _all_draws(draw_bits, draw_normal, draw_uniform, shape):
    """Bits, normal and the three uniforms of one key: one program per shape (compiling is this file's cost)."""

    def draws(k):
        return (
            draw_bits(k, shape),
            draw_normal(k, shape),
            *(draw_uniform(k, shape, lo, hi) for lo, hi in BOUNDS),
        )

    return jax.jit(jax.vmap(draws))


@pytest.mark.parametrize("shape", SHAPES, ids=str)
def test_bits_normal_uniform_equal_jax_random_under_vmap_and_jit(shape):
    keys = _keys()
    want = _all_draws(
        lambda k, s: jax.random.bits(k, s, jnp.uint32),
        lambda k, s: jax.random.normal(k, s, jnp.float32),
        lambda k, s, lo, hi: jax.random.uniform(k, s, jnp.float32, lo, hi),
        shape,
    )(keys)
    got = _all_draws(prng.bits32, prng.normal, prng.uniform, shape)(keys)
    names = ["bits", "normal", *(f"uniform{b}" for b in BOUNDS)]
    for name, g, w in zip(names, got, want, strict=True):
        assert g.shape == (len(keys), *shape) and g.dtype == w.dtype, name
        np.testing.assert_array_equal(g, w, err_msg=name)


def test_one_key_eagerly_and_what_follows_in_the_same_fusion():
    k = jax.random.fold_in(jax.random.key(3), 12)
    for lo, hi in BOUNDS:
        np.testing.assert_array_equal(
            prng.uniform(k, (36, 6), lo, hi), jax.random.uniform(k, (36, 6), jnp.float32, lo, hi)
        )
    np.testing.assert_array_equal(prng.normal(k, (150, 3)), jax.random.normal(k, (150, 3), jnp.float32))
    # XLA rewrites arithmetic that follows a draw in the same fusion (constants
    # folded, multiply-adds contracted): the ops must be the same for those to match too.
    keys = _keys(300, 8)
    scale = jnp.linspace(0.1, 2.0, 6, dtype=jnp.float32)
    want = jax.jit(jax.vmap(lambda k: 1.5 + scale[None, :] * (0.3 * jax.random.normal(k, (20, 6), jnp.float32))))(keys)
    got = jax.jit(jax.vmap(lambda k: 1.5 + scale[None, :] * (0.3 * prng.normal(k, (20, 6)))))(keys)
    np.testing.assert_array_equal(got, want)


def test_the_non_partitionable_threefry_falls_back_to_jax_random():
    keys = _keys(50)
    with jax.threefry_partitionable(False):
        want = jax.jit(jax.vmap(lambda k: jax.random.normal(k, (150, 3), jnp.float32)))(keys)
        got = jax.jit(jax.vmap(lambda k: prng.normal(k, (150, 3))))(keys)
    np.testing.assert_array_equal(got, want)


def test_flat_flight_draws_are_the_unit_noise_and_drop_draws():
    cfg_static = StaticConfig()
    key = jax.random.key(4)
    idx = jnp.arange(64)
    z_b = jax.vmap(lambda i: sensing.unit_noise(key, i, cfg_static)[1])(idx)
    noise, drop_u = jax.vmap(lambda i: sensing.flight_draws_flat(key, i, cfg_static, 1))(idx)
    np.testing.assert_array_equal(noise.reshape(z_b.shape), z_b)
    np.testing.assert_array_equal(drop_u, jax.vmap(lambda i: sensing.drop_uniforms(key, i, cfg_static))(idx))
    both = sensing.assemble_flight_draws(noise, drop_u)
    assert both.shape == (64, cfg_static.horizon_steps, 4)
    np.testing.assert_array_equal(both[..., :3], z_b)
    np.testing.assert_array_equal(both[..., 3], drop_u)
    assert sensing.flight_draws_flat(key, 3, cfg_static, 0)[1] is None


def test_a_throw_drawn_to_its_first_rows_is_the_whole_throws_first_rows():
    """noisy_throw's first rows, and noisy_first_samples (the release states' input) to float32 rounding.

    The latter is checked against float64 numpy on the same throw and on draws
    from ``jax.random`` itself, under the documented key path.
    """
    import rals_jax
    from rals_jax.keys import PHASE_A
    from rals_jax.world.throws import synthesize_throw

    cfg = rals_jax.paper(throw_var=1.0)
    params, static, L = cfg.params, cfg.static, cfg.static.memory
    la = rals_jax.sample_launches(jax.random.key(2), 32, cfg)
    key = jax.random.key(6)

    def parts(p, v, i):
        whole = sensing.noisy_throw(key, p, v, i, params, static)
        return (
            whole[:L],
            sensing.noisy_throw(key, p, v, i, params, static, L),
            sensing.noisy_first_samples(key, p, v, i, params, static, L),
            synthesize_throw(p, v, static, sensing.throw_draws(key, i), params.throw_var),
            jax.random.normal(jax.random.fold_in(jax.random.fold_in(key, i), PHASE_A), (L, 6)),
        )

    whole, first, flat, throw, z = jax.jit(jax.vmap(parts))(la.p0, la.v0, la.index)
    assert first.shape == flat.shape == (32, L, 6) and flat.dtype == np.float32
    np.testing.assert_array_equal(first, whole)
    assert prng.prefix_exact(key)
    assert not prng.prefix_exact(jax.random.key(6, impl="rbg"))

    throw = np.asarray(throw, np.float64)
    # Phase-A noise std from its definition: each channel's rms over the whole throw, times 10^(-SNR/20).
    sigma = np.sqrt(np.mean(throw**2, axis=1)) * 10.0 ** (-float(params.snr_db) / 20.0)
    noise = sigma[:, None, :] * np.asarray(z, np.float64)
    want = throw[:, :L] + noise
    # A few float32 roundings of each channel's size (a hand velocity near 0 comes out of terms of
    # the channel's size, rounded differently in each program).
    ulp = np.finfo(np.float32).eps * (np.abs(throw).max(axis=1, keepdims=True) + np.abs(noise))
    assert np.all(np.abs(flat - want) <= 4 * ulp), np.max(np.abs(flat - want) / ulp)
    assert np.abs(flat - throw[:, :L]).max() > 1e-4, "no noise was added"
    # The (rows, 6) form of noisy_throw, fused differently, agrees to the same rounding.
    assert np.all(np.abs(np.asarray(whole) - flat) <= 4 * ulp)


def test_other_dtypes_are_jax_randoms_own_draws():
    keys = _keys(20)
    with jax.enable_x64(True):
        want = jax.jit(jax.vmap(lambda k: jax.random.normal(k, (6,), jnp.float64)))(keys)
        got = jax.jit(jax.vmap(lambda k: prng.normal(k, (6,), jnp.float64)))(keys)
    assert got.dtype == jnp.float64
    np.testing.assert_array_equal(got, want)
