"""The Foxglove-native channels of a run's recording, read back by independent readers: the
mcap package's indexed reader and @mcap/core (node, tests/js) list the Foxglove schemas, every
message decodes against the schema the file carries (protobuf parsed from its own
FileDescriptorSet, JSON validated with jsonschema), every chunk is zstd-compressed, and the
transforms put the TCP where forward kinematics of the recorded joints puts it."""
from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
import time
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader

from shared import keys
from shared.config import load_robot
from shared.kinematics import forward
from shared.mcap_io import read_recording, recorded_payload
from shared.registry import decode
from shared.replay import replay_messages
from shared.report import CheckName, Violation
from shared.robot_model import LINKS

from bench.recording import record, run_messages
from services.recorder.recorder import Recorder

ROBOT = load_robot()
ROOT = Path(__file__).resolve().parents[3]
JS = ROOT / "tests" / "js"
FOXGLOVE = {"/tf": "foxglove.FrameTransforms", "/plan/tf": "foxglove.FrameTransforms",
            "/tcp": "foxglove.PoseInFrame", "/plan/tcp": "foxglove.PoseInFrame",
            "/plan/path": "foxglove.SceneUpdate", "/trace/path": "foxglove.SceneUpdate",
            "/workzone": "foxglove.SceneUpdate"}
JSON_SAMPLES = {"/plan/joints": "deltaplan.json.JointSample",
                "/trace/joints_sampled": "deltaplan.json.JointSample", "/progress": "deltaplan.json.Progress"}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """One planned and executed run of the Adept cycle (1.6 s, progress at 100 Hz) recorded."""
    folder = tmp_path_factory.mktemp("rec")
    run_id = keys.new_run_id()
    sent = list(run_messages(ROOT / "examples" / "adept_cycle.csv", ROBOT, run_id))
    record(folder, [(k, m.to_msgpack(), t) for k, m, t in sent], ROBOT)
    return folder / ROBOT.name / f"{run_id}.mcap", sent


@pytest.fixture(scope="module")
def decoded(run):
    return _decoded(run[0])


def _classes(schemas) -> dict[int, type]:
    out = {}
    for sid, schema in schemas.items():
        if schema.encoding == "protobuf":
            pool = descriptor_pool.DescriptorPool()
            for f in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
                pool.Add(f)
            out[sid] = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
    return out


def _decoded(path: Path) -> list[tuple[str, int, object]]:
    """(topic, log time, message) of every Foxglove / JSON message, decoded against the file's
    own schema with the mcap package's indexed reader; the raw payloads (their stored form)
    through deltaplan's codec and registry."""
    out = []
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
        classes = _classes(summary.schemas)
        for schema, channel, msg in reader.iter_messages(log_time_order=False):
            if channel.message_encoding == "protobuf":
                assert schema is not None and schema.encoding == "protobuf"
                m = classes[schema.id].FromString(msg.data)
                assert m.SerializeToString() == msg.data         # nothing unknown, nothing lost
            elif channel.message_encoding == "json":
                assert schema is not None and schema.encoding == "jsonschema"
                m = json.loads(msg.data)
                jsonschema.validate(m, json.loads(schema.data))
            else:
                assert channel.message_encoding == "msgpack"
                m = decode(recorded_payload(msg.data))     # the stored form: shared.codec.wire_form
            out.append((channel.topic, msg.log_time, m))
    return out


def test_the_recording_lists_the_foxglove_schemas_and_every_message_decodes(run, decoded):
    path, sent = run
    got = decoded
    by_topic: dict[str, int] = {}
    for topic, _t, _m in got:
        by_topic[topic] = by_topic.get(topic, 0) + 1
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    schema_of = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values() if c.schema_id}
    assert {t: schema_of[t] for t in FOXGLOVE} == FOXGLOVE
    assert {t: schema_of[t] for t in JSON_SAMPLES} == JSON_SAMPLES
    n_progress = sum(1 for k, _m, _t in sent if k.endswith("/progress"))
    assert by_topic["/tf"] == by_topic["/tcp"] == by_topic["/progress"] == n_progress
    joint = next(m for k, m, _t in sent if k.endswith("/joint"))
    assert by_topic["/plan/tf"] == by_topic["/plan/joints"] == int(np.ceil(joint.t[-1] / 0.01)) + 1
    # the raw channels are unchanged: bit-exact, one a message sent
    raw = [(m.topic, m.data) for m in read_recording(path).raw()]
    assert raw == [(k, m.to_msgpack()) for k, m, _t in sent]
    # deltaplan replay reads the raw observations only
    assert [o.kind for o in replay_messages(path)] == [
        k.rsplit("/", 1)[1] for k, _m, _t in sent if k.rsplit("/", 1)[1] in
        ("joint", "report", "status", "trace", "progress")]


