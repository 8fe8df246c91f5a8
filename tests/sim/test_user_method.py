"""A method defined in the user's own file (this one), run through simulate and evaluate_grid.

Nothing here edits or monkeypatches the package: the method is a new
composition of stages, built from public pieces only.
"""

import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rals_jax
from rals_jax import CatchRule, Method, SwitchRule
from rals_jax.ballistics import ball_position, position_xyz
from rals_jax.engine.axes import Grid
from rals_jax.engine.grid import evaluate_grid
from rals_jax.engine.runner import TRACES
from rals_jax.robot.kinematics import reach_xyz
from rals_jax.testing import reference as ref
from rals_jax.world.flight import parabola_exit_time

CFG = rals_jax.paper(chunk=128)
N = 64
DISCRETE = ("caught", "cause", "catch_step", "has_target")


def earliest_reachable(p, v, k, ee, params, static):
    """Catch rule: the earliest reachable candidate instant (not the one nearest the end effector)."""
    m = jnp.maximum(k + 1, 1) + jnp.arange(static.lookahead_steps, dtype=jnp.int32)
    ok = (m <= k + static.lookahead_steps) & reach_xyz(*position_xyz(p, v, m * static.dt, params.g), params.robot)
    j = jnp.argmax(ok)  # the first True (0 when none: then found is False)
    target = position_xyz(p, v, m[j] * static.dt, params.g)
    return target, jnp.any(ok)


def late_switch_select(flight, release, anticipate, k, params):
    """Switch rule: least squares only from S + 5 samples on (never before S), no release estimate."""
    p, v, ok = flight
    use = ok & (k >= params.switch_samples + 5)
    return p, v, use


def late_switch_may(anticipate, k, params):
    return k >= params.switch_samples + 5


EARLIEST = CatchRule("earliest_reachable", earliest_reachable)
MINE = Method("classical_earliest", release="none", catch_rule=EARLIEST)
LATE = Method("late_switch", switch=SwitchRule("late_switch", late_switch_select, late_switch_may))


@pytest.fixture(scope="module")
def launches():
    return rals_jax.sample_launches(jax.random.key(21), N, CFG)


@pytest.mark.slow  # 10 s: a recorded rollout of its own; the user's method runs by default in the next test
def test_users_catch_rule_picks_the_earliest_reachable_candidate(launches):
    """The traced targets equal a numpy search (float64 parabola, the reference's reachability)."""
    key = jax.random.key(4)
    out, tr = rals_jax.trace_episodes(key, launches, CFG, MINE)
    t_exit = np.asarray(parabola_exit_time(launches.p0, launches.v0, launches.t_ground, CFG.params))
    st, dt = CFG.static, CFG.static.dt
    ks = np.arange(st.first_step, st.horizon_steps)
    checked = agree = 0
    for e in range(0, N, 4):  # every 4th episode: the numpy search is the slow part
        last = int(out.catch_step[e]) if bool(out.caught[e]) else st.horizon_steps
        for j, k in enumerate(ks):
            if k > last or k * dt >= t_exit[e] or not bool(tr.has_estimate[e, j]):
                continue  # frozen after the catch and once out of reach; no estimate: no search
            p, v = np.asarray(tr.p_hat[e, j], np.float64), np.asarray(tr.v_hat[e, j], np.float64)
            ms = np.arange(max(k + 1, 1), k + st.lookahead_steps + 1)
            hit = [m for m in ms if ref.reachable(ref.ball_position(p, v, m * dt))]
            prev = tr.target[e, j - 1] if j else None
            want = ball_position(jnp.asarray(p), jnp.asarray(v), hit[0] * dt, CFG.params.g) if hit else prev
            if want is None:
                continue
            checked += 1
            agree += bool(np.allclose(np.asarray(tr.target[e, j]), np.asarray(want), atol=2e-5))
    assert checked > 500
    # Float32 against float64 can flip a candidate that lies on the reach boundary.
    assert agree >= 0.99 * checked, (agree, checked)


