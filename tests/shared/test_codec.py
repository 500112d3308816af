import struct
import tracemalloc

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from shared.codec import (
    ALLOWED_DTYPES,
    EXT_ARRAY_V1,
    STORED_MIN_BYTES,
    DecodeError,
    EncodeError,
    Limits,
    array_from_map,
    array_to_map,
    decode_arrays,
    pack,
    stored_form,
    unpack,
    wire_form,
)

DTYPES = sorted(ALLOWED_DTYPES)


def _roundtrip(arr):
    raw = unpack(pack({"a": arr}))
    return array_from_map(raw["a"], "a")


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(DTYPES).flatmap(
    lambda dt: hnp.arrays(np.dtype(dt), hnp.array_shapes(min_dims=0, max_dims=3, min_side=0,
                                                          max_side=6))))
def test_array_roundtrip_every_dtype(arr):
    out = _roundtrip(arr)
    assert out.dtype == arr.dtype and out.shape == arr.shape
    assert np.array_equal(out, arr, equal_nan=arr.dtype.kind == "f")


def test_decoded_array_is_a_read_only_view_of_the_payload_bytes():
    arr = np.arange(12.0).reshape(3, 4)
    raw = unpack(pack({"a": arr}))
    data = raw["a"]["data"]
    out = array_from_map(raw["a"], "a")
    assert not out.flags.owndata and not out.flags.writeable
    assert np.shares_memory(out, np.frombuffer(data, dtype=np.uint8))


def test_encoding_normalises_byte_order_and_layout():
    big = np.arange(6, dtype=">f8").reshape(2, 3)
    assert array_to_map(big)["dtype"] == "<f8"
    assert np.array_equal(_roundtrip(big), big)
    strided = np.arange(20.0).reshape(4, 5)[:, ::2]
    assert np.array_equal(_roundtrip(strided), strided)
    fortran = np.asfortranarray(np.arange(6.0).reshape(2, 3))
    assert np.array_equal(_roundtrip(fortran), fortran)


@pytest.mark.parametrize("dtype", ["<f4", "<u8", "<c16", "<i2"])
def test_encoding_refuses_other_dtypes(dtype):
    with pytest.raises(EncodeError, match="dtype"):
        pack({"a": np.zeros(3, dtype=dtype)})


def test_plain_values_and_numpy_scalars():
    value = {"s": "é", "i": -3, "f": 1.5, "b": True, "n": None, "l": [1, [2]], "by": b"\x00\xff",
             "np": np.float64(2.5), "ni": np.int32(7), "nb": np.bool_(True), "t": (1, 2)}
    out = unpack(pack(value))
    assert out == {**value, "np": 2.5, "ni": 7, "nb": True, "t": [1, 2]}
    with pytest.raises(EncodeError, match="set"):
        pack({"x": {1, 2}})


def test_decode_arrays_generic():
    out = decode_arrays(unpack(pack({"x": [np.zeros((2, 2))], "y": {"z": np.ones(3, dtype="<i8")}})))
    assert out["x"][0].shape == (2, 2) and out["y"]["z"].dtype == np.dtype("<i8")


def _map(**kw):
    m = {"dtype": "<f8", "shape": [2], "data": b"\x00" * 16}
    m.update(kw)
    return m


@pytest.mark.parametrize("bad, field, words", [
    (_map(dtype="<f4"), "a.dtype", "not one of"),
    (_map(dtype=3), "a.dtype", "not one of"),
    (_map(shape=[3]), "a.data", "need 24 bytes, data has 16"),
    (_map(shape=[-2]), "a.shape[0]", "non-negative"),
    (_map(shape=[True, 2]), "a.shape[0]", "non-negative"),
    (_map(shape="2"), "a.shape", "list"),
    (_map(shape=[1] * 9, data=b"\x00" * 8), "a.shape", "at most 8"),
    (_map(data="text"), "a.data", "bin"),
    ({"dtype": "<f8", "shape": [2]}, "a", "missing ['data']"),
    ({**_map(), "extra": 1}, "a", "unexpected ['extra']"),
    ([1, 2], "a", "array map"),
    (_map(dtype="|b1", shape=[2], data=b"\x00\x02"), "a.data", "0 and 1"),
])
def test_bad_array_maps_name_the_field(bad, field, words):
    with pytest.raises(DecodeError) as info:
        array_from_map(bad, "a")
    assert info.value.field == field
    assert words in str(info.value)
    assert f"decode: {field}:" in str(info.value)


