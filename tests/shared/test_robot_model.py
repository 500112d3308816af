"""The link poses of the robot model against forward kinematics and the geometry's invariants:
the TCP at the end of the link chain is FK's TCP, every rod keeps its length l2 and ends at its
platform joint, the parallelogram stays one, and the parent-relative transforms compose back
to the world poses."""
from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from shared.config import load_robot
from shared.kinematics import ARM_AZIMUTHS, forward
from shared.robot_model import INDEX, LINKS, PARENT_INDEX, ROD_HALF_SPACING, link_poses

ROBOT = load_robot()
G = ROBOT.geometry
joints = arrays(np.float64, st.tuples(st.integers(1, 20), st.just(5)),
                elements=st.floats(-1.0, 1.2, allow_nan=False))


def _reachable(q: np.ndarray) -> np.ndarray:
    q = q.copy()
    q[:, 3] *= 3.0                      # q4 over [-3, 3.6] rad
    fk = forward(q, ROBOT, strict=False)
    return q[fk.ok]


def test_home_pose_by_hand():
    p = link_poses(np.zeros((1, 5)), ROBOT)
    w = p.world[0]
    np.testing.assert_allclose(w[INDEX["upper_arm_1"], :3, 3], [G.r0, 0, 0], atol=1e-15)
    # arm 1 at q = 0 is q0 below the line A-B's zero: its x axis is (cos q0, 0, -sin q0)
    np.testing.assert_allclose(w[INDEX["upper_arm_1"], :3, 0], [math.cos(G.q0), 0, -math.sin(G.q0)],
                               atol=1e-15)
    np.testing.assert_allclose(w[INDEX["platform"], :3, 3], [0, 0, -0.8903], atol=1e-4)
    np.testing.assert_allclose(w[INDEX["tcp"], :3, 3], [0.0632, 0, -1.1573], atol=1e-4)
    np.testing.assert_allclose(w[INDEX["wrist_a5"], :3, 3] - w[INDEX["platform"], :3, 3],
                               [G.r4, 0, -G.h4], atol=1e-15)
    assert p.ok.all()


@settings(max_examples=60, deadline=None)
@given(joints)
def test_the_link_chain_ends_at_fk_tcp_and_the_forearms_close_the_chain(q):
    q = _reachable(q)
    p = link_poses(q, ROBOT)
    fk = forward(q, ROBOT)
    assert p.ok.all()
    np.testing.assert_allclose(p.world[:, INDEX["tcp"], :3, 3], fk.tcp, rtol=0, atol=1e-9)
    np.testing.assert_allclose(p.world[:, INDEX["platform"], :3, 3], fk.d, rtol=0, atol=1e-12)
    for i, az in enumerate(ARM_AZIMUTHS):
        e = np.array([math.cos(az), math.sin(az), 0.0])
        t = np.array([-math.sin(az), math.cos(az), 0.0])
        arm = p.world[:, INDEX[f"upper_arm_{i + 1}"]]
        elbow = arm[:, :3, 3] + G.l1 * arm[:, :3, 0]                    # B_i from the arm's pose
        ends = []
        for side, sign in (("a", -1.0), ("b", 1.0)):
            rod = p.world[:, INDEX[f"forearm_{i + 1}{side}"]]
            start, end = rod[:, :3, 3], rod[:, :3, 3] + G.l2 * rod[:, :3, 0]
            np.testing.assert_allclose(start, elbow + sign * ROD_HALF_SPACING * t, atol=1e-12)
            np.testing.assert_allclose(np.linalg.norm(end - start, axis=1), G.l2, rtol=0, atol=1e-12)
            np.testing.assert_allclose(end, fk.d + G.r3 * e + sign * ROD_HALF_SPACING * t,
                                       rtol=0, atol=1e-9)
            ends.append(end)
        np.testing.assert_allclose(np.linalg.norm(ends[1] - ends[0], axis=1), 2 * ROD_HALF_SPACING,
                                   atol=1e-12)
    rot = p.world[..., :3, :3]
    np.testing.assert_allclose(rot @ np.swapaxes(rot, -1, -2), np.broadcast_to(np.eye(3), rot.shape),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(joints)
def test_relative_transforms_compose_back_to_the_world_poses(q):
    q = _reachable(q)
    p = link_poses(q, ROBOT)
    tr = p.relative_transforms()
    np.testing.assert_allclose(np.linalg.norm(tr[..., 3:], axis=-1), 1.0, atol=1e-12)
    for k, link in enumerate(LINKS):
        chain, j = np.broadcast_to(np.eye(4), (len(q), 4, 4)), k
        while j >= 0:                                 # compose root ... parent, link
            chain = _matrix(tr[:, j]) @ chain
            j = PARENT_INDEX[j]
        np.testing.assert_allclose(chain, p.world[:, k], atol=1e-12, err_msg=link.name)


def _matrix(t: np.ndarray) -> np.ndarray:
    """(N, 7) translation + quaternion (x, y, z, w) -> (N, 4, 4), by the textbook formula."""
    x, y, z, w = t[:, 3], t[:, 4], t[:, 5], t[:, 6]
    m = np.zeros((len(t), 4, 4))
    m[:, 0] = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w), t[:, 0]], 1)
    m[:, 1] = np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w), t[:, 1]], 1)
    m[:, 2] = np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y), t[:, 2]], 1)
    m[:, 3, 3] = 1.0
    return m


