"""Chunk driving: how many episodes a chunk holds, and the one loop that feeds chunks to a kernel.

Every batched kernel runs in chunks of a fixed number of episodes per
device, the last one padded with copies of its last row, so no batch size
compiles anything new. :func:`drive_chunks` is the one driver: it pads,
dispatches, keeps a bounded number of chunks in flight and fetches them in
order; :func:`run_chunks` (the rollout of a grid or of ``simulate``) and
:func:`map_chunks` (the release states, the exit times) are its two uses.
"""

from __future__ import annotations

import collections
from collections.abc import Callable, Iterator

import jax
import jax.numpy as jnp
import numpy as np

from rals_jax.config import Params, StaticConfig
from rals_jax.engine.kernels import sharded_core, sharded_exit_times, sharded_release
from rals_jax.engine.sharding import devices_or_local
from rals_jax.estimate.anticipation import Predictor, as_predictor
from rals_jax.sim.methods import Program
from rals_jax.sim.outcome import OUTCOME_VARS

#: Largest chunk per device the automatic choice picks on an accelerator.
MAX_AUTO_CHUNK = 2**18


def episode_bytes(static: StaticConfig) -> int:
    """Device memory one episode of a chunk needs, bytes: a generous upper estimate.

    Its flight noise (H, 3), inputs and carry (about 80 values) and the
    catch-point candidates of one step, times 16 for XLA's temporaries.
    """
    width = 8 if jax.config.jax_enable_x64 else 4
    candidates = static.lookahead_steps if static.search == "full" else static.coarse + static.fine
    return 16 * width * (3 * static.horizon_steps + 80 + 8 * candidates)


