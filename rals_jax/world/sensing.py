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

from rals_jax.config import Config, Params, StaticConfig, check_value
from rals_jax.keys import PHASE_A, PHASE_B, PHASE_DROPS, PHASE_THROW
from rals_jax.prng import normal, prefix_exact, uniform
from rals_jax.world.flight import PARABOLA
from rals_jax.world.launches import Launches, check_key
from rals_jax.world.throws import SHAPE_DRAWS, release_arrays, synthesize_throw

_SQRT3 = math.sqrt(3.0)


def _unit(key, shape, static: StaticConfig, dtype):
    # Drawn in float32 whatever the working dtype, then cast: a float64 run
    # (jax.enable_x64) sees the same draws as a float32 one, so the two pair.
    if static.noise == "uniform":
        z = uniform(key, shape, -_SQRT3, _SQRT3)
    else:
        z = normal(key, shape)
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
    z_a = _unit(_phase_key(key, index, PHASE_A), (static.throw_samples, 6), static, dtype)
    z_b = _unit(_phase_key(key, index, PHASE_B), (static.horizon_steps, 3), static, dtype)
    return z_a, z_b


def _phase_key(key: jax.Array, index, phase: int) -> jax.Array:
    """The key of one launch's draws of one phase (rals_jax/keys.py): key -> launch index -> phase."""
    return jax.random.fold_in(jax.random.fold_in(key, index), phase)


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
    :class:`rals_jax.world.flight.BallModel` (default the parabola); its
    landing time replaces ``t_ground``.
    """
    ball = PARABOLA if ball is None else ball
    state = ball.init(p0, v0, t_ground, params, static)
    return path_sigma(ball, state, ball.landing_time(state, params, static), params, static)


def path_sigma(ball, state, t_land, params: Params, static: StaticConfig) -> jnp.ndarray:
    """:func:`flight_sigma` of one episode's flight ``state`` of the ball model ``ball``, (3,) m."""
    k = jnp.arange(static.horizon_steps + 1, dtype=jnp.int32)
    return _flight_sigma(jnp.stack(ball.at(state, k, params, static)[0], axis=-1), t_land, params, static)


def _flight_sigma(pts, t_land, params: Params, static: StaticConfig) -> jnp.ndarray:
    if static.noise_mode == "absolute":
        return jnp.full((3,), params.noise_pos_m, pts.dtype)
    t = jnp.arange(static.horizon_steps + 1, dtype=pts.dtype) * static.dt
    # Small slack so t_ground = k dt exactly counts sample k despite rounding.
    mask = t <= t_land + 1e-6
    return _rms(pts, mask[:, None]) * snr_scale(params.snr_db)


class Observer(NamedTuple):
    """The camera during the flight (phase B), as a stage.

    - ``init(ball, ball_state, t_land, params, static) -> state``:
      per-episode constants (a pytree of scalars), from the ball model
      (:class:`rals_jax.world.flight.BallModel`), the episode's flight and
      its landing time s;
    - ``observe(state, ball (x, y, z) m, z unit draws, j, params) -> (y (x,
      y, z) m, seen bool)``: flight sample j >= 1 (the ball at j dt, the
      unit draws of row j - 1: (x, y, z) noise, then ``drops`` more) as the
      estimator receives it, and whether it arrived (a lost frame is
      ``seen`` False);
    - ``noise_std(state) -> (x, y, z)``: the noise standard deviation of the
      position samples, m (what a calibrated filter is told);
    - ``delay``: None (sample k arrives at instant k), or ``delay(state,
      params, static) -> d`` int32: sample j arrives at instant j + d;
    - ``drops``: unit-uniform draws per flight sample the observer needs
      beyond the three noise draws (0 or 1; docs/model.md §11.3).

    Per-episode and elementwise: under ``vmap`` every leaf is a scalar.
    """

    name: str
    init: Callable
    observe: Callable
    noise_std: Callable
    delay: Callable | None = None
    drops: int = 0


def _camera_init(ball, ball_state, t_land, params: Params, static: StaticConfig) -> tuple:
    sigma = path_sigma(ball, ball_state, t_land, params, static)
    return sigma[0], sigma[1], sigma[2]


def _camera_observe(sigma: tuple, ball: tuple, z: tuple, j, params: Params):
    return tuple(ball[i] + sigma[i] * z[i] for i in range(3)), jnp.ones((), bool)


def _camera_std(sigma: tuple) -> tuple:
    return sigma


#: The paper's camera: every sample arrives, at once, with additive noise at the SNR (or absolute) level.
CAMERA = Observer("camera", _camera_init, _camera_observe, _camera_std)


def delay_samples(latency_s, dt: float):
    """Latency in whole samples, round half up: floor(latency / dt + 1/2) (docs/model.md §11.2), int32."""
    # The 1e-6 keeps 15 ms at dt = 10 ms at 2 samples despite float32 rounding of 0.015 / 0.01.
    return jnp.floor(jnp.asarray(latency_s) / dt + 0.5 + 1e-6).astype(jnp.int32)


