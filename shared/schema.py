"""The field types of typed messages and records: :class:`Spec` and its kinds, :class:`Array`,
:class:`MaxItems`, :class:`NonFinite`, the :class:`Payload` base and the :func:`payload` decorator.

A typed record's body fields are annotated once and the annotation is both the construction-time
check and the decoder's check (:func:`compile_type` turns an annotation into its :class:`Spec`).
The envelope and the ``@message`` decorator are in :mod:`shared.envelope`; the table of message
types in :mod:`shared.registry`.  Field types:

=========================  ===================================================================
``str int float bool``     scalars (``float`` accepts an int on the wire; ``bool`` is never an int)
``bytes``                  msgpack bin
``Array(dtype, shape)``    ndarray; ``shape`` is a tuple of ``int`` (exact), ``None`` (any) or a
                           name such as ``"N"`` (any, equal in every field using the name), or an
                           int ``ndim``.  ``ndarray`` is an alias of ``Array``.  Written
                           ``Annotated[np.ndarray, Array(...)]`` so that a type checker reads
                           it (a bare ``Array(...)`` annotation is accepted at run time too).
``list`` / ``dict``        plain msgpack values (no arrays), dict keys str
``list[T]``                a list whose items are ``T`` (any type of this table);
                           ``Annotated[list[T], MaxItems(n, "max_points")]`` decodes at most n
``dict[str, T]``           a map whose values are ``T``
``T | None``               ``T`` or nil
``Literal["a", "b"]``      one of the given str / int values
a ``StrEnum``              one of its members (its string on the wire, the member decoded)
a ``@payload`` class       a nested typed record (a map of its fields; no envelope)
``A | B | None``           a tagged union of ``@payload`` classes (``None`` optional): each has
                           a ``Literal`` field of one value under the same name, the tag (e.g.
                           ``type: Literal["line"] = "line"``); a wire map is decoded as the
                           class its tag names, an unknown tag is a DecodeError naming it
=========================  ===================================================================

Decoding is strict: a missing field, a wrong type, dtype or shape raise
:class:`shared.codec.DecodeError` naming the field (``segments[3].length``).  Fields a sender adds
that this version does not know are ignored.  Decoded arrays are read-only views of the received
payload (no copy).

Non-finite numbers: every ``float`` field, float array and float inside a plain ``dict`` /
``list`` field must be finite, at construction, on decoding and on encoding; a NaN or inf is a
:class:`shared.codec.NonFiniteError` (a ``DecodeError``) naming the message type, the field and
the first offending index (``decode: deltaplan.Trace/1 positions[12, 3]: nan is not finite``).
The check of an array is one vectorised ``np.isfinite`` pass over the decoded view (no copy).
A field where NaN or inf has a documented meaning opts out and says what it means:
``Array("<f8", ("N", 3), nonfinite="...")``, ``Annotated[dict, NonFinite("...")]``.
"""
from __future__ import annotations

import dataclasses
import enum
import math
import sys
import types
import typing
from dataclasses import dataclass, field
from typing import Annotated, Any, ClassVar, Literal, TypeVar, dataclass_transform

import numpy as np

from shared.codec import (
    ALLOWED_DTYPES,
    DecodeError,
    Limits,
    NonFiniteError,
    TooManyItemsError,
    array_from_map,
    array_to_map,
    first_nonfinite,
)
from shared.errors import DeltaplanError


class _Fail(Exception):
    """Internal: a check failed at ``path``; turned into DecodeError / TypeError by the caller."""

    def __init__(self, path: str, message: str) -> None:
        super().__init__(message)
        self.path, self.message = path, message


class _NonFinite(_Fail):
    """Internal: a NaN / inf at ``path`` (``index`` within an array); turned into
    :class:`shared.codec.NonFiniteError` naming the message type."""

    def __init__(self, path: str, value: float, index: tuple[int, ...] | None = None,
                 count: int = 1) -> None:
        super().__init__(path, f"{value!r} is not finite")
        self.value, self.index, self.count = value, index, count

    def error(self, message_type: str, action: str) -> NonFiniteError:
        return NonFiniteError(message_type, self.path, self.value, index=self.index,
                              count=self.count, action=action)


