"""NaN and infinities in messages: refused by default, at decoding, construction and encoding,
with a NonFiniteError naming the message type, the field and the first offending index; let
through only where a field documents what they mean (Trace.tcp, Progress.tcp, Error.details).

The hypothesis tests build a valid message of every registered type from its field specs, put
NaN / +inf / -inf at random places of one float slot (a float field, elements of a float array,
a float inside a plain dict / list field or a nested record) and check the error."""
from __future__ import annotations

import dataclasses
import math

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared import schema as S
from shared.codec import DecodeError, NonFiniteError, first_nonfinite
from shared.config import AXES
from shared.messages import Deviation, Error, Progress, Trace
from shared.plan_messages import PlanRequest
from shared.points import Point
from shared.registry import decode, registered
from shared.schema import Array
from shared.settings import AXIS_LIMITS, PlanSettings

# deltaplan's own types: other tests register toy types of their own (tests/shared/toy_stage.py,
# the recorder's TestBadView), and which of them are registered depends on the test order
TYPES = [c for c in registered() if c.__module__.startswith(("shared.", "services.", "deltaplan."))]
ENV = {"run": "20261214T000000000Z-nonfin", "robot": "rl5-1450", "stamp_ns": 1, "source": "test"}
BAD = st.sampled_from([math.nan, math.inf, -math.inf, -math.nan])
FIN = st.floats(-1e6, 1e6, allow_nan=False)
#: float fields a construction check wants positive or non-negative (drawn positive; the
#: settings' limits, refused at 0, and a Peak's fields among them)
POSITIVE = {"cycle", "duration", "time_optimal_bound", "bound_ratio", "v_max", "a_max", "j_max",
            "value", "limit", "ratio", "t", "axis_v_max", "axis_a_max", "axis_j_max"}
KEYS = st.sampled_from(["a", "b", "c"])
SETTINGS = settings(max_examples=60, deadline=None, derandomize=True, database=None)

# Where a non-finite value has a documented meaning: exactly these fields opt out.
OPT_OUTS = {("deltaplan.Trace/1", "tcp"), ("deltaplan.Progress/1", "tcp"),
            ("deltaplan.Error/1", "details")}


@dataclasses.dataclass
class Slot:
    """One place that holds floats: ``put(values)`` writes into the wire form."""

    field: str                       # dotted path, as the error names it
    top: str                         # the message's own field it is in
    shape: tuple[int, ...] | None    # array shape, None for a scalar
    allowed: bool                    # the field opts out
    put: object


def _plain(draw, path, top, slots, allowed, depth=0):
    """A small plain value with floats at known paths."""
    kind = draw(st.sampled_from(["float", "float", "str", "list", "dict"] if depth < 2 else ["float", "int"]))
    if kind == "float":
        box = {"v": draw(FIN)}
        slots.append(Slot(path, top, None, allowed, lambda vals, box=box: box.__setitem__("v", vals[0])))
        return box  # replaced by its value in _resolve
    if kind in ("int", "str"):
        return draw(st.integers(-5, 5)) if kind == "int" else "x"
    if kind == "list":
        return [_plain(draw, f"{path}[{i}]", top, slots, allowed, depth + 1)
                for i in range(draw(st.integers(1, 2)))]
    return {k: _plain(draw, f"{path}.{k}", top, slots, allowed, depth + 1)
            for k in draw(st.lists(KEYS, min_size=1, max_size=2, unique=True))}


