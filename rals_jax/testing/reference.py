"""Slow, obvious, plain-numpy reference implementation of the rals_jax system.

This module is an *independent* cross-check of the jitted JAX rollout. It is
written from ``docs/model.md`` and ``docs/algorithm.md`` only, for clarity and
not for speed: one episode at a time, explicit Python loops, float64 numpy.
It never imports jax.

Conventions: SI units (m, s, rad), world frame with x toward the thrower and
z up, gravity ``g`` along -z, ``t = 0`` at the release instant. A ``robot`` is
an optional dict with keys ``base`` (3,), ``l1``, ``l2``, ``l3``, ``lower``
(3,), ``upper`` (3,), ``q0`` (3,); ``None`` means :data:`PAPER_ROBOT`.

Points where ``docs/algorithm.md`` leaves room for interpretation are marked
``# AMBIGUOUS:`` with the reading taken here (always the most literal one).
"""

import math

import numpy as np

# ---------------------------------------------------------------------------
# Constants
# ---------------------------------------------------------------------------

PAPER_ROBOT = {
    "base": np.array([0.0, 0.0, 1.70]),
    "l1": 0.10,
    "l2": 0.30,
    "l3": 0.30,
    "lower": np.deg2rad(np.array([-150.0, -105.0, 0.0])),
    "upper": np.deg2rad(np.array([150.0, 105.0, 135.0])),
    "q0": np.deg2rad(np.array([0.0, 45.0, 90.0])),
}

PAPER = {
    "g": 9.81,
    "dt": 0.01,
    "T": 36,
    "L": 20,
    "horizon": 150,
    "lookahead": 120,
    "catch_radius": 0.02,
    "hold_tol": 0.002,
    "apex_max": 3.0,
    "tof_min": 0.4,
    "tof_max": 1.2,
    "lam0": 0.05,
    "w0": 0.005,
}

# Throw template of docs/algorithm.md (a pendulum arc in the throw's plane).
TEMPLATE = {
    "R": 0.65,  # arc radius, m
    "phi_s": np.deg2rad(-25.0),  # start angle from the downward vertical
    "phi_r": np.deg2rad(40.0),  # release angle
    "alpha": 0.1,  # linear share of the angle profile
    "duration": 0.35,  # (T - 1) * dt, s
}

# Method names accepted by simulate_episode.
METHODS = ("classical", "rals", "oracle")

# Failure-cause codes.
CAUSE_NONE = 0
CAUSE_BAD_PREDICTION = 1
CAUSE_NO_TIME = 2

# Launch-classification codes.
LAUNCH_VALID = 0
LAUNCH_TOO_HIGH = 1
LAUNCH_OUT_OF_REACH = 2
LAUNCH_TOO_SHORT = 3
LAUNCH_TOO_LONG = 4

_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0  # 0.618...


def _robot(robot):
    """Return the robot dict to use (the paper robot when ``robot`` is None)."""
    return PAPER_ROBOT if robot is None else robot


def _shoulder(robot):
    rb = _robot(robot)
    return np.asarray(rb["base"], dtype=np.float64) - np.array([0.0, 0.0, rb["l1"]])


def _wrap_pi(angle):
    """Wrap an angle to the half-open interval (-pi, pi]."""
    return math.pi - ((math.pi - angle) % (2.0 * math.pi))


# ---------------------------------------------------------------------------
# Ballistics
# ---------------------------------------------------------------------------


def ball_position(p0, v0, t):
    """True ball position at time t (scalar) of the parabola through (p0, v0) at t = 0."""
    g = PAPER["g"]
    p0 = np.asarray(p0, dtype=np.float64)
    v0 = np.asarray(v0, dtype=np.float64)
    return p0 + v0 * t - 0.5 * g * t * t * np.array([0.0, 0.0, 1.0])


def ball_velocity(v0, t):
    """True ball velocity at time t (scalar)."""
    g = PAPER["g"]
    return np.asarray(v0, dtype=np.float64) - g * t * np.array([0.0, 0.0, 1.0])


def t_ground(p0, v0):
    """Positive root of z(t) = z0 + v0z t - g t^2 / 2 = 0."""
    g = PAPER["g"]
    z0 = float(p0[2])
    vz = float(v0[2])
    return (vz + math.sqrt(vz * vz + 2.0 * g * z0)) / g


