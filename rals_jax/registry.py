"""The one table of configuration fields (issue #24): every traced parameter and static size, once.

Everything else is derived from :data:`FIELDS` and :data:`STATIC`:

- :class:`rals_jax.config.Params` (its scalar leaves, their order and SI defaults),
  :func:`rals_jax.paper`'s and :func:`rals_jax.config.make_params`' keyword
  arguments, defaults and range checks, :func:`rals_jax.config.check_params`,
  ``config.TRACED_RANGES`` / ``config.HI_OPEN``;
- the grid axes, their units and aliases (:mod:`rals_jax.engine.axes`), the
  axes that draw their own launches;
- the per-episode inputs of every batch (:data:`rals_jax.sim.episode.BASE_PATHS`);
- the configuration's plain-dict form and hash (:func:`rals_jax.config.config_to_dict`,
  :func:`~rals_jax.config.config_hash`), which model files and sweep
  directories record.

Adding a traced scalar is one :class:`Field` at the end of :data:`FIELDS`
with ``since=2`` (plus the physics that reads ``params.<path>``): it is then
a ``paper()`` keyword, a checked Params leaf, a grid axis, a sweep-file
``[config]`` key and part of the configuration hash, while every existing
model file and results directory keeps its hash (a ``since=2`` field is
written only away from its default). This module imports nothing of
rals_jax, so every other module may import it.
"""

from __future__ import annotations

import dataclasses
import math

#: ``since`` of the fields of the first configuration format: always written, so always hashed.
FIRST = 1
#: ``since`` of fields added after the format was fixed: written only away from their default,
#: so a configuration that leaves them at it keeps the bytes and the hash it always had.
LATER = 2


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
#: Sub-steps of the drag integration per control period (docs/model.md §11.1).
MAX_DRAG_SUBSTEPS = 64


@dataclasses.dataclass(frozen=True)
class Field:
    """One traced leaf of :class:`rals_jax.config.Params`.

    Attributes:
      path: dotted Params path (``"vmax"``, ``"robot.links"``); the value is stored there in SI.
      si_unit: unit of the stored value ("" for a pure number).
      doc: what it is (the Params docstring line).
      arg: :func:`rals_jax.paper` keyword (paper units), None for a leaf set through
        ``make_robot`` / ``make_launch_box`` (the ``robot`` / ``launch`` arguments).
      unit: unit of ``arg`` (default: ``si_unit``).
      scale: factor from ``arg``'s unit to SI (deg/s -> rad/s: pi / 180).
      lo, hi, lo_open, hi_open: accepted range of ``arg``, paper units (both ends closed unless open).
      hi_static: for an integer, the :class:`~rals_jax.config.StaticConfig` field that bounds it
        (``hi`` is then that field's own bound, the most a grid axis may hold before a configuration).
      default: ``paper()``'s default, paper units.
      integer: an integer (not a bool nor 20.0), stored as int.
      shape: shape of the leaf (vector leaves of the robot and launch box).
      since: :data:`FIRST` (always in the configuration dict) or :data:`LATER` (only away from default).
      sweepable: a grid axis by its path.
      per_episode: carried per episode by every batch, swept or not (one compiled program for all).
      sets_launches: changes how launches are drawn (a grid over it draws one launch set per value).
      json_list: written as a list of numbers in the configuration dict (vectors; the launch box's scalars).
    """

    path: str
    si_unit: str
    doc: str
    arg: str | None = None
    unit: str | None = None
    scale: float = 1.0
    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    hi_open: bool = False
    hi_static: str | None = None
    default: float | int | None = None
    integer: bool = False
    shape: tuple[int, ...] = ()
    since: int = FIRST
    sweepable: bool = True
    per_episode: bool = False
    sets_launches: bool = False
    json_list: bool = False

    @property
    def paper_unit(self) -> str:
        """The unit of the ``paper()`` keyword."""
        return self.si_unit if self.unit is None else self.unit

    @property
    def si_default(self) -> float | int | None:
        """The default as Params stores it (SI)."""
        if self.default is None or self.integer:
            return self.default
        return float(self.default) * self.scale

    def from_si(self, value):
        """A stored (SI) value in ``paper()``'s unit (``math.degrees`` for rad/s -> deg/s: the same float)."""
        return value if self.scale == 1.0 else value * (1.0 / self.scale)

    @property
    def part(self) -> str | None:
        """``"robot"`` / ``"launch"`` for a leaf of a sub-structure, None for a top-level scalar."""
        head, dot, _ = self.path.partition(".")
        return head if dot else None

    @property
    def leaf(self) -> str:
        """The field name inside its structure (``"links"`` for ``"robot.links"``)."""
        return self.path.rpartition(".")[2]


