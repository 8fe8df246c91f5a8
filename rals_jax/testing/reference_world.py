"""Slow, obvious, plain-numpy reference of docs/model.md §11 (the less kind world).

This module extends :mod:`rals_jax.testing.reference` (the reference of
§1-§10, reused here by import, never copied) with the parts of §11: air drag
(§11.1), sensing latency (§11.2), frame drops (§11.3), least squares on any
set of samples (§11.4), the Kalman / fused estimators (§11.5), the time-aware
catch point (§11.6) and the method table of §11.7. It is written from
``docs/model.md`` alone, independently of the JAX implementation, for
clarity and not for speed: one episode at a time, explicit Python loops,
float64 numpy. It imports only numpy, math and the §1-§10 reference.

Conventions are those of :mod:`rals_jax.testing.reference`: SI units, the
world frame with x toward the thrower and z up, ``t = 0`` at release, the
constants of ``reference.PAPER`` (dt = 0.01 s, T = 36, L = 20, H = 150,
lookahead 120, catch radius 2 cm) and an optional ``robot`` dict.

Points where §11 leaves room for interpretation are marked ``# AMBIGUOUS:``
with the reading taken here.
"""

import math

import numpy as np

from rals_jax.testing import reference as R

#: Methods accepted by :func:`simulate_episode_world` (docs/model.md §11.7).
METHODS = ("classical", "rals", "oracle", "kalman", "fused", "fused_time")

#: Air density of the drag presets, kg/m^3 (docs/model.md §11.1).
AIR_DENSITY = 1.2

_Z = np.array([0.0, 0.0, 1.0])


# ---------------------------------------------------------------------------
# §11.1 Air drag
# ---------------------------------------------------------------------------


def drag_k(mass_kg, diameter_m, cd, air_density=AIR_DENSITY):
    """Quadratic-drag constant k = rho C_d A / (2 m), A = pi d^2 / 4, in 1/m."""
    area = math.pi * float(diameter_m) ** 2 / 4.0
    return float(air_density) * float(cd) * area / (2.0 * float(mass_kg))


def _derivative(v, k, g):
    """(dp/dt, dv/dt) of the dragged ball: (v, -g z - k |v| v)."""
    speed = math.sqrt(float(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]))
    return v.copy(), -g * _Z - k * speed * v


def _rk4_step(p, v, k, g, h):
    """One classic fourth-order Runge-Kutta step of length h for the state (p, v)."""
    dp1, dv1 = _derivative(v, k, g)
    dp2, dv2 = _derivative(v + 0.5 * h * dv1, k, g)
    dp3, dv3 = _derivative(v + 0.5 * h * dv2, k, g)
    dp4, dv4 = _derivative(v + h * dv3, k, g)
    p_next = p + (h / 6.0) * (dp1 + 2.0 * dp2 + 2.0 * dp3 + dp4)
    v_next = v + (h / 6.0) * (dv1 + 2.0 * dv2 + 2.0 * dv3 + dv4)
    return p_next, v_next


def drag_trajectory(p0, v0, k, dt, H, substeps=4, g=9.81):
    """True dragged flight at the control instants t = j dt, j = 0 .. H.

    Classic RK4 of ``a = -g z - k |v| v`` from the release state (p0, v0),
    ``substeps`` equal sub-steps per dt. Returns (positions (H+1, 3),
    velocities (H+1, 3)); row 0 is the release state itself.
    """
    if int(substeps) < 1:
        raise ValueError(f"substeps must be >= 1, got {substeps!r}")
    p = np.array(p0, dtype=np.float64)
    v = np.array(v0, dtype=np.float64)
    h = float(dt) / int(substeps)
    positions = np.zeros((int(H) + 1, 3))
    velocities = np.zeros((int(H) + 1, 3))
    positions[0] = p
    velocities[0] = v
    for j in range(1, int(H) + 1):
        for _ in range(int(substeps)):
            p, v = _rk4_step(p, v, float(k), float(g), h)
        positions[j] = p
        velocities[j] = v
    return positions, velocities


