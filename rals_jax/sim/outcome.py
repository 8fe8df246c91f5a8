"""The per-episode outcome, declared once (docs/model.md §9).

:data:`SCHEMA` lists every outcome field with its dtypes, unit, fill value
and meaning. Everything else is generated from it: the :class:`Outcome`
pytree the rollout returns, the empty host arrays the engine fills
(:func:`empty_outcomes`), the netCDF attributes of a grid's result
(:func:`netcdf_attrs`) and the table of docs/api.md (:func:`markdown_table`;
tests/sim/test_outcome_schema.py keeps it in step).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from flax import struct

#: Failure causes, in the order of their codes (``cause`` 0 means caught).
CAUSES = ("none", "bad_prediction", "no_time")
NONE, BAD_PREDICTION, NO_TIME = range(len(CAUSES))


@dataclasses.dataclass(frozen=True)
class OutcomeField:
    """One per-episode outcome field.

    Attributes:
      name: field name (also the result's variable name).
      kind: "bool", "int" or "float": the rollout's dtype is bool, int32 or
        the working float.
      store: numpy dtype a grid's result stores it in ("float" for the
        working float).
      unit: SI unit, "" when none.
      fill: value of an episode that has not run yet in a grid's arrays.
      long_name: one line for the result's attributes.
      doc: what it means, with its sentinel values.
    """

    name: str
    kind: str
    store: str
    unit: str
    fill: float | int | bool
    long_name: str
    doc: str


SCHEMA: tuple[OutcomeField, ...] = (
    OutcomeField("caught", "bool", "bool", "", False, "ball caught", "the ball passed within the catch radius"),
    OutcomeField(
        "cause",
        "int",
        "int8",
        "",
        0,
        "failure cause",
        "index into CAUSES: 0 caught, 1 bad_prediction (no target, or the last target farther than the catch "
        "radius from the true path), 2 no_time (a good target the arm did not reach in time)",
    ),
    OutcomeField(
        "catch_step",
        "int",
        "int16",
        "",
        -1,
        "control instant k of the catching interval (-1: not caught)",
        "k of the control period [k dt, (k+1) dt] in which the ball was caught, -1 if not caught",
    ),
    OutcomeField(
        "catch_time_s",
        "float",
        "float",
        "s",
        np.nan,
        "time of the catch (-1: not caught)",
        "time of the closest approach within the catching period, -1 if not caught",
    ),
    OutcomeField(
        "min_distance_m",
        "float",
        "float",
        "m",
        np.nan,
        "closest ball to end-effector distance in flight",
        "smallest ball-to-end-effector distance over the flight (checked periods), -1 if none was checked",
    ),
    OutcomeField(
        "start_time_s",
        "float",
        "float",
        "s",
        np.nan,
        "first instant the arm moved (-1: never)",
        "first control instant at which a joint moved (negative: before release), -1 if the arm never moved",
    ),
    OutcomeField(
        "target_error_m",
        "float",
        "float",
        "m",
        np.nan,
        "last target to the true path (-1: no target)",
        "distance from the last selected target to the true ball path, -1 if no target was ever selected",
    ),
    OutcomeField(
        "has_target", "bool", "bool", "", False, "a catch point was ever selected", "a catch point was ever selected"
    ),
)

#: Field names, in schema order.
OUTCOME_VARS: tuple[str, ...] = tuple(f.name for f in SCHEMA)
_FIELDS = {f.name: f for f in SCHEMA}


def _outcome_doc() -> str:
    lines = ["Per-episode outcome (leading axis: episodes); generated from :data:`SCHEMA`.", "", "Attributes:"]
    for f in SCHEMA:
        unit = f", {f.unit}" if f.unit else ""
        lines.append(f"  {f.name}: {f.kind}{unit}. {f.doc}.")
    return "\n".join(lines)


# A plain class with one annotation per field, made a flax pytree dataclass.
Outcome = struct.dataclass(
    type(
        "Outcome",
        (),
        {"__annotations__": {f.name: "jnp.ndarray" for f in SCHEMA}, "__doc__": _outcome_doc(), "__module__": __name__},
    )
)


def store_dtype(name: str, float_dtype) -> np.dtype:
    """The numpy dtype a grid's result stores field ``name`` in (``float_dtype``: the working float)."""
    f = _FIELDS[name]
    return np.dtype(float_dtype if f.store == "float" else f.store)


def empty_outcomes(n: int, float_dtype) -> dict[str, np.ndarray]:
    """(n,) host arrays of every field, filled with the not-yet-run value (NaN for floats)."""
    return {f.name: np.full(n, f.fill, store_dtype(f.name, float_dtype)) for f in SCHEMA}


def netcdf_attrs(name: str) -> dict:
    """CF-style attributes of field ``name`` in a grid's result (long_name, units, flag values for causes)."""
    f = _FIELDS[name]
    attrs: dict = {"long_name": f.long_name}
    if f.unit:
        attrs["units"] = f.unit
    if name == "cause":
        attrs |= {"flag_values": np.arange(len(CAUSES), dtype=np.int8), "flag_meanings": " ".join(CAUSES)}
    return attrs


def markdown_table() -> str:
    """The outcome fields as a markdown table (docs/api.md's outcome table)."""
    rows = ["| field | type | unit | meaning |", "|---|---|---|---|"]
    rows += [f"| `{f.name}` | {f.kind} | {f.unit or '-'} | {f.doc} |" for f in SCHEMA]
    return "\n".join(rows)


__all__ = [
    "BAD_PREDICTION",
    "CAUSES",
    "NONE",
    "NO_TIME",
    "OUTCOME_VARS",
    "SCHEMA",
    "Outcome",
    "OutcomeField",
    "empty_outcomes",
    "markdown_table",
    "netcdf_attrs",
    "store_dtype",
]