def _lossy_init(ball, ball_state, t_land, params: Params, static: StaticConfig) -> tuple:
    return _camera_init(ball, ball_state, t_land, params, static), delay_samples(params.latency_s, static.dt)


def _lossy_observe(state: tuple, ball: tuple, z: tuple, j, params: Params):
    y, _ = _camera_observe(state[0], ball, z, j, params)
    # Lost iff u_j < p: the draws do not depend on p (docs/model.md §11.3).
    return y, z[3] >= params.drop_p


def _lossy_std(state: tuple) -> tuple:
    return state[0]


def _lossy_delay(state: tuple, params: Params, static: StaticConfig):
    return state[1]


#: The camera with sensing latency ``params.latency_s`` and frame drops ``params.drop_p`` (docs/model.md §11.2-3).
LOSSY_CAMERA = Observer("lossy_camera", _lossy_init, _lossy_observe, _lossy_std, _lossy_delay, drops=1)


def observer_for(observer: Observer, lossy: bool) -> Observer:
    """The observer a run uses: the paper's camera becomes :data:`LOSSY_CAMERA` where ``lossy`` (latency or drops)."""
    return LOSSY_CAMERA if lossy and observer is CAMERA else observer


def drop_uniforms(key: jax.Array, index: jnp.ndarray, static: StaticConfig, dtype=None):
    """The (H,) frame-drop draws u_j ~ U[0, 1) of one launch (row j - 1 for sample j), float32 cast to ``dtype``."""
    dtype = jnp.zeros(()).dtype if dtype is None else dtype
    return uniform(_phase_key(key, index, PHASE_DROPS), (static.horizon_steps,)).astype(dtype)


def flight_draws_flat(key: jax.Array, index: jnp.ndarray, static: StaticConfig, drops: int, dtype=None):
    """:func:`flight_draws` of one launch as its parts, flat: ``(noise (3 H,), drop draws (H,) or None)``.

    ``noise[3 (k - 1) + c]`` is component c of flight sample k, the very
    draw ``unit_noise(...)[1][k - 1, c]`` (element i of a draw has counter i
    whatever its shape). The chunk kernel's draws program returns this and
    the rollout program assembles the (H, 3 + drops) array
    (:func:`assemble_flight_draws`): produced in that shape, the normal
    transform runs over a trailing axis of 3, which XLA CPU vectorises
    about five times worse.
    """
    dtype = jnp.zeros(()).dtype if dtype is None else dtype
    noise = _unit(_phase_key(key, index, PHASE_B), (3 * static.horizon_steps,), static, dtype)
    return noise, (drop_uniforms(key, index, static, dtype) if drops else None)


