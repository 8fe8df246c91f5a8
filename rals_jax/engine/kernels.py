"""The sharded per-episode kernels: a chunk's four programs, the release states and the exit times.

Each kernel is a pure per-episode program vmapped over a chunk and jitted
with its episode axis sharded over the devices by the one helper
:func:`rals_jax.engine.sharding.shard_episodes`, cached per (devices,
static configuration, stages): only a new shape, dtype or stage compiles
anything. The chunk drivers (:mod:`rals_jax.engine.chunks`) feed them.
"""

from __future__ import annotations

import concurrent.futures
import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import NamedSharding

from rals_jax.config import Params, StaticConfig
from rals_jax.engine import trace_counts  # noqa: F401  (its listener counts the kernels' traces)
from rals_jax.engine.sharding import episode_sharded, episode_sharding, shard_episodes
from rals_jax.sim.episode import episode_constants, finish_batch, initial_carry, run_loop
from rals_jax.sim.methods import PAPER_WORLD, Program, World
from rals_jax.world.flight import exit_time_of
from rals_jax.world.sensing import assemble_flight_draws, draws_static, flight_draws_flat, noisy_first_samples

# Every kernel function is named rals_kernel_<key>: trace_counts counts its traces from jax's events.


class ChunkKernel(NamedTuple):
    """The four compiled programs of a chunk: the flight draws, the episode constants, the loop, the scoring.

    - ``draws_program(dtype)(key_data, index (m,)) -> draws``, the flight
      draws as flat parts (:func:`rals_jax.world.sensing.flight_draws_flat`,
      (m, 3 H) noise and (m, H) drop draws or None);
    - ``episodes(p0, v0, t_ground, release_est, cells, params) -> eps``, the
      per-episode constants (:func:`rals_jax.sim.episode.episode_constants`);
    - ``rollout(eps, draws, cells, params) -> (carry, k (m,))``, the control
      loop (:func:`rals_jax.sim.episode.run_loop`) on the draws assembled
      to (m, H, 3 + drops);
    - ``finish(eps, carry, k, cells, params) -> Outcome``
      (:func:`rals_jax.sim.episode.finish_batch`);

    all jitted with the episode axis sharded over the devices. Only the loop
    depends on the method: the draws depend on H, the noise kind, the
    observer's drop draws and the dtype, the constants and the scoring on
    the world. So every method, catch rule and estimator of a configuration
    shares three of the four compiled programs, and each method compiles
    only its loop. Calling the kernel runs the four in order, the draws in
    the dtype of ``p0``; its outcomes are bit for bit those of one program
    doing all (tests/golden/test_golden.py). :meth:`compile` compiles the four
    concurrently beforehand (:func:`rals_jax.engine.chunks.run_chunks` does, before its first chunk).
    """

    devices: tuple
    draws_static: StaticConfig
    drops: int
    episodes: Callable
    rollout: Callable
    finish: Callable

    def draws_program(self, dtype) -> Callable:
        """The jitted draws of this kernel in ``dtype``."""
        return _sharded_draws(self.devices, self.draws_static, self.drops, np.dtype(dtype).name)

    def compile(self, key_data, p0, v0, t_ground, index, release_est, cells, params) -> None:
        """Compile the four programs for these inputs concurrently, so a first call finds them compiled.

        Arguments as :meth:`__call__` (arrays, or ``jax.ShapeDtypeStruct``
        with their shardings). Tracing and lowering hold the interpreter, but
        XLA's compile of each program runs in a thread of its own without it:
        the draws and the constants compile while the loop program, by far the
        longest, is lowered, and the scoring compiles beside the loop. What is
        compiled is exactly what the calls compile (they then hit the jit
        cache; tests/engine/test_traced_predictor.py counts the lowerings), so no
        outcome changes; docs/performance.md times it against compiling one
        program after another. A no-op for inputs compiled before
        (after ``jax.clear_caches()`` the calls compile lazily again, one by one).
        """
        sig = (self, _signature((key_data, p0, v0, t_ground, index, release_est, cells, params)))
        if sig in _COMPILED:
            return
        draws = self.draws_program(p0.dtype)
        # Abstract outputs (a trace each, no compile) give the loop program its inputs first; every
        # output of the four is an episode-sharded array (their jits fix out_shardings to it).
        sharded = episode_sharded(self.devices)
        flat = sharded(jax.eval_shape(draws, key_data, index))
        eps = sharded(jax.eval_shape(self.episodes, p0, v0, t_ground, release_est, cells, params))
        with concurrent.futures.ThreadPoolExecutor(max_workers=4) as pool:
            jobs = [
                pool.submit(draws.lower(key_data, index).compile),
                pool.submit(self.episodes.lower(p0, v0, t_ground, release_est, cells, params).compile),
            ]
            loop = self.rollout.lower(eps, flat, cells, params)
            jobs.append(pool.submit(loop.compile))
            carry, k = sharded(loop.out_info)
            jobs.append(pool.submit(self.finish.lower(eps, carry, k, cells, params).compile))
            for job in jobs:
                job.result()
        _COMPILED.add(sig)

    def __call__(self, key_data, p0, v0, t_ground, index, release_est, cells, params):
        draws = self.draws_program(p0.dtype)(key_data, index)
        eps = self.episodes(p0, v0, t_ground, release_est, cells, params)
        carry, k = self.rollout(eps, draws, cells, params)
        return self.finish(eps, carry, k, cells, params)


#: Chunk kernels and input signatures :meth:`ChunkKernel.compile` has compiled.
_COMPILED: set = set()


