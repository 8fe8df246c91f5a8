"""Outcomes do not depend on the device count (docs/model.md §10): chunks spread over 2 host devices.

One interpreter started with 2 host devices runs every 2-device check
(``simulate`` and ``evaluate_grid``; the device count is fixed when JAX
starts, so this needs a fresh process, and starting one and compiling the
rollout in it is most of the cost); this process, with one device, recomputes
the same outcomes and compares. About 20 s on 2 cores, so it runs with
``--runslow`` (``.ci/run`` runs that tier after the default one); by default
tests/sim/test_rollout.py and tests/engine/test_grid.py check that chunking and the
batch size change nothing.
"""

import json
import os
import subprocess
import sys

import jax
import numpy as np
import pytest

import rals_jax
from rals_jax.engine.grid import Grid, evaluate_grid

#: Every check here needs the 2-device interpreter (about 20 s): the whole file runs with --runslow.
pytestmark = pytest.mark.slow

SCRIPT = """
import json, jax, numpy as np, rals_jax
from rals_jax.engine.grid import Grid, evaluate_grid
assert jax.device_count() == 2, jax.devices()
result = {}
# simulate: 600 launches in chunks of 128 spread over both devices.
cfg = rals_jax.paper(chunk=128)
la = rals_jax.sample_launches(jax.random.key(21), 600, cfg)
out = rals_jax.simulate(jax.random.key(22), la, cfg, "oracle")
keys = ("caught", "cause", "catch_step", "min_distance_m")
result["simulate"] = {k: np.asarray(getattr(out, k)).tolist() for k in keys}
# evaluate_grid: both devices, then only the first.
grid = Grid(method=("classical", "oracle"), snr_db=(30.0, 45.0), vmax_deg_s=(100.0, 150.0), switch_samples=(8, 20),
            n_launches=150)
cfg = rals_jax.paper(chunk=64)
two = evaluate_grid(grid, cfg, 9)
one = evaluate_grid(grid, cfg, 9, devices=jax.local_devices()[:1])
result["grid"] = {f"{n}_{v}": d[v].values.tolist() for n, d in (("one", one), ("two", two))
                  for v in ("caught", "cause", "catch_step", "min_distance_m")}
print(json.dumps(result))
"""


@pytest.fixture(scope="module")
def two_devices():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu")
    res = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    return json.loads(res.stdout.strip().splitlines()[-1])


def test_two_devices_give_the_same_outcomes(two_devices):
    two = two_devices["simulate"]
    cfg = rals_jax.paper(chunk=128)
    la = rals_jax.sample_launches(jax.random.key(21), 600, cfg)
    one = rals_jax.simulate(jax.random.key(22), la, cfg, "oracle")
    for name in ("caught", "cause", "catch_step"):
        np.testing.assert_array_equal(np.asarray(getattr(one, name)), np.asarray(two[name]), err_msg=name)
    np.testing.assert_allclose(np.asarray(one.min_distance_m), np.asarray(two["min_distance_m"]), atol=1e-5)


def test_two_devices_give_the_same_grid(two_devices):
    r = two_devices["grid"]
    for v in ("caught", "cause", "catch_step"):
        np.testing.assert_array_equal(r[f"one_{v}"], r[f"two_{v}"], err_msg=v)
    np.testing.assert_allclose(r["one_min_distance_m"], r["two_min_distance_m"], atol=1e-5)
    # And both agree with this process (one device, default chunking).
    grid = Grid(method=("classical", "oracle"), snr_db=(30.0, 45.0), vmax_deg_s=(100.0, 150.0), switch_samples=(8, 20))
    here = evaluate_grid(Grid(**{**grid.to_dict(), "n_launches": 150}), rals_jax.paper(), 9)
    np.testing.assert_array_equal(here["caught"].values, np.asarray(r["two_caught"]))
