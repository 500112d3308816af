"""Foxglove-native channels of a run's recording: the robot's links, its TCP, the paths, the
work zone and the violations, in the Foxglove schemas (protobuf, package
``foxglove-schemas-protobuf``), beside the raw msgpack payloads.

Per message of a run (:func:`foxglove_views`; log time = receive time unless said):

* ``Progress`` (the execution, at the gateway's progress rate, 100 Hz by default):
  ``/tf`` ``foxglove.FrameTransforms`` -- every link of :data:`shared.robot_model.LINKS` in
  its URDF parent's frame, from the actual joints through deltaplan's kinematics; ``/tcp``
  ``foxglove.PoseInFrame`` (the tool's pose in ``base``).  Its joints are plotted from
  ``/progress`` (JSON, :mod:`services.recorder.views`).
* ``Joint`` (the planned motion): the same as ``/plan/tf`` (frames ``plan/<link>``, ``plan/base``
  on ``base``: a second, planned robot in the 3D panel) and ``/plan/tcp``, and ``/plan/joints``
  (JSON, ``q1..q5`` [rad], ``dq1..dq5`` [rad/s]) -- one message every :data:`PLAN_PERIOD` of
  trajectory time, logged at receive time + t (the plan plays right after it was made).
* ``Task``: ``/plan/path`` ``foxglove.SceneUpdate``, the planned TCP path as a line strip.
* ``Trace`` (the executed motion, after the run): ``/trace/path`` (SceneUpdate, line strip) and
  ``/trace/joints_sampled`` (JSON, positions and velocities every :data:`PLAN_PERIOD`), logged
  at the execution's own times (the first progress's receive time minus its t, else the trace's
  receive time minus its duration).
* ``Report``: ``/violations`` (SceneUpdate): a sphere and a text per violation at the planned
  TCP of its worst sample.
* the first of these messages in a file: ``/workzone`` (SceneUpdate): the sphere and the blocked boxes
  of the robot config (boxes clipped to :data:`ZONE_VIEW` around the sphere).

The robot's geometry is the recorder's robot config; messages of another robot get none of the
model's channels (``/tf``, ``/tcp``, ``/plan/tf``, ``/plan/tcp``, ``/workzone``: no transforms
without its geometry), the paths, joint samples and violations all the same.  The state kept per open file
(:class:`RunScene`) is small: the execution's time origin and the planned TCP positions from
the Task until the run's Report (one array of N x 3 floats).
"""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf.message import Message as ProtoMessage

from shared.config import RobotConfig
from shared.envelope import Message
from shared.errors import ConfigError
from shared.joint_trajectory import JointTrajectory
from shared.messages import Progress, Trace
from shared.report import Report
from shared.robot_model import INDEX, LINKS, LinkPoses, link_poses, quaternions
from shared.trajectory import TcpTrajectory

from services.recorder.views import MAX_POINTS, View

PLAN_PERIOD = 0.01          # s of trajectory time between two planned / traced samples shown
ZONE_VIEW = 1.0             # m: the blocked boxes are drawn within the sphere's centre +- this
PLAN_PREFIX = "plan/"
BLOCK = 1000                # planned samples whose link poses are computed at once (~2 MB each)

JOINT_SAMPLE_SCHEMA: dict[str, Any] = {
    "title": "deltaplan.json.JointSample", "type": "object",
    "description": "One sample of the axes: trajectory time t [s], q1..q5 [rad], dq1..dq5 [rad/s]",
    "properties": {k: {"type": "number"} for k in
                   ("t", "q1", "q2", "q3", "q4", "q5", "dq1", "dq2", "dq3", "dq4", "dq5")},
    "required": ["t", "q1", "q2", "q3", "q4", "q5", "dq1", "dq2", "dq3", "dq4", "dq5"],
}


#: the messages that have Foxglove channels
MOTION = (Progress, JointTrajectory, TcpTrajectory, Trace, Report)