def _chain(tf, frame: str, root: str) -> np.ndarray:
    """The pose of ``frame`` in ``root`` composed from one FrameTransforms message."""
    by_child = {t.child_frame_id: t for t in tf.transforms}
    out = np.eye(4)
    while frame != root:
        t = by_child[frame]
        x, y, z, w = t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w
        m = np.eye(4)
        m[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
        m[:3, 3] = t.translation.x, t.translation.y, t.translation.z
        out = m @ out
        frame = t.parent_frame_id
    return out


def test_the_transforms_put_the_tcp_where_fk_of_the_recorded_joints_does(decoded):
    got = decoded
    progress = {t: m for topic, t, m in got if topic.endswith("/progress") and not topic.startswith("/")}
    tfs = [(t, m) for topic, t, m in got if topic == "/tf"]
    assert len(tfs) == len(progress)
    for t, tf in tfs:
        assert {x.child_frame_id for x in tf.transforms} == {link.name for link in LINKS} - {"base"}
        assert all(x.timestamp.ToNanoseconds() == t for x in tf.transforms)
        q = progress[t].positions[None]
        fk = forward(q, ROBOT)
        np.testing.assert_allclose(_chain(tf, "tcp", "base")[:3, 3], fk.tcp[0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(_chain(tf, "platform", "base")[:3, 3], fk.d[0], rtol=0, atol=1e-9)
    poses = {t: m for topic, t, m in got if topic == "/tcp"}
    for t, p in poses.items():       # the gateway's TCP (its own FK) and ours agree
        np.testing.assert_allclose([p.pose.position.x, p.pose.position.y, p.pose.position.z],
                                   progress[t].tcp, rtol=0, atol=1e-9)
    # the planned motion: sample at t = log time - the Joint's receive time
    [(joint_ns, joint)] = [(t, m) for topic, t, m in got if topic.endswith("/joint")]
    plan = [(t, m) for topic, t, m in got if topic == "/plan/tf"]
    for t, tf in plan:
        k = int(np.argmin(np.abs(joint.t - (t - joint_ns) / 1e9)))
        assert abs(joint.t[k] - (t - joint_ns) / 1e9) < 1e-9
        fk = forward(joint.q[k:k + 1], ROBOT)
        np.testing.assert_allclose(_chain(tf, "plan/tcp", "base")[:3, 3], fk.tcp[0], rtol=0, atol=1e-9)
    samples = [m for topic, _t, m in got if topic == "/plan/joints"]
    assert samples[-1]["t"] == joint.t[-1] and samples[-1]["dq4"] == joint.dq[-1, 3]


def test_node_mcap_core_reads_the_same_schemas_channels_and_messages(run, decoded):
    path, _sent = run
    node = shutil.which("node")
    assert node is not None, "node (>= 20) is needed: tests/js reads recordings with @mcap/core"
    subprocess.run(["bash", str(JS / "install.sh")], check=True, timeout=300)
    out = subprocess.run([node, str(JS / "read_mcap.mjs"), str(path)], check=True, timeout=60,
                         capture_output=True, text=True)
    js = json.loads(out.stdout)
    assert js["errors"] == [] and js["compression"] == ["zstd"] and js["library"] == "deltaplan-recorder"
    names = {s["name"]: s["encoding"] for s in js["schemas"]}
    assert {names[n] for n in FOXGLOVE.values()} == {"protobuf"}
    got = decoded
    counts: dict[str, int] = {}
    for topic, _t, _m in got:
        counts[topic] = counts.get(topic, 0) + 1
    assert js["counts"] == counts
    assert js["decoded"] == {t: n for t, n in counts.items() if t.startswith("/")}
    first_tf = next(m for topic, _t, m in got if topic == "/tf")
    js_tf = js["first"]["/tf"]["transforms"]
    assert [t["child_frame_id"] for t in js_tf] == [t.child_frame_id for t in first_tf.transforms]
    for a, b in zip(js_tf, first_tf.transforms):
        assert [a["translation"][k] for k in "xyz"] == [getattr(b.translation, k) for k in "xyz"]
        assert [a["rotation"][k] for k in "xyzw"] == [getattr(b.rotation, k) for k in "xyzw"]


def test_violations_are_markers_at_the_planned_tcp_and_the_plan_is_let_go(tmp_path):
    run_id = keys.new_run_id()
    sent = list(run_messages(ROOT / "examples" / "adept_cycle.csv", ROBOT, run_id))
    task = next(m for k, m, _t in sent if k.endswith("/task"))
    report = next(m for k, m, _t in sent if k.endswith("/report"))
    v = Violation(check=CheckName.JOINT_VELOCITY, segment="S1", segment_index=0, sample=700,
                  t=0.7, axis="a2", value=3.5, limit=3.0, message="a2 velocity 3.5 > 3 rad/s")
    report = dataclasses.replace(report, ok=False, violations=[v], violation_count=1)
    rec = Recorder(tmp_path, linger=60, idle=60, model=ROBOT)
    now = time.time_ns()
    rec.handle(keys.kind_key(ROBOT.name, run_id, "task"), task.to_msgpack(), now)
    [entry] = rec.files.values()
    assert entry.scene is not None and entry.scene.plan_tcp is not None
    rec.handle(keys.kind_key(ROBOT.name, run_id, "report"), report.to_msgpack(), now + 1)
    assert entry.scene.plan_tcp is None            # held from the Task to the Report only
    rec.close_all()
    [scene] = [m for topic, _t, m in _decoded(tmp_path / ROBOT.name / f"{run_id}.mcap")
               if topic == "/violations"]
    [ent] = scene.entities
    [sphere] = ent.spheres
    np.testing.assert_array_equal([sphere.pose.position.x, sphere.pose.position.y, sphere.pose.position.z],
                                  task.pos[700])
    assert ent.texts[0].text == "joint_velocity: a2 velocity 3.5 > 3 rad/s"


def test_another_robots_runs_get_the_paths_but_no_model_channels(tmp_path):
    run_id = keys.new_run_id()
    sent = list(run_messages(ROOT / "examples" / "adept_cycle.csv", ROBOT, run_id))
    other = dataclasses.replace(ROBOT, name="other-robot")
    rec = Recorder(tmp_path, linger=60, idle=60, model=other)
    for k, m, t in sent:
        rec.handle(k, m.to_msgpack(), t)
    rec.close_all()
    topics = {m.topic for m in read_recording(tmp_path / ROBOT.name / f"{run_id}.mcap").messages}
    assert not topics & {"/tf", "/tcp", "/plan/tf", "/plan/tcp", "/workzone"}
    assert {"/plan/path", "/trace/path", "/plan/joints", "/trace/joints_sampled"} <= topics


def test_the_planned_transforms_in_blocks_are_the_same_messages(tmp_path, monkeypatch):
    from services.recorder import foxglove
    run_id = keys.new_run_id()
    joint = next(m for k, m, _t in run_messages(ROOT / "examples" / "adept_cycle.csv", ROBOT, run_id)
                 if k.endswith("/joint"))
    scene = foxglove.RunScene(ROBOT)
    whole = [(p.topic, p.log_ns, p.message.SerializeToString())
             for p in foxglove.foxglove_views(joint, "joint", 1_000, scene) if isinstance(p, foxglove.Proto)]
    monkeypatch.setattr(foxglove, "BLOCK", 7)
    blocks = [(p.topic, p.log_ns, p.message.SerializeToString())
              for p in foxglove.foxglove_views(joint, "joint", 1_000, foxglove.RunScene(ROBOT))
              if isinstance(p, foxglove.Proto)]
    assert len(whole) > 2 * 7 * 2 and blocks == whole


def test_a_runs_tool_moves_the_planned_tcp_link_to_the_tools_tcp():
    """The Task names the run's tool: the /plan/tcp poses that follow are that tool's TCP (the
    planned path), not the flange; a recorder whose config lacks the tool keeps the default."""
    from shared.points import read_points
    from shared.settings import PlanSettings
    from shared.tools import Tool

    from deltaplan.pipeline import plan
    from services.recorder import foxglove
    robot = dataclasses.replace(ROBOT, tools=(Tool("probe", (0.03, 0.0, 0.1), (0.0, 0.4, 0.0)),))
    points = read_points(ROOT / "examples" / "adept_cycle.csv")
    planned = plan(points, robot, PlanSettings(tool="probe").with_file_limits(points.limits))
    env = {"robot": robot.name, "run": keys.new_run_id()}
    task, joint = (m.with_envelope(source="test", **env) for m in (planned.task, planned.joint))

    def plan_tcp(scene):
        list(foxglove.foxglove_views(task, "task", 1_000, scene))
        poses = [p.message.pose.position for p in foxglove.foxglove_views(joint, "joint", 1_000, scene)
                 if isinstance(p, foxglove.Proto) and p.topic == "/plan/tcp"]
        return np.array([[p.x, p.y, p.z] for p in poses])

    keep = foxglove._every(joint.t, foxglove.PLAN_PERIOD)
    got = plan_tcp(foxglove.RunScene(robot))
    assert got.shape == (len(keep), 3) and np.abs(got - task.pos[keep]).max() < 1e-9
    bare = plan_tcp(foxglove.RunScene(ROBOT))                    # no [tool.probe] here: the flange
    np.testing.assert_allclose(bare, forward(joint.q[keep], ROBOT).tcp, atol=1e-12)
