"""Sharding an episode axis over devices: the device list, the mesh, and the one ``shard_map`` helper.

Every per-episode kernel of the package (:mod:`rals_jax.engine.kernels`)
is built with :func:`shard_episodes`: a one-axis ``Mesh`` named "ep" over
the devices, each argument either split along its leading episode axis
("e") or replicated ("r"), every device running its shard with nothing
communicated. An episode's outcome depends only on (key, launch index,
cell), so the device count changes no result.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

#: The episode axis's name in every mesh.
EPISODE_AXIS = "ep"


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


def episode_sharding(devices: tuple) -> NamedSharding:
    """The sharding of a per-episode array: its leading axis split over ``devices``."""
    return NamedSharding(Mesh(np.asarray(devices), (EPISODE_AXIS,)), P(EPISODE_AXIS))


def shard_episodes(fn: Callable, devices: tuple, in_specs: str, out_tuple: bool = False, fix_out: bool = True):
    """``fn`` jitted with its episode axis sharded over ``devices``: the one ``shard_map`` of the package.

    Args:
      fn: the per-shard program (it sees each device's rows of the "e" arguments).
      devices: the devices (a tuple: part of the callers' cache keys).
      in_specs: one letter per argument, "e" (split along the leading
        episode axis) or "r" (replicated), e.g. ``"reer"``.
      out_tuple: ``fn`` returns a tuple of one per-episode array (the
        chunk drivers' convention for single outputs) rather than a pytree.
      fix_out: pin the jitted outputs to the episode sharding
        (``out_shardings``), so abstract outputs carry it
        (:meth:`rals_jax.engine.kernels.ChunkKernel.compile` relies on it).

    Returns:
      the jitted function; every output is split along its episode axis.
    """
    mesh = Mesh(np.asarray(devices), (EPISODE_AXIS,))
    ep, rep = P(EPISODE_AXIS), P()
    specs = tuple({"e": ep, "r": rep}[c] for c in in_specs)
    sharded = jax.shard_map(fn, mesh=mesh, in_specs=specs, out_specs=(ep,) if out_tuple else ep, check_vma=False)
    return jax.jit(sharded, out_shardings=NamedSharding(mesh, ep)) if fix_out else jax.jit(sharded)


def episode_sharded(devices: tuple) -> Callable:
    """``fn(tree of ShapeDtypeStruct) -> the same with the episode axis sharded over devices``."""
    sharding = episode_sharding(devices)
    return lambda tree: jax.tree.map(lambda a: jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=sharding), tree)


__all__ = ["EPISODE_AXIS", "devices_or_local", "episode_sharded", "episode_sharding", "shard_episodes"]
