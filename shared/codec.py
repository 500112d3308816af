"""msgpack encoding of deltaplan values, with numpy arrays, strict and bounded in size.

Wire form
---------
Everything is plain msgpack (``use_bin_type=True``: ``str`` is UTF-8 text, ``bytes`` is bin).
A numpy array is a map with exactly three keys::

    {"dtype": "<f8", "shape": [N, 5], "data": <bin, C order, little endian>}

Allowed dtypes: ``<f8`` (float64), ``<i8`` (int64), ``<i4`` (int32), ``|u1`` (uint8), ``|b1`` (bool).

Decoding is strict and bounded:

* the payload is at most :attr:`Limits.max_message_bytes` long, and msgpack itself is told the
  longest str / bin / array / map it may build (``max_*_len``), so a header that claims 1 GB
  fails before anything is allocated;
* the whole payload holds at most :attr:`Limits.max_items` containers and container elements,
  so small msgpack values cannot amplify into many Python objects (an empty map is one byte on
  the wire and about 70 bytes in memory);
* no msgpack ext types (they are refused, including msgpack timestamps; a recording's stored
  arrays are read with ``stored=True``, below);
* an array map must have exactly the keys above, an allowed dtype, a shape of at most
  :attr:`Limits.max_ndim` non-negative ints whose product is at most
  :attr:`Limits.max_array_elements`, and ``len(data) == prod(shape) * itemsize``.

Arrays are decoded with no copy: ``np.frombuffer`` on the ``bytes`` object that msgpack built
from the received payload.  Such arrays are **read-only**; call ``.copy()`` to modify one.

Every failure raises :class:`DecodeError` whose message names the field, e.g.
``decode: positions.shape: 12 elements of <f8 need 96 bytes, data has 95``.

Stored form (recordings)
------------------------
A recording keeps each payload in its *stored form* (:func:`stored_form`, what
:class:`shared.mcap_io.RunWriter` writes), which compresses about twice as well: every array map
whose data is at least :data:`STORED_MIN_BYTES` long becomes a msgpack ext value of type
:data:`EXT_ARRAY_V1` (1), the rest of the payload staying as it was::

    ext 1:  dtype (3 ASCII bytes, an allowed one) | order k (u8, <= 8) | ndim (u8)
            | ndim x u64 LE dims | body

The body is the array's values as unsigned integers of their width (the bit patterns), viewed as
``(N, M)`` (N = the first dimension, M the rest; one row for a 0-d array), taken column by
column (M columns of N); each column differenced k times (each time: its first value, then the
differences of consecutive values, modulo 2 ** bits: exact for any bit pattern, NaN and -0.0
included), the results as zigzag codes of their two's complement (small magnitudes, either
sign, become small numbers), and then byte-shuffled (blosc's transpose: the first byte of every
value, then the second ...).  A sampled trajectory is smooth, so the k-th differences of its
float64 bit patterns are small and the shuffled high bytes long runs of zeros; k is chosen per
array (:func:`_order`: fewest non-zero bytes on a sample of it), 5 to 7 for a plan's
positions and velocities.
:func:`wire_form` undoes it and gives back the received wire payload bit for bit;
:func:`stored_form` checks that before it returns a stored form (else it keeps the payload as
received).  The bus never carries ext values: :func:`unpack` refuses them unless told
``stored=True`` (the recording's reader, through :func:`wire_form`).  A new layout is a new ext
type (2, ...), so that old recordings keep reading.

This module carries IEEE doubles as they are; the typed message layer (:mod:`shared.schema`)
refuses NaN and infinities in float fields and arrays with :class:`NonFiniteError` (a
``DecodeError``), using :func:`first_nonfinite` (one ``np.isfinite`` pass over the decoded view).
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Any

import numpy as np

from shared.errors import DeltaplanError
from shared.run_state import ErrorCode

ALLOWED_DTYPES: frozenset[str] = frozenset({"<f8", "<i8", "<i4", "|u1", "|b1"})
ARRAY_KEYS = frozenset({"dtype", "shape", "data"})
#: msgpack ext type of an array in a recording's stored form, layout version 1 (module docstring)
EXT_ARRAY_V1 = 1
#: arrays with less data than this [bytes] stay wire maps in the stored form
STORED_MIN_BYTES = 1024
#: payloads longer than this [bytes] are stored as received (bounds the recorder's memory:
#: :func:`stored_form` holds about four times the payload; a 1 ms plan of 58 s is 16 MiB)
STORED_MAX_BYTES = 16 * 1024 * 1024


class DecodeError(DeltaplanError):
    """A payload is not a valid deltaplan message.  ``field`` is the dotted path of the culprit
    (``""`` for the payload as a whole)."""

    code = ErrorCode.DECODE

    def __init__(self, field: str, message: str) -> None:
        where = f"{field}: " if field else ""
        super().__init__(f"decode: {where}{message}", field=field)
        self.field = field


class TooManyItemsError(DecodeError):
    """A list field holds more items than its type allows (``MaxItems`` of shared.schema: the
    points of a request...): code ``too_large``, refused before any item is decoded.
    ``limit_name`` names the limit (``max_points``), ``value`` the count, ``limit`` the limit."""

    code = ErrorCode.TOO_LARGE

    def __init__(self, field: str, what: str, count: int, limit: int, limit_name: str) -> None:
        super().__init__(field, f"{count} {what}, more than the {limit} a run may have "
                                f"({limit_name})")
        self.context.update(limit_name=limit_name, value=count, limit=limit)
        self.limit_name, self.value, self.limit = limit_name, count, limit


class NonFiniteError(DecodeError, ValueError):
    """A float field or float array of a message holds NaN or +-inf.  Every ``float`` field,
    ``<f8`` array and float inside a plain ``dict`` / ``list`` field must be finite unless the
    field declares what a non-finite value means there (``Array(..., nonfinite="...")``,
    ``Annotated[T, NonFinite("...")]`` in :mod:`shared.schema`).

    ``message_type`` is the schema (``deltaplan.Trace/1``; the record's class name for a record
    built on its own), ``field`` the dotted path of the field, ``index`` the first offending
    index of an array (a tuple, ``None`` for a scalar), ``value`` that value and ``count`` how
    many values of the field are not finite.  ``action`` is ``"decode"`` (received bytes: the
    message is malformed, and since this is a :class:`DecodeError` every reader that refuses
    malformed messages refuses it), ``"construct"`` or ``"encode"`` (a programming error of the
    sender; also a ``ValueError``).  For example
    ``decode: deltaplan.Trace/1 positions[12, 3]: nan is not finite (first of 2 non-finite values)``.
    """

    def __init__(self, message_type: str, field: str, value: float, *,
                 index: tuple[int, ...] | None = None, count: int = 1,
                 action: str = "decode") -> None:
        at = field if index is None else f"{field}[{', '.join(str(int(i)) for i in index)}]"
        more = f" (first of {count} non-finite values)" if count > 1 else ""
        prefix = "" if action == "construct" else f"{action}: "
        DeltaplanError.__init__(self, f"{prefix}{message_type} {at}: {float(value)!r} is not "
                                      f"finite{more}", field=field, message_type=message_type,
                                index=None if index is None else list(index), value=value,
                                count=count)
        self.message_type, self.field, self.value, self.count = message_type, field, value, count
        self.index = None if index is None else tuple(int(i) for i in index)
        self.action = action
        self.code = ErrorCode.DECODE if action == "decode" else ErrorCode.ENCODE

    def again(self, *, message_type: str | None = None, prefix: str = "",
              action: str | None = None) -> NonFiniteError:
        """The same error for an enclosing message (its type, the field's path within it)."""
        return NonFiniteError(message_type or self.message_type, prefix + self.field, self.value,
                              index=self.index, count=self.count, action=action or self.action)


def first_nonfinite(arr: np.ndarray) -> tuple[tuple[int, ...], float, int] | None:
    """``None`` when every value of the float array ``arr`` is finite (one vectorised
    ``np.isfinite`` pass, no copy of ``arr``); else the first offending index (C order), its value
    and the count of non-finite values."""
    if arr.dtype.kind not in "fc" or arr.size == 0:
        return None
    ok = np.isfinite(arr)
    if ok.all():
        return None
    bad = ~ok
    flat = int(np.argmax(bad.reshape(-1)))
    index = tuple(int(i) for i in np.unravel_index(flat, arr.shape)) if arr.ndim else ()
    return index, float(arr.reshape(-1)[flat]), int(bad.sum())


class EncodeError(DeltaplanError):
    """A value cannot be encoded (an unsupported type or dtype).  A programming error."""

    code = ErrorCode.ENCODE

    def __init__(self, field: str, message: str) -> None:
        where = f"{field}: " if field else ""
        super().__init__(f"encode: {where}{message}", field=field)
        self.field = field


class MessageTooLargeError(EncodeError):
    """A message is longer on the wire than a receiver decodes (:attr:`Limits.max_message_bytes`):
    an input too large for the bus (a trajectory too long), not a programming error."""

    code = ErrorCode.TOO_LARGE

    def __init__(self, schema: str, size: int, limit: int) -> None:
        super().__init__("", f"{schema} is {size / 2**20:.1f} MiB on the wire, over the "
                             f"{limit / 2**20:.0f} MiB a receiver decodes: too long to go over the "
                             f"bus (plan it in parts, or at a longer cycle)")
        self.context.update(size=size, limit=limit, schema=schema)
        self.size, self.limit = size, limit


@dataclass(frozen=True)
class Limits:
    """Size bounds of one decoded payload."""

    max_message_bytes: int = 64 * 1024 * 1024     # 64 MiB: about 1.6 M samples x 5 axes of <f8
    max_array_elements: int = 8 * 1024 * 1024     # per array
    max_str_len: int = 1024 * 1024
    max_container_len: int = 1024 * 1024          # elements of one msgpack array or map
    max_items: int = 1024 * 1024                  # arrays and maps plus their elements, in all
    max_ndim: int = 8


DEFAULT_LIMITS = Limits()


# --------------------------------------------------------------------------- encoding

def array_to_map(value: np.ndarray, field: str = "") -> dict[str, Any]:
    """The wire map of an array: little endian, C order; dtype must be allowed."""
    arr = np.asarray(value)
    dt = arr.dtype
    if dt.byteorder == ">":
        dt = dt.newbyteorder("<")
        arr = arr.astype(dt)
    if dt.str not in ALLOWED_DTYPES:
        raise EncodeError(field, f"dtype {arr.dtype.str} is not one of {sorted(ALLOWED_DTYPES)}")
    if not arr.flags.c_contiguous:
        arr = arr.copy(order="C")  # (np.ascontiguousarray would turn a 0-d array into 1-d)
    # A memoryview of the array's own buffer: msgpack copies it once, straight into the payload.
    data = arr.reshape(-1).view(np.uint8).data
    return {"dtype": dt.str, "shape": [int(n) for n in arr.shape], "data": data}


def _default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return array_to_map(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, tuple):
        return list(obj)
    raise EncodeError("", f"cannot encode a value of type {type(obj).__name__}")


def pack(obj: Any) -> bytes:
    """msgpack bytes of plain values (dict, list, str, int, float, bool, None, bytes) and numpy
    arrays / scalars."""
    import msgpack  # here, not at the top: the in-process planner uses the message types without it
    try:
        return msgpack.packb(obj, use_bin_type=True, default=_default, strict_types=False)
    except EncodeError:
        raise
    except (TypeError, ValueError, OverflowError) as exc:
        raise EncodeError("", str(exc)) from None


# --------------------------------------------------------------------------- decoding

def _refuse_ext(code: int, data: bytes) -> Any:
    raise DecodeError("", f"msgpack ext type {code} is not allowed")


def unpack(payload: bytes | bytearray | memoryview, limits: Limits = DEFAULT_LIMITS, *,
           stored: bool = False) -> Any:
    """Plain msgpack values of a payload, bounded by ``limits``.  Arrays stay wire maps; see
    :func:`array_from_map` and :func:`decode_arrays`.  ``stored``: the payload is a recording's
    stored form; its :data:`EXT_ARRAY_V1` values become wire maps again (any other ext type is
    refused all the same)."""
    return _unpack(payload, limits, stored)[0]


def _unpack(payload: bytes | bytearray | memoryview, limits: Limits, stored: bool) -> tuple[Any, int]:
    """:func:`unpack`'s value and the number of stored arrays it held."""
    import msgpack  # see pack
    n = len(payload)
    if n > limits.max_message_bytes:
        raise DecodeError("", f"payload of {n} bytes exceeds the limit of {limits.max_message_bytes}")
    bin_limit = min(n, limits.max_message_bytes)
    budget = [limits.max_items]

    def count(container: Any) -> Any:  # called on every array and map once it is built
        budget[0] -= 1 + len(container)
        if budget[0] < 0:
            raise DecodeError("", f"more than {limits.max_items} arrays, maps and their elements")
        if stored and any(isinstance(v, msgpack.Timestamp)        # ext -1 skips the ext hook
                          for v in (container.values() if isinstance(container, dict) else container)):
            raise DecodeError("", "msgpack ext type -1 (timestamp) is not allowed")
        return container

    exts = [0]

    def stored_array(code: int, data: bytes) -> Any:
        if code != EXT_ARRAY_V1:
            _refuse_ext(code, data)
        value = _array_map_of_ext(data, limits)
        count(value["shape"])
        exts[0] += 1
        return count(value)

    try:
        value = msgpack.unpackb(
            payload, raw=False, use_list=True, strict_map_key=True,
            ext_hook=stored_array if stored else _refuse_ext,
            max_bin_len=bin_limit, max_str_len=min(n, limits.max_str_len),
            max_array_len=min(n, limits.max_container_len),
            max_map_len=min(n, limits.max_container_len), max_ext_len=bin_limit if stored else 0,
            timestamp=0, object_hook=count, list_hook=count)
        if isinstance(value, msgpack.Timestamp):
            raise DecodeError("", "msgpack ext type -1 (timestamp) is not allowed")
        return value, exts[0]
    except DecodeError:
        raise
    except msgpack.ExtraData:
        raise DecodeError("", "trailing bytes after the msgpack value") from None
    except (ValueError, TypeError, msgpack.UnpackException, RecursionError) as exc:
        if "max_ext_len" in str(exc):
            raise DecodeError("", "msgpack ext types are not allowed (a recording's stored "
                                  "arrays are read with shared.codec.wire_form)") from None
        raise DecodeError("", f"not valid msgpack ({type(exc).__name__}: {exc})") from None


def is_array_map(value: Any) -> bool:
    return isinstance(value, dict) and value.keys() == ARRAY_KEYS


def array_from_map(value: Any, field: str, *, dtype: str | None = None,
                   shape: tuple[int | None, ...] | None = None,
                   limits: Limits = DEFAULT_LIMITS) -> np.ndarray:
    """Decode one wire array (no copy, read-only).  ``dtype`` / ``shape`` (``None`` = any length
    on that axis) are what the field requires."""
    if not isinstance(value, dict):
        raise DecodeError(field, f"expected an array map, got {type(value).__name__}")
    keys = set(value)
    if keys != ARRAY_KEYS:
        missing = sorted(ARRAY_KEYS - keys)
        extra = sorted(str(k) for k in keys - ARRAY_KEYS)
        detail = "; ".join(s for s in (f"missing {missing}" if missing else "",
                                       f"unexpected {extra}" if extra else "") if s)
        raise DecodeError(field, f"array map must have keys dtype, shape, data ({detail})")
    dt = value["dtype"]
    if not isinstance(dt, str) or dt not in ALLOWED_DTYPES:
        raise DecodeError(f"{field}.dtype", f"{dt!r} is not one of {sorted(ALLOWED_DTYPES)}")
    if dtype is not None and dt != dtype:
        raise DecodeError(f"{field}.dtype", f"expected {dtype}, got {dt}")
    shp = value["shape"]
    if not isinstance(shp, list) or len(shp) > limits.max_ndim:
        raise DecodeError(f"{field}.shape", f"must be a list of at most {limits.max_ndim} ints")
    for i, s in enumerate(shp):
        if isinstance(s, bool) or not isinstance(s, int) or s < 0:
            raise DecodeError(f"{field}.shape[{i}]", f"must be a non-negative int, got {s!r}")
    if shape is not None:
        if len(shp) != len(shape):
            raise DecodeError(f"{field}.shape", f"expected {len(shape)} dimensions "
                                                f"{_fmt_shape(shape)}, got {len(shp)} {tuple(shp)}")
        for want, got in zip(shape, shp):
            if want is not None and want != got:
                raise DecodeError(f"{field}.shape", f"expected {_fmt_shape(shape)}, got {tuple(shp)}")
    count = math.prod(shp)  # Python ints: no overflow
    if count > limits.max_array_elements:
        raise DecodeError(f"{field}.shape", f"{count} elements exceed the limit of "
                                            f"{limits.max_array_elements}")
    data = value["data"]
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise DecodeError(f"{field}.data", f"must be bin, got {type(data).__name__}")
    npdt = np.dtype(dt)
    need = count * npdt.itemsize
    if len(data) != need:
        raise DecodeError(f"{field}.data", f"{count} elements of {dt} need {need} bytes, "
                                           f"data has {len(data)}")
    arr = np.frombuffer(data, dtype=npdt, count=count).reshape(shp)
    if dt == "|b1" and count and not np.all(np.frombuffer(data, dtype=np.uint8) <= 1):
        raise DecodeError(f"{field}.data", "bool array holds bytes other than 0 and 1")
    return arr


def decode_arrays(value: Any, field: str = "", limits: Limits = DEFAULT_LIMITS) -> Any:
    """Replace every wire array map inside plain values by an ndarray (for generic tools such as
    ``deltaplan echo``; typed messages decode their declared fields instead)."""
    if is_array_map(value):
        return array_from_map(value, field or "value", limits=limits)
    if isinstance(value, dict):
        return {k: decode_arrays(v, f"{field}.{k}" if field else str(k), limits)
                for k, v in value.items()}
    if isinstance(value, list):
        return [decode_arrays(v, f"{field}[{i}]", limits) for i, v in enumerate(value)]
    return value


# --------------------------------------------------------------------------- stored form

_EXT_HEAD = struct.Struct("<3sBB")
_DIM = struct.Struct("<Q")
#: the most differences a stored array's columns are taken to
MAX_ORDER = 8
#: the order is chosen on this many windows of :data:`_WINDOW` consecutive samples
_WINDOWS, _WINDOW = 8, 256


def _columns(count: int, shape: list[int]) -> tuple[int, int]:
    """``(N, M)``: the rows (first dimension) and columns (the rest) an array's values are
    differenced in (one row of one value for a 0-d array)."""
    if not shape:
        return 1, 1
    n = shape[0]
    return n, (count // n if n else 0)


def _difference(cols: np.ndarray) -> np.ndarray:
    """Each row's first value and its consecutive differences (modulo 2 ** bits)."""
    out = np.empty_like(cols)
    if cols.shape[1]:
        out[:, 0] = cols[:, 0]
        np.subtract(cols[:, 1:], cols[:, :-1], out=out[:, 1:])
    return out


def _zigzag(u: np.ndarray) -> np.ndarray:
    """Unsigned ints as zigzag codes of their two's complement (-1 -> 1, 1 -> 2, -2 -> 3 ...)."""
    bits = 8 * u.dtype.itemsize
    signed = u.view(f"<i{u.dtype.itemsize}")
    return ((signed << 1) ^ (signed >> (bits - 1))).view(u.dtype)


def _unzigzag(z: np.ndarray) -> np.ndarray:
    sign = (z & 1).view(f"<i{z.dtype.itemsize}")
    return (z >> 1) ^ (-sign).view(z.dtype)


def _order(cols: np.ndarray) -> int:
    """How many times to difference ``cols`` (M, N): the order, up to :data:`MAX_ORDER`, whose
    zigzag codes have the fewest non-zero bytes on a few windows of consecutive samples (within
    a percent of the best order by the compressed size on the recorded plans)."""
    n = cols.shape[1]
    if n < 2:
        return 0
    width = min(n, _WINDOW)
    starts = np.unique(np.linspace(0, n - width, _WINDOWS).astype(int))
    sample = np.ascontiguousarray(np.concatenate([cols[:, a:a + width] for a in starts], axis=0))
    best, best_cost = 0, None
    for k in range(MAX_ORDER + 1):
        cost = int(np.count_nonzero(_zigzag(sample).view(np.uint8)))
        if best_cost is None or cost < best_cost:
            best, best_cost = k, cost
        elif cost > best_cost:
            break                               # past the best: more differences only add noise
        sample = _difference(sample)
    return best


def _ext_of_array(arr: np.ndarray) -> bytes:
    """The :data:`EXT_ARRAY_V1` data of a C-contiguous little-endian array of an allowed dtype
    (at most three arrays of its size alive at once, the body included)."""
    size = arr.dtype.itemsize
    shape = [int(s) for s in arr.shape]
    n, m = _columns(arr.size, shape)
    cols = arr.reshape(n, m).view(f"<u{size}").T              # (M, N): column by column
    order = _order(cols)
    codes = np.array(cols, order="C")                          # a copy: worked in place
    for _ in range(order):
        codes = _difference(codes)                            # unsigned: modulo 2 ** bits
    signed = codes.view(f"<i{size}")
    sign = signed >> (8 * size - 1)                           # zigzag, in place
    signed <<= 1
    signed ^= sign
    del sign
    body = codes.reshape(-1).view(np.uint8).reshape(-1, size).T.tobytes()   # byte-shuffled
    head = _EXT_HEAD.pack(arr.dtype.str.encode("ascii"), order, len(shape))
    return head + b"".join(_DIM.pack(s) for s in shape) + body


def _array_map_of_ext(data: bytes, limits: Limits) -> dict[str, Any]:
    """The wire map of one :data:`EXT_ARRAY_V1` value (bounded like a wire array)."""
    field = f"ext {EXT_ARRAY_V1}"
    if len(data) < _EXT_HEAD.size:
        raise DecodeError(field, f"{len(data)} bytes: too short for a stored array")
    dt_bytes, order, ndim = _EXT_HEAD.unpack_from(data)
    dt = dt_bytes.decode("ascii", "replace")
    if dt not in ALLOWED_DTYPES:
        raise DecodeError(f"{field}.dtype", f"{dt!r} is not one of {sorted(ALLOWED_DTYPES)}")
    if order > MAX_ORDER:
        raise DecodeError(f"{field}.order", f"{order} differences, more than {MAX_ORDER}")
    if ndim > limits.max_ndim:
        raise DecodeError(f"{field}.shape", f"{ndim} dimensions, more than {limits.max_ndim}")
    start = _EXT_HEAD.size + ndim * _DIM.size
    if len(data) < start:
        raise DecodeError(f"{field}.shape", f"{len(data)} bytes: too short for {ndim} dimensions")
    shape = [_DIM.unpack_from(data, _EXT_HEAD.size + i * _DIM.size)[0] for i in range(ndim)]
    count = math.prod(shape)
    if count > limits.max_array_elements:
        raise DecodeError(f"{field}.shape", f"{count} elements exceed the limit of "
                                            f"{limits.max_array_elements}")
    size = np.dtype(dt).itemsize
    if len(data) - start != count * size:
        raise DecodeError(f"{field}.data", f"{count} elements of {dt} need {count * size} "
                                           f"bytes, data has {len(data) - start}")
    n, m = _columns(count, shape)
    planes = np.frombuffer(data, dtype=np.uint8, offset=start).reshape(size, count)
    cols = _unzigzag(planes.T.copy().view(f"<u{size}").reshape(m, n))   # un-shuffled, (M, N)
    for _ in range(order):
        np.cumsum(cols, axis=1, dtype=cols.dtype, out=cols)   # modulo 2 ** bits, as made
    return {"dtype": dt, "shape": shape, "data": cols.T.tobytes()}


_MAP_ORDER = ["dtype", "shape", "data"]      # the key order array_to_map writes


def _to_stored(value: Any, limits: Limits) -> int:
    """Replace, in place, the long array maps inside ``value`` (a dict or list) by ext values
    that give back their exact wire bytes; how many were replaced.  Each replaced array's data
    is let go at once, so the payload's arrays are never held twice."""
    import msgpack  # see pack
    n = 0
    items = value.items() if isinstance(value, dict) else enumerate(value)
    for k, v in list(items):
        if is_array_map(v):
            if list(v) != _MAP_ORDER:                   # another encoder's key order: as received
                continue
            try:
                arr = array_from_map(v, "", limits=limits)
            except DecodeError:
                continue                                # left as received
            if arr.nbytes < STORED_MIN_BYTES:
                continue
            ext = _ext_of_array(arr)
            if _array_map_of_ext(ext, limits) != v:     # dtype, shape and data as they came
                continue
            value[k] = msgpack.ExtType(EXT_ARRAY_V1, ext)
            n += 1
        elif isinstance(v, (dict, list)):
            n += _to_stored(v, limits)
    return n


def stored_form(payload: bytes, limits: Limits = DEFAULT_LIMITS) -> bytes:
    """The stored form of a wire payload (module docstring): its long arrays as
    :data:`EXT_ARRAY_V1` values, from which :func:`wire_form` gives back ``payload`` bit for
    bit.  ``payload`` itself when it has none, does not decode, is not this codec's msgpack
    (packing what it decodes to would not give it back: another sender's float32, key order
    ...) or is longer than :data:`STORED_MAX_BYTES`.  Memory: about four times the payload at
    its peak (its decoded values, the msgpack packer's buffers, the stored bytes) besides the
    payload itself."""
    import msgpack  # see pack
    if not STORED_MIN_BYTES <= len(payload) <= STORED_MAX_BYTES:
        return payload
    try:
        value = unpack(payload, limits)
    except DecodeError:
        return payload
    if not isinstance(value, (dict, list)):
        return payload
    packer = msgpack.Packer(use_bin_type=True, autoreset=False)
    packer.pack(value)
    same = packer.getbuffer() == memoryview(payload)     # compared without a copy
    del packer
    if not same:
        return payload
    if not _to_stored(value, limits):
        return payload
    return msgpack.packb(value, use_bin_type=True)


def wire_form(payload: bytes | bytearray | memoryview, limits: Limits = DEFAULT_LIMITS) -> bytes:
    """The wire payload of a recorded one: its :data:`EXT_ARRAY_V1` values back as array
    maps, bit for bit what was received.  A payload without any (a wire payload, a recording of
    before the stored form) is returned as it is; one that is not msgpack raises
    :class:`DecodeError` (like :func:`unpack`)."""
    value, exts = _unpack(payload, limits, True)
    return pack(value) if exts else bytes(payload)


def _fmt_shape(shape: tuple[int | None, ...]) -> str:
    inner = ", ".join("N" if s is None else str(s) for s in shape)
    return f"({inner}{',' if len(shape) == 1 else ''})"
