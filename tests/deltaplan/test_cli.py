"""The command line as one family: ``--version``, plain help texts, one meaning per flag.

Every subcommand's parser is built (``build_parser(every=True)``) and walked: its help must be
plain text, and a flag that two commands share must be the same flag (``-o`` is ``--out``, the
recordings folder ``--recordings``, a simulated PLC's clock ``--time-scale``)."""
import argparse
import re
import subprocess
import sys
import tomllib

import pytest

from deltaplan.cli import build_parser, main, plain
from services.plc_sim.__main__ import build_parser as plc_sim_parser
from tests.conftest import REPO

#: rst literals and roles, markdown code and bold (``deltaplan/**``, a key pattern, is none)
MARKUP = re.compile(r"``|`[^`\s][^`]*`|:[a-z]+:`|\*\*[^*\s/][^*]*\*\*")


def _parsers():
    """(name, parser) of deltaplan, every subcommand and the simulated PLC's entry point."""
    top = build_parser(every=True)
    sub = next(a for a in top._actions if isinstance(a, argparse._SubParsersAction))
    return [("deltaplan", top), *sub.choices.items(), ("plc_sim", plc_sim_parser())]


def _options(parser):
    """option string -> its action, help not suppressed (what --help shows)."""
    return {s: a for a in parser._actions if a.help != argparse.SUPPRESS for s in a.option_strings}


def test_version_is_the_packages_on_stdout_and_exits_0():
    want = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["version"]
    for flag in ("--version", "-V"):
        p = subprocess.run([sys.executable, "-m", "deltaplan", flag], cwd=REPO, capture_output=True,
                           text=True, timeout=60)
        assert (p.returncode, p.stdout, p.stderr) == (0, f"deltaplan {want}\n", ""), flag


def test_every_help_text_is_plain_text():
    for name, parser in _parsers():
        text = parser.format_help()
        found = MARKUP.findall(text)
        assert not found, f"{name} --help has markup {found}:\n{text}"


def test_plain_drops_docstring_markup_and_keeps_the_text():
    assert plain("``deltaplan fk IN.csv`` and :func:`shared.x` or `y`, **z**") == \
        "deltaplan fk IN.csv and shared.x or y, z"
    assert plain("keys deltaplan/** stay") == "keys deltaplan/** stay"
    assert plain(None) is None


def test_one_meaning_per_flag_across_commands():
    seen = {}
    for name, parser in _parsers():
        opts = _options(parser)
        for flag, action in opts.items():
            if flag == "-o":
                assert "--out" in action.option_strings, f"{name}: -o is {action.option_strings}"
            if flag == "--out":
                assert "-o" in action.option_strings, f"{name}: --out without -o"
            assert flag not in ("--output", "--recording-dir", "--rec", "--timescale"), (name, flag)
            if action.dest in ("recordings", "time_scale", "robot", "out"):
                seen.setdefault(action.dest, set()).add(tuple(action.option_strings))
    # each of these concepts is spelt one way wherever it appears
    assert seen["recordings"] == {("--recordings",)}
    assert seen["time_scale"] == {("--time-scale",)}
    assert seen["robot"] == {("--robot",)}
    assert seen["out"] == {("-o", "--out")}


@pytest.mark.parametrize("command", ["up", "demo", "plc_sim"])
def test_every_command_that_starts_a_simulated_plc_takes_time_scale(command):
    parser = dict(_parsers())[command]
    assert "--time-scale" in _options(parser)
    args, _ = parser.parse_known_args(["--time-scale", "4"])
    assert args.time_scale == 4.0


@pytest.mark.parametrize("bad", ["0", "-1", "nan", "inf", "x"])
@pytest.mark.parametrize("command", [["up"], ["demo"]])
def test_a_bad_time_scale_is_one_line_and_exit_2(command, bad, capsys):
    with pytest.raises(SystemExit) as exc:
        main([*command, "--time-scale", bad])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "--time-scale" in err[-1] and repr(bad) in err[-1], err


def test_up_hands_its_time_scale_to_the_simulated_plc():
    from deltaplan.supervisor import SERVICES, Options
    args = build_parser("up").parse_args(["up", "--time-scale", "2.5"])
    plc_sim = next(s for s in SERVICES if s.name == "plc_sim")
    opts = Options(endpoint="tcp/127.0.0.1:7447", robot_file=None, robot="rl5-1450", recordings="/r",
                   plc_endpoint="opc.tcp://127.0.0.1:4840", plc_time_scale=args.time_scale)
    argv = plc_sim.args(opts)
    assert argv[argv.index("--time-scale") + 1] == "2.5"
    # what the simulated PLC's own parser makes of it
    assert plc_sim_parser().parse_args(argv).time_scale == 2.5
    without = plc_sim.args(Options(endpoint="e", robot_file=None, robot="r", recordings="/r",
                                   plc_endpoint="opc.tcp://127.0.0.1:4840"))
    assert "--time-scale" not in without


def test_endpoint_is_the_zenoh_router_everywhere_and_plc_endpoint_the_plc():
    """--endpoint names the Zenoh router in every command; an OPC UA URL is --plc-endpoint
    (up, and the simulated PLC, whose former --endpoint stays a hidden alias)."""
    for name, parser in _parsers():
        opts = _options(parser)
        if "--endpoint" in opts:
            assert "Zenoh" in opts["--endpoint"].help, (name, opts["--endpoint"].help)
        if "--plc-endpoint" in opts:
            assert "OPC UA" in opts["--plc-endpoint"].help, (name, opts["--plc-endpoint"].help)
    sim = plc_sim_parser()
    url = "opc.tcp://127.0.0.1:4999"
    assert sim.parse_args(["--plc-endpoint", url]).endpoint == sim.parse_args(["--endpoint", url]).endpoint == url