def _landing_from_positions(positions, dt):
    """First crossing of z = 0 between two instants, linear in z; H dt if none."""
    H = positions.shape[0] - 1
    for j in range(H):
        z_a = float(positions[j, 2])
        z_b = float(positions[j + 1, 2])
        # AMBIGUOUS: "first crossing of z = 0 between two control instants" --
        # we take the first j with z_j > 0 and z_{j+1} <= 0 (a ball exactly on
        # the ground at instant j + 1 lands at (j + 1) dt).
        if z_a > 0.0 and z_b <= 0.0:
            return (j + z_a / (z_a - z_b)) * dt
    return H * dt


def landing_time_drag(p0, v0, k, dt, H, substeps=4, g=9.81):
    """Landing time of the dragged flight (§11.1): first z = 0 crossing, capped at H dt."""
    positions, _ = drag_trajectory(p0, v0, k, dt, H, substeps, g)
    return _landing_from_positions(positions, dt)


# ---------------------------------------------------------------------------
# §11.4 / §11.5 Least squares on any samples, Bayesian (Kalman / fused) fit
# ---------------------------------------------------------------------------


def _fit_axis(times, y, mean, var, sigma):
    """Posterior mean of (p0_a, v0_a) for one axis; returns (theta (2,), ok).

    Model y_j = p0 + v0 t_j + noise (gravity already moved to the left side),
    prior N(mean, diag(var)) with var entries in [0, inf], noise sigma.
    A zero variance fixes its unknown to the prior mean; an infinite one adds
    no prior information; the rest is the Bayesian linear regression of
    §11.5, solved here in the form multiplied through by sigma^2:
    (sigma^2 Lambda0 + sum h h^T) theta = sigma^2 Lambda0 m + sum h y.
    """
    n = len(times)
    n_finite = sum(1 for i in range(2) if math.isfinite(var[i]))
    ok = n + n_finite >= 2
    theta = np.full(2, np.nan)
    if not ok:
        return theta, False

    fixed = [var[i] == 0.0 for i in range(2)]
    free = [i for i in range(2) if not fixed[i]]
    for i in range(2):
        if fixed[i]:
            theta[i] = mean[i]
    if not free:
        return theta, True

    # Residual data once the fixed unknowns are moved to the left side.
    h_rows = [(1.0, float(t)) for t in times]
    resid = []
    for j in range(n):
        r = float(y[j])
        for i in range(2):
            if fixed[i]:
                r -= h_rows[j][i] * mean[i]
        resid.append(r)

    # AMBIGUOUS: sigma = 0 (noise-free data) is outside the Gaussian model of
    # §11.5; in the multiplied form it gives the exact data all the weight
    # (least squares on the free unknowns). It then needs as many samples as
    # free unknowns, else we refuse.
    s2 = float(sigma) ** 2
    if s2 == 0.0 and n < len(free):
        raise ValueError("sigma = 0 with fewer samples than free unknowns")

    sol = _solve_normal(*_normal_equations(h_rows, resid, free, mean, var, s2))
    for a_i, i in enumerate(free):
        theta[i] = sol[a_i]
    return theta, True


def _normal_equations(h_rows, resid, free, mean, var, s2):
    """(A, b) of (sigma^2 Lambda0 + sum h h^T) theta = sigma^2 Lambda0 m + sum h y on the free unknowns.

    ``h_rows`` the (1, t_j) regressors, ``resid`` the data less the fixed unknowns' part (m),
    ``free`` the indices (of p0_a, v0_a) not fixed, ``s2`` = sigma^2 (m^2).
    """
    size = len(free)
    A = np.zeros((size, size))
    b = np.zeros(size)
    for j in range(len(resid)):
        for a_i, i in enumerate(free):
            b[a_i] += h_rows[j][i] * resid[j]
            for b_i, i2 in enumerate(free):
                A[a_i, b_i] += h_rows[j][i] * h_rows[j][i2]
    for a_i, i in enumerate(free):
        if math.isfinite(var[i]):  # 0 < var < inf here
            A[a_i, a_i] += s2 / var[i]
            b[a_i] += s2 / var[i] * mean[i]
    return A, b


def _solve_normal(A, b):
    """The solution of the 1 x 1 or 2 x 2 normal equations A x = b (Cramer's rule for 2 x 2)."""
    if len(b) == 1:
        return np.array([b[0] / A[0, 0]])
    det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    return np.array([(b[0] * A[1, 1] - A[0, 1] * b[1]) / det, (A[0, 0] * b[1] - A[1, 0] * b[0]) / det])


