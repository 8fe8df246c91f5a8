"""Kinematics of the upside-down RRR arm (docs/model.md §2).

q1 turns about the vertical axis; in the arm's plane the radial reach is
``r = l2 sin q2 + l3 sin(q2 + q3)`` and the drop below the shoulder is
``d = l2 cos q2 + l3 cos(q2 + q3)``; ``p = base + (r cos q1, r sin q1, -(l1 + d))``.
Every function broadcasts over leading axes and defaults to the paper's arm.
The array functions (:func:`forward_kinematics`, :func:`jacobian`,
:func:`inverse_kinematics`, :func:`is_reachable`) refuse, before tracing, an
input whose last axis is not 3 (ValueError: JAX would clamp the index and
reuse a component), a non-real one and a ``robot`` that is not a
:class:`~rals_jax.config.RobotParams` (TypeError).
"""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct

from rals_jax.config import Params, RobotParams, paper_robot


def _robot(robot: RobotParams | None) -> RobotParams:
    if robot is None:
        return paper_robot()
    if not isinstance(robot, RobotParams):
        raise TypeError(
            f"robot must be a rals_jax.RobotParams (rals_jax.make_robot) or None (the paper's arm), "
            f"got {type(robot).__name__} {robot!r}"
        )
    return robot


def real_array(x, what: str, sep: str = "; got") -> jnp.ndarray:
    """``x`` as a JAX array of real numbers (floats or integers, not bools or text), else a TypeError.

    ``what`` says what was expected; the message is ``{what}{sep} {what was given}``.
    """
    if isinstance(x, (str, bytes)) or x is None:
        raise TypeError(f"{what}{sep} {type(x).__name__} {x!r}")
    try:
        a = jnp.asarray(x)
    except (TypeError, ValueError) as e:
        raise TypeError(f"{what}{sep} {type(x).__name__} ({e})") from None
    if a.dtype == jnp.bool_ or not (jnp.issubdtype(a.dtype, jnp.floating) or jnp.issubdtype(a.dtype, jnp.integer)):
        raise TypeError(f"{what}{sep} dtype {a.dtype}")
    return a


def _triples(x, name: str, unit: str) -> jnp.ndarray:
    """``x`` as a (..., 3) real array, else a TypeError / ValueError naming ``name``.

    The functions index the last axis as (x, y, z) or (q1, q2, q3); JAX clamps
    an out-of-range index, so a (..., 2) input would silently reuse its last
    component and a (..., 4) one drop its fourth: the shape is checked here.
    """
    what = f"{name} must be a (..., 3) array of real numbers ({unit})"
    a = real_array(x, what, ", got")
    if a.ndim == 0 or a.shape[-1] != 3:
        raise ValueError(f"{what}, got shape {tuple(a.shape)}")
    # Integers as JAX's default float: inverse_kinematics casts the arm's geometry to the input's dtype.
    return a if jnp.issubdtype(a.dtype, jnp.floating) else a.astype(jnp.zeros(()).dtype)


def components(a: jnp.ndarray) -> tuple:
    """(..., 3) array -> (x, y, z) tuple of (...) arrays.

    The hot path works on components so that under ``vmap`` the episode axis
    is the only array axis, which XLA's CPU code vectorises well (a trailing
    axis of 3 does not). Throughout the package, a function named ``*_xyz``
    takes and returns such (x, y, z) component tuples; its array form has
    the plain name (``reach_xyz`` / :func:`is_reachable`).
    """
    return a[..., 0], a[..., 1], a[..., 2]


@struct.dataclass
class ArmKin:
    """Trigonometry of one pose, shared by FK and the Jacobian.

    Attributes: s1, c1 (sin/cos q1), s23, c23 (sin/cos(q2+q3)), r (radial
    reach, m), d (drop below the shoulder, m), ee (end effector components, m).
    """

    s1: jnp.ndarray
    c1: jnp.ndarray
    s23: jnp.ndarray
    c23: jnp.ndarray
    r: jnp.ndarray
    d: jnp.ndarray
    ee: tuple


