"""Fuzzing the robot config loader (shared.config: load_robot on files, parse_robot on documents).

Every input either loads into a RobotConfig whose every number is finite and within its rules,
or raises ConfigError with a one-line message; nothing else, within 2 s.  Inputs: the shipped
default document with one value replaced, deleted or added anywhere in its tree; its text with
tokens replaced, lines deleted or duplicated, truncated or spliced with junk; nesting bombs;
random text and bytes.
"""
from __future__ import annotations

import copy
import os
import tempfile
import tomllib

from hypothesis import given
from hypothesis import strategies as st

from shared.config import RobotConfig, default_robot_text, load_robot, parse_robot
from shared.errors import ConfigError

from tests.fuzz._support import assert_finite, check_error, fuzz, outcome

_TMP = tempfile.mkdtemp(prefix="deltaplan-fuzz-config-")
TEXT = default_robot_text()
DOC = tomllib.loads(TEXT)


def _paths(node, prefix=()):
    """Every (container path, key) of a parsed TOML tree."""
    out = []
    if isinstance(node, dict):
        for k, v in node.items():
            out.append(prefix + (k,))
            out += _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out.append(prefix + (i,))
            out += _paths(v, prefix + (i,))
    return out


PATHS = _paths(DOC)

HUGE_INTS = st.sampled_from([2**63 - 1, -2**63, 2**64, 10**400, -10**400])  # repr of 10**5000 fails
TOML_SCALARS = st.one_of(
    st.floats(), st.integers(), HUGE_INTS, st.booleans(), st.text(max_size=10),
    st.sampled_from([0, 0.0, -0.0, 1, -1, 1e-300, 5e-324, 1e308, "rad", "deg", "", "a/b", "*"]),
    st.datetimes(), st.dates(), st.times())
TOML_VALUES = st.recursive(TOML_SCALARS, lambda inner: st.lists(inner, max_size=4)
                           | st.dictionaries(st.text(max_size=6), inner, max_size=3), max_leaves=8)


def _check(result, err) -> None:
    if err is not None:
        check_error(err)
        return
    assert isinstance(result, RobotConfig)
    assert_finite(result, "robot")
    g = result.geometry
    assert min(g.r0, g.l1, g.l2, g.r3, g.r4, g.h4, g.r5) > 0 and g.tool_length >= 0
    for ax in result.axes:
        assert ax.position[0] < ax.position[1] and min(ax.velocity, ax.acceleration, ax.jerk) > 0
    assert min(result.tcp.velocity, result.tcp.acceleration, result.tcp.jerk, result.cycle) > 0
    assert result.workzone.sphere_radius > 0
    assert all(m.gear != 0 and m.unit in ("rad", "deg") for m in result.machine)


def _load_bytes(data: bytes) -> None:
    path = os.path.join(_TMP, "robot.toml")
    with open(path, "wb") as fh:
        fh.write(data)
    _check(*outcome(lambda: load_robot(path), (ConfigError,)))


@st.composite
def mutated_documents(draw):
    doc = copy.deepcopy(DOC)
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(PATHS))
        parent = doc
        try:
            for k in path[:-1]:
                parent = parent[k]
            key = path[-1]
            op = draw(st.sampled_from(["replace", "replace", "replace", "delete", "add"]))
            if op == "replace":
                parent[key] = draw(TOML_VALUES)
            elif op == "delete":
                del parent[key]
            elif isinstance(parent, dict):
                parent[draw(st.text(max_size=6))] = draw(TOML_VALUES)
            elif isinstance(parent, list):
                parent.append(draw(TOML_VALUES))
        except (KeyError, IndexError, TypeError):
            pass  # an earlier mutation removed or replaced this path
    if draw(st.integers(0, 19)) == 0:
        doc = draw(st.one_of(TOML_VALUES, st.just({}), st.just({"robot": []})))
    return doc


@fuzz(800)
@given(mutated_documents())
def test_mutated_documents_parse_or_raise_config_error(doc):
    _check(*outcome(lambda: parse_robot(doc, "fuzz"), (ConfigError,)))


NASTY_TOKENS = st.sampled_from([
    "nan", "-nan", "inf", "-inf", "+inf", "1e400", "-1e400", "1" + "0" * 400, "1" + "0" * 5000,
    "9223372036854775808", "0x7fffffffffffffff", "0o777", "0b101", "1_000", "1979-05-27",
    "07:32:00", "1979-05-27T07:32:00Z", "true", '"x"', "'x'", '"""x"""', "[]", "[1, 2]", "{}",
    "{ a = 1 }", "[" * 2000 + "]" * 2000, "{a=" * 2000 + "1" + "}" * 2000, "", "=", "\x00", "\ud800",
    "-0", "-0.0", "0", "1e-320", "1.5", "[1e400, 0, 0]", "[0, 0]", '["a", 1]',
])
LINES = TEXT.splitlines()


@st.composite
def mutated_texts(draw) -> str:
    lines = list(LINES)
    for _ in range(draw(st.integers(1, 3))):
        i = draw(st.integers(0, len(lines) - 1))
        op = draw(st.sampled_from(["value", "value", "value", "delete", "duplicate", "junk"]))
        if op == "value" and "=" in lines[i]:
            key = lines[i].split("=", 1)[0]
            lines[i] = f"{key}= {draw(NASTY_TOKENS)}"
        elif op == "delete":
            del lines[i]
        elif op == "duplicate":
            lines.insert(i, lines[i])
        else:
            lines.insert(i, draw(st.one_of(NASTY_TOKENS, st.text(max_size=20))))
    text = "\n".join(lines)
    if draw(st.integers(0, 9)) == 0:
        text = text[:draw(st.integers(0, len(text)))]
    return text


@fuzz(400)
@given(mutated_texts(), st.sampled_from(["utf-8", "utf-16", "latin-1"]))
def test_mutated_files_load_or_raise_config_error(text, encoding):
    _load_bytes(text.encode(encoding, errors="surrogatepass" if encoding == "utf-8" else "replace"))


@fuzz(300)
@given(st.binary(max_size=200) | st.text(max_size=200).map(lambda s: s.encode("utf-8", "surrogatepass")))
def test_random_files_load_or_raise_config_error(data):
    _load_bytes(data)
    _load_bytes(TEXT.encode()[:len(TEXT) // 2] + data)


@fuzz(40)
@given(st.integers(1, 200_000), st.sampled_from(["[", "{a=", "[{a="]))
def test_nesting_bombs_raise_config_error(depth, opener):
    closer = {"[": "]", "{a=": "}", "[{a=": "}]"}[opener]
    _load_bytes(("a = " + opener * depth + "1" + closer * depth + "\n").encode())
