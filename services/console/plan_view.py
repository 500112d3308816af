"""A plan as the console's Segments and Trajectory pages show it: plain JSON of the points, the
segments and the decimated series, every violation with the TCP position of its sample and a
hint in plain words; the plan's files for download."""
from __future__ import annotations

import math
import tempfile
from typing import Any

import numpy as np

from shared import kinematics as kin
from shared.config import RobotConfig
from shared.errors import ConfigError, LimitError, PointError
from shared.joint_trajectory import JointTrajectory
from shared.points import PointTable, in_base
from shared.reach import reach_fix
from shared.report import Report
from shared.segments import SegmentKind, SegmentPlan
from shared.settings import PlanSettings
from shared.tools import Tool, tool_axis
from shared.trajectory import TcpTrajectory

from services.console.error_json import plain_units
from services.console.json_body import round_list
from services.console.points_table import frames_text, rows_from_table
from services.console.robot_view import plan_robot_json, with_tool

#: at most this many samples go to the browser per series (the violations' samples always do)
MAX_SERIES = 3000
HINTS = {
    "tcp_velocity": "Lower the speeds of this segment (v, v_blend) or raise its v_max.",
    "tcp_acceleration": "On a blend or an arc the curve adds v\u00b2/radius: lower the speed there, make the "
                        "blend radius larger, or raise a_max of this segment.",
    "tcp_jerk": "The speed changes too abruptly for j_max: raise j_max of this segment or lower its speeds "
                "(v, v_blend).",
    "joint_velocity": "An axis is too fast here: lower v_max of this segment.",
    "joint_acceleration": "An axis accelerates too hard here: lower a_max (or v_max) of this segment.",
    "joint_jerk": "An axis jerks too hard here: lower j_max (or a_max) of this segment.",
    "joint_position": "An axis leaves its range: move the points of this segment.",
    "workzone": "The robot leaves its work zone: move the points of this segment.",
    "reach": "The robot cannot reach this pose: move the points of this segment.",
    "singular": "The robot is in a singular pose here: move the points of this segment.",
    "not_evaluated": "The axis speeds, accelerations and jerks are not evaluated where the robot cannot reach: "
                     "move the points first.",
    "strict": "Strict keeps the value you gave: turn Strict off to let the planner lower it, or give the "
              "lowered value yourself.",
}


# =========================================================================== plan -> JSON

def wrist_direction(q4: float, q5: float, tool: Tool | None = None) -> list[float]:
    """Unit vector of the tool's axis for wrist angles q4, q5 [rad] (None: the default tool;
    :func:`shared.tools.tool_axis`)."""
    return [float(c) for c in tool_axis(q4, q5, tool)]


#: how the Segments page shows each :class:`~shared.segments.SegmentKind` (``/api/info``
#: ``segment_kinds``): ``word`` its name in the table; ``corner`` the rounded corner at a point,
#: whose middle speed is the point's ``v_blend``; ``end_speed`` a segment whose end speed is the
#: point's ``v`` when a corner at the same point follows it; ``fixed`` what the speed cell says
#: when the point gives no speed of this segment
SEGMENT_KINDS_SHOWN: dict[SegmentKind, dict[str, Any]] = {
    SegmentKind.LINE: {"word": "line", "corner": False, "end_speed": True, "fixed": "stops at its end"},
    SegmentKind.ARC: {"word": "arc", "corner": False, "end_speed": False, "fixed": "stops at its end"},
    SegmentKind.BLEND: {"word": "blend", "corner": True, "end_speed": False, "fixed": "stops at its end"},
    SegmentKind.REORIENT: {"word": "reorient", "corner": False, "end_speed": False, "fixed": "wrist only"},
    SegmentKind.PTP: {"word": "joint move", "corner": False, "end_speed": False, "fixed": "stops at its end"},
}


def segment_kinds_json() -> dict[str, dict[str, Any]]:
    """Every segment kind (its wire value) as the app shows it: see :data:`SEGMENT_KINDS_SHOWN`."""
    return {k.value: dict(SEGMENT_KINDS_SHOWN[k]) for k in SegmentKind}


def _tool(robot: RobotConfig, name: str | None) -> Tool | None:
    """The robot's tool ``name`` (None: the default, or one the console's config lacks)."""
    try:
        return robot.with_tool(name).tool
    except ConfigError:
        return None


def points_json(table: PointTable | None, tool: Tool | None = None) -> list[dict[str, Any]]:
    """The points as the 3D view draws them: index, name, position in the base frame [m] (a point
    in a work-object frame moved into it, as the planner does; as typed when a frame is unknown:
    that plan's error names the point), axis of ``tool`` (the ``axis_x..z`` given, unit, in the
    base frame; else of q4 / q5; None: neither)."""
    if table is None:
        return []
    try:
        table = in_base(table)
    except PointError:
        pass
    out = []
    for i, p in enumerate(table.points):
        axis = p.axis
        if axis is not None:
            direction: list[float] | None = [float(c) for c in axis / np.linalg.norm(axis)]
        else:
            direction = None if p.orientation is None else wrist_direction(*p.orientation, tool)
        out.append({"index": i, "name": p.name, "pos": [p.x, p.y, p.z], "dir": direction})
    return out