def _signature(args) -> tuple:
    """What a jitted call's cache tells inputs apart by: the tree, and each leaf's shape, dtype and sharding."""
    leaves, tree = jax.tree_util.tree_flatten(args)
    # A Python scalar is a weakly typed input: its value recompiles nothing, its type may.
    return tree, tuple(
        (tuple(a.shape), str(a.dtype), getattr(a, "sharding", None)) if hasattr(a, "shape") else type(a) for a in leaves
    )


def sharded_core(devices: tuple, static: StaticConfig, prog: Program | None = None):
    """The chunk kernel of ``prog`` (:class:`ChunkKernel`), its episode axis sharded over ``devices``.

    Returns ``(kernel, sharding)``: ``kernel(key_data, p0, v0, t_ground,
    index, release_est, cells, params)`` and the ``NamedSharding`` its
    per-episode inputs should have (episodes divisible by the device count).
    ``prog`` defaults to the paper's stages. Cached per (devices, static, program).
    """
    from rals_jax.sim.methods import CLASSICAL

    prog = CLASSICAL.program(PAPER_WORLD) if prog is None else prog
    devices = tuple(devices)
    rollout, sharding = _sharded_rollout(devices, static, prog)
    episodes, finish = _sharded_world(devices, static, prog.world)
    kernel = ChunkKernel(devices, draws_static(static), prog.world.observer.drops, episodes, rollout, finish)
    return kernel, sharding


@functools.cache
def _sharded_draws(devices: tuple, static: StaticConfig, drops: int, dtype: str):
    def rals_kernel_draws(key_data, index):
        key = jax.random.wrap_key_data(key_data)
        return jax.vmap(lambda i: flight_draws_flat(key, i, static, drops, jnp.dtype(dtype)))(index)

    return shard_episodes(rals_kernel_draws, devices, "re")


@functools.cache
def _sharded_world(devices: tuple, static: StaticConfig, world: World):
    """The world's two programs of a chunk: (episode constants, scoring)."""

    def rals_kernel_episodes(p0, v0, t_ground, release_est, cells, params):
        return episode_constants(world, p0, v0, t_ground, release_est, cells, params, static)

    def rals_kernel_finish(eps, carry, k, cells, params):
        return finish_batch(world, eps, carry, k, cells, params, static)

    return shard_episodes(rals_kernel_episodes, devices, "eeeeer"), shard_episodes(rals_kernel_finish, devices, "eeeer")


@functools.cache
def _sharded_rollout(devices: tuple, static: StaticConfig, prog: Program):
    def rals_kernel_grid(eps, draws, cells, params):
        z_b = assemble_flight_draws(*draws)
        init = initial_carry(prog, eps, cells, params, static, eps.t_ground.dtype)
        c, k = run_loop(prog, eps, init, z_b, cells, params, static)
        # Each shard stops at its own instant: as a per-episode value it is sharded like the rest.
        return c.replace(est=None), jnp.broadcast_to(k, eps.t_ground.shape)

    return shard_episodes(rals_kernel_grid, devices, "eeer"), episode_sharding(devices)


@functools.cache
def sharded_exit_times(devices: tuple, static: StaticConfig, ball=None) -> tuple[Callable, NamedSharding]:
    """The ball model's exit time of a chunk of launches, its episode axis sharded over ``devices``.

    Returns ``(fn, sharding)``: ``fn(p0 (m, 3), v0 (m, 3), t_ground (m,), params) -> (t_exit (m,),)``
    with m = ``static.chunk`` per device (``static`` sets only that shape).
    """
    ball = PAPER_WORLD.ball if ball is None else ball

    def rals_kernel_exit(p0, v0, t_ground, params):
        return (jax.vmap(exit_time_of, in_axes=(None, 0, 0, 0, None, None))(ball, p0, v0, t_ground, params, static),)

    return shard_episodes(rals_kernel_exit, devices, "eeer", out_tuple=True, fix_out=False), episode_sharding(devices)


def release_estimates(key, p0, v0, index, params: Params, static: StaticConfig, predictor: Callable):
    """Release states from the predictor applied to the first L noisy throw samples.

    Args:
      key: noise key; p0, v0: (n, 3); index: (n,) stable launch indices.

    Returns:
      (n, 6) predicted release states.
    """

    def one(p, v, i):
        return predictor(noisy_first_samples(key, p, v, i, params, static, static.memory))

    return jax.vmap(one)(p0, v0, index)


@functools.cache
def sharded_release(devices: tuple, static: StaticConfig, indexed: bool) -> tuple[Callable, NamedSharding]:
    """:func:`release_estimates` of a chunk of launches, its episode axis sharded over ``devices``.

    The predictor is an argument, not a constant: a :class:`Predictor`'s
    ``params`` (weights, scaler, mask) are traced inputs and its static
    ``apply`` is part of the cache key, so another model of the same
    architecture runs the same compiled program. Returns ``(fn, sharding)``:
    ``fn(key_data, p0 (m, 3), v0 (m, 3), index (m,), params, predictor,
    snr_index ()) -> (release states (m, 6),)``, m = ``static.chunk`` per
    device; ``snr_index`` is passed to the predictor when ``indexed`` (a
    model per SNR), ignored otherwise.
    """

    def rals_kernel_release(key_data, p0, v0, index, params, predictor, snr_index):
        key = jax.random.wrap_key_data(key_data)
        net = (lambda obs: predictor(obs, snr_index)) if indexed else predictor
        return (release_estimates(key, p0, v0, index, params, static, net),)

    return shard_episodes(rals_kernel_release, devices, "reeerrr", out_tuple=True, fix_out=False), episode_sharding(
        devices
    )


__all__ = [
    "ChunkKernel",
    "release_estimates",
    "sharded_core",
    "sharded_exit_times",
    "sharded_release",
]
