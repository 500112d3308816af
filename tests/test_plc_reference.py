"""The reference PLC skeleton docs/plc-reference/DeltaplanInterface.st against the interface of
shared/plc_interface.py: marked as a reference, every state with its number and a branch of the
CASE, every variable with its IEC type, every method with its arguments, the status codes of
docs/plc-interface.md, and its blocks balanced (it is not compiled here: no PLC compiler).

The streaming mode: every StreamState with its number and entered by the code, State and
StreamState each set in one place, the ring's rules (slot, room, write index, underrun, Start),
each stream refusal's status and Fault as docs/plc-interface.md gives them and as the simulated
PLC answers, and the feed hold's and the Hermite curve's arithmetic, evaluated from the ST
source, against services/plc_sim/feed_hold.py and scipy."""
from __future__ import annotations

import re

import numpy as np
import pytest

from shared.plc_interface import (
    DEFAULT_STREAM_CAPACITY,
    DEFAULT_STREAM_STOP_TIME,
    INTERFACE_VERSION,
    METHODS,
    VARIABLES,
    WATCHDOG_TIMEOUT,
    PlcState,
    StreamState,
    crc32_of,
)

from services.plc_sim.feed_hold import hold_cycles, hold_samples, hold_setpoints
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


# --------------------------------------------------------------------------- the streaming mode

def _no_comments(text: str) -> str:
    """The source without comments (string literals kept: they name the refusals)."""
    return re.sub(r"\(\*.*?\*\)", " ", text, flags=re.S)


def test_every_stream_state_is_declared_with_its_number(code):
    enum = _block(code, r"TYPE\s+E_StreamState\s*:", r"END_TYPE")
    declared = {n: int(v) for n, v in re.findall(r"(\w+)\s*:=\s*(\d+)", enum)}
    assert declared == {s.name: int(s) for s in StreamState}
    assert re.search(r"\)\s*DINT\s*;", enum), "StreamState is an Int32: the enum's base type is DINT"


def test_the_stream_constants_are_the_simulated_plc_s(code):
    def const(name: str) -> float:
        m = re.search(rf"\b{name}\s*:\s*(?:UDINT|LREAL)\s*:=\s*([\d.]+)\s*;", code)
        assert m, name
        return float(m.group(1))
    assert const("STREAM_CAPACITY") == DEFAULT_STREAM_CAPACITY
    assert const("STREAM_STOP_TIME_S") == DEFAULT_STREAM_STOP_TIME
    # the low-water mark is what the feed hold covers, and the sample after it
    assert const("STREAM_LOW_WATER") == hold_samples(const("STREAM_STOP_TIME_S"), const("CYCLE_S")) == 251


def test_the_state_variables_change_in_one_place_each(code):
    """State only in Enter(), StreamState (and eStream) only in EnterStream()."""
    body = code[code.index("END_VAR", code.index("FUNCTION_BLOCK FB_DeltaplanInterface")):]
    for variable, setter in (("State", "Enter"), ("eState", "Enter"), ("StreamState", "EnterStream"),
                             ("eStream", "EnterStream")):
        setter_body = _method(code, rf"PRIVATE\s+{setter}")
        everywhere = len(re.findall(rf"(?<![.\w]){variable}\s*:=", body))
        assert everywhere == len(re.findall(rf"(?<![.\w]){variable}\s*:=", setter_body)) == 1, variable


def test_every_stream_state_is_entered_somewhere(code):
    """Each StreamState is set by the code (not only declared): EnterStream(E_StreamState.X),
    or X is the state a stop along the path ends in (BeginStop's HoldEnd, entered at the end
    of the hold)."""
    entered = set(re.findall(r"\bEnterStream\(\s*E_StreamState\.(\w+)\s*\)", code))
    hold_ends = set(re.findall(r"\bBeginStop\((?:[^;]*?),\s*E_StreamState\.(\w+)\s*\)\s*;", code, re.S))
    assert re.search(r"\bEnterStream\(\s*eHoldEnd\s*\)", code), "the hold's end state is entered"
    assert entered | hold_ends == {s.name for s in StreamState}
    assert {"Underrun", "Refused"} <= hold_ends, "an underrun and a refused write while running hold first"