def test_users_methods_through_simulate_and_evaluate_grid(launches):
    key = jax.random.key(9)
    grid = Grid(axes={"method": ["classical", MINE, LATE], "vmax_deg_s": [90.0, 180.0]}, n_launches=N)
    shared = ("draws", "episodes", "finish")
    rollouts, before = TRACES["grid"], {k: TRACES[k] for k in shared}
    ds = evaluate_grid(grid, CFG, 9, launches=launches)
    # Two new methods (MINE and LATE are this file's): two new loop programs; the flight draws, the
    # episode constants and the scoring at most one program each for the three methods (none if an
    # earlier test ran this configuration's world).
    assert TRACES["grid"] - rollouts >= 2
    assert all(TRACES[k] - before[k] <= 1 for k in shared), {k: TRACES[k] - before[k] for k in shared}
    assert list(ds["method_name"].values) == ["classical", "classical_earliest", "late_switch"]
    noise = jax.random.fold_in(key, 1)
    for m in ("classical", MINE, LATE):
        name = m if isinstance(m, str) else m.name
        for vm in (90.0, 180.0):
            out = rals_jax.simulate(noise, launches, rals_jax.paper(chunk=128, vmax_deg_s=vm), m)
            cell = ds.sel({"method_name": name, "vmax_deg_s": vm})
            for v in DISCRETE:
                np.testing.assert_array_equal(cell[v].values, np.asarray(getattr(out, v)), err_msg=f"{name} {v}")
    # They are other methods: their outcomes differ from classical's somewhere.
    cl = ds["catch_step"].sel({"method_name": "classical"}).values
    assert (ds["catch_step"].sel({"method_name": "classical_earliest"}).values != cl).any()
    late = ds.sel({"method_name": "late_switch"})
    # Never moves before S + 5 flight samples.
    moved = late["start_time_s"].values[late["start_time_s"].values >= 0]
    assert moved.size and moved.min() >= (CFG.params.switch_samples + 5) * CFG.static.dt - 1e-6


def test_a_recomposition_of_the_papers_stages_equals_the_preset(launches):
    """Wrapping the package's own stages in new values changes nothing (the step is only the chain)."""
    from rals_jax import HARD_SWITCH, LEAST_SQUARES, NEAREST_REACHABLE, SATURATED_JACOBIAN, Controller, FlightEstimator

    est = FlightEstimator("ls_copy", *LEAST_SQUARES[1:])
    rule = CatchRule("copy", lambda *a: NEAREST_REACHABLE.select(*a))
    ctrl = Controller("copy", lambda *a: SATURATED_JACOBIAN.command(*a))
    copy = Method("oracle_copy", release="truth", estimator=est, switch=HARD_SWITCH, catch_rule=rule, controller=ctrl)
    key = jax.random.key(2)
    a = rals_jax.simulate(key, launches, CFG, "oracle")
    b = rals_jax.simulate(key, launches, CFG, copy)
    for v in (*DISCRETE, "catch_time_s", "min_distance_m", "start_time_s", "target_error_m"):
        np.testing.assert_array_equal(np.asarray(getattr(a, v)), np.asarray(getattr(b, v)), err_msg=v)


def test_bad_methods_are_refused():
    with pytest.raises(ValueError, match="release must be one of"):
        Method("x", release="magic")
    with pytest.raises(TypeError, match="catch_rule must be"):
        Method("x", catch_rule=earliest_reachable)
    with pytest.raises(ValueError, match="repeated method names"):
        Grid(axes={"method": ["classical", Method("classical")]})
    with pytest.raises(TypeError, match="method must be"):
        rals_jax.simulate(jax.random.key(0), rals_jax.sample_launches(jax.random.key(0), 2, CFG), CFG, 5)


def _doc_estimator():
    """The estimator of docs/algorithm.md, "Adding a stage" (a), run from the page's own code block."""
    text = (pathlib.Path(__file__).resolve().parents[2] / "docs" / "algorithm.md").read_text()
    start = text.index("**(a) A flight estimator.**")
    code = text[
        text.index("```python", start) + len("```python") : text.index("```", text.index("```python", start) + 3)
    ]
    scope: dict = {}
    exec(compile(code, "docs/algorithm.md", "exec"), scope)
    return scope["two_point"]


def test_the_documented_estimator_recovers_the_release_state_without_noise():
    two_point = _doc_estimator()
    cfg = rals_jax.paper(chunk=128, noise_mode="absolute", noise_pos_m=0.0)
    la = rals_jax.sample_launches(jax.random.key(5), 16, cfg)
    _, tr = rals_jax.trace_episodes(jax.random.key(6), la, cfg, two_point)
    ks = np.arange(cfg.static.first_step, cfg.static.horizon_steps)
    j = int(np.flatnonzero(ks == 30)[0])  # past S = 20: the flight estimate is in use
    assert bool(np.all(tr.has_estimate[:, j]))
    np.testing.assert_allclose(np.asarray(tr.p_hat[:, j]), np.asarray(la.p0), atol=2e-4)
    np.testing.assert_allclose(np.asarray(tr.v_hat[:, j]), np.asarray(la.v0), atol=2e-3)
