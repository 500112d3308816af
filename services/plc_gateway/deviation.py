"""Planned vs actual motion (pure numpy: no Zenoh, no OPC UA).

The PLC's trace is one record per cycle in machine units: record k is the actual state at
``k * cycle`` after Start and, for k < N, the cycle that commanded sample k.  So the planned
sample k and trace record k belong to the same instant and are compared index by index (no
resampling, no time shift: the delay of the servo is part of what is measured).

Joint space: machine units back to joints with :func:`shared.machine.from_machine` (the exact
inverse of the map used for the upload).  TCP: forward kinematics of the actual joints against
forward kinematics of the planned joints, so the IK / FK round trip (about 1e-12 m) cancels and
the deviation is the motion's own.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shared.config import RobotConfig
from shared.kinematics import forward
from shared.machine import from_machine
from shared.messages import Trace
from shared.plural import plural


@dataclass(frozen=True)
class ActualMotion:
    """A trace in SI units: t (M,) [s], q and dq (M, 5) [rad, rad/s], tcp (M, 3) [m] (NaN
    where forward kinematics has no solution)."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    tcp: np.ndarray


@dataclass(frozen=True)
class DeviationResult:
    """TCP deviation |actual - planned| max and RMS [m] over ``samples`` compared samples, the
    sample of the maximum and its time [s]; per-axis |q_actual - q_planned| max and RMS [rad]."""

    max: float
    rms: float
    axis_max: np.ndarray
    axis_rms: np.ndarray
    samples: int
    max_index: int
    max_t: float

    def summary(self) -> str:
        return (f"TCP deviation max {self.max * 1000:.3f} mm (t = {self.max_t:.3f} s), "
                f"RMS {self.rms * 1000:.3f} mm over {plural(self.samples, 'sample')}")


def tcp_of(q: np.ndarray, robot: RobotConfig) -> np.ndarray:
    """TCP positions (N, 3) [m] of joint positions q (N, 5); NaN rows where FK fails."""
    q = np.asarray(q, dtype=float)
    if q.shape[0] == 0:
        return np.empty((0, 3))
    fk = forward(q, robot, strict=False)
    tcp = np.array(fk.tcp, dtype=float)
    tcp[~fk.ok] = np.nan
    return tcp


def actual_motion(positions_m: np.ndarray, velocities_m: np.ndarray, robot: RobotConfig,
                  cycle: float) -> ActualMotion:
    """A PLC trace (machine units, (M, 5) each) as joints, joint velocities and TCP."""
    pm = np.asarray(positions_m, dtype=float).reshape(-1, 5)
    vm = np.asarray(velocities_m, dtype=float).reshape(-1, 5)
    if pm.shape != vm.shape:
        raise ValueError(f"trace positions {pm.shape} and velocities {vm.shape} differ in shape")
    q, dq = from_machine(pm, robot, vm)
    assert dq is not None  # given the velocities
    t = np.arange(pm.shape[0], dtype=float) * float(cycle)
    return ActualMotion(t=t, q=q, dq=dq, tcp=tcp_of(q, robot))


def deviation(planned_q: np.ndarray, planned_tcp: np.ndarray, actual_q: np.ndarray,
              actual_tcp: np.ndarray, cycle: float) -> DeviationResult:
    """Deviation over the samples both have (index k = time k * cycle).  Samples whose TCP is
    NaN on either side are left out of the TCP figures (not of the axis figures)."""
    n = min(len(planned_q), len(actual_q), len(planned_tcp), len(actual_tcp))
    if n == 0:
        nan5 = np.full(5, np.nan)
        return DeviationResult(float("nan"), float("nan"), nan5, nan5.copy(), 0, -1, float("nan"))
    dq = np.abs(np.asarray(actual_q[:n], dtype=float) - np.asarray(planned_q[:n], dtype=float))
    axis_max = dq.max(axis=0)
    axis_rms = np.sqrt(np.mean(dq * dq, axis=0))
    e = np.linalg.norm(np.asarray(actual_tcp[:n], dtype=float)
                       - np.asarray(planned_tcp[:n], dtype=float), axis=1)
    ok = np.isfinite(e)
    if not ok.any():
        return DeviationResult(float("nan"), float("nan"), axis_max, axis_rms, 0, -1, float("nan"))
    ev = np.where(ok, e, -np.inf)
    k = int(np.argmax(ev))
    return DeviationResult(max=float(e[k]), rms=float(np.sqrt(np.mean(e[ok] ** 2))),
                           axis_max=axis_max, axis_rms=axis_rms, samples=int(ok.sum()),
                           max_index=k, max_t=k * float(cycle))


@dataclass
class TraceParts:
    """A streamed run's trace as it is read in parts while the run goes (the gateway holds one
    part at a time, not the run): ``records`` read so far, ``parts`` published."""

    run: str
    cycle: float
    records: int = 0
    parts: int = 0

    def part(self, positions_m: np.ndarray, velocities_m: np.ndarray, robot: RobotConfig) -> Trace:
        """The next part: trace records ``records ..`` (machine units, (M, 5) each) as the
        :class:`~shared.messages.Trace` of cycles ``records .. records + M - 1`` (its ``t`` and
        ``offset`` counted from the run's Start, as the whole trace's would be)."""
        motion = actual_motion(positions_m, velocities_m, robot, self.cycle)
        k, m = self.records, len(motion.t)
        trace = Trace(t=np.arange(k, k + m, dtype=float) * float(self.cycle), positions=motion.q,
                      velocities=motion.dq, tcp=motion.tcp, offset=k)
        self.records, self.parts = k + m, self.parts + 1
        return trace
