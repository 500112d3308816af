"""The links of the RL5-1450 and their poses per sample, from deltaplan's own kinematics.

A Delta robot's forearms close a kinematic chain, which a URDF tree cannot express: its
forearms and platform hang on ``floating`` joints (:mod:`shared.urdf`), and the pose of every
link per sample is computed here from the joint values through :func:`shared.kinematics.forward`
(the platform centre D), then published as transforms (the recorder's Foxglove channels).

Links (:data:`LINKS`, the URDF's link tree; each one's frame, in the robot frame of
docs/kinematics.md, origin O at the shafts' upper universal joint, z up):

* ``base`` -- the robot frame itself;
* ``upper_arm_<i>`` (i = 1, 2, 3) -- origin A_i = r0 e_i, R = Rz(a_i) Ry(-theta_i) with
  theta_i = q_i - q0: x along A_i -> B_i (length l1), y along t_i; the arm turns about its
  local -y axis by q_i from the joint zero q0;
* ``forearm_<i>a`` / ``forearm_<i>b`` -- the parallelogram's two rods: origin B_i -/+ w t_i
  (w = :data:`ROD_HALF_SPACING`), x along the rod B_i -> C_i (length l2, the same for both), y
  the part of t_i normal to the rod, z = x cross y;
* ``platform`` -- origin D, the robot frame's orientation (a Delta platform only translates);
* ``wrist_a4`` -- origin D, R = Rz(q4);
* ``wrist_a5`` -- origin F = D + Rz(q4) (r4, 0, -h4), R = Rz(q4) Ry(-q5): the swivel arm turns
  about its local -y axis by q5 and points along its local -z;
* ``tool`` -- origin the flange, r5 along the swivel arm's -z; same orientation;
* ``tcp`` -- origin H, ``tool_length`` further along -z: FK's TCP; with a tool selected
  (``RobotConfig.with_tool``, shared/tools.py) the tool's TCP, its -z the tool's axis
  (:meth:`shared.tools.Tool.link`).

Arrays: joints ``q`` (N, 5) [rad]; world poses ``(N, L, 4, 4)`` homogeneous matrices [m];
parent-relative transforms ``(N, L, 7)`` = translation x, y, z [m] + quaternion x, y, z, w.

The links' looks (:func:`link_shapes`): simple shapes (cylinders, boxes) in each link's frame,
the one description the URDF (:mod:`shared.urdf`) and the console's 3D view draw.
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from shared.config import RobotConfig
from shared.kinematics import ARM_AZIMUTHS, forward

#: half the distance between a parallelogram's two rods [m] (display only: the kinematics does
#: not depend on it; estimated, no drawing of the robot is public)
ROD_HALF_SPACING = 0.05


@dataclass(frozen=True)
class Link:
    """One link: its name, the parent link's (``""`` for the root) and its URDF joint kind
    (``revolute``, ``floating``, ``fixed``; ``""`` for the root)."""

    name: str
    parent: str
    joint: str


def _links() -> tuple[Link, ...]:
    out = [Link("base", "", "")]
    for i in (1, 2, 3):
        out.append(Link(f"upper_arm_{i}", "base", "revolute"))
        out += [Link(f"forearm_{i}{s}", f"upper_arm_{i}", "floating") for s in "ab"]
    out += [Link("platform", "base", "floating"), Link("wrist_a4", "platform", "revolute"),
            Link("wrist_a5", "wrist_a4", "revolute"), Link("tool", "wrist_a5", "fixed"),
            Link("tcp", "tool", "fixed")]
    return tuple(out)


LINKS: tuple[Link, ...] = _links()
LINK_NAMES: tuple[str, ...] = tuple(link.name for link in LINKS)
INDEX: dict[str, int] = {name: k for k, name in enumerate(LINK_NAMES)}
PARENT_INDEX: tuple[int, ...] = tuple(INDEX[link.parent] if link.parent else -1 for link in LINKS)


class ShapeKind(str, enum.Enum):
    """What a :class:`Shape` is: a URDF ``cylinder`` (along its local z) or ``box``."""

    CYLINDER = "cylinder"
    BOX = "box"


#: the shapes' colours, RGBA in 0..1 (the URDF's materials)
MATERIALS: dict[str, tuple[float, float, float, float]] = {
    "frame": (0.55, 0.57, 0.6, 1.0), "arm": (0.95, 0.55, 0.1, 1.0), "rod": (0.75, 0.75, 0.78, 1.0),
    "wrist": (0.2, 0.45, 0.85, 1.0), "tool": (0.85, 0.15, 0.15, 1.0)}
#: rpy turning a cylinder (along z) along the link's x, and along its y [rad]
ALONG_X = (0.0, math.pi / 2, 0.0)
ALONG_Y = (math.pi / 2, 0.0, 0.0)


@dataclass(frozen=True)
class Shape:
    """One simple shape of a link, as a URDF ``<visual>``: ``kind``; ``size`` the cylinder's
    (radius, length) or the box's (x, y, z) [m]; placed in the link's frame at ``xyz`` [m]
    turned by ``rpy`` (roll, pitch, yaw about fixed x, y, z) [rad]; ``material`` a key of
    :data:`MATERIALS`."""

    link: str
    kind: ShapeKind
    size: tuple[float, ...]
    material: str
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)


def link_shapes(robot: RobotConfig) -> tuple[Shape, ...]:
    """Every link's shapes, in :data:`LINKS` order (a link may have none: ``tcp``; ``tool`` only
    with a ``tool_length`` or a selected tool: a rod from the flange to its TCP); sizes from the
    geometry, the thicknesses estimated (display only)."""
    g = robot.geometry
    cyl, box = ShapeKind.CYLINDER, ShapeKind.BOX
    out = [Shape("base", cyl, (g.r0 + 0.04, 0.02), "frame")]
    for i in (1, 2, 3):
        out += [Shape(f"upper_arm_{i}", cyl, (0.03, g.l1), "arm", (g.l1 / 2, 0.0, 0.0), ALONG_X),
                Shape(f"upper_arm_{i}", cyl, (0.04, 0.08), "arm", rpy=ALONG_Y)]
        out += [Shape(f"forearm_{i}{s}", cyl, (0.012, g.l2), "rod", (g.l2 / 2, 0.0, 0.0), ALONG_X)
                for s in "ab"]
    out += [Shape("platform", cyl, (g.r3, 0.02), "frame"),
            Shape("wrist_a4", box, (g.r4 + 0.04, 0.04, 0.03), "wrist", (g.r4 / 2, 0.0, -0.015)),
            Shape("wrist_a4", cyl, (0.02, g.h4), "wrist", (g.r4, 0.0, -g.h4 / 2)),
            Shape("wrist_a5", cyl, (0.03, 0.06), "wrist", rpy=ALONG_Y),
            Shape("wrist_a5", cyl, (0.02, g.r5), "wrist", (0.0, 0.0, -g.r5 / 2))]
    if g.tool is not None:
        # a rod from the flange to the TCP of the selected tool (shared/tools.py)
        shift = g.tool.link()[0]
        length = float(np.linalg.norm(shift))
        if length > 0.0:
            from scipy.spatial.transform import Rotation  # here: the services load no scipy (a tool's rod only)
            turn = Rotation.align_vectors([shift], [[0.0, 0.0, 1.0]])[0]
            out.append(Shape("tool", cyl, (0.01, length), "tool", tuple(map(float, shift / 2)),  # type: ignore[arg-type]
                             tuple(map(float, turn.as_euler("xyz")))))  # type: ignore[arg-type]
    elif g.tool_length > 0:
        out.append(Shape("tool", cyl, (0.01, g.tool_length), "tool", (0.0, 0.0, -g.tool_length / 2)))
    order = {name: k for k, name in enumerate(LINK_NAMES)}
    return tuple(sorted(out, key=lambda s: order[s.link]))


def rot_z(a: np.ndarray) -> np.ndarray:
    """Rotations about z by ``a`` (N,) [rad]: (N, 3, 3)."""
    c, s = np.cos(a), np.sin(a)
    r = np.zeros((len(a), 3, 3))
    r[:, 0, 0], r[:, 0, 1], r[:, 1, 0], r[:, 1, 1], r[:, 2, 2] = c, -s, s, c, 1.0
    return r


def rot_y(a: np.ndarray) -> np.ndarray:
    """Rotations about y by ``a`` (N,) [rad]: (N, 3, 3)."""
    c, s = np.cos(a), np.sin(a)
    r = np.zeros((len(a), 3, 3))
    r[:, 0, 0], r[:, 0, 2], r[:, 2, 0], r[:, 2, 2], r[:, 1, 1] = c, s, -s, c, 1.0
    return r


@dataclass(frozen=True)
class LinkPoses:
    """Poses of every link of :data:`LINKS` for N samples: ``world`` (N, L, 4, 4) in the base
    frame [m]; ``ok`` (N,) bool: FK had a solution (a sample that is not ok holds the home
    pose's platform position and must not be shown)."""

    world: np.ndarray
    ok: np.ndarray

    def relative(self) -> np.ndarray:
        """Each link's pose in its parent's frame (the root's: in the base frame): (N, L, 4, 4)."""
        out = self.world.copy()
        for k, p in enumerate(PARENT_INDEX):
            if p >= 0:
                out[:, k] = invert(self.world[:, p]) @ self.world[:, k]
        return out

    def relative_transforms(self) -> np.ndarray:
        """:meth:`relative` as translation + quaternion (x, y, z, w): (N, L, 7)."""
        rel = self.relative()
        n, nl = rel.shape[:2]
        out = np.empty((n, nl, 7))
        out[..., :3] = rel[..., :3, 3]
        out[..., 3:] = quaternions(rel[..., :3, :3].reshape(-1, 3, 3)).reshape(n, nl, 4)
        return out


def invert(t: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms (..., 4, 4)."""
    r = np.swapaxes(t[..., :3, :3], -1, -2)
    out = np.zeros_like(t)
    out[..., :3, :3] = r
    out[..., :3, 3] = -(r @ t[..., :3, 3, None])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def quaternions(r: np.ndarray) -> np.ndarray:
    """Unit quaternions (x, y, z, w), w >= 0, of rotation matrices (M, 3, 3): (M, 4).
    Shepperd's method: the largest of 4w^2, 4x^2, 4y^2, 4z^2 is taken from the diagonal, the
    other components from the off-diagonal sums over it (no precision lost near 0)."""
    m = np.asarray(r, dtype=float).reshape(-1, 3, 3)
    m00, m11, m22 = m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]
    cand = np.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22,
                     1 - m00 - m11 + m22], axis=1)           # 4w^2, 4x^2, 4y^2, 4z^2
    pick = np.argmax(cand, axis=1)
    s = 2.0 * np.sqrt(np.maximum(cand[np.arange(len(m)), pick], 1e-300))
    d10, d01 = m[:, 1, 0], m[:, 0, 1]
    d21, d12 = m[:, 2, 1], m[:, 1, 2]
    d02, d20 = m[:, 0, 2], m[:, 2, 0]
    q = np.empty((len(m), 4))
    rows = [  # (x, y, z, w) for each choice, s = 4 * the chosen component
        (d21 - d12, d02 - d20, d10 - d01, s * s / 4),
        (s * s / 4, d01 + d10, d02 + d20, d21 - d12),
        (d01 + d10, s * s / 4, d12 + d21, d02 - d20),
        (d02 + d20, d12 + d21, s * s / 4, d10 - d01),
    ]
    for k, row in enumerate(rows):
        sel = pick == k
        for c in range(4):
            q[sel, c] = (row[c][sel] if isinstance(row[c], np.ndarray) else row[c]) / s[sel]
    q /= np.linalg.norm(q, axis=1)[:, None]
    return np.where(q[:, 3:4] < 0, -q, q)


def link_poses(q: np.ndarray, robot: RobotConfig) -> LinkPoses:
    """World poses of every link for joints ``q`` (N, 5) [rad] (see the module docstring)."""
    q = np.asarray(q, dtype=float).reshape(-1, 5)
    finite = np.isfinite(q).all(axis=1)
    q = np.where(finite[:, None], q, 0.0)
    n = q.shape[0]
    g = robot.geometry
    fk = forward(q, robot, strict=False)
    ok = fk.ok & finite
    d = np.where(ok[:, None], fk.d, 0.0)
    world = np.zeros((n, len(LINKS), 4, 4))
    world[..., 3, 3] = 1.0
    world[:, INDEX["base"], :3, :3] = np.eye(3)
    ez = np.array([0.0, 0.0, 1.0])
    for i, az in enumerate(ARM_AZIMUTHS):
        e = np.array([math.cos(az), math.sin(az), 0.0])
        t = np.array([-math.sin(az), math.cos(az), 0.0])
        theta = q[:, i] - g.q0
        arm = INDEX[f"upper_arm_{i + 1}"]
        world[:, arm, :3, :3] = rot_z(np.full(n, az)) @ rot_y(-theta)
        world[:, arm, :3, 3] = g.r0 * e
        b = g.r0 * e + g.l1 * (np.cos(theta)[:, None] * e + np.sin(theta)[:, None] * ez)
        c = d + g.r3 * e
        u = (c - b) / g.l2
        y = t - (u @ t)[:, None] * u
        y /= np.linalg.norm(y, axis=1)[:, None]
        rod = np.stack([u, y, np.cross(u, y)], axis=2)         # columns: the rod frame's axes
        for side, sign in (("a", -1.0), ("b", 1.0)):
            k = INDEX[f"forearm_{i + 1}{side}"]
            world[:, k, :3, :3] = rod
            world[:, k, :3, 3] = b + sign * ROD_HALF_SPACING * t
    world[:, INDEX["platform"], :3, :3] = np.eye(3)
    world[:, INDEX["platform"], :3, 3] = d
    r4 = rot_z(q[:, 3])
    world[:, INDEX["wrist_a4"], :3, :3] = r4
    world[:, INDEX["wrist_a4"], :3, 3] = d
    r5 = r4 @ rot_y(-q[:, 4])
    f = d + (r4 @ np.array([g.r4, 0.0, -g.h4]))
    world[:, INDEX["wrist_a5"], :3, :3] = r5
    world[:, INDEX["wrist_a5"], :3, 3] = f
    down = -r5[:, :, 2]                                        # the swivel arm's direction
    world[:, INDEX["tool"], :3, :3] = r5
    world[:, INDEX["tool"], :3, 3] = f + g.r5 * down
    if g.tool is None:                                         # tool_length along the arm
        world[:, INDEX["tcp"], :3, :3] = r5
        world[:, INDEX["tcp"], :3, 3] = f + g.r5_tcp * down
    else:                                                      # a [tool.NAME] (shared/tools.py)
        shift, turn = g.tool.link()
        world[:, INDEX["tcp"], :3, :3] = r5 @ turn
        world[:, INDEX["tcp"], :3, 3] = world[:, INDEX["tool"], :3, 3] + r5 @ shift
    return LinkPoses(world=world, ok=ok)
