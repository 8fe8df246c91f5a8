"""Compare per-episode outcomes across machines: what may differ, and what may not.

XLA generates different code for different CPUs (vector width, fused
multiply-add or not, the order of a reduction), so the same program gives
results that differ in the last bits of float32. The closed loop of a
rollout (estimate -> target -> joint velocity -> pose -> next check)
amplifies such a difference: in most episodes it stays at the float32
rounding level (about 1e-6 m), in a few it grows to millimetres, and an
episode whose deciding quantity sits next to a threshold may then fall on
the other side of it. Stored outcomes recorded on one CPU are therefore
compared with those of another under rules that say what such a difference
can look like, so that a real change (a constant, a line of code, a key)
still fails:

* **Discrete fields** (``caught``, ``cause``, ``catch_step``,
  ``has_target``) may differ in at most ``max_flip_fraction`` of the
  episodes, and each such *flip* must be a near-threshold case that the
  outcome itself shows:

  - ``caught`` flipped: the closest approach ``min_distance_m`` crossed the
    catch radius, and both values lie within ``margin_m`` of it;
  - both caught, ``catch_step`` moved by at most ``max_step_shift``
    periods: the ball passed the radius at a period boundary;
  - both missed with a target, ``cause`` flipped between bad_prediction and
    no_time: ``target_error_m`` crossed the catch radius, both values within
    ``margin_m`` of it;
  - both missed, ``has_target`` flipped: the catch-point search's
    reachability test decided differently on a candidate at the edge of the
    workspace. The outcome records no margin for that test, so these are
    allowed only where they cannot change a success (missed in both runs)
    and at most ``max_target_flips`` of them.

  A catch radius that changed, a switch step that moved, another noise
  key: each gives flips that no such rule explains, or too many of them.
* **Success rate**: within ``max_rate_points`` percentage points.
* **Floats** are compared only where the trajectory has not diverged:
  episodes with the same discrete outcome whose float fields all agree
  within ``float_atol`` are *close*; the others are *diverged*, allowed in
  at most ``max_diverged_fraction`` of the episodes. A systematic change
  (a controller gain off by 1 %) moves the floats of most episodes and
  fails there even when no discrete field moves.

:func:`compare_outcomes` returns a :class:`Comparison` (``ok`` and a
readable ``summary()``); :func:`assert_outcomes_match` raises with it.
The default :class:`Tolerance` is justified, number by number, in its
docstring from measurements of the golden episodes (tests/golden/test_golden.py)
on several CPUs and under XLA's emulation of an older one.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

DISCRETE = ("caught", "cause", "catch_step", "has_target")
#: Float fields compared where the trajectory has not diverged, and the unit of their tolerance.
FLOATS = ("catch_time_s", "min_distance_m", "start_time_s", "target_error_m")


@dataclasses.dataclass(frozen=True)
class Tolerance:
    """What two runs of the same code on two CPUs may differ by.

    Measured on the golden episodes (9 configuration x method pairs of 2000
    episodes, tests/golden/test_golden.py) against the record made on an Intel
    Sapphire Rapids: on an AMD Zen 5, natively and with
    ``--xla_cpu_max_isa=AVX2``, no flip and at most 1 diverged episode per
    pair; with ``AVX`` or ``SSE4_2`` (no FMA: the widest code-generation
    difference XLA offers on x86), at most 1 flip per pair (a catch one
    period later; one launch whose path grazes the workspace losing its
    target in all three methods) and at most 9 diverged episodes, the
    largest float change of a close episode 5.2e-6, the diverged episodes'
    closest approach moving by up to 6.3 mm. Each count and float bound
    below leaves a margin of about 4x over those; ``margin_m`` covers the
    largest divergence seen.

    Attributes:
      catch_radius_m: the catch radius both runs used, m (the threshold
        ``caught`` and ``cause`` are decided by).
      margin_m: how near the catch radius a deciding distance must be, in
        both runs, for a flip to count as a near-threshold case, m. 10 mm:
        a diverged trajectory moved its closest approach by up to 6.3 mm.
      max_step_shift: periods by which the catch step of an episode caught
        in both runs may move.
      max_flip_fraction: flipped episodes allowed, as a fraction of all
        (0.5 %: 10 of 2000; measured at most 1); at least one.
      max_target_flips: ``has_target`` flips allowed (measured at most 1).
      max_rate_points: success-rate difference allowed, percentage points.
      float_atol: per float field, the difference under which an episode
        is close (seconds or metres): 2e-5, about 4x the largest change of a
        close episode measured; ``start_time_s`` is a multiple of the
        control period, so it is exact up to float32 rounding.
      max_diverged_fraction: episodes whose floats moved more than that
        (2 %: 40 of 2000; measured at most 9).
    """

    catch_radius_m: float = 0.02
    margin_m: float = 0.01
    max_step_shift: int = 1
    max_flip_fraction: float = 0.005
    max_target_flips: int = 3
    max_rate_points: float = 0.5
    float_atol: Mapping[str, float] = dataclasses.field(
        default_factory=lambda: {
            "catch_time_s": 2e-5,
            "min_distance_m": 2e-5,
            "start_time_s": 1e-6,
            "target_error_m": 2e-5,
        }
    )
    max_diverged_fraction: float = 0.02


@dataclasses.dataclass(frozen=True)
class Comparison:
    """The result of :func:`compare_outcomes`.

    Attributes:
      n: episodes compared.
      flips: indices of episodes whose discrete outcome differs.
      unexplained: (index, reason) of flips that no near-threshold rule explains.
      target_flips: indices of the ``has_target`` flips (explained only up to the budget).
      diverged: indices of episodes with the same discrete outcome but a float change over ``float_atol``.
      rate_points: success rate of ``got`` minus that of ``want``, percentage points.
      problems: every violated rule, one line each ("" when ``ok``).
    """

    n: int
    flips: np.ndarray
    unexplained: tuple
    target_flips: np.ndarray
    diverged: np.ndarray
    rate_points: float
    problems: tuple

    @property
    def ok(self) -> bool:
        return not self.problems

    def summary(self) -> str:
        head = (
            f"{self.n} episodes: {self.flips.size} flipped ({len(self.unexplained)} unexplained, "
            f"{self.target_flips.size} has_target), {self.diverged.size} diverged, "
            f"success rate {self.rate_points:+.2f} points"
        )
        return "\n".join([head, *self.problems])


def _crossed(a: float, b: float, threshold: float, margin: float) -> bool:
    """The two values lie on either side of the threshold, both within the margin of it."""
    near = abs(a - threshold) <= margin and abs(b - threshold) <= margin and a >= 0 and b >= 0
    return bool(near and (a < threshold) != (b < threshold))


def _flip_reason(g: dict, w: dict, i: int, tol: Tolerance) -> str:
    """'' when flip i is a near-threshold case (module docstring), else why not."""
    r, m = tol.catch_radius_m, tol.margin_m
    gc, wc = bool(g["caught"][i]), bool(w["caught"][i])
    if gc != wc:
        if _crossed(g["min_distance_m"][i], w["min_distance_m"][i], r, m):
            return ""
        return (
            f"caught {wc} -> {gc} but min_distance_m {w['min_distance_m'][i]:.6g} -> {g['min_distance_m'][i]:.6g} m "
            f"did not cross the catch radius {r} m within {m} m"
        )
    if gc:
        shift = abs(int(g["catch_step"][i]) - int(w["catch_step"][i]))
        if shift <= tol.max_step_shift and g["cause"][i] == w["cause"][i] == 0:
            return ""
        return f"caught in both, catch_step {w['catch_step'][i]} -> {g['catch_step'][i]}"
    if "has_target" in w and bool(g["has_target"][i]) != bool(w["has_target"][i]):
        return ""  # counted against max_target_flips by the caller
    if g["cause"][i] != w["cause"][i]:
        if _crossed(g["target_error_m"][i], w["target_error_m"][i], r, m):
            return ""
        return (
            f"cause {w['cause'][i]} -> {g['cause'][i]} but target_error_m {w['target_error_m'][i]:.6g} -> "
            f"{g['target_error_m'][i]:.6g} m did not cross the catch radius {r} m within {m} m"
        )
    return f"missed in both, catch_step {w['catch_step'][i]} -> {g['catch_step'][i]}"


def _fields(outcome, names) -> dict:
    """The named fields the outcome has, as arrays (a mapping may hold a subset, e.g. a reference's)."""
    if isinstance(outcome, Mapping):
        return {f: np.asarray(outcome[f]) for f in names if f in outcome}
    return {f: np.asarray(getattr(outcome, f)) for f in names if hasattr(outcome, f)}


def _allowed(fraction: float, n: int) -> int:
    """How many episodes a fraction allows: at least one, so that a small sample is not held to zero."""
    return max(1, int(fraction * n))


def compare_outcomes(got, want, tol: Tolerance | None = None) -> Comparison:
    """Compare two runs' per-episode outcomes under the rules of the module docstring.

    Args:
      got, want: an :class:`rals_jax.Outcome` or a mapping of its field
        names to (n,) arrays: the run under test and the record. The
        record may hold a subset of the fields (it must have ``caught``;
        ``got`` must have all of them): only those are compared, and a
        flip whose rule needs a missing field is unexplained.
      tol: the rules' bounds (default :class:`Tolerance`).

    Returns:
      a :class:`Comparison`; ``ok`` is False when any rule is violated.
    """
    tol = tol or Tolerance()
    g, w = _fields(got, DISCRETE + FLOATS), _fields(want, DISCRETE + FLOATS)
    if "caught" not in w or set(w) - set(g):
        raise ValueError(f"'want' must have 'caught', and 'got' every field of 'want' ({sorted(w)}); got {sorted(g)}")
    g = {f: g[f] for f in w}
    n = w["caught"].shape[0]
    if any(a.shape != (n,) for a in (*g.values(), *w.values())):
        raise ValueError(f"outcome fields must all have shape ({n},): got {[a.shape for a in g.values()]}")
    # A field the record lacks (a reference records no has_target) is a rule that cannot explain a flip.
    missing = np.full(n, -1.0)
    for f in ("min_distance_m", "target_error_m"):
        g.setdefault(f, missing)
        w.setdefault(f, missing)
    differs = np.zeros(n, bool)
    for f in DISCRETE:
        if f in w:
            differs |= g[f] != w[f]
    flips = np.flatnonzero(differs)
    reasons = [(int(i), _flip_reason(g, w, i, tol)) for i in flips]
    unexplained = tuple((i, why) for i, why in reasons if why)
    target_flips = np.flatnonzero(
        differs & (g["has_target"] != w["has_target"]) & ~g["caught"] & ~w["caught"] if "has_target" in w else 0
    )
    moved = np.zeros(n, bool)
    for f in (f for f in FLOATS if f in w):
        moved |= ~(np.abs(g[f].astype(np.float64) - w[f].astype(np.float64)) <= tol.float_atol[f])
    diverged = np.flatnonzero(moved & ~differs)
    rate = 100.0 * (float(np.mean(g["caught"])) - float(np.mean(w["caught"])))

    problems = []
    if flips.size > _allowed(tol.max_flip_fraction, n):
        problems.append(f"{flips.size} episodes flipped, more than {tol.max_flip_fraction:.1%} of {n}")
    problems += [f"episode {i}: {why}" for i, why in unexplained[:10]]
    if len(unexplained) > 10:
        problems.append(f"... and {len(unexplained) - 10} more unexplained flips")
    if target_flips.size > tol.max_target_flips:
        problems.append(f"{target_flips.size} has_target flips, more than {tol.max_target_flips}")
    if abs(rate) > tol.max_rate_points:
        problems.append(f"success rate moved by {rate:+.2f} points, more than {tol.max_rate_points}")
    if diverged.size > _allowed(tol.max_diverged_fraction, n):
        worst = {f: float(np.max(np.abs(g[f][diverged] - w[f][diverged]))) for f in FLOATS}
        problems.append(
            f"{diverged.size} episodes' floats moved beyond float_atol, more than {tol.max_diverged_fraction:.1%} "
            f"of {n} (largest change per field: {worst})"
        )
    return Comparison(n, flips, unexplained, target_flips, diverged, rate, tuple(problems))


def assert_outcomes_match(got, want, tol: Tolerance | None = None, where: str = "") -> Comparison:
    """:func:`compare_outcomes`, raising an AssertionError with its summary when a rule is violated."""
    c = compare_outcomes(got, want, tol)
    if not c.ok:
        raise AssertionError(f"{where}: outcomes differ beyond the cross-CPU rules\n{c.summary()}")
    return c
