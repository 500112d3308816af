"""The robot as the console's 3D view draws it: the links' shapes (:func:`shared.robot_model.link_shapes`)
as one triangle mesh in the links' own frames, the work zone as meshes, and the links' poses per
joint sample from deltaplan's kinematics (:func:`shared.robot_model.link_poses`), so the browser
only multiplies each vertex by its link's pose and never computes the kinematics itself.

JSON shapes: a pose is a link's world transform as 12 numbers, the rows of its 3 x 4 matrix
``[R | p]`` (R the rotation, p the origin [m], base frame); ``poses`` is N samples x L links x 12
(:data:`~shared.robot_model.LINK_NAMES` order), ``null`` for a sample FK has no solution for.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from shared.config import RobotConfig
from shared.errors import ConfigError
from shared.frames import rotation
from shared.joint_trajectory import JointTrajectory
from shared.robot_model import INDEX, LINK_NAMES, LINKS, MATERIALS, Shape, ShapeKind, link_poses, link_shapes

from services.console import json_body

#: sides of a cylinder's mesh; rings and segments of the work-zone sphere's
SIDES = 16
SPHERE_RINGS, SPHERE_SEGMENTS = 12, 24
#: at most this many planned samples' link poses go with a plan (the last one always does)
MAX_POSES = 120
#: at most this many joint samples per POST /api/robot/poses
MAX_POSE_REQUEST = 1000
DIGITS = 6
#: the joints [rad] the robot is drawn at when no plan gives its pose (every axis at 0)
REST_Q = (0.0, 0.0, 0.0, 0.0, 0.0)


def _cylinder(radius: float, length: float, sides: int = SIDES) -> tuple[np.ndarray, np.ndarray]:
    """A closed cylinder along z, centred: vertices (2 sides + 2, 3) [m], triangles (4 sides, 3)."""
    a = 2 * math.pi * np.arange(sides) / sides
    ring = np.stack([radius * np.cos(a), radius * np.sin(a)], axis=1)
    v = np.concatenate([np.c_[ring, np.full(sides, -length / 2)], np.c_[ring, np.full(sides, length / 2)],
                        [[0.0, 0.0, -length / 2], [0.0, 0.0, length / 2]]])
    k = np.arange(sides)
    n = (k + 1) % sides
    faces = np.concatenate([np.stack([k, n, sides + k], 1), np.stack([n, sides + n, sides + k], 1),
                            np.stack([np.full(sides, 2 * sides), n, k], 1),
                            np.stack([np.full(sides, 2 * sides + 1), sides + k, sides + n], 1)])
    return v, faces


def _box(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """An axis-aligned box from corner ``lo`` to ``hi`` [m]: vertices (8, 3), triangles (12, 3)."""
    v = np.array([[hi[0] if i & 1 else lo[0], hi[1] if i & 2 else lo[1], hi[2] if i & 4 else lo[2]]
                  for i in range(8)])
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    faces = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))])
    return v, faces


def _sphere(center, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """A UV sphere: vertices (rings - 1) * segments + 2 poles, triangles."""
    rings, segs = SPHERE_RINGS, SPHERE_SEGMENTS
    th = math.pi * np.arange(1, rings) / rings
    ph = 2 * math.pi * np.arange(segs) / segs
    t, p = np.meshgrid(th, ph, indexing="ij")
    v = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1).reshape(-1, 3)
    v = np.concatenate([v, [[0, 0, 1.0], [0, 0, -1.0]]]) * radius + np.asarray(center)
    faces = []
    for r in range(rings - 2):
        for s in range(segs):
            a, b = r * segs + s, r * segs + (s + 1) % segs
            faces += [(a, a + segs, b), (b, a + segs, b + segs)]
    top, bottom, last = len(v) - 2, len(v) - 1, (rings - 2) * segs
    for s in range(segs):
        faces += [(top, s, (s + 1) % segs), (bottom, last + (s + 1) % segs, last + s)]
    return v, np.array(faces)


def shape_mesh(shape: Shape) -> tuple[np.ndarray, np.ndarray]:
    """One shape's triangles in its link's frame: vertices (V, 3) [m], faces (F, 3) indices."""
    if shape.kind is ShapeKind.CYLINDER:
        radius, length = shape.size
        v, f = _cylinder(radius, length)
    else:
        half = np.asarray(shape.size) / 2
        v, f = _box(-half, half)
    r = rotation(*shape.rpy)      # URDF rpy: about fixed x, y, z (Rz Ry Rx)
    return v @ r.T + np.asarray(shape.xyz), f


def with_tool(robot: RobotConfig, name: str | None) -> RobotConfig:
    """``robot`` with the tool ``name`` selected (a plan's ``task.tool``); the default tool for
    None or a name this console's config lacks (a recording made elsewhere)."""
    try:
        return robot.with_tool(name)
    except ConfigError:
        return robot.with_tool(None)


def _rgb(material: str) -> str:
    r, g, b, _a = MATERIALS[material]
    return f"rgb({round(r * 255)},{round(g * 255)},{round(b * 255)})"


def model_json(robot: RobotConfig) -> dict[str, Any]:
    """The robot's model for the browser: the links (name, parent), the shapes of
    :func:`~shared.robot_model.link_shapes` as given, and all of them as one mesh in the links'
    own frames (``vertices`` V x 3 [m], ``vertex_link`` V link indices, ``faces`` F x 3,
    ``face_color`` F CSS colours), the work zone (:func:`workzone_json`) and ``rest`` the links'
    poses at :data:`REST_Q` (every axis at 0: what the Points page's preview shows before a
    plan)."""
    shapes = link_shapes(robot)
    verts, links, faces, colors = [], [], [], []
    base = 0
    for sh in shapes:
        v, f = shape_mesh(sh)
        verts.append(v)
        links += [INDEX[sh.link]] * len(v)
        faces.append(f + base)
        colors += [_rgb(sh.material)] * len(f)
        base += len(v)
    return {
        "robot": robot.name, "tool": robot.tool.name if robot.tool is not None else None,
        "links": [{"name": link.name, "parent": link.parent, "joint": link.joint} for link in LINKS],
        "shapes": [{"link": s.link, "kind": s.kind.value, "size": list(s.size), "material": s.material,
                    "xyz": list(s.xyz), "rpy": list(s.rpy)} for s in shapes],
        "mesh": {"vertices": np.round(np.concatenate(verts), DIGITS).tolist(), "vertex_link": links,
                 "faces": np.concatenate(faces).astype(int).tolist(), "face_color": colors},
        "workzone": workzone_json(robot),
        "rest": {"q": list(REST_Q), "pose": poses_json(np.array([REST_Q]), robot)["poses"][0]},
    }


def workzone_json(robot: RobotConfig) -> dict[str, Any]:
    """The work zone of point E (docs/kinematics.md) as the config gives it: the allowed sphere
    (centre, radius [m]) and the blocked boxes cut to the sphere's bounding cube
    (:meth:`~shared.config.WorkZone.blocked_within`), each also as a mesh (vertices, faces)."""
    z = robot.workzone
    sv, sf = _sphere(z.sphere_center, z.sphere_radius)
    boxes = []
    for b in z.blocked_within(z.sphere_radius):
        bv, bf = _box(np.asarray(b.min), np.asarray(b.max))
        boxes.append({"name": b.name, "min": list(b.min), "max": list(b.max),
                      "vertices": np.round(bv, DIGITS).tolist(), "faces": bf.tolist()})
    return {"point": "E", "sphere": {"center": list(z.sphere_center), "radius": z.sphere_radius,
                                     "vertices": np.round(sv, DIGITS).tolist(), "faces": sf.tolist()},
            "blocked": boxes, "blocked_count": len(z.blocked)}


def poses_json(q: np.ndarray, robot: RobotConfig) -> dict[str, Any]:
    """Every link's world pose for joints ``q`` (N, 5) [rad]: ``links`` the names, ``ok`` (N,),
    ``poses`` N x L x 12 (see the module docstring; ``null`` where not ok)."""
    p = link_poses(q, robot)
    rows = np.round(p.world[:, :, :3, :4].reshape(len(p.ok), len(LINKS), 12), DIGITS)
    return {"links": list(LINK_NAMES), "ok": p.ok.tolist(),
            "poses": [rows[k].tolist() if p.ok[k] else None for k in range(len(p.ok))]}


def plan_poses_json(joint: JointTrajectory, max_poses: int = MAX_POSES) -> dict[str, Any]:
    """Which planned samples the robot is shown at (at most ``max_poses``, evenly spaced, the
    first and the last always): ``index`` the samples, ``t`` their times [s]; their poses are
    :func:`poses_json` of ``joint.q`` there, added by :func:`plan_robot_json`."""
    n = joint.q.shape[0]
    if n == 0:
        return {"index": [], "t": []}
    idx = np.unique(np.round(np.linspace(0, n - 1, min(n, max_poses))).astype(int))
    return {"index": idx.tolist(), "t": json_body.round_list(joint.t[idx], 6)}


def plan_robot_json(joint: JointTrajectory, robot: RobotConfig, max_poses: int = MAX_POSES) -> dict[str, Any]:
    """The robot along a plan: :func:`plan_poses_json`'s samples with their link poses, and
    ``tool`` the tool selected in ``robot`` (its model: GET /api/robot?tool=NAME)."""
    out = plan_poses_json(joint, max_poses)
    out["tool"] = robot.tool.name if robot.tool is not None else None
    out.update(poses_json(joint.q[out["index"]], robot) if out["index"] else
               {"links": list(LINK_NAMES), "ok": [], "poses": []})
    return out


def joints_from_json(value: Any) -> np.ndarray:
    """The ``q`` of a POST /api/robot/poses: 1 .. :data:`MAX_POSE_REQUEST` rows of 5 numbers
    [rad] (400 otherwise, naming the row)."""
    if not isinstance(value, list) or not value:
        raise json_body.ApiError(400, f"q: send a list of joint samples [q1..q5] in rad, not "
                                      f"{json_body.json_type(value)}", field="q")
    if len(value) > MAX_POSE_REQUEST:
        raise json_body.ApiError(400, f"q: at most {MAX_POSE_REQUEST} samples a request, not {len(value)}",
                                 field="q")
    for k, row in enumerate(value):
        if (not isinstance(row, list) or len(row) != 5
                or any(isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x)
                       for x in row)):
            raise json_body.ApiError(400, f"q, sample {k}: must be 5 finite numbers [rad]", field="q")
    return np.asarray(value, dtype=float)
