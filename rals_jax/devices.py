"""Opting in to every CPU core: one XLA host device per core.

XLA's CPU backend parallelises one small fusion poorly across cores; the
chunk runner shards each chunk's episodes over ``jax.local_devices()``, so
separate host devices running separate shards use every core (the gain is
in docs/performance.md). The library never does
this on import (it changes process-wide JAX state); the command line, the
README snippets and the notebooks call :func:`use_all_cores` first.
"""

from __future__ import annotations

import os

__all__ = ["MAX_DEVICES", "available_cores", "backend_started", "use_all_cores"]

#: The most CPU devices :func:`use_all_cores` gives XLA (far above any machine's core count).
MAX_DEVICES = 65_536


def available_cores() -> int:
    """CPU cores this process may run on (its affinity mask where the OS has one)."""
    if hasattr(os, "sched_getaffinity"):
        return max(len(os.sched_getaffinity(0)), 1)
    return max(os.cpu_count() or 1, 1)


def backend_started() -> bool:
    """Whether JAX has started its backends (after which the CPU device count is fixed)."""
    # jax keeps this in a private module; the public alternative (calling
    # jax.devices()) would initialise the backend, which is what we test for.
    try:
        from jax._src import xla_bridge
    except ImportError:  # pragma: no cover - future jax without the module
        return False
    return bool(xla_bridge.backends_are_initialized())


def use_all_cores(n: int | None = None) -> int:
    """Give XLA's CPU backend ``n`` host devices (default: one per core).

    Call it right after ``import jax``, before any JAX computation: the
    device count is fixed when the backend starts. It only affects the CPU
    platform (on a GPU or TPU machine the accelerator's devices are used as
    they are). Outcomes never depend on the device count (tested).

    Args:
      n: number of CPU devices, 1 .. :data:`MAX_DEVICES`; default :func:`available_cores`.

    Returns:
      The number of CPU devices JAX will use.

    Raises:
      TypeError: ``n`` is not an integer.
      ValueError: ``n`` outside [1, MAX_DEVICES].
      RuntimeError: JAX's backend already started with another CPU device
        count (restart the interpreter and call this first).
    """
    import jax

    if n is None:
        n = available_cores()
    from rals_jax.config import check_int

    n = check_int("n", n, 1, MAX_DEVICES, "CPU devices")
    if backend_started():
        have = len(jax.devices("cpu"))
        if have == n:
            return n
        raise RuntimeError(
            f"use_all_cores({n}): JAX's backend is already running with {have} CPU device(s); "
            "call rals_jax.use_all_cores() right after `import jax`, before any JAX computation "
            "(or set XLA_FLAGS=--xla_force_host_platform_device_count=N before starting Python)"
        )
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" in flags:
        # An explicit XLA flag wins over this call, as it always has for the CLI.
        for part in flags.split():
            if part.startswith("--xla_force_host_platform_device_count="):
                return int(part.split("=", 1)[1])
    jax.config.update("jax_num_cpu_devices", n)
    return n