class _TooMany(_Fail):
    """Internal: a list longer than its ``MaxItems``; turned into TooManyItemsError."""

    def __init__(self, path: str, count: int, mark: MaxItems) -> None:
        super().__init__(path, f"{count} items, more than {mark.maximum}")
        self.count, self.mark = count, mark

    def error(self) -> TooManyItemsError:
        return TooManyItemsError(self.path, self.mark.what, self.count, self.mark.maximum,
                                 self.mark.limit)


class MaxItems:
    """A list field decodes at most ``maximum`` items, checked before any item is decoded:
    ``points: Annotated[list[Point], MaxItems(1000, "max_points", "points")]``; more is
    a :class:`shared.codec.TooManyItemsError` (code ``too_large``) naming ``limit``.  Construction
    and encoding are not limited (a client may send what a stage refuses)."""

    def __init__(self, maximum: int, limit: str, what: str = "items") -> None:
        self.maximum, self.limit, self.what = int(maximum), limit, what


class NonFinite:
    """Opt-out of the finiteness rule for one field, with what a non-finite value means there:
    ``details: Annotated[dict, NonFinite("value may be the NaN that was refused")]``
    (``Array(..., nonfinite="...")`` for an array field).  Every other float must be finite."""

    def __init__(self, meaning: str) -> None:
        if not isinstance(meaning, str) or not meaning.strip():
            raise ValueError("NonFinite needs the meaning of a non-finite value in this field")
        self.meaning = meaning


# =========================================================================== field types

class Spec:
    """A compiled field type: ``check`` normalises a Python value at construction, ``encode``
    makes its wire form, ``decode`` checks and converts a wire value.  ``dims`` collects the
    sizes of symbolic array dimensions of one message.  ``nonfinite`` is ``None`` (floats
    must be finite, the default) or the documented meaning of NaN / inf in this field."""

    nonfinite: str | None = None

    def allowing_nonfinite(self, meaning: str) -> Spec:
        """This spec (and its item / value specs) with NaN and inf allowed."""
        self.nonfinite = meaning
        for child in ("item", "value", "inner"):
            sub = getattr(self, child, None)
            if isinstance(sub, Spec):
                sub.allowing_nonfinite(meaning)
        return self

    def check(self, value: Any, path: str, dims: dict) -> Any:  # pragma: no cover - abstract
        raise NotImplementedError

    def encode(self, value: Any) -> Any:
        return value

    def decode(self, raw: Any, path: str, dims: dict, limits: Limits) -> Any:
        return self.check(raw, path, dims)

    def describe(self) -> str:  # pragma: no cover - abstract
        raise NotImplementedError


class _Str(Spec):
    def check(self, value, path, dims):
        if not isinstance(value, str):
            raise _Fail(path, f"expected str, got {_tname(value)}")
        return value

    def describe(self):
        return "str"


class _Bytes(Spec):
    def check(self, value, path, dims):
        if isinstance(value, (bytearray, memoryview)):
            value = bytes(value)
        if not isinstance(value, bytes):
            raise _Fail(path, f"expected bytes, got {_tname(value)}")
        return value

    def describe(self):
        return "bytes"


class _Bool(Spec):
    def check(self, value, path, dims):
        if isinstance(value, np.bool_):
            value = bool(value)
        if not isinstance(value, bool):
            raise _Fail(path, f"expected bool, got {_tname(value)}")
        return value

    def decode(self, raw, path, dims, limits):
        if not isinstance(raw, bool):
            raise _Fail(path, f"expected bool, got {_tname(raw)}")
        return raw

    def describe(self):
        return "bool"


class _Int(Spec):
    def check(self, value, path, dims):
        if isinstance(value, np.integer) and not isinstance(value, np.bool_):
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise _Fail(path, f"expected int, got {_tname(value)}")
        return value

    def decode(self, raw, path, dims, limits):
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise _Fail(path, f"expected int, got {_tname(raw)}")
        return raw

    def describe(self):
        return "int"