def segments_json(plan: SegmentPlan | None, task: TcpTrajectory | None = None,
                  report: Report | None = None) -> list[dict[str, Any]]:
    """The segment table: name, kind, the point it arrives at, speeds and limits [SI], times [s],
    length [m], peak speed [m/s] and its violations."""
    out: list[dict[str, Any]] = []
    infos = {s.index: s for s in (task.segments if task is not None else ())}
    peak = {}
    if task is not None and task.samples:
        speed = np.linalg.norm(task.vel, axis=1)
        for k in np.unique(task.segment):
            peak[int(k)] = float(speed[task.segment == k].max())
    violations: dict[int, list] = {}
    for v in (report.violations if report is not None else ()):
        violations.setdefault(v.segment_index, []).append(v)
    names = plan.point_names if plan is not None else ()
    segs = plan.segments if plan is not None else ()
    if not segs and task is not None:  # a recording without the Segments message
        for si in task.segments:
            out.append({"index": si.index, "name": si.name, "kind": si.kind, "point": None, "point_name": None,
                        "v_start": None, "v_end": None, "v_mid": None, "v_max": si.v_max, "a_max": si.a_max,
                        "j_max": si.j_max, "t_start": si.t_start, "t_end": si.t_end, "length": si.length,
                        "peak_speed": peak.get(si.index),
                        "violations": [_violation_brief(v) for v in violations.get(si.index, [])]})
        return out
    for s in segs:
        info = infos.get(s.index)
        out.append({
            "index": s.index, "name": s.name, "kind": s.kind, "point": s.point,
            "point_name": names[s.point] if 0 <= s.point < len(names) else None,
            "v_start": s.v_start, "v_end": s.v_end, "v_mid": s.v_mid,
            # the speeds the trajectory was sampled with (the chosen ones where blank or lowered)
            "v_used": ({"start": info.v_start, "end": info.v_end, "mid": info.v_mid}
                       if info is not None and info.v_start is not None else None),
            "v_max": s.v_max, "a_max": s.a_max, "j_max": s.j_max,
            "t_start": info.t_start if info else None, "t_end": info.t_end if info else None,
            "length": s.length, "peak_speed": peak.get(s.index),
            "violations": [_violation_brief(v) for v in violations.get(s.index, [])]})
    return out


_UNITS = {"tcp_velocity": "m/s", "tcp_acceleration": "m/s\u00b2", "tcp_jerk": "m/s\u00b3",
          "joint_velocity": "deg/s", "joint_acceleration": "deg/s\u00b2", "joint_jerk": "deg/s\u00b3",
          "joint_position": "deg", "workzone": "m"}
_WHAT = {"tcp_velocity": "TCP speed", "tcp_acceleration": "TCP acceleration", "tcp_jerk": "TCP jerk",
         "joint_velocity": "velocity", "joint_acceleration": "acceleration", "joint_jerk": "jerk",
         "joint_position": "position", "workzone": "work zone", "reach": "out of reach",
         "singular": "singular pose", "not_evaluated": "not evaluated"}


def _words(x: float) -> str:
    """A number for people: 4 significant digits, no exponent for big ones (23,730 not 2.373e+04)."""
    return f"{x:,.0f}" if abs(x) >= 1e4 else f"{x:.4g}"


def _violation_brief(v) -> dict[str, Any]:
    unit = _UNITS.get(v.check, "")
    scale = 180.0 / math.pi if unit.startswith("deg") else 1.0
    what = _WHAT.get(v.check, v.check)
    if v.check.startswith("joint_"):
        what = f"{'A5 shaft' if v.axis == 'a5' and v.check != 'joint_position' else v.axis.upper()} {what}"
    if v.check in ("reach", "singular", "not_evaluated", "strict") or (v.check == "workzone" and v.axis != "E"):
        text = v.message
    else:
        text = (f"{what} {_words(abs(v.value) * scale)} {unit} is over the limit {_words(abs(v.limit) * scale)} {unit} "
                f"at t = {v.t:.3f} s")
    return {"check": v.check, "axis": v.axis, "t": v.t, "sample": v.sample, "what": what,
            "value": v.value * scale, "limit": v.limit * scale, "unit": unit, "text": text,
            "message": v.message, "hint": HINTS.get(v.check, "Change this segment.")}


def _plot_of(v) -> dict[str, Any]:
    """Which plot shows a violation: TCP or an axis, and which quantity."""
    q = {"velocity": "velocity", "acceleration": "acceleration", "jerk": "jerk", "position": "position"}
    if v.check.startswith("tcp_"):
        return {"group": "tcp", "quantity": q[v.check.split("_", 1)[1]], "axis": None}
    if v.check.startswith("joint_"):
        axis = int(v.axis[1]) - 1 if v.axis[:1] == "a" and v.axis[1:].isdigit() else None
        return {"group": "axes", "quantity": q[v.check.split("_", 1)[1]], "axis": axis}
    return {"group": "tcp", "quantity": "position", "axis": None}


