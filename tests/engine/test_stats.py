"""rals_jax.engine.stats, the one home of the interval statistics, against closed forms computed here."""

import math

import numpy as np
import pytest
import xarray as xr

from rals_jax.engine import results, stats
from rals_jax.engine.axes import METHOD_DIM
from rals_jax.experiments import claims, variability


def test_wilson_interval_against_closed_form():
    lo, hi = stats.wilson_interval(50, 100)
    # Closed form for p = 0.5, n = 100: 0.5 +- 1.96 sqrt(0.25/100 + 1.96^2/40000) / (1 + 1.96^2/100).
    half = 1.96 * np.sqrt(0.25 / 100 + 1.96**2 / 40000) / (1 + 1.96**2 / 100)
    np.testing.assert_allclose([lo, hi], [0.5 - half, 0.5 + half], rtol=1e-12)
    lo0, hi0 = stats.wilson_interval(0, 50)
    assert lo0 == 0.0 and 0 < hi0 < 0.1
    assert results.wilson_interval is stats.wilson_interval  # the old home names the same function


def _pair(only_a: int, only_b: int, both: int, neither: int):
    ca = np.array([1] * only_a + [0] * only_b + [1] * both + [0] * neither, bool)
    cb = np.array([0] * only_a + [1] * only_b + [1] * both + [0] * neither, bool)
    return ca, cb


@pytest.mark.parametrize("ddof", [0, 1])
@pytest.mark.parametrize("counts", [(30, 10, 50, 10), (0, 0, 7, 3), (5, 1, 0, 0), (1, 0, 0, 0)])
def test_paired_gain_against_the_count_closed_form(counts, ddof):
    wa, wb, both, neither = counts
    n = wa + wb + both + neither
    gain, lo, hi = stats.paired_gain(*_pair(*counts), ddof=ddof)
    want = (wa - wb) / n
    assert gain == pytest.approx(want, abs=1e-15)
    if n <= ddof:
        assert math.isnan(lo) and math.isnan(hi)
        return
    # std(d)^2 = (b + c - (b - c)^2 / n) / (n - ddof) for d in {-1, 0, +1}.
    half = 1.96 * math.sqrt((wa + wb - (wa - wb) ** 2 / n) / (n - ddof) / n)
    assert (lo, hi) == pytest.approx((want - half, want + half), abs=1e-12)


def test_the_two_conventions_differ_by_the_ddof_factor():
    ca, cb = _pair(30, 10, 50, 10)
    g0, lo0, _ = stats.paired_gain(ca, cb, ddof=0)
    g1, lo1, _ = stats.paired_gain(ca, cb, ddof=1)
    assert g0 == g1
    assert (g1 - lo1) / (g0 - lo0) == pytest.approx(math.sqrt(100 / 99), rel=1e-12)


def test_paired_gain_refuses_bad_input():
    with pytest.raises(ValueError, match="ddof"):
        stats.paired_gain([True], [False], ddof=2)
    with pytest.raises(ValueError, match="equal"):
        stats.paired_gain([True, False], [False], ddof=1)
    with pytest.raises(TypeError):
        stats.paired_gain([True], [False])  # the convention must be stated


def test_callers_use_it_with_their_stated_ddof():
    ca, cb = _pair(30, 10, 50, 10)
    g, lo, hi = claims.paired_gain(ca, cb)  # the published claims: points, ddof 1
    assert (g, lo, hi) == pytest.approx(tuple(100 * x for x in stats.paired_gain(ca, cb, ddof=1)), rel=1e-15)
    ds = xr.Dataset(
        {"caught": ((METHOD_DIM, "launch"), np.stack([ca, cb]))},
        coords={METHOD_DIM: ["rals", "classical"]},
    )
    ds["cause"] = xr.zeros_like(ds["caught"], dtype=np.int8)
    v = variability.paired_gain(ds, "rals", "classical")  # docs/throw_variability.md: fractions, ddof 0
    _, lo0, hi0 = stats.paired_gain(ca, cb, ddof=0)
    assert v["gain"] == pytest.approx(0.2) and v["gain_ci"] == pytest.approx((lo0, hi0), rel=1e-15)
    assert v["counts"] == {"only_rals": 30, "only_classical": 10, "both": 50, "neither": 10}
