"""Observation noise (docs/model.md §5): measured-power SNR, common random numbers.

The camera sees, at 100 Hz, the hand position and velocity before release
(phase A) and the ball position after (phase B). Default noise is additive
Gaussian at a given SNR in dB with MATLAB ``awgn(x, snr, 'measured')``
semantics, per episode, phase and channel: ``sigma = rms(signal) * 10^(-SNR/20)``
with the rms over that channel's true samples in that phase. This is the
paper's model, and it makes the noise depend on the frame: at 40 dB the x
position noise is about 3.6 cm in the throw (the hand stays near x = 3.6 m)
and about 2 cm in flight, but only millimetres in y.

Unit draws depend only on (key, launch index, phase): an SNR sweep scales
the same draws and never re-draws them. They are float32 in every dtype
mode (cast to the working dtype), so float32 and float64 runs share them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from rals_jax.ballistics import ball_position
from rals_jax.config import Config, Params, StaticConfig
from rals_jax.keys import PHASE_A, PHASE_B
from rals_jax.robot.kinematics import components
from rals_jax.world.launches import Launches
from rals_jax.world.throws import synthesize_throw

_SQRT3 = math.sqrt(3.0)


def _unit(key, shape, static: StaticConfig, dtype):
    # Drawn in float32 whatever the working dtype, then cast: a float64 run
    # (jax.enable_x64) sees the same draws as a float32 one, so the two pair.
    if static.noise == "uniform":
        z = jax.random.uniform(key, shape, jnp.float32, -_SQRT3, _SQRT3)
    else:
        z = jax.random.normal(key, shape, jnp.float32)
    return z.astype(dtype)


def unit_noise(key: jax.Array, index: jnp.ndarray, static: StaticConfig, dtype=None):
    """Unit-variance draws of one episode.

    Args:
      key: the noise key of the run.
      index: () int, the launch's stable index.
      static: sizes (T, H) and the noise kind.
      dtype: of the result (default JAX's default float dtype); the draws
        themselves are float32 and cast.

    Returns:
      (z_a (T, 6), z_b (H, 3)); flight sample k (1..H) uses z_b[k - 1].
    """
    dtype = jnp.zeros(()).dtype if dtype is None else dtype
    k_i = jax.random.fold_in(key, index)
    z_a = _unit(jax.random.fold_in(k_i, PHASE_A), (static.throw_samples, 6), static, dtype)
    z_b = _unit(jax.random.fold_in(k_i, PHASE_B), (static.horizon_steps, 3), static, dtype)
    return z_a, z_b


def _rms(x, mask=None, axis=0):
    if mask is None:
        return jnp.sqrt(jnp.mean(x * x, axis=axis))
    m = mask.astype(x.dtype)
    return jnp.sqrt(jnp.sum(x * x * m, axis=axis) / jnp.maximum(jnp.sum(m, axis=axis), 1.0))


def snr_scale(snr_db) -> jnp.ndarray:
    """Noise amplitude relative to the signal rms: 10^(-SNR/20)."""
    return 10.0 ** (-jnp.asarray(snr_db) / 20.0)


def throw_sigma(throw: jnp.ndarray, params: Params, static: StaticConfig) -> jnp.ndarray:
    """Phase-A noise std per channel, (T, 6) -> (6,): m for position, m/s for velocity."""
    if static.noise_mode == "absolute":
        return jnp.concatenate(
            [jnp.full((3,), params.noise_pos_m, throw.dtype), jnp.full((3,), params.noise_vel_m_s, throw.dtype)]
        )
    return _rms(throw) * snr_scale(params.snr_db)


def flight_sigma(p0, v0, t_ground, params: Params, static: StaticConfig, ball=None) -> jnp.ndarray:
    """Phase-B noise std per axis, m: rms of the ball at k dt, k = 0..floor(t_ground/dt).

    The rms grid is capped at the horizon (k <= H), which covers every launch
    of the paper's box (t_ground <= 1.5 s). ``ball``: the true flight, a
    :class:`rals_jax.world.flight.BallModel` (default the parabola).
    """
    if static.noise_mode == "absolute":
        return jnp.full((3,), params.noise_pos_m, p0.dtype)
    k = jnp.arange(static.horizon_steps + 1, dtype=p0.dtype)
    t = k * static.dt
    if ball is None:
        pts = ball_position(p0, v0, t, params.g)
    else:
        pts = jnp.stack(ball.state(components(p0), components(v0), t, params)[0], axis=-1)
    # Small slack so t_ground = k dt exactly counts sample k despite rounding.
    mask = t <= t_ground + 1e-6
    return _rms(pts, mask[:, None]) * snr_scale(params.snr_db)


class Observer(NamedTuple):
    """The camera during the flight (phase B), as a stage.

    - ``init(p0 (3,), v0 (3,), t_ground, params, static, ball) -> state``:
      per-episode constants (a pytree of scalars), from the true release
      state m, m/s, the landing time s and the ball model;
    - ``observe(state, ball (x, y, z) m, z (x, y, z) unit draws, k, params)
      -> (y (x, y, z) m, seen bool)``: flight sample k >= 1 as the estimator
      receives it, and whether it arrived (a dropped frame is ``seen`` False).

    Per-episode and elementwise: under ``vmap`` every leaf is a scalar.
    """

    name: str
    init: Callable
    observe: Callable


def _camera_init(p0, v0, t_ground, params: Params, static: StaticConfig, ball=None) -> tuple:
    sigma = flight_sigma(p0, v0, t_ground, params, static, ball)
    return sigma[0], sigma[1], sigma[2]


def _camera_observe(sigma: tuple, ball: tuple, z: tuple, k, params: Params):
    return tuple(ball[i] + sigma[i] * z[i] for i in range(3)), jnp.ones((), bool)


#: The paper's camera: every sample arrives, with additive noise at the SNR (or absolute) level.
CAMERA = Observer("camera", _camera_init, _camera_observe)


def observe_throw(throw, z_a, params: Params, static: StaticConfig) -> jnp.ndarray:
    """Noisy phase-A observation (T, 6) of one throw from its unit draws."""
    return throw + throw_sigma(throw, params, static)[None, :] * z_a


def noisy_throws(key: jax.Array, launches: Launches, config: Config, snr_db=None) -> jnp.ndarray:
    """Synthesize and observe the throws of a batch of launches.

    Args:
      key: noise key (unit draws per launch index).
      launches: the launches.
      config: configuration; ``snr_db`` (dB) overrides ``config.params.snr_db``.

    Returns:
      (n, T, 6) noisy hand positions (m) and velocities (m/s).
    """
    params = config.params if snr_db is None else config.params.replace(snr_db=snr_db)
    return _noisy_throws(key, launches.p0, launches.v0, launches.index, params, config.static)


def noisy_throw(key, p0, v0, index, params: Params, static: StaticConfig) -> jnp.ndarray:
    """One synthesized throw as the camera sees it, (T, 6); p0, v0 (3,), index () int."""
    throw = synthesize_throw(p0, v0, static)
    z_a, _ = unit_noise(key, index, static, p0.dtype)
    return observe_throw(throw, z_a, params, static)


_noisy_throws = jax.jit(jax.vmap(noisy_throw, in_axes=(None, 0, 0, 0, None, None)), static_argnums=5)
