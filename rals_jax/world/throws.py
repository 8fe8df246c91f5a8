"""Throw synthesis: the thrower's hand path before release (docs/model.md §4).

We have no VICON recording, so the package ships a *demonstration template*
as data (:data:`TEMPLATE`): an underarm pendulum swing of the hand about a
virtual shoulder, radius 0.65 m (a human arm), from 25 deg behind the
vertical to 40 deg in front of it. The swing angle follows
``phi(tau) = phi_start + (phi_release - phi_start) (alpha tau + (1 - alpha) tau^3)``
for normalised time tau in [0, 1]: the hand starts almost at rest (alpha =
0.1), speeds up monotonically (phi'' >= 0), stays below the shoulder, and is
rising at 40 deg at release. Its release speed is about 5.9 m/s, the middle
of the launch box's speeds, so the scaling below stays moderate.

A throw for a launch (P_i, v0) is the template rotated about z into the
vertical plane of v0's horizontal part, scaled about its release point to
release speed |v0|, translated to end at P_i, plus a per-coordinate
polynomial ``c(tau) = dv * D * tau^3 (tau - 1)`` (D the throw duration,
dv = v0 minus the scaled template's release velocity) with
c = c' = c'' = 0 at the first sample and c(1) = 0, c'(1) = dv at release. The
hand path therefore ends exactly in the release state; velocities are the
analytic derivative, not finite differences.

Throw variability (docs/model.md §11.9): with ``params.throw_var`` = s > 0
every throw draws its own swing from five unit normals ``eps`` (per launch,
common across cells): radius ``R exp(0.10 s e0)``, start angle ``phi_s + 8
deg s e1``, release angle ``phi_r + 8 deg s e2``, speed profile ``alpha
exp(0.5 s e3)`` and swing duration ``D exp(0.15 s e4)`` (a longer swing
started before the first sample, a shorter one from rest). s = 0 selects
the template itself (equal to float32 rounding: XLA fuses the combined
program differently, 1 ulp in 14 % of the entries).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from rals_jax.config import Config, StaticConfig
from rals_jax.robot.kinematics import real_array

TEMPLATE = {
    "radius_m": 0.65,
    "phi_start_deg": -25.0,
    "phi_release_deg": 40.0,
    "alpha": 0.1,
}


#: Spreads of the per-throw swing at ``throw_var`` = 1 (docs/model.md §11.9).
VARIABILITY = {
    "radius_log_sd": 0.10,
    "phi_start_sd_deg": 8.0,
    "phi_release_sd_deg": 8.0,
    "alpha_log_sd": 0.5,
    "duration_log_sd": 0.15,
}
#: Unit normal draws per throw that set its swing.
SHAPE_DRAWS = 5


def varied_template(static: StaticConfig, eps: jnp.ndarray, level, dtype=None):
    """The template with one throw's own swing (docs/model.md §11.9), at the T throw instants.

    Args:
      eps: (5,) unit normal draws of the throw; level: the variability s >= 0.

    Returns:
      (pos (T, 2), vel (T, 2)) as :func:`template`, m and m/s.
    """
    dtype = jnp.zeros(()).dtype if dtype is None else dtype
    n = static.throw_samples
    dur = (n - 1) * static.dt
    tau = jnp.linspace(0.0, 1.0, n, dtype=dtype)
    v, s = VARIABILITY, jnp.asarray(level, dtype)
    eps = jnp.asarray(eps, dtype)
    rad = TEMPLATE["radius_m"] * jnp.exp(s * v["radius_log_sd"] * eps[0])
    ps = math.radians(TEMPLATE["phi_start_deg"]) + s * math.radians(v["phi_start_sd_deg"]) * eps[1]
    pr = math.radians(TEMPLATE["phi_release_deg"]) + s * math.radians(v["phi_release_sd_deg"]) * eps[2]
    a = TEMPLATE["alpha"] * jnp.exp(s * v["alpha_log_sd"] * eps[3])
    swing = dur * jnp.exp(s * v["duration_log_sd"] * eps[4])
    # The samples cover the last `dur` seconds before release; the swing lasts `swing`.
    u = 1.0 + (tau - 1.0) * (dur / swing)
    moving = u >= 0.0
    u = jnp.clip(u, 0.0, 1.0)
    phi = ps + (pr - ps) * (a * u + (1 - a) * u**3)
    dphi = jnp.where(moving, (pr - ps) * (a + 3 * (1 - a) * u**2) / swing, 0.0)
    pos = rad * jnp.stack([jnp.sin(phi) - jnp.sin(pr), -jnp.cos(phi) + jnp.cos(pr)], -1)
    vel = rad * dphi[:, None] * jnp.stack([jnp.cos(phi), jnp.sin(phi)], -1)
    return pos, vel


def template(static: StaticConfig, dtype=None):
    """The demonstration template sampled at the T throw instants.

    Returns:
      (pos (T, 2), vel (T, 2)): hand (u forward, w up) relative to the
      release point, m, and its velocity, m/s.
    """
    dtype = jnp.zeros(()).dtype if dtype is None else dtype
    n = static.throw_samples
    dur = (n - 1) * static.dt
    tau = jnp.linspace(0.0, 1.0, n, dtype=dtype)
    rad = TEMPLATE["radius_m"]
    ps, pr = math.radians(TEMPLATE["phi_start_deg"]), math.radians(TEMPLATE["phi_release_deg"])
    a = TEMPLATE["alpha"]
    phi = ps + (pr - ps) * (a * tau + (1 - a) * tau**3)
    dphi = (pr - ps) * (a + 3 * (1 - a) * tau**2) / dur
    pos = rad * jnp.stack([jnp.sin(phi) - math.sin(pr), -jnp.cos(phi) + math.cos(pr)], -1)
    vel = rad * dphi[:, None] * jnp.stack([jnp.cos(phi), jnp.sin(phi)], -1)
    return pos, vel


def synthesize_throw(
    p0: jnp.ndarray, v0: jnp.ndarray, static: StaticConfig, eps: jnp.ndarray | None = None, level=0.0
) -> jnp.ndarray:
    """One hand path ending exactly in the release state.

    Args:
      p0: (3,) release position, m.
      v0: (3,) release velocity, m/s.
      static: sizes (T, dt).
      eps, level: the throw's (5,) swing draws and the variability level
        (docs/model.md §11.9); without them (or at level 0) the template.

    Returns:
      (T, 6): rows at t = (a - T + 1) dt, columns position xyz (m) then
      velocity xyz (m/s); the last row is (p0, v0).
    """
    if jnp.shape(p0) != (3,) or jnp.shape(v0) != (3,):
        # JAX would clamp the indices of a shorter state and broadcast a wrong one.
        raise ValueError(f"p0 and v0 must both have shape (3,) (m, m/s); got {jnp.shape(p0)} and {jnp.shape(v0)}")
    pos_t, vel_t = template(static, p0.dtype)
    if eps is not None:
        pos_v, vel_v = varied_template(static, eps, level, p0.dtype)
        # Level 0 is the template's own arithmetic (the varied formulas round differently).
        same = jnp.asarray(level) == 0
        pos_t, vel_t = jnp.where(same, pos_t, pos_v), jnp.where(same, vel_t, vel_v)
    n = static.throw_samples
    dur = (n - 1) * static.dt
    tau = jnp.linspace(0.0, 1.0, n, dtype=p0.dtype)[:, None]
    psi = jnp.arctan2(v0[1], v0[0])
    h = jnp.stack([jnp.cos(psi), jnp.sin(psi), jnp.zeros_like(psi)])
    up = jnp.array([0.0, 0.0, 1.0], p0.dtype)
    speed_t = jnp.linalg.norm(vel_t[-1])
    k = jnp.linalg.norm(v0) / speed_t
    h, up, p0r, v0r = h[None, :], up[None, :], p0[None, :], v0[None, :]
    pos = p0r + k * (pos_t[:, :1] * h + pos_t[:, 1:] * up)
    vel = k * (vel_t[:, :1] * h + vel_t[:, 1:] * up)
    dv = v0r - vel[-1:]
    pos = pos + dv * (dur * tau**3 * (tau - 1.0))
    vel = vel + dv * (4 * tau**3 - 3 * tau**2)
    # Exact release state (the formulas give it up to rounding).
    pos = pos.at[-1].set(p0)
    vel = vel.at[-1].set(v0)
    return jnp.concatenate([pos, vel], axis=-1)


def release_arrays(p0, v0) -> tuple[jnp.ndarray, jnp.ndarray]:
    """p0, v0 as (n, 3) real arrays of one shape (integers as JAX's default float); else TypeError / ValueError."""
    out = []
    for name, a, unit in (("p0", p0, "m"), ("v0", v0, "m/s")):
        what = f"{name} must be an (n, 3) array of release {'positions' if name == 'p0' else 'velocities'}, {unit}"
        a = real_array(a, what)
        if a.ndim != 2 or a.shape[1] != 3:
            raise ValueError(f"{what}; got shape {tuple(a.shape)}")
        # Integers as JAX's default float: the throw is computed in the release state's dtype.
        out.append(a if jnp.issubdtype(a.dtype, jnp.floating) else a.astype(jnp.zeros(()).dtype))
    if out[0].shape != out[1].shape:
        raise ValueError(f"p0 and v0 must have the same shape (n, 3); got {out[0].shape} and {out[1].shape}")
    return out[0], out[1]


def synthesize_throws(p0: jnp.ndarray, v0: jnp.ndarray, config: Config) -> jnp.ndarray:
    """Batched :func:`synthesize_throw`: (n, 3) m, (n, 3) m/s -> (n, T, 6) [p m, v m/s].

    Raises:
      TypeError, ValueError: config not a :class:`~rals_jax.Config`, or p0, v0
        not (n, 3) real arrays of one shape (before anything compiles).
    """
    if not isinstance(config, Config):
        raise TypeError(f"config must be a rals_jax.Config (rals_jax.paper()), got {type(config).__name__}")
    p0, v0 = release_arrays(p0, v0)
    return _synth_batch(p0, v0, config.static)


_synth_batch = jax.jit(jax.vmap(synthesize_throw, in_axes=(0, 0, None)), static_argnums=2)