def test_the_ring_rules(code):
    """Slot = index MOD capacity for every access; the room rule; the write index checked; the
    underrun at the low-water mark; Start in Filling on more than LowWater + 1 samples or ended."""
    assert re.search(r"RingSlot\s*:=\s*i\s+MOD\s+StreamCapacity\s*;", code)
    slots = re.findall(r"aRing(?:Pos|Vel)\[\s*([^,\]]+?)\s*,", _method(code, "StreamWrite")
                       + _method(code, r"PRIVATE\s+StreamCommand") + _method(code, "Start"))
    assert slots and all(s.startswith("RingSlot(") or s in ("s0", "s1") for s in slots), slots
    command = _method(code, r"PRIVATE\s+StreamCommand")
    assert re.search(r"s0\s*:=\s*RingSlot\(i0\)", command) and re.search(r"s1\s*:=\s*RingSlot\(i1\)", command)
    write = _method(code, "StreamWrite")
    assert re.search(r"IF\s+Index\s*<>\s*StreamWriteIndex\s+THEN", write)
    assert re.search(r"UDINT_TO_DINT\(StreamWriteIndex\s*-\s*nRead\)\s*\+\s*nCount\s*>\s*"
                     r"UDINT_TO_DINT\(StreamCapacity\)", write)
    assert re.search(r"nRead\s*:=\s*StreamReadIndex\s*;", write)
    body = code[code.rindex("END_METHOD"):]
    assert re.search(r"StreamEndIndex\s*=\s*0\s+AND\s+StreamWriteIndex\s*-\s*1\s*-\s*nK\s*<=\s*StreamLowWater",
                     body), "the underrun: no EndStream and only LowWater samples ahead of nK"
    assert re.search(r"StreamWriteIndex\s*=\s*0\s+OR\s+\(StreamEndIndex\s*=\s*0\s+AND\s+"
                     r"StreamWriteIndex\s*<=\s*StreamLowWater\s*\+\s*1\)", _method(code, "Start"))


def _calls(text: str, name: str) -> list[list[str]]:
    """The top-level arguments of every call ``name(...)`` in ``text``."""
    out = []
    for m in re.finditer(rf"\b{name}\(", text):
        depth, args, cur, quoted = 1, [], "", False
        for ch in text[m.end():]:
            if ch == "'":
                quoted = not quoted
            elif not quoted and ch == "(":
                depth += 1
            elif not quoted and ch == ")":
                depth -= 1
                if depth == 0:
                    break
            elif not quoted and ch == "," and depth == 1:
                args.append(cur.strip())
                cur = ""
                continue
            cur += ch
        out.append([*args, cur.strip()])
    return out


def _refusals(source: str, method: str) -> list[tuple[str, str, bool]]:
    """(text of the call, OPC UA status name, into Fault) of each refusal in ``method``."""
    body = _method(_no_comments(source), method)
    out = []
    for args in _calls(body, "Refuse"):
        out.append((", ".join(args[1:]), _ua_name(args[0]), {"TRUE": True, "FALSE": False}[args[-1]]))
    for args in _calls(body, "RefuseStream"):      # before Start Fault; while running hold, then Fault
        out.append((", ".join(args[1:]), _ua_name(args[0]), True))
    return out


def _ua_name(constant: str) -> str:
    return "Bad" + "".join(w.capitalize() for w in constant.split("_")[2:])


def _sim(**kw):
    from shared.config import load_robot

    from services.plc_sim.model import PlcModel, PlcParams
    return PlcModel(PlcParams.from_robot(load_robot(), servo_tau=0.0, **kw), now=0.0)


def _hold_write(m, n, index=0, offset=0.0, *, crc=None, edit=None):
    """StreamWrite of ``n`` samples at rest where the simulated axes are (+ ``offset``)."""
    p = np.tile(m.actual_positions + offset, (n, 1))
    v = np.zeros_like(p)
    if edit:
        edit(p, v)
    m.stream_write(index, p.ravel(), v.ravel(), crc32_of(p, v) if crc is None else crc, 0.0)


