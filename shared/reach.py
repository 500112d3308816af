"""What to move when a plan leaves the reachable zone: the point nearest to the stretch and how
far it lies outside.

The reachable zone of a wrist orientation is where the pose is reachable and not singular,
point E is in the work zone and every axis in its range (the rules of
``shared.checks.pose_problems``).  :func:`reach_fix` takes the report's root cause
(a stretch out of reach, a work zone or a joint position violation), finds the user point nearest
to it (one outside the zone itself first) and searches along +-x, +-y and +-z for the nearest
pose in the zone; the hint names the point, the axis and the distance.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shared import kinematics as kin
from shared.checks import Cause, cause_of, pose_problems
from shared.config import RobotConfig
from shared.points import PointTable
from shared.report import CheckName, Report
from shared.segments import SegmentKind
from shared.trajectory import TcpTrajectory

#: the search along each axis: steps of STEP [m] up to REACH_SEARCH [m], then refined to FINE [m]
STEP = 1e-3
REACH_SEARCH = 2.0
FINE = 1e-5
#: at most this many samples of a stretch are compared with the points, and this many
#: point-sample pairs in all
MAX_STRETCH = 4000
MAX_PAIRS = 4_000_000


@dataclass(frozen=True)
class ReachFix:
    """Move ``point`` (its row index ``index``) along ``axis`` (``x``, ``y``, ``z``) by
    ``distance`` [m] in ``direction`` (-1: lower the coordinate, +1: raise it) to reach the
    zone's edge at ``bound`` [m]; ``reason`` what fails just outside it; ``on_point`` False when
    the point itself is in the zone and only the path near it leaves (``at`` (3,) [m] the path's
    pose the distance is of); ``joint_move`` the name of the joint move (``ptp`` segment) that
    path is on ("" for another kind: its path follows the joints, not the points)."""

    point: str
    index: int
    axis: str
    direction: int
    distance: float
    bound: float
    reason: str
    on_point: bool
    at: tuple[float, float, float]
    joint_move: str = ""

    def hint(self) -> str:
        """One line: ``move point B: its z is 0.317 m above the reachable zone (...)``."""
        if self.axis == "z":
            where = f"{'above' if self.direction < 0 else 'below'} the reachable zone"
        else:   # direction -1: the coordinate is too large, the point lies on the + side
            where = f"beyond the reachable zone on the {'+' if self.direction < 0 else '-'}{self.axis} side"
        rel = "at most" if self.direction < 0 else "at least"
        edge = f"({self.axis} {rel} {self.bound:.3f} m there; beyond it {self.reason})"
        if self.on_point:
            return f"move point {self.point}: its {self.axis} is {self.distance:.3f} m {where} {edge}"
        p = self.at
        if self.joint_move:
            return (f"the joint move {self.joint_move} leaves the reachable zone at ({p[0]:.4f}, {p[1]:.4f}, "
                    f"{p[2]:.4f}) m (its path follows the joints; beyond it {self.reason}): add a point between "
                    f"its ends or make it a lin move")
        return (f"move point {self.point} or its neighbours: the path near it, at ({p[0]:.4f}, {p[1]:.4f}, "
                f"{p[2]:.4f}) m, has its {self.axis} {self.distance:.3f} m {where} {edge}")


def _problems(pos: np.ndarray, q45: np.ndarray, robot: RobotConfig) -> list[tuple[np.ndarray, str]]:
    ik = kin.inverse(pos, q45, robot, strict=False)
    return pose_problems(ik.ok, ik.e, ik.q, robot)


def _feasible(problems: list[tuple[np.ndarray, str]]) -> np.ndarray:
    bad = np.zeros(problems[0][0].shape[0], dtype=bool)
    for mask, _ in problems:
        bad |= mask
    return ~bad


def nearest_edge(pos: np.ndarray, q45: np.ndarray, robot: RobotConfig) -> tuple[str, int, float, float, str] | None:
    """The nearest pose in the reachable zone from ``pos`` (3,) [m] with the wrist ``q45`` (2,)
    [rad] along +-x, +-y, +-z: ``(axis, direction, distance [m], bound [m], reason)`` or None
    when none within REACH_SEARCH.  Two vectorised passes (STEP, then FINE), one IK each."""
    d = np.arange(1, int(round(REACH_SEARCH / STEP)) + 1) * STEP
    dirs = np.array([[s * (ax == k) for k in range(3)] for ax in range(3) for s in (-1, 1)], dtype=float)
    cand = pos[None, None, :] + dirs[:, None, :] * d[None, :, None]          # (6, K, 3)
    ok = _feasible(_problems(cand.reshape(-1, 3), np.broadcast_to(q45, (cand.shape[0] * cand.shape[1], 2)),
                             robot)).reshape(6, -1)
    if not ok.any():
        return None
    first = np.where(ok.any(axis=1), ok.argmax(axis=1), ok.shape[1])
    j = int(np.argmin(first))
    k = int(first[j])
    lo = d[k - 1] if k > 0 else 0.0
    fine = lo + np.arange(1, int(round((d[k] - lo) / FINE)) + 1) * FINE
    pts = pos[None, :] + dirs[j][None, :] * fine[:, None]
    probs = _problems(pts, np.broadcast_to(q45, (fine.shape[0], 2)), robot)
    okf = _feasible(probs)
    i = int(okf.argmax()) if okf.any() else fine.shape[0] - 1
    dist = float(fine[i])
    # what fails just outside the edge
    out = pos + dirs[j] * (dist - FINE)
    why = [w for m, w in _problems(out[None, :], np.asarray(q45)[None, :], robot) if m[0]]
    axis = "xyz"[j // 2]
    direction = -1 if j % 2 == 0 else 1
    return axis, direction, dist, float(pos[j // 2] + direction * dist), why[0] if why else "it leaves the zone"


def _root_samples(report: Report, task: TcpTrajectory) -> np.ndarray:
    """The sample indices of the report's first root cause (a stretch out of reach: its
    samples; a work zone or joint position violation: its worst sample); empty when the first
    violation is a derivative one."""
    if not report.violations or cause_of(report.violations[0].check) is Cause.DERIVATIVE:
        return np.zeros(0, dtype=int)
    for v in report.violations:
        if v.check is CheckName.NOT_EVALUATED:
            n = int(round(v.value / task.cycle)) + 1
            idx = np.arange(v.sample, min(v.sample + n, task.samples))
            return idx[:: max(1, idx.size // MAX_STRETCH)]
    v = report.violations[0]
    return np.array([v.sample]) if 0 <= v.sample < task.samples else np.zeros(0, dtype=int)


def reach_fix(points: PointTable, task: TcpTrajectory, report: Report, robot: RobotConfig) -> ReachFix | None:
    """What to move for the report's root cause (None when it is a derivative limit or no pose
    in the zone is near): the point nearest to the stretch, one outside the zone first."""
    robot = robot.with_tool(task.tool)
    idx = _root_samples(report, task)
    if not idx.size or not points.points:
        return None
    pos = np.array([p.position for p in points.points])                         # (P, 3)
    # at most MAX_PAIRS point-sample distances (a file of many points thins the stretch)
    m = max(1, min(idx.size, MAX_PAIRS // pos.shape[0]))
    idx = idx[:: -(-idx.size // m)]
    stretch = task.pos[idx]                                                     # (M, 3)
    d2 = ((pos[:, None, :] - stretch[None, :, :]) ** 2).sum(axis=2)             # (P, M)
    near = d2.argmin(axis=1)
    dist = np.sqrt(d2[np.arange(pos.shape[0]), near])
    # the wrist: the point's own when it defines it, else the path's at the nearest sample
    q45 = np.array([(p.q4, p.q5) if p.has_orientation else tuple(task.q45[idx[near[i]]])
                    for i, p in enumerate(points.points)], dtype=float)
    outside = ~_feasible(_problems(pos, q45, robot))
    order = np.lexsort((dist, ~outside))                                        # outside first, then nearest
    i = int(order[0])
    at, wrist = pos[i], q45[i]
    joint_move = ""
    if not outside[i]:         # only the path leaves: the middle of the stretch (the worst sample of one)
        k = int(idx[idx.size // 2])
        at, wrist = task.pos[k], task.q45[k]
        seg = task.segments[int(task.segment[k])]
        joint_move = seg.name if seg.kind == SegmentKind.PTP else ""
    edge = nearest_edge(np.asarray(at, dtype=float), np.asarray(wrist, dtype=float), robot)
    if edge is None:
        return None
    axis, direction, distance, bound, reason = edge
    return ReachFix(points.points[i].name, i, axis, direction, distance, bound, reason, bool(outside[i]),
                    (float(at[0]), float(at[1]), float(at[2])), joint_move)
