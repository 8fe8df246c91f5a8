"""KALMAN and FUSED (docs/model.md §11.5) against independent float64 numpy computations.

The estimators run as the simulator drives them: one jitted, vmapped scan
over the flight samples of a batch of episodes, ``update`` applied where a
random "received" mask says so (``jnp.where`` on the state tree). One batch
shape per dtype, so each estimator compiles once per dtype; the priors and
data sets of the tests are runs of those programs. References: numpy
``lstsq`` on the received samples (no prior) and the Bayesian linear
regression per axis by ``numpy.linalg.lstsq`` on the whitened system (var
= 0 components fixed and eliminated, var = inf ones without a prior row).

Tolerances are measured: the errors quoted next to each bound are this
data's maxima (positions ~3.5 m, sigma 1 mm - 4 cm, 0 to 150 samples over
1.5 s, drops up to 95 %). In float32 the largest (3e-6 m) come from the
2-sample episodes, where the rounding of t = j dt and of the gravity term
(~1e-6 m at t ~ 1.4 s) is amplified by the extrapolation to t = 0; the
existing LEAST_SQUARES has twice that (6e-6 m, 7e-6 m/s) on the same runs.
Float32 bounds are 1e-5 (m, m/s): about 3x the measurement and above the
existing estimator's float32 error, far below any sigma. References are fed
the same rounded inputs, so the errors are the estimators' own arithmetic.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rals_jax.config import paper
from rals_jax.estimate.kalman import FUSED, KALMAN
from rals_jax.estimate.least_squares import LEAST_SQUARES, Prior

B = 96  # episodes per batch
N = 150  # flight samples per episode, t = dt ... 1.5 s
DT = 0.01
G = 9.81
GZ = np.array([0.0, 0.0, 1.0])

# Prior variances (m^2 or (m/s)^2) of the mixed cases: exact, ordinary, none;
# and of the extreme ones: exact, denormal (float32), tiny, huge, near the
# float32 maximum, none.
VAR_MIXED = np.array([0.0, 1e-4, 1.0, np.inf])
VAR_EXTREME = np.array([0.0, 1e-40, 1e-30, 1e30, 3e38, np.inf])


@functools.cache
def _scan(update, estimate):
    """Jitted (state0, Y (B, N, 3), mask (B, N), g) -> (p0 (B, 3), v0 (B, 3), ok (B,), state).

    Keyed by the functions: KALMAN and FUSED share theirs, hence one compile.
    """
    cfg = paper()

    def one(s, y, mask, g):
        params = cfg.params.replace(g=g)

        def body(s, x):
            j, yj, m = x
            new = update(s, j, (yj[0], yj[1], yj[2]), params, cfg.static)
            return jax.tree_util.tree_map(lambda a, b: jnp.where(m, a, b), new, s), None

        s, _ = jax.lax.scan(body, s, (jnp.arange(1, N + 1, dtype=jnp.int32), y, mask))
        p, v, ok = estimate(s, N, params, cfg.static)
        return jnp.stack(p), jnp.stack(v), ok, s

    return jax.jit(jax.vmap(one, in_axes=(0, 0, 0, None)))


def _run(est, dtype):
    """(Y (B, N, 3), mask (B, N), prior: 5 (B, 3) arrays) -> (p0, v0 (B, 3) float64, ok (B,), final state)."""
    cfg = paper()
    init = jax.jit(jax.vmap(lambda prior: est.init(prior, cfg.params, cfg.static)))
    scan = _scan(est.update, est.estimate)

    def call(y, mask, prior):
        to = lambda a: jnp.asarray(a, dtype)  # noqa: E731
        s0 = init(Prior(*(tuple(to(f[:, i]) for i in range(3)) for f in prior)))
        p, v, ok, s = scan(s0, to(y), jnp.asarray(mask), to(G))
        return np.asarray(p, np.float64), np.asarray(v, np.float64), np.asarray(ok), s

    return call


def _data(seed: int):
    """Truth, noisy samples, sigmas and masks of a batch: (p0, v0 (B, 3), y (B, N, 3), sigma (B, 3), mask (B, N))."""
    rng = np.random.default_rng(seed)
    p0 = rng.uniform([-1.0, 3.0, 0.5], [1.0, 4.0, 1.5], (B, 3))
    v0 = rng.uniform([-1.0, -5.0, 3.0], [1.0, -2.0, 6.0], (B, 3))
    t = DT * np.arange(1, N + 1)
    truth = p0[:, None] + v0[:, None] * t[None, :, None] - 0.5 * G * t[None, :, None] ** 2 * GZ
    sigma = np.exp(rng.uniform(np.log(1e-3), np.log(4e-2), (B, 3)))
    y = truth + sigma[:, None, :] * rng.standard_normal((B, N, 3))
    # Frame drops at several rates, and episodes with exactly 0, 1, 2, 3 samples.
    drop = rng.choice([0.0, 0.3, 0.7, 0.95], B)
    mask = rng.uniform(size=(B, N)) >= drop[:, None]
    for b, count in enumerate(np.repeat([0, 1, 2, 3], 4)):
        mask[b] = False
        mask[b, rng.choice(N, count, replace=False)] = True
    return p0, v0, truth, y, sigma, mask


def _round(a, dtype):
    return np.asarray(np.asarray(a, dtype), np.float64)


def _lstsq(y, mask):
    """numpy least squares per episode and axis; NaN where fewer than 2 samples."""
    t = DT * np.arange(1, N + 1)
    p, v = np.full((B, 3), np.nan), np.full((B, 3), np.nan)
    for b in range(B):
        tt = t[mask[b]]
        if tt.size < 2:
            continue
        h = np.stack([np.ones_like(tt), tt], 1)
        for i in range(3):
            p[b, i], v[b, i] = np.linalg.lstsq(h, y[b, mask[b], i] + 0.5 * G * tt**2 * GZ[i], rcond=None)[0]
    return p, v


def _posterior(y, mask, prior, min_samples: int = 0):
    """numpy Bayesian posterior mean per episode and axis; NaN where undefined.

    prior: (p, v, var_p, var_v, sigma), each (B, 3). Episodes with fewer than
    ``min_samples`` samples are left NaN: with a huge variance and data of
    rank < 2 the float64 solve is singular although the posterior is not.
    """
    m_p, m_v, var_p, var_v, sigma = prior
    t = DT * np.arange(1, N + 1)
    p, v = np.full((B, 3), np.nan), np.full((B, 3), np.nan)
    for b in range(B):
        tt = t[mask[b]]
        h = np.stack([np.ones_like(tt), tt], 1)
        for i in range(3):
            yc = y[b, mask[b], i] + 0.5 * G * tt**2 * GZ[i]
            m = np.array([m_p[b, i], m_v[b, i]])
            var = np.array([var_p[b, i], var_v[b, i]])
            if tt.size < min_samples or tt.size + np.isfinite(var).sum() < 2:
                continue
            theta = m.copy()
            free = var > 0
            if free.any():
                # Exact components are known: move them to the data side.
                r = yc - h[:, ~free] @ m[~free]
                hf = h[:, free]
                # The whitened regression for theta - m: a prior row
                # sqrt(1/var) e_k (target 0) per finite variance, a data row
                # h / sigma per sample, solved by least squares (better
                # conditioned than the normal equations), columns scaled to
                # unit norm so that a variance of 1e-40 beside the data does
                # not swamp the rest.
                lam = np.where(np.isinf(var[free]), 0.0, 1.0 / var[free])
                rows = np.diag(np.sqrt(lam))[lam > 0]
                a = np.concatenate([rows, hf / sigma[b, i]])
                rhs = np.concatenate([np.zeros(len(rows)), (r - hf @ m[free]) / sigma[b, i]])
                d = 1.0 / np.sqrt((a * a).sum(0))
                theta[free] += d * np.linalg.lstsq(a * d, rhs, rcond=None)[0]
            p[b, i], v[b, i] = theta
    return p, v


def _defined(mask, var_p, var_v):
    """ok as §11.5 defines it: per axis, samples + finite prior variances >= 2, on every axis."""
    n = mask.sum(1)[:, None]
    return (n + np.isfinite(var_p) + np.isfinite(var_v) >= 2).all(1)


def _err(a, ref):
    """Largest |a - ref| over the entries where ref is defined."""
    keep = np.isfinite(ref)
    return float(np.abs(a - ref)[keep].max())


def _finite_tree(tree) -> bool:
    return all(bool(np.isfinite(np.asarray(x)).all()) for x in jax.tree_util.tree_leaves(tree))


def _priors(seed: int, p0, v0, sigma):
    """The prior sets of the tests, each (p, v, var_p, var_v, sigma) of (B, 3) arrays."""
    rng = np.random.default_rng(seed)
    var_p = np.exp(rng.uniform(np.log(1e-6), np.log(1.0), (B, 3)))
    var_v = np.exp(rng.uniform(np.log(1e-4), np.log(10.0), (B, 3)))
    mp = p0 + np.sqrt(var_p) * rng.standard_normal((B, 3))
    mv = v0 + np.sqrt(var_v) * rng.standard_normal((B, 3))
    mixed = [rng.choice(VAR_MIXED, (B, 3)) for _ in range(2)]
    extreme = [rng.choice(VAR_EXTREME, (B, 3)) for _ in range(2)]
    # The 0-, 1-, 2- and 3-sample episodes (_data) each get, on every axis,
    # (var_p, var_v) of kind: both finite, p finite and v none, p exact and
    # v none, none; so each count meets each way to be (un)defined.
    for (vp, vv), (fin_p, fin_v) in ((mixed, (1.0, 1e-4)), (extreme, (1e30, 1e-40))):
        for b in range(16):
            vp[b], vv[b] = [(fin_p, fin_v), (fin_p, np.inf), (0.0, np.inf), (np.inf, np.inf)][b % 4]
    # A prior mean far from the truth where the variance says it is anything.
    junk = rng.uniform(-50.0, 50.0, (B, 3))
    inf = np.full((B, 3), np.inf)
    zero = np.zeros((B, 3))
    return {
        "finite": (mp, mv, var_p, var_v, sigma),
        "inf": (junk, -junk, inf, inf, sigma),
        "zero": (mp, mv, zero, zero, sigma),
        "mixed": (mp, mv, *mixed, sigma),
        "extreme": (mp, mv, *extreme, sigma),
    }


class Case:
    """One dtype's data, priors and estimator runs."""

    def __init__(self, dtype):
        p0, v0, truth, y, sigma, mask = _data(0)
        self.dtype = dtype
        self.p0, self.v0, self.mask = p0, v0, mask
        self.y = _round(y, dtype)
        self.truth = _round(truth, dtype)
        self.priors = {k: tuple(_round(f, dtype) for f in pr) for k, pr in _priors(1, p0, v0, sigma).items()}
        kalman, fused, ls = _run(KALMAN, dtype), _run(FUSED, dtype), _run(LEAST_SQUARES, dtype)
        finite = self.priors["finite"]
        self.kalman = kalman(self.y, mask, finite)
        self.ls = ls(self.y, mask, finite)
        self.fused = {k: fused(self.y, mask, pr) for k, pr in self.priors.items()}
        # Noise-free samples; the fused prior is off the truth, with the
        # camera said to be exact to 10 nm, so its pull is < 1e-12 m.
        self.exact_mask = mask.copy()
        self.exact_mask[:16] = True  # the few-sample episodes: all samples
        self.kalman_exact = kalman(self.truth, self.exact_mask, finite)
        sharp = finite[:4] + (np.full((B, 3), 1e-8),)
        self.sharp = sharp
        self.fused_exact = fused(self.truth, self.exact_mask, sharp)
        self.ref_ls = _lstsq(self.y, mask)
        self.ref_post = {k: _posterior(self.y, mask, pr, 2 if k == "extreme" else 0) for k, pr in self.priors.items()}
        self.ref_sharp = _posterior(self.truth, self.exact_mask, sharp)