class _Float(Spec):
    def check(self, value, path, dims):
        if isinstance(value, (np.floating, np.integer)) and not isinstance(value, np.bool_):
            value = float(value)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise _Fail(path, f"expected float, got {_tname(value)}")
        try:
            value = float(value)
        except OverflowError:  # an int beyond the float range
            raise _Fail(path, f"int {value} is too large for a float") from None
        if self.nonfinite is None and not math.isfinite(value):
            raise _NonFinite(path, value)
        return value

    def decode(self, raw, path, dims, limits):
        if isinstance(raw, bool) or not isinstance(raw, (int, float)):
            raise _Fail(path, f"expected float, got {_tname(raw)}")
        return float(raw)

    def describe(self):
        return "float"


_PLAIN_SCALARS = (str, int, float, bool, bytes, type(None))


def _plain(value: Any, path: str, depth: int = 0, finite: bool = True) -> Any:
    """Check (and normalise numpy scalars in) a plain msgpack value; with ``finite``, every
    float in it must be finite."""
    if depth > 32:
        raise _Fail(path, "nested too deeply")
    if isinstance(value, np.generic) and not isinstance(value, np.ndarray):
        value = value.item()
    if isinstance(value, float):
        if finite and not math.isfinite(value):
            raise _NonFinite(path, value)
        return value
    if isinstance(value, _PLAIN_SCALARS):
        return value
    if isinstance(value, (list, tuple)):
        return [_plain(v, f"{path}[{i}]", depth + 1, finite) for i, v in enumerate(value)]
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise _Fail(path, f"map keys must be str, got {_tname(k)}")
            out[k] = _plain(v, f"{path}.{k}", depth + 1, finite)
        return out
    if isinstance(value, np.ndarray):
        raise _Fail(path, "an ndarray in a plain dict / list field: declare an Array field")
    raise _Fail(path, f"not a plain msgpack value: {_tname(value)}")


class _PlainList(Spec):
    def check(self, value, path, dims):
        if not isinstance(value, (list, tuple)):
            raise _Fail(path, f"expected list, got {_tname(value)}")
        return _plain(list(value), path, finite=self.nonfinite is None)

    def describe(self):
        return "list"


class _PlainDict(Spec):
    def check(self, value, path, dims):
        if not isinstance(value, dict):
            raise _Fail(path, f"expected map, got {_tname(value)}")
        return _plain(value, path, finite=self.nonfinite is None)

    def describe(self):
        return "dict"


class _List(Spec):
    def __init__(self, item: Spec) -> None:
        self.item = item
        self.max_items: MaxItems | None = None

    def check(self, value, path, dims):
        if not isinstance(value, (list, tuple)):
            raise _Fail(path, f"expected list, got {_tname(value)}")
        return [self.item.check(v, f"{path}[{i}]", dims) for i, v in enumerate(value)]

    def encode(self, value):
        return [self.item.encode(v) for v in value]

    def decode(self, raw, path, dims, limits):
        if not isinstance(raw, list):
            raise _Fail(path, f"expected list, got {_tname(raw)}")
        if self.max_items is not None and len(raw) > self.max_items.maximum:
            raise _TooMany(path, len(raw), self.max_items)
        return [self.item.decode(v, f"{path}[{i}]", dims, limits) for i, v in enumerate(raw)]

    def describe(self):
        return f"list[{self.item.describe()}]"


class _Dict(Spec):
    def __init__(self, value: Spec) -> None:
        self.value = value

    def _keys(self, value, path):
        if not isinstance(value, dict):
            raise _Fail(path, f"expected map, got {_tname(value)}")
        for k in value:
            if not isinstance(k, str):
                raise _Fail(path, f"map keys must be str, got {_tname(k)}")

    def check(self, value, path, dims):
        self._keys(value, path)
        return {k: self.value.check(v, f"{path}.{k}", dims) for k, v in value.items()}

    def encode(self, value):
        return {k: self.value.encode(v) for k, v in value.items()}

    def decode(self, raw, path, dims, limits):
        self._keys(raw, path)
        return {k: self.value.decode(v, f"{path}.{k}", dims, limits) for k, v in raw.items()}

    def describe(self):
        return f"dict[str, {self.value.describe()}]"


