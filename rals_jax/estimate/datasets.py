"""Training data of the anticipation model (docs/model.md §6, paper §4.2).

An example is one valid launch of the *training* stream (disjoint from the
evaluation launches): the input is the first L noisy phase-A samples, laid
out as in the paper's eq. (9), all positions first, then all velocities,

    x = concat(obs[:L, :3].reshape(-1), obs[:L, 3:].reshape(-1))   (6L,)

and the target is the true release state concat(p0, v0) (6,), m and m/s.
The paper's 3000 episodes split, in launch-index order, into 1500 train /
1000 validation / 500 test.

Randomness: launches come from ``sample_launches(key, ..., TRAIN_STREAM)``;
the noise key is ``fold_in(key, DATASET_NOISE)``, so the unit noise draws depend
on (key, launch index) only and a change of SNR only rescales them.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from rals_jax.config import Config
from rals_jax.keys import DATASET_NOISE, TRAIN_STREAM
from rals_jax.world.launches import Launches, sample_launches
from rals_jax.world.sensing import noisy_throws

#: The paper's split of its 3000 episodes: train, validation, test.
PAPER_SPLITS = (1500, 1000, 500)


class Split(NamedTuple):
    """One split of a dataset.

    Attributes:
      x: (n, 6L) unscaled features: L positions (m) then L velocities (m/s).
      y: (n, 6) true release state, position (m) then velocity (m/s).
    """

    x: jnp.ndarray
    y: jnp.ndarray


class Splits(NamedTuple):
    """Train / validation / test splits (unscaled)."""

    train: Split
    val: Split
    test: Split


def features(obs: jnp.ndarray, memory: int) -> jnp.ndarray:
    """Paper eq. (9) features from observed throw samples.

    Args:
      obs: (..., T', 6) observed samples, T' >= memory; columns position xyz (m)
        then velocity xyz (m/s).
      memory: L, how many leading samples are used.

    Returns:
      (..., 6L): the L positions (sample-major, xyz inner) then the L velocities.
    """
    head = obs[..., :memory, :]
    lead = head.shape[:-2]
    return jnp.concatenate([head[..., :3].reshape(*lead, -1), head[..., 3:].reshape(*lead, -1)], axis=-1)


def release_targets(launches: Launches) -> jnp.ndarray:
    """(n, 6) true release states concat(p0, v0), m and m/s."""
    return jnp.concatenate([launches.p0, launches.v0], axis=-1)


def training_launches(key: jax.Array, n: int, config: Config) -> Launches:
    """The first ``n`` valid launches of the training stream."""
    return sample_launches(key, n, config, stream=TRAIN_STREAM)


def _check_n(n) -> None:
    if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n <= 0:
        raise ValueError(f"n must be a positive integer number of episodes, got {n!r}")


def _check_snr(snr_db) -> float:
    try:
        v = float(snr_db)
    except (TypeError, ValueError):
        raise ValueError(f"snr_db must be a number (dB), got {snr_db!r}") from None
    if not np.isfinite(v):
        raise ValueError(f"snr_db must be finite, got {snr_db!r}")
    return v


def dataset_from_launches(
    key: jax.Array, launches: Launches, config: Config, snr_db: float
) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Features and targets of given launches at one SNR.

    Args:
      key: the dataset key (the noise key is ``fold_in(key, DATASET_NOISE)``).
      launches: n launches.
      config: configuration (L = ``config.static.memory``, noise kind/mode).
      snr_db: SNR of the phase-A noise, dB.

    Returns:
      inputs (n, 6L), targets (n, 6).
    """
    obs = noisy_throws(jax.random.fold_in(key, DATASET_NOISE), launches, config, snr_db=snr_db)
    return features(obs, config.static.memory), release_targets(launches)


def make_dataset(key: jax.Array, n: int, config: Config, snr_db: float) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Anticipation dataset: n valid training-stream launches, noised at ``snr_db``.

    Args:
      key: PRNG key; launches from ``sample_launches(key, n, config, TRAIN_STREAM)``.
      n: number of episodes (the paper uses 3000).
      config: configuration (memory L, noise kind and mode).
      snr_db: phase-A SNR, dB.

    Returns:
      inputs (n, 6L): first L noisy positions (m) then velocities (m/s);
      targets (n, 6): true release position (m) and velocity (m/s).

    >>> from rals_jax.config import paper
    >>> x, y = make_dataset(jax.random.key(0), 4, paper(memory=3), 40.0)
    >>> x.shape, y.shape
    ((4, 18), (4, 6))
    """
    _check_n(n)
    snr = _check_snr(snr_db)
    return dataset_from_launches(key, training_launches(key, n, config), config, snr)


def split_dataset(inputs, targets, sizes: Sequence[int] = PAPER_SPLITS) -> Splits:
    """Split in index order into train / validation / test of the given sizes."""
    sizes = tuple(int(s) for s in sizes)
    if len(sizes) != 3 or min(sizes) < 1:
        raise ValueError(f"sizes must be three positive integers (train, val, test), got {sizes}")
    if inputs.shape[0] != sum(sizes) or targets.shape[0] != sum(sizes):
        raise ValueError(f"need {sum(sizes)} examples for splits {sizes}, got {inputs.shape[0]}")
    a, b = sizes[0], sizes[0] + sizes[1]
    return Splits(Split(inputs[:a], targets[:a]), Split(inputs[a:b], targets[a:b]), Split(inputs[b:], targets[b:]))


def make_splits(
    key: jax.Array, config: Config, snr_db: Sequence[float], sizes: Sequence[int] = PAPER_SPLITS
) -> list[Splits]:
    """Splits at several SNRs from one set of launches and one set of unit noise draws.

    The launches and the unit draws are shared by every SNR (common random
    numbers); only the noise amplitude differs.

    Returns:
      one :class:`Splits` per SNR, in the order given.
    """
    sizes = tuple(int(s) for s in sizes)
    launches = training_launches(key, sum(sizes), config)
    return [split_dataset(*dataset_from_launches(key, launches, config, _check_snr(s)), sizes) for s in snr_db]