def test_array_requirements_of_a_field():
    m = {"dtype": "<f8", "shape": [2, 5], "data": b"\x00" * 80}
    assert array_from_map(m, "q", dtype="<f8", shape=(None, 5)).shape == (2, 5)
    with pytest.raises(DecodeError, match=r"q.shape: expected \(N, 3\), got \(2, 5\)"):
        array_from_map(m, "q", shape=(None, 3))
    with pytest.raises(DecodeError, match="q.dtype: expected <i8, got <f8"):
        array_from_map(m, "q", dtype="<i8")
    with pytest.raises(DecodeError, match="q.shape: expected 1 dimensions"):
        array_from_map(m, "q", shape=(None,))


def _peak_during(fn):
    tracemalloc.start()
    try:
        fn()
    finally:
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    return peak


def test_huge_array_header_does_not_allocate():
    fake = pack({"a": {"dtype": "<f8", "shape": [1 << 27], "data": b"\x00" * 8}})  # claims 1 GiB

    def go():
        with pytest.raises(DecodeError, match="elements exceed"):
            array_from_map(unpack(fake)["a"], "a")
    assert _peak_during(go) < 1 << 20
    # Under the element limit, the length check still comes before any allocation.
    lim = Limits(max_array_elements=1 << 28)

    def go2():
        with pytest.raises(DecodeError, match="need 1073741824 bytes, data has 8"):
            array_from_map(unpack(fake)["a"], "a", limits=lim)
    assert _peak_during(go2) < 1 << 20


@pytest.mark.parametrize("header", [
    b"\xc6" + struct.pack(">I", 1 << 30),          # bin 32 of 1 GiB
    b"\xdb" + struct.pack(">I", 1 << 30),          # str 32 of 1 GiB
    b"\xdd" + struct.pack(">I", 1 << 31),          # array 32 of 2**31 items
    b"\xdf" + struct.pack(">I", 1 << 31),          # map 32 of 2**31 pairs
])
def test_huge_msgpack_headers_do_not_allocate(header):
    payload = b"\x81\xa1a" + header + b"\x00" * 16

    def go():
        with pytest.raises(DecodeError, match="not valid msgpack"):
            unpack(payload)
    assert _peak_during(go) < 1 << 20


def test_limits():
    with pytest.raises(DecodeError, match="exceeds the limit of 100"):
        unpack(b"\xc4\xff" + b"\x00" * 255, Limits(max_message_bytes=100))
    with pytest.raises(DecodeError, match="not valid msgpack"):
        unpack(pack({"s": "x" * 50}), Limits(max_str_len=10))
    with pytest.raises(DecodeError, match="elements exceed the limit of 10"):
        array_from_map(unpack(pack({"a": np.zeros(11)}))["a"], "a",
                       limits=Limits(max_array_elements=10))


def test_ext_types_trailing_bytes_and_bad_keys_are_refused():
    with pytest.raises(DecodeError, match="not valid msgpack|ext"):
        unpack(msgpack.packb(msgpack.ExtType(5, b"abcd")))
    with pytest.raises(DecodeError, match="not valid msgpack|ext"):
        unpack(msgpack.packb(msgpack.Timestamp(1, 2)))
    with pytest.raises(DecodeError, match="trailing bytes"):
        unpack(pack(1) + pack(2))
    with pytest.raises(DecodeError, match="not valid msgpack"):
        unpack(msgpack.packb({1: 2}))
    with pytest.raises(DecodeError, match="not valid msgpack"):
        unpack(b"")


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=64))
def test_random_bytes_raise_only_decode_error(data):
    try:
        unpack(data)
    except DecodeError:
        pass


@settings(max_examples=100, deadline=None)
@given(st.binary(min_size=1, max_size=40), st.integers(0, 39))
def test_mutated_array_payload_raises_only_decode_error(noise, pos):
    good = bytearray(pack({"a": np.arange(4.0)}))
    pos = pos % len(good)
    good[pos:pos + len(noise)] = noise
    try:
        raw = unpack(bytes(good))
        if isinstance(raw, dict) and "a" in raw:
            array_from_map(raw["a"], "a")
    except DecodeError:
        pass


