"""shared.cli_options: the shared flags, declared once."""
import argparse

import pytest

from shared import cli_options


def _parser(*builders):
    p = argparse.ArgumentParser(prog="t", exit_on_error=False)
    for build in builders:
        build(p)
    return p


@pytest.mark.parametrize("text, want", [("1", 1.0), ("0.25", 0.25), ("1e3", 1000.0)])
def test_positive_float_takes_positive_finite_numbers(text, want):
    assert cli_options.positive_float(text) == want


@pytest.mark.parametrize("text", ["0", "-2", "nan", "inf", "-inf", "", "fast"])
def test_positive_float_refuses_the_rest_naming_the_value(text):
    with pytest.raises(argparse.ArgumentTypeError, match=repr(text).replace("(", r"\(")):
        cli_options.positive_float(text)


def test_time_scale_defaults_to_the_environment_then_1(monkeypatch):
    monkeypatch.delenv(cli_options.ENV_TIME_SCALE, raising=False)
    assert _parser(cli_options.add_time_scale_option).parse_args([]).time_scale == 1.0
    monkeypatch.setenv(cli_options.ENV_TIME_SCALE, "8")
    assert _parser(cli_options.add_time_scale_option).parse_args([]).time_scale == 8.0
    assert _parser(cli_options.add_time_scale_option).parse_args(["--time-scale", "3"]).time_scale == 3.0


def test_out_is_o_and_recordings_defaults_to_the_environment(monkeypatch, tmp_path):
    p = _parser(lambda p: cli_options.add_out_option(p, metavar="DIR", help="h"),
                lambda p: cli_options.add_recordings_option(p, "where"))
    assert p.parse_args(["-o", "x"]).out == p.parse_args(["--out", "x"]).out == "x"
    assert p.parse_args([]).recordings is None
    monkeypatch.delenv(cli_options.ENV_RECORDINGS, raising=False)
    assert cli_options.default_recordings() == "recordings"
    monkeypatch.setenv(cli_options.ENV_RECORDINGS, str(tmp_path))
    assert cli_options.default_recordings() == str(tmp_path)


def test_the_plc_security_options_are_one_declaration_for_both_ends(monkeypatch, tmp_path):
    """The gateway's and the simulated PLC's security options (shared.cli_options) have one
    spelling and one meaning: the same flags and defaults, only the help words differ."""
    from shared.cli_options import ENV_PLC_CERTS, add_plc_security_options
    from shared.plc_interface import DEFAULT_USERNAME

    from services.plc_gateway.__main__ import build_parser as gateway_parser
    from services.plc_sim.__main__ import build_parser as sim_parser

    monkeypatch.setenv(ENV_PLC_CERTS, str(tmp_path))
    flags = ["--insecure", "--certs", "--cert", "--key", "--trust", "--user", "--password-file"]
    for end, parser in (("gateway", gateway_parser), ("server", sim_parser)):
        p = argparse.ArgumentParser()
        add_plc_security_options(p, end)
        args = p.parse_args(["--trust", "a", "--trust", "b"])
        assert (args.insecure, args.certs, args.cert, args.key, args.user, args.password_file) == (
            False, tmp_path, None, None, DEFAULT_USERNAME, None)
        assert [str(t) for t in args.trust] == ["a", "b"]
        full = parser()
        assert all(f in full._option_string_actions for f in flags)
        assert full.parse_args([]).certs == tmp_path