class _Optional(Spec):
    def __init__(self, inner: Spec) -> None:
        self.inner = inner

    def check(self, value, path, dims):
        return None if value is None else self.inner.check(value, path, dims)

    def encode(self, value):
        return None if value is None else self.inner.encode(value)

    def decode(self, raw, path, dims, limits):
        return None if raw is None else self.inner.decode(raw, path, dims, limits)

    def describe(self):
        return f"{self.inner.describe()} | None"


class _Literal(Spec):
    def __init__(self, values: tuple) -> None:
        self.values = values

    def check(self, value, path, dims):
        if isinstance(value, bool) or value not in self.values or type(value) not in (str, int):
            raise _Fail(path, f"expected one of {list(self.values)}, got {value!r}")
        return value

    def describe(self):
        return " | ".join(repr(v) for v in self.values)


class _Enum(Spec):
    """A str enum field (``enum.StrEnum``): a member, or its value (converted to the member);
    on the wire its value."""

    def __init__(self, cls: type[enum.Enum]) -> None:
        self.cls = cls

    def check(self, value, path, dims):
        if isinstance(value, self.cls):
            return value
        if isinstance(value, str):
            try:
                return self.cls(value)
            except ValueError:
                pass
        raise _Fail(path, f"expected one of {[m.value for m in self.cls]}, got {value!r:.40}")

    def encode(self, value):
        return str(value.value)

    def describe(self):
        return " | ".join(repr(m.value) for m in self.cls)


class Array(Spec):
    """An ndarray field: ``Array("<f8", ("N", 5))``, ``Array("<i8", 1)`` (any 1-D).

    At construction, lists and arrays are converted with ``np.asarray(value, dtype)``; a lossy
    conversion (float to int, int to bool) is refused.  On the wire the dtype must be exactly
    ``dtype``.

    A float array must be finite (one vectorised ``np.isfinite`` pass at construction, hence on
    decoding, and again at encoding: an array may be changed in place after construction);
    ``nonfinite="what NaN / inf mean here"`` opts the field out."""

    def __init__(self, dtype: str = "<f8", shape: int | tuple[int | str | None, ...] = 1, *,
                 nonfinite: str | None = None) -> None:
        if np.dtype(dtype).str not in ALLOWED_DTYPES:
            raise ValueError(f"Array dtype {dtype!r} is not one of {sorted(ALLOWED_DTYPES)}")
        self.dtype = np.dtype(dtype).str
        if isinstance(shape, int):
            shape = (None,) * shape
        self.shape = tuple(shape)
        for s in self.shape:
            if not (s is None or isinstance(s, str) or (isinstance(s, int) and s >= 0)):
                raise ValueError(f"Array shape entries are int, None or a name, got {s!r}")
        if nonfinite is not None:
            NonFinite(nonfinite)  # a meaning is required
        self.nonfinite = nonfinite

    def _dims(self, shp: tuple[int, ...], path: str, dims: dict) -> None:
        if len(shp) != len(self.shape):
            raise _Fail(f"{path}.shape", f"expected {len(self.shape)} dimensions "
                                         f"{self._fmt()}, got {tuple(shp)}")
        for want, got in zip(self.shape, shp):
            if isinstance(want, int) and not isinstance(want, bool) and want != got:
                raise _Fail(f"{path}.shape", f"expected {self._fmt()}, got {tuple(shp)}")
            if isinstance(want, str):
                seen = dims.setdefault(want, (got, path))
                if seen[0] != got:
                    raise _Fail(f"{path}.shape", f"{want}={got} but {seen[1]} has {want}={seen[0]}")

    def check(self, value, path, dims):
        src = value if isinstance(value, np.ndarray) else np.asarray(value)
        want = np.dtype(self.dtype)
        if src.dtype != want:
            lossy = not np.can_cast(src.dtype, want, "same_kind")
            empty_default = src.size == 0 and src.dtype.kind == "f"  # np.asarray([])
            if src.dtype.kind in "OUSV" or (lossy and not empty_default):
                raise _Fail(path, f"cannot convert {src.dtype} to {self.dtype} without loss")
            src = src.astype(want)
        self._dims(src.shape, path, dims)
        self._finite(src, path)
        return src

    def _finite(self, arr: np.ndarray, path: str) -> None:
        if self.nonfinite is None and arr.dtype.kind == "f":
            bad = first_nonfinite(arr)
            if bad is not None:
                raise _NonFinite(path, bad[1], bad[0], bad[2])

    def encode(self, value):
        self._finite(value, "")
        return array_to_map(value)

    def decode(self, raw, path, dims, limits):
        fixed = tuple(s if isinstance(s, int) else None for s in self.shape)
        arr = array_from_map(raw, path, dtype=self.dtype, shape=fixed, limits=limits)
        self._dims(arr.shape, path, dims)
        return arr

    def _fmt(self) -> str:
        inner = ", ".join("N" if s is None else str(s) for s in self.shape)
        return f"({inner}{',' if len(self.shape) == 1 else ''})"

    def describe(self):
        return f"{self.dtype}{self._fmt()}"


