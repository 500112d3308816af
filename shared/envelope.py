"""The envelope of every message: the :class:`Message` base, the :func:`message` decorator and
the envelope's own checks.

Every message is one msgpack map::

    {"schema": "deltaplan.<Type>/<major>", "run": str, "robot": str, "stamp_ns": int,
     "source": str, <body fields in declaration order>}

Declaring a message type
------------------------
A message type is a class decorated with :func:`message`; its body fields are annotated as in
:mod:`shared.schema`::

    @message("Trace", 1, kind="trace")
    class Trace(Message):
        t: Annotated[np.ndarray, Array("<f8", ("N",))]  # symbolic dims must agree across fields
        positions: Annotated[np.ndarray, Array("<f8", ("N", 5))]
        note: str = ""                     # a default makes the field optional on the wire

:func:`message` turns the class into a frozen, keyword-only dataclass named
``deltaplan.Trace/1`` and gives it ``to_msgpack()`` / ``from_msgpack()``.  A process decodes a
type of another schema through :mod:`shared.registry`, which lists the message modules
explicitly.  Within one major version, fields may only be *added*, with a default; anything else
is a new major version; an unknown schema or major version is a
:class:`shared.codec.DecodeError`.
"""
from __future__ import annotations

import dataclasses
import re
import time
import typing
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar, Self, TypeVar, dataclass_transform

from shared.codec import (
    DEFAULT_LIMITS,
    DecodeError,
    EncodeError,
    Limits,
    MessageTooLargeError,
    pack,
    unpack,
)
from shared.keys import is_valid_name
from shared.schema import Payload, _compile, _tname

ENVELOPE = ("schema", "run", "robot", "stamp_ns", "source")
SCHEMA_RE = re.compile(r"^deltaplan\.([A-Za-z][A-Za-z0-9_]*)/([0-9]{1,6})$")


@dataclass(frozen=True, kw_only=True, eq=False)
class Message(Payload):
    """Base of every message: the envelope fields, then the body.

    ``run`` and ``robot`` may be left empty when a stage handler builds its output; the stage
    runner fills the envelope in from the input before publishing (see
    :meth:`with_envelope`).  ``stamp_ns`` is the creation time (``time.time_ns()``)."""

    SCHEMA: ClassVar[str] = ""
    TYPE: ClassVar[str] = ""
    MAJOR: ClassVar[int] = 0
    KIND: ClassVar[str | None] = None
    _UNCHECKED = ENVELOPE  # the envelope fields: checked by decode_envelope, not by a Spec

    run: str = ""
    robot: str = ""
    stamp_ns: int = field(default_factory=time.time_ns)
    source: str = ""

    def with_envelope(self, *, run: str | None = None, robot: str | None = None,
                      source: str | None = None, stamp_ns: int | None = None,
                      only_missing: bool = False) -> Self:
        """A copy with envelope fields replaced (or, with ``only_missing``, filled where empty)."""
        changes: dict[str, Any] = {}
        for name, value in (("run", run), ("robot", robot), ("source", source)):
            if value is not None and not (only_missing and getattr(self, name)):
                changes[name] = value
        if stamp_ns is not None:
            changes["stamp_ns"] = stamp_ns
        return dataclasses.replace(self, **changes) if changes else self

    def to_plain(self) -> dict[str, Any]:
        out: dict[str, Any] = {"schema": self.SCHEMA, "run": self.run, "robot": self.robot,
                               "stamp_ns": int(self.stamp_ns), "source": self.source}
        out.update(super().to_plain())
        return out

    def to_msgpack(self) -> bytes:
        """The wire bytes.  ``robot`` must be set (``EncodeError`` otherwise)."""
        if not self.robot:
            raise EncodeError("robot", f"{self.SCHEMA}: envelope robot is not set")
        for name in ("run", "robot", "source"):
            if not isinstance(getattr(self, name), str):
                raise EncodeError(name, f"must be str, got {_tname(getattr(self, name))}")
        payload = pack(self.to_plain())
        if len(payload) > DEFAULT_LIMITS.max_message_bytes:
            raise MessageTooLargeError(self.SCHEMA, len(payload), DEFAULT_LIMITS.max_message_bytes)
        return payload

    @classmethod
    def from_msgpack(cls, payload: bytes | bytearray | memoryview,
                     limits: Limits = DEFAULT_LIMITS) -> Self:
        """Decode a payload of this type (``DecodeError`` for another schema).  Any registered
        type is decoded by :func:`shared.registry.decode`."""
        if not cls.SCHEMA:
            raise TypeError("Message.from_msgpack decodes one message type: "
                            "shared.registry.decode decodes any")
        raw = unpack(payload, limits)
        env = decode_envelope(raw)
        parse_schema(env["schema"])  # a forged schema is named by its repr, on one line
        if env["schema"] != cls.SCHEMA:
            raise DecodeError("schema", f"expected {cls.SCHEMA}, got {env['schema']}")
        env.pop("schema")
        return typing.cast(Self, cls._decode_fields(raw, "", limits, extra=env))

    def summary(self) -> str:
        return f"run={self.run} source={self.source} " + super().summary()


