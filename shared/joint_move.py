"""A joint move (``ptp``): a straight line in joint space, and the TCP motion it makes.

The five joints follow one normalised profile ``sigma(t)`` in [0, 1]:
``q(t) = q_start + sigma(t) (q_end - q_start)`` (phase-synchronised: every axis starts and
arrives together, and the A5 shaft ``v5 = c q4 + k5 q5`` follows the same profile).  The TCP
samples are the forward kinematics of the joint samples, so the trajectory stays a TCP
trajectory plus wrist angles and the check of every sample applies unchanged.

TCP derivatives: velocity and acceleration by the forward kinematics with ``dq = sigma' dq``
and ``ddq = sigma'' dq``; the jerk from the inverse kinematics, whose third-order joint rate is
affine in the TCP jerk with the arm Jacobian's inverse as the slope: with the IK's rate
``dddq_0`` for a TCP jerk of 0, the TCP jerk is ``J_arm (sigma''' dq_arm - dddq_0)``
(``J_arm``: the FK velocity map of the arms, the wrist held).  Units: m, rad, s.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from shared import kinematics as kin
from shared.config import RobotConfig
from shared.errors import GeometryError

__all__ = ["JointMove", "joint_vector", "ptp_rates"]

#: rad: the IK of a joint move's TCP sample differs from its joints by more: another IK root
BRANCH_TOL = 1e-7


def joint_vector(value: Any, name: str) -> np.ndarray:
    """``value`` as a finite read-only (5,) float array [rad]; GeometryError naming ``name``."""
    try:
        arr = np.array(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise GeometryError(f"{name} must be 5 joint angles, got {value!r:.60}", value=value) from None
    if arr.shape != (5,):
        raise GeometryError(f"{name} must be 5 joint angles, got shape {arr.shape}", value=value)
    if not np.all(np.isfinite(arr)):
        raise GeometryError(f"{name} must be finite, got {arr.tolist()}", value=arr.tolist())
    arr.flags.writeable = False
    return arr


def ptp_rates(dq: np.ndarray, robot: RobotConfig) -> tuple[float, float, float]:
    """The limits (velocity, acceleration, jerk) of the normalised profile sigma (1/s, 1/s^2,
    1/s^3) for a joint move of ``dq`` (5,) [rad]: the tightest of every axis's limit over its
    displacement (A5 on the shaft ``c dq4 + k5 dq5``), so the slowest axis is at its limit.
    (inf, inf, inf) when no axis moves."""
    shaft = robot.drives.coupling_a4 * dq[3] + robot.drives.gear_a5 * dq[4]
    v = a = j = math.inf
    for d, lim in zip((dq[0], dq[1], dq[2], dq[3], shaft), robot.axes):
        d = abs(float(d))
        if d > 0:
            v = min(v, lim.velocity / d)
            a = min(a, lim.acceleration / d)
            j = min(j, lim.jerk / d)
    return v, a, j


@dataclass(frozen=True, eq=False)
class JointMove:
    """The geometry of a ``ptp`` segment: joints ``q_start`` -> ``q_end`` (5,) [rad] and the
    TCP positions ``start`` / ``end`` (3,) [m] they reach (the FK of the joints, kept for the
    path's display and the segment's chord).  ``length``: the chord |end - start| [m] (a lower
    bound of the TCP's way; the duration bounds of shared.limits use it)."""

    q_start: np.ndarray
    q_end: np.ndarray
    start: np.ndarray
    end: np.ndarray

    TYPE = "joint"

    def __post_init__(self) -> None:
        object.__setattr__(self, "q_start", joint_vector(self.q_start, "joint move q_start"))
        object.__setattr__(self, "q_end", joint_vector(self.q_end, "joint move q_end"))
        for name in ("start", "end"):
            arr = np.array(getattr(self, name), dtype=np.float64).reshape(-1)
            if arr.shape != (3,) or not np.all(np.isfinite(arr)):
                raise GeometryError(f"joint move {name} must be 3 finite numbers, got {arr.tolist()}",
                                    value=arr.tolist())
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)

    @property
    def delta(self) -> np.ndarray:
        """(5,) q_end - q_start [rad]"""
        return self.q_end - self.q_start

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.end - self.start))

    def __eq__(self, other: object) -> bool:
        """By value (the plain form), as the path primitives of shared.geometry."""
        if type(other) is not JointMove:
            return NotImplemented
        return self.to_dict() == other.to_dict()

    def __hash__(self) -> int:
        return hash(repr(self.to_dict()))

    def to_dict(self) -> dict[str, Any]:
        return {"type": self.TYPE, "q_start": [float(x) for x in self.q_start],
                "q_end": [float(x) for x in self.q_end], "start": [float(x) for x in self.start],
                "end": [float(x) for x in self.end]}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> JointMove:
        d = {k: v for k, v in d.items() if k != "type"}
        names = ("q_start", "q_end", "start", "end")
        missing = [k for k in names if k not in d]
        unknown = sorted(set(d) - set(names))
        if missing or unknown:
            raise GeometryError(f"joint move: missing fields {missing}, unknown fields {unknown}")
        return cls(**d)

    def joints(self, sigma: np.ndarray) -> np.ndarray:
        """q (N, 5) [rad] at the normalised positions sigma (N,) in [0, 1]; sigma = 1 gives
        ``q_end`` exactly."""
        sigma = np.asarray(sigma, dtype=float).reshape(-1)
        q = np.empty((sigma.shape[0], 5))
        dq = self.delta
        for c in range(5):
            q[:, c] = self.q_start[c] + sigma * dq[c]
            q[sigma >= 1.0, c] = self.q_end[c]
        return q

    def motion(self, sigma: np.ndarray, sd: np.ndarray, sdd: np.ndarray, sddd: np.ndarray,
               robot: RobotConfig) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...], np.ndarray]:
        """The TCP and wrist motion of the move along ``sigma`` (N,) and its time derivatives
        ``sd, sdd, sddd`` (N,) [1/s, 1/s^2, 1/s^3]: ``((pos, vel, acc, jerk) each (N, 3) [m,
        m/s, m/s^2, m/s^3], (q45, dq45, ddq45, dddq45) each (N, 2) [rad, rad/s, ...], bad)``
        with ``bad`` (N,) bool the samples whose values are not meaningful: the FK or IK cannot
        solve them (unreachable or singular), or the IK's root is not the move's joints."""
        dq = self.delta
        q = self.joints(sigma)
        rates = [np.outer(x, dq) for x in (sd, sdd, sddd)]
        fk = kin.forward(q, robot, dq=rates[0], ddq=rates[1], strict=False)
        assert fk.tcp_vel is not None and fk.tcp_acc is not None  # given dq and ddq
        q45 = np.ascontiguousarray(q[:, 3:5])
        wrist = [np.ascontiguousarray(r[:, 3:5]) for r in rates]
        ik = kin.inverse(fk.tcp, q45, robot, vel=fk.tcp_vel, dq45=wrist[0], acc=fk.tcp_acc, ddq45=wrist[1],
                         jerk=np.zeros_like(fk.tcp), dddq45=wrist[2], strict=False)
        assert ik.dddq is not None  # given the jerk
        # J_arm maps the arms' rates alone: the FK velocity with the wrist still (dq4 = dq5 = 0)
        rest = np.zeros_like(q)
        rest[:, :3] = rates[2][:, :3] - ik.dddq[:, :3]
        jerk_fk = kin.forward(q, robot, dq=rest, strict=False)
        assert jerk_fk.tcp_vel is not None
        bad = ~fk.ok | ~ik.ok | (np.abs(ik.q[:, :3] - q[:, :3]).max(axis=1) > BRANCH_TOL)
        return (fk.tcp, fk.tcp_vel, fk.tcp_acc, jerk_fk.tcp_vel), (q45, *wrist), bad