def _session_axes(task: TcpTrajectory, robot: RobotConfig) -> RobotConfig:
    """``robot`` with the axis limits ``task`` was planned for (a recording asking for more than
    this robot's: the robot's own)."""
    try:
        return task.axis_settings().axes_of(robot)
    except LimitError:
        return robot


def plan_json(run: str, task: TcpTrajectory, joint: JointTrajectory, report: Report, robot: RobotConfig, *,
              plan: SegmentPlan | None = None, table: PointTable | None = None,
              settings: PlanSettings | None = None, latency: float | None = None,
              max_series: int = MAX_SERIES) -> dict[str, Any]:
    """Everything the Segments and Trajectory pages show of a plan, as plain JSON.

    ``series`` are decimated to at most ``max_series`` samples (plus every violation's sample);
    axis quantities are in degrees (velocities and accelerations in axis space: column 5 is the
    coupled A5 shaft, which is what its limits are of)."""
    n = task.samples
    stride = max(1, math.ceil(n / max_series))
    idx = np.arange(0, n, stride)
    extra = [v.sample for v in report.violations if 0 <= v.sample < n]
    idx = np.unique(np.concatenate([idx, [n - 1], extra]).astype(int)) if n else idx
    deg = 180.0 / math.pi
    speed = np.linalg.norm(task.vel, axis=1)
    accel = np.linalg.norm(task.acc, axis=1)
    dqa = kin.axis_space(joint.dq[idx], robot) if n else np.zeros((0, 5))
    ddqa = kin.axis_space(joint.ddq[idx], robot) if n else np.zeros((0, 5))
    seg_limits = np.array([[s.v_max, s.a_max, s.j_max] for s in task.segments]) if task.segments else \
        np.zeros((0, 3))
    series = {
        "t": round_list(task.t[idx], 6), "segment": task.segment[idx].astype(int).tolist(),
        "pos": [round_list(task.pos[idx, i], 7) for i in range(3)],
        "vel": [round_list(task.vel[idx, i], 7) for i in range(3)],
        "acc": [round_list(task.acc[idx, i], 6) for i in range(3)],
        "speed": round_list(speed[idx], 7), "acc_norm": round_list(accel[idx], 6),
        "v_limit": round_list(seg_limits[task.segment[idx], 0], 7) if len(seg_limits) else [],
        "a_limit": round_list(seg_limits[task.segment[idx], 1], 7) if len(seg_limits) else [],
        "q": [round_list(joint.q[idx, i] * deg, 5) for i in range(5)],
        "dq": [round_list(dqa[:, i] * deg, 5) for i in range(5)],
        "ddq": [round_list(ddqa[:, i] * deg, 4) for i in range(5)],
    }
    violations = []
    for v in report.violations:
        k = v.sample if 0 <= v.sample < n else None
        violations.append({**_violation_brief(v), "segment": v.segment, "segment_index": v.segment_index,
                           "pos": task.pos[k].tolist() if k is not None else None, "plot": _plot_of(v)})
    resolved = (settings or PlanSettings()).resolve(robot) if settings is not None else None
    if plan is not None:
        resolved = plan.settings
    # out of reach, the work zone or an axis range first: which point to move, and how far
    fix = reach_fix(table, task, report, robot) if table is not None and not report.ok else None
    return {
        "run": run, "robot": report.robot, "ok": report.ok, "duration": report.duration,
        "cycle": report.cycle, "samples": n, "stride": stride, "latency": latency,
        "violation_count": report.violation_count, "violations": violations,
        "hint": None if fix is None else plain_units(fix.hint()[0].upper() + fix.hint()[1:] + "."),
        "segments": segments_json(plan, task, report), "points": points_json(table, _tool(robot, task.tool)),
        "rows": rows_from_table(table) if table is not None else None,
        "frames": frames_text(table) if table is not None else "",
        "settings": None if resolved is None else resolved.to_dict(),
        "peaks": report.peaks_dict(), "series": series,
        "limits": report.limits,
        "adjustments": [{"segment": a.segment, "segment_index": a.segment_index, "quantity": a.quantity,
                         "given": a.given, "used": a.used, "message": a.message} for a in report.adjustments],
        # the axis limits the plan was made for: the session's, where it set lower ones
        "axis_limits": [{"position": [a * deg for a in ax.position], "velocity": ax.velocity * deg,
                         "acceleration": ax.acceleration * deg} for ax in _session_axes(task, robot).axes],
        # the robot at evenly spaced planned samples (services.console.robot_view)
        "robot_poses": plan_robot_json(joint, with_tool(robot, task.tool)),
    }


def plan_files(task: TcpTrajectory, joint: JointTrajectory, report: Report) -> dict[str, bytes]:
    """trajectory.csv, machine.csv and report.json of a plan, made by ``shared.plan_files.write_plan``."""
    from shared.plan_files import write_plan
    with tempfile.TemporaryDirectory(prefix="deltaplan-console-") as tmp:
        paths = write_plan(tmp, task, joint, report)
        return {p.name: p.read_bytes() for p in paths}