# ---------------------------------------------------------------------------
# Kinematics
# ---------------------------------------------------------------------------


def fk(q, robot=None):
    """Forward kinematics: joint angles q (3,) -> end-effector position (3,)."""
    rb = _robot(robot)
    q1, q2, q3 = float(q[0]), float(q[1]), float(q[2])
    l1, l2, l3 = rb["l1"], rb["l2"], rb["l3"]
    r = l2 * math.sin(q2) + l3 * math.sin(q2 + q3)
    d = l2 * math.cos(q2) + l3 * math.cos(q2 + q3)
    base = np.asarray(rb["base"], dtype=np.float64)
    return base + np.array([r * math.cos(q1), r * math.sin(q1), -(l1 + d)])


def jacobian(q, robot=None):
    """Analytic Jacobian dp/dq (3, 3) of :func:`fk`.

    With r and d as in fk: dr/dq2 = d, dd/dq2 = -r, dr/dq3 = l3 cos(q2+q3),
    dd/dq3 = -l3 sin(q2+q3); p_z = base_z - l1 - d.
    """
    rb = _robot(robot)
    q1, q2, q3 = float(q[0]), float(q[1]), float(q[2])
    l2, l3 = rb["l2"], rb["l3"]
    s23 = math.sin(q2 + q3)
    c23 = math.cos(q2 + q3)
    r = l2 * math.sin(q2) + l3 * s23
    d = l2 * math.cos(q2) + l3 * c23
    c1 = math.cos(q1)
    s1 = math.sin(q1)
    J = np.zeros((3, 3))
    # column 1: d/dq1
    J[0, 0] = -r * s1
    J[1, 0] = r * c1
    J[2, 0] = 0.0
    # column 2: d/dq2
    J[0, 1] = d * c1
    J[1, 1] = d * s1
    J[2, 1] = r
    # column 3: d/dq3
    J[0, 2] = l3 * c23 * c1
    J[1, 2] = l3 * c23 * s1
    J[2, 2] = l3 * s23
    return J


def _within_limits(q, robot=None):
    rb = _robot(robot)
    lower = np.asarray(rb["lower"], dtype=np.float64)
    upper = np.asarray(rb["upper"], dtype=np.float64)
    for i in range(3):
        if not (lower[i] < q[i] < upper[i]):
            return False
    return True


def ik(p, robot=None):
    """Analytic inverse kinematics of docs/algorithm.md.

    Returns ``(qs, valid)``: qs (2, 3) are the two candidate solutions in the
    order (r = +rho, r = -rho); valid (2,) says which lie strictly inside the
    joint limits.
    """
    rb = _robot(robot)
    l2, l3 = rb["l2"], rb["l3"]
    rel = np.asarray(p, dtype=np.float64) - _shoulder(rb)
    rho = math.sqrt(rel[0] ** 2 + rel[1] ** 2)
    d = -rel[2]
    D2 = rho * rho + d * d
    cos_q3 = (D2 - l2 * l2 - l3 * l3) / (2.0 * l2 * l3)
    # AMBIGUOUS: algorithm.md does not say what happens when |cos q3| > 1
    # (point beyond the arm's reach, or closer than |l2 - l3| to the
    # shoulder). We clip cos q3 to [-1, 1] to keep the returned angles finite
    # and mark both solutions invalid.
    in_range = -1.0 <= cos_q3 <= 1.0
    q3 = math.acos(min(1.0, max(-1.0, cos_q3)))
    beta = math.atan2(l3 * math.sin(q3), l2 + l3 * math.cos(q3))
    a = math.atan2(rel[1], rel[0])

    qs = np.zeros((2, 3))
    valid = np.zeros(2, dtype=bool)

    # Solution 0: r = +rho, q1 = atan2(rel_y, rel_x).
    r = rho
    q1 = a
    q2 = _wrap_pi(math.atan2(r, d) - beta)
    qs[0] = (q1, q2, q3)

    # Solution 1: r = -rho, q1 = atan2 +- pi, the sign that lands in (-pi, pi].
    r = -rho
    q1 = a - math.pi if a > 0.0 else a + math.pi
    q2 = _wrap_pi(math.atan2(r, d) - beta)
    qs[1] = (q1, q2, q3)

    for i in range(2):
        valid[i] = in_range and _within_limits(qs[i], rb)
    return qs, valid