def _wire(spec, draw, dims, path, top, slots, allowed, depth=0):
    allowed = allowed or spec.nonfinite is not None
    if isinstance(spec, S._Float):
        v = draw(FIN)
        name = path.rsplit(".", 1)[-1].split("[")[0]
        box = {"v": 0.25 if name == "window_s" else (abs(v) or 1.0) if name in POSITIVE else v}
        slots.append(Slot(path, top, None, allowed, lambda vals, box=box: box.__setitem__("v", vals[0])))
        return box
    if isinstance(spec, S._Str):
        return "x"
    if isinstance(spec, S._Bytes):
        return b"x"
    if isinstance(spec, S._Bool):
        return draw(st.booleans())
    if isinstance(spec, S._Int):
        return draw(st.integers(0, 9))
    if isinstance(spec, S._Literal):
        return spec.values[0]
    if isinstance(spec, S._Enum):
        return next(iter(spec.cls)).value
    if isinstance(spec, S._PlainDict):
        return {k: _plain(draw, f"{path}.{k}", top, slots, allowed, 1)
                for k in draw(st.lists(KEYS, min_size=1, max_size=2, unique=True))}
    if isinstance(spec, S._PlainList):
        return [_plain(draw, f"{path}[{i}]", top, slots, allowed, 1)
                for i in range(draw(st.integers(1, 2)))]
    if isinstance(spec, S._List):        # a session's axis limits: one per axis (their rule)
        n = len(AXES) if path.rsplit(".", 1)[-1] in AXIS_LIMITS else draw(st.integers(1, 2))
        return [_wire(spec.item, draw, dims, f"{path}[{i}]", top, slots, allowed, depth + 1)
                for i in range(n)]
    if isinstance(spec, S._Dict):
        return {k: _wire(spec.value, draw, dims, f"{path}.{k}", top, slots, allowed, depth + 1)
                for k in draw(st.lists(KEYS, min_size=1, max_size=2, unique=True))}
    if isinstance(spec, S._Optional):
        if draw(st.integers(0, 3)) == 0:
            return None
        return _wire(spec.inner, draw, dims, path, top, slots, allowed, depth)
    if isinstance(spec, Array):
        shape = tuple(s if isinstance(s, int) else dims.setdefault(s, draw(st.integers(1, 4)))
                      if isinstance(s, str) else draw(st.integers(1, 4)) for s in spec.shape)
        rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
        if spec.dtype == "<f8":
            arr = rng.uniform(-1e3, 1e3, shape)
        elif spec.dtype == "|b1":
            arr = rng.integers(0, 2, shape).astype(bool)
        else:   # a Task's segment indices: within its segment table (its construction check)
            arr = rng.integers(0, 1 if path.rsplit(".", 1)[-1] == "segment" else 100,
                               shape).astype(np.dtype(spec.dtype))
        node = {"dtype": spec.dtype, "shape": list(shape), "data": arr}
        if spec.dtype == "<f8" and arr.size:
            def put(vals, arr=arr):
                for flat, v in vals:
                    arr.reshape(-1)[flat] = v
            slots.append(Slot(path, top, shape, allowed, put))
        return node
    if isinstance(spec, S._Nested):
        return _body(spec.cls, draw, f"{path}.", top, slots, allowed, depth + 1)
    if isinstance(spec, S._Tagged):
        cls = draw(st.sampled_from(list(spec.classes.values())))
        return _body(cls, draw, f"{path}.", top, slots, allowed, depth + 1)
    raise AssertionError(f"no generator for {spec!r}: teach this test the new field type")


def _body(cls, draw, prefix, top, slots, allowed=False, depth=0):
    dims: dict = {}
    return {name: _wire(spec, draw, dims, f"{prefix}{name}", top or name, slots, allowed, depth)
            for name, spec in cls._specs.items()}


def _resolve(node):
    """The wire form: float boxes to floats, arrays to bytes."""
    if isinstance(node, dict) and set(node) == {"v"}:
        return node["v"]
    if isinstance(node, dict) and set(node) == {"dtype", "shape", "data"}:
        return {**node, "data": np.ascontiguousarray(node["data"]).tobytes()}
    if isinstance(node, dict):
        return {k: _resolve(v) for k, v in node.items()}
    if isinstance(node, list):
        return [_resolve(v) for v in node]
    return node


@st.composite
def corrupted(draw, cls):
    """(payload of a message with non-finite values in one slot, that slot, the values, the
    expected first index) or (a valid payload, None, ...) for a type without float slots."""
    slots: list[Slot] = []
    body = _body(cls, draw, "", "", slots)
    if not slots:
        payload = msgpack.packb({"schema": cls.SCHEMA, **ENV, **_resolve(body)})
        return payload, None, None, None, payload
    slot = draw(st.sampled_from(slots))
    clean = msgpack.packb({"schema": cls.SCHEMA, **ENV, **_resolve(body)}, use_bin_type=True)
    if slot.shape is None:
        slot.put([draw(BAD)])
        first = None
    else:
        size = int(np.prod(slot.shape))
        flats = draw(st.lists(st.integers(0, size - 1), min_size=1, max_size=min(size, 4), unique=True))
        slot.put([(f, draw(BAD)) for f in flats])
        first = tuple(int(i) for i in np.unravel_index(min(flats), slot.shape))
        flats_count = len(flats)
    payload = msgpack.packb({"schema": cls.SCHEMA, **ENV, **_resolve(body)}, use_bin_type=True)
    return payload, slot, (flats_count if slot.shape is not None else 1), first, clean