# --------------------------------------------------------------------------- the stored form

def _ext_values(value):
    """The ExtType values inside plain msgpack values (read without any ext hook)."""
    if isinstance(value, msgpack.ExtType):
        return [value]
    if isinstance(value, dict):
        return [e for v in value.values() for e in _ext_values(v)]
    if isinstance(value, list):
        return [e for v in value for e in _ext_values(v)]
    return []


def _raw_ext(payload):
    return _ext_values(msgpack.unpackb(payload, raw=False))


def test_the_stored_layout_of_a_small_array_by_hand():
    """[[1, 10], [3, 7], [5, 4]] (int64), its columns 1, 3, 5 and 10, 7, 4: once differenced
    1, 2, 2 and 10, -3, -3 (zigzag 2, 4, 4 and 20, 5, 5: six non-zero bytes), twice 1, 1, 0 and
    10, -13, 0 (zigzag 2, 2, 0 and 20, 25, 0: four), three times 1, 0, -1 and 10, -23, 13 (five):
    order 2, the first byte plane 02 02 00 14 19 00, the seven others zeros."""
    from shared.codec import _ext_of_array
    arr = np.array([[1, 10], [3, 7], [5, 4]], dtype="<i8")
    head = b"<i8" + bytes([2, 2]) + struct.pack("<QQ", 3, 2)
    body = bytes([2, 2, 0, 20, 25, 0]) + bytes(6) * 7
    assert _ext_of_array(arr) == head + body
    assert wire_form(msgpack.packb({"a": msgpack.ExtType(EXT_ARRAY_V1, head + body)})) == pack({"a": arr})


def test_long_arrays_are_stored_as_ext_values_and_come_back_bit_for_bit():
    t = np.arange(2000) * 0.001
    q = np.stack([np.sin(t + k) for k in range(5)], axis=1)
    small = np.array([0.0, -0.0, np.nan])
    payload = pack({"schema": "x/1", "t": t, "q": q, "small": small, "name": "a"})
    stored = stored_form(payload)
    ext = _raw_ext(stored)
    assert [e.code for e in ext] == [EXT_ARRAY_V1, EXT_ARRAY_V1]   # t and q; small stays a map
    assert len(stored) < len(payload)                               # 3 bytes of header less
    assert wire_form(stored) == payload
    assert wire_form(payload) == payload                            # nothing stored: as it is
    import zstandard
    z = zstandard.ZstdCompressor(level=3)
    assert len(z.compress(stored)) < 0.7 * len(z.compress(payload))


@settings(max_examples=80, deadline=None)
@given(st.sampled_from(DTYPES).flatmap(
    lambda dt: hnp.arrays(np.dtype(dt), hnp.array_shapes(min_dims=0, max_dims=3, min_side=0,
                                                          max_side=40),
                          elements=None if dt != "<f8" else st.floats(allow_nan=True,
                                                                      allow_infinity=True))))