def reachable(p, robot=None):
    """True when at least one IK solution of p is inside the joint limits."""
    _, valid = ik(p, robot)
    return bool(valid[0] or valid[1])


# ---------------------------------------------------------------------------
# Launches (docs/model.md §3)
# ---------------------------------------------------------------------------


def sample_uniform_launch(u):
    """Map uniforms u (>= 6 numbers in [0, 1)) to a launch (p0, v0, t_f).

    u[0..5] -> x_i, y_i, z_i, x_f, y_f, t_f in that order; z_f = 0; the rest
    of u is unused.
    """
    g = PAPER["g"]
    u = np.asarray(u, dtype=np.float64)
    x_i = 3.5 + 0.25 * u[0]
    y_i = -0.1 + 0.2 * u[1]
    z_i = 0.8 + 0.6 * u[2]
    x_f = -3.0 + 3.0 * u[3]
    y_f = -1.0 + 2.0 * u[4]
    t_f = 0.5 + 1.0 * u[5]
    p_i = np.array([x_i, y_i, z_i])
    p_f = np.array([x_f, y_f, 0.0])
    v0 = (p_f - p_i) / t_f + np.array([0.0, 0.0, g * t_f / 2.0])
    return p_i, v0, float(t_f)


def classify_launch(p0, v0, robot=None, dt_check=1e-3):
    """Classify a launch; returns (code, tof).

    Codes: 0 valid, 1 too_high, 2 out_of_reach, 3 too_short, 4 too_long.
    tof is the time of the reachable point of the flight with the smallest
    horizontal distance to the robot axis (nan when too high / out of reach).
    """
    g = PAPER["g"]
    p0 = np.asarray(p0, dtype=np.float64)
    v0 = np.asarray(v0, dtype=np.float64)

    # 1. too high
    apex = p0[2] + max(v0[2], 0.0) ** 2 / (2.0 * g)
    if apex > PAPER["apex_max"]:
        return LAUNCH_TOO_HIGH, float("nan")

    # 2./3. scan the flight on a dense grid.
    tg = t_ground(p0, v0)
    # AMBIGUOUS: "a time grid of spacing <= 2 ms over [0, t_ground]" -- we use
    # t_j = j * dt_check, j = 0 .. floor(t_ground / dt_check) (t_ground itself
    # is not added; the ground point is far from the workspace anyway).
    n = int(math.floor(tg / dt_check))
    best_t = None
    best_rho = math.inf
    for j in range(n + 1):
        t = j * dt_check
        p = ball_position(p0, v0, t)
        if reachable(p, robot):
            rho = math.sqrt(p[0] ** 2 + p[1] ** 2)
            if rho < best_rho:  # strict: the first (earliest) point on ties
                best_rho = rho
                best_t = t
    if best_t is None:
        return LAUNCH_OUT_OF_REACH, float("nan")
    if best_t < PAPER["tof_min"]:
        return LAUNCH_TOO_SHORT, float(best_t)
    if best_t > PAPER["tof_max"]:
        return LAUNCH_TOO_LONG, float(best_t)
    return LAUNCH_VALID, float(best_t)


# ---------------------------------------------------------------------------
# Throw synthesis (docs/model.md §4)
# ---------------------------------------------------------------------------


def _template(tau):
    """Template hand position (u, w) relative to release and its time derivative."""
    R = TEMPLATE["R"]
    phi_s = TEMPLATE["phi_s"]
    phi_r = TEMPLATE["phi_r"]
    alpha = TEMPLATE["alpha"]
    dur = TEMPLATE["duration"]
    phi = phi_s + (phi_r - phi_s) * (alpha * tau + (1.0 - alpha) * tau**3)
    dphi_dt = (phi_r - phi_s) * (alpha + 3.0 * (1.0 - alpha) * tau**2) / dur
    u = R * (math.sin(phi) - math.sin(phi_r))
    w = R * (-math.cos(phi) + math.cos(phi_r))
    du = R * math.cos(phi) * dphi_dt
    dw = R * math.sin(phi) * dphi_dt
    return u, w, du, dw


