import re
from dataclasses import FrozenInstanceError
from pathlib import Path
from typing import Literal

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from shared import keys
from shared import schema as S
from shared.codec import DecodeError, EncodeError
from shared.envelope import Message, message
from shared.mcap_io import RunWriter, read_recording
from shared.messages import Abort, Alive, Deviation, Error, Execute, Progress, RingFill, Status, Trace, Upload
from shared.registry import decode, register, registered
from shared.schema import Array, Payload, payload

DOCS = Path(__file__).resolve().parents[2] / "docs" / "messages.md"
ENV = dict(robot="rl5-1450", run="20261214T012345123Z-abcdef", source="test")


@payload
class _Item(Payload):
    name: str
    value: float
    tags: list[str] = ()


@register
@message("TestAll", 1)
class _All(Message):
    s: str
    i: int
    f: float
    b: bool
    raw: bytes
    opt: int | None
    items: list[_Item]
    table: dict[str, float]
    plain: dict
    seq: list
    mode: Literal["a", "b"]
    q: Array("<f8", ("N", 5))
    idx: Array("<i8", ("N",))
    mask: Array("|b1", 1)
    extra: float = 0.5


def _all(**kw):
    base = dict(s="x", i=3, f=1.0, b=True, raw=b"\x01", opt=None,
                items=[_Item(name="A", value=2.0, tags=["t"])], table={"k": 1.5},
                plain={"a": [1, "b", None]}, seq=[1, 2.5], mode="a", q=np.zeros((2, 5)),
                idx=[0, 1], mask=[True, False], **ENV)
    base.update(kw)
    return _All(**base)


def _samples():
    return [
        Error(stage="segmenter", code="point", message="point P3: too close", point="P3",
              details={"value": 0.1}, **ENV),
        Status(state="executing", detail="running", progress=0.25, stage="plc_gateway", **ENV),
        Upload(**ENV), Execute(**ENV), Abort(reason="operator", **ENV),
        Progress(index=12, t=0.012, positions=np.arange(5.0), tcp=[0.1, 0.2, -0.9], **ENV),
        Trace(t=np.arange(4.0), positions=np.ones((4, 5)), velocities=np.zeros((4, 5)),
              tcp=np.zeros((4, 3)), **ENV),
        Deviation(max=1e-4, rms=2e-5, axis_max=np.ones(5), axis_rms=np.ones(5), **ENV),
        Alive(service="recorder", version="0.1.0", pid=1, host="h", started_ns=5, **ENV),
        _all(),
        Progress(index=12, t=0.012, positions=np.arange(5.0), tcp=[0.1, 0.2, -0.9],
                 ring=RingFill(ahead=700, capacity=2000, low_water=100), **ENV),
    ]


@pytest.mark.parametrize("msg", _samples(), ids=lambda m: m.TYPE)
def test_roundtrip(msg):
    wire = msg.to_msgpack()
    back = decode(wire)
    assert type(back) is type(msg) and back == msg
    assert back.to_msgpack() == wire
    raw = msgpack.unpackb(wire)
    assert list(raw)[:5] == ["schema", "run", "robot", "stamp_ns", "source"]
    assert raw["schema"] == msg.SCHEMA == f"deltaplan.{msg.TYPE}/1"
    assert type(msg).from_msgpack(wire) == msg


_FINITE = st.floats(allow_nan=False, allow_infinity=False)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 50).flatmap(lambda n: st.tuples(
    hnp.arrays("<f8", (n,), elements=_FINITE), hnp.arrays("<f8", (n, 5), elements=_FINITE),
    hnp.arrays("<f8", (n, 5), elements=_FINITE),
    hnp.arrays("<f8", (n, 3)))))  # tcp: NaN rows mean "no FK solution" (any float allowed)
def test_trace_roundtrip_hypothesis(arrays):
    t, p, v, tcp = arrays
    msg = Trace(t=t, positions=p, velocities=v, tcp=tcp, **ENV)
    assert decode(msg.to_msgpack()) == msg


def test_messages_are_frozen_and_keyword_only():
    msg = _samples()[0]
    with pytest.raises(FrozenInstanceError):
        msg.code = "x"
    with pytest.raises(TypeError):
        Error("segmenter", "c", "m")


