"""The simulated PLC's deliberate breakages (for the tests of ``deltaplan plc-check``) are
test-only: hidden from ``--help``, unknown names refused with one line and exit 2."""
from __future__ import annotations

import pytest

from shared.config import load_robot

from services.plc_sim.__main__ import build_parser, main
from services.plc_sim.model import BREAKS, PlcParams


def test_breakages_are_hidden_from_help_and_unknown_ones_refused(capsys):
    assert "--break" not in build_parser().format_help()
    assert main(["--insecure", "--break", "nope"]) == 2
    err = capsys.readouterr().err
    assert err == f"error: unknown breakage 'nope' (known: {', '.join(BREAKS)})\n"
    with pytest.raises(ValueError, match="unknown breakage"):
        PlcParams.from_robot(load_robot(None), breaks=frozenset({"States"}))
    assert PlcParams.from_robot(load_robot(None)).breaks == frozenset()