def synthesize_throw(p0, v0):
    """Synthesized throw (T, 6): rows a = 0..T-1 at t = (a - (T-1)) dt; pos xyz, vel xyz.

    The last row is exactly (p0, v0).
    """
    T = PAPER["T"]
    dt = PAPER["dt"]
    dur = TEMPLATE["duration"]
    p0 = np.asarray(p0, dtype=np.float64)
    v0 = np.asarray(v0, dtype=np.float64)

    psi = math.atan2(v0[1], v0[0])
    _, _, du_r, dw_r = _template(1.0)
    speed_template = math.sqrt(du_r**2 + dw_r**2)
    k_scale = float(np.linalg.norm(v0)) / speed_template
    v_template_release = k_scale * np.array([du_r * math.cos(psi), du_r * math.sin(psi), dw_r])
    dv = v0 - v_template_release

    out = np.zeros((T, 6))
    for a in range(T):
        t = (a - (T - 1)) * dt
        tau = (t + dur) / dur
        u, w, du, dw = _template(tau)
        pos = p0 + k_scale * np.array([u * math.cos(psi), u * math.sin(psi), w])
        vel = k_scale * np.array([du * math.cos(psi), du * math.sin(psi), dw])
        # polynomial correction c(tau) = dv * dur * tau^3 (tau - 1)
        pos = pos + dv * dur * tau**3 * (tau - 1.0)
        vel = vel + dv * (4.0 * tau**3 - 3.0 * tau**2)
        out[a, 0:3] = pos
        out[a, 3:6] = vel
    return out


# ---------------------------------------------------------------------------
# Noise (docs/model.md §5)
# ---------------------------------------------------------------------------


def _rms(x):
    x = np.asarray(x, dtype=np.float64)
    return math.sqrt(float(np.mean(x * x)))


def noise_sigmas(p0, v0, snr_db):
    """'Measured'-SNR noise levels: (sigma_A (6,), sigma_B (3,))."""
    dt = PAPER["dt"]
    factor = 10.0 ** (-snr_db / 20.0)

    throw = synthesize_throw(p0, v0)
    sigma_A = np.zeros(6)
    for c in range(6):
        sigma_A[c] = _rms(throw[:, c]) * factor

    tg = t_ground(p0, v0)
    # AMBIGUOUS: floor(t_ground / dt) is taken in plain float arithmetic;
    # when t_ground is (numerically) a multiple of dt the count can differ by
    # one between implementations.
    n = int(math.floor(tg / dt))
    positions = np.zeros((n + 1, 3))
    for k in range(n + 1):
        positions[k] = ball_position(p0, v0, k * dt)
    sigma_B = np.zeros(3)
    for c in range(3):
        sigma_B[c] = _rms(positions[:, c]) * factor
    return sigma_A, sigma_B


# ---------------------------------------------------------------------------
# Estimation (docs/model.md §7)
# ---------------------------------------------------------------------------


def fit_parabola(times, positions):
    """Known-g least-squares parabola through (times, positions); returns (p0, v0) at t = 0.

    Unknowns (p0x, p0y, p0z, v0x, v0y, v0z); each sample gives 3 rows of a
    stacked (3n, 6) design solved with np.linalg.lstsq.
    """
    g = PAPER["g"]
    times = np.asarray(times, dtype=np.float64)
    positions = np.asarray(positions, dtype=np.float64)
    n = times.shape[0]
    A = np.zeros((3 * n, 6))
    b = np.zeros(3 * n)
    for i in range(n):
        t = times[i]
        for j in range(3):
            row = 3 * i + j
            A[row, j] = 1.0
            A[row, 3 + j] = t
            b[row] = positions[i, j]
            if j == 2:
                b[row] += 0.5 * g * t * t  # move the known gravity term over
    x, *_ = np.linalg.lstsq(A, b, rcond=None)
    return x[0:3].copy(), x[3:6].copy()


# ---------------------------------------------------------------------------
# Catch point and control (docs/model.md §8)
# ---------------------------------------------------------------------------