@pytest.fixture(scope="module")
def f32():
    return Case(np.float32)


@pytest.fixture(scope="module")
def f64():
    with jax.enable_x64(True):
        return Case(np.float64)


F32_TOL = 1e-5  # m, m/s (see the module docstring)


def test_kalman_is_least_squares_f32(f32):
    p, v, ok, _ = f32.kalman
    rp, rv = f32.ref_ls
    np.testing.assert_array_equal(ok, f32.mask.sum(1) >= 2)
    # Measured: 7.9e-6 m/s at worst (fixed reference, see the module docstring).
    assert _err(p, rp) < F32_TOL
    assert _err(v, rv) < F32_TOL
    # As accurate as the existing float32 least squares run the same way
    # (measured 6.0e-6 m, 6.9e-6 m/s): both are float32 rounding, within 2x
    # of each other, and the same fit to its rounding.
    lp, lv, lok, _ = f32.ls
    np.testing.assert_array_equal(lok, ok)
    assert _err(p, rp) <= 2 * _err(lp, rp)
    assert _err(v, rv) <= 2 * _err(lv, rv)
    assert _err(p, np.where(ok[:, None], lp, np.nan)) < 2 * F32_TOL
    assert _err(v, np.where(ok[:, None], lv, np.nan)) < 2 * F32_TOL


