"""The registry of message types: explicit, complete, and strict on unknown schemas."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

from shared.codec import DecodeError
from shared.envelope import Message, message
from shared.messages import Abort, Trace
from shared.registry import MODULES, REGISTRY, decode, lookup, register, registered

SHARED = Path(__file__).resolve().parents[2] / "shared"
ENV = dict(robot="rl5-1450", run="20261214T012345123Z-abcdef", source="test")


def _declares_messages(path: Path) -> bool:
    """Whether a module's source applies the ``@message(...)`` decorator (read, not imported)."""
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ClassDef):
            for dec in node.decorator_list:
                if isinstance(dec, ast.Call) and isinstance(dec.func, ast.Name) and dec.func.id == "message":
                    return True
    return False


def test_every_message_module_is_listed():
    declaring = {f"shared.{p.stem}" for p in SHARED.glob("*.py") if _declares_messages(p)}
    assert declaring == {m.__name__ for m in MODULES}
    assert {"shared.messages", "shared.plan_messages"} <= declaring


def test_every_type_of_the_listed_modules_is_registered_once():
    ours = {c for c in registered() if c.__module__ in {m.__name__ for m in MODULES}}
    declared = {v for m in MODULES for v in vars(m).values()
                if isinstance(v, type) and issubclass(v, Message) and v.SCHEMA and v.__module__ == m.__name__}
    assert ours == declared and len(declared) >= 10
    assert lookup("deltaplan.Trace/1") is Trace
    assert sorted(c.SCHEMA for c in registered()) == [c.SCHEMA for c in registered()]


def test_an_unknown_schema_or_major_is_a_decode_error():
    wire = Abort(reason="x", **ENV).to_msgpack()
    assert decode(wire) == Abort(reason="x", stamp_ns=decode(wire).stamp_ns, **ENV)
    with pytest.raises(DecodeError, match="unknown message type 'Nope'"):
        lookup("deltaplan.Nope/1")
    with pytest.raises(DecodeError, match="major version 7 is not supported"):
        lookup("deltaplan.Trace/7")
    with pytest.raises(DecodeError, match="is not of the form"):
        lookup("Trace")
    with pytest.raises(DecodeError, match="expected str"):
        lookup(3)


def test_a_declared_type_decodes_only_once_registered():
    @message("TestUnregistered", 1)
    class Unregistered(Message):
        x: int
    wire = Unregistered(x=1, **ENV).to_msgpack()
    assert Unregistered.from_msgpack(wire).x == 1        # its own class decodes it
    with pytest.raises(DecodeError, match="unknown message type 'TestUnregistered'"):
        decode(wire)
    try:
        assert register(Unregistered) is Unregistered
        assert register(Unregistered) is Unregistered   # again: a no-op
        assert decode(wire).x == 1
    finally:
        REGISTRY.pop("TestUnregistered", None)


def test_from_msgpack_is_for_one_type():
    with pytest.raises(TypeError, match="shared.registry.decode"):
        Message.from_msgpack(Abort(**ENV).to_msgpack())
    with pytest.raises(DecodeError, match="expected deltaplan.Trace/1, got deltaplan.Abort/1"):
        Trace.from_msgpack(Abort(**ENV).to_msgpack())


def test_a_forged_schema_is_named_on_one_line():
    """A schema string from the wire is checked for its form before it is put in an error."""
    import msgpack
    raw = msgpack.unpackb(Abort(**ENV).to_msgpack())
    for schema in ("deltaplan.Trace/1\nforged: line", "deltaplan.Trace/1\n"):
        raw["schema"] = schema
        forged = msgpack.packb(raw)
        for call in (decode, Trace.from_msgpack):
            with pytest.raises(DecodeError, match="is not of the form") as exc:
                call(forged)
            assert "\n" not in str(exc.value)
