"""Run ids on the command line obey the one name rule (shared.names): one line naming ``run``,
exit code 2, before any file or the bus is touched."""
import pytest

from deltaplan.cli import main

BAD = ["..", "../x", "a/b", "*", "ａ", "", "x" * 129, "r\u200bx"]


@pytest.mark.parametrize("bad", BAD, ids=repr)
def test_trace_refuses_a_bad_run_id_from_the_recordings_and_the_bus(tmp_path, capsys, bad):
    (tmp_path / "rl5-1450").mkdir()
    (tmp_path / "x.mcap").write_bytes(b"")
    for source in (["--recordings", str(tmp_path / "rl5-1450")], ["--endpoint", "tcp/127.0.0.1:9"]):
        assert main(["trace", bad, "-o", str(tmp_path / "t.csv"), *source]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: run: "), err
    assert not (tmp_path / "t.csv").exists()
