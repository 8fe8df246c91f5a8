"""Validation of what the engine is given and what a predictor returns, before or right after it runs.

Shared by :func:`rals_jax.simulate`, :func:`rals_jax.trace_episodes` and
:func:`rals_jax.evaluate_grid`: a bad launch set or predictor is refused
with a message naming it, before anything compiles, rather than as a shape
error deep in a compiled rollout or a silently meaningless outcome.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from rals_jax.config import StaticConfig
from rals_jax.estimate.anticipation import as_predictor
from rals_jax.world.launches import Launches, working_dtype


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


__all__ = ["check_launches", "check_predictor", "check_release_states"]
