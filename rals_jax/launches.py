"""Launches: the ballistic release states and their validity (docs/model.md §3)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from rals_jax.config import Config, LaunchBox, Params, StaticConfig
from rals_jax.kinematics import components, is_reachable

LAUNCH_CLASSES = ("valid", "too_high", "out_of_reach", "too_short", "too_long")
VALID, TOO_HIGH, OUT_OF_REACH, TOO_SHORT, TOO_LONG = range(5)

EVAL_STREAM = 0
TRAIN_STREAM = 1


@struct.dataclass
class Launches:
    """A batch of launches.

    Attributes:
      p0: (n, 3) release position, m.
      v0: (n, 3) release velocity, m/s.
      tof: (n,) time of flight to the catch point (docs/model.md §3), s.
      t_ground: (n,) time the ball reaches z = 0, s.
      index: (n,) int32 stable launch index; per-episode randomness is
        derived from it, never from the batch position.
    """

    p0: jnp.ndarray
    v0: jnp.ndarray
    tof: jnp.ndarray
    t_ground: jnp.ndarray
    index: jnp.ndarray

    def __len__(self) -> int:
        return int(self.index.shape[0])

    def take(self, idx: np.ndarray | slice) -> Launches:
        """A sub-batch (host-side indexing)."""
        return jax.tree_util.tree_map(lambda a: a[idx], self)


def ground_time(p0: jnp.ndarray, v0: jnp.ndarray, g: float) -> jnp.ndarray:
    """Time at which z(t) = z0 + v0z t - g t^2/2 reaches 0 (0 if never above)."""
    disc = jnp.maximum(v0[..., 2] ** 2 + 2 * g * p0[..., 2], 0.0)
    return jnp.maximum((v0[..., 2] + jnp.sqrt(disc)) / g, 0.0)


def ball_position(p0: jnp.ndarray, v0: jnp.ndarray, t: jnp.ndarray, g: float) -> jnp.ndarray:
    """Ballistic position p0 + v0 t - g t^2/2 z; p0, v0 (..., 3), t (...) -> (..., 3)."""
    x = p0[..., 0] + v0[..., 0] * t
    y = p0[..., 1] + v0[..., 1] * t
    z = p0[..., 2] + (v0[..., 2] - 0.5 * g * t) * t
    return jnp.stack([x, y, z], axis=-1)


def _slab(c0, vc, lo, hi):
    """Times where c0 + vc t lies in [lo, hi] as an interval (t_a, t_b)."""
    moving = jnp.abs(vc) > 1e-9
    safe = jnp.where(moving, vc, 1.0)
    ta, tb = (lo - c0) / safe, (hi - c0) / safe
    inside = (c0 >= lo) & (c0 <= hi)
    t_lo = jnp.where(moving, jnp.minimum(ta, tb), jnp.where(inside, -jnp.inf, jnp.inf))
    t_hi = jnp.where(moving, jnp.maximum(ta, tb), jnp.where(inside, jnp.inf, -jnp.inf))
    return t_lo, t_hi


def reach_window_c(p, v, params: Params):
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
    """:func:`reach_window_c` for (..., 3) arrays."""
    return reach_window_c(components(p0), components(v0), params)


def _classify_one(p0, v0, params: Params, static: StaticConfig):
    g = params.g
    box = params.launch
    t_ground = ground_time(p0, v0, g)
    apex = p0[2] + jnp.maximum(v0[2], 0.0) ** 2 / (2 * g)
    t_lo, t_hi = reach_window(p0, v0, params)
    t_lo = jnp.maximum(t_lo, 0.0)
    t_hi = jnp.minimum(t_hi, t_ground)
    has_window = t_hi >= t_lo
    t_hi = jnp.where(has_window, t_hi, t_lo)
    t_lo = jnp.where(jnp.isfinite(t_lo), t_lo, 0.0)
    t_hi = jnp.where(jnp.isfinite(t_hi), t_hi, t_lo)
    frac = jnp.linspace(0.0, 1.0, static.reach_grid, dtype=p0.dtype)
    ts = t_lo + (t_hi - t_lo) * frac
    pts = ball_position(p0, v0, ts, g)
    ok = is_reachable(pts, params.robot) & has_window
    rho = jnp.hypot(pts[:, 0], pts[:, 1])
    best = jnp.argmin(jnp.where(ok, rho, jnp.inf))
    any_ok = jnp.any(ok)
    tof = jnp.where(any_ok, ts[best], -1.0)
    code = jnp.where(
        apex > box.apex_max,
        TOO_HIGH,
        jnp.where(
            ~any_ok,
            OUT_OF_REACH,
            jnp.where(tof < box.tof_min, TOO_SHORT, jnp.where(tof > box.tof_max, TOO_LONG, VALID)),
        ),
    )
    return code.astype(jnp.int32), tof, t_ground


_classify_batch = jax.jit(jax.vmap(_classify_one, in_axes=(0, 0, None, None)), static_argnums=3)


def _check_launch_arrays(p0, v0):
    p0 = np.asarray(p0)
    v0 = np.asarray(v0)
    if p0.ndim == 1:
        p0 = p0[None]
    if v0.ndim == 1:
        v0 = v0[None]
    if p0.ndim != 2 or p0.shape[-1] != 3 or v0.shape != p0.shape:
        raise ValueError(f"p0 and v0 must both have shape (n, 3); got {p0.shape} and {v0.shape}")
    if not (np.all(np.isfinite(p0)) and np.all(np.isfinite(v0))):
        raise ValueError("p0 and v0 must be finite")
    return p0, v0


def classify_launches(p0, v0, config: Config, return_tof: bool = False):
    """Label arbitrary launches with the codes of :data:`LAUNCH_CLASSES`.

    Tests, in order: apex above ``apex_max`` (too_high); no reachable point
    in flight (out_of_reach); time of flight, the time of the reachable point
    closest to the robot's vertical axis, outside [tof_min, tof_max]
    (too_short / too_long). Checked on ``static.reach_grid`` time points
    spread over the window where the parabola can be reachable.

    Args:
      p0: (n, 3) release positions, m.
      v0: (n, 3) release velocities, m/s.
      config: the configuration.
      return_tof: also return the time of flight (n,), s (-1 when none).

    Returns:
      (n,) int32 codes, and the tof when asked.
    """
    p0, v0 = _check_launch_arrays(p0, v0)
    code, tof, _ = _classify_batch(jnp.asarray(p0), jnp.asarray(v0), config.params, config.static)
    return (code, tof) if return_tof else code


def _draw_one(key, box: LaunchBox, g):
    u = jax.random.uniform(key, (6,))
    rl, rh = jnp.asarray(box.release_lo), jnp.asarray(box.release_hi)
    ll, lh = jnp.asarray(box.landing_lo), jnp.asarray(box.landing_hi)
    p_i = rl + u[:3] * (rh - rl)
    p_f = ll + u[3:5] * (lh - ll)
    t_f = box.tf_lo + u[5] * (box.tf_hi - box.tf_lo)
    v_xy = (p_f - p_i[:2]) / t_f
    v_z = (0.0 - p_i[2]) / t_f + 0.5 * g * t_f
    return p_i, jnp.concatenate([v_xy, v_z[None]])


def _attempt_round(key, index, first_attempt, params: Params, static: StaticConfig):
    """Draws ``static.attempts`` attempts for each index; first valid one wins."""

    def one(i):
        k_i = jax.random.fold_in(key, i)
        attempts = first_attempt + jnp.arange(static.attempts)
        keys = jax.vmap(lambda a: jax.random.fold_in(k_i, a))(attempts)
        p0, v0 = jax.vmap(_draw_one, in_axes=(0, None, None))(keys, params.launch, params.g)
        code, tof, t_ground = jax.vmap(_classify_one, in_axes=(0, 0, None, None))(p0, v0, params, static)
        ok = code == VALID
        j = jnp.argmax(ok)
        return p0[j], v0[j], tof[j], t_ground[j], jnp.any(ok)

    return jax.vmap(one)(index)


_attempt_round_jit = jax.jit(_attempt_round, static_argnums=4)


def sample_launches(key: jax.Array, n: int, config: Config, stream: int = EVAL_STREAM, start: int = 0) -> Launches:
    """Draw ``n`` valid launches by rejection, deterministic per (key, stream, index).

    Launch i (i = start .. start + n - 1) is the first valid attempt of the
    draws keyed ``fold_in(fold_in(fold_in(key, stream), i), attempt)``, so
    it does not depend on n, on the batch, or on the other launches.

    Args:
      key: PRNG key.
      n: number of launches (> 0).
      config: the configuration (launch box, robot, g).
      stream: 0 for evaluation, 1 for training (disjoint launches).
      start: index of the first launch.

    Returns:
      :class:`Launches` with arrays of leading size n.
    """
    if not isinstance(n, (int, np.integer)) or n <= 0:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    if start < 0:
        raise ValueError(f"start must be >= 0, got {start}")
    static, params = config.static, config.params
    k_s = jax.random.fold_in(key, stream)
    index = np.arange(start, start + n, dtype=np.int64)
    out_p0 = np.zeros((n, 3), np.float64)
    out_v0 = np.zeros((n, 3), np.float64)
    out_tof = np.zeros(n, np.float64)
    out_tg = np.zeros(n, np.float64)
    todo = np.arange(n)
    first = 0
    while todo.size:
        if first > 10_000:
            raise RuntimeError("launch box yields (almost) no valid launches")
        # Pad to a power of two so later rounds reuse few compiled shapes.
        size = max(64, 1 << int(np.ceil(np.log2(todo.size))))
        idx = np.resize(index[todo], size) if todo.size < size else index[todo]
        p0, v0, tof, tg, ok = jax.device_get(
            _attempt_round_jit(k_s, jnp.asarray(idx, jnp.int32), first, params, static)
        )
        ok = ok[: todo.size]
        done = todo[ok]
        out_p0[done], out_v0[done] = p0[: todo.size][ok], v0[: todo.size][ok]
        out_tof[done], out_tg[done] = tof[: todo.size][ok], tg[: todo.size][ok]
        todo = todo[~ok]
        first += static.attempts
    dtype = jnp.zeros(()).dtype
    return Launches(
        p0=jnp.asarray(out_p0, dtype),
        v0=jnp.asarray(out_v0, dtype),
        tof=jnp.asarray(out_tof, dtype),
        t_ground=jnp.asarray(out_tg, dtype),
        index=jnp.asarray(index, jnp.int32),
    )
