"""Every PRNG fold-in tag of the package, in one place.

Per-episode randomness is always derived with ``jax.random.fold_in`` on
stable indices (a launch index, an attempt number, a seed index), never on
a batch position, so a result never depends on batch size, chunking or
device count. The tags below are the constants folded in on the way; each
is documented once, here, and every module takes it from here. The key
tree, each arrow one ``fold_in``:

Launches (:func:`rals_jax.sample_launches`)::

    key -> stream (EVAL_STREAM | TRAIN_STREAM) -> launch index i -> attempt a
    launch i = the first valid attempt a = 0, 1, 2, ...

Observation noise (:func:`rals_jax.world.sensing.unit_noise`)::

    noise key -> launch index i -> PHASE_A: (T, 6) throw draws
                                -> PHASE_B: (H, 3) flight draws

Grid (:func:`rals_jax.evaluate_grid`; a seed s means ``key = jax.random.key(s)``)::

    key -> GRID_LAUNCHES: the launches' key (evaluation stream)
        -> GRID_NOISE: the episodes' noise key (the same in every cell)
        -> GRID_CALIBRATION: the fused estimator's calibration launches
           and their throw noise (docs/model.md §11.5)

A launch's frame-drop draws (docs/model.md §11.3) are PHASE_DROPS and its
throw's swing draws (§11.9) PHASE_THROW under its noise key, beside PHASE_A
and PHASE_B.

Sweep files (``rals-jax sweep``) train their models with ``fold_in(key(seed),
SWEEP_TRAINING)``. Training (:func:`rals_jax.train_models`)::

    key -> the dataset: launches from the TRAIN_STREAM of ``key`` itself,
           noise from DATASET_NOISE
        -> TRAINING_INIT -> seed index -> head index: initial weights
           (-> hidden unit j inside :func:`rals_jax.estimate.anticipation.init_mlp`)

Two tags only need to differ from their siblings on the same parent key:
GRID_LAUNCHES / GRID_NOISE / SWEEP_TRAINING / GRID_CALIBRATION share the user's key (0, 1, 2, 3),
and the training key is folded with the launch streams (0, 1), DATASET_NOISE
(7) and TRAINING_INIT (11). Changing any value changes every result that
depends on it: the golden-outcome test (tests/golden/test_golden.py) would fail.
"""

from __future__ import annotations

#: Launch stream of the evaluation launches (grids, ``simulate`` examples, Fig. 4).
EVAL_STREAM = 0
#: Launch stream of the training datasets: disjoint from the evaluation launches.
TRAIN_STREAM = 1

#: Under a launch's noise key: the throw (phase A) draws, (T, 6) position and velocity.
PHASE_A = 0
#: Under a launch's noise key: the flight (phase B) draws, (H, 3) position.
PHASE_B = 1
#: Phase of the (H,) frame-drop draws of a launch (docs/model.md §11.3).
PHASE_DROPS = 2
#: Phase of the (5,) swing draws of a launch's throw (docs/model.md §11.9).
PHASE_THROW = 3

#: Under a grid's key: the key of its launches (drawn from the evaluation stream).
GRID_LAUNCHES = 0
#: Under a grid's key: the noise key shared by every cell (paired comparison).
GRID_NOISE = 1
#: Under a sweep's ``key(seed)``: the key its models are trained with.
SWEEP_TRAINING = 2
#: Under a grid's key: the key of the fused estimator's calibration launches and their noise.
GRID_CALIBRATION = 3

#: Under a training key: the noise key of the dataset's throws.
DATASET_NOISE = 7
#: Under a training key: the initial-weight keys (then seed index, then head).
TRAINING_INIT = 11

__all__ = [
    "DATASET_NOISE",
    "EVAL_STREAM",
    "GRID_CALIBRATION",
    "GRID_LAUNCHES",
    "GRID_NOISE",
    "PHASE_A",
    "PHASE_B",
    "PHASE_DROPS",
    "PHASE_THROW",
    "SWEEP_TRAINING",
    "TRAINING_INIT",
    "TRAIN_STREAM",
]
