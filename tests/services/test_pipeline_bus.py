"""The planning stages as real processes on a real Zenoh router: a plan through the bus equals the
in-process plan bit for bit; errors come back named; a stalled stage is named; a killed stage is
restarted by `deltaplan up` and later runs succeed; a run's recording replays bit-exactly."""
import os
import signal

import numpy as np
import pytest

from shared import bus
from shared.client import RemoteError, submit_points
from shared.config import load_robot
from shared.errors import TransportError
from shared.points import parse_points, read_points
from shared.settings import PlanSettings

from deltaplan.pipeline import plan_points
from tests.conftest import example, wait_until

ROBOT = load_robot()
THESIS = PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4)
STAGES = ("segmenter", "timescaler", "kinematics")


@pytest.fixture(scope="module")
def stages(tmp_path_factory):
    from tests.conftest import Spawner, start_router
    spawner = Spawner()
    endpoint, _ = start_router(spawner)
    procs = {name: spawner.python("-m", f"services.{name}", "--endpoint", endpoint) for name in STAGES}
    with bus.open_session(endpoint) as s:
        bus.wait_alive(s, ROBOT.name, STAGES, timeout=20)
    yield endpoint, procs
    spawner.close()


def test_plan_through_the_bus_equals_the_in_process_plan(stages):
    endpoint, _ = stages
    points = read_points(example("pick_and_place.csv"))
    local = plan_points(points, ROBOT, THESIS)
    with bus.open_session(endpoint) as s:
        remote = submit_points(s, points, THESIS, ROBOT.name)
    for name in ("t", "segment", "pos", "vel", "acc", "jerk", "q45", "dq45", "ddq45", "dddq45"):
        assert np.array_equal(getattr(remote.task, name), getattr(local.task, name)), name
    for name in ("q", "dq", "ddq", "dddq", "m", "dm", "e"):
        assert np.array_equal(getattr(remote.joint, name), getattr(local.joint, name)), name
    assert remote.report.to_dict() == local.report.to_dict()


def test_points_in_a_work_object_frame_plan_the_same_through_the_bus(stages):
    """The frames travel in the PlanRequest: the segmenter service moves the points into the
    base frame as the in-process pipeline does, bit for bit."""
    endpoint, _ = stages
    points = read_points(example("fixture_frame.csv"))
    assert points.frames and any(p.frame for p in points.points)
    local = plan_points(points, ROBOT, THESIS)
    with bus.open_session(endpoint) as s:
        remote = submit_points(s, points, THESIS, ROBOT.name)
    for name in ("t", "pos", "vel", "acc", "jerk", "q45"):
        assert np.array_equal(getattr(remote.task, name), getattr(local.task, name)), name
    assert np.array_equal(remote.joint.q, local.joint.q) and remote.report.to_dict() == local.report.to_dict()


def test_ptp_transfers_plan_through_the_bus_as_in_process(stages):
    """A joint move's segments travel as JointGeometry and its points with their move: the
    plan through the three stages equals the in-process one bit for bit."""
    endpoint, _ = stages
    points = read_points(example("pick_and_place_ptp.csv"))
    settings = PlanSettings().with_file_limits(points.limits)
    local = plan_points(points, ROBOT, settings)
    with bus.open_session(endpoint) as s:
        remote = submit_points(s, points, settings, ROBOT.name)
    assert [seg.kind for seg in remote.task.segments].count("ptp") == 2
    for name in ("pos", "vel", "acc", "jerk", "q45", "dddq45"):
        assert np.array_equal(getattr(remote.task, name), getattr(local.task, name)), name
    assert np.array_equal(remote.joint.q, local.joint.q) and remote.report.to_dict() == local.report.to_dict()


ARC = "name,x,y,z,rho,arc,q4,q5\nA,0.05,0,-1.4,0,0,0,0\nB,0,0.05,-1.4,0,1,,\nC,-0.05,0,-1.4,0,0,0,0\n"


@pytest.mark.parametrize("settings", [THESIS, PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4, strict=True),
                                      PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4, path_limits=True)],
                         ids=["default", "strict", "path-limits"])
def test_an_arc_the_planner_lowers_plans_the_same_through_the_bus(stages, settings):
    """The planning loop runs in the timescaler service too: the arc whose jerk along the path
    is lowered (or, with --strict, refused; with --path-limits kept) comes back bit for bit as
    in process, with its adjustments and the limits' meaning in the report."""
    endpoint, _ = stages
    points = parse_points(ARC)
    local = plan_points(points, ROBOT, settings)
    with bus.open_session(endpoint) as s:
        remote = submit_points(s, points, settings, ROBOT.name)
    for name in ("t", "pos", "vel", "acc", "jerk"):
        assert np.array_equal(getattr(remote.task, name), getattr(local.task, name)), name
    assert remote.report.to_dict() == local.report.to_dict()
    assert remote.report.ok is (not settings.strict)
    assert bool(remote.report.adjustments) is (not settings.path_limits)
    assert remote.report.limits == ("path" if settings.path_limits else "vector")


