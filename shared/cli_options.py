"""Command-line options shared by several commands, each declared here once.

Every ``deltaplan`` command (and ``python -m services.plc_sim``) adds its shared options with
these builders, so that one flag has one spelling and one meaning everywhere: ``-o`` is
``--out``, the recordings folder is ``--recordings``, ``--time-scale`` is the simulated PLC's
clock, ``--robot`` the robot config.  (The bus's ``--endpoint`` is
:func:`shared.bus.add_endpoint_option`.)  Only argparse and os at import time: the command
line's start-up stays that of the command run (tests/deltaplan/test_cli_imports.py).
"""
from __future__ import annotations

import argparse
import os
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from shared.config import RobotConfig

#: where the recorder writes, and ``deltaplan runs`` / ``trace`` read, when --recordings is not given
ENV_RECORDINGS = "DELTAPLAN_RECORDINGS"
DEFAULT_RECORDINGS = "recordings"
#: the simulated PLC's time scale when --time-scale is not given
ENV_TIME_SCALE = "DELTAPLAN_PLC_TIME_SCALE"

#: a parser or an argument group of one (both have ``add_argument``)
Adder = argparse.ArgumentParser | argparse._ArgumentGroup


def add_robot_option(parser: Adder, help: str | None = None) -> None:
    """``--robot FILE``: the robot config (TOML); default the shipped CIIRC RL5-1450."""
    parser.add_argument("--robot", metavar="FILE", default=None,
                        help=help or "robot config (TOML); default: the shipped CIIRC RL5-1450")


def robot_from_args(args: argparse.Namespace) -> RobotConfig:
    """The robot of ``--robot`` (the default robot without one), with the tool of ``--tool``
    selected where the command has that option (ConfigError, exit 2, for an unknown tool)."""
    from shared.config import load_robot
    robot = load_robot(getattr(args, "robot", None))
    if getattr(args, "tools", None):
        from shared.tools import read_tools
        robot = robot.with_tools(read_tools(args.tools))
    return robot.with_tool(getattr(args, "tool", None))


def add_tool_option(parser: Adder) -> None:
    """``--tool NAME``: the robot config's (or ``--tools FILE``'s) ``[tool.NAME]`` tool whose TCP
    the positions are; default the geometry's ``tool_length`` along the swivel arm
    (shared/tools.py).  ``--tools FILE``: a tools file of ``[tool.NAME]`` tables beside the
    robot config's."""
    parser.add_argument("--tool", metavar="NAME", default=None,
                        help="the robot config's [tool.NAME] tool whose TCP the positions are (default: "
                             "geometry.tool_length along the swivel arm)")
    parser.add_argument("--tools", metavar="FILE", default=None,
                        help="a tools file (TOML, [tool.NAME] tables: offset [m], rpy [rad]) beside the robot "
                             "config's tools")


def add_out_option(parser: Adder, *, metavar: str, help: str, **kwargs: Any) -> None:
    """``-o`` / ``--out``: where a command writes (a file or a folder, as ``metavar`` says);
    ``kwargs`` are ``required`` / ``default``."""
    parser.add_argument("-o", "--out", metavar=metavar, help=help, **kwargs)


def default_recordings() -> str:
    """The recordings folder when --recordings is not given: ``$DELTAPLAN_RECORDINGS`` or
    ``./recordings``."""
    return os.environ.get(ENV_RECORDINGS) or DEFAULT_RECORDINGS


def add_recordings_option(parser: Adder, help: str, *, default: str | None = None) -> None:
    """``--recordings DIR``: the recordings folder (``<DIR>/<robot>/<run>.mcap``).  ``default``
    None leaves the choice to :func:`default_recordings` when the command runs."""
    parser.add_argument("--recordings", metavar="DIR", default=default,
                        help=f"{help} (default ${ENV_RECORDINGS} or ./{DEFAULT_RECORDINGS})")


def positive_float(text: str) -> float:
    """An argparse ``type``: a finite float above 0 (else argparse's one-line error, exit 2)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (value > 0 and value != float("inf")):
        raise argparse.ArgumentTypeError(f"must be a positive finite number, got {text!r}")
    return value


def add_time_scale_option(parser: Adder) -> None:
    """``--time-scale F``: the simulated PLC's clock runs F times faster than the wall clock
    (default ``$DELTAPLAN_PLC_TIME_SCALE`` or 1); F must be positive and finite."""
    parser.add_argument("--time-scale", type=positive_float, metavar="F",
                        default=os.environ.get(ENV_TIME_SCALE) or "1",
                        help=f"run the simulated PLC's clock F times faster than the wall clock, "
                             f"for tests and demos (default ${ENV_TIME_SCALE} or 1); every time "
                             f"of its model (cycle, servo, stop, upload timeout) is simulated "
                             f"time, so the trace is the same as at 1")


#: where both ends of the PLC link find ``deltaplan certs``' folder when --certs is not given
ENV_PLC_CERTS = "DELTAPLAN_PLC_CERTS"
#: the words of the PLC security options for each end of the OPC UA link: the gateway (the
#: client) and the simulated PLC (the server)
_PLC_SECURITY_HELP: dict[str, dict[str, str]] = {
    "gateway": {
        "insecure": "no encryption, anonymous: for a simulated PLC on loopback only",
        "certs": f"directory made by deltaplan certs: gateway.der / gateway.key, trusts "
                 f"server.der (default ${ENV_PLC_CERTS})",
        "cert": "this gateway's certificate (DER or PEM)",
        "key": "this gateway's private key (PEM)",
        "trust": "trusted PLC certificate file or directory (repeatable)",
        "user": "PLC user name (default: %(default)s)",
        "password": "file whose first line is the PLC password (default: ${env})",
    },
    "server": {
        "insecure": "no encryption, anonymous access: for loopback demos only",
        "certs": "directory made by deltaplan certs: uses server.der / server.key and "
                 "trusts every other *.der in it (default $DELTAPLAN_PLC_CERTS, as the gateway)",
        "cert": "server certificate (DER or PEM)",
        "key": "server private key (PEM)",
        "trust": "trusted client certificate file or directory (repeatable)",
        "user": "accepted user name (default: %(default)s)",
        "password": "file whose first line is the password (default: ${env})",
    },
}


def add_plc_security_options(group: Adder, end: str) -> None:
    """The PLC link's security options (``--insecure``, ``--certs DIR``, ``--cert``, ``--key``,
    ``--trust`` (repeatable), ``--user``, ``--password-file``), one declaration for both ``end``\\ s
    of the link: ``"gateway"`` (the OPC UA client) or ``"server"`` (the simulated PLC); only the
    help words differ.  ``--certs`` defaults to ``$DELTAPLAN_PLC_CERTS``."""
    from pathlib import Path

    from shared.plc_interface import DEFAULT_USERNAME, PASSWORD_ENV
    words = _PLC_SECURITY_HELP[end]
    group.add_argument("--insecure", action="store_true", help=words["insecure"])
    group.add_argument("--certs", metavar="DIR", type=Path, default=os.environ.get(ENV_PLC_CERTS) or None,
                       help=words["certs"])
    group.add_argument("--cert", type=Path, default=None, help=words["cert"])
    group.add_argument("--key", type=Path, default=None, help=words["key"])
    group.add_argument("--trust", type=Path, action="append", default=[], help=words["trust"])
    group.add_argument("--user", default=DEFAULT_USERNAME, help=words["user"])
    group.add_argument("--password-file", type=Path, default=None,
                       help=words["password"].replace("{env}", PASSWORD_ENV))
