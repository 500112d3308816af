"""The typed confirmation before a command moves the robot (``plc-check --allow-motion``,
``stream --execute``): on a terminal the operator types :data:`CONFIRM_WORD`; ``--yes`` skips
it (tests, CI); without a terminal and without ``--yes`` the command refuses (InputError,
exit 2) before anything reaches the PLC."""
from __future__ import annotations

import sys

from shared.errors import InputError

#: what the operator types to allow a motion
CONFIRM_WORD = "MOVE"


def confirm_motion(flag: str, what: str, yes: bool) -> None:
    """Ask for :data:`CONFIRM_WORD` on stderr (stdout may be JSON), ``what`` the line saying
    what will move, ``flag`` the option that asked for motion; InputError when not typed, or
    without a terminal unless ``yes``."""
    if yes:
        return
    if not sys.stdin.isatty():
        raise InputError(f"{flag} needs a terminal to type {CONFIRM_WORD}, or --yes")
    print(f"{what}  Keep clear; e-stop at hand.", file=sys.stderr)
    print(f"type {CONFIRM_WORD} to go on: ", end="", file=sys.stderr, flush=True)
    answer = sys.stdin.readline()
    if answer.strip() != CONFIRM_WORD:
        raise InputError(f"not confirmed (typed {answer.strip()!r}, not {CONFIRM_WORD})")
