"""Fuzzing every msgpack decoder: every registered message type (shared.registry.registered()).

Inputs: valid messages of every type built from their field specs, and real pipeline messages
(PlanRequest, Segments, Task, Joint, Report of a planned example), then mutated in their plain
form (wrong types, missing and extra fields, wrong dtype, wrong shape, data of the wrong length,
nesting bombs, headers that claim a huge length) and in their bytes (truncated, flipped,
spliced), plus random bytes.  Properties:

* ``decode`` returns a message of a registered type or raises DecodeError (one-line message),
  within 2 s; nothing else;
* what decodes re-encodes and decodes again to an equal message;
* a pipeline message that decodes goes through its stage's adapter and handler (segmenter,
  timescaler, kinematics; joint / report readers of the client) to a result with no NaN or inf,
  or to a documented DeltaplanError;
* a header claiming 1 GiB (bin, str, array, map) in any field of any type allocates under 1 MiB
  (tracemalloc peak).
"""
from __future__ import annotations

import copy
import struct
import tracemalloc

import msgpack
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from shared import schema as S
from shared.codec import ALLOWED_DTYPES, DecodeError
from shared.config import load_robot
from shared.envelope import Message
from shared.errors import DeltaplanError, TransportError
from shared.frames import NAME as FRAME_NAME
from shared.frames import Frame
from shared.plan_files import summary
from shared.plan_messages import Joint, PlanRequest, Report, Segments, Task
from shared.points import read_points
from shared.registry import decode, registered
from shared.schema import Array
from shared.settings import AXIS_LIMITS, PlanSettings
from shared.stream_messages import StreamRequest, TaskWindow
from shared.trajectory import SegmentInfo

from services.kinematics import service as kinematics_service
from services.segmenter import service as segmenter_service
from services.timescaler import service as timescaler_service
from tests.conftest import example
from tests.fuzz._support import assert_finite, check_error, fuzz, outcome

# extreme values (1e300 coordinates) make numpy warn of overflow on their way to the refusal
pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")

TYPES = registered()
ROBOT = load_robot()
ENVELOPE = {"run": "20260101T000000000Z-fuzz01", "robot": "rl5-1450", "stamp_ns": 1, "source": "fuzz"}

# --------------------------------------------------------------------------- valid messages

PLAIN_SCALARS = st.one_of(st.none(), st.booleans(), st.integers(-2**63, 2**64 - 1),
                          st.floats(allow_nan=False, allow_infinity=False), st.text(max_size=8),
                          st.binary(max_size=8))
PLAIN = st.recursive(PLAIN_SCALARS, lambda inner: st.lists(inner, max_size=3)
                     | st.dictionaries(st.text(max_size=6), inner, max_size=3), max_leaves=6)
FLOATS = st.floats(-1e6, 1e6, allow_nan=False)