def fit_release(times, positions, prior=None, g=9.81):
    """Known-g fit of the release state from the given (received) samples.

    ``times`` (n,), ``positions`` (n, 3). ``prior`` is None (least squares,
    §11.4) or a tuple ``(mean (6,), variances (6,), sigma (3,))``: the
    release-state prior N(mean, diag(variances)), each variance in
    [0, inf], ordered (p0x, p0y, p0z, v0x, v0y, v0z), and the per-axis noise
    sigma; the result is then the posterior mean of §11.5 (variance inf = no
    prior on that unknown, 0 = the prior mean exactly).

    Returns ``(p0 (3,), v0 (3,), ok)``. ok is True when, on every axis, the
    number of samples plus the number of finite prior variances is >= 2
    (§11.5); an axis that fails it has NaN estimates.
    """
    times = np.asarray(times, dtype=np.float64).reshape(-1)
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    if positions.shape[0] != times.shape[0]:
        raise ValueError("times and positions disagree on the number of samples")
    if prior is None:
        mean = np.zeros(6)
        var = np.full(6, np.inf)
        sigma = np.ones(3)
    else:
        mean, var, sigma = prior
        mean = np.asarray(mean, dtype=np.float64).reshape(6)
        var = np.asarray(var, dtype=np.float64).reshape(6)
        sigma = np.asarray(sigma, dtype=np.float64).reshape(3)
        if np.any(np.isnan(var)) or np.any(var < 0.0):
            raise ValueError(f"prior variances must lie in [0, inf], got {var}")
    p0 = np.full(3, np.nan)
    v0 = np.full(3, np.nan)
    ok_all = True
    for a in range(3):
        y = positions[:, a].copy()
        if a == 2:
            y = y + 0.5 * g * times * times  # move the known gravity term over
        theta, ok = _fit_axis(times, y, (mean[a], mean[3 + a]), (var[a], var[3 + a]), sigma[a])
        p0[a] = theta[0]
        v0[a] = theta[1]
        # AMBIGUOUS: §11.5 defines "ok" per axis; one episode needs one flag,
        # so the returned ok is the conjunction over the three axes.
        ok_all = ok_all and ok
    return p0, v0, bool(ok_all)


# ---------------------------------------------------------------------------
# §11.6 Time-aware catch point
# ---------------------------------------------------------------------------


def arm_time(point, q, vmax, robot=None):
    """min over valid IK solutions q* of max_i |q*_i - q_i| / vmax (inf when unreachable)."""
    qs, valid = R.ik(point, robot)
    q = np.asarray(q, dtype=np.float64)
    best = math.inf
    for i in range(2):
        if valid[i]:
            # AMBIGUOUS: |q*_i - q_i| is the plain difference, not wrapped to
            # (-pi, pi]: the joint box is convex and a joint cannot wrap through
            # its limits (the ceiling's bound of §10).
            t = float(np.max(np.abs(qs[i] - q))) / float(vmax)
            best = min(best, t)
    return best


def select_target_time_aware(p_hat0, v_hat0, k, q, vmax, robot=None):
    """Time-aware target of §11.6 (full search); returns the (3,) point or None.

    Candidates: the reachable predicted positions at m dt, m = max(k+1, 1) ..
    k + lookahead. The target maximises T_ball(m) - T_arm(m) with
    T_ball = (m - k) dt and T_arm from :func:`arm_time`; the earliest m wins
    on ties.
    """
    dt = R.PAPER["dt"]
    best = None
    best_margin = -math.inf
    for m in range(max(k + 1, 1), k + R.PAPER["lookahead"] + 1):
        cand = R.ball_position(p_hat0, v_hat0, m * dt)
        if not R.reachable(cand, robot):
            continue
        margin = (m - k) * dt - arm_time(cand, q, vmax, robot)
        if margin > best_margin:  # strict: first m on ties
            best_margin = margin
            best = cand
    return best


# ---------------------------------------------------------------------------
# The true world of one episode
# ---------------------------------------------------------------------------