def test_kalman_is_least_squares_f64(f64):
    p, v, ok, _ = f64.kalman
    rp, rv = f64.ref_ls
    np.testing.assert_array_equal(ok, f64.mask.sum(1) >= 2)
    # Measured: 4.7e-15 m, 5.3e-15 m/s (LEAST_SQUARES: 1.3e-14, 1.2e-14).
    assert _err(p, rp) < 1e-12
    assert _err(v, rv) < 1e-12
    lp, lv, _, _ = f64.ls
    assert _err(p, np.where(ok[:, None], lp, np.nan)) < 1e-12
    assert _err(v, np.where(ok[:, None], lv, np.nan)) < 1e-12


@pytest.mark.parametrize("name", ["f32", "f64"])
def test_fused_is_the_bayesian_posterior(name, request):
    c = request.getfixturevalue(name)
    p, v, ok, _ = c.fused["finite"]
    rp, rv = c.ref_post["finite"]
    assert ok.all()  # finite variances: defined from 0 samples
    # Measured f32: 2.6e-6 m, 3.0e-6 m/s; f64: 2.7e-15 m, 3.1e-15 m/s.
    tol = F32_TOL if c.dtype == np.float32 else 1e-12
    assert _err(p, rp) < tol
    assert _err(v, rv) < tol


