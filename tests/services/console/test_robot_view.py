"""The robot as the console's 3D view gets it (services.console.robot_view): the model is
shared.robot_model's shapes, the poses are link_poses' for the same joints, the mesh placed by
them lands where the kinematics puts the rods' joints and the TCP, and a plan's poses are
bounded in number and size."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from shared.config import load_robot
from shared.kinematics import ARM_AZIMUTHS, forward
from shared.points import read_points
from shared.robot_model import INDEX, LINK_NAMES, ROD_HALF_SPACING, link_poses, link_shapes
from shared.settings import PlanSettings

from deltaplan.pipeline import plan_points
from services.console import json_body, plan_view, robot_view
from tests.services.console.conftest import EXAMPLE

ROBOT = load_robot(None)
G = ROBOT.geometry
#: reachable joints [rad]: home, a tilt of each arm, the wrist turned and swivelled
JOINTS = np.array([[0.0, 0.0, 0.0, 0.0, 0.0], [0.3, -0.2, 0.1, 1.0, 0.4], [-0.4, 0.5, 0.2, -2.0, -0.7],
                   [0.8, 0.8, 0.8, 3.0, 1.2]])


def placed(model: dict, pose: list) -> np.ndarray:
    """The model's mesh vertices at one sample's link poses, as app.js places them (V, 3)."""
    v = np.asarray(model["mesh"]["vertices"])
    t = np.asarray(pose).reshape(-1, 3, 4)[model["mesh"]["vertex_link"]]
    return np.einsum("vij,vj->vi", t[:, :, :3], v) + t[:, :, 3]


def shape_vertices(model: dict, k: int) -> slice:
    """The vertices of the model's shape k in its mesh (cylinders 2 * SIDES + 2, boxes 8)."""
    sizes = [2 * robot_view.SIDES + 2 if s["kind"] == "cylinder" else 8 for s in model["shapes"]]
    return slice(sum(sizes[:k]), sum(sizes[:k + 1]))


def test_the_model_is_shared_robot_models_shapes_and_one_mesh_of_them():
    model = json.loads(json_body.dumps(robot_view.model_json(ROBOT)))
    assert [link["name"] for link in model["links"]] == list(LINK_NAMES)
    assert model["shapes"] == [{"link": s.link, "kind": s.kind.value, "size": list(s.size), "material": s.material,
                                "xyz": list(s.xyz), "rpy": list(s.rpy)} for s in link_shapes(ROBOT)]
    mesh = model["mesh"]
    assert len(mesh["vertices"]) == len(mesh["vertex_link"]) and len(mesh["faces"]) == len(mesh["face_color"])
    assert max(max(f) for f in mesh["faces"]) == len(mesh["vertices"]) - 1
    # the first upper arm's long cylinder: radius 0.03 about the link's x axis, from 0 to l1
    arm = np.asarray(mesh["vertices"])[shape_vertices(model, 1)]
    assert {mesh["vertex_link"][k] for k in range(shape_vertices(model, 1).start, shape_vertices(model, 1).stop)} \
        == {INDEX["upper_arm_1"]}
    assert arm[:, 0].min() == pytest.approx(0.0, abs=1e-6) and arm[:, 0].max() == pytest.approx(G.l1, abs=1e-6)
    assert np.hypot(arm[:, 1], arm[:, 2]).max() == pytest.approx(0.03, abs=1e-6)
    assert len(json_body.dumps(model)) < 100_000


def test_the_poses_are_link_poses_for_the_same_joints():
    out = robot_view.poses_json(JOINTS, ROBOT)
    want = link_poses(JOINTS, ROBOT).world[:, :, :3, :4].reshape(len(JOINTS), len(LINK_NAMES), 12)
    assert out["links"] == list(LINK_NAMES) and out["ok"] == [True] * len(JOINTS)
    np.testing.assert_allclose(np.asarray(out["poses"]), want, rtol=0, atol=5e-7)
    bad = robot_view.poses_json(np.array([[0.0, math.nan, 0.0, 0.0, 0.0], JOINTS[1]]), ROBOT)   # no pose
    assert bad["ok"] == [False, True] and bad["poses"][0] is None and bad["poses"][1] == out["poses"][1]


def test_the_mesh_at_the_poses_lands_on_the_rods_joints_and_the_tcp():
    """Independent of link_poses: the rods' end caps at B_i -/+ w t_i and C_i -/+ w t_i (B_i from
    the arm angle, C_i = D + r3 e_i with FK's D), the swivel arm's bottom cap at FK's TCP."""
    model = robot_view.model_json(ROBOT)
    out = robot_view.poses_json(JOINTS, ROBOT)
    fk = forward(JOINTS, ROBOT)
    for n, pose in enumerate(out["poses"]):
        v = placed(model, pose)
        for i, az in enumerate(ARM_AZIMUTHS):
            e = np.array([math.cos(az), math.sin(az), 0.0])
            t = np.array([-math.sin(az), math.cos(az), 0.0])
            th = JOINTS[n, i] - G.q0
            b = G.r0 * e + G.l1 * (math.cos(th) * e + math.sin(th) * np.array([0.0, 0.0, 1.0]))
            c = fk.d[n] + G.r3 * e
            for side, sign in (("a", -1.0), ("b", 1.0)):
                k = next(j for j, s in enumerate(model["shapes"]) if s["link"] == f"forearm_{i + 1}{side}")
                rod = v[shape_vertices(model, k)]
                caps = rod[2 * robot_view.SIDES:]              # the centres of its two ends
                ends = sorted(caps.tolist(), key=lambda p: np.linalg.norm(np.asarray(p) - b))
                np.testing.assert_allclose(ends[0], b + sign * ROD_HALF_SPACING * t, atol=2e-6)
                np.testing.assert_allclose(ends[1], c + sign * ROD_HALF_SPACING * t, atol=2e-6)
        swivel = max(j for j, s in enumerate(model["shapes"]) if s["link"] == "wrist_a5")
        bottom = v[shape_vertices(model, swivel)][2 * robot_view.SIDES]   # its -z end
        np.testing.assert_allclose(bottom, fk.tcp[n], atol=2e-6)