ndarray = Array  # the name the design notes use: ndarray(dtype, ndim)


class _Nested(Spec):
    def __init__(self, cls: type[Payload]) -> None:
        self.cls = cls

    def check(self, value, path, dims):
        if not isinstance(value, self.cls):
            raise _Fail(path, f"expected {self.cls.__name__}, got {_tname(value)}")
        return value

    def encode(self, value):
        return value.to_plain()

    def decode(self, raw, path, dims, limits):
        return self.cls._decode_fields(raw, path, limits)

    def describe(self):
        return self.cls.__name__


class _Tagged(Spec):
    """A tagged union of ``@payload`` classes: the field ``tag`` of each is a one-value
    ``Literal`` that names it (``type: Literal["line"] = "line"``)."""

    def __init__(self, classes: list[type[Payload]]) -> None:
        tags = []
        for cls in classes:
            own = [n for n, s in cls._specs.items() if isinstance(s, _Literal) and len(s.values) == 1]
            if not own:
                raise TypeError(f"union member {cls.__name__} has no one-value Literal tag field")
            tags.append(own[0])
        if len(set(tags)) != 1:
            raise TypeError(f"union members tag with different fields: {tags}")
        self.tag = tags[0]
        self.classes = {typing.cast(_Literal, c._specs[self.tag]).values[0]: c for c in classes}
        if len(self.classes) != len(classes):
            raise TypeError(f"union members share a {self.tag} value")

    def check(self, value, path, dims):
        if not isinstance(value, tuple(self.classes.values())):
            raise _Fail(path, f"expected {self.describe()}, got {_tname(value)}")
        return value

    def encode(self, value):
        return value.to_plain()

    def decode(self, raw, path, dims, limits):
        if not isinstance(raw, dict):
            raise _Fail(path, f"expected a map, got {_tname(raw)}")
        tag = raw.get(self.tag)
        if isinstance(tag, bool) or not isinstance(tag, (str, int)) or tag not in self.classes:
            raise _Fail(f"{path}.{self.tag}", f"expected one of {list(self.classes)}, got {_short(tag)}")
        return self.classes[tag]._decode_fields(raw, path, limits)

    def describe(self):
        return " | ".join(c.__name__ for c in self.classes.values())


