"""shared.client: what a stage's Error becomes for the command line."""
import pytest

from shared.client import RemoteError, expect
from shared.errors import TransportError
from shared.messages import Error, Status
from shared.plan_messages import Task


@pytest.mark.parametrize("code, exit_code", [
    ("point", 2), ("segment", 2), ("kinematics", 2), ("decode", 2),   # the input is at fault
    ("too_large", 2),
    ("busy", 4), ("transport", 4),                                    # try again later
    ("internal", 1),                                                  # our fault
])
def test_remote_error_exit_codes(code, exit_code):
    err = RemoteError(Error(stage="segmenter", code=code, message="m", point="B"))
    assert (err.exit_code, err.code, err.stage) == (exit_code, code, "segmenter")
    assert str(err).startswith("segmenter: m")


@pytest.mark.parametrize("code, exit_code", [
    ("limits", 3),                                                     # the plan breaks a limit
    ("plc_fault", 4), ("plc_refused", 4), ("plc_connection_lost", 4),  # the PLC side
    ("plc_restarted", 4), ("transport", 4),
    ("not_loaded", 1),                                                 # a wrong command order
])
def test_execution_error_exit_codes(code, exit_code):
    from deltaplan.execution import ExecutionError
    err = ExecutionError("execute failed: m", code=code)
    assert (err.exit_code, err.code) == (exit_code, code)


def test_an_answer_of_another_type_is_a_transport_error_naming_the_stage():
    status = Status(state="done", robot="r")
    assert expect(status, Status, "plc_gateway", "run-1") is status
    with pytest.raises(TransportError) as err:
        expect(status, Task, "timescaler", "run-1")
    assert err.value.exit_code == 4
    assert str(err.value).startswith(
        "the timescaler answered run run-1 with a deltaplan.Status/1, not a deltaplan.Task/2")
