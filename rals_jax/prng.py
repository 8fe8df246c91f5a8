"""``jax.random.normal`` and ``uniform`` (float32), bit for bit, in plain elementwise ops that XLA CPU fuses.

Why: on CPU, JAX lowers the threefry2x32 hash as a rolled loop of five
iterations (``fori_loop``), and each iteration is its own pass over the
whole array. For the flight noise (150 x 3 normals per episode) that was
21 ns per 32-bit word, most of a simulation's draws and a large part of a
rollout's time. Written out as the 20 rounds it is, the hash, the
uniform's mantissa trick and ``erf_inv`` become one loop fusion.

What is reproduced, exactly as JAX 0.10 does it with the default
*partitionable* threefry (``jax_threefry_partitionable``, default True):

- the bits of an array of shape ``s`` from a key ``(k1, k2)``: element i
  (row-major flat index, below 2**32) is ``b1 ^ b2`` with
  ``(b1, b2) = threefry2x32(k1, k2, 0, i)``;
- ``uniform(key, s, float32, lo, hi)``: the top 23 bits as the mantissa of
  a float in [1, 2), minus 1, times (hi - lo), plus lo, at least lo;
- ``normal``: ``sqrt(2) * erf_inv(u)``, u uniform in (nextafter(-1, 0), 1).

Where that does not hold (another PRNG implementation, the
non-partitionable threefry) the functions call ``jax.random`` itself, so
they always return what ``jax.random`` would. tests/base/test_prng.py checks the
equality bit for bit, for many keys and shapes, under vmap and jit.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

_ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))
_PARITY = np.uint32(0x1BD11BDA)


def _rotl(x, d: int):
    return (x << np.uint32(d)) | (x >> np.uint32(32 - d))


def threefry2x32(k1, k2, x0, x1):
    """The Threefry-2x32 hash (20 rounds) of the counter pair (x0, x1) under the key (k1, k2); uint32 arrays."""
    ks = (k1, k2, k1 ^ k2 ^ _PARITY)
    x0, x1 = x0 + ks[0], x1 + ks[1]
    for i in range(5):
        for r in _ROTATIONS[i % 2]:
            x0 = x0 + x1
            x1 = x0 ^ _rotl(x1, r)
        x0 = x0 + ks[(i + 1) % 3]
        x1 = x1 + ks[(i + 2) % 3] + np.uint32(i + 1)
    return x0, x1


def _fast(key) -> bool:
    return jax.config.jax_threefry_partitionable and str(jax.random.key_impl(key)) in ("threefry2x32", "fry")


def prefix_exact(key) -> bool:
    """Whether a draw of n elements from ``key`` is the first n elements of any longer draw (row-major).

    True for the partitionable threefry, whose element i depends only on
    the key and i; then drawing only the rows one uses is exact.
    """
    return _fast(key)


def bits32(key, shape: tuple) -> jax.Array:
    """``jax.random.bits(key, shape)`` (uint32) of one typed threefry key, as fusable ops."""
    if not _fast(key) or math.prod(shape) >= 2**32:
        return jax.random.bits(key, shape, jnp.uint32)
    data = jax.random.key_data(key)
    count = jnp.arange(math.prod(shape), dtype=jnp.uint32)
    b1, b2 = threefry2x32(data[0], data[1], jnp.zeros_like(count), count)
    return (b1 ^ b2).reshape(shape)


# Jitted like jax.random's own samplers: XLA CPU contracts the scale and shift
# into one fused multiply-add, so an eager evaluation would differ in the last bit.
@functools.partial(jax.jit, static_argnums=(1, 2, 3))
def uniform(key, shape: tuple, minval: float = 0.0, maxval: float = 1.0) -> jax.Array:
    """``jax.random.uniform(key, shape, jnp.float32, minval, maxval)``, bit for bit."""
    if not _fast(key):
        return jax.random.uniform(key, shape, jnp.float32, minval, maxval)
    lo, hi = jnp.float32(minval), jnp.float32(maxval)
    mantissa = (bits32(key, shape) >> np.uint32(32 - 23)) | np.float32(1.0).view(np.uint32)
    floats = jax.lax.bitcast_convert_type(mantissa, jnp.float32) - jnp.float32(1.0)
    return jnp.maximum(lo, floats * (hi - lo) + lo)


@functools.partial(jax.jit, static_argnums=(1, 2))
def normal(key, shape: tuple, dtype=jnp.float32) -> jax.Array:
    """``jax.random.normal(key, shape, dtype)``, bit for bit (fusable ops for float32; other dtypes call it)."""
    if not _fast(key) or jnp.dtype(dtype) != jnp.float32:
        return jax.random.normal(key, shape, dtype)
    u = uniform(key, shape, float(np.nextafter(np.float32(-1.0), np.float32(0.0))), 1.0)
    return np.float32(np.sqrt(2)) * jax.lax.erf_inv(u)


__all__ = ["bits32", "normal", "prefix_exact", "threefry2x32", "uniform"]
