"""Bad input through the configuration, simulate and evaluate_grid: a clear error, before anything compiles.

Every refusal must be a TypeError (wrong type) or ValueError (out of range)
whose message names the argument, and, for simulate and evaluate_grid,
must come before the rollout kernel is traced: the tests replace every
jitted entry point with a tripwire and check the kernel trace counter.
"""

import dataclasses
import math
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rals_jax
from rals_jax.config import (
    MAX_ATTEMPTS_X_REACH_GRID,
    MAX_CHUNK,
    MAX_CHUNK_X_HORIZON,
    Config,
    ConfigTypeError,
    StaticConfig,
    check_params,
    check_seed,
)
from rals_jax.engine import chunks as chunks_mod
from rals_jax.engine import grid as grid_mod
from rals_jax.engine import runner as rollout
from rals_jax.engine import simulate as sim_mod
from rals_jax.engine.grid import Grid, evaluate_grid

CFG = rals_jax.paper()
KEY = jax.random.key(1)
INF, NAN = math.inf, math.nan


def _launches(n: int = 4) -> rals_jax.Launches:
    """n hand-made launches (no sampler, so nothing compiles): valid shapes, dtypes, finite."""
    dtype = jnp.zeros(()).dtype
    p0 = np.tile([3.6, 0.0, 1.1], (n, 1)) + 0.01 * np.arange(n)[:, None]
    v0 = np.tile([-5.0, 0.0, 3.0], (n, 1))
    return rals_jax.Launches(
        p0=jnp.asarray(p0, dtype),
        v0=jnp.asarray(v0, dtype),
        tof=jnp.full((n,), 0.6, dtype),
        t_ground=jnp.asarray((v0[:, 2] + np.sqrt(v0[:, 2] ** 2 + 2 * 9.81 * p0[:, 2])) / 9.81, dtype),
        index=jnp.arange(n, dtype=jnp.int32),
    )


LAUNCHES = _launches()


def _nan_predictor(obs):
    return jnp.full((6,), jnp.nan, obs.dtype)


def _last_sample(obs):
    return obs[-1]


def _names_range(msg: str, field: str) -> bool:
    """The message names the field and an accepted range (an interval, a bound or the choices)."""
    return field in msg and bool(re.search(r"[\[(][^\])]*[\])]|<=|one of|finite|shape|integers|floating", msg))


@pytest.fixture
def nothing_runs(monkeypatch):
    """Every jitted entry point of simulate, trace_episodes and evaluate_grid raises if reached."""

    def trip(name):
        def fail(*a, **k):
            raise AssertionError(f"{name} was reached: the bad input was not refused up front")

        return fail

    for mod, names in (
        (sim_mod, ("_trace_jit", "make_plan")),
        # Where the chunk driver looks its kernels up (engine/chunks.py imports them from engine/kernels.py).
        (chunks_mod, ("sharded_core", "sharded_release", "sharded_exit_times")),
        (grid_mod, ("sample_launches", "release_states", "exit_times", "run_chunks")),
    ):
        for name in names:
            monkeypatch.setattr(mod, name, trip(f"{mod.__name__}.{name}"))
    before = sum(rollout.TRACES.values())
    yield
    assert sum(rollout.TRACES.values()) == before, "a kernel was traced"


@pytest.fixture
def no_rollout(monkeypatch):
    """Like nothing_runs, but the predictor alone may run (a non-finite prediction is only known then)."""

    def fail(*a, **k):
        raise AssertionError("the rollout was reached with non-finite release states")

    for mod, names in (
        (sim_mod, ("_trace_jit",)),
        (chunks_mod, ("sharded_core", "sharded_exit_times")),
        (grid_mod, ("sample_launches", "exit_times", "run_chunks")),
    ):
        for name in names:
            monkeypatch.setattr(mod, name, fail)

    def others():  # every kernel but the release-state one, which must run
        return {k: v for k, v in rollout.TRACES.items() if k != "release"}

    before = others()
    yield
    assert others() == before


# --------------------------------------------------------------------------- paper() and StaticConfig