def select_target(p_hat0, v_hat0, k, ee, robot=None):
    """Closest reachable predicted ball position among m in [max(k+1, 1), k+lookahead].

    Returns the (3,) target or None when no candidate is reachable; the first
    m wins on ties.
    """
    dt = PAPER["dt"]
    ee = np.asarray(ee, dtype=np.float64)
    m_first = max(k + 1, 1)
    m_last = k + PAPER["lookahead"]
    best = None
    best_dist = math.inf
    for m in range(m_first, m_last + 1):
        # AMBIGUOUS: candidates are not restricted to t <= the estimate's
        # landing time; below-ground predictions are simply unreachable.
        cand = ball_position(p_hat0, v_hat0, m * dt)
        if not reachable(cand, robot):
            continue
        dist = float(np.linalg.norm(cand - ee))
        if dist < best_dist:  # strict: first m on ties
            best_dist = dist
            best = cand
    return best


def controller_step(q, target, vmax, robot=None):
    """One control step; returns (q_next (3,), qdot (3,)).

    qdot is the commanded joint velocity (before the joint-limit clip).
    """
    rb = _robot(robot)
    dt = PAPER["dt"]
    lam0 = PAPER["lam0"]
    w0 = PAPER["w0"]
    q = np.asarray(q, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)

    e = target - fk(q, rb)
    e_norm = float(np.linalg.norm(e))
    if e_norm < PAPER["hold_tol"]:
        return q.copy(), np.zeros(3)

    J = jacobian(q, rb)
    w = abs(float(np.linalg.det(J)))
    if w < w0:
        lam2 = lam0**2 * (1.0 - (w / w0) ** 2)
    else:
        lam2 = 0.0
    J_pinv = J.T @ np.linalg.inv(J @ J.T + lam2 * np.eye(3))
    qdot = J_pinv @ (e / e_norm)

    biggest = float(np.max(np.abs(qdot)))
    if biggest == 0.0:  # degenerate: no joint motion helps; never divide by 0
        return q.copy(), np.zeros(3)
    qdot = qdot * (vmax / biggest)

    step = float(np.linalg.norm(J @ qdot)) * dt
    if step > e_norm:
        qdot = qdot * (e_norm / step)

    lower = np.asarray(rb["lower"], dtype=np.float64)
    upper = np.asarray(rb["upper"], dtype=np.float64)
    q_next = np.clip(q + qdot * dt, lower, upper)
    return q_next, qdot


# ---------------------------------------------------------------------------
# Closest approach helpers
# ---------------------------------------------------------------------------


def _golden_min(f, a, b, tol=1e-13, max_iter=200):
    """Golden-section search for a minimum of f on [a, b]; returns (x, f(x))."""
    c = b - _GOLDEN * (b - a)
    d = a + _GOLDEN * (b - a)
    fc = f(c)
    fd = f(d)
    for _ in range(max_iter):
        if abs(b - a) <= tol:
            break
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - _GOLDEN * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + _GOLDEN * (b - a)
            fd = f(d)
    x = 0.5 * (a + b)
    return x, f(x)


def _dense_then_golden(f, a, b, n_dense):
    """Minimise f on [a, b]: dense sampling, then golden section around the best sample."""
    xs = np.linspace(a, b, n_dense)
    vals = np.array([f(x) for x in xs])
    j = int(np.argmin(vals))
    lo = xs[max(j - 1, 0)]
    hi = xs[min(j + 1, n_dense - 1)]
    x_ref, f_ref = _golden_min(f, lo, hi)
    if f_ref <= vals[j]:
        return x_ref, f_ref
    return float(xs[j]), float(vals[j])


def interval_min_distance(ball_p, ball_v, ee0, ee1):
    """Closest ball / end-effector distance over s in [0, dt]; returns (dist, s).

    Ball: ball_p + ball_v s - g s^2/2 z; end effector linear from ee0 to ee1.
    Dense sampling (201 points) followed by golden-section refinement.
    """
    dt = PAPER["dt"]
    ball_p = np.asarray(ball_p, dtype=np.float64)
    ball_v = np.asarray(ball_v, dtype=np.float64)
    ee0 = np.asarray(ee0, dtype=np.float64)
    ee1 = np.asarray(ee1, dtype=np.float64)

    def dist(s):
        ball = ball_position(ball_p, ball_v, s)
        ee = ee0 + (ee1 - ee0) * (s / dt)
        return float(np.linalg.norm(ball - ee))

    s, d = _dense_then_golden(dist, 0.0, dt, 201)
    return float(d), float(s)


