import os
import shutil
import tempfile
from types import SimpleNamespace

import jax
import pytest

# Silent broadcasting hides shape bugs: make rank promotion an error in tests.
jax.config.update("jax_numpy_rank_promotion", "raise")

#: Compiling is most of the suite's time on CPU. A persistent XLA compilation
#: cache lets one compile serve this process, the subprocesses (reproduce,
#: device counts, resume) and the notebook kernels: they inherit it through
#: the environment. It lives in pytest's cache directory, so a second run in
#: the same checkout starts warm (a clean clone, as in CI, starts cold); with
#: the cache provider off (-p no:cacheprovider) it is a temporary directory of
#: this session. A JAX_COMPILATION_CACHE_DIR already set (e.g. to "" or to a
#: shared directory) is left as it is. The key is the compiled program, the
#: XLA flags, the device set and the jax version, so a hit is the same program.
#: Programs that compile in under 0.3 s (thousands of small eager ops) are not
#: written: writing them cost more than compiling them again (measured: 7 %
#: of the time of the kinematics, control and noise test files).
CACHE_ENV = {
    "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0.3",
    "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": "0",
}


def pytest_addoption(parser):
    parser.addoption("--runslow", action="store_true", default=False, help="run the slow, full-size checks")


_SESSION_CACHE = []  # a temporary cache directory this process made (removed at the end)


def _cache_dir(config) -> str:
    cache = getattr(config, "cache", None)
    if cache is not None:
        return str(cache.mkdir("jax-compilation-cache"))
    _SESSION_CACHE.append(tempfile.mkdtemp(prefix="rals-jax-compilation-cache-"))
    return _SESSION_CACHE[-1]


def pytest_configure(config):
    if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
        os.environ["JAX_COMPILATION_CACHE_DIR"] = _cache_dir(config)
    for name, value in CACHE_ENV.items():
        os.environ.setdefault(name, value)
    # jax was imported above, before these were set: tell this process too.
    if os.environ["JAX_COMPILATION_CACHE_DIR"]:
        jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
        jax.config.update(
            "jax_persistent_cache_min_compile_time_secs",
            float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]),
        )
        jax.config.update(
            "jax_persistent_cache_min_entry_size_bytes", int(os.environ["JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES"])
        )


def pytest_unconfigure(config):
    for path in _SESSION_CACHE:
        shutil.rmtree(path, ignore_errors=True)


#: The files that cost the most (compiles, trainings), run first: pytest-xdist hands files to its workers in
#: collection order (--dist loadfile), so a costly file left to the end keeps one worker busy while the other idles.
HEAVY_FIRST = (
    "engine/test_grid.py",
    "world/test_throw_variability.py",
    "world/test_world_models.py",
    "estimate/test_anticipation.py",
    "sim/test_rollout.py",
    "base/test_prng.py",
    "engine/test_named_axes.py",
    "robot/test_kinematics.py",
    "robot/test_time_aware.py",
    "reference/test_rollout_vs_numpy_reference.py",
    "world/test_launches.py",
    "robot/test_ceiling.py",
    "estimate/test_prior_variance.py",
)


def _heavy_rank(item) -> int:
    path = item.nodeid.split("::")[0].removeprefix("tests/")
    return HEAVY_FIRST.index(path) if path in HEAVY_FIRST else len(HEAVY_FIRST)


def pytest_collection_modifyitems(config, items):
    items.sort(key=_heavy_rank)  # stable: the order within a file, and of the other files, is kept
    if config.getoption("--runslow"):
        return
    skip = pytest.mark.skip(reason="slow: run with --runslow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(scope="session")
def two_snr_models():
    """Tiny Model 2 nets (H = 4, two seeds, 25 L-BFGS iterations) at 30 and 40 dB, and how they were trained.

    Quality is irrelevant: the files that need *some* trained models share
    this one training (built once per worker; its programs compile once for
    all of them through the compilation cache). Two seeds, so that Model 2's
    heads may pick different restarts. Attributes: ``trained``, and the
    ``key``, ``snr_db`` and ``sizes`` it was trained with.
    """
    import rals_jax

    spec = SimpleNamespace(key=jax.random.key(11), snr_db=[30.0, 40.0], sizes=(120, 80, 40))
    spec.trained = rals_jax.train_models(
        spec.key, rals_jax.paper(), snr_db=spec.snr_db, hidden=4, seeds=2, max_iter=25, sizes=spec.sizes
    )
    return spec