def test_stored_form_round_trips_every_dtype_and_shape(arr):
    """Any bit pattern (NaN, -0.0, inf, wrapping differences) of any allowed dtype and shape;
    the arrays are tiled to pass the stored threshold."""
    big = np.tile(arr.reshape(-1), max(1, -(-STORED_MIN_BYTES // max(1, arr.nbytes)))) \
        if arr.size else arr
    payload = pack({"a": arr, "b": big.reshape(-1, *arr.shape[1:]) if arr.ndim and arr.size else big})
    stored = stored_form(payload)
    assert wire_form(stored) == payload
    back = unpack(stored, stored=True)
    for key, want in (("a", arr), ("b", big)):
        got = array_from_map(back[key], key)
        assert got.dtype == want.dtype and got.size == want.size
        assert got.tobytes() == np.ascontiguousarray(want).tobytes()
    if big.nbytes >= STORED_MIN_BYTES:
        assert _raw_ext(stored)


def test_the_wire_refuses_stored_arrays_and_the_reader_takes_only_its_own_ext():
    stored = stored_form(pack({"a": np.arange(1000.0)}))
    with pytest.raises(DecodeError, match="ext types are not allowed.*wire_form"):
        unpack(stored)
    assert np.array_equal(array_from_map(unpack(stored, stored=True)["a"], "a"), np.arange(1000.0))
    with pytest.raises(DecodeError, match="ext type 5 is not allowed"):
        unpack(msgpack.packb({"a": msgpack.ExtType(5, b"abcd")}), stored=True)
    for ts in (msgpack.Timestamp(1, 2), [msgpack.Timestamp(1, 2)], {"t": msgpack.Timestamp(1, 2)}):
        with pytest.raises(DecodeError, match="timestamp"):
            unpack(msgpack.packb(ts), stored=True)


@pytest.mark.parametrize("data, field, words", [
    (b"<f", "ext 1", "too short"),
    (b"<f4" + bytes([0, 1]) + struct.pack("<Q", 1) + bytes(4), "ext 1.dtype", "not one of"),
    (b"<f8" + bytes([9, 1]) + struct.pack("<Q", 1) + bytes(8), "ext 1.order", "9 differences"),
    (b"<f8" + bytes([0, 9]), "ext 1.shape", "9 dimensions"),
    (b"<f8" + bytes([0, 2]) + struct.pack("<Q", 2), "ext 1.shape", "too short for 2 dimensions"),
    (b"<f8" + bytes([0, 1]) + struct.pack("<Q", 3) + bytes(16), "ext 1.data", "need 24 bytes, data has 16"),
    (b"<f8" + bytes([0, 2]) + struct.pack("<QQ", 2**40, 2**40), "ext 1.shape", "exceed the limit"),
])
def test_a_bad_stored_array_names_what_is_wrong(data, field, words):
    with pytest.raises(DecodeError, match=words) as err:
        unpack(msgpack.packb({"a": msgpack.ExtType(EXT_ARRAY_V1, data)}), stored=True)
    assert err.value.field == field


def test_a_payload_that_would_not_come_back_the_same_is_kept_as_received():
    """A sender's msgpack other than this codec's (a float32 number): re-packed it would be a
    float64, so the stored form keeps the bytes received."""
    arr = np.arange(1000.0)
    payload = msgpack.packb({"x": 0.5, "a": {"dtype": "<f8", "shape": [1000],
                                              "data": arr.tobytes()}}, use_single_float=True)
    assert stored_form(payload) is payload
    assert stored_form(b"not msgpack at all" * 100) == b"not msgpack at all" * 100


@settings(max_examples=100, deadline=None)
@given(st.binary(min_size=1, max_size=40), st.integers(0, 10_000))
def test_a_mutated_stored_payload_raises_only_decode_error(noise, pos):
    good = bytearray(stored_form(pack({"a": np.arange(300.0), "b": np.arange(300)})))
    pos = pos % len(good)
    good[pos:pos + len(noise)] = noise
    try:
        raw = unpack(bytes(good), stored=True)
        if isinstance(raw, dict):
            for v in raw.values():
                array_from_map(v, "v")
    except DecodeError:
        pass


def test_another_key_order_or_a_payload_over_the_bound_is_kept_as_received(monkeypatch):
    arr = np.arange(1000.0)
    other = msgpack.packb({"a": {"shape": [1000], "dtype": "<f8", "data": arr.tobytes()}})
    assert stored_form(other) is other                 # re-packed it would be dtype, shape, data
    payload = pack({"a": arr})
    assert stored_form(payload) != payload
    import shared.codec as codec
    monkeypatch.setattr(codec, "STORED_MAX_BYTES", len(payload) - 1)
    assert stored_form(payload) is payload


def test_the_stored_form_holds_at_most_five_times_the_payload():
    """A 3 MB payload of five long float64 arrays (a plan's size): tracemalloc's peak while it
    is stored, the payload itself not counted."""
    t = np.arange(75_000) * 1e-3
    payload = pack({f"a{k}": np.sin(t * (k + 1)) for k in range(5)})
    assert 2.9e6 < len(payload) < 3.1e6
    tracemalloc.start()
    try:
        stored = stored_form(payload)
        _cur, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert stored != payload and wire_form(stored) == payload
    assert peak <= 5 * len(payload)