def _float_bearing(spec) -> bool:
    if isinstance(spec, (S._Float, S._PlainDict, S._PlainList)):
        return True
    if isinstance(spec, Array):
        return spec.dtype == "<f8"
    if isinstance(spec, S._Nested):
        return any(_float_bearing(s) for s in spec.cls._specs.values())
    if isinstance(spec, S._Tagged):
        return any(_float_bearing(s) for c in spec.classes.values() for s in c._specs.values())
    return any(_float_bearing(getattr(spec, k)) for k in ("item", "value", "inner")
               if isinstance(getattr(spec, k, None), S.Spec))


def test_types_without_floats_are_the_commands_and_alive():
    assert {c.SCHEMA for c in TYPES if not any(_float_bearing(s) for s in c._specs.values())} == {
        "deltaplan.Upload/1", "deltaplan.Execute/1", "deltaplan.Abort/1", "deltaplan.Alive/1"}


def test_only_documented_fields_opt_out():
    found = {(cls.SCHEMA, name) for cls in TYPES for name, spec in cls._specs.items()
             if spec.nonfinite is not None}
    assert found == OPT_OUTS
    for cls in TYPES:
        for _name, spec in cls._specs.items():
            if spec.nonfinite is not None:
                assert len(spec.nonfinite) > 20  # says what the values mean


@pytest.mark.parametrize("cls", TYPES, ids=lambda c: c.SCHEMA)
@SETTINGS
@given(data=st.data())
def test_nonfinite_anywhere_is_refused_on_decode_naming_type_field_and_index(cls, data):
    payload, slot, count, first, clean = data.draw(corrupted(cls))
    if slot is None:  # Upload, Execute, Abort, Alive: no float anywhere (or none drawn)
        assert type(decode(payload)) is cls
        return
    if slot.allowed:
        msg = decode(payload)
        assert type(msg) is cls and (cls.SCHEMA, slot.top) in OPT_OUTS
        assert decode(msg.to_msgpack()) == msg  # and it travels on (NaN compares equal)
        return
    with pytest.raises(NonFiniteError) as info:
        decode(payload)
    err = info.value
    assert isinstance(err, DecodeError) and err.action == "decode" and err.code == "decode"
    assert err.message_type == cls.SCHEMA
    assert err.field == slot.field
    assert err.index == first
    assert err.count == count
    assert not math.isfinite(err.value)
    text = str(err)
    assert len(text.splitlines()) == 1
    where = slot.field if first is None else f"{slot.field}[{', '.join(map(str, first))}]"
    assert text.startswith(f"decode: {cls.SCHEMA} {where}: ") and "is not finite" in text
    assert err.to_dict()["field"] == slot.field


def _python_value(spec, wire):
    if isinstance(spec, Array):
        return np.frombuffer(wire["data"], dtype=spec.dtype).reshape(wire["shape"])
    return wire


@pytest.mark.parametrize("cls", [c for c in TYPES if any(_float_bearing(s) for s in c._specs.values())],
                         ids=lambda c: c.SCHEMA)
@SETTINGS
@given(data=st.data())
def test_nonfinite_is_refused_at_construction(cls, data):
    payload, slot, count, first, clean = data.draw(corrupted(cls))
    if slot is None:
        return
    spec = cls._specs[slot.top]
    if isinstance(spec, S._Nested) or any(isinstance(getattr(spec, k, None), S._Nested) for k in ("item", "value")):
        return  # records (alone, in a list or a map) are built by their own class: see test_records_name_the_field
    raw = msgpack.unpackb(payload, raw=False)
    good = decode(clean)  # the same message before the NaN went in
    kwargs = {name: getattr(good, name) for name in ("run", "robot", "source", *cls._specs)}
    kwargs[slot.top] = _python_value(spec, raw[slot.top])
    if slot.allowed:
        cls(**kwargs)
        return
    with pytest.raises(NonFiniteError) as info:
        cls(**kwargs)
    err = info.value
    assert (err.message_type, err.field, err.index, err.action) == (cls.SCHEMA, slot.field, first, "construct")
    assert isinstance(err, ValueError) and str(err).startswith(f"{cls.SCHEMA} {slot.field}")


