"""The paper pipeline (rals_jax.experiments) is a layer on top: the core needs neither it nor matplotlib.

Read from the source (every import, lazy ones too) and checked at run time
with matplotlib made unimportable.
"""

from __future__ import annotations

import ast
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[2] / "rals_jax"
#: Layers above the paper pipeline (tests/package/test_layers.py: experiments < bench < cli).
ON_TOP = ("experiments", "bench", "cli")


def _imports(tree: ast.AST):
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module


def _submodules():
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT)
        if rel.parts[0] in ON_TOP or rel == pathlib.Path("__init__.py"):
            continue
        yield rel, ast.parse(path.read_text(), str(path))


def test_only_the_paper_pipeline_imports_matplotlib():
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT)
        if rel.parts[0] == "experiments":
            continue
        found = [m for m in _imports(ast.parse(path.read_text())) if m.split(".")[0] == "matplotlib"]
        assert not found, f"rals_jax/{rel} imports {found}: figures belong in rals_jax.experiments"


def test_no_core_module_imports_the_paper_pipeline():
    for rel, tree in _submodules():
        found = [m for m in _imports(tree) if m.startswith("rals_jax.experiments")]
        assert not found, f"rals_jax/{rel} imports {found}, a layer above it"


def test_the_package_face_imports_the_paper_pipeline_only_lazily():
    tree = ast.parse((ROOT / "__init__.py").read_text())
    top = ast.Module(body=[n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))], type_ignores=[])
    found = [m for m in _imports(top) if m.startswith("rals_jax.experiments")]
    assert not found, f"rals_jax/__init__.py imports {found} on import"


BLOCK = """
import importlib, pkgutil, sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] == "matplotlib":
            raise ImportError("matplotlib is blocked")
sys.meta_path.insert(0, Block())
import rals_jax
for m in pkgutil.walk_packages(rals_jax.__path__, "rals_jax."):
    if m.name.split(".")[1] not in {on_top!r}:
        importlib.import_module(m.name)
print("ok")
"""


def test_the_core_imports_without_matplotlib():
    code = BLOCK.format(on_top=ON_TOP)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0 and res.stdout.strip() == "ok", res.stderr[-2000:]