def test_construction_checks_name_the_field():
    with pytest.raises(TypeError, match=r"_All.i: expected int, got bool"):
        _all(i=True)
    with pytest.raises(TypeError, match=r"_All.q.shape: expected \(N, 5\), got \(2, 4\)"):
        _all(q=np.zeros((2, 4)))
    with pytest.raises(TypeError, match=r"_All.idx.shape: N=3 but q has N=2"):
        _all(idx=[0, 1, 2])
    with pytest.raises(TypeError, match=r"_All.idx: cannot convert float64 to <i8"):
        _all(idx=[0.5, 1.0])
    with pytest.raises(TypeError, match=r"_All.mode: expected one of \['a', 'b'\]"):
        _all(mode="c")
    with pytest.raises(TypeError, match=r"_All.items\[0\]: expected _Item"):
        _all(items=[{"name": "A"}])
    with pytest.raises(TypeError, match=r"_All.plain.a: an ndarray in a plain"):
        _all(plain={"a": np.zeros(2)})
    with pytest.raises(TypeError, match=r"_Item.value: expected float, got str"):
        _Item(name="A", value="1")
    # numpy scalars and ints are normalised
    m = _all(i=np.int64(4), f=2, table={"k": np.float64(1.0)})
    assert type(m.i) is int and type(m.f) is float


def _wire(msg, **changes):
    raw = msgpack.unpackb(msg.to_msgpack())
    for k, v in changes.items():
        if v is KeyError:
            raw.pop(k)
        else:
            raw[k] = v
    return msgpack.packb(raw, use_bin_type=True)


def _arr(dtype, shape, n):
    return {"dtype": dtype, "shape": shape, "data": b"\x00" * n}


@pytest.mark.parametrize("changes, field, words", [
    ({"schema": "deltaplan.Nope/1"}, "schema", "unknown message type 'Nope'"),
    ({"schema": "deltaplan.TestAll/2"}, "schema", "major version 2 is not supported (known: 1)"),
    ({"schema": "TestAll"}, "schema", "not of the form"),
    ({"schema": 5}, "schema", "expected str"),
    ({"schema": KeyError}, "schema", "missing"),
    ({"run": KeyError}, "run", "missing"),
    ({"robot": ""}, "robot", "not a valid robot name"),
    ({"robot": "a/b"}, "robot", "not a valid robot name"),
    ({"run": "x*"}, "run", "not a valid run id"),
    ({"stamp_ns": 1.5}, "stamp_ns", "non-negative int"),
    ({"source": None}, "source", "expected str, got nil"),
    ({"i": KeyError}, "i", "missing"),
    ({"i": 1.0}, "i", "expected int, got float"),
    ({"i": True}, "i", "expected int, got bool"),
    ({"f": "1"}, "f", "expected float, got str"),
    ({"b": 1}, "b", "expected bool, got int"),
    ({"opt": "x"}, "opt", "expected int, got str"),
    ({"items": [{"name": "A"}]}, "items[0].value", "missing"),
    ({"items": [{"name": 1, "value": 1.0}]}, "items[0].name", "expected str"),
    ({"items": [{"name": "A", "value": 1.0, "tags": [3]}]}, "items[0].tags[0]", "expected str"),
    ({"table": {"k": "v"}}, "table.k", "expected float"),
    ({"mode": "z"}, "mode", "expected one of"),
    ({"q": _arr("<f8", [2, 4], 64)}, "q.shape", "expected (N, 5), got (2, 4)"),
    ({"q": _arr("<i8", [2, 5], 80)}, "q.dtype", "expected <f8, got <i8"),
    ({"q": _arr("<f8", [2, 5], 79)}, "q.data", "need 80 bytes"),
    ({"idx": _arr("<i8", [3], 24)}, "idx.shape", "N=3 but q has N=2"),
    ({"q": [0.0] * 10}, "q", "expected an array map"),
])
def test_strict_decoding_names_the_field(changes, field, words):
    with pytest.raises(DecodeError) as info:
        decode(_wire(_all(), **changes))
    assert info.value.field == field, str(info.value)
    assert words in str(info.value)


def test_optional_fields_may_be_missing_and_unknown_fields_are_ignored():
    sent = _all(extra=2.0)
    back = decode(_wire(sent, extra=KeyError, future_field=[1, 2]))
    assert back.extra == 0.5 and back == _all(extra=0.5, stamp_ns=sent.stamp_ns)


def _f8(values):
    a = np.asarray(values, dtype="<f8")
    return {"dtype": "<f8", "shape": list(a.shape), "data": a.tobytes()}


def test_a_progress_from_before_the_ring_decodes_as_a_batch_run(tmp_path):
    """A Progress/1 as the gateway sent it before ``ring`` (written by hand here, not by the
    class), on the wire and in a recording: it decodes, with no ring and nothing streamed."""
    old = {"schema": "deltaplan.Progress/1", "run": ENV["run"], "robot": ENV["robot"],
           "stamp_ns": 5, "source": "plc_gateway", "index": 7, "t": 0.007,
           "positions": _f8([0.1, 0.2, 0.3, 0.4, 0.5]), "tcp": _f8([0.0, 0.1, -0.9])}
    wire = msgpack.packb(old, use_bin_type=True)
    back = decode(wire)
    assert isinstance(back, Progress) and back.ring is None and back.streamed is None
    assert (back.index, back.t) == (7, 0.007) and back.positions.tolist() == [0.1, 0.2, 0.3, 0.4, 0.5]
    w = RunWriter(tmp_path / "old.mcap", robot=ENV["robot"], run=ENV["run"])
    w.write_raw(keys.kind_key(ENV["robot"], ENV["run"], "progress"), wire, 1_000_000_000, "")
    w.close("test")
    assert list(read_recording(tmp_path / "old.mcap").decoded("progress")) == [back]


