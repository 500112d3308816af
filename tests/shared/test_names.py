"""The one name rule (shared.names) wherever a name enters: keys built and parsed, the message
envelope, paths; and long values cut for display in every message and log line (errors.shorten)."""
import logging

import msgpack
import pytest

from shared import keys, names
from shared.codec import DecodeError
from shared.errors import ConfigError, DeltaplanError, InputError, PointError, SegmentError, ShortenFilter, shorten
from shared.messages import Status
from shared.registry import decode

#: '..' and '.', a slash, Zenoh's wildcards and verbatim chunk, whitespace and control
#: characters, empty, overlong, and unicode tricks: fullwidth dots and letters, a Cyrillic
#: look-alike, a zero-width space, a combining mark, a right-to-left override
BAD = ["..", ".", "...", "a/b", "../x", "*", "**", "$*", "@v", "a#", "q?", "a b", "tab\t", "nl\n", "",
       "x" * 129, "．．", "ｒｌ５", "rl5‐1450", "rоbot", "r\u200bx", "e\u0301", "\u202erun", "a.b", "%2e%2e",
       "a\x00b", None, 3, b"rl5"]
GOOD = ["rl5-1450", "plc_gateway", "segmenter-0of2", "x" * 128, "A_b-9", "-", "_"]


@pytest.mark.parametrize("bad", BAD, ids=repr)
def test_bad_names_are_refused_with_the_field_named(bad):
    with pytest.raises(names.InvalidName) as info:
        names.validate_name(bad, "robot")
    err = info.value
    assert err.field == "robot" and str(err).startswith("robot: ") and err.exit_code == 2
    assert len(str(err)) < 200 and "\n" not in str(err)
    assert not names.is_valid_name(bad) and not keys.is_valid_name(bad)


@pytest.mark.parametrize("good", GOOD + ["20261225T021034255Z-bfde6e"])  # the form of keys.new_run_id()
def test_good_names_pass(good):
    assert names.validate_name(good, "run") == good
    assert keys.parse_key(keys.run_key(good, good, "status")) == (good, good, "status", None)


@pytest.mark.parametrize("bad", [b for b in BAD if isinstance(b, str)], ids=repr)
def test_keys_refuse_bad_levels_when_built_and_parsed(bad):
    for build in (lambda: keys.run_key(bad, "r1", "status"), lambda: keys.run_key("rl5-1450", bad, "task"),
                  lambda: keys.alive_key("rl5-1450", bad), lambda: keys.progress_key(bad),
                  lambda: keys.stage_input(bad, "request"), lambda: keys.run_prefix("rl5-1450", bad)):
        with pytest.raises(keys.KeyExprError):
            build()
        with pytest.raises(names.InvalidName):
            build()
    for key in (f"deltaplan/{bad}/run/r1/status", f"deltaplan/rl5-1450/run/{bad}/status",
                f"deltaplan/{bad}/progress", f"deltaplan/rl5-1450/alive/{bad}"):
        assert keys.try_parse_key(key) is None, key


def test_the_dot_dot_key_of_the_issue_is_not_a_deltaplan_key():
    with pytest.raises(names.InvalidName, match=r"^robot: .*'\.\.'"):
        keys.parse_key("deltaplan/../run/X/status")


@pytest.mark.parametrize("field, bad", [("robot", ".."), ("run", "../x"), ("robot", "ｒ"), ("run", "a" * 200)])
def test_the_message_envelope_refuses_bad_names(field, bad):
    raw = msgpack.unpackb(Status(state="done", robot="rl5-1450", run="r1").to_msgpack())
    raw[field] = bad
    with pytest.raises(DecodeError) as info:
        decode(msgpack.packb(raw))
    assert info.value.context["field"] == field and len(str(info.value)) < 300


def test_contained_keeps_paths_inside_the_root(tmp_path):
    assert names.contained(tmp_path, "a", "b.mcap") == (tmp_path / "a" / "b.mcap").resolve()
    for parts in (("..",), ("a", "..", ".."), ("/etc",)):
        with pytest.raises(names.InvalidName, match="^path: leads out of"):
            names.contained(tmp_path, *parts)


# ============================================================================ cut for display

def test_shorten_keeps_short_values_and_cuts_long_ones_with_their_length():
    assert shorten("abc") == "abc" and shorten(3.5) == 3.5 and shorten(None) is None
    cut = shorten("N" * 1_000_000)
    assert len(cut) < 120 and "(1000000 chars)" in cut and cut.startswith("NNN") and cut.endswith("NNN")
    assert "(5000 bytes)" in shorten(b"x" * 5000)


def test_every_error_type_cuts_a_megabyte_value():
    big = "N" * 1_000_000
    errors = [PointError(big, "must be positive", field="v", value=big),
              SegmentError(big, "too short", value=big), ConfigError(big, "bad", big),
              InputError(f"{big} is bad", path="p.csv", row=2, column=big, value=big),
              DeltaplanError(f"free text {big}", detail=big), names.InvalidName("run", big, "bad")]
    for err in errors:
        assert len(str(err)) <= 2100, type(err)
        assert all(len(str(v)) < 400 for k, v in err.to_dict().items() if k != "message"), type(err)


def test_log_lines_cut_long_strings():
    big = "K" * 1_000_000
    record = logging.LogRecord("t", logging.WARNING, __file__, 1, "%s: not a key (%r, %d)", (big, [big], 7), None)
    ShortenFilter().filter(record)
    line = record.getMessage()
    assert len(line) < 1000 and line.endswith(", 7)") and "(1000000 chars)" in line
    record = logging.LogRecord("t", logging.WARNING, __file__, 1, f"inline {big}", None, None)
    ShortenFilter().filter(record)
    assert len(record.getMessage()) < 1500
