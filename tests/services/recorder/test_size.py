"""The size of a recording and what its stored form gives back (shared.codec's stored form):
a 10 s pick-and-place run is at most 3 MB; replay, trace and the run index read the arrays bit
for bit as ``deltaplan plan`` wrote them to its CSV (an independent path: the planner's own
output, repr text); a recording made before the stored form still replays."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from shared import keys
from shared.codec import unpack, wire_form
from shared.config import load_robot
from shared.csvio import read_table
from shared.mcap_io import read_recording, recorded_payload, run_info
from shared.messages import Trace
from shared.replay import replay_messages

from bench.recording import record, run_messages
from deltaplan.cli import main as cli

ROBOT = load_robot()
ROOT = Path(__file__).resolve().parents[3]
OLD = ROOT / "tests" / "data" / "recording-wire-arrays.mcap"    # made by the recorder of bdf6412
OLD_RUN = "20261225T000000000Z-01d000"


def _plan_csv(points: Path, out: Path) -> dict[str, np.ndarray]:
    """The columns of ``deltaplan plan POINTS``'s trajectory.csv."""
    assert cli(["plan", str(points), "-o", str(out)]) == 0
    table = read_table(out / "trajectory.csv")
    return {c: table.floats(c) for c in table.header}


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """Bit for bit (-0.0 is not 0.0)."""
    a, b = np.ascontiguousarray(a, dtype="<f8"), np.ascontiguousarray(b, dtype="<f8")
    return a.shape == b.shape and a.tobytes() == b.tobytes()


def _check_against_plan(joint, trace, csv: dict[str, np.ndarray]) -> None:
    assert _same(joint.t, csv["t"]) and _same(trace.t, csv["t"])
    for i in range(5):
        assert _same(joint.q[:, i], csv[f"q{i + 1}"]) and _same(joint.dq[:, i], csv[f"dq{i + 1}"])
        assert _same(trace.positions[:, i], csv[f"q{i + 1}"])
        assert _same(trace.velocities[:, i], csv[f"dq{i + 1}"])
    for i, c in enumerate("xyz"):
        assert _same(trace.tcp[:, i], csv[c])


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """The pick-and-place planned and executed (10.3 s, progress at 100 Hz), as the stack
    publishes it (bench.recording), recorded with every channel."""
    folder = tmp_path_factory.mktemp("rec")
    run_id = keys.new_run_id()
    sent = [(k, m.to_msgpack(), t) for k, m, t in
            run_messages(ROOT / "examples" / "pick_and_place.csv", ROBOT, run_id)]
    record(folder, sent, ROBOT)
    return folder, folder / ROBOT.name / f"{run_id}.mcap", run_id, sent


def test_a_recorded_10_s_run_is_at_most_3_mb(recorded):
    _folder, path, _run, sent = recorded
    duration = max(t for _k, _p, t in sent) - min(t for _k, _p, t in sent)
    assert duration > 10e9
    size = path.stat().st_size
    print(f"\n{path.name}: {size / 1e6:.2f} MB for {duration / 1e9:.1f} s")
    assert size <= 3_000_000


def test_the_long_arrays_are_stored_and_every_payload_reads_back_bit_for_bit(recorded):
    _folder, path, _run, sent = recorded
    stored = 0
    with open(path, "rb") as f:
        for _s, channel, m in make_reader(f).iter_messages(log_time_order=False):
            if channel.message_encoding == "msgpack" and wire_form(m.data) != m.data:
                stored += 1
    assert stored == 3                              # the Task, the Joint and the Trace
    assert [(m.topic, m.data) for m in read_recording(path).raw()] == [(k, p) for k, p, _t in sent]


def test_replay_and_trace_give_the_plans_arrays_bit_for_bit(recorded, tmp_path):
    folder, path, run_id, _sent = recorded
    csv = _plan_csv(ROOT / "examples" / "pick_and_place.csv", tmp_path / "plan")
    got = {o.kind: o.msg for o in replay_messages(path)}
    _check_against_plan(got["joint"], got["trace"], csv)
    # deltaplan trace, from the recording
    assert cli(["trace", run_id, "--recordings", str(folder), "-o", str(tmp_path / "trace.csv")]) == 0
    table = read_table(tmp_path / "trace.csv")
    for c in ["t"] + [f"q{i}" for i in range(1, 6)] + [f"dq{i}" for i in range(1, 6)] + ["x", "y", "z"]:
        assert _same(table.floats(c), csv[c]), c
    assert run_info(path).result == "done"


def test_a_recording_made_before_the_stored_form_still_replays(tmp_path):
    """tests/data/recording-wire-arrays.mcap: the Adept cycle (progress at 20 Hz) recorded by
    the recorder before this change, its raw payloads the wire bytes themselves."""
    with open(OLD, "rb") as f:
        raw = [m.data for _s, c, m in make_reader(f).iter_messages() if c.message_encoding == "msgpack"]
    assert raw and all(recorded_payload(d) == d for d in raw)
    for d in raw:
        unpack(d)                            # plain wire msgpack: the bus's strict decode takes it
    got = {o.kind: o.msg for o in replay_messages(OLD)}
    assert {"joint", "report", "status", "trace", "progress"} <= set(got)
    assert isinstance(got["trace"], Trace)
    _check_against_plan(got["joint"], got["trace"],
                        _plan_csv(ROOT / "examples" / "adept_cycle.csv", tmp_path / "plan"))
    info = run_info(OLD)
    assert (info.run, info.result, info.complete) == (OLD_RUN, "done", True)
    assert cli(["trace", str(OLD), "-o", str(tmp_path / "trace.csv")]) == 0
    assert _same(read_table(tmp_path / "trace.csv").floats("q2"), got["trace"].positions[:, 1])
