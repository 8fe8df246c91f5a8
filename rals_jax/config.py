"""Configuration: static sizes (hashable, set shapes) apart from traced parameters.

A :class:`Config` is a pytree whose only leaves are the traced parameters
(:class:`Params`): SNR, joint-velocity limit, switching time, robot geometry,
launch box. Changing any of them never recompiles a jitted function. The
:class:`StaticConfig` part (time step, sample counts, horizon, algorithm
choices) is pytree aux-data: changing it compiles a new program.

All values are SI (m, s, rad) inside; degrees appear only in :func:`paper`'s
keyword arguments (``vmax_deg_s``, ``*_deg``), as in the paper.

Every traced field's name, units, range, default and place in the
configuration hash come from one table, :data:`rals_jax.registry.FIELDS`
(static fields: :data:`rals_jax.registry.STATIC`): :class:`Params`,
:func:`paper`'s keywords, :func:`check_params` and the configuration's
plain-dict form (:func:`config_to_dict`, :func:`config_hash`, which model
files and sweep directories record) are derived from it here.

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
import hashlib
import inspect
import json
import math
import operator
from typing import Any

import numpy as np
from flax import struct

from rals_jax import registry

# The static fields' bounds, with their reasons, are the registry's (re-exported: the public names stay here).
from rals_jax.registry import DT_RANGE as DT_RANGE
from rals_jax.registry import MAX_ATTEMPTS as MAX_ATTEMPTS
from rals_jax.registry import MAX_CHUNK as MAX_CHUNK
from rals_jax.registry import MAX_COARSE as MAX_COARSE
from rals_jax.registry import MAX_DRAG_SUBSTEPS as MAX_DRAG_SUBSTEPS
from rals_jax.registry import MAX_FINE as MAX_FINE
from rals_jax.registry import MAX_HORIZON_STEPS as MAX_HORIZON_STEPS
from rals_jax.registry import MAX_REACH_GRID as MAX_REACH_GRID
from rals_jax.registry import MAX_THROW_SAMPLES as MAX_THROW_SAMPLES
from rals_jax.registry import NOISE_KINDS as NOISE_KINDS
from rals_jax.registry import NOISE_MODES as NOISE_MODES
from rals_jax.registry import SEARCH_KINDS as SEARCH_KINDS

#: The sampler's loop draws ``attempts`` cheap pre-tests for each of its slots
#: and runs the reach_grid-point check on one of them; the product bounds the
#: per-slot work and memory of one iteration (64 x the paper's 8 x 512).
MAX_ATTEMPTS_X_REACH_GRID = 2**18
#: A chunk holds its flight noise (chunk, H, 3), and with search "full"
#: (chunk, lookahead) candidates per instant: 2**25 (55 x the paper's
#: 4096 x 150) keeps them near 1 GB in float64.
MAX_CHUNK_X_HORIZON = 2**25
#: Accepted ranges of the traced scalars, in :func:`paper`'s units, from :data:`rals_jax.registry.FIELDS`
#: (where each bound's reason is given): name: (unit, low, high, low end excluded).
TRACED_RANGES = {f.arg: (f.paper_unit, f.lo, f.hi, f.lo_open) for f in registry.scalars() if not f.integer}
#: Fields of TRACED_RANGES whose high end is excluded.
HI_OPEN = frozenset(f.arg for f in registry.scalars() if f.hi_open)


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


def _integer(name: str, v: Any, lo: int, hi: int, unit: str = "", why: str = "") -> int:
    """``v`` as an int, refused unless an integer (not bool, not 20.0) within [lo, hi].

    Any integer scalar is one: Python's, numpy's, a 0-d numpy or JAX integer
    array. ``why`` follows the range in the messages (e.g. what bounds it).
    """
    rng = _interval(lo, hi, False, unit) + why
    try:
        if isinstance(v, (bool, np.bool_)):
            raise TypeError
        i = operator.index(v)
    except TypeError:
        raise ConfigTypeError(f"{name} must be an integer in {rng}, got {type(v).__name__} {v!r}") from None
    if not lo <= i <= hi:
        raise ValueError(f"{name} must be an integer in {rng}, got {v!r}")
    return int(i)


def is_real_number(v: Any) -> bool:
    """A real number of Python or numpy (int or float scalar), not a bool: what a number-valued field may hold."""
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def is_integer_number(v: Any) -> bool:
    """An integer of Python or numpy, not a bool."""
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


def check_int(name: str, value: Any, lo: int, hi: int, unit: str = "", why: str = "") -> int:
    """``value`` as an int in [lo, hi]: a bool, 20.0 or text is a :class:`ConfigTypeError`, out of range ValueError.

    The one integer check of the package; ``why`` (e.g. " (launches a call)") follows the range in its messages.
    """
    return _integer(name, value, lo, hi, unit, why)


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


def _check_static(f: registry.Static, v: Any, static: Any) -> Any:
    """One StaticConfig field checked as its registry entry says (bounds by other fields from ``static``)."""
    if f.kind == "float":
        return _real(f.name, v, f.lo, f.hi, unit=f.what)
    if f.kind == "choice":
        return _choice(f.name, v, f.choices)
    hi = getattr(static, f.hi) + f.hi_offset if isinstance(f.hi, str) else f.hi
    i = _integer(f.name, v, f.lo, hi, f.what)
    _check(not f.odd or i % 2 == 1, f"{f.name} must be odd, in [{f.lo}, {f.hi}], got {i}")
    return i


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
        for f in registry.STATIC:  # in field order: a bound names an earlier, checked, field
            set_(f.name, _check_static(f, getattr(self, f.name), self))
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


def _params_class() -> type:
    """:class:`Params`, built from :data:`rals_jax.registry.FIELDS` so that a new traced scalar is one entry there.

    Layout (the pytree's leaf order): the first-format scalars (required),
    ``robot``, ``launch``, then the later scalars with their SI defaults (so
    code that builds a Params without them still works).
    """
    top = registry.scalars()
    first = [f for f in top if f.since == registry.FIRST]
    later = [f for f in top if f.since != registry.FIRST]
    ann = {f.path: "Any" for f in first} | {"robot": "RobotParams", "launch": "LaunchBox"}
    ann |= {f.path: "Any" for f in later}
    lines = [f"  {f.path}: {f.doc}." for f in first] + ["  robot: the arm.", "  launch: the launch box."]
    lines += [f"  {f.path}: {f.doc}." for f in later]
    doc = "Traced parameters: everything a sweep may vary without recompiling.\n\nAttributes:\n" + "\n".join(lines)
    ns = {"__annotations__": ann, "__doc__": doc, "__module__": __name__, "__qualname__": "Params"}
    ns |= {f.path: f.si_default for f in later}
    return struct.dataclass(type("Params", (), ns))


#: Traced parameters: everything a sweep may vary without recompiling (fields: :data:`rals_jax.registry.FIELDS`).
Params = _params_class()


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
#: First-format scalars: ``robot`` and ``launch`` follow them in Params, paper()'s signature and its table.
_N_FIRST = sum(f.since == registry.FIRST for f in registry.scalars())
#: How a keyword's type reads in paper()'s signature and table (the sweep file's [config] reads the signature).
_KIND = {True: "int", False: "float"}


def _accepted(f: registry.Field) -> str:
    """The 'accepted' column of :func:`paper`'s table for a traced scalar."""
    if f.integer:
        return f"int in [{f.lo}, {f.hi_static}]"
    return "number in " + _interval(f.lo, f.hi, f.lo_open, "", f.hi_open)


def _static_accepted(s: registry.Static) -> str:
    """The 'accepted' column of :func:`paper`'s table for a static field."""
    if s.kind == "choice":
        return " or ".join(f'"{c}"' for c in s.choices)
    if s.kind == "float":
        return "number in " + _interval(s.lo, s.hi)
    hi = s.hi
    if isinstance(hi, str):
        hi = registry.STATIC_BY_NAME[hi].symbol + (f" - {-s.hi_offset}" if s.hi_offset else "")
    kind = "odd int" if s.odd else "int"
    return f"{kind}{' ' + s.symbol if s.symbol else ''} in [{s.lo}, {hi}]"


def _table() -> str:
    """:func:`paper`'s table of fields, units, defaults and accepted values, from the registry."""
    rows = [(f.arg, f.paper_unit or "-", f"{f.default:g}", _accepted(f)) for f in registry.scalars()]
    rows[_N_FIRST:_N_FIRST] = [
        ("robot", "-", "paper arm", "a :class:`RobotParams` (:func:`make_robot`)"),
        ("launch", "-", "paper box", "a :class:`LaunchBox` (:func:`make_launch_box`)"),
    ]
    defaults = StaticConfig()
    for s in registry.STATIC:
        d = getattr(defaults, s.name)
        rows.append((s.name, s.unit, f'"{d}"' if isinstance(d, str) else f"{d:g}", _static_accepted(s)))
    widths = [max(len(r[i]) for r in rows) for i in range(3)] + [44]
    rule = "  ".join("=" * w for w in widths)
    fmt = lambda r: "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip()  # noqa: E731
    # The docstring indents the first line; the others get its four spaces here.
    return "\n    ".join([rule, fmt(("field", "unit", "default", "accepted")), rule, *map(fmt, rows), rule])


def paper(*, robot: RobotParams | None = None, launch: LaunchBox | None = None, **overrides: Any) -> Config:
    """The paper's configuration, with optional overrides.

    Traced values are given in the paper's units (``vmax_deg_s`` in deg/s,
    ``snr_db`` in dB, ``switch_samples`` in samples); any
    :class:`StaticConfig` field (``memory``, ``horizon_steps``, ``noise``,
    ...) may be overridden by name. The keywords, their defaults and ranges
    are those of :data:`rals_jax.registry.FIELDS` (the signature says so).

    Accepted values (a wrong type raises :class:`ConfigTypeError`, a value
    outside its range ``ValueError``; "int" means an integer, not a bool nor
    20.0; "number" a finite real, not a bool):

    {table}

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
    traced = {k: overrides.pop(k) for k in list(overrides) if k in registry.BY_ARG}
    unknown = set(overrides) - _STATIC_FIELDS
    _check(not unknown, f"unknown configuration field(s): {sorted(unknown)}")
    static = StaticConfig(**overrides)
    return Config(static=static, params=make_params(static, robot=robot, launch=launch, **traced))


def make_params(
    static: StaticConfig, *, robot: RobotParams | None = None, launch: LaunchBox | None = None, **values: Any
) -> Params:
    """Validated traced parameters for a given static configuration (keywords and ranges: :func:`paper`'s table)."""
    if not isinstance(static, StaticConfig):
        raise ConfigTypeError(f"static must be a rals_jax.StaticConfig, got {type(static).__name__}")
    unknown = sorted(set(values) - set(registry.BY_ARG))
    if unknown:
        raise TypeError(f"make_params() got unexpected keyword argument(s) {unknown}")
    si = {}
    for f in registry.scalars():
        v = values.get(f.arg, f.default)
        if f.integer:
            hi = getattr(static, f.hi_static)
            si[f.path] = _integer(f.arg, v, f.lo, hi, f"{f.paper_unit} (<= {f.hi_static})")
        else:
            si[f.path] = check_value(f.arg, v) * f.scale
    if robot is not None and not isinstance(robot, RobotParams):
        raise ConfigTypeError(f"robot must be a rals_jax.RobotParams (make_robot), got {type(robot).__name__}")
    if launch is not None and not isinstance(launch, LaunchBox):
        raise ConfigTypeError(f"launch must be a rals_jax.LaunchBox (make_launch_box), got {type(launch).__name__}")
    robot = paper_robot() if robot is None else robot
    return Params(robot=robot, launch=make_launch_box() if launch is None else launch, **si)


def _signature(fn, first: list[inspect.Parameter]) -> inspect.Signature:
    """``fn``'s signature with the registry's keywords (and defaults) in place of ``**values`` / ``**overrides``."""
    kw = inspect.Parameter.KEYWORD_ONLY
    traced = [inspect.Parameter(f.arg, kw, default=f.default, annotation=_KIND[f.integer]) for f in registry.scalars()]
    parts = [inspect.Parameter(n, kw, default=None, annotation=f"{c} | None") for n, c in _PARTS]
    old = inspect.signature(fn)
    rest = [p for p in old.parameters.values() if p.kind is inspect.Parameter.VAR_KEYWORD and p.name != "values"]
    return old.replace(parameters=[*first, *traced[:_N_FIRST], *parts, *traced[_N_FIRST:], *rest])


_PARTS = (("robot", "RobotParams"), ("launch", "LaunchBox"))
paper.__signature__ = _signature(paper, [])
paper.__doc__ = paper.__doc__.replace("{table}", _table())
make_params.__signature__ = _signature(
    make_params, [inspect.Parameter("static", inspect.Parameter.POSITIONAL_OR_KEYWORD, annotation="StaticConfig")]
)


def check_params(params: Params, static: StaticConfig) -> None:
    """Refuse traced parameters (SI) outside the ranges of :func:`paper`'s table.

    For values that did not come through :func:`make_params`
    (:meth:`Config.replace_params`, ``Params.replace``, a hand-built
    :class:`Config`): the scalars' types and ranges, S within the horizon,
    and the robot's and launch box's leaves finite with their shapes.
    """
    if not isinstance(params, Params):
        raise TypeError(f"config.params must be a rals_jax.Params, got {type(params).__name__}")
    top = registry.scalars()
    for f in top:
        if not f.integer:
            lo, hi, v = f.lo * f.scale, f.hi * f.scale, getattr(params, f.path)
            _real(f"params.{f.path}", v, lo, hi, f.lo_open, f.si_unit, f.hi_open)
    for f in top:
        if f.integer:
            hi = getattr(static, f.hi_static)
            _integer(f"params.{f.path}", getattr(params, f.path), f.lo, hi, f"{f.si_unit} (<= {f.hi_static})")
    for part, cls in (("robot", RobotParams), ("launch", LaunchBox)):
        obj = getattr(params, part)
        if not isinstance(obj, cls):
            raise TypeError(f"params.{part} must be a rals_jax.{cls.__name__}, got {type(obj).__name__}")
        for f in registry.leaves(part):
            _arr(getattr(obj, f.leaf), f.shape, f"params.{f.path}")


# --------------------------------------------------------------------------- the configuration as a plain dict


def config_to_dict(config: Config) -> dict:
    """Plain-JSON form of a configuration: static fields, scalar params, robot, launch box (SI).

    What model files and sweep manifests record, and what :func:`config_hash`
    hashes. A field the registry marks ``since=LATER`` is written only away
    from its default: a configuration that leaves it there keeps the bytes
    and the hash it had before the field existed, so every existing model
    file and results directory still matches.
    """
    p = config.params
    defaults = StaticConfig()
    static = {
        s.name: getattr(config.static, s.name)
        for s in registry.STATIC
        if s.since == registry.FIRST or getattr(config.static, s.name) != getattr(defaults, s.name)
    }
    params = {}
    for f in registry.scalars():
        v = float(getattr(p, f.path))  # S too: the first format wrote it as a float
        if f.since == registry.FIRST or v != f.si_default:
            params[f.path] = v
    out = {"static": static, "params": params}
    for part in ("robot", "launch"):
        obj = getattr(p, part)
        out[part] = {f.leaf: _plain(getattr(obj, f.leaf), f.json_list) for f in registry.leaves(part)}
    return out


def _plain(value: Any, as_list: bool) -> float | list[float]:
    """A leaf as JSON numbers: a flat list of floats (vectors, the launch box's scalars) or a float."""
    return [float(v) for v in np.asarray(value).reshape(-1)] if as_list else float(value)


def config_hash(cfg_dict: dict) -> str:
    """SHA-256 of the canonical JSON of :func:`config_to_dict`'s output."""
    return hashlib.sha256(json.dumps(cfg_dict, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def outcome_config_hash(config: Config) -> str:
    """:func:`config_hash` less the static fields no outcome depends on (``static.chunk``): a sweep's identity."""
    d = config_to_dict(config)
    free = {s.name for s in registry.STATIC if s.outcome_free}
    d["static"] = {k: v for k, v in d["static"].items() if k not in free}
    return config_hash(d)


def config_from_dict(d: dict) -> Config:
    """Inverse of :func:`config_to_dict` (every value checked as :func:`paper` checks it)."""
    r, lb, p = d["robot"], d["launch"], d["params"]
    robot = make_robot(
        base=r["base"],
        links=r["links"],
        lower_deg=np.rad2deg(r["lower"]),
        upper_deg=np.rad2deg(r["upper"]),
        q0_deg=np.rad2deg(r["q0"]),
        dls_lambda=r["dls_lambda"],
        dls_w0=r["dls_w0"],
    )
    launch = make_launch_box(**{k: (v[0] if len(v) == 1 else v) for k, v in lb.items()})
    traced = {}
    for f in registry.scalars():
        if f.since == registry.FIRST or f.path in p:  # a first-format field is required
            v = f.from_si(p[f.path])
            traced[f.arg] = int(v) if f.integer else v
    return paper(robot=robot, launch=launch, **traced, **d["static"])
