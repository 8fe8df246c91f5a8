"""Switch rules: which estimate drives the arm at each control instant (docs/algorithm.md, "Methods").

They live apart from :mod:`rals_jax.sim.methods` so that the stage checks
(:mod:`rals_jax.sim.stages`) can name them without a circular import;
:mod:`rals_jax.sim.methods` re-exports every name here.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax.numpy as jnp

from rals_jax.config import Params


class SwitchRule(NamedTuple):
    """Which estimate drives the arm at instant k, one episode.

    - ``select(flight, release, anticipate, k, params) -> (p, v, has)``:
      ``flight`` is the flight estimator's ``(p, v, ok)``, ``release`` the
      release estimate ``(p, v)`` (components, m and m/s), ``anticipate``
      whether the method has one; returns the estimate in use (components)
      and whether there is one (bool);
    - ``may_estimate(anticipate, k, params) -> bool``: whether an episode can
      have an estimate at instant k. It must be True whenever ``select``'s
      ``has`` can be: where it is False for the whole batch, the catch-point
      search is skipped. For a user's switch or estimator it is checked
      before a run compiles, on a noise-free flight
      (:func:`rals_jax.sim.stages.check_program`).
    - ``uses_release``: ``select`` reads ``release``. A switch that does not
      (:data:`NO_SWITCH`) needs an estimator that reads the release estimate
      as its prior (``FlightEstimator.uses_prior``) in a method that has one:
      otherwise that estimate would be ignored, and the Method is refused.
    """

    name: str
    select: Callable
    may_estimate: Callable
    uses_release: bool = True


def switch_instant(params: Params):
    """The instant of the hard switch: S, and never before two samples (least squares needs two)."""
    return jnp.maximum(params.switch_samples, 2)


def _hard_select(flight, release, anticipate, k, params: Params):
    p_ls, v_ls, ok = flight
    use_ls = ok & (k >= switch_instant(params))
    has = use_ls | anticipate
    p = tuple(jnp.where(use_ls, p_ls[i], release[0][i]) for i in range(3))
    v = tuple(jnp.where(use_ls, v_ls[i], release[1][i]) for i in range(3))
    return p, v, has


def _hard_may(anticipate, k, params: Params):
    return anticipate | (k >= switch_instant(params))


#: The paper's rule: the release estimate (if any) until S flight samples, then the flight estimate.
HARD_SWITCH = SwitchRule("hard_switch", _hard_select, _hard_may)


def _none_select(flight, release, anticipate, k, params: Params):
    return flight


def _none_may(anticipate, k, params: Params):
    # Least squares needs two samples; a filter with a prior has an estimate before any.
    return anticipate | (k >= 2)


#: No switch: the flight estimator's estimate whenever it has one; it carries the release estimate
#: itself as its prior (the fused estimator, docs/model.md §11.5).
NO_SWITCH = SwitchRule("no_switch", _none_select, _none_may, uses_release=False)

#: The package's own switch rules (tested elsewhere: not traced again on every call).
BUILTIN_SWITCHES = (HARD_SWITCH, NO_SWITCH)

__all__ = ["BUILTIN_SWITCHES", "HARD_SWITCH", "NO_SWITCH", "SwitchRule", "switch_instant"]