@pytest.mark.parametrize("name", ["f32", "f64"])
def test_fused_limits(name, request):
    c = request.getfixturevalue(name)
    kp, kv, kok, _ = c.kalman
    # var = inf: the flight-only filter, to the last bit, whatever the prior mean.
    p, v, ok, _ = c.fused["inf"]
    np.testing.assert_array_equal(ok, kok)
    np.testing.assert_array_equal(p, kp)
    np.testing.assert_array_equal(v, kv)
    # var = 0: exactly the prior, whatever the samples.
    p, v, ok, _ = c.fused["zero"]
    assert ok.all()
    np.testing.assert_array_equal(p, c.priors["zero"][0])
    np.testing.assert_array_equal(v, c.priors["zero"][1])
    # No samples: exactly the prior and ok for a finite prior; not ok for none.
    none = c.mask.sum(1) == 0
    assert none.sum() >= 4
    p, v, ok, _ = c.fused["finite"]
    assert ok[none].all()
    np.testing.assert_array_equal(p[none], c.priors["finite"][0][none])
    np.testing.assert_array_equal(v[none], c.priors["finite"][1][none])
    assert not c.fused["inf"][2][none].any()


@pytest.mark.parametrize("name", ["f32", "f64"])
def test_noise_free_samples_give_the_truth(name, request):
    c = request.getfixturevalue(name)
    two = c.exact_mask.sum(1) >= 2
    p, v, ok, _ = c.kalman_exact
    np.testing.assert_array_equal(ok, two)
    # The posterior itself is the truth: the sharp prior's pull is
    # negligible (float32: the rounded samples' own fit, measured 2e-7).
    rp, rv = c.ref_sharp
    pull = 1e-12 if c.dtype == np.float64 else 1e-6
    assert np.abs(rp - c.p0).max() < pull and np.abs(rv - c.v0).max() < pull
    fp, fv, fok, _ = c.fused_exact
    assert fok.all()
    # Measured f32: KALMAN 5.8e-7 m, 8.1e-7 m/s, FUSED 5.9e-7 m, 8.3e-7 m/s
    # (the truth's own float32 rounding, 1e-7 m per sample, included); f64:
    # KALMAN 1.2e-15 m, 1.8e-15 m/s, FUSED 1.4e-13 m, 1.3e-13 m/s (the
    # prior's pull, the reference's too).
    # float32: 1.5e-5 m/s measured on 2-sample episodes extrapolated back to t = 0.
    tol = 2 * F32_TOL if c.dtype == np.float32 else 1e-12
    for est_p, est_v, keep in ((p, v, two), (fp, fv, fok)):
        assert np.abs(est_p - c.p0)[keep].max() < tol
        assert np.abs(est_v - c.v0)[keep].max() < tol