def _streaming(**kw):
    m = _sim(**kw)
    m.begin_stream(m.p.cycle, 0.0)
    return m


def _running():
    m = _streaming()
    _hold_write(m, 300)
    m.start(0.0)
    return m


def _full():
    m = _streaming()
    _hold_write(m, m.p.stream_capacity)
    _hold_write(m, 1, m.p.stream_capacity)


def _nan(p, v):
    p[1, 2] = np.nan


def _too_high(p, v):
    p[3, 0] = 1e9


#: method, a phrase of the ST refusal, the status and Fault docs/plc-interface.md ("Streaming
#: mode", "Rules" and "Refusals at a glance") gives it, and a call that makes the simulated PLC
#: refuse the same
STREAM_REFUSALS = [
    ("BeginStream", "the robot is moving", "BadInvalidState", False, lambda: _running().begin_stream(0.001, 0.0)),
    ("BeginStream", "cycle does not match", "BadInvalidArgument", True, lambda: _sim().begin_stream(0.002, 0.0)),
    ("StreamWrite", "no stream takes samples", "BadInvalidState", False, lambda: _hold_write(_sim(), 5)),
    ("StreamWrite", "non-zero multiple of 5", "BadInvalidArgument", True,
     lambda: _streaming().stream_write(0, [0.0] * 7, [0.0] * 7, 0, 0.0)),
    ("StreamWrite", "MaxChunkSamples", "BadInvalidArgument", True,
     lambda: _hold_write(_streaming(max_chunk_samples=10), 11)),
    ("StreamWrite", "is not the write index", "BadOutOfRange", False, lambda: _hold_write(_streaming(), 5, 3)),
    ("StreamWrite", "the ring is full", "BadOutOfRange", False, _full),
    ("StreamWrite", "not finite", "BadInvalidArgument", True, lambda: _hold_write(_streaming(), 5, edit=_nan)),
    ("StreamWrite", "CRC-32", "BadDataLost", True, lambda: _hold_write(_streaming(), 5, crc=1)),
    ("StreamWrite", "sProblem", "BadOutOfRange", True, lambda: _hold_write(_streaming(), 5, edit=_too_high)),
    ("EndStream", "no stream to end", "BadInvalidState", False, lambda: _sim().end_stream(5, 0.0)),
    ("EndStream", "FinalCount is not", "BadOutOfRange", False,
     lambda: (m := _streaming(), _hold_write(m, 10), m.end_stream(9, 0.0))),
    ("Start", "the stream holds", "BadInvalidState", False,
     lambda: (m := _streaming(), _hold_write(m, 252), m.start(0.0))),
    ("Start", "not at the first sample", "BadInvalidState", True,
     lambda: (m := _streaming(start_tolerance=0.05), _hold_write(m, 300, offset=1.0), m.start(0.0))),
]


@pytest.mark.parametrize("method,phrase,status,fault,provoke", STREAM_REFUSALS,
                         ids=[f"{r[0]}: {r[1]}" for r in STREAM_REFUSALS])
def test_a_stream_refusal_is_the_documented_one(source, method, phrase, status, fault, provoke):
    from services.plc_sim.model import PlcRefused
    found = [(s, f) for text, s, f in _refusals(source, method) if phrase in text]
    assert found == [(status, fault)], f"{method}: {phrase}: {found}"
    with pytest.raises(PlcRefused) as refused:
        provoke()
    assert (refused.value.status, refused.value.fault) == (status, fault), refused.value.message


@pytest.mark.parametrize("method", ["BeginStream", "StreamWrite", "EndStream"])
def test_every_refusal_of_a_stream_method_is_a_documented_one(source, method):
    phrases = [r[1] for r in STREAM_REFUSALS if r[0] == method]
    texts = [text for text, _, _ in _refusals(source, method)]
    assert texts and all(sum(p in t for p in phrases) == 1 for t in texts), texts