def _array_map(dtype: str, shape: tuple[int, ...], draw) -> dict:
    """A valid wire array: values from one drawn seed (one draw per array keeps generation fast)."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    n = int(np.prod(shape))
    if dtype == "|b1":
        values = rng.integers(0, 2, n).astype(bool)
    elif dtype == "<f8":
        values = rng.uniform(-1e3, 1e3, n) * draw(st.sampled_from([1.0, 1e-300, 1e300, 0.0]))
    else:
        info = np.iinfo(np.dtype(dtype))
        values = rng.integers(int(info.min), int(info.max), n, endpoint=True, dtype=np.dtype(dtype))
    return {"dtype": dtype, "shape": list(shape), "data": np.asarray(values, dtype=np.dtype(dtype)).tobytes()}


def _wire(spec: S.Spec, draw, dims: dict, depth: int = 0):
    """A valid wire (plain) value of one field spec."""
    if isinstance(spec, S._Str):
        return draw(st.text(max_size=8))
    if isinstance(spec, S._Bytes):
        return draw(st.binary(max_size=8))
    if isinstance(spec, S._Bool):
        return draw(st.booleans())
    if isinstance(spec, S._Int):
        return draw(st.integers(-2**63, 2**63 - 1))
    if isinstance(spec, S._Float):
        return draw(FLOATS)
    if isinstance(spec, S._PlainList):
        return draw(st.lists(PLAIN, max_size=3))
    if isinstance(spec, S._PlainDict):
        return draw(st.dictionaries(st.text(max_size=6), PLAIN, max_size=3))
    if isinstance(spec, S._List):
        return [_wire(spec.item, draw, dims, depth + 1) for _ in range(draw(st.integers(0, 2 if depth else 3)))]
    if isinstance(spec, S._Dict):
        return {draw(st.text(max_size=4)): _wire(spec.value, draw, dims, depth + 1)
                for _ in range(draw(st.integers(0, 2)))}
    if isinstance(spec, S._Optional):
        return None if draw(st.booleans()) else _wire(spec.inner, draw, dims, depth)
    if isinstance(spec, S._Literal):
        return draw(st.sampled_from(spec.values))
    if isinstance(spec, S._Enum):
        return draw(st.sampled_from([m.value for m in spec.cls]))
    if isinstance(spec, Array):
        shape = []
        for s in spec.shape:
            if isinstance(s, int):
                shape.append(s)
            elif isinstance(s, str):
                shape.append(dims.setdefault(s, draw(st.integers(0, 4))))
            else:
                shape.append(draw(st.integers(0, 4)))
        return _array_map(spec.dtype, tuple(shape), draw)
    if isinstance(spec, S._Nested):
        return _body(spec.cls, draw, depth + 1)
    if isinstance(spec, S._Tagged):
        tag = draw(st.sampled_from(list(spec.classes)))  # the tag is always sent
        return {**_body(spec.classes[tag], draw, depth + 1), spec.tag: tag}
    raise AssertionError(f"no strategy for {spec!r}")  # a new Spec kind: teach this test


#: fields whose record has a rule of its own beyond the type (PlanSettings: a positive limit)
POSITIVE = {(PlanSettings, name) for name in ("v_max", "a_max", "j_max", "cycle")}
#: names a record refuses at construction unless they follow a rule (a frame's: shared.frames.NAME)
NAMED = {(Frame, "name"): st.from_regex(FRAME_NAME, fullmatch=True).filter(lambda n: len(n) <= 64)}
#: fields drawn within a range of their own (a stream request's window length, 0.01 .. 5 s)
RANGED = {(StreamRequest, "window_s"): st.floats(0.01, 5.0)}


def _body(cls, draw, depth: int = 0) -> dict:
    dims: dict = {}
    out = {}
    for name, spec in cls._specs.items():
        if name in cls._required or draw(st.booleans()):
            if (cls, name) in POSITIVE:
                out[name] = draw(st.none() | st.floats(1e-6, 1e6))
                continue
            if (cls, name) in NAMED:
                out[name] = draw(NAMED[cls, name])
                continue
            if (cls, name) in RANGED:
                out[name] = draw(RANGED[cls, name])
                continue
            out[name] = _wire(spec, draw, dims, depth)
    return out


#: fields a construction check wants non-negative (positive where 0 is refused too), anywhere
NON_NEGATIVE = {"index": 0, "segment_index": 0, "sample": 0, "samples": 0, "violation_count": 0, "duration": 0,
                "cycle": 1, "time_optimal_bound": 1, "bound_ratio": 1, "ahead": 0, "capacity": 0, "low_water": 0}


def _keep_rules(cls, body: dict, draw) -> dict:
    """The drawn body made to obey the cross-field construction checks of its type (non-negative
    indices and times, a Task's segment indices within its segment table)."""
    def fix(node):
        if isinstance(node, list):
            return [fix(v) for v in node]
        if not isinstance(node, dict) or "dtype" in node:
            return node
        out = {}
        for k, v in node.items():
            if k == "peaks" and isinstance(v, dict):    # a Peak's fields are magnitudes, limits and times
                v = {q: {f: abs(x) for f, x in peak.items()} for q, peak in v.items()}
            if k in AXIS_LIMITS and isinstance(v, list):     # one positive limit or null per axis
                v = ([x if x is None else abs(x) or 1.0 for x in v if x is None or isinstance(x, float)]
                     + [None] * 5)[:5]
            if k in NON_NEGATIVE and isinstance(v, (int, float)) and not isinstance(v, bool):
                v = abs(v) if abs(v) > 0 or not NON_NEGATIVE[k] else type(v)(1)
            out[k] = fix(v)
        return out
    body = fix(body)
    # a Task, alone or in a window: its segment indices within its segment table
    for task in ([body] if cls is Task else [body["task"]] if cls is TaskWindow and "task" in body else []):
        if "segment" in task:
            n = task["segment"]["shape"][0]
            task["segment"] = {"dtype": "<i8", "shape": [n], "data": bytes(8 * n)}   # all in segment 0
            if n and not task["segments"]:
                task["segments"] = [fix(_body(SegmentInfo, draw, 1))]
    return body


@st.composite
def valid_plain(draw, cls):
    return {"schema": cls.SCHEMA, **ENVELOPE, "stamp_ns": draw(st.integers(0, 2**64 - 1)),
            **_keep_rules(cls, _body(cls, draw), draw)}


def _seeds() -> list[Message]:
    """Real pipeline messages: a short planned example at a 10 ms cycle (a few hundred samples)."""
    points = read_points(example("arc_and_wrist.csv"))
    req = PlanRequest.of(points, PlanSettings(cycle=0.01))
    seg = segmenter_service.handle(req, ROBOT)
    task = timescaler_service.handle(seg, ROBOT)
    joint, report = kinematics_service.handle(task, ROBOT)
    return [m.with_envelope(**dict(ENVELOPE.items())) for m in (req, seg, task, joint, report)]


SEEDS = _seeds()
SEED_PLAIN = [msgpack.unpackb(m.to_msgpack(), raw=False) for m in SEEDS]

# --------------------------------------------------------------------------- mutations

MARK = b"\x00deltaplan-fuzz-splice\x00"   # packed as bin, then replaced by raw bytes


def _huge_headers():
    return [b"\xc6" + struct.pack(">I", 1 << 30), b"\xdb" + struct.pack(">I", 1 << 30),
            b"\xdd" + struct.pack(">I", 1 << 30), b"\xdf" + struct.pack(">I", 1 << 30),
            b"\xc6\xff\xff\xff\xff", b"\xdd\xff\xff\xff\xff", b"\xdf\xff\xff\xff\xff",
            b"\xc9\x7f\xff\xff\xff\x01", b"\xd8\x01" + b"\x00" * 16, b"\xd6\xff" + b"\x00" * 4,
            b"\xc1", b"\xc4\x10"]


RAW_SPLICES = st.one_of(
    st.sampled_from(_huge_headers()),
    st.integers(1, 5000).map(lambda n: b"\x91" * n + b"\xc0"),             # array depth bomb
    st.integers(1, 5000).map(lambda n: b"\x81\xa1a" * n + b"\xc0"),        # map depth bomb
    st.integers(1, 5000).map(lambda n: b"\x81\x81" * n),                   # map-keyed maps
    st.binary(max_size=12))

WRONG = st.one_of(PLAIN, st.sampled_from([
    float("nan"), float("inf"), -float("inf"), -0.0, 2**63, -2**63, 2**64 - 1, True, None, "", b"",
    [], {}, {"dtype": "<f8", "shape": [0], "data": b""}, {"dtype": "<f8", "shape": [1 << 40], "data": b""},
    "deltaplan.Task/1", "deltaplan.Task/2", "deltaplan.Nope/1"]).map(copy.deepcopy))  # mutated later


def _paths(node, prefix=()):
    out = [prefix]
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node[:6]):
            out += _paths(v, prefix + (i,))
    return out