@dataclass(frozen=True)
class Proto:
    """A protobuf message for a Foxglove channel: topic, message, log time [ns since epoch]."""

    topic: str
    message: ProtoMessage
    log_ns: int


@dataclass
class RunScene:
    """What the Foxglove channels of one open file remember: ``origin_ns`` the execution's
    time origin (receive time of a progress minus its t) [ns], ``plan_tcp`` (N, 3) [m] the
    Task's TCP positions until the Report, ``zone`` whether ``/workzone`` was written,
    ``tool`` the run's tool (the Task's ``tool``: the ``tcp`` link is its TCP)."""

    robot: RobotConfig
    origin_ns: int | None = None
    plan_tcp: np.ndarray | None = None
    zone: bool = False
    tool: str | None = None
    #: the robot with the run's tool selected (:meth:`select_tool`); None: ``robot``
    tooled: RobotConfig | None = None

    @property
    def model(self) -> RobotConfig:
        """The robot whose link poses the run's channels show."""
        return self.robot if self.tooled is None else self.tooled

    def select_tool(self, tool: str | None) -> None:
        """The run's tool (a Task's ``tool``); one the recorder's robot config does not define
        leaves the default tool (the links but the ``tcp`` are the same either way)."""
        self.tool = tool
        try:
            self.tooled = self.robot.with_tool(tool)
        except ConfigError:
            self.tooled = None


def _stamp(target: Any, ns: int) -> None:
    target.FromNanoseconds(int(ns))


def _color(r: float, g: float, b: float, a: float = 1.0) -> Color:
    return Color(r=r, g=g, b=b, a=a)


def frame_transforms(poses: LinkPoses, stamps_ns: np.ndarray, prefix: str = "") -> Iterator[FrameTransforms]:
    """One ``foxglove.FrameTransforms`` per sample of ``poses`` that is ok: every link in its
    parent's frame (the root, ``<prefix>base``, on ``base`` when ``prefix`` is given)."""
    rel = poses.relative_transforms()
    for k in np.flatnonzero(poses.ok):
        msg = FrameTransforms()
        for j, link in enumerate(LINKS):
            if not link.parent and not prefix:
                continue
            t = msg.transforms.add()
            _stamp(t.timestamp, stamps_ns[k])
            t.parent_frame_id = prefix + link.parent if link.parent else "base"
            t.child_frame_id = prefix + link.name
            x = rel[k, j]
            t.translation.x, t.translation.y, t.translation.z = float(x[0]), float(x[1]), float(x[2])
            t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w = (float(x[3]), float(x[4]),
                                                                      float(x[5]), float(x[6]))
        yield msg


def tcp_poses(poses: LinkPoses, stamps_ns: np.ndarray) -> Iterator[PoseInFrame]:
    """One ``foxglove.PoseInFrame`` (the TCP's position and the tool's orientation in ``base``)
    per sample that is ok."""
    world = poses.world[:, INDEX["tcp"]]
    quat = quaternions(world[:, :3, :3])
    for k in np.flatnonzero(poses.ok):
        msg = PoseInFrame(frame_id="base")
        _stamp(msg.timestamp, stamps_ns[k])
        p, q = world[k, :3, 3], quat[k]
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = map(float, p)
        msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z, msg.pose.orientation.w = map(float, q)
        yield msg


