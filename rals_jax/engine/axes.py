"""Grid axes: ``method`` plus any traced parameter by its path (docs/algorithm.md, "Grids").

A :class:`Grid` is a Cartesian product of named axes, each simulated on the
same ``n_launches`` launches and noise draws. Axis names are ``"method"``
(preset names or :class:`rals_jax.Method` values), ``"vmax_deg_s"`` (the
joint-velocity limit in deg/s, the paper's unit) and any field of the traced
:class:`rals_jax.Params` by its dotted path, in SI units: ``"snr_db"`` (dB),
``"switch_samples"`` (samples), ``"catch_radius"`` (m), ``"hold_tol"`` (m),
``"noise_pos_m"``, ``"noise_vel_m_s"``, ``"vmax"`` (rad/s),
``"robot.links"`` (three lengths per value, m), ``"robot.base"``,
``"robot.lower"`` / ``"robot.upper"`` / ``"robot.q0"`` (rad),
``"robot.dls_lambda"``, ``"robot.dls_w0"``. :func:`axis_names` lists them.

Gravity ``g`` (m/s^2) and the launch box ``launch.*`` (``launch.tf_hi`` s,
``launch.release_lo`` three numbers, m, ...) set how the launches are drawn:
a grid over them draws one set of launches per value (:func:`launch_axes`),
from the same key, so the sets share their random draws as far as the
sampler's acceptance allows; every other axis's cells share their launches
(the paired design).

Every value is checked as :func:`rals_jax.paper` (or
:func:`rals_jax.config.make_robot`) would check it, before anything compiles.
"""

from __future__ import annotations

import difflib
import functools
import math
from collections.abc import Mapping, Sequence
from typing import Any

import jax
import numpy as np

from rals_jax import registry
from rals_jax.config import (
    Config,
    RobotParams,
    StaticConfig,
    check_int,
    check_params,
    check_value,
    is_real_number,
    make_robot,
    paper,
    param_paths,
    replace_path,
)
from rals_jax.sim.methods import METHODS, PRESETS, Method

#: The paper's four axes: the dims of a grid made the classic way, ``Grid(method, snr_db, vmax_deg_s, S, n)``.
GRID_AXES = ("method", "snr_db", "vmax_deg_s", "switch_samples")
#: Most episodes (cells x launches) one grid may have, the cap of a sweep file: the outcomes alone take
#: 21 bytes an episode in float32 (21 GB for 10^9), and the run order and the result as much again.
MAX_GRID_EPISODES = 10**9
#: The result Dataset's dimension of the ``method`` axis. Not ``method``: that is also the keyword of
#: xarray's inexact selection, so ``ds.sel(method="rals")`` would silently select nothing and return
#: every method; ``ds.sel(method_name="rals")`` selects one.
METHOD_DIM = "method_name"
#: Axes whose values are given in other units than their field (the ``paper()`` keyword of a field stored in
#: other units, :data:`rals_jax.registry.FIELDS`): name -> (field path, factor to SI, unit).
ALIASES = {f.arg: (f.path, f.scale, f.paper_unit) for f in registry.FIELDS if f.arg is not None and f.scale != 1.0}
#: Units of the fields (SI; "1" for a pure number), for the result's coordinate attributes.
UNITS = {f.path: f.si_unit or "1" for f in registry.FIELDS}


@functools.cache
def _paths() -> dict[str, tuple[int, ...]]:
    # The fields and shapes of Params, from the paper's configuration (built once; do not mutate).
    return param_paths(paper().params)


def axis_names() -> tuple[str, ...]:
    """Every valid axis name: ``method``, ``vmax_deg_s`` and every sweepable traced Params path."""
    return ("method", *ALIASES, *(p for p in _paths() if registry.BY_PATH[p].sweepable))


def sets_launches(name: str) -> bool:
    """Whether axis ``name`` changes how launches are drawn (gravity, the launch box)."""
    f = registry.BY_PATH.get(field_of(name))
    return f is not None and f.sets_launches


def launch_axes(grid: Grid) -> tuple[str, ...]:
    """The grid's axes that draw their own launches, in dim order."""
    return tuple(n for n in grid.names if sets_launches(n))


def field_of(name: str) -> str:
    """The Params path an axis sets (``"vmax_deg_s"`` -> ``"vmax"``)."""
    return ALIASES[name][0] if name in ALIASES else name


def axis_unit(name: str) -> str:
    """The unit of an axis's values ("" for method)."""
    if name == "method":
        return ""
    return ALIASES[name][2] if name in ALIASES else UNITS.get(name, "")


def dim_name(name: str) -> str:
    """The result Dataset's dimension of grid axis ``name``: :data:`METHOD_DIM` for ``method``, else the name."""
    return METHOD_DIM if name == "method" else name


