"""The table of message types: every schema a process decodes, and :func:`decode` of any of them.

The message modules of the project are listed here, once (:data:`MODULES`): importing this module
imports them and registers every :class:`~shared.envelope.Message` type they declare, so that
:func:`lookup` needs no import magic.  A type declared elsewhere (a test's, a benchmark's) is
registered explicitly with :func:`register` (usable as a class decorator above ``@message``).
An unknown schema or major version is a :class:`shared.codec.DecodeError`.
"""
from __future__ import annotations

import types
from typing import Any, TypeVar

from shared import joint_trajectory, messages, plan_messages, report, stream_messages, trajectory
from shared.codec import DEFAULT_LIMITS, DecodeError, Limits, unpack
from shared.envelope import Message, decode_envelope, parse_schema

# The modules that declare the project's message types (a new one is added here).
MODULES: tuple[types.ModuleType, ...] = (messages, plan_messages, trajectory, joint_trajectory, report,
                                         stream_messages)

REGISTRY: dict[str, dict[int, type[Message]]] = {}

_M = TypeVar("_M", bound=Message)


def register(cls: type[_M]) -> type[_M]:
    """Make the message type ``cls`` (a ``@message`` class) decodable by :func:`decode`; returns
    ``cls``.  Registering the same class again is a no-op; another class of the same schema is a
    ``ValueError``."""
    if not (isinstance(cls, type) and issubclass(cls, Message) and cls.SCHEMA):
        raise TypeError(f"register: {cls!r} is not a @message class")
    versions = REGISTRY.setdefault(cls.TYPE, {})
    old = versions.get(cls.MAJOR)
    if old is not None and (old.__module__, old.__qualname__) != (cls.__module__, cls.__qualname__):
        raise ValueError(f"{cls.SCHEMA} is already registered by {old.__module__}.{old.__qualname__}")
    versions[cls.MAJOR] = cls
    return cls


def _register_modules(modules: tuple[types.ModuleType, ...]) -> None:
    """Register every message type that one of ``modules`` declares (in declaration order)."""
    for module in modules:
        for value in vars(module).values():
            if (isinstance(value, type) and issubclass(value, Message) and value.SCHEMA
                    and value.__module__ == module.__name__):
                register(value)


def registered() -> list[type[Message]]:
    """Every registered message type, sorted by schema."""
    return sorted((c for v in REGISTRY.values() for c in v.values()), key=lambda c: c.SCHEMA)


def lookup(schema: Any) -> type[Message]:
    """The class of a schema string (``DecodeError`` on unknown type or major)."""
    type_name, major = parse_schema(schema)
    versions = REGISTRY.get(type_name)
    if not versions:
        raise DecodeError("schema", f"unknown message type {type_name!r} in {schema!r}")
    if major not in versions:
        raise DecodeError("schema", f"{schema}: major version {major} is not supported "
                                    f"(known: {', '.join(map(str, sorted(versions)))})")
    return versions[major]


def decode(payload: bytes | bytearray | memoryview, limits: Limits = DEFAULT_LIMITS) -> Message:
    """Decode any registered message from its wire bytes (strict, bounded)."""
    raw = unpack(payload, limits)
    env = decode_envelope(raw)
    cls = lookup(env["schema"])
    env.pop("schema")
    return cls._decode_fields(raw, "", limits, extra=env)


def decode_on_key(payload: bytes | bytearray | memoryview, key: str, robot: str, run: str, kind: str,
                  want: type[Message]) -> Message:
    """Decode a message that came on ``key`` (``robot``'s run ``run``, kind ``kind``): its
    envelope must name the key's robot and run and it must be a ``want``; else DecodeError
    (field ``run`` / ``robot`` / ``schema``)."""
    msg = decode(payload)
    if msg.robot != robot or msg.run != run:
        raise DecodeError("run" if msg.run != run else "robot",
                          f"envelope says robot {msg.robot!r} run {msg.run!r}, the key {key!r}")
    if not isinstance(msg, want):
        raise DecodeError("schema", f"{msg.SCHEMA} on a {kind} key (want {want.SCHEMA})")
    return msg


_register_modules(MODULES)
