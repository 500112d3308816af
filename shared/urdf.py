"""A URDF of the robot from its config: the links of :mod:`shared.robot_model`, simple shapes.

The URDF tree is :data:`shared.robot_model.LINKS`: revolute joints ``a1``..``a3`` (base ->
upper arms) and ``a4``, ``a5`` (platform -> wrist -> swivel arm), fixed joints to the tool and
the TCP, and ``floating`` joints for the forearm rods (upper arm -> rod) and the platform
(base -> platform): the closed chain of a Delta cannot be a tree, so these links are placed by
deltaplan's kinematics (the recordings' transforms, :func:`shared.robot_model.link_poses`); the
URDF gives them their home pose (q = 0).  A joint's value is deltaplan's q (the joint zero
offset q0 of the arms is in the joint origins).  Lengths [m], angles [rad]; limits from the
config (the A5 velocity: of q5, the shaft v5's limit over ``gear_a5``); effort 0 (unknown).
"""
from __future__ import annotations

import math
from xml.sax.saxutils import quoteattr

import numpy as np
from scipy.spatial.transform import Rotation

from shared.config import RobotConfig
from shared.kinematics import ARM_AZIMUTHS
from shared.robot_model import INDEX, LINKS, MATERIALS, Shape, ShapeKind, link_poses, link_shapes


def _f(x: float) -> str:
    return repr(float(x)) if x != 0 else "0"


def _v(xs) -> str:
    return " ".join(_f(x) for x in xs)


def _origin(xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0)) -> str:
    return f'<origin xyz="{_v(xyz)}" rpy="{_v(rpy)}"/>'


def _visual(shape: Shape) -> str:
    if shape.kind is ShapeKind.CYLINDER:
        radius, length = shape.size
        geometry = f'<cylinder radius="{_f(radius)}" length="{_f(length)}"/>'
    else:
        geometry = f'<box size="{_v(shape.size)}"/>'
    return (f'    <visual>{_origin(shape.xyz, shape.rpy)}<geometry>{geometry}</geometry>'
            f'<material name="{shape.material}"/></visual>')


def _joint(name: str, kind: str, parent: str, child: str, origin: str, extra: str = "") -> str:
    return (f'  <joint name="{name}" type="{kind}">\n    <parent link="{parent}"/>'
            f'<child link="{child}"/>{origin}{extra}\n  </joint>')


def _limit(lo: float, hi: float, velocity: float) -> str:
    return f'<limit lower="{_f(lo)}" upper="{_f(hi)}" velocity="{_f(velocity)}" effort="0"/>'


def _joints(robot: RobotConfig) -> list[str]:
    g, ax = robot.geometry, robot.axes
    home = link_poses(np.zeros((1, 5)), robot).relative()[0]
    out = []
    for i, az in enumerate(ARM_AZIMUTHS):
        arm = f"upper_arm_{i + 1}"
        # R = Rz(a_i) Ry(q0) R_{-y}(q) = Rz(a_i) Ry(-(q - q0)): rpy (0, q0, a_i), axis -y
        out.append(_joint(f"a{i + 1}", "revolute", "base", arm,
                          _origin((g.r0 * math.cos(az), g.r0 * math.sin(az), 0.0), (0.0, g.q0, az)),
                          '<axis xyz="0 -1 0"/>' + _limit(*ax[i].position, ax[i].velocity)))
    for link in LINKS:
        if link.joint == "floating":
            rel = home[INDEX[link.name]]
            rpy = Rotation.from_matrix(rel[:3, :3]).as_euler("xyz")
            out.append(_joint(f"{link.name}_float", "floating", link.parent, link.name,
                              _origin(rel[:3, 3], rpy)))
    out.append(_joint("a4", "revolute", "platform", "wrist_a4", _origin(),
                      '<axis xyz="0 0 1"/>' + _limit(*ax[3].position, ax[3].velocity)))
    out.append(_joint("a5", "revolute", "wrist_a4", "wrist_a5", _origin((g.r4, 0.0, -g.h4)),
                      '<axis xyz="0 -1 0"/>' + _limit(*ax[4].position,
                                                      ax[4].velocity / robot.drives.gear_a5)))
    out.append(_joint("flange", "fixed", "wrist_a5", "tool", _origin((0.0, 0.0, -g.r5))))
    if g.tool is None:
        tip = _origin((0.0, 0.0, -g.tool_length))
    else:                               # the selected tool's TCP frame (Tool.link)
        shift, turn = g.tool.link()
        tip = _origin(shift, Rotation.from_matrix(turn).as_euler("xyz"))
    out.append(_joint("tool_tip", "fixed", "tool", "tcp", tip))
    return out


def urdf_text(robot: RobotConfig) -> str:
    """The URDF document of ``robot`` (UTF-8 text)."""
    source = (robot.source or "its config").replace("--", "- -")     # no "--" in a comment
    lines = ['<?xml version="1.0"?>',
             f'<!-- {robot.name}: written by deltaplan from {source}; the '
             'forearms and the platform are placed by deltaplan\'s kinematics (floating joints '
             'here: a Delta\'s closed chain is not a tree) -->',
             f'<robot name={quoteattr(robot.name)}>']
    for name, (r, gr, b, a) in MATERIALS.items():
        lines.append(f'  <material name="{name}"><color rgba="{_v((r, gr, b, a))}"/></material>')
    shapes = link_shapes(robot)
    for link in LINKS:
        vis = [_visual(sh) for sh in shapes if sh.link == link.name]
        if vis:
            lines += [f'  <link name="{link.name}">', *vis, '  </link>']
        else:
            lines.append(f'  <link name="{link.name}"/>')
    lines += _joints(robot)
    lines.append("</robot>")
    return "\n".join(lines) + "\n"