@pytest.mark.parametrize("name", ["f32", "f64"])
@pytest.mark.parametrize("prior", ["mixed", "extreme"])
def test_ok_and_finite_on_edge_cases(name, prior, request):
    c = request.getfixturevalue(name)
    mp, mv, var_p, var_v, _ = c.priors[prior]
    p, v, ok, _ = c.fused[prior]
    n = c.mask.sum(1)
    expect = _defined(c.mask, var_p, var_v)
    np.testing.assert_array_equal(expect[:16], np.array([1, 0, 0, 0, 1, 1, 1, 0] + [1] * 8, bool))
    np.testing.assert_array_equal(ok, expect)
    for run in [c.kalman, c.ls, c.kalman_exact, c.fused_exact, *c.fused.values()]:
        assert _finite_tree(run), "NaN or inf in an estimate or a state"
    # Where defined, the mixes are the posterior (extreme: references from 2
    # samples on). Measured f32: 5.4e-7 m, 8.8e-7 m/s (mixed), 5.4e-7 m,
    # 5.8e-7 m/s (extreme); f64: 9.8e-15 m, 6.6e-15 m/s, 1.3e-15, 1.8e-15.
    rp, rv = c.ref_post[prior]
    ok3 = ok[:, None] & np.ones((1, 3), bool)
    tol = F32_TOL if c.dtype == np.float32 else 1e-12
    assert _err(p, np.where(ok3, rp, np.nan)) < tol
    assert _err(v, np.where(ok3, rv, np.nan)) < tol
    # An exact component is the prior's to the last bit; so is a defined
    # estimate from no sample.
    exact_p, exact_v = ok3 & (var_p == 0), ok3 & (var_v == 0)
    np.testing.assert_array_equal(p[exact_p], mp[exact_p])
    np.testing.assert_array_equal(v[exact_v], mv[exact_v])
    none = ok & (n == 0)
    assert none.any()
    np.testing.assert_array_equal(p[none], mp[none])
    np.testing.assert_array_equal(v[none], mv[none])


def test_float64_is_more_accurate(f32, f64):
    runs = [
        (f32.kalman, f64.kalman, f32.ref_ls, f64.ref_ls),
        (f32.fused["finite"], f64.fused["finite"], f32.ref_post["finite"], f64.ref_post["finite"]),
    ]
    for r32, r64, ref32, ref64 in runs:
        assert r64[0].dtype == np.float64 and r64[3].t_mean.dtype == np.float64
        assert r32[3].t_mean.dtype == np.float32
        for k in range(2):
            assert _err(r64[k], ref64[k]) < 1e-6 * _err(r32[k], ref32[k])
