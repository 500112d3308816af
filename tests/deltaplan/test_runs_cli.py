"""``deltaplan runs``: each run's outcome, duration and deviation, read from real MCAP files
written by the recorder (services.recorder.recorder.Recorder, in process; no bus needed), and a
replay's own file never shown as the run's outcome."""
import time

import numpy as np
import pytest

from shared import keys
from shared.config import load_robot
from shared.mcap_io import read_recording, run_info
from shared.messages import Deviation, Error, Status, Trace
from shared.points import read_points
from shared.settings import PlanSettings

from deltaplan.cli import main
from deltaplan.pipeline import plan
from services.recorder.recorder import Recorder
from tests.conftest import REPO

ROBOT = "rl5-1450"


@pytest.fixture(scope="module")
def reports():
    """The Report messages of two real plans: the pick-and-place as its limits line says (ok),
    and the arc with --strict limits it breaks (not ok; tests/deltaplan/test_plan_cli.py)."""
    robot = load_robot()
    ok = plan(read_points(REPO / "examples" / "pick_and_place.csv"), robot).report
    broken = plan(read_points(REPO / "examples" / "arc_and_wrist.csv"), robot,
                  PlanSettings(v_max=0.1, a_max=0.5, j_max=2, strict=True)).report
    assert ok.ok and not broken.ok
    return ok, broken


def _trace(n=50):
    t = np.arange(n) * 0.002
    return Trace(t=t, positions=np.zeros((n, 5)), velocities=np.zeros((n, 5)),
                 tcp=np.column_stack([np.linspace(0, 0.1, n), np.zeros(n), np.full(n, -0.9)]))


DEVIATION = Deviation(max=0.000123, rms=0.0000456, axis_max=np.full(5, 1e-4), axis_rms=np.full(5, 5e-5))


def _record(rec, run, messages, *, replay=None, step_ns=250_000_000):
    """Hand ``messages`` of ``run`` to the recorder ``step_ns`` apart (the log times)."""
    t0 = time.time_ns()
    for i, msg in enumerate(messages):
        msg = msg.with_envelope(robot=ROBOT, run=replay or run, source="test")
        key = keys.replay_key(ROBOT, replay, run, msg.KIND or "trace") if replay else \
            keys.kind_key(ROBOT, run, msg.KIND or "trace")
        rec.handle(key, msg.to_msgpack(), t0 + i * step_ns)


def _runs(capsys, root):
    assert main(["runs", "--recordings", str(root)]) == 0
    header, *rows = capsys.readouterr().out.splitlines()
    assert header.split() == ["ROBOT", "RUN", "START", "(UTC)", "MESSAGES", "DURATION", "OUTCOME",
                              "DEVIATION", "FILE"]
    return header, rows


def _cell(header, row, name):
    """The text of column ``name`` in ``row`` (columns are left-aligned under the header)."""
    names = ["ROBOT", "RUN", "START (UTC)", "MESSAGES", "DURATION", "OUTCOME", "DEVIATION", "FILE"]
    starts = [header.index(n) for n in names]
    k = names.index(name)
    end = starts[k + 1] if k + 1 < len(starts) else None
    return row[starts[k]:end].strip()


def test_runs_shows_each_runs_outcome_duration_and_deviation(tmp_path, capsys, reports):
    ok, broken = reports
    rec = Recorder(tmp_path, linger=0.0, idle=60)
    done, aborted, failed, refused, limit, planned, uploaded = (keys.new_run_id() for _ in range(7))
    _record(rec, done, [ok, Status(state="uploading"), Status(state="uploaded"),
                        Status(state="executing", progress=0.0), _trace(), DEVIATION,
                        Status(state="done", progress=1.0),
                        # a forged Execute of the finished run, refused: not its outcome
                        Error(stage="plc_gateway", code="already_executed", message="executed")])
    _record(rec, aborted, [ok, Status(state="executing"), Status(state="aborted", detail="operator")])
    _record(rec, failed, [ok, Status(state="executing"),
                          Error(stage="plc_gateway", code="plc", message="PLC fault"),
                          Status(state="failed", detail="PLC fault")])
    _record(rec, refused, [Error(stage="segmenter", code="point", message="P3 unreachable", point="P3")])
    _record(rec, limit, [broken])
    _record(rec, planned, [ok])
    _record(rec, uploaded, [ok, Status(state="uploading"), Status(state="uploaded"),
                            Status(state="idle", detail="nothing to abort")])
    rec.close_all()

    header, rows = _runs(capsys, tmp_path)
    by_run = {_cell(header, r, "RUN"): r for r in rows}
    want = {done: "done", aborted: "aborted", failed: "failed", refused: "refused (point)",
            limit: "refused (limit)", planned: "planned", uploaded: "uploaded"}
    assert {r: _cell(header, by_run[r], "OUTCOME") for r in want} == want
    assert _cell(header, by_run[done], "DEVIATION") == "0.123/0.046mm"      # max / RMS [mm]
    assert all(_cell(header, by_run[r], "DEVIATION") == "-" for r in want if r != done)
    # the duration: first to last recorded message, 8 messages 0.25 s apart
    assert _cell(header, by_run[done], "DURATION") == "1.750s"
    assert _cell(header, by_run[refused], "DURATION") == "0.000s"
    assert "report" not in {_cell(header, r, "OUTCOME") for r in rows}


