"""Configuration: static sizes (hashable, set shapes) apart from traced parameters.

A :class:`Config` is a pytree whose only leaves are the traced parameters
(:class:`Params`): SNR, joint-velocity limit, switching time, robot geometry,
launch box. Changing any of them never recompiles a jitted function. The
:class:`StaticConfig` part (time step, sample counts, horizon, algorithm
choices) is pytree aux-data: changing it compiles a new program.

All values are SI (m, s, rad) inside; degrees appear only in :func:`paper`'s
keyword arguments (``vmax_deg_s``, ``*_deg``), as in the paper.

Every value is checked where it enters (:class:`StaticConfig`,
:func:`make_params`, :func:`make_robot`, :func:`make_launch_box`,
:meth:`Config.replace_params`): a wrong type raises :class:`ConfigTypeError`
(a ``TypeError``), a value outside its range a ``ValueError``, both naming
the field, the value and the accepted range (the table in :func:`paper`).
Nothing is clamped.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import operator
from typing import Any

import numpy as np
from flax import struct

NOISE_KINDS = ("gaussian", "uniform")
NOISE_MODES = ("snr", "absolute")
SEARCH_KINDS = ("fast", "full")

# Upper bounds of the static sizes. Each sets a shape or a loop length, so a
# value far beyond any use hangs XLA or asks it for terabytes; every bound is
# many times the paper's value.
#: dt range, s: a 10 kHz camera .. 1 Hz (coarser leaves one sample of a 1.5 s flight).
DT_RANGE = (1e-4, 1.0)
#: T: 10 s of throw at 10 ms (paper 36); the release estimates hold (n, T, 6) throws.
MAX_THROW_SAMPLES = 1000
#: H: 100 s of flight at 10 ms (paper 150 covers the 1.5 s flights); the scan length.
MAX_HORIZON_STEPS = 10_000
#: Launch-validity time points: 8 us apart over the 0.52 s reach window (paper 512, about 1 ms).
MAX_REACH_GRID = 65_536
#: Candidates per episode and instant of the fast search (paper 16 and 5).
MAX_COARSE, MAX_FINE = 256, 255
#: Rejection attempts drawn per launch and sampler-loop iteration (paper 8; about 3 draws give a valid launch).
MAX_ATTEMPTS = 1024
#: Episodes per device and chunk (paper 4096).
MAX_CHUNK = 2**20
#: The sampler's loop draws ``attempts`` cheap pre-tests for each of its slots
#: and runs the reach_grid-point check on one of them; the product bounds the
#: per-slot work and memory of one iteration (64 x the paper's 8 x 512).
MAX_ATTEMPTS_X_REACH_GRID = 2**18
#: A chunk holds its flight noise (chunk, H, 3), and with search "full"
#: (chunk, lookahead) candidates per instant: 2**25 (55 x the paper's
#: 4096 x 150) keeps them near 1 GB in float64.
MAX_CHUNK_X_HORIZON = 2**25
#: Accepted ranges of the traced scalars, in :func:`paper`'s units:
#: name: (unit, low, high, low end excluded). The bounds are physical, far
#: outside any meaningful value, and keep every derived quantity finite.
TRACED_RANGES = {
    # Noise 1e5 x the signal rms .. 1e-15 of it (float64 resolution).
    "snr_db": ("dB", -100.0, 300.0, False),
    # Up to 100 turns per second.
    "vmax_deg_s": ("deg/s", 0.0, 36_000.0, True),
    # The scene is a few metres and release speeds about 6 m/s.
    "noise_pos_m": ("m", 0.0, 10.0, False),
    "noise_vel_m_s": ("m/s", 0.0, 100.0, False),
    # Above 1 m (the paper's arm reaches 0.6 m) a "catch" means nothing.
    "catch_radius_m": ("m", 0.0, 1.0, True),
    "hold_tol_m": ("m", 0.0, 1.0, True),
    # Up to 10 earth gravities.
    "g": ("m/s^2", 0.0, 100.0, True),
    # docs/model.md §11. Quadratic drag: a ping-pong ball is about 0.13 1/m, 10 is a feather.
    "drag_k": ("1/m", 0.0, 10.0, False),
    # The flight lasts at most 1.5 s.
    "latency_s": ("s", 0.0, 1.0, False),
    # A frame-drop probability; 1 would leave no sample at all.
    "drop_p": ("", 0.0, 1.0, False),
    # 0 trusts the predictor exactly; 1e6 is as good as no prior.
    "prior_scale": ("", 0.0, 1e6, False),
    # Spreads are per unit of throw_var (docs/model.md §11.9); beyond 2 the speed profile of many
    # swings reverses the hand before release (alpha > 1.5), which no thrower does.
    "throw_var": ("", 0.0, 2.0, False),
}
#: Fields of TRACED_RANGES whose high end is excluded.
HI_OPEN = frozenset({"drop_p"})
#: Sub-steps of the drag integration per control period (docs/model.md §11.1).
MAX_DRAG_SUBSTEPS = 64


class ConfigTypeError(TypeError, ValueError):
    """A configuration value of the wrong type (text, None, a bool for a number, 20.5 for a size).

    A ``TypeError``; also a ``ValueError``, so ``except ValueError`` still
    catches every refused configuration.
    """


def _interval(lo: float, hi: float, lo_open: bool = False, unit: str = "", hi_open: bool = False) -> str:
    def fmt(x: float) -> str:
        return str(x) if isinstance(x, int) else f"{x:g}"

    right = f"{fmt(hi)}{')' if hi_open else ']'}" if math.isfinite(hi) else "inf)"
    return f"{'(' if lo_open else '['}{fmt(lo)}, {right}" + (f" {unit}" if unit else "")


def _real(
    name: str, v: Any, lo: float, hi: float, lo_open: bool = False, unit: str = "", hi_open: bool = False
) -> float:
    """``v`` as a float, refused unless a real number (not bool) within [lo, hi] (ends open as asked)."""
    rng = _interval(lo, hi, lo_open, unit, hi_open)
    ok_type = not isinstance(v, (bool, np.bool_, str, bytes)) and v is not None
    a = np.asarray(v) if ok_type else None
    if a is None or a.shape != () or a.dtype.kind not in "iuf":
        raise ConfigTypeError(f"{name} must be a number in {rng}, got {type(v).__name__} {v!r}")
    x = float(a)
    if not (math.isfinite(x) and (lo < x if lo_open else lo <= x) and (x < hi if hi_open else x <= hi)):
        raise ValueError(f"{name} must be a finite number in {rng}, got {v!r}")
    return x


def _integer(name: str, v: Any, lo: int, hi: int, unit: str = "") -> int:
    """``v`` as an int, refused unless an integer (not bool, not 20.0) within [lo, hi]."""
    rng = _interval(lo, hi, False, unit)
    try:
        if isinstance(v, (bool, np.bool_)):
            raise TypeError
        i = operator.index(v)
    except TypeError:
        raise ConfigTypeError(f"{name} must be an integer in {rng}, got {type(v).__name__} {v!r}") from None
    if not lo <= i <= hi:
        raise ValueError(f"{name} must be an integer in {rng}, got {v!r}")
    return int(i)


def check_int(name: str, value: Any, lo: int, hi: int, unit: str = "") -> int:
    """``value`` as an int in [lo, hi]: a bool, 20.0 or text is a :class:`ConfigTypeError`, out of range ValueError."""
    return _integer(name, value, lo, hi, unit)


def _choice(name: str, v: Any, choices: tuple[str, ...]) -> str:
    if not isinstance(v, str):
        raise ConfigTypeError(f"{name} must be one of {choices} (text), got {type(v).__name__} {v!r}")
    if v not in choices:
        raise ValueError(f"{name} must be one of {choices}, got {v!r}")
    return v


def check_real(name: str, value: Any, lo: float, hi: float, lo_open: bool = False, unit: str = "") -> float:
    """``value`` as a float in [lo, hi] (``(lo, hi]`` with ``lo_open``): a bool, text or None is a
    :class:`ConfigTypeError`, NaN, inf or out of range a ValueError naming ``name`` and the range."""
    return _real(name, value, lo, hi, lo_open, unit)


def check_value(name: str, value: Any) -> float:
    """Check one traced scalar of :data:`TRACED_RANGES` (paper units, e.g. a grid's ``snr_db``); returns it as float."""
    unit, lo, hi, lo_open = TRACED_RANGES[name]
    return _real(name, value, lo, hi, lo_open, unit, name in HI_OPEN)


#: Seeds are reduced to 32 bits by ``jax.random.key``: 2**32 would equal seed 0.
SEED_RANGE = (0, 2**32 - 1)


def check_seed(seed: Any, name: str = "seed") -> int:
    """An int seed in [0, 2**32) as int; bool, float and wider seeds are refused (they would wrap)."""
    return _integer(name, seed, *SEED_RANGE)


@dataclasses.dataclass(frozen=True)
class StaticConfig:
    """Sizes and algorithm choices that set shapes or loop lengths.

    Attributes:
      dt: camera and control period, s.
      throw_samples: T, phase-A samples; the last one is the release.
      memory: L, phase-A samples the predictor sees (1 <= L < T).
      horizon_steps: H, flight samples simulated (k = 1..H); 150 covers the
        longest flight of the launch box (1.5 s).
      lookahead_steps: control instants ahead that are catch candidates.
      reach_grid: time points of the launch-validity check per launch; the
        spacing is (window length)/(reach_grid - 1), about 1 ms for every
        launch of the paper's box (its reach window is at most 0.52 s).
      noise: "gaussian" or "uniform" (same variance).
      noise_mode: "snr" (measured-power SNR, the paper's) or "absolute".
      search: "fast" (analytic window + coarse-to-fine, the default) or
        "full" (every lookahead instant; slow, for cross-checks).
      coarse: candidates of the coarse pass of the fast search.
      fine: candidates of the refinement pass (odd).
      attempts: rejection-sampling attempts drawn per launch and iteration of
        the sampler's loop (the first that passes the cheap pre-tests gets the
        full check; the result does not depend on it).
      chunk: episodes simulated together; larger batches are sorted by the
        time their ball leaves reach and run chunk by chunk (bounded memory,
        early stop per chunk). Outcomes do not depend on it.
      drag_substeps: RK4 sub-steps per control period of the dragged flight
        (docs/model.md §11.1; used only when ``drag_k`` > 0 somewhere).

    Accepted types and ranges: the table in :func:`paper`.
    """

    dt: float = 0.01
    throw_samples: int = 36
    memory: int = 20
    horizon_steps: int = 150
    lookahead_steps: int = 120
    reach_grid: int = 512
    noise: str = "gaussian"
    noise_mode: str = "snr"
    search: str = "fast"
    coarse: int = 16
    fine: int = 5
    attempts: int = 8
    chunk: int = 4096
    drag_substeps: int = 4

    def __post_init__(self) -> None:
        # Values are stored as Python int/float/str: the static configuration is
        # hashed (a jit static argument) and written to JSON.
        set_ = functools.partial(object.__setattr__, self)
        set_("dt", _real("dt", self.dt, *DT_RANGE, unit="s"))
        set_("throw_samples", _integer("throw_samples", self.throw_samples, 2, MAX_THROW_SAMPLES, "samples"))
        set_("memory", _integer("memory", self.memory, 1, self.throw_samples - 1, "samples (1 <= L < T)"))
        set_("horizon_steps", _integer("horizon_steps", self.horizon_steps, 2, MAX_HORIZON_STEPS, "samples"))
        set_(
            "lookahead_steps",
            _integer("lookahead_steps", self.lookahead_steps, 1, self.horizon_steps, "instants (<= horizon_steps)"),
        )
        set_("reach_grid", _integer("reach_grid", self.reach_grid, 16, MAX_REACH_GRID, "time points"))
        set_("noise", _choice("noise", self.noise, NOISE_KINDS))
        set_("noise_mode", _choice("noise_mode", self.noise_mode, NOISE_MODES))
        set_("search", _choice("search", self.search, SEARCH_KINDS))
        set_("coarse", _integer("coarse", self.coarse, 2, MAX_COARSE, "candidates"))
        set_("fine", _integer("fine", self.fine, 1, MAX_FINE, "candidates, odd"))
        _check(self.fine % 2 == 1, f"fine must be odd, in [1, {MAX_FINE}], got {self.fine}")
        set_("attempts", _integer("attempts", self.attempts, 1, MAX_ATTEMPTS, "attempts"))
        set_("chunk", _integer("chunk", self.chunk, 1, MAX_CHUNK, "episodes"))
        set_("drag_substeps", _integer("drag_substeps", self.drag_substeps, 1, MAX_DRAG_SUBSTEPS, "sub-steps"))
        _check(
            self.attempts * self.reach_grid <= MAX_ATTEMPTS_X_REACH_GRID,
            f"attempts x reach_grid must be <= {MAX_ATTEMPTS_X_REACH_GRID} (the sampler's work per iteration), "
            f"got {self.attempts} x {self.reach_grid} = {self.attempts * self.reach_grid}",
        )
        _check(
            self.chunk * self.horizon_steps <= MAX_CHUNK_X_HORIZON,
            f"chunk x horizon_steps must be <= {MAX_CHUNK_X_HORIZON} (a chunk's memory), "
            f"got {self.chunk} x {self.horizon_steps} = {self.chunk * self.horizon_steps}",
        )

    @property
    def first_step(self) -> int:
        """Control instant k at which an anticipating arm may first move (L - T)."""
        return self.memory - self.throw_samples

    @property
    def n_steps(self) -> int:
        """Control instants per episode: T - L in the throw plus H in flight."""
        return self.horizon_steps - self.first_step


@struct.dataclass
class RobotParams:
    """The 3-DOF RRR arm (docs/model.md §2). Leaves are traced.

    Attributes:
      base: (3,) base position in the world frame, m.
      links: (3,) l1 (base to shoulder, down), l2, l3, m.
      lower, upper: (3,) joint limits, rad (open interval).
      q0: (3,) initial joint angles, rad.
      dls_lambda: damping of the damped least-squares inverse, m.
      dls_w0: manipulability |det J| below which damping starts, m^3.
    """

    base: Any
    links: Any
    lower: Any
    upper: Any
    q0: Any
    dls_lambda: Any = 0.05
    dls_w0: Any = 0.005

    @property
    def shoulder(self) -> Any:
        """(3,) shoulder position, m: base minus l1 along z."""
        return self.base - np.array([0.0, 0.0, 1.0]) * self.links[0]


@struct.dataclass
class LaunchBox:
    """The launch distribution and validity limits (docs/model.md §3). Leaves are traced.

    Attributes:
      release_lo, release_hi: (3,) box of release points, m.
      landing_lo, landing_hi: (2,) box of landing (x, y), m; z_f = 0.
      tf_lo, tf_hi: flight time to the ground, s.
      apex_max: highest allowed apex, m.
      tof_min, tof_max: allowed time of flight to the catch point, s.
    """

    release_lo: Any
    release_hi: Any
    landing_lo: Any
    landing_hi: Any
    tf_lo: Any
    tf_hi: Any
    apex_max: Any
    tof_min: Any
    tof_max: Any


@struct.dataclass
class Params:
    """Traced parameters: everything a sweep may vary without recompiling.

    Attributes:
      snr_db: signal-to-noise ratio, dB (noise_mode "snr").
      vmax: joint-velocity limit, rad/s, the same for every joint.
      switch_samples: S, flight samples before the switch to least squares.
      noise_pos_m, noise_vel_m_s: noise std in absolute mode.
      catch_radius: ball-to-end-effector distance that counts as a catch, m.
      hold_tol: target distance under which the arm holds still, m.
      g: gravity, m/s^2 (along -z).
      robot: the arm.
      launch: the launch box.
      drag_k: quadratic-drag constant k of ``a = -g z - k |v| v``, 1/m
        (docs/model.md §11.1; 0: the paper's drag-free ball).
      latency_s: sensing latency of the flight samples, s (§11.2).
      drop_p: probability that a flight sample is lost (§11.3).
      prior_scale: factor on the fused estimator's prior variances (§11.5).
      throw_var: throw variability level (§11.9; 0: every throw is the template).
    """

    snr_db: Any
    vmax: Any
    switch_samples: Any
    noise_pos_m: Any
    noise_vel_m_s: Any
    catch_radius: Any
    hold_tol: Any
    g: Any
    robot: RobotParams
    launch: LaunchBox
    drag_k: Any = 0.0
    latency_s: Any = 0.0
    drop_p: Any = 0.0
    prior_scale: Any = 1.0
    throw_var: Any = 0.0


@struct.dataclass
class Config:
    """A whole configuration: ``static`` (aux data) and ``params`` (traced)."""

    static: StaticConfig = struct.field(pytree_node=False)
    params: Params

    def replace_params(self, **kw: Any) -> Config:
        """A copy with some traced parameters replaced (SI units), checked by :func:`check_params`."""
        out = self.replace(params=self.params.replace(**kw))
        check_params(out.params, out.static)
        return out


def param_paths(params: Params) -> dict[str, tuple[int, ...]]:
    """Every traced field of ``params`` by its dotted path (``"snr_db"``, ``"robot.links"``), with its shape."""
    out: dict[str, tuple[int, ...]] = {}
    for f in dataclasses.fields(params):
        v = getattr(params, f.name)
        if isinstance(v, (RobotParams, LaunchBox)):
            for g in dataclasses.fields(v):
                out[f"{f.name}.{g.name}"] = tuple(np.shape(getattr(v, g.name)))
        else:
            out[f.name] = tuple(np.shape(v))
    return out


def get_path(params: Params, path: str) -> Any:
    """The traced field of ``params`` at a dotted path (``"robot.links"``)."""
    obj = params
    for part in path.split("."):
        obj = getattr(obj, part)
    return obj


def replace_path(params: Params, path: str, value: Any) -> Params:
    """``params`` with the field at a dotted path replaced (no checks: see :func:`check_params`)."""
    head, _, rest = path.partition(".")
    if rest:
        return params.replace(**{head: replace_path(getattr(params, head), rest, value)})
    return params.replace(**{head: value})


def _check(ok: bool, msg: str) -> None:
    if not ok:
        raise ValueError(msg)


def _arr(x: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    """``x`` as a float64 array of ``shape``: numbers (not text, None or bools), all finite."""
    what = f"{name} must be {shape} finite numbers"
    if isinstance(x, (str, bytes)) or x is None:
        raise ConfigTypeError(f"{what}, got {type(x).__name__} {x!r}")
    try:
        a = np.asarray(x)
        elems = a.ravel() if hasattr(x, "dtype") else np.asarray(x, dtype=object).ravel()
    except ValueError:
        raise ValueError(f"{what}, got a ragged {x!r}") from None
    # np.asarray((True, 0, 1)) is an int array: look at the elements for bools.
    if a.dtype.kind not in "iuf" or any(isinstance(e, (bool, np.bool_)) for e in elems.tolist()):
        raise ConfigTypeError(f"{what}, got {x!r} ({a.dtype})")
    a = a.astype(np.float64)
    _check(a.shape == shape, f"{name} must have shape {shape}, got {a.shape}")
    _check(bool(np.all(np.isfinite(a))), f"{name} must be finite, got {a}")
    return a


def make_robot(
    base: Any = (0.0, 0.0, 1.70),
    links: Any = (0.10, 0.30, 0.30),
    lower_deg: Any = (-150.0, -105.0, 0.0),
    upper_deg: Any = (150.0, 105.0, 135.0),
    q0_deg: Any = (0.0, 45.0, 90.0),
    dls_lambda: float = 0.05,
    dls_w0: float = 0.005,
) -> RobotParams:
    """Validated robot parameters; angles in degrees here, stored in rad.

    The fast reachability test needs q1, q2 limits no wider than 360 deg and
    an elbow range inside [0, 180] deg (the q3 > 0 branch of docs/model.md §2).
    """
    base = _arr(base, (3,), "base")
    links = _arr(links, (3,), "links")
    lower = _arr(lower_deg, (3,), "lower_deg")
    upper = _arr(upper_deg, (3,), "upper_deg")
    q0 = _arr(q0_deg, (3,), "q0_deg")
    _check(bool(np.all(links > 0)), f"link lengths must be > 0 m, got {links}")
    _check(bool(np.all(lower < upper)), f"joint limits inverted: lower {lower} must be < upper {upper} (deg)")
    _check(bool(np.all(upper - lower <= 360.0)), "q1, q2 limits must span at most 360 deg")
    _check(0.0 <= lower[2] and upper[2] <= 180.0, "q3 limits must lie in [0, 180] deg (elbow branch q3 > 0)")
    _check(bool(np.all((q0 > lower) & (q0 < upper))), f"q0 {q0} deg must lie strictly inside the joint limits")
    dls_lambda = _real("dls_lambda", dls_lambda, 0.0, math.inf, unit="m")
    dls_w0 = _real("dls_w0", dls_w0, 0.0, math.inf, lo_open=True, unit="m^3")
    return RobotParams(
        base=base,
        links=links,
        lower=np.deg2rad(lower),
        upper=np.deg2rad(upper),
        q0=np.deg2rad(q0),
        dls_lambda=float(dls_lambda),
        dls_w0=float(dls_w0),
    )


def paper_robot() -> RobotParams:
    """The paper's arm (docs/model.md §2)."""
    return make_robot()


def make_launch_box(
    release_lo: Any = (3.5, -0.1, 0.8),
    release_hi: Any = (3.75, 0.1, 1.4),
    landing_lo: Any = (-3.0, -1.0),
    landing_hi: Any = (0.0, 1.0),
    tf_lo: float = 0.5,
    tf_hi: float = 1.5,
    apex_max: float = 3.0,
    tof_min: float = 0.4,
    tof_max: float = 1.2,
) -> LaunchBox:
    """Validated launch box (docs/model.md §3), m and s."""
    rl, rh = _arr(release_lo, (3,), "release_lo"), _arr(release_hi, (3,), "release_hi")
    ll, lh = _arr(landing_lo, (2,), "landing_lo"), _arr(landing_hi, (2,), "landing_hi")
    _check(bool(np.all(rl <= rh)), f"release box inverted: {rl} > {rh}")
    _check(bool(np.all(ll <= lh)), f"landing box inverted: {ll} > {lh}")
    tf_lo, tf_hi = _real("tf_lo", tf_lo, 0.0, math.inf, True, "s"), _real("tf_hi", tf_hi, 0.0, math.inf, True, "s")
    tof_min = _real("tof_min", tof_min, 0.0, math.inf, unit="s")
    tof_max = _real("tof_max", tof_max, 0.0, math.inf, unit="s")
    apex_max = _real("apex_max", apex_max, 0.0, math.inf, True, "m")
    _check(0 < tf_lo <= tf_hi, f"flight time range must satisfy 0 < tf_lo <= tf_hi, got {tf_lo}, {tf_hi}")
    _check(0 <= tof_min < tof_max, f"time-of-flight range must satisfy 0 <= min < max, got {tof_min}, {tof_max}")
    return LaunchBox(
        release_lo=rl,
        release_hi=rh,
        landing_lo=ll,
        landing_hi=lh,
        tf_lo=float(tf_lo),
        tf_hi=float(tf_hi),
        apex_max=float(apex_max),
        tof_min=float(tof_min),
        tof_max=float(tof_max),
    )


_STATIC_FIELDS = {f.name for f in dataclasses.fields(StaticConfig)}


def paper(
    *,
    snr_db: float = 40.0,
    vmax_deg_s: float = 135.0,
    switch_samples: int = 20,
    noise_pos_m: float = 0.0,
    noise_vel_m_s: float = 0.0,
    catch_radius_m: float = 0.02,
    hold_tol_m: float = 0.002,
    g: float = 9.81,
    robot: RobotParams | None = None,
    launch: LaunchBox | None = None,
    drag_k: float = 0.0,
    latency_s: float = 0.0,
    drop_p: float = 0.0,
    prior_scale: float = 1.0,
    throw_var: float = 0.0,
    **static_overrides: Any,
) -> Config:
    """The paper's configuration, with optional overrides.

    Traced values are given in the paper's units (``vmax_deg_s`` in deg/s,
    ``snr_db`` in dB, ``switch_samples`` in samples); any
    :class:`StaticConfig` field (``memory``, ``horizon_steps``, ``noise``,
    ...) may be overridden by name.

    Accepted values (a wrong type raises :class:`ConfigTypeError`, a value
    outside its range ``ValueError``; "int" means an integer, not a bool nor
    20.0; "number" a finite real, not a bool):

    ===============  ========  ==========  ===========================================
    field            unit      default     accepted
    ===============  ========  ==========  ===========================================
    snr_db           dB        40          number in [-100, 300]
    vmax_deg_s       deg/s     135         number in (0, 36000]
    switch_samples   samples   20          int S in [1, horizon_steps]
    noise_pos_m      m         0           number in [0, 10] (noise_mode "absolute")
    noise_vel_m_s    m/s       0           number in [0, 100] (noise_mode "absolute")
    catch_radius_m   m         0.02        number in (0, 1]
    hold_tol_m       m         0.002       number in (0, 1]
    g                m/s^2     9.81        number in (0, 100]
    robot            -         paper arm   a :class:`RobotParams` (:func:`make_robot`)
    launch           -         paper box   a :class:`LaunchBox` (:func:`make_launch_box`)
    drag_k           1/m       0           number in [0, 10] (docs/model.md §11.1)
    latency_s        s         0           number in [0, 1] (§11.2)
    drop_p           -         0           number in [0, 1) (§11.3)
    prior_scale      -         1           number in [0, 1e6] (§11.5)
    throw_var        -         0           number in [0, 2] (§11.9)
    dt               s         0.01        number in [1e-4, 1]
    throw_samples    samples   36          int T in [2, 1000]
    memory           samples   20          int L in [1, T - 1]
    horizon_steps    samples   150         int H in [2, 10000]
    lookahead_steps  instants  120         int in [1, H]
    reach_grid       points    512         int in [16, 65536]
    noise            -         "gaussian"  "gaussian" or "uniform"
    noise_mode       -         "snr"       "snr" or "absolute"
    search           -         "fast"      "fast" or "full"
    coarse           -         16          int in [2, 256]
    fine             -         5           odd int in [1, 255]
    attempts         -         8           int in [1, 1024]
    chunk            episodes  4096        int in [1, 2**20]
    drag_substeps    sub-steps 4           int in [1, 64] (§11.1)
    ===============  ========  ==========  ===========================================

    Jointly, ``attempts * reach_grid <= 2**18`` (the launch sampler holds
    that many time points per launch) and ``chunk * horizon_steps <= 2**25``
    (a chunk holds (chunk, H, 3) noise draws). The bounds keep every shape
    far from hanging XLA or exhausting memory (see the constants above
    :class:`ConfigTypeError`); the physical ones are far outside any
    meaningful value.

    >>> cfg = paper(snr_db=30.0, vmax_deg_s=90.0, switch_samples=10)
    >>> round(float(cfg.params.vmax), 4), cfg.static.memory
    (1.5708, 20)
    """
    unknown = set(static_overrides) - _STATIC_FIELDS
    _check(not unknown, f"unknown configuration field(s): {sorted(unknown)}")
    static = StaticConfig(**static_overrides)
    params = make_params(
        static,
        snr_db=snr_db,
        vmax_deg_s=vmax_deg_s,
        switch_samples=switch_samples,
        noise_pos_m=noise_pos_m,
        noise_vel_m_s=noise_vel_m_s,
        catch_radius_m=catch_radius_m,
        hold_tol_m=hold_tol_m,
        g=g,
        robot=robot,
        launch=launch,
        drag_k=drag_k,
        latency_s=latency_s,
        drop_p=drop_p,
        prior_scale=prior_scale,
        throw_var=throw_var,
    )
    return Config(static=static, params=params)


def make_params(
    static: StaticConfig,
    *,
    snr_db: float,
    vmax_deg_s: float,
    switch_samples: int,
    noise_pos_m: float = 0.0,
    noise_vel_m_s: float = 0.0,
    catch_radius_m: float = 0.02,
    hold_tol_m: float = 0.002,
    g: float = 9.81,
    robot: RobotParams | None = None,
    launch: LaunchBox | None = None,
    drag_k: float = 0.0,
    latency_s: float = 0.0,
    drop_p: float = 0.0,
    prior_scale: float = 1.0,
    throw_var: float = 0.0,
) -> Params:
    """Validated traced parameters for a given static configuration (ranges: the table in :func:`paper`)."""
    if not isinstance(static, StaticConfig):
        raise ConfigTypeError(f"static must be a rals_jax.StaticConfig, got {type(static).__name__}")
    snr_db, vmax_deg_s = check_value("snr_db", snr_db), check_value("vmax_deg_s", vmax_deg_s)
    noise_pos_m, noise_vel_m_s = check_value("noise_pos_m", noise_pos_m), check_value("noise_vel_m_s", noise_vel_m_s)
    catch_radius_m, hold_tol_m = check_value("catch_radius_m", catch_radius_m), check_value("hold_tol_m", hold_tol_m)
    g = check_value("g", g)
    world = {n: check_value(n, v) for n, v in (("drag_k", drag_k), ("latency_s", latency_s), ("drop_p", drop_p))}
    prior_scale = check_value("prior_scale", prior_scale)
    throw_var = check_value("throw_var", throw_var)
    switch_samples = _integer("switch_samples", switch_samples, 1, static.horizon_steps, "samples (<= horizon_steps)")
    if robot is not None and not isinstance(robot, RobotParams):
        raise ConfigTypeError(f"robot must be a rals_jax.RobotParams (make_robot), got {type(robot).__name__}")
    if launch is not None and not isinstance(launch, LaunchBox):
        raise ConfigTypeError(f"launch must be a rals_jax.LaunchBox (make_launch_box), got {type(launch).__name__}")
    return Params(
        snr_db=float(snr_db),
        vmax=math.radians(float(vmax_deg_s)),
        switch_samples=int(switch_samples),
        noise_pos_m=float(noise_pos_m),
        noise_vel_m_s=float(noise_vel_m_s),
        catch_radius=float(catch_radius_m),
        hold_tol=float(hold_tol_m),
        g=float(g),
        robot=paper_robot() if robot is None else robot,
        launch=make_launch_box() if launch is None else launch,
        **world,
        prior_scale=prior_scale,
        throw_var=throw_var,
    )


# (paper() name, Params field, factor paper units -> SI, SI unit)
_SI_SCALARS = (
    ("snr_db", "snr_db", 1.0, "dB"),
    ("vmax_deg_s", "vmax", math.pi / 180.0, "rad/s"),
    ("noise_pos_m", "noise_pos_m", 1.0, "m"),
    ("noise_vel_m_s", "noise_vel_m_s", 1.0, "m/s"),
    ("catch_radius_m", "catch_radius", 1.0, "m"),
    ("hold_tol_m", "hold_tol", 1.0, "m"),
    ("g", "g", 1.0, "m/s^2"),
    ("drag_k", "drag_k", 1.0, "1/m"),
    ("latency_s", "latency_s", 1.0, "s"),
    ("drop_p", "drop_p", 1.0, ""),
    ("prior_scale", "prior_scale", 1.0, ""),
    ("throw_var", "throw_var", 1.0, ""),
)
_ROBOT_SHAPES = {"base": (3,), "links": (3,), "lower": (3,), "upper": (3,), "q0": (3,), "dls_lambda": (), "dls_w0": ()}
_BOX_SHAPES = {"release_lo": (3,), "release_hi": (3,), "landing_lo": (2,), "landing_hi": (2,)} | {
    f: () for f in ("tf_lo", "tf_hi", "apex_max", "tof_min", "tof_max")
}


def check_params(params: Params, static: StaticConfig) -> None:
    """Refuse traced parameters (SI) outside the ranges of :func:`paper`'s table.

    For values that did not come through :func:`make_params`
    (:meth:`Config.replace_params`, ``Params.replace``, a hand-built
    :class:`Config`): the scalars' types and ranges, S within the horizon,
    and the robot's and launch box's leaves finite with their shapes.
    """
    if not isinstance(params, Params):
        raise TypeError(f"config.params must be a rals_jax.Params, got {type(params).__name__}")
    for name, field, factor, unit in _SI_SCALARS:
        _, lo, hi, lo_open = TRACED_RANGES[name]
        _real(f"params.{field}", getattr(params, field), lo * factor, hi * factor, lo_open, unit, name in HI_OPEN)
    _integer("params.switch_samples", params.switch_samples, 1, static.horizon_steps, "samples (<= horizon_steps)")
    for part, cls, shapes in (("robot", RobotParams, _ROBOT_SHAPES), ("launch", LaunchBox, _BOX_SHAPES)):
        obj = getattr(params, part)
        if not isinstance(obj, cls):
            raise TypeError(f"params.{part} must be a rals_jax.{cls.__name__}, got {type(obj).__name__}")
        for field, shape in shapes.items():
            _arr(getattr(obj, field), shape, f"params.{part}.{field}")