def compile_type(tp: Any) -> Spec:
    """The :class:`Spec` of an annotation (evaluated, not a string)."""
    if isinstance(tp, Spec):
        return tp
    simple = {str: _Str, int: _Int, float: _Float, bool: _Bool, bytes: _Bytes,
              list: _PlainList, dict: _PlainDict}
    if tp in simple:
        return simple[tp]()
    if isinstance(tp, type) and issubclass(tp, Payload):
        return _Nested(tp)
    if isinstance(tp, type) and issubclass(tp, enum.Enum) and issubclass(tp, str):
        return _Enum(tp)
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin is Annotated:
        arrays = [a for a in args[1:] if isinstance(a, Array)]
        if arrays:  # Annotated[np.ndarray, Array(...)]: the form a type checker reads
            if args[0] is not np.ndarray or len(arrays) > 1:
                raise TypeError(f"an Array field is Annotated[np.ndarray, Array(...)], not {tp!r}")
            spec: Spec = arrays[0]
        else:
            spec = compile_type(args[0])
        most = [a for a in args[1:] if isinstance(a, MaxItems)]
        if most:
            if not isinstance(spec, _List):
                raise TypeError(f"MaxItems applies to a list[T] field, not {tp!r}")
            spec.max_items = most[0]
        marks = [a for a in args[1:] if isinstance(a, NonFinite)]
        return spec.allowing_nonfinite(marks[0].meaning) if marks else spec
    if origin in (typing.Union, types.UnionType):
        rest = [a for a in args if a is not type(None)]
        if len(rest) == 1 and len(args) == 2:
            return _Optional(compile_type(rest[0]))
        if rest and all(isinstance(a, type) and issubclass(a, Payload) for a in rest):
            tagged = _Tagged(rest)
            return _Optional(tagged) if len(rest) < len(args) else tagged
        raise TypeError(f"unions other than T | None are not supported: {tp!r}")
    if origin is Literal:
        return _Literal(args)
    if origin is list and len(args) == 1:
        return _List(compile_type(args[0]))
    if origin is dict and len(args) == 2:
        if args[0] is not str:
            raise TypeError(f"dict keys must be str: {tp!r}")
        return _Dict(compile_type(args[1]))
    raise TypeError(f"unsupported field type {tp!r}")


def _tname(value: Any) -> str:
    if value is None:
        return "nil"
    if isinstance(value, dict):
        return "map"
    return type(value).__name__


# =========================================================================== payloads

class Payload:
    """Base of typed records: frozen keyword-only dataclasses whose fields are checked and
    normalised at construction (``TypeError`` naming the field) and decoded strictly."""

    _specs: ClassVar[dict[str, Spec]] = {}
    _required: ClassVar[frozenset[str]] = frozenset()
    # fields that are no part of the body (a message's envelope), checked by their owner
    _UNCHECKED: ClassVar[tuple[str, ...]] = ()

    def __post_init__(self) -> None:
        dims: dict = {}
        for name, spec in self._specs.items():
            try:
                object.__setattr__(self, name, spec.check(getattr(self, name), name, dims))
            except _NonFinite as exc:
                raise exc.error(self._type_label(), "construct") from None
            except _Fail as exc:
                raise TypeError(f"{type(self).__name__}.{exc.path}: {exc.message}") from None

    @classmethod
    def _type_label(cls) -> str:
        """How errors name this type: the schema of a message, the class name of a record."""
        return getattr(cls, "SCHEMA", "") or cls.__name__

    def to_plain(self) -> dict[str, Any]:
        """The body as a wire-ready map (arrays as array maps).  A float array changed in place
        to hold NaN or inf since construction is a :class:`NonFiniteError`."""
        out = {}
        for name, spec in self._specs.items():
            try:
                out[name] = spec.encode(getattr(self, name))
            except _NonFinite as exc:
                exc.path = name + exc.path
                raise exc.error(self._type_label(), "encode") from None
        return out

    @classmethod
    def _decode_fields(cls, raw: Any, path: str, limits: Limits, extra: dict | None = None):
        if not isinstance(raw, dict):
            raise DecodeError(path, f"expected a map, got {_tname(raw)}")
        dims: dict = {}
        kwargs: dict[str, Any] = dict(extra or {})
        prefix = f"{path}." if path else ""
        try:
            for name, spec in cls._specs.items():
                if name not in raw:
                    if name in cls._required:
                        raise _Fail(f"{prefix}{name}", "missing")
                    continue
                kwargs[name] = spec.decode(raw[name], f"{prefix}{name}", dims, limits)
        except _NonFinite as exc:
            raise exc.error(cls._type_label(), "decode") from None
        except _TooMany as exc:
            raise exc.error() from None
        except _Fail as exc:
            raise DecodeError(exc.path, exc.message) from None
        except NonFiniteError as exc:  # in a nested record: name this type
            raise exc.again(message_type=cls._type_label()) from None
        try:
            return cls(**kwargs)
        except NonFiniteError as exc:  # the finiteness checks of construction
            raise exc.again(message_type=cls._type_label(), prefix=prefix, action="decode") from None
        except TypeError as exc:  # construction-time checks (cross-field rules in __post_init__)
            raise DecodeError(path, str(exc)) from None
        except DecodeError:
            raise
        except DeltaplanError as exc:  # a record's own rule (PlanSettings: a positive limit)
            column = exc.context.get("column")
            raise DecodeError(f"{prefix}{column}" if isinstance(column, str) else path, exc.message) from None

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        for f in dataclasses.fields(typing.cast(Any, self)):  # every subclass is a dataclass
            a, b = getattr(self, f.name), getattr(other, f.name)
            if not _equal(a, b):
                return False
        return True

    __hash__ = None  # type: ignore[assignment]

    def summary(self) -> str:
        """One line: ``name=value`` per body field, arrays as dtype+shape."""
        return " ".join(f"{name}={_short(getattr(self, name))}" for name in self._specs)


