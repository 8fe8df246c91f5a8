"""The one chunk runner: every batched kernel in fixed-shape chunks, sharded over the local devices.

Every per-episode kernel (the rollout of a :class:`~rals_jax.sim.methods.Program`,
the release states a predictor gives, the exit times) runs in chunks of
``static.chunk`` episodes per device, the last one padded, so no batch size
compiles anything new. A chunk's episode axis is sharded over the devices
with a ``Mesh`` and ``shard_map``: every device runs its shard's loop with
its own early stop and nothing is communicated. An episode's outcome
depends only on (key, launch index, cell), so neither chunking nor device
count change it.
"""

from __future__ import annotations

import collections
import concurrent.futures
import functools
from collections.abc import Callable, Iterable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from rals_jax.config import Params, StaticConfig
from rals_jax.estimate.anticipation import Predictor, as_predictor
from rals_jax.sim.episode import episode_constants, finish_batch, initial_carry, run_loop
from rals_jax.sim.methods import PAPER_WORLD, Program, World
from rals_jax.sim.outcome import OUTCOME_VARS
from rals_jax.world.flight import exit_time_of
from rals_jax.world.launches import Launches, working_dtype
from rals_jax.world.sensing import assemble_flight_draws, draws_static, flight_draws_flat, noisy_first_samples

#: How often each sharded kernel has been traced (tests count compilations).
TRACES: collections.Counter = collections.Counter()


def devices_or_local(devices=None) -> tuple:
    """``devices`` as a tuple, default every local device.

    Raises:
      TypeError, ValueError: ``devices`` is not a non-empty sequence of ``jax.Device`` (checked here, before
        anything is sharded: an empty list would otherwise fail as a division by zero, a name as an
        AttributeError deep in the mesh code).
    """
    if devices is None:
        return tuple(jax.local_devices())
    example = "e.g. jax.local_devices() or jax.devices()[:2]"
    if isinstance(devices, (str, bytes)) or not isinstance(devices, Iterable):
        raise TypeError(f"devices must be a sequence of jax devices ({example}), got {type(devices).__name__}")
    devices = tuple(devices)
    if not devices:
        raise ValueError(f"devices must name at least one device ({example}), got an empty sequence")
    bad = [d for d in devices if not isinstance(d, jax.Device)]
    if bad:
        raise TypeError(
            f"devices must be jax devices ({example}), not names or other objects; got {bad[0]!r} "
            f"({type(bad[0]).__name__})"
        )
    if len(set(devices)) != len(devices):
        raise ValueError(f"devices lists a device more than once: {list(devices)}")
    return devices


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
    doing all (tests/test_golden.py). :meth:`compile` compiles the four
    concurrently beforehand (:func:`run_chunks` does, before its first chunk).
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
        cache; tests/test_traced_predictor.py counts the lowerings), so no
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
        sharded = _episode_sharded(self.devices)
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


def _episode_sharded(devices: tuple) -> Callable:
    """``fn(tree of ShapeDtypeStruct) -> the same with the episode axis sharded over devices``."""
    sharding = NamedSharding(Mesh(np.asarray(devices), ("ep",)), P("ep"))
    return lambda tree: jax.tree.map(lambda a: jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=sharding), tree)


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
    mesh = Mesh(np.asarray(devices), ("ep",))

    def run(key_data, index):
        TRACES["draws"] += 1
        key = jax.random.wrap_key_data(key_data)
        return jax.vmap(lambda i: flight_draws_flat(key, i, static, drops, jnp.dtype(dtype)))(index)

    ep, rep = P("ep"), P()
    sharded = jax.shard_map(run, mesh=mesh, in_specs=(rep, ep), out_specs=ep, check_vma=False)
    return jax.jit(sharded, out_shardings=NamedSharding(mesh, ep))


@functools.cache
def _sharded_world(devices: tuple, static: StaticConfig, world: World):
    """The world's two programs of a chunk: (episode constants, scoring)."""
    mesh = Mesh(np.asarray(devices), ("ep",))

    def constants(p0, v0, t_ground, release_est, cells, params):
        TRACES["episodes"] += 1
        return episode_constants(world, p0, v0, t_ground, release_est, cells, params, static)

    def finish(eps, carry, k, cells, params):
        TRACES["finish"] += 1
        return finish_batch(world, eps, carry, k, cells, params, static)

    ep, rep = P("ep"), P()
    kw = dict(mesh=mesh, out_specs=ep, check_vma=False)
    out = NamedSharding(mesh, ep)
    return (
        jax.jit(jax.shard_map(constants, in_specs=(ep, ep, ep, ep, ep, rep), **kw), out_shardings=out),
        jax.jit(jax.shard_map(finish, in_specs=(ep, ep, ep, ep, rep), **kw), out_shardings=out),
    )


