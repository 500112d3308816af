"""The reference PLC skeleton docs/plc-reference/DeltaplanInterface.st against the interface of
shared/plc_interface.py: marked as a reference, every state with its number and a branch of the
CASE, every variable with its IEC type, every method with its arguments, the status codes of
docs/plc-interface.md, and its blocks balanced (it is not compiled here: no PLC compiler)."""
from __future__ import annotations

import re

import pytest

from shared.plc_interface import (
    INTERFACE_VERSION,
    METHODS,
    VARIABLES,
    WATCHDOG_TIMEOUT,
    PlcState,
)

from tests.conftest import REPO

ST = REPO / "docs" / "plc-reference" / "DeltaplanInterface.st"
#: OPC UA built-in type -> IEC 61131-3 elementary type (Double is binary64 = LREAL)
IEC_TYPE = {"Boolean": "BOOL", "Int32": "DINT", "UInt32": "UDINT", "Double": "LREAL", "String": "STRING"}
#: the status codes docs/plc-interface.md names (OPC 10000-6 Annex A, copied by hand)
STATUS = {"UA_GOOD": 0x00000000, "UA_BAD_INVALID_STATE": 0x80AF0000,
          "UA_BAD_INVALID_ARGUMENT": 0x80AB0000, "UA_BAD_OUT_OF_RANGE": 0x803C0000,
          "UA_BAD_DATA_LOST": 0x809D0000}


def _code(text: str) -> str:
    """The source without comments and string literals (their words are no keywords)."""
    text = re.sub(r"\(\*.*?\*\)", " ", text, flags=re.S)
    return re.sub(r"'[^']*'", "''", text)


@pytest.fixture(scope="module")
def source() -> str:
    return ST.read_text()


@pytest.fixture(scope="module")
def code(source) -> str:
    return _code(source)


def _block(code: str, start: str, end: str) -> str:
    m = re.search(rf"{start}(.*?){end}", code, re.S)
    assert m, f"no {start} ... {end}"
    return m.group(1)


def _method(code: str, name: str) -> str:
    return _block(code, rf"\bMETHOD\s+{name}\b", r"\bEND_METHOD\b")


def test_it_says_it_is_a_reference(source):
    head = source[:400]
    assert "REFERENCE ONLY" in head and "NOT PRODUCTION CODE" in head and "NOT SAFETY CODE" in head


def test_every_state_is_declared_with_its_number(code):
    enum = _block(code, r"TYPE\s+E_DeltaState\s*:", r"END_TYPE")
    declared = {n: int(v) for n, v in re.findall(r"(\w+)\s*:=\s*(\d+)", enum)}
    assert declared == {s.name: int(s) for s in PlcState}
    assert re.search(r"\)\s*DINT\s*;", enum), "State is an Int32: the enum's base type is DINT"


def test_the_case_has_one_branch_for_every_state(code):
    body = _block(code, r"\bCASE\s+eState\s+OF\b", r"\bEND_CASE\b")
    labels = []
    for line in re.findall(r"^\s*((?:E_DeltaState\.\w+\s*,\s*)*E_DeltaState\.\w+)\s*:(?!=)", body, re.M):
        labels += re.findall(r"E_DeltaState\.(\w+)", line)
    assert sorted(labels) == sorted(s.name for s in PlcState), "each state once"


def test_every_variable_is_declared_with_its_iec_type(code):
    fb = _block(code, r"FUNCTION_BLOCK\s+FB_DeltaplanInterface", r"\bMETHOD\b")
    for name, (typ, rank, _) in VARIABLES.items():
        m = re.search(rf"^\s*{name}\s*:\s*([^;:=]+?)\s*(?::=|;)", fb, re.M)
        assert m, f"{name} not declared"
        want = f"ARRAY[0..4] OF {IEC_TYPE[typ]}" if rank == 1 else IEC_TYPE[typ]
        got = re.sub(r"\s+", " ", m.group(1))
        assert got == want or (typ == "String" and got.startswith("STRING(")), f"{name}: {got}"


def test_the_defaults_are_the_interface_s(source):
    assert re.search(rf"InterfaceVersion\s*:\s*STRING\(\d+\)\s*:=\s*'{re.escape(INTERFACE_VERSION)}'", source)
    m = re.search(r"HEARTBEAT_TIMEOUT_S\s*:\s*LREAL\s*:=\s*([\d.]+)", source)
    assert m and float(m.group(1)) == WATCHDOG_TIMEOUT


def test_every_method_is_callable_with_the_interface_s_arguments(source, code):
    for name, (inputs, outputs) in METHODS.items():
        assert re.search(rf"\{{attribute 'TcRpcEnable' := '1'\}}\s*METHOD\s+{name}\s*:\s*UDINT", source), name
        body = _method(code, name)
        scalars = _vars(body, "VAR_INPUT")
        arrays = _vars(body, "VAR_IN_OUT")
        want_scalars = [(a, IEC_TYPE[t]) for a, t, r, _ in inputs if r == -1]
        want_arrays = [(a, f"ARRAY[*] OF {IEC_TYPE[t]}") for a, t, r, _ in (*inputs, *outputs) if r == 1]
        assert scalars == want_scalars, name
        assert arrays == want_arrays, name
        assert all(r == 1 for *_, r, _ in outputs), "outputs are arrays, filled through VAR_IN_OUT"


def _vars(body: str, section: str) -> list[tuple[str, str]]:
    m = re.search(rf"\b{section}\b(.*?)\bEND_VAR\b", body, re.S)
    if not m:
        return []
    return [(n, re.sub(r"\s+", " ", t).strip())
            for n, t in re.findall(r"^\s*(\w+)\s*:\s*([^;:=]+?)\s*;", m.group(1), re.M)]


def test_the_status_codes_are_opc_ua_s(code):
    from asyncua import ua
    for name, value in STATUS.items():
        m = re.search(rf"\b{name}\s*:\s*UDINT\s*:=\s*16#([0-9A-Fa-f]+)", code)
        assert m and int(m.group(1), 16) == value, name
        if value:
            ua_name = "Bad" + "".join(w.capitalize() for w in name.split("_")[2:])
            assert getattr(ua.StatusCodes, ua_name) == value, ua_name


def test_the_blocks_are_balanced(code):
    def count(word: str) -> int:
        return len(re.findall(rf"\b{word}\b", code))
    for opening, closing in (("IF", "END_IF"), ("FOR", "END_FOR"), ("CASE", "END_CASE"),
                             ("METHOD", "END_METHOD"), ("FUNCTION_BLOCK", "END_FUNCTION_BLOCK"),
                             ("TYPE", "END_TYPE")):
        assert count(opening) == count(closing), f"{opening} {count(opening)} x {closing} {count(closing)}"
    openers = sum(count(w) for w in ("VAR", "VAR_INPUT", "VAR_OUTPUT", "VAR_IN_OUT", "VAR_GLOBAL"))
    assert openers == count("END_VAR")
    assert count("THEN") == count("IF") + count("ELSIF")
    assert code.count("(") == code.count(")") and code.count("[") == code.count("]")
