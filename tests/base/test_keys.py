"""The PRNG fold-in tags live in rals_jax.keys, and siblings under one parent key differ."""

from __future__ import annotations

import pathlib
import re

from rals_jax import keys

PKG = pathlib.Path(__file__).resolve().parents[2] / "rals_jax"


def test_sibling_tags_differ():
    # Tags folded into the same parent key must differ, or two streams would coincide.
    for siblings in (
        (keys.GRID_LAUNCHES, keys.GRID_NOISE, keys.SWEEP_TRAINING),  # the user's key
        (keys.EVAL_STREAM, keys.TRAIN_STREAM, keys.DATASET_NOISE, keys.TRAINING_INIT),  # a training key
        (keys.PHASE_A, keys.PHASE_B),  # a launch's noise key
    ):
        assert len(set(siblings)) == len(siblings), siblings
        assert all(isinstance(t, int) and t >= 0 for t in siblings)


def test_no_module_defines_its_own_tag_or_folds_a_literal():
    tag_def = re.compile(r"^[A-Z][A-Z0-9_]*(TAG|STREAM|PHASE_[AB])\b[^=\n]*=", re.M)
    literal_fold = re.compile(r"fold_in\([^()]*,\s*-?\d+\s*\)")
    bad = []
    for path in sorted(PKG.rglob("*.py")):
        if path.name == "keys.py":
            continue
        text = path.read_text(encoding="utf-8")
        bad += [f"{path.name}: defines {m.group(0)!r}" for m in tag_def.finditer(text)]
        bad += [f"{path.name}: {m.group(0)!r}" for m in literal_fold.finditer(text)]
    assert not bad, bad


def test_the_checks_can_fail():
    tag_def = re.compile(r"^[A-Z][A-Z0-9_]*(TAG|STREAM|PHASE_[AB])\b[^=\n]*=", re.M)
    assert tag_def.search("NOISE_TAG = 7\n") and tag_def.search("LAUNCH_TAG, NOISE_TAG = 0, 1\n")
    assert re.search(r"fold_in\([^()]*,\s*-?\d+\s*\)", "jax.random.fold_in(key, 3)")
