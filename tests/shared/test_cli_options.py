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