def _dragged_world(p0, v0, k_drag, snr_db, robot, substeps):
    """Everything the episode needs about the dragged true flight (§11.1)."""
    dt = R.PAPER["dt"]
    H = R.PAPER["horizon"]
    g = R.PAPER["g"]
    positions, velocities = drag_trajectory(p0, v0, k_drag, dt, H, substeps, g)
    t_land = _landing_from_positions(positions, dt)

    # §5 noise on the dragged positions at k dt, k = 0 .. floor(t_land / dt).
    factor = 10.0 ** (-snr_db / 20.0)
    n = min(int(math.floor(t_land / dt)), H)
    sigma_B = np.zeros(3)
    for c in range(3):
        sigma_B[c] = R.rms(positions[0 : n + 1, c]) * factor

    # Episode end: the last instant in the reach box, plus two periods, or the
    # landing, whichever is first.
    rb = R.PAPER_ROBOT if robot is None else robot
    sh = R.shoulder(rb)
    big_r = rb["l2"] + rb["l3"] + R.PAPER["catch_radius"]
    k_last = None
    for j in range(H + 1):
        x, y, z = positions[j]
        if abs(x - sh[0]) <= big_r and abs(y - sh[1]) <= big_r and z >= sh[2] - big_r:
            k_last = j
    # AMBIGUOUS: a flight with no control instant in the box ends at release
    # (t_out = -inf, like reference.exit_time for a parabola that never
    # enters the band), even if it might clip a corner of the box between
    # two instants. "Plus two periods" is read as: the instants k_last and
    # k_last + 1 still run, the loop stops at k = k_last + 2.
    t_box = -math.inf if k_last is None else (k_last + 2) * dt
    t_out = min(t_box, t_land)

    def true_position(j):
        return positions[j]

    def period_start_state(j):
        return positions[j], velocities[j]

    def target_error(target):
        # Distance to the true path between release and landing: per period,
        # the closest approach of the drag-free parabola of the period's
        # starting state, the last period cut at the landing time.
        best = math.inf
        for j in range(H):
            t_j = j * dt
            if t_j >= t_land:
                break
            span = min(dt, t_land - t_j)
            d = R.distance_to_trajectory(target, positions[j], velocities[j], 0.0, span, n_dense=11)
            best = min(best, d)
        return best

    return true_position, period_start_state, t_land, t_out, sigma_B, target_error


def _paper_world(p0, v0, snr_db, robot):
    """The drag-free world of §1-§10, with reference.py's own functions."""
    dt = R.PAPER["dt"]
    _, sigma_B = R.noise_sigmas(p0, v0, snr_db)
    t_land = R.t_ground(p0, v0)
    t_out = R.exit_time(p0, v0, robot)

    def true_position(j):
        return R.ball_position(p0, v0, j * dt)

    def period_start_state(j):
        t = j * dt
        return R.ball_position(p0, v0, t), R.ball_velocity(v0, t)

    def target_error(target):
        return R.distance_to_trajectory(target, p0, v0, 0.0, t_land)

    return true_position, period_start_state, t_land, t_out, sigma_B, target_error


def latency_samples(latency_s):
    """d = floor(latency_s / dt + 1/2) (§11.2, round half up)."""
    return int(math.floor(float(latency_s) / R.PAPER["dt"] + 0.5))


# ---------------------------------------------------------------------------
# Episode
# ---------------------------------------------------------------------------


def simulate_episode_world(
    p0,
    v0,
    method,
    z_B,
    u_drop,
    snr_db,
    vmax,
    switch_samples,
    release_estimate=None,
    release_var=None,
    drag_k=0.0,
    latency_s=0.0,
    drop_p=0.0,
    prior_scale=1.0,
    robot=None,
    substeps=4,
    trace=False,
):
    """One episode of docs/model.md §1-§11; returns the outcome dict.

    Arguments as :func:`reference.simulate_episode`, plus: ``u_drop`` (H,)
    the drop uniforms (row j - 1 for flight sample j; None = no drops),
    ``release_var`` (6,) the predictor's residual variances (fused methods),
    the world knobs ``drag_k`` (1/m), ``latency_s`` (s), ``drop_p``, the
    fused prior's ``prior_scale``, and ``substeps`` (RK4 sub-steps per dt).
    ``vmax`` is in rad/s.

    Keys: those of :func:`reference.simulate_episode` (caught, catch_time_s,
    catch_step, min_distance_m, start_time_s, cause, last_target), plus
    ``trace`` when ``trace=True``: one dict per control instant run, with
    ``k``, ``held`` (the sample indices the estimator holds), ``estimate``
    ((p0, v0) in use, or None) and ``target`` (after that instant's choice).
    """
    _check_knobs(method, drag_k, latency_s, drop_p, prior_scale)
    rb = R.PAPER_ROBOT if robot is None else robot
    p0 = np.asarray(p0, dtype=np.float64)
    v0 = np.asarray(v0, dtype=np.float64)
    z_B = np.asarray(z_B, dtype=np.float64)
    release, prior_var = _release_inputs(method, release_estimate, release_var, prior_scale)
    world = _world(p0, v0, drag_k, snr_db, rb, substeps)
    received, observation = _flight_samples(world, z_B, u_drop, drop_p)
    d_lat = latency_samples(latency_s)
    S_eff = max(int(switch_samples), 2)
    run = _control_loop(method, world, received, observation, release, prior_var, vmax, d_lat, S_eff, rb, trace)
    out = R.outcome(run, world[5])  # world[5]: target_error
    if trace:
        out["trace"] = run["steps"]
    return out