def _assignments(body: str, names: str) -> list[tuple[str, str]]:
    """(target, Python expression) of the assignments ``names := expr;`` in ``body``, in order,
    with the ST functions they use spelled in Python."""
    out = []
    for target, expr in re.findall(rf"^\s*({names})\s*:=\s*([^;]+);", body, re.M):
        expr = re.sub(r"\bMIN\(", "min(", re.sub(r"\bMAX\(", "max(", expr))
        out.append((target, re.sub(r"\bUDINT_TO_LREAL\(", "float(", expr)))
    return out


def test_the_feed_hold_is_the_simulated_plc_s(code):
    """The rate ramp and the path advance of the Stopping branch, evaluated, against
    services/plc_sim/feed_hold.py on a straight path (where the Hermite curve is exact)."""
    stream = _block(code, r"E_DeltaState\.Stopping\s*:", r"E_DeltaState\.Fault\s*:")
    steps = _assignments(stream, "fX|fRate|fDU")
    assert [t for t, _ in steps] == ["fX", "fRate", "fDU"]
    dt, c = 0.001, np.array([1.0, -2.0, 0.5, 3.0, -0.25])   # c: units per sample
    for T in (DEFAULT_STREAM_STOP_TIME, 0.025, 0.0375):        # the stream's, the watchdog's, another
        n = np.arange(1, hold_cycles(T, dt) + 3)
        k0 = 40
        _, vel, u = hold_setpoints(lambda i: (i[:, None] * c, np.tile(c / dt, (len(i), 1))),
                                   k0, n, T, dt)
        for i, step in enumerate(n):
            env = {"nStopCycle": float(step), "Cycle": dt, "fStopT": T, "min": min, "max": max,
                   "float": float}
            for target, expr in steps:
                env[target] = eval(expr, {}, env)      # noqa: S307 -- arithmetic of the ST source
            assert env["fDU"] == pytest.approx(u[i] - k0, abs=1e-9)
            assert env["fRate"] == pytest.approx(vel[i, 0] * dt / c[0], abs=1e-12)
    assert re.search(r"fU\s*:=\s*MIN\(fUStop\s*\+\s*fDU\s*,\s*UDINT_TO_LREAL\(StreamWriteIndex\s*-\s*1\)\)",
                     stream), "the path index stops at the last sample written"
    assert re.search(r"StreamCommand\(fU,\s*fRate\)", stream)


def test_between_samples_the_stream_is_the_cubic_hermite_curve(code):
    """StreamCommand's arithmetic, evaluated, against scipy's CubicHermiteSpline through two
    samples (tangents velocity * cycle per sample), and the velocity scaled by the rate."""
    from scipy.interpolate import CubicHermiteSpline
    body = _method(code, r"PRIVATE\s+StreamCommand")
    body = (body.replace("aRingPos[s0, a]", "p0").replace("aRingPos[s1, a]", "p1")
            .replace("aRingVel[s0, a]", "v0").replace("aRingVel[s1, a]", "v1"))
    steps = _assignments(body, r"w2|w3|h\d\d|d\d\d|m0|m1|SetPositions\[a\]|dpdu|SetVelocities\[a\]")
    rng = np.random.default_rng(7)
    dt = 0.001
    for _ in range(20):
        p0, p1, v0, v1 = rng.normal(size=4) * (1.0, 1.0, 500.0, 500.0)
        spline = CubicHermiteSpline([0.0, 1.0], [p0, p1], [v0 * dt, v1 * dt])
        for w in (0.0, 0.13, 0.5, 0.77, 1.0):
            rate = rng.uniform(0.0, 1.0)
            env = {"w": w, "p0": p0, "p1": p1, "v0": v0, "v1": v1, "Cycle": dt, "Rate": rate}
            for target, expr in steps:
                env[target] = eval(expr, {}, env)      # noqa: S307 -- arithmetic of the ST source
            assert env["SetPositions[a]"] == pytest.approx(float(spline(w)), abs=1e-12)
            assert env["SetVelocities[a]"] == pytest.approx(float(spline(w, 1)) * rate / dt, rel=1e-12, abs=1e-9)