def test_a_replay_is_listed_as_a_replay_never_as_the_runs_outcome(tmp_path, capsys, reports):
    ok, _ = reports
    rec = Recorder(tmp_path, linger=0.0, idle=60)
    run, replay = keys.new_run_id(), keys.new_run_id()
    _record(rec, run, [ok, Status(state="executing"), Status(state="aborted")])
    # the replay of the run shows what a finished, measured run looks like
    _record(rec, run, [Status(state="executing"), _trace(), DEVIATION, Status(state="done")],
            replay=replay)
    rec.close_all()
    own = tmp_path / ROBOT / f"{run}.replay-{replay}.mcap"
    assert own.is_file() and run_info(own).replay == replay

    header, rows = _runs(capsys, tmp_path)
    [original] = [r for r in rows if _cell(header, r, "RUN") == run]
    [replayed] = [r for r in rows if _cell(header, r, "RUN") == f"{run} (replay {replay})"]
    assert _cell(header, original, "OUTCOME") == "aborted"           # the run's, not the replay's
    assert (_cell(header, replayed, "OUTCOME"), _cell(header, replayed, "DEVIATION")) == ("replay", "-")


def test_a_file_cut_off_by_a_crash_gets_the_same_outcome_by_a_full_scan(tmp_path, capsys, reports):
    """No summary (the recorder was killed): run_info scans the records and finds the same."""
    ok, _ = reports
    run = keys.new_run_id()
    path = tmp_path / ROBOT / f"{run}.mcap"
    rec = Recorder(tmp_path, linger=0.0, idle=60)
    _record(rec, run, [ok, Status(state="executing"), _trace(), DEVIATION, Status(state="done")])
    rec.flush()                         # on the disk, but never closed (no tick): no summary
    assert not read_recording(path).complete
    header, [row] = _runs(capsys, tmp_path)
    assert _cell(header, row, "OUTCOME") == "done (truncated)"
    assert _cell(header, row, "DEVIATION") == "0.123/0.046mm"


def test_the_recordings_folder_is_the_recordings_option_the_old_word_still_works(tmp_path, capsys,
                                                                                  monkeypatch):
    (tmp_path / "a").mkdir()
    assert main(["runs", "--recordings", str(tmp_path / "a")]) == 0
    assert capsys.readouterr().out.strip() == f"no recordings in {tmp_path / 'a'}"
    assert main(["runs", str(tmp_path / "a")]) == 0                  # hidden: scripts use it
    assert capsys.readouterr().out.strip() == f"no recordings in {tmp_path / 'a'}"
    monkeypatch.setenv("DELTAPLAN_RECORDINGS", str(tmp_path / "a"))
    assert main(["runs"]) == 0
    assert capsys.readouterr().out.strip() == f"no recordings in {tmp_path / 'a'}"
    assert main(["runs", "--recordings", str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no recordings folder" in err[0] and "nope" in err[0]
    assert main(["runs", "--recordings", str(tmp_path), str(tmp_path)]) == 2
    assert capsys.readouterr().err.strip() == "error: give the recordings folder once: --recordings DIR"


def test_junk_and_forged_payloads_do_not_make_an_outcome(tmp_path, capsys, reports):
    """Bytes that are no message, a Trace with a Deviation's schema name, a truncated Status:
    skipped, one row per file and no traceback; the valid messages still decide."""
    ok, _ = reports
    rec = Recorder(tmp_path, linger=0.0, idle=60)
    run = keys.new_run_id()
    t0 = time.time_ns()
    good = [m.with_envelope(robot=ROBOT, run=run, source="t") for m in (ok, Status(state="executing"))]
    status = Status(state="done", robot=ROBOT, run=run, source="t").to_msgpack()
    for i, (kind, payload) in enumerate([
            ("report", good[0].to_msgpack()), ("status", good[1].to_msgpack()),
            ("status", b"\xff\x00junk"), ("status", status[: len(status) // 2]),
            ("trace", b"\x81\xa6schema\xb3deltaplan.Deviation/1"),          # a schema and nothing else
            ("error", b"\x80")]):
        rec.handle(keys.kind_key(ROBOT, run, kind), payload, t0 + i * 1000)
    rec.close_all()
    header, [row] = _runs(capsys, tmp_path)
    assert (_cell(header, row, "OUTCOME"), _cell(header, row, "DEVIATION")) == ("executing", "-")
