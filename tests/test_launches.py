"""Launch sampling and validity (docs/model.md §3) against a dense independent check."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rals_jax
from rals_jax import reference as ref
from rals_jax.launches import VALID, _draw_one

CFG = rals_jax.paper()


def _box_draws(n, seed):
    keys = jax.random.split(jax.random.key(seed), n)
    p0, v0 = jax.vmap(_draw_one, in_axes=(0, None, None))(keys, CFG.params.launch, CFG.params.g)
    return np.asarray(p0, np.float64), np.asarray(v0, np.float64)


def _fig4_draws(n, seed):
    rng = np.random.default_rng(seed)
    v = rng.uniform([0.0, 0.0], [20.0, 10.0], size=(n, 2))
    p0 = np.tile([3.75, 0.0, 1.1], (n, 1))
    v0 = np.stack([-v[:, 0], np.zeros(n), v[:, 1]], axis=1)
    return p0, v0


@pytest.mark.parametrize("draws", [_box_draws, _fig4_draws])
def test_classification_matches_dense_reference(draws):
    p0, v0 = draws(300, seed=3)
    codes, tof = rals_jax.classify_launches(p0, v0, CFG, return_tof=True)
    codes, tof = np.asarray(codes), np.asarray(tof)
    bad = []
    for i in range(len(p0)):
        c_ref, tof_ref = ref.classify_launch(p0[i], v0[i])  # 1 ms grid over the whole flight
        if c_ref != codes[i]:
            bad.append((i, int(codes[i]), c_ref, float(tof[i]), tof_ref))
        elif c_ref in (0, 3, 4):
            assert abs(tof[i] - tof_ref) < 2.5e-3, f"launch {i}: tof {tof[i]} vs dense {tof_ref}"
    for b in bad:
        print("classification differs (index, jax, ref, tof jax, tof ref):", b)
    # A difference is only allowed where a grid decides: a time of flight at a
    # boundary, or a reachable stretch shorter than the reference's 1 ms grid
    # (then the point JAX found must be reachable for the reference too).
    for i, _c_jax, c_ref, t_j, t_r in bad:
        if c_ref == rals_jax.LAUNCH_CLASSES.index("out_of_reach"):
            pt = ref.ball_position(p0[i], v0[i], t_j)
            near = [ref.ball_position(p0[i], v0[i], t_j + d) for d in np.linspace(-1e-3, 1e-3, 201)]
            assert any(ref.reachable(q) for q in near), f"launch {i}: JAX found reachable {pt}, reference none"
        else:
            assert min(abs(t_r - 0.4), abs(t_r - 1.2), abs(t_j - 0.4), abs(t_j - 1.2)) < 3e-3
    assert len(bad) <= 0.02 * len(p0)


def test_fig4_shares_match_paper_caption():
    """docs/model.md §3: this order and this time of flight reproduce the paper's Fig. 4."""
    p0, v0 = _fig4_draws(20_000, seed=4)
    codes = np.asarray(rals_jax.classify_launches(p0, v0, CFG))
    share = np.bincount(codes, minlength=5) / len(codes)
    print("Fig. 4 shares (valid, too_high, out_of_reach, too_short, too_long):", np.round(share, 4))
    se = np.sqrt(0.25 / len(codes))  # worst-case binomial standard error
    expected = {0: 0.054, 1: 0.389, 2: 0.333, 3: 0.224}
    for c, e in expected.items():
        assert abs(share[c] - e) < 4 * se + 0.01, f"{rals_jax.LAUNCH_CLASSES[c]}: {share[c]:.4f} vs paper {e}"
    # The too-high share is exactly P(v0z > sqrt(2 g (3 - 1.1))).
    assert abs(share[1] - (1 - np.sqrt(2 * 9.81 * 1.9) / 10)) < 4 * se


def test_sampler_gives_valid_deterministic_launches():
    la = rals_jax.sample_launches(jax.random.key(0), 300, CFG)
    codes = np.asarray(rals_jax.classify_launches(la.p0, la.v0, CFG))
    assert np.all(codes == VALID)
    for i in range(0, 300, 37):
        c, _ = ref.classify_launch(np.asarray(la.p0[i], np.float64), np.asarray(la.v0[i], np.float64))
        assert c == 0, f"sampled launch {i} is not valid for the dense check"
    p0, v0 = np.asarray(la.p0), np.asarray(la.v0)
    assert np.all((p0 >= [3.5, -0.1, 0.8]) & (p0 <= [3.75, 0.1, 1.4]))
    assert np.all(v0[:, 0] < 0)
    # Launch i does not depend on n or on the batch: a window of indices matches.
    part = rals_jax.sample_launches(jax.random.key(0), 50, CFG, start=100)
    np.testing.assert_array_equal(np.asarray(part.p0), p0[100:150])
    np.testing.assert_array_equal(np.asarray(part.index), np.arange(100, 150))
    other = rals_jax.sample_launches(jax.random.key(0), 50, CFG, stream=1)
    assert not np.allclose(np.asarray(other.p0), p0[:50]), "training stream must differ from evaluation"
    # Landing: the flight reaches z = 0 at t_ground and the time of flight is in range.
    tg = np.asarray(la.t_ground)
    z_end = p0[:, 2] + v0[:, 2] * tg - 0.5 * 9.81 * tg**2
    np.testing.assert_allclose(z_end, 0.0, atol=1e-4)
    tof = np.asarray(la.tof)
    assert np.all((tof >= 0.4) & (tof <= 1.2))


def test_acceptance_rate_of_the_sampler():
    p0, v0 = _box_draws(20_000, seed=5)
    rate = float(np.mean(np.asarray(rals_jax.classify_launches(p0, v0, CFG)) == VALID))
    print(f"acceptance rate of the docs/model.md §3 sampler: {rate:.4f} (about 1 valid in {1 / rate:.2f} draws)")
    assert 0.25 < rate < 0.45, "docs/model.md §3: about 3 draws give one valid launch"


def test_bad_input_is_rejected():
    with pytest.raises(ValueError, match="n must be a positive integer"):
        rals_jax.sample_launches(jax.random.key(0), 0, CFG)
    with pytest.raises(ValueError, match="shape"):
        rals_jax.classify_launches(np.zeros((4, 2)), np.zeros((4, 2)), CFG)
    with pytest.raises(ValueError, match="finite"):
        rals_jax.classify_launches(np.full((1, 3), np.nan), np.zeros((1, 3)), CFG)
    with pytest.raises(ValueError, match="inverted"):
        rals_jax.make_launch_box(release_lo=(3.75, 0, 0.8), release_hi=(3.5, 0.1, 1.4))
    with pytest.raises(ValueError, match="inverted"):
        rals_jax.make_robot(lower_deg=(150, -105, 0), upper_deg=(-150, 105, 135))
    with pytest.raises(ValueError, match="vmax"):
        rals_jax.paper(vmax_deg_s=-1.0)
    with pytest.raises(ValueError, match="switch_samples"):
        rals_jax.paper(switch_samples=500)
    with pytest.raises(ValueError, match="unknown configuration"):
        rals_jax.paper(memroy=10)
    with pytest.raises(ValueError, match="snr_db must be a number"):
        rals_jax.paper(snr_db="40")
    assert jnp.zeros(()).dtype == jnp.float32
