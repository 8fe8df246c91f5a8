"""Outcomes do not depend on the device count (docs/model.md §10): chunks spread over 2 host devices."""

import json
import os
import subprocess
import sys

import jax
import numpy as np

import rals_jax

SCRIPT = """
import json, jax, numpy as np, rals_jax
assert jax.device_count() == 2, jax.devices()
cfg = rals_jax.paper(chunk=128)
la = rals_jax.sample_launches(jax.random.key(21), 600, cfg)
out = rals_jax.simulate(jax.random.key(22), la, cfg, "oracle")
keys = ("caught", "cause", "catch_step", "min_distance_m")
print(json.dumps({k: np.asarray(getattr(out, k)).tolist() for k in keys}))
"""


def test_two_devices_give_the_same_outcomes():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu")
    res = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    two = json.loads(res.stdout.strip().splitlines()[-1])
    cfg = rals_jax.paper(chunk=128)
    la = rals_jax.sample_launches(jax.random.key(21), 600, cfg)
    one = rals_jax.simulate(jax.random.key(22), la, cfg, "oracle")
    for name in ("caught", "cause", "catch_step"):
        np.testing.assert_array_equal(np.asarray(getattr(one, name)), np.asarray(two[name]), err_msg=name)
    np.testing.assert_allclose(np.asarray(one.min_distance_m), np.asarray(two["min_distance_m"]), atol=1e-5)