def line_strip_scene(xyz: np.ndarray, stamp_ns: int, entity: str, color: Color) -> SceneUpdate:
    """A ``foxglove.SceneUpdate`` with one entity ``entity``: the points ``xyz`` (N, 3) [m] as
    a line strip in ``base`` (rows not finite left out; at most ``MAX_POINTS`` points)."""
    xyz = np.asarray(xyz, dtype=float)
    xyz = xyz[np.isfinite(xyz).all(axis=1)]
    xyz = xyz[::max(1, -(-len(xyz) // MAX_POINTS))]
    msg = SceneUpdate()
    ent = msg.entities.add(frame_id="base", id=entity)
    _stamp(ent.timestamp, stamp_ns)
    line = ent.lines.add(type=LinePrimitive.LINE_STRIP, thickness=2.0, scale_invariant=True, color=color)
    line.pose.orientation.w = 1.0
    line.points.extend(Point3(x=x, y=y, z=z) for x, y, z in xyz.tolist())
    return msg


def workzone_scene(robot: RobotConfig, stamp_ns: int) -> SceneUpdate:
    """The work zone of point E: the allowed sphere (translucent green) and every blocked box
    (translucent red, clipped to the sphere's centre +- :data:`ZONE_VIEW`), frame ``base``."""
    z = robot.workzone
    msg = SceneUpdate()
    ent = msg.entities.add(frame_id="base", id="workzone")
    _stamp(ent.timestamp, stamp_ns)
    s = ent.spheres.add(color=_color(0.2, 0.8, 0.3, 0.12))
    s.pose.position.x, s.pose.position.y, s.pose.position.z = z.sphere_center
    s.pose.orientation.w = 1.0
    s.size.x = s.size.y = s.size.z = 2 * z.sphere_radius
    for box in z.blocked_within(ZONE_VIEW):
        lo, hi = np.asarray(box.min), np.asarray(box.max)
        cube = ent.cubes.add(color=_color(0.9, 0.2, 0.2, 0.15))
        cube.pose.position.x, cube.pose.position.y, cube.pose.position.z = map(float, (lo + hi) / 2)
        cube.pose.orientation.w = 1.0
        cube.size.x, cube.size.y, cube.size.z = map(float, hi - lo)
        text = ent.texts.add(text=box.name, billboard=True, font_size=12, scale_invariant=True,
                             color=_color(0.9, 0.2, 0.2, 1.0))
        text.pose.position.x, text.pose.position.y, text.pose.position.z = map(float, (lo + hi) / 2)
        text.pose.orientation.w = 1.0
    return msg


def violations_scene(report: Report, tcp: np.ndarray | None, stamp_ns: int) -> SceneUpdate | None:
    """A sphere and a text (the violation's message) per violation of ``report`` at the planned
    TCP ``tcp[sample]``; ``None`` when there is none or no planned TCP to place it."""
    if not report.violations or tcp is None:
        return None
    msg = SceneUpdate()
    ent = msg.entities.add(frame_id="base", id="violations")
    _stamp(ent.timestamp, stamp_ns)
    for v in report.violations:
        if not 0 <= v.sample < len(tcp) or not np.isfinite(tcp[v.sample]).all():
            continue
        x, y, z = map(float, tcp[v.sample])
        s = ent.spheres.add(color=_color(1.0, 0.1, 0.1, 0.9))
        s.pose.position.x, s.pose.position.y, s.pose.position.z = x, y, z
        s.pose.orientation.w = 1.0
        s.size.x = s.size.y = s.size.z = 0.02
        t = ent.texts.add(text=f"{v.check}: {v.message}", billboard=True, font_size=12,
                          scale_invariant=True, color=_color(1.0, 0.1, 0.1, 1.0))
        t.pose.position.x, t.pose.position.y, t.pose.position.z = x, y, z + 0.03
        t.pose.orientation.w = 1.0
    return msg


def _every(t: np.ndarray, period: float) -> np.ndarray:
    """Indices of the samples of ``t`` [s] one ``period`` apart (the first always, the last too)."""
    if len(t) == 0:
        return np.zeros(0, dtype=int)
    bins = np.floor((t - t[0]) / period + 1e-9).astype(np.int64)
    keep = np.flatnonzero(np.r_[True, bins[1:] != bins[:-1]])
    if keep[-1] != len(t) - 1:
        keep = np.r_[keep, len(t) - 1]
    return keep


def joint_samples(topic: str, t: np.ndarray, q: np.ndarray, dq: np.ndarray,
                  stamps_ns: np.ndarray) -> Iterator[View]:
    """Per-sample JSON (:data:`JOINT_SAMPLE_SCHEMA`) for plots on the timeline."""
    t, q, dq = (np.where(np.isfinite(a), a, 0.0) for a in (t, q, dq))
    for k, (tk, qk, dk) in enumerate(zip(t.tolist(), q.tolist(), dq.tolist())):
        data: dict[str, float] = {"t": tk}
        data.update((f"q{i + 1}", v) for i, v in enumerate(qk))
        data.update((f"dq{i + 1}", v) for i, v in enumerate(dk))
        yield View(topic, JOINT_SAMPLE_SCHEMA["title"], JOINT_SAMPLE_SCHEMA, data, int(stamps_ns[k]))


def foxglove_views(msg: Message, kind: str, recv_ns: int, scene: RunScene) -> Iterator[Proto | View]:
    """The Foxglove channels of one message of a run (see the module docstring)."""
    if not isinstance(msg, MOTION):
        return
    ours = msg.robot == scene.robot.name           # the robot model's geometry applies
    if ours and not scene.zone:
        scene.zone = True
        yield Proto("/workzone", workzone_scene(scene.robot, recv_ns), recv_ns)
    if isinstance(msg, Progress):
        if scene.origin_ns is None:
            scene.origin_ns = recv_ns - int(round(float(msg.t) * 1e9))
        if ours:
            poses = link_poses(msg.positions[None], scene.model)
            stamps = np.array([recv_ns])
            yield from (Proto("/tf", m, recv_ns) for m in frame_transforms(poses, stamps))
            yield from (Proto("/tcp", m, recv_ns) for m in tcp_poses(poses, stamps))
    elif isinstance(msg, JointTrajectory):
        keep = _every(msg.t, PLAN_PERIOD)
        stamps = recv_ns + np.round(msg.t[keep] * 1e9).astype(np.int64)
        for lo in range(0, len(keep) if ours else 0, BLOCK):     # bounded temporaries
            block, at = keep[lo:lo + BLOCK], stamps[lo:lo + BLOCK]
            poses = link_poses(msg.q[block], scene.model)
            for tf, pose, k in zip(frame_transforms(poses, at, PLAN_PREFIX), tcp_poses(poses, at),
                                   at[poses.ok].tolist()):
                yield Proto("/plan/tf", tf, k)
                yield Proto("/plan/tcp", pose, k)
        yield from joint_samples("/plan/joints", msg.t[keep], msg.q[keep], msg.dq[keep], stamps)
    else:
        yield from _paths(msg, recv_ns, scene)


def _paths(msg: Message, recv_ns: int, scene: RunScene) -> Iterator[Proto | View]:
    """The channels of a Task, Trace or Report (no robot geometry needed)."""
    if isinstance(msg, TcpTrajectory):
        scene.plan_tcp = msg.pos
        scene.select_tool(msg.tool)
        yield Proto("/plan/path", line_strip_scene(msg.pos, recv_ns, "plan-path",
                                                   _color(0.1, 0.6, 1.0)), recv_ns)
    elif isinstance(msg, Trace):
        yield Proto("/trace/path", line_strip_scene(msg.tcp, recv_ns, "trace-path",
                                                    _color(1.0, 0.4, 0.1)), recv_ns)
        if len(msg.t):
            origin = scene.origin_ns if scene.origin_ns is not None else \
                recv_ns - int(round(float(msg.t[-1]) * 1e9))
            keep = _every(msg.t, PLAN_PERIOD)
            stamps = origin + np.round(msg.t[keep] * 1e9).astype(np.int64)
            yield from joint_samples("/trace/joints_sampled", msg.t[keep], msg.positions[keep],
                                     msg.velocities[keep], stamps)
    elif isinstance(msg, Report):
        found = violations_scene(msg, scene.plan_tcp, recv_ns)
        scene.plan_tcp = None
        if found is not None:
            yield Proto("/violations", found, recv_ns)
