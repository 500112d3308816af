"""``deltaplan console [--host H] [--port P] [--endpoint E] [--robot FILE] [--recordings DIR]
[--password-file FILE] [--require-login] [--tls-cert PEM --tls-key PEM]``: the web console on
its own (``deltaplan up`` starts it with the rest of the stack).

``deltaplan console --set-password --password-file FILE [--user NAME] [--role viewer|operator]``
adds a user (or changes its password) in the console's credentials file: a salted scrypt hash,
the password read from the terminal (twice) or from the first line of stdin.  See
docs/security.md, "The console"."""
from __future__ import annotations

import argparse

from services.console.server import add_options, run_from_args


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("console")
    add_options(p)
    p.set_defaults(func=run_from_args)
