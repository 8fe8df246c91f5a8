"""The chunk runner, by concern: kept so that ``rals_jax.engine.runner`` names every piece it always did.

- :mod:`rals_jax.engine.sharding`: the devices, the mesh and the one
  ``shard_map`` helper (:func:`~rals_jax.engine.sharding.shard_episodes`);
- :mod:`rals_jax.engine.kernels`: the sharded per-episode programs (a
  chunk's four, the release states, the exit times), whose traces
  :mod:`rals_jax.engine.trace_counts` counts in :data:`TRACES` from jax's
  own monitoring events;
- :mod:`rals_jax.engine.chunks`: the chunk size and the one chunk driver
  (:func:`~rals_jax.engine.chunks.drive_chunks`) behind :func:`run_chunks`
  and :func:`map_chunks`;
- :mod:`rals_jax.engine.checks`: the launches and predictor checks.

Every per-episode kernel runs in chunks of ``static.chunk`` episodes per
device, the last one padded, so no batch size compiles anything new; a
chunk's episode axis is sharded over the devices and every device runs its
shard's loop with its own early stop. An episode's outcome depends only on
(key, launch index, cell), so neither chunking nor device count change it.
"""

from __future__ import annotations

from rals_jax.engine.checks import check_launches, check_predictor, check_release_states
from rals_jax.engine.chunks import (
    MAX_AUTO_CHUNK,
    chunk_size,
    drive_chunks,
    episode_bytes,
    exit_times,
    map_chunks,
    pad_rows,
    release_states,
    run_chunks,
)
from rals_jax.engine.kernels import (
    ChunkKernel,
    release_estimates,
    sharded_core,
    sharded_exit_times,
    sharded_release,
)
from rals_jax.engine.sharding import devices_or_local, episode_sharding, shard_episodes
from rals_jax.engine.trace_counts import TRACES

__all__ = [
    "MAX_AUTO_CHUNK",
    "TRACES",
    "ChunkKernel",
    "check_launches",
    "check_predictor",
    "check_release_states",
    "chunk_size",
    "devices_or_local",
    "drive_chunks",
    "episode_bytes",
    "episode_sharding",
    "exit_times",
    "map_chunks",
    "pad_rows",
    "release_estimates",
    "release_states",
    "run_chunks",
    "shard_episodes",
    "sharded_core",
    "sharded_exit_times",
    "sharded_release",
]