def _mutate_array_map(node: dict, draw) -> None:
    key = draw(st.sampled_from(["dtype", "shape", "data", "key"]))
    if key == "dtype":
        node["dtype"] = draw(st.sampled_from(sorted(ALLOWED_DTYPES) + [">f8", "<f4", "<c16", "O", "", 8, None]))
    elif key == "shape":
        shape = list(node["shape"]) if isinstance(node["shape"], list) else []
        node["shape"] = draw(st.sampled_from([
            shape + [1], shape[:-1], [s + 1 if isinstance(s, int) else s for s in shape], [-1] + shape[1:],
            [2**62] + shape,
            [0] + shape[1:], [True] * len(shape), [1.0] * len(shape), [1] * 9, "N", None,
            shape + [2**63 - 1, 2**63 - 1]]))
    elif key == "data":
        data = bytes(node["data"]) if isinstance(node["data"], (bytes, bytearray)) else b""
        node["data"] = draw(st.sampled_from([data[:-1], data + b"\x00", data[: len(data) // 2], b"",
                                             data.decode("latin-1"), None, list(data[:4]),
                                             b"\x02" * len(data), b"\xff" * len(data)]))
    elif draw(st.booleans()):
        node["extra"] = 1
    else:
        node.pop(draw(st.sampled_from(["dtype", "shape", "data"])), None)


@st.composite
def mutated_payloads(draw, base):
    plain = draw(base)
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(plain)
        path = draw(st.sampled_from(paths))
        parent, node = None, plain
        try:
            for k in path:
                parent, node = node, node[k]
        except (KeyError, IndexError, TypeError):
            continue
        op = draw(st.sampled_from(["replace", "replace", "delete", "extra", "array", "splice"]))
        if op == "array" and isinstance(node, dict) and {"dtype", "shape", "data"} <= set(node):
            _mutate_array_map(node, draw)
        elif op == "delete" and parent is not None:
            del parent[path[-1]]
        elif op == "extra" and isinstance(node, dict):
            node[draw(st.text(max_size=6))] = draw(WRONG)
        elif op == "extra" and isinstance(node, list):
            node.append(draw(WRONG))
        elif op == "splice" and parent is not None:
            parent[path[-1]] = MARK
        elif parent is not None:
            parent[path[-1]] = draw(WRONG)
        else:
            plain = draw(WRONG)
    payload = msgpack.packb(plain, use_bin_type=True)
    marker = msgpack.packb(MARK, use_bin_type=True)
    while marker in payload:
        payload = payload.replace(marker, draw(RAW_SPLICES), 1)
    return _mutate_bytes(payload, draw)


def _mutate_bytes(payload: bytes, draw) -> bytes:
    op = draw(st.sampled_from(["none", "none", "none", "truncate", "flip", "insert", "cut", "tail"]))
    if op == "none" or not payload:
        return payload
    i = draw(st.integers(0, len(payload) - 1))
    if op == "truncate":
        return payload[:i]
    if op == "flip":
        return payload[:i] + bytes([payload[i] ^ draw(st.integers(1, 255))]) + payload[i + 1:]
    if op == "insert":
        return payload[:i] + draw(RAW_SPLICES) + payload[i:]
    if op == "cut":
        return payload[:i] + payload[i + draw(st.integers(1, 16)):]
    return payload + draw(st.binary(min_size=1, max_size=4))


# --------------------------------------------------------------------------- properties

def _stage(msg: Message):
    """The stage code a decoded pipeline message goes through."""
    if isinstance(msg, PlanRequest):
        return lambda: (msg.table(), segmenter_service.handle(msg, ROBOT))
    if isinstance(msg, Segments):
        return lambda: timescaler_service.handle(msg, ROBOT)
    if isinstance(msg, Task):
        return lambda: kinematics_service.handle(msg, ROBOT)
    if isinstance(msg, Joint):
        return lambda: msg                     # the gateway's input: its decoding is the reader
    if isinstance(msg, Report):
        return lambda: (summary(msg), msg.to_dict())   # what the client prints and writes
    return None


def _check_payload(payload: bytes) -> None:
    msg, err = outcome(lambda: decode(payload), (DecodeError,))
    if err is not None:
        check_error(err)
        return
    assert type(msg) in TYPES
    again, err = outcome(lambda: decode(msg.to_msgpack()), ())
    assert type(again) is type(msg) and again == msg
    run = _stage(msg)
    if run is not None:
        result, err = outcome(run, (DeltaplanError,), seconds=5.0)
        if err is not None:
            assert not isinstance(err, TransportError)
            check_error(err)
        else:
            assert_finite(result, type(msg).__name__)


@pytest.mark.parametrize("cls", TYPES, ids=lambda c: c.SCHEMA)
@fuzz(30)
@given(data=st.data())
def test_valid_messages_of_every_type_decode(cls, data):
    plain = data.draw(valid_plain(cls))
    msg = decode(msgpack.packb(plain, use_bin_type=True))
    assert type(msg) is cls


@pytest.mark.parametrize("cls", TYPES, ids=lambda c: c.SCHEMA)
@fuzz(150)
@given(data=st.data())
def test_mutated_messages_of_every_type_decode_or_raise_decode_error(cls, data):
    _check_payload(data.draw(mutated_payloads(valid_plain(cls))))


@pytest.mark.parametrize("seed", range(len(SEEDS)), ids=lambda i: SEEDS[i].SCHEMA)
@fuzz(200)
@given(data=st.data())
def test_mutated_pipeline_messages_decode_and_stages_raise_only_documented_errors(seed, data):
    _check_payload(data.draw(mutated_payloads(st.just(SEED_PLAIN[seed]).map(_deepcopy))))


def _deepcopy(plain):
    return msgpack.unpackb(msgpack.packb(plain, use_bin_type=True), raw=False)


@fuzz(600)
@given(st.binary(max_size=200))
def test_random_bytes_raise_only_decode_error(data):
    _check_payload(data)
    _check_payload(b"\x85\xa6schema\xb1deltaplan.Trace/1" + data)


# --------------------------------------------------------------------------- memory

def _peak(fn) -> int:
    tracemalloc.start()
    try:
        fn()
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    return peak


@pytest.mark.parametrize("header", [
    b"\xc6" + struct.pack(">I", 1 << 30), b"\xdb" + struct.pack(">I", 1 << 30),
    b"\xdd" + struct.pack(">I", 1 << 30), b"\xdf" + struct.pack(">I", 1 << 30)],
    ids=["bin", "str", "array", "map"])
@pytest.mark.parametrize("cls", TYPES, ids=lambda c: c.SCHEMA)
def test_header_claiming_a_gigabyte_allocates_nothing_in_any_field(cls, header):
    fields = ["schema", "run", "robot", "stamp_ns", "source", *cls._specs]
    marker = msgpack.packb(MARK, use_bin_type=True)
    for name in fields:
        plain = {"schema": cls.SCHEMA, **ENVELOPE, name: MARK}
        payload = msgpack.packb(plain, use_bin_type=True).replace(marker, header) + b"\x00" * 64

        def go():
            with pytest.raises(DecodeError):
                decode(payload)  # noqa: B023 - called within this iteration
        assert _peak(go) < 1 << 20, (cls.SCHEMA, name)


def test_declared_array_of_a_gigabyte_allocates_nothing():
    """A well-formed array map whose shape claims 1 GiB of <f8 (and data that does not match)."""
    for cls in TYPES:
        for name, spec in cls._specs.items():
            if not isinstance(spec, Array):
                continue
            shape = [1 << 27] + [s if isinstance(s, int) else 1 for s in spec.shape[1:]]
            fake = {"dtype": spec.dtype, "shape": shape, "data": b"\x00" * 8}
            payload = msgpack.packb({"schema": cls.SCHEMA, **ENVELOPE, name: fake}, use_bin_type=True)

            def go():
                with pytest.raises(DecodeError):
                    decode(payload)  # noqa: B023 - called within this iteration
            assert _peak(go) < 1 << 20, (cls.SCHEMA, name)


@pytest.mark.parametrize("item, max_items", [(b"\xc0", None), (b"\x90", 200_000), (b"\x80", 200_000)],
                         ids=["nils", "empty arrays", "empty maps"])
def test_many_small_values_in_a_message_are_refused_within_bounded_memory(item, max_items):
    """8 arrays of 256 Ki one-byte values in a dict field: an empty map is 1 byte on the wire and
    about 70 in memory, so the decoder counts containers and elements (Limits.max_items) and
    stops before the amplification adds up.  Peak under 32 MiB for a 2 MiB payload."""
    from shared.codec import Limits
    k = 1 << 18
    bomb = b"\x98" + (b"\xdd" + struct.pack(">I", k) + item * k) * 8
    plain = {"schema": "deltaplan.Error/1", **ENVELOPE, "stage": "s", "code": "c", "message": "m",
             "details": {"x": MARK}}
    payload = msgpack.packb(plain, use_bin_type=True).replace(msgpack.packb(MARK, use_bin_type=True), bomb)
    limits = Limits() if max_items is None else Limits(max_items=max_items)

    def go():
        with pytest.raises(DecodeError, match="arrays, maps and their elements"):
            decode(payload, limits)
    assert _peak(go) < 32 << 20
