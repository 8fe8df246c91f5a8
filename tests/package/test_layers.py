"""The package's layer order and module boundaries, read from the source (every import, lazy ones too).

Layers, lowest first (a module may import its own layer and those below):

    base         config, registry, keys, prng, ballistics, fileio, devices, distributed, version,
                 testing (the numpy reference)
    robot        kinematics, control, catch rules
    world        launches, throws, the ball's flight, the camera
    estimate     least squares, anticipation nets, datasets, training, model files
    sim          methods (compositions of stages), outcome schema, the step
    engine       chunk runner, grid axes, grid, store, results, simulate
    experiments  sweep files, reproduce, claims, studies, figures
    bench        benchmarks
    cli          the command line

(robot is below world because a launch is valid when the robot can reach it.)
No module imports another module's private names, and no submodule imports
the top-level package (which imports everything).
"""

from __future__ import annotations

import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2] / "rals_jax"
LAYERS = (
    ("config", "registry", "keys", "prng", "ballistics", "fileio", "devices", "distributed", "version", "testing"),
    ("robot",),
    ("world",),
    ("estimate",),
    ("sim",),
    ("engine",),
    ("experiments",),
    ("bench",),
    ("cli",),
)
RANK = {name: i for i, names in enumerate(LAYERS) for name in names}


def _modules():
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT.parent).with_suffix("")
        parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
        yield ".".join(parts), path


def _imports(path: pathlib.Path):
    """(imported module, imported names) of every import statement, at any depth."""
    tree = ast.parse(path.read_text(), str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, ()
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module, tuple(a.name for a in node.names)


def _is_module(module: str) -> bool:
    """``module`` (dotted) is a file or package of the source tree."""
    path = ROOT.parent / module.replace(".", "/")
    return path.with_suffix(".py").exists() or (path / "__init__.py").exists()


def _layer(module: str) -> int | None:
    parts = module.split(".")
    if parts[0] != "rals_jax" or len(parts) < 2:
        return None
    return RANK[parts[1]]


def test_every_module_has_a_layer():
    for mod, _ in _modules():
        if mod != "rals_jax":
            assert mod.split(".")[1] in RANK, f"{mod} is in no layer of tests/package/test_layers.py"


@pytest.mark.parametrize("mod, path", list(_modules()), ids=lambda x: str(x) if isinstance(x, str) else "")
def test_imports_go_down_the_layers_and_skip_private_names(mod, path):
    if mod == "rals_jax":
        return  # the package's public face imports everything
    mine = _layer(mod)
    for target, names in _imports(path):
        if not target.startswith("rals_jax"):
            continue
        if target == "rals_jax" and names and all(_is_module(f"rals_jax.{n}") for n in names):
            # ``from rals_jax import registry`` imports that module, as ``import rals_jax.registry`` would.
            full = [f"rals_jax.{n}" for n in names]
        else:
            assert target != "rals_jax" or mod.startswith("rals_jax.cli"), (
                f"{mod} imports the top-level package rals_jax (it imports every layer); import the module it needs"
            )
            if target == "rals_jax":
                continue
            # ``from rals_jax.world import sensing``: the imported name may be the module itself.
            full = [f"{target}.{n}" if _is_module(f"{target}.{n}") else target for n in names] or [target]
        for t in full:
            theirs = _layer(t)
            assert theirs is not None and theirs <= mine, (
                f"{mod} (layer {LAYERS[mine][0]}) imports {t} (layer {LAYERS[theirs][0]}), a higher layer"
            )
        if target != mod:
            private = [n for n in names if n.startswith("_") and not n.startswith("__")]
            assert not private, f"{mod} imports private name(s) {private} of {target}"


def test_no_private_attribute_of_another_module_is_used():
    """``module._name`` of an imported rals_jax module (e.g. ``R._step``) is refused too."""
    for mod, path in _modules():
        tree = ast.parse(path.read_text())
        aliases = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("rals_jax"):
                for a in node.names:
                    aliases[a.asname or a.name] = f"{node.module}.{a.name}"
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.startswith("rals_jax") and a.asname:
                        aliases[a.asname] = a.name
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Attribute)
                and isinstance(node.value, ast.Name)
                and node.value.id in aliases
                and node.attr.startswith("_")
                and not node.attr.startswith("__")
            ):
                raise AssertionError(f"{mod} uses {aliases[node.value.id]}.{node.attr}, a private name")


def test_the_numpy_reference_is_not_used_at_run_time():
    """Only the benchmark (which times it against JAX) may import rals_jax.testing."""
    for mod, path in _modules():
        if mod.startswith(("rals_jax.testing", "rals_jax.bench")):
            continue
        for target, _ in _imports(path):
            assert not target.startswith("rals_jax.testing"), f"{mod} imports the numpy reference"
