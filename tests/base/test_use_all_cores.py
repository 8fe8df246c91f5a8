"""rals_jax.use_all_cores: one CPU device per core on request, nothing on import."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

import rals_jax

SCRIPT = textwrap.dedent(
    """
    import jax
    before = jax.config.jax_num_cpu_devices
    import rals_jax
    from rals_jax.devices import backend_started
    assert jax.config.jax_num_cpu_devices == before, "importing rals_jax changed the CPU device count"
    assert not backend_started(), "importing rals_jax started the JAX backend"
    assert rals_jax.use_all_cores(3) == 3
    assert len(jax.devices()) == 3, jax.devices()
    assert rals_jax.use_all_cores(3) == 3  # the same count again is fine
    try:
        rals_jax.use_all_cores(1)
    except RuntimeError as err:
        assert "already running with 3 CPU device(s)" in str(err), err
    else:
        raise AssertionError("use_all_cores(1) after the backend started must refuse")
    print("ok")
    """
)


def test_use_all_cores_in_a_fresh_interpreter():
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    res = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env, timeout=300)
    assert res.returncode == 0 and res.stdout.strip().endswith("ok"), res.stderr[-2000:]


@pytest.mark.parametrize("bad, exc", [(0, ValueError), (-2, ValueError), (2.0, TypeError), (True, TypeError)])
def test_bad_device_counts_are_refused(bad, exc):
    with pytest.raises(exc, match="n must"):
        rals_jax.use_all_cores(bad)


def test_available_cores_is_positive():
    assert rals_jax.available_cores() >= 1
