"""The private behaviour rals_jax relies on, each checked with a message that names the version that broke it.

Two things are pinned on purpose:

* ``optax._src.linesearch``: the "flat" L-BFGS loop of
  rals_jax/estimate/training.py drives optax's zoom linesearch one
  evaluation at a time through its private init / step / cond functions
  (pyproject.toml pins the tested optax series);
* ``jax.random``'s float32 bits: rals_jax/prng.py rewrites
  ``jax.random.bits`` / ``uniform`` / ``normal`` as fusable elementwise ops
  that must return the same bits (the launches and noise draws, and so every
  golden outcome, depend on them).

When an upgrade changes either, these tests say which package, which
version, and what to do, instead of a shape error deep in a training loop
or a golden test that fails for no visible reason.
"""

from __future__ import annotations

import importlib.metadata
import inspect

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from rals_jax import prng
from rals_jax.estimate import training

#: The versions these pins were last checked against.
TESTED = {"optax": "0.2.9", "jax": "0.10.2"}


def _broke(package: str, what: str, fix: str) -> str:
    return f"{package} {importlib.metadata.version(package)} (pinned code tested with {TESTED[package]}): {what}; {fix}"


def test_optax_zoom_linesearch_is_what_the_flat_loop_drives():
    fix = 'pin optax to the tested series in pyproject.toml, or train with loop="nested" and update training.py'
    assert training._linesearch is not None, _broke("optax", "optax._src.linesearch cannot be imported", fix)
    zoom = getattr(training._linesearch, "zoom_linesearch", None)
    assert callable(zoom), _broke("optax", "optax._src.linesearch.zoom_linesearch is gone", fix)
    parts = zoom(**training._ZOOM)
    assert isinstance(parts, tuple) and len(parts) == 3 and all(map(callable, parts)), _broke(
        "optax", f"zoom_linesearch(...) returns {type(parts).__name__}, not (init, step, cond)", fix
    )
    init, step, cond = parts
    names = set(inspect.signature(init).parameters)
    assert {"value", "grad", "initial_guess_strategy"} <= names, _broke(
        "optax", f"the linesearch's init takes {sorted(names)}", fix
    )
    # One linesearch on f(x) = |x|^2 / 2 from x = 1 along -grad: the state the loop reads has its fields.
    params = {"x": jnp.ones(3)}
    value, grad = 1.5, {"x": jnp.ones(3)}
    state = init(optax.tree.scale(-1.0, grad), params, value=value, grad=grad, initial_guess_strategy="one")
    for field in ("stepsize", "updates"):
        assert hasattr(state, field), _broke("optax", f"the linesearch state has no '{field}'", fix)
    for field in ("value", "grad"):
        try:
            optax.tree.get(state, field)
        except (KeyError, ValueError) as e:
            raise AssertionError(_broke("optax", f"optax.tree.get(state, {field!r}) fails: {e}", fix)) from None
    assert bool(np.asarray(cond(state))) in (True, False)


@pytest.mark.parametrize("seed", [0, 7, 2**31 + 5])
def test_prng_reproduces_jax_random_bit_for_bit(seed):
    fix = "rals_jax/prng.py reproduces jax.random's threefry bits and float32 transforms: update it, or pin jax"
    key = jax.random.key(seed)
    shape = (64,)
    for name, ours, theirs in (
        ("bits", prng.bits32(key, shape), jax.random.bits(key, shape, jnp.uint32)),
        ("uniform", prng.uniform(key, shape), jax.random.uniform(key, shape, jnp.float32)),
        ("normal", prng.normal(key, shape), jax.random.normal(key, shape, jnp.float32)),
    ):
        same = np.array_equal(np.asarray(ours), np.asarray(theirs))
        assert same, _broke("jax", f"jax.random.{name} no longer equals rals_jax.prng.{name} bit for bit", fix)