def to_si(name: str, value):
    """An axis value in its field's SI units."""
    return value * ALIASES[name][1] if name in ALIASES else value


def with_value(params, name: str, value):
    """``params`` with axis ``name`` set to one of its values, in SI as the field holds it (float, int S or array)."""
    field = field_of(name)
    if registry.BY_PATH[field].integer:
        return replace_path(params, field, value)
    si = np.asarray(to_si(name, np.asarray(value, float)))
    return replace_path(params, field, float(si) if si.ndim == 0 else si)


def check_axis_name(name: Any) -> str:
    """``name`` if it is a valid axis, else a ValueError listing the valid ones."""
    if not isinstance(name, str):
        raise TypeError(f"grid axis names are strings, got {type(name).__name__} {name!r}")
    valid = axis_names()
    if name not in valid:
        close = difflib.get_close_matches(name, valid, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ValueError(f"unknown grid axis {name!r}{hint}; valid axes: {', '.join(valid)}")
    return name


def _values(name: str, values) -> tuple:
    """Normalise one axis's values (types and shapes; ranges are checked against a configuration later)."""
    if name == "method":
        if isinstance(values, (str, Method)):
            values = [values]
    elif is_real_number(values) or isinstance(values, (str, bytes)):
        values = [values]
    if isinstance(values, jax.Array):  # the same values as a numpy array would be
        values = np.asarray(values)
    if isinstance(values, np.ndarray):
        values = list(values) if values.ndim else [values.item()]
    if not isinstance(values, Sequence):
        raise ValueError(f"grid axis {name!r} needs a list of values, got {type(values).__name__}")
    values = list(values)
    if not values:
        raise ValueError(f"grid axis {name!r} is empty")
    out: list = []
    if name == "method":
        for v in values:
            if isinstance(v, Method):
                out.append(v)
            elif isinstance(v, str) and v in PRESETS:
                out.append(PRESETS[v])
            else:
                raise ValueError(
                    f"unknown method {v!r} in the grid; choose from {METHODS} or pass rals_jax.Method values"
                )
        names = [m.name for m in out]
        if len(set(names)) != len(names):
            raise ValueError(f"grid axis 'method' has repeated method names: {names}")
        return tuple(out)
    shape = _paths()[field_of(name)]
    entry = registry.BY_PATH[field_of(name)]
    for v in values:
        if isinstance(v, (jax.Array, np.ndarray)) and v.ndim == 0:
            v = v.item()  # a 0-d numpy or JAX number is the number: jnp.float32(40) as 40.0
        if shape == ():
            if entry.integer:
                # paper()'s rule (config.check_int): an int, not 20.0, nan or a bool; the horizon is checked
                # against the configuration later (Grid.check).
                out.append(check_int(f"grid axis {name!r}", v, entry.lo, entry.hi, entry.si_unit))
            else:
                if not is_real_number(v) or not math.isfinite(float(v)):
                    raise ValueError(f"grid axis {name!r} needs finite numbers, got {v!r}")
                out.append(float(v))
        else:
            ok = not isinstance(v, (str, bytes))
            a = np.asarray(v, dtype=float) if ok and np.asarray(v).dtype.kind in "iuf" else None
            if a is None or a.shape != shape or not np.all(np.isfinite(a)):
                raise ValueError(
                    f"grid axis {name!r} needs values of {len(shape) and shape[0]} finite numbers, got {v!r}"
                )
            out.append(tuple(float(x) for x in a))
    if len(set(out)) != len(out):
        raise ValueError(f"grid axis {name!r} has repeated values: {out}")
    return tuple(out)


class Grid:
    """A Cartesian grid of cells, each simulated on the same ``n_launches`` launches.

    Two ways to make one:

    - the paper's four axes, as before: ``Grid(method=("classical", "rals"),
      snr_db=(40.0,), vmax_deg_s=(135.0,), switch_samples=(20,),
      n_launches=1000)`` (positional in that order too); every one of the
      four is a dim of the result, with those defaults;
    - any axes: ``Grid(axes={"method": ["classical"], "catch_radius": [0.01,
      0.02], "vmax_deg_s": [90.0, 135.0]}, n_launches=500)``: exactly those
      dims, in that order (``method`` is required). Fields not swept take the
      configuration's value.

    Attributes:
      axes: ((name, values), ...) in dim order.
      n_launches: launches per cell (the same launches in every cell).
      <axis name>: that axis's values (``grid.snr_db``; ``grid.method``: the
        method names); ``grid[name]`` gives them too, methods as Method.
    """

    __slots__ = ("axes", "n_launches", "paper_form")

    def __init__(
        self,
        method: Any = None,
        snr_db: Any = None,
        vmax_deg_s: Any = None,
        switch_samples: Any = None,
        n_launches: int = 1000,
        *,
        axes: Mapping[str, Any] | None = None,
    ) -> None:
        classic = {"method": method, "snr_db": snr_db, "vmax_deg_s": vmax_deg_s, "switch_samples": switch_samples}
        if axes is not None:
            given = [k for k, v in classic.items() if v is not None]
            if given:
                raise ValueError(f"give the axes either as axes= or as the paper's keywords, not both ({given})")
            if not isinstance(axes, Mapping):
                raise TypeError(f"axes must be a mapping of axis name to values, got {type(axes).__name__}")
            if not axes:
                raise ValueError("a grid needs at least the 'method' axis")
            names = [check_axis_name(k) for k in axes]
            if "method" not in names:
                raise ValueError("a grid needs a 'method' axis (e.g. axes={'method': ['classical'], ...})")
            fields = [field_of(n) for n in names]
            if len(set(fields)) != len(fields):
                raise ValueError(f"two axes set the same field: {names}")
            paper_form = False
        else:
            defaults = {
                "method": ("classical", "rals"),
                "snr_db": (40.0,),
                "vmax_deg_s": (135.0,),
                "switch_samples": (20,),
            }
            axes = {k: defaults[k] if v is None else v for k, v in classic.items()}
            paper_form = True
        normal = tuple((name, _values(name, vals)) for name, vals in axes.items())
        set_ = object.__setattr__
        set_(self, "axes", normal)
        set_(self, "paper_form", paper_form)
        if paper_form:
            if any(v <= 0 for v in self["vmax_deg_s"]):
                raise ValueError(f"vmax_deg_s must be > 0 deg/s, got {self['vmax_deg_s']}")
            if any(s < 1 for s in self["switch_samples"]):
                raise ValueError(f"switch_samples S must be >= 1, got {self['switch_samples']}")
        if not is_real_number(n_launches) or float(n_launches) != int(n_launches) or int(n_launches) < 1:
            raise ValueError(f"n_launches must be a positive integer, got {n_launches!r}")
        set_(self, "n_launches", int(n_launches))

    def __setattr__(self, name, value):
        raise AttributeError("Grid is immutable")

    def __getitem__(self, name: str) -> tuple:
        """The values of axis ``name`` (methods as :class:`rals_jax.Method`)."""
        for n, v in self.axes:
            if n == name:
                return v
        raise KeyError(f"the grid has no axis {name!r}; its axes: {self.names}")

    def __getattr__(self, name: str):
        """An axis's values as an attribute: ``grid.snr_db``, ``grid.vmax_deg_s``; ``grid.method`` the names.

        Kept on purpose, not a leftover: the paper's grids were read this way
        before ``grid[name]`` existed, and the notebooks, sweeps, CLI and tests
        still do. Only reached for names that are not real attributes; an
        unset slot (a Grid being copied or unpickled) is a plain AttributeError.
        """
        if name in ("axes", "n_launches", "paper_form"):
            raise AttributeError(name)
        for n, v in object.__getattribute__(self, "axes"):
            if n == name:
                return tuple(m.name for m in v) if n == "method" else v
        raise AttributeError(f"{type(self).__name__} has no axis or attribute {name!r}")

    def __eq__(self, other) -> bool:
        return isinstance(other, Grid) and self.axes == other.axes and self.n_launches == other.n_launches

    def __hash__(self) -> int:
        return hash((self.axes, self.n_launches))

    def __repr__(self) -> str:
        inner = ", ".join(f"{n}={self.__getattr__(n)!r}" for n in self.names)
        return f"Grid({inner}, n_launches={self.n_launches})"

    @property
    def names(self) -> tuple[str, ...]:
        """Axis names, in dim order."""
        return tuple(n for n, _ in self.axes)

    @property
    def methods(self) -> tuple[Method, ...]:
        return self["method"]

    @property
    def shape(self) -> tuple[int, ...]:
        """Cells per axis, in dim order."""
        return tuple(len(v) for _, v in self.axes)

    @property
    def n_cells(self) -> int:
        return math.prod(self.shape)

    @property
    def n_episodes(self) -> int:
        return self.n_cells * self.n_launches

    def with_launches(self, n: int) -> Grid:
        """The same axes with ``n`` launches per cell."""
        if self.paper_form:
            return Grid(self["method"], *(self[a] for a in GRID_AXES[1:]), n_launches=n)
        return Grid(axes=dict(self.axes), n_launches=n)

    def check(self, config: Config | StaticConfig) -> None:
        """Refuse, as :func:`rals_jax.paper` would, any axis value out of range for this configuration.

        A :class:`StaticConfig` alone checks only S against the horizon.
        """
        if isinstance(config, StaticConfig):
            names = self.names
            bad = [s for s in self["switch_samples"] if s > config.horizon_steps] if "switch_samples" in names else []
            if bad:
                raise ValueError(f"switch_samples {bad} are beyond the horizon H = {config.horizon_steps} samples")
            return
        self.check(config.static)
        for name, values in self.axes:
            if name != "method":
                for v in values:
                    check_axis_value(name, v, config)

    def to_dict(self) -> dict:
        """JSON-able description (methods by name). The paper form gives its four axes as keys."""
        d = {
            n: [m.name for m in v] if n == "method" else [list(x) if isinstance(x, tuple) else x for x in v]
            for n, v in self.axes
        }
        if self.paper_form:
            return d | {"n_launches": self.n_launches}
        return {"axes": d, "n_launches": self.n_launches}

    @staticmethod
    def from_dict(d: dict) -> Grid:
        """The inverse of :meth:`to_dict` (preset methods only)."""
        if not isinstance(d, dict):
            raise TypeError(f"a grid description must be a dict, got {type(d).__name__}")
        if "axes" in d:
            unknown = set(d) - {"axes", "n_launches"}
            if unknown:
                raise ValueError(f"unknown grid field(s): {sorted(unknown)}")
            return Grid(axes=d["axes"], n_launches=d.get("n_launches", 1000))
        unknown = set(d) - set(GRID_AXES) - {"n_launches"}
        if unknown:
            valid = (*GRID_AXES, "n_launches", "axes")
            close = {u: difflib.get_close_matches(str(u), valid, n=1) for u in sorted(unknown, key=str)}
            hint = "".join(f" (did you mean {c[0]!r} for {u!r}?)" for u, c in close.items() if c)
            raise ValueError(
                f"unknown grid field(s): {sorted(unknown, key=str)}{hint}; for other axes use {{'axes': {{...}}}}"
            )
        return Grid(**d)

    def cells(self) -> dict[str, np.ndarray]:
        """Every cell's axis values and ``<axis>_index`` positions, flattened in C order: (n_cells, ...) arrays.

        ``method`` holds the method names; vector fields are (n_cells, 3).
        """
        mesh = np.meshgrid(*(np.arange(n) for n in self.shape), indexing="ij")
        idx = [m.ravel() for m in mesh]
        out = {}
        for (name, values), i in zip(self.axes, idx, strict=True):
            vals = [m.name for m in values] if name == "method" else values
            out[name] = np.asarray(vals)[i]
            out[f"{name}_index"] = i
        return out


def check_axis_value(name: str, value, config: Config) -> None:
    """Refuse one axis value as :func:`rals_jax.paper` / :func:`~rals_jax.config.make_robot` would."""
    field = field_of(name)
    f = registry.BY_PATH[field]
    if f.arg is not None and not f.integer:
        # paper()'s ranges are in its units: an axis by its SI path (vmax, rad/s) is converted (to deg/s).
        check_value(f.arg, f.from_si(value) if name == field else value)
    params = with_value(config.params, name, value)
    check_params(params, config.static)
    if field.startswith("robot."):
        _check_robot(params.robot)
    if field.startswith("launch."):
        _check_box(params.launch)


def _check_robot(robot: RobotParams) -> None:
    """Run the robot through :func:`rals_jax.config.make_robot`'s checks (angles back in degrees)."""
    make_robot(
        base=np.asarray(robot.base),
        links=np.asarray(robot.links),
        lower_deg=np.degrees(np.asarray(robot.lower)),
        upper_deg=np.degrees(np.asarray(robot.upper)),
        q0_deg=np.degrees(np.asarray(robot.q0)),
        dls_lambda=float(np.asarray(robot.dls_lambda)),
        dls_w0=float(np.asarray(robot.dls_w0)),
    )


def _check_box(box) -> None:
    """Run the launch box through :func:`rals_jax.config.make_launch_box`'s checks."""
    from rals_jax.config import make_launch_box

    make_launch_box(**{f: np.asarray(getattr(box, f)) for f in box.__dataclass_fields__})


def cell_value(name: str, value, dtype):
    """One cell's value of axis ``name`` as the SI array its field takes."""
    if registry.BY_PATH[field_of(name)].integer:
        return np.asarray(value, np.int32)
    return np.asarray(to_si(name, np.asarray(value, np.float64)), dtype)


__all__ = [
    "ALIASES",
    "GRID_AXES",
    "MAX_GRID_EPISODES",
    "METHOD_DIM",
    "UNITS",
    "Grid",
    "axis_names",
    "axis_unit",
    "cell_value",
    "check_axis_name",
    "check_axis_value",
    "dim_name",
    "field_of",
    "with_value",
]
