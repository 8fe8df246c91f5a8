"""The package uses flax's struct, linen and serialization only, never its checkpointing stack.

flax's own requirements install orbax-checkpoint, tensorstore and a cloud
storage client (about 220 MB, see the README's "What the install costs");
nothing in rals_jax may start depending on them by accident.
"""

from __future__ import annotations

import importlib
import pkgutil
import subprocess
import sys

import rals_jax

HEAVY = ("orbax", "tensorstore", "gcsfs", "google.cloud", "grpc", "aiohttp")


def test_no_module_imports_the_checkpoint_stack():
    mods = sorted(m.name for m in pkgutil.walk_packages(rals_jax.__path__, "rals_jax."))
    code = "import sys\n" + "".join(f"import {m}\n" for m in mods)
    code += f"bad = sorted(m for m in sys.modules if m.startswith({HEAVY!r}))\nprint(bad)\n"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.strip() == "[]", f"rals_jax pulls in {res.stdout.strip()}"


def test_every_module_imports():
    for m in pkgutil.walk_packages(rals_jax.__path__, "rals_jax."):
        importlib.import_module(m.name)
