"""The PLC link's security options, one declaration for the gateway
(``python -m services.plc_gateway``) and ``deltaplan plc-check``: Basic256Sha256
SignAndEncrypt with a user name and password (``--certs DIR`` or ``--cert`` / ``--key`` /
``--trust``), or an explicit ``--insecure``.  Light at import (argparse and shared/ only): the
OPC UA client is imported when the options are read back."""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from shared.cli_options import add_plc_security_options
from shared.errors import InputError
from shared.plc_interface import PASSWORD_ENV, resolve_password

if TYPE_CHECKING:
    from services.plc_gateway.client import ClientSecurity



def add_security_options(p: argparse.ArgumentParser) -> None:
    """The PLC link's security options (the gateway's, also ``deltaplan plc-check``'s): declared
    once for both ends of the link (:func:`shared.cli_options.add_plc_security_options`), read
    back by :func:`security_from_args`."""
    s = p.add_argument_group("PLC security (Basic256Sha256 SignAndEncrypt + user name / password)")
    add_plc_security_options(s, "gateway")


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