def test_invalid_points_come_back_as_a_named_error(stages):
    endpoint, _ = stages
    points = parse_points("name,x,y,z,rho,q4,q5\nA,0,0,-1.4,0,0,0\nB,0.1,0,-1.4,0.02,0,0\n")
    with bus.open_session(endpoint) as s, pytest.raises(RemoteError) as info:
        submit_points(s, points, THESIS, ROBOT.name)
    err = info.value
    assert err.stage == "segmenter" and err.code == "point" and err.exit_code == 2
    assert err.context["point"] == "B" and "last point" in str(err)


def test_a_segment_error_names_the_stage_and_segment(stages):
    """With --strict a given v that the 2 mm line cannot reach is an error (without it the
    planner lowers it)."""
    endpoint, _ = stages
    rows = "name,x,y,z,rho,q4,q5,v\nA,0,0,-1.4,0,0,0,\nB,0.002,0,-1.4,0.001,,,0.05\nC,0.002,0.1,-1.4,0,0,0,\n"
    with bus.open_session(endpoint) as s, pytest.raises(RemoteError) as info:
        submit_points(s, parse_points(rows), PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4, strict=True),
                      ROBOT.name)
    assert info.value.stage == "timescaler" and info.value.context["segment"] == "Line A-B"


def test_a_stalled_stage_is_named(stages):
    endpoint, procs = stages
    pid = procs["timescaler"].pid
    os.kill(pid, signal.SIGSTOP)
    try:
        with bus.open_session(endpoint) as s, pytest.raises(TransportError, match="the timescaler did not answer"):
            submit_points(s, read_points(example("pick_and_place.csv")), THESIS, ROBOT.name, stage_timeout=1.5)
    finally:
        os.kill(pid, signal.SIGCONT)


def test_up_restarts_a_killed_stage_and_later_runs_succeed(spawn, tmp_path):
    endpoint = f"tcp/127.0.0.1:{bus.free_port()}"
    up = spawn.python("-m", "deltaplan", "up", "--endpoint", endpoint, "--recordings", str(tmp_path / "rec"),
                      "--only", "recorder,segmenter,timescaler,kinematics")
    up.wait_line(r"^ready$", timeout=40, stream="stdout")
    points = read_points(example("pick_and_place.csv"))
    with bus.open_session(endpoint) as s:
        first = submit_points(s, points, THESIS, ROBOT.name)
        alive = {a.service: a for a in bus.query_alive(s, ROBOT.name)}
        old = alive["kinematics"].pid
        os.kill(old, signal.SIGKILL)
        # the run in flight while the stage is down gets a named error, not silence
        with pytest.raises(TransportError, match="kinematics"):
            submit_points(s, points, THESIS, ROBOT.name, stage_timeout=0.3)
        wait_until(lambda: any(a.service == "kinematics" and a.pid != old for a in bus.query_alive(s, ROBOT.name)),
                   timeout=30, what="kinematics restarted")
        again = submit_points(s, points, THESIS, ROBOT.name)
    assert again.report.to_dict() == first.report.to_dict()
    # both good runs were recorded
    wait_until(lambda: (tmp_path / "rec" / ROBOT.name / f"{again.run}.mcap").exists(), timeout=10,
               what="recording of the second run")


def test_the_segmenter_refuses_limits_above_the_robots_with_a_named_error(stages):
    """A PlanRequest message with a_max 50 (robot: 10 m/s^2) or a point's v_max above the robot's
    (issue 17 item 4): the segmenter stage answers with an Error of code 'limit' naming the field,
    the robot file's key and value; the run goes no further."""
    endpoint, _ = stages
    points = read_points(example("pick_and_place.csv"))
    with bus.open_session(endpoint) as s:
        with pytest.raises(RemoteError) as info:
            submit_points(s, points, PlanSettings(v_max=0.05, a_max=50.0, j_max=0.4), ROBOT.name, stage_timeout=20)
        err = info.value
        assert (err.stage, err.code, err.exit_code) == ("segmenter", "limit", 2)
        assert err.message == ("segmenter: a_max 50 m/s^2 is above the robot's TCP limit 10 m/s^2 "
                               "(tcp.acceleration in rl5_1450.toml)")
        assert ((err.details["field"], err.details["robot_field"], err.details["limit"])
                == ("a_max", "tcp.acceleration", 10.0))
        fast = parse_points("name,x,y,z,q4,q5,v_max\nA,0,0,-1.40,0,0,\nB,0.1,0,-1.40,0,0,1.6\n")
        with pytest.raises(RemoteError) as info:
            submit_points(s, fast, THESIS, ROBOT.name, stage_timeout=20)
        assert info.value.code == "limit" and info.value.context["point"] == "B"
        assert "point B, field v_max: 1.6 m/s is above the robot's TCP limit 1.5 m/s" in info.value.message
