"""Names at the recorder's boundary: a forged key never makes it write outside its folder
(a real router and a real recorder process), and its file paths are checked twice (the name
rule, then the resolved path kept inside the folder)."""
import os
import secrets

import pytest

from shared import bus, keys, names
from shared.messages import Status

from services.recorder.recorder import Recorder
from tests.conftest import wait_until

BAD_LEVELS = ["..", ".", "．．", "a.b", "ｒｏｂｏｔ", "r\u200bx", "x" * 129, "%2e%2e", "a b"]


def _files(top):
    return sorted(str(p.relative_to(top)) for p in top.rglob("*") if p.is_file())


def test_recorder_process_writes_nothing_outside_its_folder_for_forged_keys(spawn, router, session,
                                                                             tmp_path):
    robot = f"rec-{secrets.token_hex(3)}"
    folder = tmp_path / "outer" / "recordings"
    rec = spawn.python("-m", "services.recorder", "--recordings", str(folder), "--endpoint", router,
                       "--linger", "0.2", name="recorder")
    rec.wait_line(r"recorder: ready", timeout=15)
    assert bus.wait_matching(session, keys.progress_key(robot))
    x = keys.new_run_id()
    status = Status(state="done", robot=robot, run=x, source="forger").to_msgpack()
    forged = [f"deltaplan/../run/{x}/status",                 # <recordings>/../X.mcap
              f"deltaplan/{robot}/run/../status",
              f"deltaplan/../../run/{x}/status",
              f"deltaplan/．．/run/{x}/status",
              f"deltaplan/{robot}/run/a.b/status",
              "deltaplan/../progress",
              "deltaplan/../alive/x",
              f"deltaplan/{robot}/run/{'y' * 129}/status"]
    sent = []
    for key in forged:
        try:
            bus.put_raw(session, key, status)
            sent.append(key)
        except Exception:  # noqa: BLE001 - Zenoh itself refusing a key is fine too
            pass
    assert sent, "Zenoh refused every forged key: the test proves nothing"
    # A real run afterwards is still recorded, in its own place: the forged ones came first.
    good = keys.new_run_id()
    bus.publish(session, Status(state="done", robot=robot, run=good, source="probe"))
    target = folder / robot / f"{good}.mcap"
    wait_until(lambda: any("closed" in l and str(target) in l for l in rec.stderr), timeout=20,
               what="the real run's file closed")
    assert _files(tmp_path) == [f"outer/recordings/{robot}/{good}.mcap"], rec.stderr
    refused = [l for l in rec.stderr if "not a deltaplan key" in l]
    assert len(refused) >= len([k for k in sent if "alive" not in k]) - 1, rec.stderr
    assert rec.stop() == 0


@pytest.mark.parametrize("bad", BAD_LEVELS)
def test_recorder_refuses_forged_key_levels_in_process(tmp_path, bad):
    folder = tmp_path / "recordings"
    r = Recorder(folder, linger=0.0)
    payload = Status(state="done", robot="rl5-1450", run="r1", source="t").to_msgpack()
    for key in (f"deltaplan/{bad}/run/r1/status", f"deltaplan/rl5-1450/run/{bad}/status",
                f"deltaplan/{bad}/progress"):
        r.handle(key, payload, 1)
    r.close_all()
    assert _files(tmp_path) == [] and r.recorded == 0


@pytest.mark.parametrize("bad", BAD_LEVELS + ["", "a/../../b"])
def test_recorder_paths_refuse_bad_names_with_the_field_named(tmp_path, bad):
    r = Recorder(tmp_path / "recordings")
    with pytest.raises(names.InvalidName, match=r"^robot: "):
        r._path(bad, "r1")
    if bad:
        with pytest.raises(names.InvalidName, match=r"^run: "):
            r._path("rl5-1450", bad)


def test_recorder_paths_stay_inside_the_folder_even_through_a_symlink(tmp_path):
    folder = tmp_path / "recordings"
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    folder.mkdir()
    os.symlink(outside, folder / "rl5-1450")      # a planted link out of the folder
    r = Recorder(folder)
    with pytest.raises(names.InvalidName, match=r"^path: leads out of .*, got .*rl5-1450'$"):
        r._path("rl5-1450", "r1")
    payload = Status(state="done", robot="rl5-1450", run="r1", source="t").to_msgpack()
    with pytest.raises(names.InvalidName):
        r.handle("deltaplan/rl5-1450/run/r1/status", payload, 1)
    assert list(outside.iterdir()) == []
    path, part = r._path("other", "r2")       # a plain name is untouched
    assert path == folder / "other" / "r2.mcap" and part == 1