@pytest.mark.parametrize("cls", [c for c in TYPES if any(isinstance(s, Array) and s.dtype == "<f8"
                                                          and s.nonfinite is None
                                                          for s in c._specs.values())],
                         ids=lambda c: c.SCHEMA)
@SETTINGS
@given(data=st.data())
def test_array_changed_in_place_after_construction_is_refused_on_encode(cls, data):
    slots: list[Slot] = []
    body = _resolve(_body(cls, data.draw, "", "", slots))
    msg = decode(msgpack.packb({"schema": cls.SCHEMA, **ENV, **body}, use_bin_type=True))
    names = [n for n, s in cls._specs.items() if isinstance(s, Array) and s.dtype == "<f8"
             and s.nonfinite is None]
    name = data.draw(st.sampled_from(names))
    arr = getattr(msg, name).copy()
    msg = dataclasses.replace(msg, **{name: arr})
    flat = data.draw(st.integers(0, arr.size - 1))
    arr.reshape(-1)[flat] = data.draw(BAD)   # the caller keeps a reference and writes to it
    with pytest.raises(NonFiniteError) as info:
        msg.to_msgpack()
    err = info.value
    want = tuple(int(i) for i in np.unravel_index(flat, arr.shape))
    assert (err.message_type, err.field, err.index, err.action) == (cls.SCHEMA, name, want, "encode")
    assert str(err).startswith(f"encode: {cls.SCHEMA} {name}[")


def test_examples_of_the_messages():
    e = dict(robot="rl5-1450", run="", source="t")
    with pytest.raises(NonFiniteError, match=r"^deltaplan\.Progress/1 t: nan is not finite$"):
        Progress(index=1, t=math.nan, positions=np.zeros(5), tcp=np.zeros(3), **e)
    with pytest.raises(NonFiniteError, match=r"^deltaplan\.Progress/1 positions\[3\]: inf"):
        Progress(index=1, t=0.0, positions=[0, 0, 0, math.inf, 0], tcp=np.zeros(3), **e)
    with pytest.raises(NonFiniteError, match=r"^deltaplan\.Deviation/1 max: nan"):
        Deviation(max=math.nan, rms=0.0, axis_max=np.zeros(5), axis_rms=np.zeros(5), **e)
    q = np.zeros((4, 5))
    q[2, 1] = q[3, 0] = -math.inf
    with pytest.raises(NonFiniteError, match=r"positions\[2, 1\]: -inf is not finite \(first of 2"):
        Trace(t=np.arange(4.0), positions=q, velocities=np.zeros((4, 5)), tcp=np.zeros((4, 3)), **e)
    # the documented opt-outs
    tcp = np.full((4, 3), math.nan)
    tr = Trace(t=np.arange(4.0), positions=np.zeros((4, 5)), velocities=np.zeros((4, 5)), tcp=tcp, **e)
    assert np.isnan(decode(tr.to_msgpack()).tcp).all()
    err = Error(stage="s", code="point", message="m", details={"value": math.nan, "limit": math.inf}, **e)
    assert math.isnan(decode(err.to_msgpack()).details["value"])


def test_records_name_the_field():
    e = dict(robot="rl5-1450", run="", source="t")
    with pytest.raises(NonFiniteError, match=r"^Point z: inf is not finite$"):
        Point(name="A", x=0.0, y=0.0, z=math.inf)
    req = PlanRequest(points=[Point(name="A", x=0.0, y=0.0, z=-1.4)] * 2,
                      settings=PlanSettings(), **e)
    raw = msgpack.unpackb(req.to_msgpack())
    raw["points"][1]["v"] = math.nan
    with pytest.raises(NonFiniteError) as info:
        decode(msgpack.packb(raw))
    assert str(info.value) == "decode: deltaplan.PlanRequest/1 points[1].v: nan is not finite"
    assert (info.value.message_type, info.value.field, info.value.index) == \
        ("deltaplan.PlanRequest/1", "points[1].v", None)


def test_first_nonfinite_is_vectorised_and_copies_nothing():
    a = np.zeros((1000, 5))
    assert first_nonfinite(a) is None
    a[700, 4] = math.nan
    a[900, 0] = math.inf
    index, value, count = first_nonfinite(a)
    assert index == (700, 4) and math.isnan(value) and count == 2
    ro = np.frombuffer(np.zeros(10).tobytes())  # a read-only view, as decoded
    assert first_nonfinite(ro) is None and not ro.flags.writeable
    assert first_nonfinite(np.zeros(3, dtype=np.int64)) is None
