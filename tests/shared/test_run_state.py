"""RunState and ErrorCode: declared once, the wire value the plain string, a forged state not
decoded, every error class's code one of the codes."""
from __future__ import annotations

import importlib
import pkgutil

import msgpack
import pytest

import shared
from shared.codec import DecodeError
from shared.errors import DeltaplanError
from shared.messages import TERMINAL_STATES, Status
from shared.registry import decode
from shared.run_state import (
    LIMIT_CODES,
    PLC_CODES,
    REFUSAL_CODES,
    RETRY_CODES,
    USER_CODES,
    ErrorCode,
    RunState,
)

import services

# the wire strings as they were before the enums (docs/messages.md, the console's app.js)
WIRE_STATES = ["idle", "uploading", "uploaded", "executing", "done", "aborted", "failed", "error"]


def _status_bytes(state: object) -> bytes:
    good = msgpack.unpackb(Status(state=RunState.DONE, run="r1", robot="rb", source="t").to_msgpack())
    good["state"] = state
    return msgpack.packb(good)


def test_the_states_are_the_wire_strings() -> None:
    assert [s.value for s in RunState] == WIRE_STATES
    assert set(TERMINAL_STATES) == {"done", "aborted", "failed", "error"}


@pytest.mark.parametrize("state", WIRE_STATES)
def test_every_state_goes_over_the_wire_as_its_plain_string(state: str) -> None:
    raw = Status(state=state, run="r1", robot="rb", source="t").to_msgpack()  # type: ignore[arg-type]  # a str, as a sender may give
    assert msgpack.unpackb(raw)["state"] == state
    assert type(msgpack.unpackb(raw)["state"]) is str
    msg = decode(raw)
    assert isinstance(msg, Status)
    assert msg.state is RunState(state)
    assert decode(_status_bytes(state)).state is RunState(state)  # type: ignore[attr-defined]


@pytest.mark.parametrize("forged", ["hacked", "DONE", "done ", "", "x" * 100_000, 3, None, True, b"done",
                                    ["done"], {"state": "done"}])
def test_a_forged_state_does_not_decode(forged: object) -> None:
    with pytest.raises(DecodeError) as info:
        decode(_status_bytes(forged))
    text = str(info.value)
    assert "state" in text and "expected one of" in text
    assert len(text) < 3000            # a 100 kB state is not echoed whole
    with pytest.raises((TypeError, DecodeError)):
        Status(state=forged)  # type: ignore[arg-type]  # the point: refused at construction too


def _error_classes() -> list[type[DeltaplanError]]:
    for pkg in (shared, services):
        for mod in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
            if mod.name.endswith("__main__"):
                continue
            importlib.import_module(mod.name)
    out: list[type[DeltaplanError]] = []
    todo: list[type[DeltaplanError]] = [DeltaplanError]
    while todo:
        cls = todo.pop()
        out.append(cls)
        todo.extend(cls.__subclasses__())
    return out


def test_every_error_class_code_is_an_error_code() -> None:
    classes = _error_classes()
    assert len(classes) > 20
    codes = {ErrorCode(c.code) for c in classes}  # ValueError names a code not declared
    assert {ErrorCode.ERROR, ErrorCode.POINT, ErrorCode.PLC_FAULT, ErrorCode.STORAGE} <= codes


def test_the_exit_code_groups_are_the_ones_the_command_line_had() -> None:
    # the sets shared/client.py and deltaplan/execution.py listed before the enums
    assert set(USER_CODES) == {"point", "segment", "input", "config", "geometry", "kinematics", "decode",
                          "too_large", "limit"}
    assert set(RETRY_CODES) == {"busy", "transport"}
    assert set(PLC_CODES) == {"plc", "plc_refused", "plc_fault", "plc_access_denied", "plc_connection_lost",
                         "plc_restarted", "transport"}
    assert set(LIMIT_CODES) == {"limits", "inconsistent", "start"}
    assert set(REFUSAL_CODES) == {"already_executed"}


def test_the_gate_codes_are_error_codes() -> None:
    from services.plc_gateway.gate import GateCode
    assert {ErrorCode(c.value) for c in GateCode} == LIMIT_CODES