BAD_PAPER = [
    # non-finite or out-of-range traced values
    ({"catch_radius_m": INF}, ValueError, "catch_radius_m"),
    ({"catch_radius_m": 1.5}, ValueError, "catch_radius_m"),
    ({"catch_radius_m": 0.0}, ValueError, "catch_radius_m"),
    ({"noise_pos_m": INF}, ValueError, "noise_pos_m"),
    ({"noise_vel_m_s": NAN}, ValueError, "noise_vel_m_s"),
    ({"noise_vel_m_s": -0.1}, ValueError, "noise_vel_m_s"),
    ({"hold_tol_m": INF}, ValueError, "hold_tol_m"),
    ({"snr_db": -1000.0}, ValueError, "snr_db"),
    ({"snr_db": INF}, ValueError, "snr_db"),
    ({"vmax_deg_s": 1e9}, ValueError, "vmax_deg_s"),
    ({"vmax_deg_s": 0.0}, ValueError, "vmax_deg_s"),
    ({"g": 0.0}, ValueError, "g must"),
    ({"g": INF}, ValueError, "g must"),
    ({"switch_samples": 0}, ValueError, "switch_samples"),
    ({"switch_samples": 151}, ValueError, "switch_samples"),
    # wrong types: text, None, bools as numbers, non-integer sizes
    ({"snr_db": "40"}, TypeError, "snr_db"),
    ({"snr_db": None}, TypeError, "snr_db"),
    ({"vmax_deg_s": "fast"}, TypeError, "vmax_deg_s"),
    ({"g": None}, TypeError, "g must"),
    ({"catch_radius_m": True}, TypeError, "catch_radius_m"),
    ({"noise_pos_m": [0.1]}, TypeError, "noise_pos_m"),
    ({"switch_samples": 2.5}, TypeError, "switch_samples"),
    ({"switch_samples": True}, TypeError, "switch_samples"),
    ({"switch_samples": None}, TypeError, "switch_samples"),
    ({"robot": "arm"}, TypeError, "robot"),
    ({"launch": {}}, TypeError, "launch"),
    ({"dt": True}, TypeError, "dt"),
    ({"dt": "0.01"}, TypeError, "dt"),
    ({"dt": 0.0}, ValueError, "dt"),
    ({"dt": NAN}, ValueError, "dt"),
    ({"dt": 2.0}, ValueError, "dt"),
    ({"memory": True}, TypeError, "memory"),
    ({"memory": 20.5}, TypeError, "memory"),
    ({"memory": 20.0}, TypeError, "memory"),
    ({"memory": "20"}, TypeError, "memory"),
    ({"memory": 36}, ValueError, "memory"),
    ({"memory": 0}, ValueError, "memory"),
    ({"lookahead_steps": 20.5}, TypeError, "lookahead_steps"),
    ({"lookahead_steps": INF}, TypeError, "lookahead_steps"),
    ({"coarse": 20.5}, TypeError, "coarse"),
    ({"coarse": INF}, TypeError, "coarse"),
    ({"attempts": 20.5}, TypeError, "attempts"),
    ({"attempts": INF}, TypeError, "attempts"),
    ({"chunk": None}, TypeError, "chunk"),
    ({"noise": None}, TypeError, "noise"),
    ({"noise": "pink"}, ValueError, "noise"),
    ({"noise_mode": 1}, TypeError, "noise_mode"),
    ({"search": "slow"}, ValueError, "search"),
    # static sizes past their bounds (would hang or exhaust memory)
    ({"throw_samples": 10**9}, ValueError, "throw_samples"),
    ({"throw_samples": 1}, ValueError, "throw_samples"),
    ({"horizon_steps": 10**6}, ValueError, "horizon_steps"),
    ({"lookahead_steps": 151}, ValueError, "lookahead_steps"),
    ({"reach_grid": 2**20}, ValueError, "reach_grid"),
    ({"reach_grid": 8}, ValueError, "reach_grid"),
    ({"coarse": 10**6}, ValueError, "coarse"),
    ({"fine": 1001}, ValueError, "fine"),
    ({"fine": 4}, ValueError, "fine"),
    ({"attempts": 10**6}, ValueError, "attempts"),
    ({"chunk": 2**21}, ValueError, "chunk"),
    ({"chunk": 0}, ValueError, "chunk"),
    ({"attempts": 1024}, ValueError, "attempts x reach_grid"),
    ({"chunk": MAX_CHUNK}, ValueError, "chunk x horizon_steps"),
    ({"memroy": 10}, ValueError, "unknown configuration"),
]