def test_the_work_zone_is_the_configs_sphere_and_its_blocked_boxes_cut_to_the_sphere():
    z = robot_view.workzone_json(ROBOT)
    wz = ROBOT.workzone
    r = np.linalg.norm(np.asarray(z["sphere"]["vertices"]) - wz.sphere_center, axis=1)
    np.testing.assert_allclose(r, wz.sphere_radius, atol=1e-6)
    assert [(b["name"], tuple(b["min"]), tuple(b["max"])) for b in z["blocked"]] == \
        [(b.name, b.min, b.max) for b in wz.blocked_within(wz.sphere_radius)]
    walls = {b["name"]: b for b in z["blocked"]}
    assert walls["cage wall +x"]["min"][0] == 0.55 and walls["cage wall +x"]["max"][0] == pytest.approx(0.6)
    for b in z["blocked"]:
        assert np.asarray(b["vertices"]).min(axis=0) == pytest.approx(b["min"])
        assert np.asarray(b["vertices"]).max(axis=0) == pytest.approx(b["max"])
    assert z["blocked_count"] == len(wz.blocked) and z["point"] == "E"


def test_a_plans_robot_poses_are_bounded_and_are_link_poses_of_its_samples():
    res = plan_points(read_points(EXAMPLE), ROBOT, PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4))
    out = plan_view.plan_json("r1", res.task, res.joint, res.report, ROBOT, table=read_points(EXAMPLE))
    rp = out["robot_poses"]
    n = res.joint.q.shape[0]
    assert n > 10_000 and len(rp["index"]) == robot_view.MAX_POSES == len(rp["poses"]) == len(rp["t"])
    assert rp["index"][0] == 0 and rp["index"][-1] == n - 1
    assert rp["t"][-1] == pytest.approx(out["duration"], abs=out["cycle"])
    assert np.all(np.diff(rp["index"]) > 0)
    want = link_poses(res.joint.q[rp["index"]], ROBOT).world[:, :, :3, :4].reshape(len(rp["index"]), -1, 12)
    np.testing.assert_allclose(np.asarray(rp["poses"]), want, rtol=0, atol=5e-7)
    assert len(json_body.dumps(rp)) < 200_000
    short = robot_view.plan_robot_json(res.joint, ROBOT, max_poses=3)
    assert short["index"] == [0, round((n - 1) / 2), n - 1] and len(short["poses"]) == 3


@pytest.mark.parametrize("q, words", [
    (None, "q: send a list of joint samples"),
    ([], "q: send a list of joint samples"),
    ([[0, 0, 0, 0]], "q, sample 0: must be 5 finite numbers"),
    ([[0, 0, 0, 0, 0], [0, 0, 0, 0, True]], "q, sample 1: must be 5 finite numbers"),
    ([[0, 0, 0, 0, "1"]], "q, sample 0: must be 5 finite numbers"),
    ([[0, 0, 0, 0, 0]] * (robot_view.MAX_POSE_REQUEST + 1), f"at most {robot_view.MAX_POSE_REQUEST} samples"),
])
def test_bad_joints_are_refused_naming_the_sample(q, words):
    with pytest.raises(json_body.ApiError) as info:
        robot_view.joints_from_json(q)
    assert info.value.status == 400 and words in str(info.value)


def test_a_plans_tool_is_drawn_and_posed_and_an_unknown_tool_is_the_default():
    import dataclasses

    from shared.tools import Tool
    robot = dataclasses.replace(ROBOT, tools=(Tool("probe", (0.03, 0.0, 0.1), (0.0, 0.5, 0.0)),))
    probe = robot_view.with_tool(robot, "probe")
    model = robot_view.model_json(probe)
    assert model["tool"] == "probe" and [s["link"] for s in model["shapes"]].count("tool") == 1
    assert robot_view.model_json(ROBOT)["tool"] is None
    assert robot_view.with_tool(robot, "nope").tool is None                   # a recording's unknown tool
    out = robot_view.poses_json(JOINTS, probe)
    tcp = np.asarray(out["poses"])[:, INDEX["tcp"]].reshape(-1, 3, 4)[:, :, 3]
    np.testing.assert_allclose(tcp, forward(JOINTS, probe).tcp, atol=2e-6)   # the probe's TCP
    assert not np.allclose(tcp, forward(JOINTS, ROBOT).tcp, atol=1e-3)


def test_the_rest_pose_is_every_axis_at_zero_and_puts_the_tcp_where_fk_does():
    """What the Points page's preview draws before a plan: the links' poses at q = 0."""
    model = robot_view.model_json(ROBOT)
    assert model["rest"]["q"] == [0.0] * 5
    pose = np.asarray(model["rest"]["pose"])               # L x 12, the rows of [R | p]
    assert pose.shape == (len(LINK_NAMES), 12)
    tcp = pose[INDEX["tcp"]].reshape(3, 4)[:, 3]
    np.testing.assert_allclose(tcp, forward(np.zeros((1, 5)), ROBOT).tcp[0], rtol=0, atol=1e-6)