def _scalar(path: str, si_unit: str, lo: float, hi: float, default: float, doc: str, **kw) -> Field:
    """A traced scalar, carried per episode, that ``paper()`` takes (under its own name unless ``arg``)."""
    return Field(path, si_unit, doc, arg=kw.pop("arg", path), lo=lo, hi=hi, default=default, per_episode=True, **kw)


def _robot(leaf: str, unit: str, doc: str, shape: tuple[int, ...] = (3,)) -> Field:
    return Field(f"robot.{leaf}", unit, doc, shape=shape, per_episode=shape == (), json_list=shape != ())


def _launch(leaf: str, unit: str, doc: str, shape: tuple[int, ...] = ()) -> Field:
    return Field(f"launch.{leaf}", unit, doc, shape=shape, sets_launches=True, json_list=True)


#: Every traced leaf, in Params order: the first-format scalars, the robot, the launch box, the later scalars.
#: The ranges are physical, far outside any meaningful value, and keep every derived quantity finite.
FIELDS: tuple[Field, ...] = (
    # Noise 1e5 x the signal rms .. 1e-15 of it (float64 resolution).
    _scalar("snr_db", "dB", -100.0, 300.0, 40.0, "signal-to-noise ratio, dB (noise_mode 'snr')"),
    # Up to 100 turns per second.
    _scalar(
        "vmax",
        "rad/s",
        0.0,
        36_000.0,
        135.0,
        "joint-velocity limit, rad/s, the same for every joint",
        arg="vmax_deg_s",
        unit="deg/s",
        scale=math.pi / 180.0,
        lo_open=True,
    ),
    # S within the simulated flight; the grid's bound before a configuration is the largest horizon.
    _scalar(
        "switch_samples",
        "samples",
        1,
        MAX_HORIZON_STEPS,
        20,
        "S, flight samples before the switch to least squares",
        integer=True,
        hi_static="horizon_steps",
    ),
    # The scene is a few metres and release speeds about 6 m/s.
    _scalar("noise_pos_m", "m", 0.0, 10.0, 0.0, "position noise std in absolute mode, m"),
    _scalar("noise_vel_m_s", "m/s", 0.0, 100.0, 0.0, "velocity noise std in absolute mode, m/s"),
    # Above 1 m (the paper's arm reaches 0.6 m) a "catch" means nothing.
    _scalar(
        "catch_radius",
        "m",
        0.0,
        1.0,
        0.02,
        "ball-to-end-effector distance that counts as a catch, m",
        arg="catch_radius_m",
        lo_open=True,
    ),
    _scalar(
        "hold_tol",
        "m",
        0.0,
        1.0,
        0.002,
        "target distance under which the arm holds still, m",
        arg="hold_tol_m",
        lo_open=True,
    ),
    # Up to 10 earth gravities. Gravity shapes the launches: not a per-episode input.
    Field(
        "g",
        "m/s^2",
        "gravity, m/s^2 (along -z)",
        arg="g",
        lo=0.0,
        hi=100.0,
        lo_open=True,
        default=9.81,
        sets_launches=True,
    ),
    _robot("base", "m", "arm base position in the world frame, m"),
    _robot("links", "m", "l1 (base to shoulder, down), l2, l3, m"),
    _robot("lower", "rad", "lower joint limits, rad (open interval)"),
    _robot("upper", "rad", "upper joint limits, rad (open interval)"),
    _robot("q0", "rad", "initial joint angles, rad"),
    _robot("dls_lambda", "m", "damping of the damped least-squares inverse, m", ()),
    _robot("dls_w0", "m^3", "manipulability |det J| below which damping starts, m^3", ()),
    _launch("release_lo", "m", "release box, low corner, m", (3,)),
    _launch("release_hi", "m", "release box, high corner, m", (3,)),
    _launch("landing_lo", "m", "landing (x, y) box, low corner, m", (2,)),
    _launch("landing_hi", "m", "landing (x, y) box, high corner, m", (2,)),
    _launch("tf_lo", "s", "shortest flight time to the ground, s"),
    _launch("tf_hi", "s", "longest flight time to the ground, s"),
    _launch("apex_max", "m", "highest allowed apex, m"),
    _launch("tof_min", "s", "shortest allowed time of flight to the catch point, s"),
    _launch("tof_max", "s", "longest allowed time of flight to the catch point, s"),
    # docs/model.md §11. Quadratic drag: a ping-pong ball is about 0.13 1/m, 10 is a feather.
    _scalar(
        "drag_k",
        "1/m",
        0.0,
        10.0,
        0.0,
        "quadratic-drag constant k of a = -g z - k |v| v, 1/m (§11.1; 0: the paper's drag-free ball)",
        since=LATER,
    ),
    # The flight lasts at most 1.5 s.
    _scalar("latency_s", "s", 0.0, 1.0, 0.0, "sensing latency of the flight samples, s (§11.2)", since=LATER),
    # A frame-drop probability; 1 would leave no sample at all.
    _scalar("drop_p", "", 0.0, 1.0, 0.0, "probability that a flight sample is lost (§11.3)", hi_open=True, since=LATER),
    # 0 trusts the predictor exactly; 1e6 is as good as no prior.
    _scalar("prior_scale", "", 0.0, 1e6, 1.0, "factor on the fused estimator's prior variances (§11.5)", since=LATER),
    # Spreads are per unit of throw_var (docs/model.md §11.9); beyond 2 the speed profile of many
    # swings reverses the hand before release (alpha > 1.5), which no thrower does.
    _scalar(
        "throw_var", "", 0.0, 2.0, 0.0, "throw variability level (§11.9; 0: every throw is the template)", since=LATER
    ),
)


