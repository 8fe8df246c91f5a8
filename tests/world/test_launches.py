"""Launch sampling and validity (docs/model.md §3) against a dense independent check."""

import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rals_jax
from rals_jax.testing import reference as ref
from rals_jax.world import launches as L
from rals_jax.world.launches import VALID, _draw_one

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


def _first_valid_reference(key, stream, indices, attempts=40):
    """Launch i by definition: the first valid attempt a of fold_in(fold_in(fold_in(key, stream), i), a).

    Draws attempts 0..attempts-1 of each index and labels them with the
    public :func:`rals_jax.classify_launches` (no pre-tests, no loop).
    """
    k_s = jax.random.fold_in(key, stream)
    idx = np.repeat(np.asarray(indices, np.int32), attempts)
    att = np.tile(np.arange(attempts, dtype=np.int32), len(indices))

    @jax.jit  # as the sampler computes them (op by op, XLA would not fuse a * b + c into one rounding)
    def draw(i, a, box, g):
        keys = jax.vmap(lambda i, a: jax.random.fold_in(jax.random.fold_in(k_s, i), a))(i, a)
        return jax.vmap(_draw_one, in_axes=(0, None, None))(keys, box, g)

    p0, v0 = draw(idx, att, CFG.params.launch, CFG.params.g)
    codes, tof = rals_jax.classify_launches(p0, v0, CFG, return_tof=True)
    codes = np.asarray(codes).reshape(len(indices), attempts)
    assert np.all((codes == VALID).any(axis=1)), "reference: raise `attempts`"
    first = np.argmax(codes == VALID, axis=1) + np.arange(len(indices)) * attempts
    return np.asarray(p0)[first], np.asarray(v0)[first], np.asarray(tof)[first]


@pytest.mark.parametrize(
    "stream, indices",
    [(0, [0, 1, 2, 3, 4095, 4096, 4097, 8191, 8192]), (1, [5, 1000, 123_456]), (7, [2**31 - 3, 2**31 - 2])],
)
def test_sampler_is_the_first_valid_attempt(stream, indices):
    """The chunked, pre-tested rejection loop finds exactly the launches the definition gives."""
    key = jax.random.key(4)
    p0, v0, tof = _first_valid_reference(key, stream, indices)
    for i, want_p, want_v, want_tof in zip(indices, p0, v0, tof, strict=True):
        got = rals_jax.sample_launches(key, 1, CFG, stream=stream, start=i)
        np.testing.assert_array_equal(np.asarray(got.p0[0]), want_p, err_msg=f"launch {i}")
        np.testing.assert_array_equal(np.asarray(got.v0[0]), want_v, err_msg=f"launch {i}")
        np.testing.assert_array_equal(np.asarray(got.tof[0]), want_tof, err_msg=f"launch {i}")
        assert int(got.index[0]) == i


def test_launches_do_not_depend_on_n_or_chunks():
    """Launch i is the same whatever n, start and chunk boundaries (chunks of CHUNK per device)."""
    key = jax.random.key(8)
    per_call = L.CHUNK * len(jax.local_devices())
    big = rals_jax.sample_launches(key, per_call + 1003, CFG)
    fields = ("p0", "v0", "tof", "t_ground", "index")
    ref_ = {f: np.asarray(getattr(big, f)) for f in fields}
    for n, start in [(1, 0), (7, 0), (5000, 0), (1, per_call), (10, per_call - 5), (7, L.CHUNK - 3)]:
        part = rals_jax.sample_launches(key, n, CFG, start=start)
        assert len(part) == n
        for f in fields:
            np.testing.assert_array_equal(
                np.asarray(getattr(part, f)), ref_[f][start : start + n], err_msg=f"n={n}, start={start}: {f}"
            )


def test_one_compile_for_any_n():
    key = jax.random.key(9)
    rals_jax.sample_launches(key, 7, CFG)
    traced = L.TRACES["sampler"]
    rals_jax.sample_launches(key, 5000, CFG, start=3)
    rals_jax.sample_launches(key, 1, CFG, stream=1, start=2**31 - 2)
    rals_jax.sample_launches(jax.random.key(10), 300, CFG.replace_params(vmax=2.0))
    assert L.TRACES["sampler"] == traced, "another n, start, stream, key or traced parameter must not recompile"


def test_box_without_valid_launches_fails_fast():
    # Every release is above an apex limit of 0.5 m: nothing is valid.
    box = rals_jax.make_launch_box(apex_max=0.5)
    cfg = CFG.replace(params=CFG.params.replace(launch=box))
    t0 = time.perf_counter()
    with pytest.raises(RuntimeError, match="yields \\(almost\\) no valid launches"):
        rals_jax.sample_launches(jax.random.key(0), 20_000, cfg)
    # Bounded: MAX_ATTEMPTS per launch, and the loop stops at the first launch that has none.
    assert time.perf_counter() - t0 < 120


@pytest.mark.parametrize("draws", [_box_draws, _fig4_draws])
def test_pretests_never_reject_a_valid_launch(draws):
    """The sampler's cheap pre-tests are necessary conditions of the full check."""
    p0, v0 = draws(20_000, seed=6)
    p0, v0 = jnp.asarray(p0, jnp.float32), jnp.asarray(v0, jnp.float32)
    codes = np.asarray(rals_jax.classify_launches(p0, v0, CFG))
    keep = np.asarray(jax.jit(jax.vmap(L._may_be_valid, in_axes=(0, 0, None)))(p0, v0, CFG.params))
    assert np.all(keep[codes == VALID]), f"{int(np.sum(~keep[codes == VALID]))} valid launches pre-rejected"
    print(f"pre-tests keep {keep.mean():.3f} of the draws; {np.mean(codes[keep] == VALID):.3f} of those are valid")


