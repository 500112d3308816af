"""The PLC link's security options, one declaration for the gateway
(``python -m services.plc_gateway``) and ``deltaplan plc-check``: Basic256Sha256
SignAndEncrypt with a user name and password (``--certs DIR`` or ``--cert`` / ``--key`` /
``--trust``), or an explicit ``--insecure``.  Light at import (argparse and shared/ only): the
OPC UA client is imported when the options are read back."""
from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import TYPE_CHECKING

from shared.errors import InputError
from shared.plc_interface import DEFAULT_USERNAME, PASSWORD_ENV, resolve_password

if TYPE_CHECKING:
    from services.plc_gateway.client import ClientSecurity

ENV_PLC_CERTS = "DELTAPLAN_PLC_CERTS"


def add_security_options(p: argparse.ArgumentParser) -> None:
    """The PLC link's security options (the gateway's, also ``deltaplan plc-check``'s): read
    back by :func:`security_from_args`."""
    s = p.add_argument_group("PLC security (Basic256Sha256 SignAndEncrypt + user name / password)")
    s.add_argument("--insecure", action="store_true",
                   help="no encryption, anonymous: for a simulated PLC on loopback only")
    s.add_argument("--certs", metavar="DIR", type=Path, default=os.environ.get(ENV_PLC_CERTS) or None,
                   help=f"directory made by deltaplan certs: gateway.der / gateway.key, trusts "
                        f"server.der (default ${ENV_PLC_CERTS})")
    s.add_argument("--cert", type=Path, default=None, help="this gateway's certificate (DER or PEM)")
    s.add_argument("--key", type=Path, default=None, help="this gateway's private key (PEM)")
    s.add_argument("--trust", type=Path, action="append", default=[],
                   help="trusted PLC certificate file or directory (repeatable)")
    s.add_argument("--user", default=DEFAULT_USERNAME, help="PLC user name (default: %(default)s)")
    s.add_argument("--password-file", type=Path, default=None,
                   help=f"file whose first line is the PLC password (default: ${PASSWORD_ENV})")


def security_from_args(args: argparse.Namespace) -> ClientSecurity | None:
    """The client's security from the options of :func:`add_security_options`, or None for an
    explicit --insecure (InputError naming what is missing)."""
    from services.plc_gateway.client import ClientSecurity

    explicit = args.cert or args.key or args.trust
    if args.insecure:
        if explicit:
            raise InputError("--insecure cannot be combined with certificate options")
        return None
    if explicit:
        if not (args.cert and args.key and args.trust):
            raise InputError("secure mode needs --cert, --key and at least one --trust "
                             "(or --certs DIR)")
        password = resolve_password(args.password_file)
        if not password:
            raise InputError(f"no PLC password: set ${PASSWORD_ENV} or pass --password-file FILE")
        sec = ClientSecurity(Path(args.cert), Path(args.key), tuple(Path(t) for t in args.trust),
                             args.user, password)
    elif args.certs:
        sec = ClientSecurity.from_dir(args.certs, username=args.user,
                                      password_file=args.password_file)
    else:
        raise InputError("secure mode needs --certs DIR (or --cert, --key and --trust); use "
                         "--insecure for a simulated PLC on loopback")
    for path in (sec.certificate, sec.private_key, *sec.trust):
        if not Path(path).exists():
            raise InputError("does not exist", path=str(path))
    return sec
