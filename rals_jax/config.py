"""Configuration: static sizes (hashable, set shapes) apart from traced parameters.

A :class:`Config` is a pytree whose only leaves are the traced parameters
(:class:`Params`): SNR, joint-velocity limit, switching time, robot geometry,
launch box. Changing any of them never recompiles a jitted function. The
:class:`StaticConfig` part (time step, sample counts, horizon, algorithm
choices) is pytree aux-data: changing it compiles a new program.

All values are SI (m, s, rad) inside; degrees appear only in :func:`paper`'s
keyword arguments (``vmax_deg_s``, ``*_deg``), as in the paper.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
from flax import struct

NOISE_KINDS = ("gaussian", "uniform")
NOISE_MODES = ("snr", "absolute")
SEARCH_KINDS = ("fast", "full")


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
      attempts: rejection-sampling attempts per launch and round.
      chunk: episodes simulated together; larger batches are sorted by the
        time their ball leaves reach and run chunk by chunk (bounded memory,
        early stop per chunk). Outcomes do not depend on it.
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

    def __post_init__(self) -> None:
        _check(self.dt > 0 and math.isfinite(self.dt), f"dt must be > 0 s, got {self.dt}")
        _check(self.throw_samples >= 2, f"throw_samples must be >= 2, got {self.throw_samples}")
        _check(
            1 <= self.memory < self.throw_samples,
            f"memory L must satisfy 1 <= L < T = {self.throw_samples}, got {self.memory}",
        )
        _check(self.horizon_steps >= 2, f"horizon_steps must be >= 2, got {self.horizon_steps}")
        _check(self.lookahead_steps >= 1, f"lookahead_steps must be >= 1, got {self.lookahead_steps}")
        _check(self.reach_grid >= 16, f"reach_grid must be >= 16, got {self.reach_grid}")
        _check(self.noise in NOISE_KINDS, f"noise must be one of {NOISE_KINDS}, got {self.noise!r}")
        _check(self.noise_mode in NOISE_MODES, f"noise_mode must be one of {NOISE_MODES}, got {self.noise_mode!r}")
        _check(self.search in SEARCH_KINDS, f"search must be one of {SEARCH_KINDS}, got {self.search!r}")
        _check(self.coarse >= 2, f"coarse must be >= 2, got {self.coarse}")
        _check(self.fine >= 1 and self.fine % 2 == 1, f"fine must be odd and >= 1, got {self.fine}")
        _check(self.attempts >= 1, f"attempts must be >= 1, got {self.attempts}")
        _check(self.chunk >= 1, f"chunk must be >= 1, got {self.chunk}")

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


@struct.dataclass
class Config:
    """A whole configuration: ``static`` (aux data) and ``params`` (traced)."""

    static: StaticConfig = struct.field(pytree_node=False)
    params: Params

    def replace_params(self, **kw: Any) -> Config:
        """A copy with some traced parameters replaced (SI units)."""
        return self.replace(params=self.params.replace(**kw))


def _check(ok: bool, msg: str) -> None:
    if not ok:
        raise ValueError(msg)


def _arr(x: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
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
    _check(dls_lambda >= 0 and dls_w0 > 0, "dls_lambda must be >= 0 and dls_w0 > 0")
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
    _check(0 < tf_lo <= tf_hi, f"flight time range must satisfy 0 < tf_lo <= tf_hi, got {tf_lo}, {tf_hi}")
    _check(0 <= tof_min < tof_max, f"time-of-flight range must satisfy 0 <= min < max, got {tof_min}, {tof_max}")
    _check(apex_max > 0, f"apex_max must be > 0 m, got {apex_max}")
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
    **static_overrides: Any,
) -> Config:
    """The paper's configuration, with optional overrides.

    Traced values are given in the paper's units (``vmax_deg_s`` in deg/s,
    ``snr_db`` in dB, ``switch_samples`` in samples); any
    :class:`StaticConfig` field (``memory``, ``horizon_steps``, ``noise``,
    ...) may be overridden by name.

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
) -> Params:
    """Validated traced parameters for a given static configuration."""
    for name, v in (("snr_db", snr_db), ("vmax_deg_s", vmax_deg_s), ("g", g)):
        _check(
            isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, bool),
            f"{name} must be a number, got {v!r}",
        )
        _check(math.isfinite(float(v)), f"{name} must be finite, got {v}")
    _check(vmax_deg_s > 0, f"vmax_deg_s must be > 0 deg/s, got {vmax_deg_s}")
    _check(g > 0, f"g must be > 0 m/s^2, got {g}")
    _check(
        isinstance(switch_samples, (int, np.integer)) and not isinstance(switch_samples, bool),
        f"switch_samples must be an integer number of samples, got {switch_samples!r}",
    )
    _check(
        1 <= switch_samples <= static.horizon_steps,
        f"switch_samples S must satisfy 1 <= S <= horizon ({static.horizon_steps}), got {switch_samples}",
    )
    _check(noise_pos_m >= 0 and noise_vel_m_s >= 0, "absolute noise levels must be >= 0")
    _check(catch_radius_m > 0 and hold_tol_m > 0, "catch_radius_m and hold_tol_m must be > 0 m")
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
    )