@pytest.mark.parametrize(
    "kw, err, match",
    [
        (dict(n=0), ValueError, "n must be a positive integer"),
        (dict(n=10**13), ValueError, "n must be an integer in \\[1, 100000000\\]"),
        (dict(n=True), TypeError, "n must be an integer"),
        (dict(n=2.0), TypeError, "n must be an integer"),
        (dict(n=5, start=2**32), ValueError, "start must be an integer in \\[0, 2147483642\\]"),
        (dict(n=5, start=2**31 - 4), ValueError, "start \\+ n <= 2\\*\\*31 - 1"),
        (dict(n=5, start=-1), ValueError, "start must be"),
        (dict(n=5, start=1.5), TypeError, "start must be an integer"),
        (dict(n=5, stream=-1), ValueError, "stream must be an integer in \\[0, 2147483647\\]"),
        (dict(n=5, stream=2**31), ValueError, "stream must be"),
        (dict(n=5, stream=False), TypeError, "stream must be an integer"),
        (dict(n=5, key=0), TypeError, "key must be one PRNG key"),
        (dict(n=5, key="split"), TypeError, "key must be one PRNG key"),
        (dict(n=5, config="paper"), TypeError, "config must be a rals_jax.Config"),
    ],
)
def test_sample_launches_refuses_bad_arguments(kw, err, match):
    kw = dict(kw)
    key = kw.pop("key", jax.random.key(0))
    if isinstance(key, str):
        key = jax.random.split(jax.random.key(0), 2)
    config = kw.pop("config", CFG)
    before = L.TRACES["sampler"]
    with pytest.raises(err, match=match):
        rals_jax.sample_launches(key, config=config, **kw)
    assert L.TRACES["sampler"] == before, "refused before anything compiles"


def test_sample_launches_accepts_numpy_integers_and_legacy_keys():
    a = rals_jax.sample_launches(jax.random.PRNGKey(0), np.int64(3), CFG, stream=np.int32(0), start=np.uint16(2))
    b = rals_jax.sample_launches(jax.random.key(0), 3, CFG, start=2)
    np.testing.assert_array_equal(np.asarray(a.p0), np.asarray(b.p0))
    top = rals_jax.sample_launches(jax.random.key(0), 3, CFG, start=2**31 - 4)
    np.testing.assert_array_equal(np.asarray(top.index), [2**31 - 4, 2**31 - 3, 2**31 - 2])


def test_classify_launches_refuses_bad_arguments():
    with pytest.raises(TypeError, match="config must be a rals_jax.Config"):
        rals_jax.classify_launches(np.zeros((1, 3)), np.zeros((1, 3)), "paper")
    with pytest.raises(TypeError, match="numeric"):
        rals_jax.classify_launches([["a", "b", "c"]], np.zeros((1, 3)), CFG)


# Slow tier: the float64 sampler's compile (8 s); float64 rollouts are checked in robot/test_time_aware.py.
@pytest.mark.slow
def test_float64_pairs_with_float32():
    """Under x64 the same key draws the same unit draws: the launches agree to float32 rounding."""
    la32 = rals_jax.sample_launches(jax.random.key(0), 200, CFG)
    z32 = rals_jax.unit_noise(jax.random.key(1), 17, CFG.static)
    with jax.enable_x64(True):
        la64 = rals_jax.sample_launches(jax.random.key(0), 200, CFG)
        z64 = rals_jax.unit_noise(jax.random.key(1), 17, CFG.static)
        assert la64.p0.dtype == jnp.float64 and z64[0].dtype == jnp.float64
        out = rals_jax.simulate(jax.random.key(1), la32.take(slice(0, 4)), CFG, "classical")
        assert out.min_distance_m.dtype == jnp.float64  # float32 launches run in the working dtype
        grid = rals_jax.Grid(("classical",), (40.0,), (135.0,), (20,), 4)
        ds = rals_jax.evaluate_grid(grid, CFG, 0, launches=la32.take(slice(0, 4)))
        assert ds["min_distance_m"].dtype == np.float64  # so do the grid's
    for a, b in zip(z32, z64, strict=True):
        np.testing.assert_array_equal(np.asarray(a, np.float64), np.asarray(b))
    d = np.abs(np.asarray(la64.p0) - np.asarray(la32.p0, np.float64)).max(axis=1)
    same = d < 1e-5  # the same attempt: the float32 unit draws, float64 arithmetic after them
    print(f"x64: {int((~same).sum())} of 200 launches take another attempt (validity flips on a boundary)")
    assert same.mean() >= 0.98
    np.testing.assert_allclose(np.asarray(la64.v0)[same], np.asarray(la32.v0, np.float64)[same], atol=1e-5)
    # The time of flight is a reach-grid point: it moves by at most a grid step (about 1 ms).
    np.testing.assert_allclose(np.asarray(la64.tof)[same], np.asarray(la32.tof, np.float64)[same], atol=2e-3)


def test_launches_cast():
    la = rals_jax.sample_launches(jax.random.key(0), 3, CFG)
    assert la.cast() is la
    with jax.enable_x64(True):
        wide = la.cast()
        assert wide.p0.dtype == jnp.float64 and wide.index.dtype == jnp.int32
        np.testing.assert_array_equal(np.asarray(wide.p0), np.asarray(la.p0, np.float64))
    back = wide.cast()
    assert back.p0.dtype == jnp.float32
    np.testing.assert_array_equal(np.asarray(back.p0), np.asarray(la.p0))
