"""The size and work limits of one plan, checked before the work (docs/reliability.md, Fair planning).

Every limit lives here, in :data:`PLAN_LIMITS`; the segmenter (points of a request), the
timescaler (segments of a plan, and the samples of the run before it samples) and the kinematics
(samples of a task) check them, over the bus and in process (``deltaplan plan``) alike, and
refuse with a :class:`~shared.errors.RunTooLargeError` (code ``too_large``, exit code 2) naming
the limit.

``max_samples`` is checked twice: before any work, against a lower bound of the duration from
the path's lengths and speed limits (:func:`min_time`, :func:`check_duration`: a run that would
surely be too long costs nothing), and exactly by the timescaler once the motion laws are known
(before sampling).  The ``large_*`` thresholds are not limits: a stage serves a run above them
on its lane for large runs, so that it does not delay small runs (:mod:`shared.service`).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from shared.errors import RunTooLargeError


@dataclass(frozen=True)
class PlanLimits:
    """Limits of one run; defaults measured on a 2-core machine (docs/reliability.md)."""

    #: points of one request: with a blend at each, about 1 s at the segmenter, 4 s at the
    #: timescaler (the time-optimal bound included) and 1 s at the kinematics on a loaded
    #: 2-core machine, well within a client's 10 s a stage
    max_points: int = 1_000
    #: points of one request planned with ``--fastest`` (its speed optimisation costs about
    #: 80 ms a blend; up to 130 ms of CPU a blend on a loaded 2-core machine, the Adept cycle's,
    #: python -m bench.fastest; docs/design-decisions.md, "The fastest plan's time")
    max_fastest_points: int = 50
    #: samples of one run: its Joint message (280 bytes a sample) fits in the 64 MiB a receiver
    #: decodes (shared.codec.Limits.max_message_bytes): 230 s at 1 ms
    max_samples: int = 230_000
    #: a request of more points than this is a large run (its own lane at each stage)
    large_points: int = 100
    #: ... and with ``--fastest``, of more points than this
    large_fastest_points: int = 10
    #: a task of more samples than this is a large run at the kinematics
    large_samples: int = 50_000

    @property
    def max_segments(self) -> int:
        """Segments of one plan: a point gives at most a line and a blend."""
        return 2 * self.max_points

    @property
    def max_fastest_segments(self) -> int:
        return 2 * self.max_fastest_points


PLAN_LIMITS = PlanLimits()
#: a run streamed in windows (``deltaplan stream``): its samples are never held whole nor sent as
#: one message (the PLC's ring holds a few seconds), so their count is not bounded; the points
#: file is read and segmented whole, so its points are (100,000: a few tens of MB of segments)
STREAM_LIMITS = PlanLimits(max_points=100_000, max_samples=2**62)


def check_count(what: str, count: int, limit_name: str, limit: int, hint: str = "") -> None:
    """RunTooLargeError when ``count`` of ``what`` (``"points"``) is above ``limit`` (the limit
    called ``limit_name``)."""
    if count > limit:
        raise RunTooLargeError(limit_name, f"{count} {what}, more than the {limit} a run may "
                               f"have ({limit_name}){hint}", value=count, limit=limit)


def check_points(count: int, fastest: bool, limits: PlanLimits = PLAN_LIMITS) -> None:
    """The points of one request: ``max_points``, and ``max_fastest_points`` when the planner
    chooses speeds (``fastest``: a blended point leaves its v or v_blend blank,
    :func:`leaves_speeds_blank`)."""
    check_count("points", count, "max_points", limits.max_points, ": plan it in parts")
    if fastest:
        check_count("points with speeds left blank", count, "max_fastest_points",
                    limits.max_fastest_points, ": plan it in parts, or give every blended point its v and v_blend")


def leaves_speeds_blank(points: Any) -> bool:
    """Whether a blended point (rho > 0) leaves its ``v`` or ``v_blend`` blank, so that the
    planner optimises its speeds (points of a table or records of a request; unchecked values
    count as not blended)."""
    for p in points:
        rho = getattr(p, "rho", 0)
        if isinstance(rho, (int, float)) and not isinstance(rho, bool) and rho > 0 \
                and (getattr(p, "v", None) is None
                     or (getattr(p, "v_blend", None) is None and getattr(p, "p", None) is None)):
            return True
    return False


def min_time(length: np.ndarray, v: np.ndarray, a: np.ndarray, j: np.ndarray,
             stops: np.ndarray) -> np.ndarray:
    """A lower bound of the time [s] (M,) to travel ``length`` [m] (M,) at a speed, acceleration
    and jerk of at most ``v``, ``a``, ``j`` (M,) each; where ``stops`` (M,) bool, from rest to
    rest: the most of ``L / v``, ``2 sqrt(L / a)`` (acceleration alone) and
    ``cbrt(32 L / j)`` (jerk alone), else ``L / v``.  Each is the least time of a relaxation of
    the true motion, so none exceeds it; inf or NaN where the inputs overflow."""
    length = np.maximum(np.asarray(length, dtype=float), 0.0)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        t = length / v
        rest = np.maximum(2.0 * np.sqrt(length / a), np.cbrt(32.0 * length / j))
        return np.where(stops, np.maximum(t, rest), t)


def check_duration(times: np.ndarray, names: Sequence[str], cycle: float, kind: str,
                   limits: PlanLimits = PLAN_LIMITS, first_index: int = 0) -> None:
    """RunTooLargeError when the pieces of a path, at least ``times`` [s] (M,) each, need more than
    ``max_samples`` samples of ``cycle`` [s]; it names the piece (``kind`` ``"point"`` or
    ``"segment"``, ``names`` (M,)) at which the path passes the limit.  Pieces whose bound is
    not finite (an overflow) are skipped: the exact checks downstream name them.  The error's
    ``index`` is ``first_index`` plus the piece's position."""
    times = np.asarray(times, dtype=float)
    if times.size == 0:
        return
    finite = np.where(np.isfinite(times), times, 0.0)
    with np.errstate(over="ignore", invalid="ignore"):
        total = np.cumsum(finite)
        samples = total / cycle
    if not samples[-1] > limits.max_samples:   # (NaN: a cycle the exact check refuses)
        return
    k = int(np.argmax(samples > limits.max_samples))
    limit_s = limits.max_samples * cycle
    raise RunTooLargeError("max_samples",
                     f"{kind} {names[k]}: the path up to here takes at least {total[k]:.6g} s, "
                     f"more than the {limits.max_samples} samples of {cycle:g} s ({limit_s:.6g} s) "
                     f"a run may have (max_samples): plan it in parts",
                     value=float(samples[-1]), limit=limits.max_samples,
                     **{kind: names[k], "index": first_index + k})