def distance_to_trajectory(point, p0, v0, t0, t1, n_dense=2001):
    """Smallest distance from a point to the true parabola over t in [t0, t1]."""
    point = np.asarray(point, dtype=np.float64)

    def dist(t):
        return float(np.linalg.norm(ball_position(p0, v0, t) - point))

    _, d = _dense_then_golden(dist, t0, t1, n_dense)
    return float(d)


# ---------------------------------------------------------------------------
# Episode (the control loop of docs/algorithm.md)
# ---------------------------------------------------------------------------


def exit_time(p0, v0, robot=None):
    """Time after which the ball can never again be within the catch radius of
    any reachable point (docs/algorithm.md, "Episode end").

    Every reachable point is within R = l2 + l3 of the shoulder, so the ball
    can only be caught while |x - sx| <= R + c, |y - sy| <= R + c and
    z >= sz - (R + c) (c the catch radius). Returns the end of that time
    interval, capped at the landing time.
    """
    rb = _robot(robot)
    sh = _shoulder(rb)
    big_r = rb["l2"] + rb["l3"] + PAPER["catch_radius"]
    g = PAPER["g"]
    t_end = t_ground(p0, v0)
    for axis in (0, 1):
        if abs(v0[axis]) > 1e-9:
            t_a = (sh[axis] - big_r - p0[axis]) / v0[axis]
            t_b = (sh[axis] + big_r - p0[axis]) / v0[axis]
            t_end = min(t_end, max(t_a, t_b))
        elif abs(p0[axis] - sh[axis]) > big_r:
            return -math.inf
    # z(t) >= sz - R: between the roots of g/2 t^2 - v0z t + (sz - R - z0) = 0.
    disc = v0[2] ** 2 - 2 * g * (sh[2] - big_r - p0[2])
    if disc < 0:
        return -math.inf
    t_end = min(t_end, (v0[2] + math.sqrt(disc)) / g)
    return t_end


def simulate_episode(p0, v0, method, z_B, snr_db, vmax, switch_samples, release_estimate=None, robot=None):
    """Run one episode and return its outcome dict.

    Keys: caught, catch_time_s, catch_step, min_distance_m, start_time_s,
    cause, last_target.
    """
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}")
    rb = _robot(robot)
    p0 = np.asarray(p0, dtype=np.float64)
    v0 = np.asarray(v0, dtype=np.float64)
    z_B = np.asarray(z_B, dtype=np.float64)
    release = _release_prior(method, release_estimate)
    _, sigma_B = noise_sigmas(p0, v0, snr_db)
    S_eff = max(int(switch_samples), 2)
    run = _control_loop(p0, v0, z_B, sigma_B, method, release, vmax, S_eff, rb, robot)
    return _outcome(run, lambda target: distance_to_trajectory(target, p0, v0, 0.0, t_ground(p0, v0)))


def _release_prior(method, release_estimate):
    """(rel_p (3,) m, rel_v (3,) m/s): the release state rals / oracle move on before S samples; else None."""
    if method not in ("rals", "oracle"):
        return None
    if release_estimate is None:
        raise ValueError(f"method {method!r} needs release_estimate")
    release_estimate = np.asarray(release_estimate, dtype=np.float64)
    return release_estimate[0:3], release_estimate[3:6]


def _control_loop(p0, v0, z_B, sigma_B, method, release, vmax, S_eff, rb, robot):
    """The control loop of docs/algorithm.md over instants k = L - T .. H - 1 (k < 0: the throw).

    Each instant: 1. observe flight sample k, 2. the estimate in use, 3. the target,
    4. the controller, 5. the catch check over [t_k, t_k + dt].

    Returns:
      dict: caught, catch_time (s), catch_step, min_distance (m), start_time (s), target ((3,) or None).
    """
    dt = PAPER["dt"]
    tg = t_ground(p0, v0)
    q = np.asarray(rb["q0"], dtype=np.float64).copy()
    target = None
    sample_times = []
    sample_positions = []
    run = {"caught": False, "catch_time": -1.0, "catch_step": -1, "min_distance": math.inf, "start_time": -1.0}
    started = False  # start times can be negative (rals), so keep a flag

    # docs/model.md §8: the episode also ends "when the ball can no longer reach
    # the workspace" (docs/algorithm.md, "Episode end").
    t_out = exit_time(p0, v0, robot)
    for k in range(PAPER["L"] - PAPER["T"], PAPER["horizon"]):
        t_k = k * dt
        if k >= 0 and t_k >= t_out:
            break
        if k >= 1:  # 1. observe flight sample k
            sample_times.append(k * dt)
            sample_positions.append(_flight_sample(p0, v0, sigma_B, z_B, k))
        estimate = _estimate_in_use(k, S_eff, sample_times, sample_positions, method, release)  # 2.
        ee_k = fk(q, rb)
        target = _new_target(estimate, target, k, ee_k, rb)  # 3.
        q_next, qdot = _command(q, target, vmax, rb)  # 4.
        # AMBIGUOUS: "first instant with q-dot != 0" -- we test the commanded
        # q-dot (after vmax / overshoot scaling, before the joint-limit clip).
        if not started and np.any(qdot != 0.0):
            started = True
            run["start_time"] = t_k
        if k >= 0 and t_k < tg:  # 5. catch check (see _interval_check)
            d, s = _interval_check(p0, v0, t_k, ee_k, fk(q_next, rb))
            if d < run["min_distance"]:
                run["min_distance"] = d
            if d < PAPER["catch_radius"]:
                run.update(caught=True, catch_time=t_k + s, catch_step=k)
                break
        q = q_next
    run["target"] = target
    return run