def test_a_streamed_progress_carries_the_ring_and_counts_what_was_streamed():
    ring = RingFill(ahead=250, capacity=2000, low_water=100)
    msg = Progress(index=1000, t=1.0, positions=np.zeros(5), tcp=np.zeros(3), ring=ring, **ENV)
    raw = msgpack.unpackb(msg.to_msgpack())
    assert raw["ring"] == {"ahead": 250, "capacity": 2000, "low_water": 100}
    assert msg.streamed == 1251                # samples 0..1000 commanded and 250 after it
    for name in ("ahead", "capacity", "low_water"):
        bad = dict(raw["ring"], **{name: -1})
        with pytest.raises(DecodeError) as info:
            decode(_wire(msg, ring=bad))
        assert f"RingFill.{name}: -1 samples is negative" in str(info.value)
    with pytest.raises(DecodeError) as info:
        decode(_wire(msg, ring={"ahead": 1, "capacity": 2000}))
    assert info.value.field == "ring.low_water" and "missing" in str(info.value)


def test_not_a_map_and_wrong_type_for_class():
    with pytest.raises(DecodeError, match="must be a msgpack map"):
        decode(msgpack.packb([1, 2]))
    with pytest.raises(DecodeError, match="schema: expected deltaplan.Trace/1, got deltaplan.Abort/1"):
        Trace.from_msgpack(Abort(**ENV).to_msgpack())


def test_encode_needs_a_robot_and_with_envelope_fills_it():
    bare = Abort(reason="x")
    with pytest.raises(EncodeError, match="robot"):
        bare.to_msgpack()
    full = bare.with_envelope(run="r1", robot="rb", source="s")
    assert (full.run, full.robot, full.source) == ("r1", "rb", "s")
    kept = full.with_envelope(run="r2", robot="other", only_missing=True)
    assert (kept.run, kept.robot) == ("r1", "rb")


def test_declaration_errors():
    with pytest.raises(TypeError, match="clash with the envelope"):
        @message("TestClash", 1)
        class _Clash(Message):
            run: int
    with pytest.raises(TypeError, match="unsupported field type"):
        @message("TestBad", 1)
        class _Bad(Message):
            x: set
    with pytest.raises(ValueError, match="already registered"):
        @register
        @message("Trace", 1)
        class Trace2(Message):
            x: int
    with pytest.raises(TypeError, match="not a @message class"):
        register(Message)
    with pytest.raises(ValueError, match="dtype"):
        Array("<f4", 1)


def test_summary_shows_arrays_as_dtype_and_shape():
    s = _samples()[6].summary()
    assert "positions=<f8(4,5)" in s and "t=<f8(4)" in s and f"run={ENV['run']}" in s


# ---------------------------------------------------------------- docs/messages.md in step

def _ours():
    return [c for c in registered() if c.__module__.startswith(("shared.", "services."))]


def test_docs_list_every_registered_message_and_field():
    text = DOCS.read_text()
    sections = re.split(r"(?m)^#+ ", text)
    ours = _ours()
    assert {"deltaplan.Error/1", "deltaplan.Trace/1", "deltaplan.Alive/1"} <= {c.SCHEMA for c in ours}
    for cls in ours:
        body = [s for s in sections if s.strip() and f"`{cls.SCHEMA}`" in s.splitlines()[0]]
        assert body, f"docs/messages.md has no section headed with `{cls.SCHEMA}`"
        for name in cls._specs:
            assert re.search(rf"`{re.escape(name)}`", body[0]), \
                f"docs/messages.md: {cls.SCHEMA} does not describe field `{name}`"
    payloads = {spec.cls for c in ours for spec in _nested(c)}
    for p in payloads:
        assert f"`{p.__name__}`" in text, f"docs/messages.md does not describe record {p.__name__}"


def _nested(cls):
    out = []

    def walk(spec):
        if isinstance(spec, S._Nested):
            out.append(spec)
            for s in spec.cls._specs.values():
                walk(s)
        for attr in ("inner", "item", "value"):
            if isinstance(getattr(spec, attr, None), S.Spec):
                walk(getattr(spec, attr))
    for s in cls._specs.values():
        walk(s)
    return out
