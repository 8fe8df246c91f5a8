"""rals_jax.fileio.to_json, the one JSON sanitiser of the records and result files."""

import json
import math

import jax.numpy as jnp
import numpy as np

from rals_jax.fileio import to_json


def test_numpy_and_jax_values_become_plain_json():
    value = {
        1.5: (np.float32(0.25), np.int64(3), np.bool_(True)),
        "a": np.arange(3).reshape(1, 3),
        "j": jnp.array([1.0, 2.0]),
        "nan": np.float64("nan"),
        "s": "text",
    }
    out = to_json(value)
    assert out == {"1.5": [0.25, 3, True], "a": [[0, 1, 2]], "j": [1.0, 2.0], "nan": out["nan"], "s": "text"}
    assert math.isnan(out["nan"]) and type(out["nan"]) is float
    assert all(type(x) in (float, int, bool) for x in out["1.5"])
    assert json.loads(json.dumps({k: v for k, v in out.items() if k != "nan"})) == {
        k: v for k, v in out.items() if k != "nan"
    }


def test_key_and_drop_apply_at_every_depth():
    value = {"models": 1, 2.0: {"models": 2, 0.5: [np.int32(1)]}}
    out = to_json(value, key=lambda k: f"{k:g}" if isinstance(k, float) else k, drop=("models",))
    assert out == {"2": {"0.5": [1]}}