def test_a_sample_of_non_finite_joints_is_not_ok_and_its_poses_stay_finite():
    q = np.array([[0.0] * 5, [np.nan, 0, 0, 0, 0], [0, 0, 0, np.inf, 0]])
    p = link_poses(q, ROBOT)
    assert p.ok.tolist() == [True, False, False]
    assert np.isfinite(p.world).all()


def test_quaternions_match_scipy_including_half_turns():
    from scipy.spatial.transform import Rotation

    from shared.robot_model import quaternions
    rots = Rotation.concatenate([Rotation.random(500, random_state=3),
                                 Rotation.from_rotvec(np.pi * np.eye(3)),
                                 Rotation.from_rotvec((np.pi - 1e-9) * np.eye(3)), Rotation.identity()])
    ref = rots.as_quat()
    ref = np.where(ref[:, 3:4] < 0, -ref, ref)
    got = quaternions(rots.as_matrix())
    # a half turn's quaternion has w = 0: its sign is free
    flip = np.isclose(ref[:, 3], 0) & (np.sum(got * ref, axis=1) < 0)
    got[flip] *= -1
    np.testing.assert_allclose(got, ref, atol=1e-15 * 10)


def test_link_shapes_are_sized_by_the_geometry_and_a_tool_appears_with_a_tool_length():
    import dataclasses

    from shared.robot_model import LINK_NAMES, ShapeKind, link_shapes
    shapes = link_shapes(ROBOT)
    assert [s.link for s in shapes] == sorted((s.link for s in shapes), key=LINK_NAMES.index)
    rods = [s for s in shapes if s.link.startswith("forearm_")]
    assert len(rods) == 6
    assert {(s.kind, s.size[1], s.xyz) for s in rods} == {(ShapeKind.CYLINDER, G.l2, (G.l2 / 2, 0, 0))}
    arms = [s for s in shapes if s.link == "upper_arm_1"]
    assert [s.size[1] for s in arms] == [G.l1, 0.08]
    assert not [s for s in shapes if s.link in ("tool", "tcp")]        # tool_length 0: no tool
    long = dataclasses.replace(ROBOT, geometry=dataclasses.replace(G, tool_length=0.05))
    tool = [s for s in link_shapes(long) if s.link == "tool"]
    assert [(s.size, s.xyz) for s in tool] == [((0.01, 0.05), (0.0, 0.0, -0.025))]
@settings(max_examples=40, deadline=None)
@given(joints, st.tuples(*[st.floats(-0.08, 0.08)] * 2, st.floats(-0.05, 0.15)),
       st.tuples(*[st.floats(-math.pi, math.pi)] * 3))
def test_with_a_tool_the_tcp_link_is_the_tools_tcp_and_its_minus_z_the_tools_axis(q, offset, rpy):
    import dataclasses

    from shared.tools import Tool, tool_axes
    robot = dataclasses.replace(ROBOT, tools=(Tool("t", offset, rpy),)).with_tool("t")
    q = _reachable(q)
    p, bare = link_poses(q, robot), link_poses(q, ROBOT)
    fk = forward(q, robot)
    np.testing.assert_allclose(p.world[:, INDEX["tcp"], :3, 3], fk.tcp, rtol=0, atol=1e-9)
    np.testing.assert_allclose(-p.world[:, INDEX["tcp"], :3, 2], tool_axes(q[:, 3:], robot.tool), rtol=0,
                               atol=1e-12)
    # every other link is the robot's without the tool
    others = [INDEX[link.name] for link in LINKS if link.name != "tcp"]
    assert np.array_equal(p.world[:, others], bare.world[:, others])