@dataclasses.dataclass(frozen=True)
class Static:
    """One :class:`rals_jax.config.StaticConfig` field: its check, its place in ``paper()``'s table and in the hash.

    Attributes:
      name: the StaticConfig field (and ``paper()`` keyword).
      unit: its unit, for ``paper()``'s table.
      kind: "int", "float" or "choice".
      lo, hi: accepted range (inclusive); ``hi`` may name an earlier field, whose value
        plus ``hi_offset`` bounds this one (L < T: ``hi="throw_samples", hi_offset=-1``).
      what: the unit text of the error message (``"samples (1 <= L < T)"``).
      symbol: the paper's letter for it (T, L, H), used in the table of the fields bounded by it.
      choices: the accepted texts of a "choice".
      odd: an odd integer only.
      since: :data:`FIRST` (always written) or :data:`LATER` (written only away from the default).
      outcome_free: no outcome depends on it, so a sweep's hash leaves it out (a sweep resumed
        with another value is the same sweep).
    """

    name: str
    unit: str
    kind: str
    lo: float = 0
    hi: float | str = math.inf
    hi_offset: int = 0
    what: str = ""
    symbol: str = ""
    choices: tuple[str, ...] = ()
    odd: bool = False
    since: int = FIRST
    outcome_free: bool = False


def _choice(name: str, choices: tuple[str, ...]) -> Static:
    return Static(name, "-", "choice", choices=choices)


#: The static fields, in StaticConfig order (the defaults are StaticConfig's).
STATIC: tuple[Static, ...] = (
    Static("dt", "s", "float", *DT_RANGE, what="s"),
    Static("throw_samples", "samples", "int", 2, MAX_THROW_SAMPLES, what="samples", symbol="T"),
    Static("memory", "samples", "int", 1, "throw_samples", -1, "samples (1 <= L < T)", "L"),
    Static("horizon_steps", "samples", "int", 2, MAX_HORIZON_STEPS, what="samples", symbol="H"),
    Static("lookahead_steps", "instants", "int", 1, "horizon_steps", what="instants (<= horizon_steps)"),
    Static("reach_grid", "points", "int", 16, MAX_REACH_GRID, what="time points"),
    _choice("noise", NOISE_KINDS),
    _choice("noise_mode", NOISE_MODES),
    _choice("search", SEARCH_KINDS),
    Static("coarse", "-", "int", 2, MAX_COARSE, what="candidates"),
    Static("fine", "-", "int", 1, MAX_FINE, what="candidates, odd", odd=True),
    Static("attempts", "-", "int", 1, MAX_ATTEMPTS, what="attempts"),
    Static("chunk", "episodes", "int", 1, MAX_CHUNK, what="episodes", outcome_free=True),
    Static("drag_substeps", "sub-steps", "int", 1, MAX_DRAG_SUBSTEPS, what="sub-steps", since=LATER),
)

#: The fields by Params path, and the ``paper()`` keywords' fields by keyword.
BY_PATH: dict[str, Field] = {f.path: f for f in FIELDS}
BY_ARG: dict[str, Field] = {f.arg: f for f in FIELDS if f.arg is not None}
STATIC_BY_NAME: dict[str, Static] = {s.name: s for s in STATIC}


def scalars() -> tuple[Field, ...]:
    """The top-level traced scalars (``paper()`` keywords), in Params order."""
    return tuple(f for f in FIELDS if f.part is None)


def leaves(part: str) -> tuple[Field, ...]:
    """The leaves of the ``"robot"`` or ``"launch"`` structure, in field order."""
    return tuple(f for f in FIELDS if f.part == part)


__all__ = [
    "BY_ARG",
    "BY_PATH",
    "FIELDS",
    "FIRST",
    "LATER",
    "STATIC",
    "STATIC_BY_NAME",
    "Field",
    "Static",
    "leaves",
    "scalars",
]