@pytest.mark.parametrize("kw, exc, field", BAD_PAPER, ids=[repr(c[0]) for c in BAD_PAPER])
def test_paper_refuses(kw, exc, field):
    with pytest.raises(exc) as info:
        rals_jax.paper(**kw)
    msg = str(info.value)
    assert _names_range(msg, field.split()[0]), msg
    if exc is TypeError:
        # Also a ValueError: code that catches ValueError for a bad configuration still does.
        assert isinstance(info.value, ConfigTypeError) and isinstance(info.value, ValueError)


BAD_ROBOT = [
    ({"dls_lambda": NAN}, ValueError, "dls_lambda"),
    ({"dls_lambda": INF}, ValueError, "dls_lambda"),
    ({"dls_lambda": -0.1}, ValueError, "dls_lambda"),
    ({"dls_lambda": None}, TypeError, "dls_lambda"),
    ({"dls_lambda": "0.05"}, TypeError, "dls_lambda"),
    ({"dls_lambda": True}, TypeError, "dls_lambda"),
    ({"dls_w0": 0.0}, ValueError, "dls_w0"),
    ({"dls_w0": None}, TypeError, "dls_w0"),
    ({"base": (True, 0, 1)}, TypeError, "base"),
    ({"base": (0.0, 0.0, INF)}, ValueError, "base"),
    ({"base": None}, TypeError, "base"),
    ({"links": "abc"}, TypeError, "links"),
    ({"links": (0.1, None, 0.3)}, TypeError, "links"),
    ({"links": (0.1, 0.3)}, ValueError, "links"),
    ({"q0_deg": (0.0, NAN, 90.0)}, ValueError, "q0_deg"),
]


@pytest.mark.parametrize("kw, exc, field", BAD_ROBOT, ids=[repr(c[0]) for c in BAD_ROBOT])
def test_make_robot_refuses(kw, exc, field):
    with pytest.raises(exc) as info:
        rals_jax.make_robot(**kw)
    assert _names_range(str(info.value), field), str(info.value)


BAD_BOX = [
    ({"tf_lo": NAN}, ValueError, "tf_lo"),
    ({"tf_lo": 0.0}, ValueError, "tf_lo"),
    ({"tf_hi": None}, TypeError, "tf_hi"),
    ({"tf_hi": INF}, ValueError, "tf_hi"),
    ({"apex_max": INF}, ValueError, "apex_max"),
    ({"apex_max": True}, TypeError, "apex_max"),
    ({"apex_max": "3"}, TypeError, "apex_max"),
    ({"tof_min": "0.4"}, TypeError, "tof_min"),
    ({"tof_max": NAN}, ValueError, "tof_max"),
    ({"release_lo": [[3.5], [0.0, 0.8]]}, ValueError, "release_lo"),
    ({"landing_hi": (0.0, INF)}, ValueError, "landing_hi"),
    ({"landing_lo": ("a", "b")}, TypeError, "landing_lo"),
]


@pytest.mark.parametrize("kw, exc, field", BAD_BOX, ids=[repr(c[0]) for c in BAD_BOX])
def test_make_launch_box_refuses(kw, exc, field):
    with pytest.raises(exc) as info:
        rals_jax.make_launch_box(**kw)
    assert _names_range(str(info.value), field), str(info.value)