def assemble_flight_draws(noise, drop_u):
    """The (..., H, 3 + drops) flight draws from :func:`flight_draws_flat`'s parts (leading axes kept)."""
    z_b = noise.reshape(*noise.shape[:-1], noise.shape[-1] // 3, 3)
    if drop_u is not None:
        z_b = jnp.concatenate([z_b, drop_u[..., None].astype(z_b.dtype)], axis=-1)
    return z_b


def flight_draws(key: jax.Array, index: jnp.ndarray, static: StaticConfig, drops: int, dtype=None):
    """Every unit draw of one launch's flight samples, (H, 3 + drops): the noise, then the drop draws.

    ``drops``: the observer's drop draws per sample (:attr:`Observer.drops`, 0 or 1).
    """
    return assemble_flight_draws(*flight_draws_flat(key, index, static, drops, dtype))


def draws_static(static: StaticConfig) -> StaticConfig:
    """The part of ``static`` the flight draws depend on (H, the noise kind), every other field its default.

    :func:`flight_draws` of ``draws_static(s)`` equals that of ``s``; the
    compiled draws of two configurations that differ elsewhere (search,
    lookahead, memory, chunk...) are then one program.
    """
    return StaticConfig(
        horizon_steps=static.horizon_steps,
        lookahead_steps=min(StaticConfig.lookahead_steps, static.horizon_steps),
        noise=static.noise,
    )


def observe_throw(throw, z_a, params: Params, static: StaticConfig) -> jnp.ndarray:
    """Noisy phase-A observation of one throw (T, 6) from its unit draws z_a (R, 6): its first R <= T rows.

    The noise level is always the whole throw's (:func:`throw_sigma`).
    """
    return throw[: z_a.shape[0]] + throw_sigma(throw, params, static)[None, :] * z_a


def noisy_throws(key: jax.Array, launches: Launches, config: Config, snr_db=None) -> jnp.ndarray:
    """Synthesize and observe the throws of a batch of launches.

    Args:
      key: noise key (unit draws per launch index).
      launches: the launches.
      config: configuration; ``snr_db`` (dB) overrides ``config.params.snr_db``.

    Returns:
      (n, T, 6) noisy hand positions (m) and velocities (m/s).

    Raises:
      TypeError, ValueError: before anything compiles, key not one PRNG key,
        launches not a :class:`~rals_jax.Launches` of (n, 3) p0, v0 and (n,)
        integer indices, config not a
        :class:`~rals_jax.Config`, or ``snr_db`` not a number of dB in
        :func:`rals_jax.paper`'s range [-100, 300] (NaN or -1000 dB would
        give NaN or infinite throws).
    """
    check_key(key)
    if not isinstance(launches, Launches):
        raise TypeError(f"launches must be a rals_jax.Launches (from sample_launches), got {type(launches).__name__}")
    if not isinstance(config, Config):
        raise TypeError(f"config must be a rals_jax.Config (rals_jax.paper()), got {type(config).__name__}")
    release_arrays(launches.p0, launches.v0)  # (n, 3) real arrays of one shape
    n = jnp.shape(launches.p0)[0]
    index = launches.index
    if not hasattr(index, "dtype") or jnp.shape(index) != (n,) or not jnp.issubdtype(index.dtype, jnp.integer):
        got = f"{index.dtype}{list(jnp.shape(index))}" if hasattr(index, "dtype") else type(index).__name__
        raise ValueError(f"launches.index must be ({n},) integers (stable launch indices), got {got}")
    if snr_db is not None and not isinstance(snr_db, jax.core.Tracer):
        check_value("snr_db", snr_db)  # the value itself is kept: its type fixes the traced dtype
    params = config.params if snr_db is None else config.params.replace(snr_db=snr_db)
    return _noisy_throws(key, launches.p0, launches.v0, launches.index, params, config.static)


def throw_draws(key: jax.Array, index: jnp.ndarray) -> jnp.ndarray:
    """The (5,) unit normal draws of one launch's swing (docs/model.md §11.9), float32."""
    return normal(_phase_key(key, index, PHASE_THROW), (SHAPE_DRAWS,))


def _throw_and_key(key, p0, v0, index, params: Params, static: StaticConfig):
    """One launch's true hand path (T, 6) and the key of its phase-A unit draws."""
    throw = synthesize_throw(p0, v0, static, throw_draws(key, index), params.throw_var)
    return throw, _phase_key(key, index, PHASE_A)


def noisy_throw(key, p0, v0, index, params: Params, static: StaticConfig, samples: int | None = None) -> jnp.ndarray:
    """One synthesized throw as the camera sees it, (T, 6); p0, v0 (3,), index () int.

    With ``params.throw_var`` > 0 the throw has its own swing, drawn from the
    noise key and the launch index (:func:`throw_draws`). ``samples``: only
    the first ones, (samples, 6), bit for bit the first rows of the whole
    (the noise level is still the whole throw's; draws are counter-based per
    element, so the first rows of a shorter draw are those of the full one):
    the predictor sees L of the T samples, and the throw noise is most of the
    cost of a release estimate.
    """
    throw, k_a = _throw_and_key(key, p0, v0, index, params, static)
    rows = static.throw_samples if samples is None else samples
    drawn = rows if prefix_exact(k_a) else static.throw_samples
    return observe_throw(throw, _unit(k_a, (drawn, 6), static, p0.dtype)[:rows], params, static)


def noisy_first_samples(key, p0, v0, index, params: Params, static: StaticConfig, rows: int) -> jnp.ndarray:
    """The first ``rows`` samples of one noisy throw, (rows, 6): the predictor's input, formed flat.

    The same throw, draws and noise level as ``noisy_throw(..., samples=rows)``;
    the observation ``throw + sigma z`` is formed on flat (6 rows,) arrays and
    reshaped at the end. Why: formed as (rows, 6) inside a larger program, the
    normal transform is vectorised over the trailing axis of 6, which XLA CPU
    does poorly (docs/performance.md has the timings). The two forms agree to float32
    rounding: on the paper's throws, 1.4 % of the elements differ by one ulp,
    where XLA contracts the fused (rows, 6) form's arithmetic differently
    (tests/base/test_prng.py checks both against float64 numpy on the same draws).
    """
    throw, k_a = _throw_and_key(key, p0, v0, index, params, static)
    if not prefix_exact(k_a):
        return observe_throw(throw, _unit(k_a, (static.throw_samples, 6), static, p0.dtype)[:rows], params, static)
    z = _unit(k_a, (6 * rows,), static, p0.dtype)
    sigma = throw_sigma(throw, params, static)
    return (throw[:rows].reshape(-1) + jnp.tile(sigma, rows) * z).reshape(rows, 6)


_noisy_throws = jax.jit(jax.vmap(noisy_throw, in_axes=(None, 0, 0, 0, None, None)), static_argnums=5)