def _equal(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.dtype == b.dtype
                and np.array_equal(a, b, equal_nan=a.dtype.kind == "f"))
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    if isinstance(a, float) and isinstance(b, float) and a != a and b != b:
        return True
    return a == b


def _short(value: Any, depth: int = 0) -> str:
    if isinstance(value, np.ndarray):
        return f"{value.dtype.str}({','.join(str(n) for n in value.shape)})"
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, str):
        return repr(value if len(value) <= 60 else value[:57] + "...")
    if isinstance(value, bytes):
        return f"<{len(value)} bytes>"
    if isinstance(value, Payload):
        return "{" + value.summary() + "}"
    if isinstance(value, list):
        if depth or len(value) > 4:
            return f"[{len(value)} items]"
        return "[" + ", ".join(_short(v, depth + 1) for v in value) + "]"
    if isinstance(value, dict):
        if depth or len(value) > 6:
            return f"{{{len(value)} keys}}"
        return "{" + ", ".join(f"{k}: {_short(v, depth + 1)}" for k, v in value.items()) + "}"
    return repr(value)


def _compile(cls: type[Payload]) -> None:
    module = sys.modules.get(cls.__module__)
    globalns = dict(vars(module)) if module else {}
    globalns.setdefault("Array", Array)
    globalns.setdefault("ndarray", Array)
    globalns.setdefault("Annotated", Annotated)
    globalns.setdefault("np", np)
    localns = dict(vars(cls).items())
    specs: dict[str, Spec] = {}
    required = set()
    for f in dataclasses.fields(typing.cast(Any, cls)):  # a dataclass by now
        if f.name in cls._UNCHECKED:
            continue
        ann = f.type
        if isinstance(ann, str):
            try:
                ann = eval(ann, globalns, localns)  # noqa: S307 - our own annotations
            except Exception as exc:  # noqa: BLE001 - whatever eval raises, the field is named
                raise TypeError(f"{cls.__name__}.{f.name}: cannot evaluate annotation "
                                f"{f.type!r}: {exc}") from None
        try:
            specs[f.name] = compile_type(ann)
        except TypeError as exc:
            raise TypeError(f"{cls.__name__}.{f.name}: {exc}") from None
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            required.add(f.name)
    cls._specs = specs
    cls._required = frozenset(required)


_P = TypeVar("_P", bound=Payload)


@dataclass_transform(kw_only_default=True, frozen_default=True, eq_default=False,
                     field_specifiers=(field,))
def payload(cls: type[_P]) -> type[_P]:
    """Decorator of a nested typed record (a :class:`Payload` subclass, no envelope)."""
    if not issubclass(cls, Payload):
        raise TypeError(f"@payload class {cls.__name__} must subclass Payload")
    cls = dataclass(frozen=True, kw_only=True, eq=False)(cls)
    _compile(cls)
    return cls
