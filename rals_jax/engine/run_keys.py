"""The one key policy of a run: which key ``simulate`` and ``evaluate_grid`` draw launches, noise and calibration from.

The fold-in tags are :mod:`rals_jax.keys`'; this module is where they are
applied to a run's key, one helper per derivation, for both entry points:

========================  ===================================  ==========================================
derived key               ``evaluate_grid(grid, cfg, key)``     ``simulate(key, launches, cfg, ...)``
========================  ===================================  ==========================================
launches                  ``fold_in(key, GRID_LAUNCHES)``       none: the caller passes the launches
episodes' noise           ``fold_in(key, GRID_NOISE)``          ``key`` itself
calibration launches      ``fold_in(key, GRID_CALIBRATION)``    ``fold_in(key, GRID_CALIBRATION)``
calibration throw noise   ``fold_in(that, GRID_NOISE)``         ``fold_in(that, GRID_NOISE)``
========================  ===================================  ==========================================

Why they differ: ``simulate``'s key is documented as *the noise key* (the
same key and launches give every method the same draws), so it is used as
it is; a grid draws its own launches and so needs two children of one key.
Hence a grid cell equals ``simulate(fold_in(key, GRID_NOISE), launches, ...)``
on the grid's launches (tests/sim/test_user_method.py). The calibration
launches of a fused method whose model carries no stored prior variance
(docs/model.md §11.5) come from the run's own key in both, so there that
``simulate`` call measures its prior on other calibration launches than the
grid does. Changing either column would change published results
(tests/golden/test_golden.py), so the difference is kept and documented here.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from rals_jax.keys import GRID_CALIBRATION, GRID_LAUNCHES, GRID_NOISE


class RunKeys(NamedTuple):
    """The raw key data (uint32 arrays) a run derives from its key; ``launches`` None where they are given."""

    run: np.ndarray
    launches: np.ndarray | None
    noise: np.ndarray
    calibration: np.ndarray


def fold(key_data: np.ndarray, tag: int) -> np.ndarray:
    """``key_data(fold_in(key, tag))`` of a key given as its raw data."""
    return np.asarray(jax.random.key_data(jax.random.fold_in(jax.random.wrap_key_data(jnp.asarray(key_data)), tag)))


def grid_keys(key_data: np.ndarray) -> RunKeys:
    """The keys of ``evaluate_grid`` with key ``key_data`` (the table of the module docstring)."""
    key_data = np.asarray(key_data)
    return RunKeys(
        key_data, fold(key_data, GRID_LAUNCHES), fold(key_data, GRID_NOISE), fold(key_data, GRID_CALIBRATION)
    )


def simulate_keys(key_data: np.ndarray) -> RunKeys:
    """The keys of ``simulate`` and ``trace_episodes`` with key ``key_data``: the key is the noise key."""
    key_data = np.asarray(key_data)
    return RunKeys(key_data, None, key_data, fold(key_data, GRID_CALIBRATION))


def calibration_noise(calibration_key_data: np.ndarray) -> np.ndarray:
    """The throw-noise key of the calibration launches drawn from ``calibration_key_data``."""
    return fold(calibration_key_data, GRID_NOISE)


__all__ = ["RunKeys", "calibration_noise", "fold", "grid_keys", "simulate_keys"]