def arm_kin(q: tuple, robot: RobotParams) -> ArmKin:
    """Pose trigonometry and end effector of joint angles q (components, rad)."""
    l1, l2, l3 = robot.links[0], robot.links[1], robot.links[2]
    s1, c1 = jnp.sin(q[0]), jnp.cos(q[0])
    s2, c2 = jnp.sin(q[1]), jnp.cos(q[1])
    q23 = q[1] + q[2]
    s23, c23 = jnp.sin(q23), jnp.cos(q23)
    r = l2 * s2 + l3 * s23
    d = l2 * c2 + l3 * c23
    b = robot.base
    ee = (b[0] + r * c1, b[1] + r * s1, b[2] - (l1 + d))
    return ArmKin(s1=s1, c1=c1, s23=s23, c23=c23, r=r, d=d, ee=ee)


def jacobian_xyz(kin: ArmKin, robot: RobotParams) -> tuple:
    """Rows of the analytic Jacobian, J[i][j] = dp_i/dq_j (m/rad).

    dr/dq2 = d, dd/dq2 = -r; dr/dq3 = l3 c23, dd/dq3 = -l3 s23; p_z = -(l1 + d).
    """
    l3 = robot.links[2]
    return (
        (-kin.r * kin.s1, kin.d * kin.c1, l3 * kin.c23 * kin.c1),
        (kin.r * kin.c1, kin.d * kin.s1, l3 * kin.c23 * kin.s1),
        (jnp.zeros_like(kin.r), kin.r, l3 * kin.s23),
    )


def forward_kinematics(q: jnp.ndarray, robot: RobotParams | None = None) -> jnp.ndarray:
    """End-effector position.

    Args:
      q: (..., 3) joint angles, rad.
      robot: the arm (default: the paper's).

    Returns:
      (..., 3) position in the world frame, m.

    >>> import numpy as np
    >>> np.round(np.asarray(forward_kinematics(jnp.deg2rad(jnp.array([0.0, 45.0, 90.0])))), 3)
    array([0.424, 0.   , 1.6  ], dtype=float32)
    """
    q = _triples(q, "q", "joint angles, rad")
    return jnp.stack(arm_kin(components(q), _robot(robot)).ee, axis=-1)


def jacobian(q: jnp.ndarray, robot: RobotParams | None = None) -> jnp.ndarray:
    """Analytic Jacobian dp/dq.

    Args:
      q: (..., 3) joint angles, rad.

    Returns:
      (..., 3, 3) with J[..., i, j] = d p_i / d q_j, m/rad.
    """
    q = _triples(q, "q", "joint angles, rad")
    robot = _robot(robot)
    rows = jacobian_xyz(arm_kin(components(q), robot), robot)
    return jnp.stack([jnp.stack(row, axis=-1) for row in rows], axis=-2)


def _wrap(a: jnp.ndarray) -> jnp.ndarray:
    """Angle wrapped to (-pi, pi]."""
    return jnp.pi - jnp.mod(jnp.pi - a, 2 * jnp.pi)


