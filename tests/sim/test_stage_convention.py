"""One stage convention: each stage declares its needs as a field, and the Method refuses compositions that
do not fit (tests of rals_jax.sim.stages.check_composition and check_may_estimate)."""

import pathlib
import re

import jax
import numpy as np
import pytest

import rals_jax
from rals_jax import HARD_SWITCH, LEAST_SQUARES, NO_SWITCH, CatchRule, Method, SwitchRule
from rals_jax.estimate.kalman import FUSED, KALMAN
from rals_jax.robot.catching import call_catch_rule
from rals_jax.sim.stages import check_may_estimate

CFG = rals_jax.paper(chunk=16)


@pytest.mark.parametrize("release", ["predictor", "truth"])
@pytest.mark.parametrize("estimator", [LEAST_SQUARES, KALMAN])
def test_a_switch_that_ignores_the_release_needs_an_estimator_that_reads_it(release, estimator):
    with pytest.raises(ValueError, match=rf"SwitchRule\('no_switch'\).*FlightEstimator\('{estimator.name}'\)"):
        Method("m", release=release, estimator=estimator, switch=NO_SWITCH)


def test_the_compositions_that_fit_are_accepted():
    Method("a", release="predictor", estimator=FUSED, switch=NO_SWITCH)  # the fused preset
    Method("b", release="none", estimator=LEAST_SQUARES, switch=NO_SWITCH)  # no release estimate to ignore
    Method("c", release="predictor", estimator=LEAST_SQUARES, switch=HARD_SWITCH)  # rals
    assert not NO_SWITCH.uses_release and HARD_SWITCH.uses_release


def test_a_needs_field_must_be_a_bool():
    sw = SwitchRule("s", HARD_SWITCH.select, HARD_SWITCH.may_estimate, uses_release="yes")
    with pytest.raises(TypeError, match="'uses_release' must be a bool"):
        Method("m", switch=sw)
    with pytest.raises(TypeError, match="'uses_joints' must be a bool"):
        Method("m", catch_rule=CatchRule("r", lambda *a: a, uses_joints=1))


def test_the_joints_reach_only_a_rule_that_declares_them():
    count = lambda *args: (args[:3], len(args))  # noqa: E731
    assert call_catch_rule(CatchRule("six", count), 1, 2, 3, 4, "params", "static", "q")[1] == 6
    out = call_catch_rule(CatchRule("seven", count, uses_joints=True), 1, 2, 3, 4, "params", "static", "q")
    assert out[1] == 7


def _never_before_flight(anticipate, k, params):
    return k < 0  # the broken promise: False once the flight estimate exists


def test_a_switch_whose_may_estimate_breaks_its_promise_is_refused():
    bad = Method("bad", switch=SwitchRule("never", lambda f, r, a, k, p: f, _never_before_flight))
    with pytest.raises(ValueError, match=r"SwitchRule\('never'\).may_estimate is False at instant 2 .*least_squares"):
        check_may_estimate(bad, CFG, np.float32)
    launches = rals_jax.sample_launches(jax.random.key(0), 4, CFG)
    with pytest.raises(ValueError, match="may_estimate is False"):
        rals_jax.simulate(jax.random.key(1), launches, CFG, bad)  # refused before the rollout compiles
    with pytest.raises(ValueError, match="may_estimate is False"):
        rals_jax.evaluate_grid(rals_jax.Grid(axes={"method": ["classical", bad]}, n_launches=4), CFG, 0)


def test_the_package_switches_keep_their_promise_with_every_estimator():
    for m in (
        Method("ls", release="none"),
        Method("k", release="none", estimator=KALMAN),
        Method("f", release="predictor", estimator=FUSED, switch=NO_SWITCH),
        Method("t", release="truth", estimator=FUSED, switch=NO_SWITCH),
        Method("o", release="truth"),
    ):
        check_may_estimate(m, CFG, np.float32)


def test_no_stage_is_probed_for_an_optional_attribute():
    root = pathlib.Path(rals_jax.__file__).parent
    for path in [*root.joinpath("sim").glob("*.py"), root / "engine" / "simulate.py"]:
        assert not re.search(r"getattr\([^)]*[\"'](uses_|needs)", path.read_text()), path