@functools.cache
def _sharded_rollout(devices: tuple, static: StaticConfig, prog: Program):
    mesh = Mesh(np.asarray(devices), ("ep",))

    def run(eps, draws, cells, params):
        TRACES["grid"] += 1
        z_b = assemble_flight_draws(*draws)
        init = initial_carry(prog, eps, cells, params, static, eps.t_ground.dtype)
        c, k = run_loop(prog, eps, init, z_b, cells, params, static)
        # Each shard stops at its own instant: as a per-episode value it is sharded like the rest.
        return c.replace(est=None), jnp.broadcast_to(k, eps.t_ground.shape)

    ep, rep = P("ep"), P()
    sharded = jax.shard_map(run, mesh=mesh, in_specs=(ep, ep, ep, rep), out_specs=ep, check_vma=False)
    return jax.jit(sharded, out_shardings=NamedSharding(mesh, ep)), NamedSharding(mesh, ep)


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
    """Run episodes chunk by chunk through :func:`sharded_core`, two chunks in flight.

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
    inflight: collections.deque = collections.deque()

    def fetch():
        idx, m, out = inflight.popleft()
        host = jax.device_get(out)
        return idx, {v: np.asarray(getattr(host, v))[:m] for v in OUTCOME_VARS}

    for start in range(0, todo.size, size):
        idx = todo[start : start + size]
        m = idx.size
        padded = np.concatenate([idx, np.full(size - m, idx[-1])]) if m < size else idx
        args = jax.device_put(make_inputs(padded), sharding)
        if start == 0:
            kernel.compile(key_data, *args, params)
        inflight.append((idx, m, kernel(key_data, *args, params)))
        if len(inflight) > 1:
            yield fetch()
    while inflight:
        yield fetch()


def pad_rows(a: np.ndarray, size: int) -> np.ndarray:
    """``a`` (m, ...) with copies of its last row appended up to ``size`` rows (m <= size)."""
    m = a.shape[0]
    return a if m == size else np.concatenate([a, np.repeat(a[-1:], size - m, axis=0)])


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
    n = per_episode[0].shape[0]
    pending = []
    for start in range(0, n, size):
        chunk = tuple(pad_rows(a[start : start + size], size) for a in per_episode)
        pending.append((min(size, n - start), call(*jax.device_put(chunk, sharding))))
    parts = [(m, jax.device_get(out)) for m, out in pending]
    return tuple(np.concatenate([np.asarray(o[i])[:m] for m, o in parts]) for i in range(len(parts[0][1])))


@functools.cache
def sharded_exit_times(devices: tuple, static: StaticConfig, ball=None) -> tuple[Callable, NamedSharding]:
    """The ball model's exit time of a chunk of launches, its episode axis sharded over ``devices``.

    Returns ``(fn, sharding)``: ``fn(p0 (m, 3), v0 (m, 3), t_ground (m,), params) -> (t_exit (m,),)``
    with m = ``static.chunk`` per device (``static`` sets only that shape).
    """
    ball = PAPER_WORLD.ball if ball is None else ball
    mesh = Mesh(np.asarray(devices), ("ep",))

    def run(p0, v0, t_ground, params):
        TRACES["exit"] += 1
        return (jax.vmap(exit_time_of, in_axes=(None, 0, 0, 0, None, None))(ball, p0, v0, t_ground, params, static),)

    ep, rep = P("ep"), P()
    sharded = jax.shard_map(run, mesh=mesh, in_specs=(ep, ep, ep, rep), out_specs=(ep,), check_vma=False)
    return jax.jit(sharded), NamedSharding(mesh, ep)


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
    mesh = Mesh(np.asarray(devices), ("ep",))

    def run(key_data, p0, v0, index, params, predictor, snr_index):
        TRACES["release"] += 1
        key = jax.random.wrap_key_data(key_data)
        net = (lambda obs: predictor(obs, snr_index)) if indexed else predictor
        return (release_estimates(key, p0, v0, index, params, static, net),)

    ep, rep = P("ep"), P()
    specs = (rep, ep, ep, ep, rep, rep, rep)
    sharded = jax.shard_map(run, mesh=mesh, in_specs=specs, out_specs=(ep,), check_vma=False)
    return jax.jit(sharded), NamedSharding(mesh, ep)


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


def check_predictor(predictor, static: StaticConfig, dtype=None) -> None:
    """Refuse, before anything compiles, a predictor that cannot map one (L, 6) input to a (6,) release state.

    The predictor is traced once on an abstract (L, 6) input of ``dtype``
    (``jax.eval_shape``: nothing runs or compiles); its output must be one
    (6,) floating array. Its static part (a :class:`Predictor`'s ``apply``,
    or a plain function itself) is part of the compiled programs' cache key,
    so it must be hashable.

    Raises:
      TypeError: not callable, or not hashable.
      ValueError: it fails on an (L, 6) input, or returns anything but (6,) floating.
    """
    if not callable(predictor):
        raise TypeError(f"predictor must be a function (L, 6) -> (6,), got {type(predictor).__name__}")
    try:
        hash(as_predictor(predictor).apply)
    except TypeError:
        raise TypeError(
            f"predictor must be hashable (a plain function is a static argument of the jitted rollout; "
            f"a rals_jax.estimate.anticipation.Predictor needs a hashable apply), got {type(predictor).__name__}"
        ) from None
    L = static.memory
    obs = jax.ShapeDtypeStruct((L, 6), working_dtype() if dtype is None else dtype)
    try:
        out = jax.eval_shape(predictor, obs)
    except Exception as e:  # any failure: report it as the predictor's, with the input it got
        raise ValueError(
            f"the predictor fails on one ({L}, 6) {obs.dtype} input (the first L = memory = {L} noisy throw "
            f"samples [p m, v m/s]); check that it was made for memory L = {L}: {type(e).__name__}: {e}"
        ) from e
    ok = isinstance(out, jax.ShapeDtypeStruct) and out.shape == (6,) and jnp.issubdtype(out.dtype, jnp.floating)
    if not ok:
        got = jax.tree_util.tree_map(lambda a: f"{a.dtype}{list(a.shape)}", out)
        raise ValueError(
            f"the predictor must return one (6,) floating array (release state [p m, v m/s]) "
            f"for a ({L}, 6) input, got {got}"
        )


def check_release_states(est, index=None) -> None:
    """Refuse predicted release states that are not all finite (the predictor's output, n launches).

    Args:
      est: (..., n, 6) release states, m and m/s.
      index: (n,) stable launch indices, named in the message.

    Raises:
      ValueError: some state is NaN or infinite.
    """
    est = np.asarray(est)
    bad = ~np.all(np.isfinite(est), axis=-1)
    if bad.any():
        first = np.argwhere(bad)[0][-1]
        name = int(np.asarray(index)[first]) if index is not None else int(first)
        raise ValueError(
            f"the predictor predicted a non-finite release state (NaN or inf) for {int(bad.sum())} of "
            f"{bad.size} launches (first: launch index {name}); its outcome would be meaningless"
        )


def check_launches(launches: Launches) -> None:
    """Types, shapes, dtypes and finiteness of a :class:`Launches` (simulate's and evaluate_grid's)."""
    if not isinstance(launches, Launches):
        raise TypeError(f"launches must be a rals_jax.Launches (from sample_launches), got {type(launches).__name__}")
    for name in ("p0", "v0", "tof", "t_ground", "index"):
        a = getattr(launches, name)
        if not (hasattr(a, "shape") and hasattr(a, "dtype")):
            raise TypeError(f"launches.{name} must be an array, got {type(a).__name__}")
    if len(launches.index.shape) != 1:
        raise ValueError(f"launches.index must have shape (n,), got {tuple(launches.index.shape)}")
    n = launches.index.shape[0]
    if n == 0:
        raise ValueError("launches is empty")
    shapes = {"p0": (n, 3), "v0": (n, 3), "tof": (n,), "t_ground": (n,), "index": (n,)}
    for name, shape in shapes.items():
        got = tuple(getattr(launches, name).shape)
        if got != shape:
            raise ValueError(f"launches.{name} must have shape {shape}, got {got}")
    if not jnp.issubdtype(launches.index.dtype, jnp.integer):
        raise TypeError(f"launches.index must be integers (stable launch indices), got {launches.index.dtype}")
    for name in ("p0", "v0", "tof", "t_ground"):
        a = getattr(launches, name)
        if not jnp.issubdtype(a.dtype, jnp.floating):
            raise TypeError(f"launches.{name} must be a floating array (m, m/s, s), got {a.dtype}")
        # A NaN or inf launch would be scored as an ordinary miss.
        finite = np.isfinite(np.asarray(a))
        if not finite.all():
            first = int(np.argwhere(~finite)[0][0])
            raise ValueError(
                f"launches.{name} must be finite: {int((~finite).sum())} NaN/inf value(s), first at launch {first}"
            )