def inverse_kinematics(p: jnp.ndarray, robot: RobotParams | None = None) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Every analytic IK solution of a point, with a validity mask.

    The elbow branch is q3 > 0 (law of cosines); the two solutions are
    ``r = +rho, q1 = atan2(y, x)`` and ``r = -rho, q1 = atan2(y, x) +- pi``
    (wrapped to (-pi, pi]).

    Args:
      p: (..., 3) target positions, m.

    Returns:
      q: (..., 2, 3) joint angles, rad (finite even where invalid).
      valid: (..., 2) bool, the solution exists and lies strictly inside
        the joint limits.
    """
    p = _triples(p, "p", "target positions, m")
    robot = _robot(robot)
    l2, l3 = robot.links[1], robot.links[2]
    rel = p - jnp.asarray(robot.shoulder, p.dtype).reshape((1,) * (p.ndim - 1) + (3,))
    rho = jnp.hypot(rel[..., 0], rel[..., 1])
    d = -rel[..., 2]
    c3 = (rho**2 + d**2 - l2**2 - l3**2) / (2 * l2 * l3)
    exists = jnp.abs(c3) <= 1.0
    q3 = jnp.arccos(jnp.clip(c3, -1.0, 1.0))
    beta = jnp.arctan2(l3 * jnp.sin(q3), l2 + l3 * jnp.cos(q3))
    phi = jnp.arctan2(rel[..., 1], rel[..., 0])
    q1 = jnp.stack([phi, _wrap(phi + jnp.pi)], axis=-1)
    q2 = jnp.stack([_wrap(jnp.arctan2(rho, d) - beta), _wrap(jnp.arctan2(-rho, d) - beta)], axis=-1)
    q3s = jnp.broadcast_to(q3[..., None], q2.shape)
    q = jnp.stack([q1, q2, q3s], axis=-1)
    shape = (1,) * (q.ndim - 1) + (3,)
    lo, hi = jnp.asarray(robot.lower, p.dtype).reshape(shape), jnp.asarray(robot.upper, p.dtype).reshape(shape)
    inside = jnp.all((q > lo) & (q < hi), axis=-1)
    return q, inside & exists[..., None]


def reach_xyz(x, y, z, robot: RobotParams):
    """Reachability of points given by components (elementwise, any shape).

    No trigonometric calls: every angle test is a cosine comparison
    ``cos(q - mid) > cos(half)`` of the limit interval (mid +- half), with
    sin/cos of the IK angles built from the law of cosines. This is the inner
    loop of the catch-point search, so it matters. Components rather than
    (..., 3) arrays keep the batch axis the only axis under ``vmap``, which
    XLA vectorises well (a trailing axis of 3 does not).
    """
    l2, l3 = robot.links[1], robot.links[2]
    lo, hi = robot.lower, robot.upper
    sh = robot.shoulder
    mid = [0.5 * (lo[i] + hi[i]) for i in range(3)]
    half = [0.5 * (hi[i] - lo[i]) for i in range(3)]
    cm = [jnp.cos(m) for m in mid]
    sm = [jnp.sin(m) for m in mid]
    ch = [jnp.cos(h) for h in half]
    rx, ry, d = x - sh[0], y - sh[1], sh[2] - z
    rho2 = rx * rx + ry * ry
    big_d2 = rho2 + d * d
    c3 = (big_d2 - l2 * l2 - l3 * l3) * (0.5 / (l2 * l3))
    # q3 = arccos(c3) in (lo3, hi3), with 0 <= lo3 < hi3 <= pi (make_robot checks it).
    ok3 = (c3 < jnp.cos(lo[2])) & (c3 > jnp.cos(hi[2]))
    # beta = atan2(b, a) is the shoulder-to-end-effector angle off link 2;
    # theta = atan2(rho, d) the target's angle off the downward vertical.
    a = l2 + l3 * c3
    b = l3 * jnp.sqrt(jnp.maximum(1.0 - c3 * c3, 0.0))
    rho = jnp.sqrt(rho2)
    # cos/sin of q2 = +-theta - beta, times D^2 > 0 (so no division):
    # branch +: (d a + rho b, rho a - d b); branch -: (d a - rho b, -(rho a + d b)).
    lim2 = ch[1] * big_d2
    ok2p = (d * a + rho * b) * cm[1] + (rho * a - d * b) * sm[1] > lim2
    ok2m = (d * a - rho * b) * cm[1] - (rho * a + d * b) * sm[1] > lim2
    # cos(q1 - mid1) times rho; straight below the shoulder q1 = 0 (or pi).
    has_rho = rho > 1e-12
    cos1 = jnp.where(has_rho, rx * cm[0] + ry * sm[0], cm[0])
    lim1 = ch[0] * jnp.where(has_rho, rho, 1.0)
    return ok3 & (((cos1 > lim1) & ok2p) | ((-cos1 > lim1) & ok2m))


def is_reachable(p: jnp.ndarray, robot: RobotParams | None = None) -> jnp.ndarray:
    """Whether a point has an IK solution strictly inside the joint limits.

    Same answer as ``inverse_kinematics(p)[1].any(-1)``, computed without
    trigonometric calls (see :func:`reach_xyz`).

    Args:
      p: (..., 3) positions, m.
      robot: the arm (default: the paper's).

    Returns:
      (...) bool.
    """
    return reach_xyz(*components(_triples(p, "p", "positions, m")), _robot(robot))


def _slab(c0, vc, lo, hi):
    """Times where c0 + vc t lies in [lo, hi] as an interval (t_a, t_b)."""
    moving = jnp.abs(vc) > 1e-9
    safe = jnp.where(moving, vc, 1.0)
    ta, tb = (lo - c0) / safe, (hi - c0) / safe
    inside = (c0 >= lo) & (c0 <= hi)
    t_lo = jnp.where(moving, jnp.minimum(ta, tb), jnp.where(inside, -jnp.inf, jnp.inf))
    t_hi = jnp.where(moving, jnp.maximum(ta, tb), jnp.where(inside, jnp.inf, -jnp.inf))
    return t_lo, t_hi


def reach_window_xyz(p, v, params: Params):
    """A time interval that contains every reachable point of a parabola.

    The reachable set lies in the ball of radius l2 + l3 about the shoulder,
    so the parabola can only be reachable while x and y are within that
    radius (linear in t) and z is above the shoulder minus that radius
    (quadratic in t).

    Args:
      p, v: position (m) and velocity (m/s) at t = 0, as (x, y, z) components.

    Returns:
      (t_lo, t_hi), s; empty when t_hi < t_lo.
    """
    robot = params.robot
    s = robot.shoulder
    reach = robot.links[1] + robot.links[2]
    xa, xb = _slab(p[0], v[0], s[0] - reach, s[0] + reach)
    ya, yb = _slab(p[1], v[1], s[1] - reach, s[1] + reach)
    g = params.g
    # g/2 t^2 - v0z t + (z_lo - z0) <= 0 between its roots.
    disc = v[2] ** 2 - 2 * g * (s[2] - reach - p[2])
    sq = jnp.sqrt(jnp.maximum(disc, 0.0))
    za = jnp.where(disc >= 0, (v[2] - sq) / g, jnp.inf)
    zb = jnp.where(disc >= 0, (v[2] + sq) / g, -jnp.inf)
    return jnp.maximum(jnp.maximum(xa, ya), za), jnp.minimum(jnp.minimum(xb, yb), zb)


def reach_window(p0, v0, params: Params):
    """:func:`reach_window_xyz` for (..., 3) arrays."""
    return reach_window_xyz(components(p0), components(v0), params)


def _atan2(y, x):
    """atan2(y, x), rad in [-pi, pi]; a vectorisable polynomial in float32.

    XLA's CPU atan2 is a scalar libm call, ~60 ns an element against ~3 ns
    for this (Cephes' atanf: reduction to |u| <= tan(pi/8), a degree-9 odd
    polynomial; max error 2.7e-7 rad against float64, the same as
    ``jnp.arctan2`` in float32). Other dtypes use ``jnp.arctan2``. Finite
    for finite inputs, 0 at (0, 0); y = -0 gives +pi, not -pi.
    """
    y, x = jnp.asarray(y), jnp.asarray(x)
    if jnp.result_type(y, x) != jnp.float32:
        return jnp.arctan2(y, x)
    ax, ay = jnp.abs(x), jnp.abs(y)
    big, small = jnp.maximum(ax, ay), jnp.minimum(ax, ay)
    a = small / jnp.where(big > 0, big, 1.0)  # in [0, 1]
    red = a > 0.41421356237309503  # tan(pi/8): atan(a) = pi/4 + atan((a - 1)/(a + 1))
    u = jnp.where(red, (a - 1.0) / (a + 1.0), a)
    z = u * u
    r = (((8.05374449538e-2 * z - 1.38776856032e-1) * z + 1.99777106478e-1) * z - 3.33329491539e-1) * z * u + u
    r = jnp.where(red, r + 0.7853981633974483, r)
    r = jnp.where(ay > ax, 1.5707963267948966 - r, r)
    r = jnp.where(x < 0, 3.141592653589793 - r, r)
    return jnp.where(y < 0, -r, r)


def ik_xyz(x, y, z, robot: RobotParams):
    """Both elbow-branch IK solutions of points given by components (elementwise, any shape).

    The solutions of :func:`inverse_kinematics`, in its order: ``a`` faces the
    point (r = +rho, q1 = atan2(y, x)), ``b`` reaches backwards (r = -rho,
    q1 = atan2(y, x) -+ pi, in (-pi, pi]); q3 = arccos(c3) > 0 for both.
    Equal to it up to rounding, with four atan2 calls rather than seven
    transcendental ones: q3 = atan2(sin, cos) of the law of cosines, each q2
    one atan2 of the (cos, sin) pair that :func:`reach_xyz` builds (times
    D^2 > 0) rather than atan2(+-rho, d) - beta then a wrap, and the second
    q1 a shift by pi; in float32 the atan2 is a vectorisable polynomial
    (:func:`_atan2`, 20x faster on CPU than XLA's). This is the inner loop
    of the time-aware catch-point search (one call per candidate instant).

    Args:
      x, y, z: target components, m, any common shape.
      robot: the arm.

    Returns:
      (qa, qb, valid_a, valid_b): qa, qb are (q1, q2, q3) components, rad,
      finite even where invalid; valid_* is bool, the solution exists
      (|c3| <= 1) and every angle lies strictly inside the joint limits.
    """
    l2, l3 = robot.links[1], robot.links[2]
    sh = robot.shoulder
    rx, ry, d = x - sh[0], y - sh[1], sh[2] - z
    rho2 = rx * rx + ry * ry
    c3 = (rho2 + d * d - l2 * l2 - l3 * l3) * (0.5 / (l2 * l3))
    exists = jnp.abs(c3) <= 1.0
    c3 = jnp.clip(c3, -1.0, 1.0)
    s3 = jnp.sqrt(jnp.maximum(1.0 - c3 * c3, 0.0))
    q3 = _atan2(s3, c3)  # arccos(c3), in [0, pi]
    a = l2 + l3 * c3
    b = l3 * s3
    rho = jnp.sqrt(rho2)
    # q2 = +-theta - beta as atan2(sin, cos), both scaled by D^2 (see reach_xyz).
    q2a = _atan2(rho * a - d * b, d * a + rho * b)
    q2b = _atan2(-(rho * a + d * b), d * a - rho * b)
    q1a = _atan2(ry, rx)
    # _wrap(q1a + pi) exactly: q1a in (-pi, pi].
    q1b = jnp.where(q1a > 0, q1a - jnp.pi, q1a + jnp.pi)
    lo, hi = robot.lower, robot.upper
    ok3 = exists & (q3 > lo[2]) & (q3 < hi[2])
    valid_a = ok3 & (q1a > lo[0]) & (q1a < hi[0]) & (q2a > lo[1]) & (q2a < hi[1])
    valid_b = ok3 & (q1b > lo[0]) & (q1b < hi[0]) & (q2b > lo[1]) & (q2b < hi[1])
    return (q1a, q2a, q3), (q1b, q2b, q3), valid_a, valid_b