_M = TypeVar("_M", bound="Message")


@dataclass_transform(kw_only_default=True, frozen_default=True, eq_default=False,
                     field_specifiers=(field,))
def message(type_name: str, major: int = 1, *,
            kind: str | None = None) -> Callable[[type[_M]], type[_M]]:
    """Class decorator: make a frozen keyword-only dataclass of a :class:`Message` subclass and
    name it ``deltaplan.<type_name>/<major>`` (:func:`shared.registry.register` makes it decodable
    by :func:`shared.registry.decode`).  ``kind`` is the key kind it is published
    on by default (``error`` -> ``deltaplan/<robot>/run/<run>/error``, ``progress`` ->
    ``deltaplan/<robot>/progress``); ``None`` = the stage's output kind."""
    if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", type_name):
        raise ValueError(f"bad message type name {type_name!r}")
    if isinstance(major, bool) or not isinstance(major, int) or major < 0:
        raise ValueError(f"major must be a non-negative int, got {major!r}")

    def wrap(cls: type[_M]) -> type[_M]:
        if not issubclass(cls, Message):
            raise TypeError(f"@message class {cls.__name__} must subclass Message")
        own = getattr(cls, "__annotations__", {})
        clash = [n for n in own if n in ENVELOPE]
        if clash:
            raise TypeError(f"{cls.__name__}: body fields {clash} clash with the envelope")
        cls = dataclass(frozen=True, kw_only=True, eq=False)(cls)
        cls.SCHEMA = f"deltaplan.{type_name}/{major}"
        cls.TYPE = type_name
        cls.MAJOR = major
        cls.KIND = kind
        _compile(cls)
        return cls

    return wrap


def parse_schema(schema: Any) -> tuple[str, int]:
    """The type name and major version of a schema string ``deltaplan.<Type>/<major>``
    (``DecodeError`` naming ``schema`` otherwise)."""
    if not isinstance(schema, str):
        raise DecodeError("schema", f"expected str, got {_tname(schema)}")
    m = SCHEMA_RE.fullmatch(schema)  # not match: its $ accepts a trailing newline
    if not m:
        raise DecodeError("schema", f"{schema!r} is not of the form 'deltaplan.<Type>/<major>'")
    return m.group(1), int(m.group(2))


def decode_envelope(raw: Any) -> dict[str, Any]:
    """Check the envelope of an unpacked map; return its five fields."""
    if not isinstance(raw, dict):
        raise DecodeError("", f"a message must be a msgpack map, got {_tname(raw)}")
    for name in ENVELOPE:
        if name not in raw:
            raise DecodeError(name, "missing")
    for name in ("run", "robot", "source"):
        if not isinstance(raw[name], str):
            raise DecodeError(name, f"expected str, got {_tname(raw[name])}")
    if not is_valid_name(raw["robot"]):
        raise DecodeError("robot", f"{raw['robot']!r} is not a valid robot name")
    if raw["run"] and not is_valid_name(raw["run"]):
        raise DecodeError("run", f"{raw['run']!r} is not a valid run id")
    stamp = raw["stamp_ns"]
    if isinstance(stamp, bool) or not isinstance(stamp, int) or stamp < 0:
        raise DecodeError("stamp_ns", f"expected a non-negative int, got {stamp!r}")
    return {name: raw[name] for name in ENVELOPE}


def encode(msg: Message) -> bytes:
    return msg.to_msgpack()