def chunk_size(static: StaticConfig, devices=None, chunk: int | None = None) -> int:
    """Episodes per device and chunk: ``chunk`` if given, else chosen from the backend.

    On CPU it is ``static.chunk`` (4096 by default: a chunk's buffers stay
    in cache-friendly sizes and each chunk stops early). On an accelerator
    (GPU, TPU) it is the largest power of two whose episodes fill at most a
    quarter of the smallest device's memory (:func:`episode_bytes`), at
    least ``static.chunk`` and at most :data:`MAX_AUTO_CHUNK`. Outcomes never
    depend on it.

    Raises:
      TypeError, ValueError: ``chunk`` is not an integer in [1, 2**20].
    """
    from rals_jax.config import MAX_CHUNK, check_int

    if chunk is not None:
        return check_int("chunk", chunk, 1, MAX_CHUNK, "episodes per device")
    devices = devices_or_local(devices)
    if all(d.platform == "cpu" for d in devices):
        return static.chunk
    limits = []
    for d in devices:
        stats = d.memory_stats() if hasattr(d, "memory_stats") else None
        if stats and stats.get("bytes_limit"):
            limits.append(int(stats["bytes_limit"]) - int(stats.get("bytes_in_use", 0)))
    if not limits:
        return static.chunk
    fit = max(min(limits) // 4 // episode_bytes(static), 1)
    return int(min(max(2 ** int(np.log2(fit)), static.chunk), MAX_AUTO_CHUNK))


def pad_rows(a: np.ndarray, size: int) -> np.ndarray:
    """``a`` (m, ...) with copies of its last row appended up to ``size`` rows (m <= size)."""
    m = a.shape[0]
    return a if m == size else np.concatenate([a, np.repeat(a[-1:], size - m, axis=0)])


def drive_chunks(
    n: int, size: int, dispatch: Callable[[int, int], object], depth: int | None = None
) -> Iterator[tuple[int, int, object]]:
    """Dispatch chunk after chunk and fetch each in order, at most ``depth`` in flight: the one chunk driver.

    Args:
      n: episodes in all; chunk c holds rows [c size, c size + size).
      size: rows per chunk.
      dispatch: ``fn(start, m) -> device outputs`` of the chunk starting at
        row ``start`` with ``m`` real rows (it pads them to ``size``, :func:`pad_rows`).
      depth: chunks in flight before the oldest is fetched (None: every chunk
        is dispatched before the first is fetched).

    Yields:
      (start, m, host outputs) per chunk, in order; the padding rows are still there.
    """
    inflight: collections.deque = collections.deque()

    def fetch():
        start, m, out = inflight.popleft()
        return start, m, jax.device_get(out)

    for start in range(0, n, size):
        inflight.append((start, min(size, n - start), dispatch(start, min(size, n - start))))
        if depth is not None and len(inflight) >= depth:
            yield fetch()
    while inflight:
        yield fetch()


def run_chunks(
    make_inputs,
    todo: np.ndarray,
    key_data,
    params: Params,
    static: StaticConfig,
    devices=None,
    prog: Program | None = None,
    chunk: int | None = None,
):
    """Run episodes chunk by chunk through :func:`~rals_jax.engine.kernels.sharded_core`, two chunks in flight.

    Args:
      make_inputs: ``fn(ids (m,)) -> (p0, v0, t_ground, index, release_est, cells)``
        host arrays of those episodes.
      todo: (n,) episode ids in run order; chunks are consecutive runs of
        ``static.chunk`` ids per device (the last one padded).
      key_data: the noise key's raw data.
      devices: devices to shard over (default ``jax.local_devices()``).
      chunk: episodes per device and chunk (default :func:`chunk_size`'s choice).

    Yields:
      (ids (m,), {field: numpy (m,)} of :data:`OUTCOME_VARS`) per chunk.
    """
    devices = devices_or_local(devices)
    kernel, sharding = sharded_core(devices, static, prog)
    size = chunk_size(static, devices, chunk) * len(devices)
    key_data = jnp.asarray(key_data)

    def dispatch(start: int, m: int):
        args = jax.device_put(make_inputs(pad_rows(todo[start : start + m], size)), sharding)
        if start == 0:
            kernel.compile(key_data, *args, params)
        return kernel(key_data, *args, params)

    for start, m, host in drive_chunks(todo.size, size, dispatch, depth=2):
        yield todo[start : start + m], {v: np.asarray(getattr(host, v))[:m] for v in OUTCOME_VARS}


def map_chunks(call, per_episode: tuple, size: int, sharding) -> tuple:
    """Run ``call(*chunk)`` on fixed-size chunks of per-episode host arrays; numpy outputs, padding dropped.

    Every chunk has ``size`` rows (the last one padded with copies of its last
    row), so one compiled program serves any number of episodes. All chunks
    are dispatched before the first result is fetched.

    Args:
      call: ``fn(*arrays (size, ...)) -> tuple of (size, ...)`` arrays.
      per_episode: host arrays with a leading axis of n episodes.
      size: rows per chunk (``static.chunk`` per device).
      sharding: where a chunk's inputs go (episode axis over the devices).

    Returns:
      the outputs concatenated over chunks, (n, ...) numpy arrays.
    """

    def dispatch(start: int, m: int):
        chunk = tuple(pad_rows(a[start : start + m], size) for a in per_episode)
        return call(*jax.device_put(chunk, sharding))

    parts = [(m, out) for _, m, out in drive_chunks(per_episode[0].shape[0], size, dispatch)]
    return tuple(np.concatenate([np.asarray(o[i])[:m] for m, o in parts]) for i in range(len(parts[0][1])))


def exit_times(
    p0, v0, t_ground, params: Params, static: StaticConfig, devices=None, ball=None, chunk: int | None = None
) -> np.ndarray:
    """(n,) (n,) exit times of n launches (host arrays, m, m/s, s), in fixed-shape chunks: one compile for any n.

    ``ball``: the ball model whose exit time it is (default the parabola).
    """
    devices = devices_or_local(devices)
    kernel, sharding = sharded_exit_times(devices, static, ball)
    call = lambda p, v, tg: kernel(p, v, tg, params)  # noqa: E731
    return map_chunks(call, (p0, v0, t_ground), chunk_size(static, devices, chunk) * len(devices), sharding)[0]


def release_states(
    key_data: jax.Array | np.ndarray,
    p0,
    v0,
    index,
    params: Params,
    static: StaticConfig,
    predictor: Predictor | Callable,
    snr_index: int | None = None,
    devices=None,
    chunk: int | None = None,
) -> np.ndarray:
    """The predictor's release states for n launches, in fixed-shape chunks (one compile for any n).

    Args:
      key_data: the noise key's raw data (the throw noise, per launch index).
      p0, v0: (n, 3) host arrays, true release state, m, m/s. index: (n,) stable launch indices.
      params: the configuration's traced parameters (the SNR scales the throw noise).
      predictor: a :class:`Predictor` (weights traced) or a plain function (a constant), (L, 6) -> (6,).
      snr_index: for a predictor with a model per SNR, which one (``pred(obs, snr_index)``).
      devices: devices to shard over (default ``jax.local_devices()``).

    Returns:
      (n, 6) numpy release states [p m, v m/s].
    """
    devices = devices_or_local(devices)
    kernel, sharding = sharded_release(devices, static, snr_index is not None)
    predictor = as_predictor(predictor)
    key_data, row = jax.device_put(np.asarray(key_data)), np.int32(0 if snr_index is None else snr_index)
    call = lambda p, v, i: kernel(key_data, p, v, i, params, predictor, row)  # noqa: E731
    return map_chunks(call, (p0, v0, index), chunk_size(static, devices, chunk) * len(devices), sharding)[0]


__all__ = [
    "MAX_AUTO_CHUNK",
    "chunk_size",
    "drive_chunks",
    "episode_bytes",
    "exit_times",
    "map_chunks",
    "pad_rows",
    "release_states",
    "run_chunks",
]