def test_every_default_validates():
    cfg = rals_jax.paper()
    assert cfg.static == StaticConfig()
    for f in dataclasses.fields(StaticConfig):
        assert type(getattr(cfg.static, f.name)) is type(f.default), f.name
    check_params(cfg.params, cfg.static)
    # A configuration read back from its JSON form validates too.
    from rals_jax.estimate.model_io import config_from_dict, config_to_dict

    assert config_from_dict(config_to_dict(cfg)).static == cfg.static


EDGES = [
    {"memory": 1},
    {"memory": 35},
    {"catch_radius_m": 1.0},
    {"hold_tol_m": 1.0},
    {"noise_pos_m": 10.0, "noise_vel_m_s": 100.0},
    {"snr_db": -100.0},
    {"snr_db": 300},
    {"vmax_deg_s": 36_000.0},
    {"g": 100.0},
    {"switch_samples": 1},
    {"switch_samples": 150},
    {"dt": 1e-4},
    {"dt": 1},
    {"throw_samples": 1000, "memory": 999},
    {"horizon_steps": 10_000, "chunk": MAX_CHUNK_X_HORIZON // 10_000},
    {"lookahead_steps": 150},
    {"reach_grid": 65_536, "attempts": MAX_ATTEMPTS_X_REACH_GRID // 65_536},
    {"attempts": 1024, "reach_grid": MAX_ATTEMPTS_X_REACH_GRID // 1024},
    {"coarse": 256, "fine": 255},
    {"chunk": MAX_CHUNK, "horizon_steps": MAX_CHUNK_X_HORIZON // MAX_CHUNK, "lookahead_steps": 32},
    {"memory": np.int64(10), "dt": np.float64(0.02), "snr_db": np.float32(30.0), "switch_samples": np.int32(5)},
]


@pytest.mark.parametrize("kw", EDGES, ids=[repr(e) for e in EDGES])
def test_edge_values_are_accepted(kw):
    cfg = rals_jax.paper(**kw)
    check_params(cfg.params, cfg.static)
    # Stored as plain Python values: the static part is a jit static argument and goes to JSON.
    for f in dataclasses.fields(StaticConfig):
        assert type(getattr(cfg.static, f.name)) in (int, float, str), f.name


def test_replace_params_is_checked():
    with pytest.raises(ValueError, match=r"params\.catch_radius.*\(0, 1\] m"):
        CFG.replace_params(catch_radius=INF)
    with pytest.raises(TypeError, match=r"params\.switch_samples"):
        CFG.replace_params(switch_samples=2.5)
    assert float(CFG.replace_params(catch_radius=0.05).params.catch_radius) == 0.05


@pytest.mark.parametrize(
    "seed, exc",
    [(2**32, ValueError), (-1, ValueError), (2.0, TypeError), (True, TypeError), ("0", TypeError), (None, TypeError)],
)
def test_check_seed_refuses(seed, exc):
    with pytest.raises(exc, match=r"seed.*\[0, 4294967295\]"):
        check_seed(seed)


def test_check_seed_accepts_its_range():
    assert check_seed(0) == 0 and check_seed(2**32 - 1) == 2**32 - 1 and type(check_seed(np.uint32(7))) is int


# --------------------------------------------------------------------------- simulate


def _bad_config():
    return Config(static=CFG.static, params=CFG.params.replace(catch_radius=INF))


class _Unhashable:
    __hash__ = None

    def __call__(self, obs):
        return obs[-1]


_W60 = jnp.ones((60, 6))

BAD_SIMULATE = [
    ({"key": None}, TypeError, "key"),
    ({"key": 0}, TypeError, "key"),
    ({"key": jax.random.split(KEY, 2)}, TypeError, "key"),
    ({"key": jnp.zeros(3, jnp.uint32)}, TypeError, "key"),
    ({"launches": None}, TypeError, "launches"),
    ({"launches": {"p0": 1}}, TypeError, "launches"),
    ({"launches": LAUNCHES.replace(p0=LAUNCHES.p0.at[1, 0].set(jnp.nan))}, ValueError, "launches.p0"),
    ({"launches": LAUNCHES.replace(v0=LAUNCHES.v0.at[2, 2].set(jnp.inf))}, ValueError, "launches.v0"),
    ({"launches": LAUNCHES.replace(t_ground=LAUNCHES.t_ground.at[0].set(jnp.nan))}, ValueError, "launches.t_ground"),
    ({"launches": LAUNCHES.replace(tof=LAUNCHES.tof.at[3].set(-jnp.inf))}, ValueError, "launches.tof"),
    ({"launches": LAUNCHES.replace(p0=LAUNCHES.p0[:, :2])}, ValueError, "launches.p0"),
    ({"launches": LAUNCHES.replace(index=LAUNCHES.index.astype(jnp.float32))}, TypeError, "launches.index"),
    ({"launches": LAUNCHES.replace(index=LAUNCHES.index[:, None])}, ValueError, "launches.index"),
    ({"launches": LAUNCHES.replace(p0=LAUNCHES.p0.astype(jnp.int32))}, TypeError, "launches.p0"),
    ({"launches": LAUNCHES.replace(v0=LAUNCHES.v0 > 0)}, TypeError, "launches.v0"),
    ({"launches": LAUNCHES.replace(tof=[0.6] * 4)}, TypeError, "launches.tof"),
    ({"launches": LAUNCHES.take(slice(0, 0))}, ValueError, "launches"),
    ({"config": None}, TypeError, "config"),
    ({"config": CFG.static}, TypeError, "config"),
    ({"config": _bad_config()}, ValueError, "params.catch_radius"),
    ({"method": 1}, TypeError, "method"),
    ({"method": "magic"}, ValueError, "method"),
    ({"method": "classical", "predictor": _last_sample}, ValueError, "predictor"),
    ({"method": "rals"}, ValueError, "predictor"),
    ({"method": "rals", "predictor": 5}, ValueError, "predictor"),
    ({"method": "rals", "predictor": _Unhashable()}, TypeError, "predictor must be hashable"),
    ({"method": "rals", "predictor": lambda o: jnp.zeros(7, o.dtype)}, ValueError, r"\(6,\).*\[7\]"),
    ({"method": "rals", "predictor": lambda o: o[-1, :3]}, ValueError, r"\(6,\).*\[3\]"),
    ({"method": "rals", "predictor": lambda o: o[-1:]}, ValueError, r"\(6,\).*\[1, 6\]"),
    ({"method": "rals", "predictor": lambda o: jnp.zeros(6, jnp.int32)}, ValueError, r"\(6,\) floating.*int32"),
    ({"method": "rals", "predictor": lambda o: (o[-1], o[-1])}, ValueError, r"\(6,\)"),
    # A net made for another memory L: a clear message, not "dot_general requires ...".
    ({"method": "rals", "predictor": lambda o: o.reshape(-1) @ _W60}, ValueError, r"predictor fails on one \(20, 6\)"),
]


@pytest.mark.parametrize("kw, exc, match", BAD_SIMULATE, ids=[f"{i}-{list(c[0])}" for i, c in enumerate(BAD_SIMULATE)])
def test_simulate_refuses_before_compiling(nothing_runs, kw, exc, match):
    args = {"key": KEY, "launches": LAUNCHES, "config": CFG, "method": "classical"} | kw
    with pytest.raises(exc, match=match):
        rals_jax.simulate(**args)


def test_trace_episodes_refuses_before_compiling(nothing_runs):
    with pytest.raises(TypeError, match="config"):
        rals_jax.trace_episodes(KEY, LAUNCHES, None)
    with pytest.raises(ValueError, match="launches.p0 must be finite"):
        rals_jax.trace_episodes(KEY, LAUNCHES.replace(p0=LAUNCHES.p0.at[0, 0].set(jnp.nan)), CFG)
    with pytest.raises(ValueError, match=r"\(6,\)"):
        rals_jax.trace_episodes(KEY, LAUNCHES, CFG, "rals", predictor=lambda o: o[-1, :3])


def test_legacy_uint32_key_is_accepted():
    from rals_jax.world.launches import check_key

    legacy = jax.random.PRNGKey(0)
    assert jnp.array_equal(jax.random.key_data(check_key(legacy)), legacy)
    assert check_key(KEY) is KEY


# --------------------------------------------------------------------------- non-finite predictions


@pytest.mark.parametrize("chunk", [4096, 2], ids=["one batch", "chunked"])
def test_simulate_refuses_non_finite_predictions(no_rollout, chunk):
    with pytest.raises(ValueError, match="non-finite release state.*4 of 4 launches"):
        rals_jax.simulate(KEY, LAUNCHES, rals_jax.paper(chunk=chunk), "rals", predictor=_nan_predictor)


def test_trace_episodes_refuses_non_finite_predictions(no_rollout):
    with pytest.raises(ValueError, match="non-finite release state"):
        rals_jax.trace_episodes(KEY, LAUNCHES, CFG, "rals", predictor=_nan_predictor)


def test_evaluate_grid_refuses_non_finite_predictions(no_rollout):
    g = Grid(method=("rals",), n_launches=len(LAUNCHES))
    with pytest.raises(ValueError, match="non-finite release state"):
        evaluate_grid(g, CFG, 0, _nan_predictor, launches=LAUNCHES)


def test_check_release_states_names_the_launch():
    est = np.zeros((2, 3, 6))
    est[1, 2, 4] = np.inf
    with pytest.raises(ValueError, match="1 of 6 launches.*launch index 12"):
        rollout.check_release_states(est, np.array([10, 11, 12]))
    rollout.check_release_states(np.zeros((3, 6)))


# --------------------------------------------------------------------------- evaluate_grid

GRID = Grid(method=("classical",), n_launches=len(LAUNCHES))
RALS_GRID = Grid(method=("rals",), n_launches=len(LAUNCHES))

BAD_GRID = [
    ({"key": 2**32}, ValueError, r"seed.*\[0, 4294967295\]"),
    ({"key": -1}, ValueError, r"seed.*\[0, 4294967295\]"),
    ({"key": 2.0}, TypeError, "seed"),
    ({"key": True}, TypeError, "seed"),
    ({"key": np.uint64(2**40)}, ValueError, "seed"),
    ({"key": "0"}, TypeError, "key"),
    ({"config": _bad_config()}, ValueError, "params.catch_radius"),
    ({"grid": Grid(method=("classical",), snr_db=(-1000.0,), n_launches=4)}, ValueError, "snr_db"),
    ({"grid": Grid(method=("classical",), vmax_deg_s=(1e9,), n_launches=4)}, ValueError, "vmax_deg_s"),
    ({"launches": LAUNCHES.replace(p0=LAUNCHES.p0.at[1, 0].set(jnp.nan))}, ValueError, "launches.p0"),
    ({"launches": LAUNCHES.replace(t_ground=LAUNCHES.t_ground.at[1].set(jnp.inf))}, ValueError, "launches.t_ground"),
    ({"launches": LAUNCHES.replace(index=LAUNCHES.index.astype(jnp.float32))}, TypeError, "launches.index"),
    ({"grid": RALS_GRID, "models": lambda o: jnp.zeros(7, o.dtype)}, ValueError, r"\(6,\).*\[7\]"),
    ({"grid": RALS_GRID, "models": lambda o: o.reshape(-1) @ _W60}, ValueError, r"predictor fails on one \(20, 6\)"),
    ({"grid": RALS_GRID, "models": _Unhashable()}, TypeError, "hashable"),
]


@pytest.mark.parametrize("kw, exc, match", BAD_GRID, ids=[f"{i}-{list(c[0])}" for i, c in enumerate(BAD_GRID)])
def test_evaluate_grid_refuses_before_compiling(nothing_runs, tmp_path, kw, exc, match):
    args = {"grid": GRID, "config": CFG, "key": 0, "models": None, "launches": LAUNCHES} | kw
    out = tmp_path / "sweep"
    with pytest.raises(exc, match=match):
        evaluate_grid(args.pop("grid"), args.pop("config"), args.pop("key"), args.pop("models"), out_dir=out, **args)
    assert not out.exists()