def _flight_sample(p0, v0, sigma_B, z_B, k):
    """Flight sample k >= 1 (m): truth(k dt) + sigma_B z_B[k - 1].

    AMBIGUOUS: samples after landing (k*dt > t_ground) are still generated from
    the continued parabola (the brief's literal rule "flight sample k (1..150)
    is truth(k*dt) + sigma_B z_B[k-1]").
    """
    return ball_position(p0, v0, k * PAPER["dt"]) + sigma_B * z_B[k - 1]


def _estimate_in_use(k, S_eff, sample_times, sample_positions, method, release):
    """The (p, v) estimate at instant k: least squares from S_eff samples on, before that the
    release state (rals, oracle) or nothing (None)."""
    if k >= S_eff:
        return fit_parabola(np.array(sample_times), np.array(sample_positions))
    if method in ("rals", "oracle"):
        return release
    return None


def _new_target(estimate, target, k, ee_k, rb):
    """The target after instant k: the estimate's selected catch point, else the previous target."""
    if estimate is not None:
        cand = select_target(estimate[0], estimate[1], k, ee_k, rb)
        if cand is not None:
            return cand
    return target


def _command(q, target, vmax, rb):
    """(q_next (3,) rad, commanded qdot (3,) rad/s): the controller step; no target -> stand still."""
    if target is None:
        return q.copy(), np.zeros(3)
    return controller_step(q, target, vmax, rb)


def _interval_check(p0, v0, t_k, ee_k, ee_next):
    """(distance m, s in [0, dt]): the closest approach over the flight interval [t_k, t_k + dt].

    AMBIGUOUS: "flight intervals past t_ground are ignored" -- the caller checks
    the interval [t_k, t_k + dt] whenever t_k < t_ground, over the whole
    interval (the straddling last interval included); the ball near the
    ground is >= 1 m from any reachable point, so this cannot change
    a catch and cannot set min_distance_m.
    """
    return interval_min_distance(ball_position(p0, v0, t_k), ball_velocity(v0, t_k), ee_k, ee_next)


def _outcome(run, target_error):
    """The outcome dict of a finished control loop ``run`` (see :func:`_control_loop`).

    The cause: none (caught), bad prediction (no target, or ``target_error(target)``, the last
    target's distance to the true path in m, above the catch radius), else no time.
    """
    target = run["target"]
    if run["caught"]:
        cause = CAUSE_NONE
    elif target is None:
        cause = CAUSE_BAD_PREDICTION
    else:
        cause = CAUSE_BAD_PREDICTION if target_error(target) > PAPER["catch_radius"] else CAUSE_NO_TIME
    return {
        "caught": bool(run["caught"]),
        "catch_time_s": float(run["catch_time"]),
        "catch_step": int(run["catch_step"]),
        "min_distance_m": float(run["min_distance"]),
        "start_time_s": float(run["start_time"]),
        "cause": int(cause),
        "last_target": None if target is None else np.array(target),
    }


#: Public names of the helpers the §11 reference (reference_world.py) builds on.
shoulder = _shoulder
rms = _rms
command = _command
outcome = _outcome