def _check_knobs(method, drag_k, latency_s, drop_p, prior_scale):
    """Refuse an unknown method or a world knob outside its §11 range (ValueError)."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}")
    if not (drag_k >= 0.0):
        raise ValueError(f"drag_k must be >= 0, got {drag_k!r}")
    if not (0.0 <= latency_s <= 1.0):
        raise ValueError(f"latency_s must lie in [0, 1], got {latency_s!r}")
    if not (0.0 <= drop_p < 1.0):
        raise ValueError(f"drop_p must lie in [0, 1), got {drop_p!r}")
    if not (prior_scale >= 0.0):
        raise ValueError(f"prior_scale must be >= 0, got {prior_scale!r}")


def _release_inputs(method, release_estimate, release_var, prior_scale):
    """(release (6,) [p m, v m/s] or None, prior variances (6,) or None) of the methods that use them.

    rals, oracle and the fused methods need the release estimate; the fused ones also the
    predictor's residual variances, scaled by ``prior_scale`` into the prior's (§11.5).
    """
    release = prior_var = None
    if method in ("rals", "oracle", "fused", "fused_time"):
        if release_estimate is None:
            raise ValueError(f"method {method!r} needs release_estimate")
        release = np.asarray(release_estimate, dtype=np.float64)
    if method in ("fused", "fused_time"):
        if release_var is None:
            raise ValueError(f"method {method!r} needs release_var")
        release_var = np.asarray(release_var, dtype=np.float64).reshape(6)
        # AMBIGUOUS: prior_scale = 0 "trusts the prediction exactly", so it
        # wins over an infinite residual variance (0 * inf would be NaN).
        if prior_scale == 0.0:
            prior_var = np.zeros(6)
        else:
            prior_var = release_var * float(prior_scale)
    return release, prior_var


def _world(p0, v0, drag_k, snr_db, rb, substeps):
    """The episode's world: (true_position, period_start_state, t_land, t_out, sigma_B, target_error).

    AMBIGUOUS: drag_k = 0 uses the exact parabola and reference.py's own
    t_ground / exit_time / noise_sigmas / distance_to_trajectory (the paper,
    episode for episode, §11), not RK4 with k = 0 (exact only to rounding)
    and not the drag rules of §11.1 (linear-in-z landing, instant-based
    episode end), which would differ from the paper by rounding or by an
    extra instant or two after the ball has left the workspace.
    """
    if drag_k == 0.0:
        return _paper_world(p0, v0, snr_db, rb)
    return _dragged_world(p0, v0, float(drag_k), snr_db, rb, substeps)


def _flight_samples(world, z_B, u_drop, drop_p):
    """(received, observation), lists indexed by j = 0 .. H (entry 0 unused).

    Flight samples j = 1 .. H: the ball at j dt plus sigma_B z_B[j - 1] (m);
    received unless u_drop[j - 1] < drop_p.
    AMBIGUOUS: as in reference.py, samples after landing are still produced
    from the continued true flight (for drag: the RK4 integration carried on
    below the ground).
    """
    true_position, sigma_B = world[0], world[4]
    H = R.PAPER["horizon"]
    received = [False] * (H + 1)
    observation = [None] * (H + 1)
    for j in range(1, H + 1):
        lost = u_drop is not None and float(u_drop[j - 1]) < drop_p
        received[j] = not lost
        observation[j] = true_position(j) + sigma_B * z_B[j - 1]
    return received, observation


def _control_loop(method, world, received, observation, release, prior_var, vmax, d_lat, S_eff, rb, trace):
    """The control loop of docs/model.md §8 with §11's estimators, over k = L - T .. H - 1.

    Each instant: 1. the held samples, 2. the estimate in use, 3. the target, 4. the controller,
    5. the catch check. Returns the dict of :func:`reference.outcome`'s ``run`` (caught,
    catch_time s, catch_step, min_distance m, start_time s, target) plus ``steps`` (the trace rows).
    """
    _, period_start_state, t_land, t_out, sigma_B, _ = world
    dt = R.PAPER["dt"]
    q = np.asarray(rb["q0"], dtype=np.float64).copy()
    target = None
    run = {"caught": False, "catch_time": -1.0, "catch_step": -1, "min_distance": math.inf, "start_time": -1.0}
    started = False
    steps = []
    for k in range(R.PAPER["L"] - R.PAPER["T"], R.PAPER["horizon"]):
        t_k = k * dt
        if k >= 0 and t_k >= t_out:
            break
        # 1. observe: the estimator holds the received samples 1 .. k - d.
        held = [j for j in range(1, k - d_lat + 1) if received[j]]
        times = np.array([j * dt for j in held])
        positions = np.array([observation[j] for j in held]).reshape(-1, 3)
        estimate = _estimate(method, k, S_eff, times, positions, release, prior_var, sigma_B)  # 2.
        ee_k = R.fk(q, rb)
        target = _new_target(method, estimate, target, k, q, ee_k, vmax, rb)  # 3.
        if trace:
            steps.append(_trace_row(k, held, estimate, target))
        q_next, qdot = R.command(q, target, vmax, rb)  # 4.
        if not started and np.any(qdot != 0.0):
            started = True
            run["start_time"] = t_k
        # 5. catch check: over [t_k, t_k + dt] the ball follows the drag-free
        # parabola of its true state at t_k (exactly the true path when k = 0).
        if k >= 0 and t_k < t_land:
            ball_p, ball_v = period_start_state(k)
            d, s = R.interval_min_distance(ball_p, ball_v, ee_k, R.fk(q_next, rb))
            if d < run["min_distance"]:
                run["min_distance"] = d
            if d < R.PAPER["catch_radius"]:
                run.update(caught=True, catch_time=t_k + s, catch_step=k)
                break
        q = q_next
    run.update(target=target, steps=steps)
    return run


def _estimate(method, k, S_eff, times, positions, release, prior_var, sigma_B):
    """The (p (3,) m, v (3,) m/s) estimate in use at instant k from the held samples, or None."""
    if method in ("fused", "fused_time"):
        # No switch: the posterior mean whenever it is defined (before any
        # sample, k < 1 or k <= d, it is the prior).
        p_hat, v_hat, ok = fit_release(times, positions, prior=(release, prior_var, sigma_B))
        return (p_hat, v_hat) if ok else None
    if k >= S_eff and len(times) >= 2:
        if method == "kalman":
            # The flight-only filter (P = inf) in batch form: the same
            # estimate as its recursive form, up to rounding (§11.5).
            p_hat, v_hat, ok = fit_release(times, positions)
            return (p_hat, v_hat)
        return R.fit_parabola(times, positions)
    if method in ("rals", "oracle"):
        # AMBIGUOUS: from S_eff on, while latency or drops leave fewer than
        # two held samples, the switch has not happened yet: rals and
        # oracle keep the release estimate (classical and kalman have none).
        return (release[0:3], release[3:6])
    return None


def _new_target(method, estimate, target, k, q, ee_k, vmax, rb):
    """The target after instant k: the estimate's catch point (time-aware for fused_time, §11.6),
    else the previous target."""
    if estimate is not None:
        if method == "fused_time":
            cand = select_target_time_aware(estimate[0], estimate[1], k, q, vmax, rb)
        else:
            cand = R.select_target(estimate[0], estimate[1], k, ee_k, rb)
        if cand is not None:
            return cand
    return target


def _trace_row(k, held, estimate, target):
    """One trace row: instant k, the held sample indices, the estimate and the target (copies)."""
    return {
        "k": k,
        "held": list(held),
        "estimate": None if estimate is None else (np.array(estimate[0]), np.array(estimate[1])),
        "target": None if target is None else np.array(target),
    }
