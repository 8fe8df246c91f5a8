"""How often each sharded kernel has been traced, read from jax's own monitoring events.

The compile-count tests assert that a new batch size, another model of
the same architecture or a new value of a traced parameter traces no
kernel again. The kernels themselves do not count: each is named
``rals_kernel_<key>`` (:mod:`rals_jax.engine.kernels`), and a listener on
jax's ``jaxpr_trace_duration`` event (emitted once per trace of a jitted
function, with its name; never for a call that hits the cache) counts the
traces per key in :data:`TRACES`.
"""

from __future__ import annotations

import collections

import jax

#: The prefix of every kernel function's name; the rest is its key in :data:`TRACES`.
KERNEL_PREFIX = "rals_kernel_"
#: jax's monitoring event for one trace of a jitted function to a jaxpr.
TRACE_EVENT = "/jax/core/compile/jaxpr_trace_duration"

#: {kernel key: traces} ("draws", "episodes", "grid", "finish", "exit", "release").
TRACES: collections.Counter = collections.Counter()


def _count(event: str, duration: float, **kw) -> None:
    name = str(kw.get("fun_name", ""))
    if event == TRACE_EVENT and name.startswith(KERNEL_PREFIX):
        TRACES[name[len(KERNEL_PREFIX) :]] += 1


jax.monitoring.register_event_duration_secs_listener(_count)

__all__ = ["KERNEL_PREFIX", "TRACES", "TRACE_EVENT"]
