"""The feed hold of the streaming mode (pure numpy): a controlled stop along the buffered path.

From the trip cycle ``k0`` on, the playback rate of the buffered setpoints ramps 1 -> 0 over
``T`` seconds as ``rate = 1 - (10 x^3 - 15 x^4 + 6 x^5)``, ``x = tau / T`` (the quintic
smoothstep: slope and curvature zero at both ends); the path index advances by its integral,
``u = k0 + T (x - 2.5 x^4 + 3 x^5 - x^6) / cycle`` [samples], and ends ``T / (2 cycle)``
samples after ``k0`` (:func:`hold_samples`).  Between two samples the path is the cubic Hermite
curve through their positions and velocities (the buffer's own velocities, which the gateway's
gate holds consistent with the positions), so the commanded positions are C2 in time and their
jerk has no step at the trip: ``rate`` leaves 1 with zero slope and curvature and reaches 0
(at rest) the same way.

The acceleration along the path is ``p''(u) rate^2 + p'(u) rate'``: the path's own (scaled
down by ``rate^2``) plus at most ``|p'| 1.875 / T``; the jerk, ``p''' rate^3 + 3 p'' rate
rate' + p' rate''``, adds at most ``3 |p''| 1.875 / T + |p'| 5.78 / T^2``.  A path at its jerk
limit at the trip, with that jerk against its velocity, therefore leaves the limit by a little
(measured in docs/plc-interface.md, "Streaming mode").
Shapes: positions / velocities (M, 5) machine units [/s].
"""
from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np


def hold_samples(duration: float, cycle: float) -> int:
    """Samples ahead of the trip sample that a hold of ``duration`` [s] needs: the path covers
    ``duration / (2 cycle)`` samples and the Hermite curve needs the sample after that."""
    return int(math.ceil(duration / (2.0 * cycle) - 1e-9)) + 1


def hold_cycles(duration: float, cycle: float) -> int:
    """Cycles [count] the hold takes: ``ceil(duration / cycle)``."""
    return int(math.ceil(duration / cycle - 1e-9))


def hold_setpoints(samples: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]], k0: int,
                   steps: np.ndarray, duration: float, cycle: float, *, last: int | None = None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The setpoints of the hold at ``steps`` (M,) cycles after the trip cycle ``k0`` (1, 2, ...).

    ``samples(idx)`` returns the buffered positions and velocities (len(idx), 5) of the absolute
    sample indices ``idx``.  Returns positions (M, 5), velocities (M, 5) and the path index u
    (M,) [samples, fractional].  ``last``: the final sample of the path (u stops there: a
    stream whose end comes before the hold does).  ``duration`` 0: every step is at rest on
    sample ``k0``."""
    steps = np.asarray(steps, dtype=float)
    if duration <= 0:
        p, _ = samples(np.full(steps.shape, k0, dtype=np.int64))
        return p, np.zeros_like(p), np.full(steps.shape, float(k0))
    tau = np.minimum(steps * cycle, duration)
    x = tau / duration
    x3 = x * x * x
    rate = 1.0 - x3 * (10.0 - 15.0 * x + 6.0 * x * x)
    u = k0 + duration * (x - x3 * x * (2.5 - 3.0 * x + x * x)) / cycle
    if last is not None:
        u = np.minimum(u, float(last))
    i0 = np.floor(u + 1e-12).astype(np.int64)
    w = np.clip(u - i0, 0.0, 1.0)[:, None]
    p0, v0 = samples(i0)
    p1, v1 = samples(i0 + 1)
    # cubic Hermite on the unit interval, tangents in units per sample (velocity * cycle)
    w2, w3 = w * w, w * w * w
    h00, h10, h01, h11 = 2 * w3 - 3 * w2 + 1, w3 - 2 * w2 + w, -2 * w3 + 3 * w2, w3 - w2
    d00, d10, d01, d11 = 6 * w2 - 6 * w, 3 * w2 - 4 * w + 1, -6 * w2 + 6 * w, 3 * w2 - 2 * w
    m0, m1 = v0 * cycle, v1 * cycle
    pos = h00 * p0 + h10 * m0 + h01 * p1 + h11 * m1
    dpdu = d00 * p0 + d10 * m0 + d01 * p1 + d11 * m1
    vel = dpdu * (rate[:, None] / cycle)
    return pos, vel, u
