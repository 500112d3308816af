"""The gateway's memory of executed runs (services.plc_gateway.executed): persisted before the
PLC starts, read back after a restart, bounded, tolerant of a torn line, loud when unwritable."""
import os

import pytest

from services.plc_gateway.executed import Done, ExecutedRuns, ExecutedStoreError, default_path


def test_a_marked_run_is_remembered_after_a_restart(tmp_path):
    path = tmp_path / "state" / "gw.executed"
    mem = ExecutedRuns(path)
    mem.mark("run-a", Done.EXECUTED)
    mem.mark("run-b", Done.ABORTED)
    assert "run-a" in mem and mem.get("run-b")[0] == Done.ABORTED and "run-c" not in mem
    lines = path.read_text().splitlines()
    assert [l.split("\t")[:2] for l in lines] == [["run-a", "executed"], ["run-b", "aborted"]]
    again = ExecutedRuns(path)                      # a new process reading the same file
    assert again.get("run-a") == mem.get("run-a") and again.get("run-b") == mem.get("run-b")
    assert len(again) == 2 and os.stat(path).st_mode & 0o777 == 0o600


def test_the_memory_and_the_file_stay_bounded(tmp_path):
    path = tmp_path / "gw.executed"
    mem = ExecutedRuns(path, max_runs=10)
    for i in range(55):
        mem.mark(f"run-{i}", Done.EXECUTED)
        assert len(path.read_text().splitlines()) < 20     # compacted at 2 * max_runs lines
    assert len(mem) == 10 and "run-44" not in mem and all(f"run-{i}" in mem for i in range(45, 55))
    back = ExecutedRuns(path, max_runs=10)
    assert sorted(back._runs) == sorted(mem._runs)


def test_a_torn_or_foreign_line_is_skipped_not_fatal(tmp_path, caplog):
    path = tmp_path / "gw.executed"
    path.write_text("run-a\texecuted\t1700000000000000000\nrun-b\texecu")   # power cut mid-line
    mem = ExecutedRuns(path)
    assert "run-a" in mem and "run-b" not in mem
    assert "1 line of the memory of executed runs could not be read" in caplog.text


def test_an_unwritable_file_refuses_loudly(tmp_path):
    folder = tmp_path / "ro"
    folder.mkdir()
    mem = ExecutedRuns(folder / "gw.executed")
    os.chmod(folder / "gw.executed", 0o400)
    try:
        if os.access(folder / "gw.executed", os.W_OK):
            pytest.skip("running as root: permissions are not enforced")
        with pytest.raises(ExecutedStoreError, match=r"gw\.executed: cannot record that run "
                                                     r"run-a was executed"):
            mem.mark("run-a", Done.EXECUTED)
        assert "run-a" in mem                      # memory still refuses it
    finally:
        os.chmod(folder / "gw.executed", 0o600)


def test_an_unreadable_path_is_a_named_error(tmp_path):
    (tmp_path / "dir").mkdir()
    with pytest.raises(ExecutedStoreError, match="cannot read the memory of executed runs"):
        ExecutedRuns(tmp_path / "dir")


def test_default_path_is_per_user_and_robot(monkeypatch, tmp_path):
    monkeypatch.delenv("DELTAPLAN_GATEWAY_EXECUTED_FILE", raising=False)
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path))
    assert default_path("rl5-1450") == tmp_path / "deltaplan" / "plc_gateway-rl5-1450.executed"
    monkeypatch.setenv("DELTAPLAN_GATEWAY_EXECUTED_FILE", str(tmp_path / "x"))
    assert default_path("rl5-1450") == tmp_path / "x"
