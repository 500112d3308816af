"""``deltaplan certs [--out DIR] [--names server,gateway,...]``: make self-signed OPC UA
application certificates and keys (no CA) for the PLC server and its clients, and print
where they are and how each side trusts the other.

``deltaplan certs --zenoh [--out certs/zenoh] [--names ...]``: the Zenoh TLS set instead: a CA,
the router's certificate and one client certificate per identity (docs/security.md); run again
with new ``--names`` to add identities signed by the same CA."""
from __future__ import annotations

import argparse

from shared.certs import (
    DEFAULT_NAMES,
    ZENOH_IDENTITIES,
    common_name,
    default_hosts,
    fingerprint,
    load_certificate,
    write_cert_set,
    write_zenoh_set,
)
from shared.cli_options import add_out_option


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("certs", description="Make an RSA-2048 key and a self-signed OPC UA "
                                            "application certificate (URI urn:deltaplan:<name>) "
                                            "per name.")
    add_out_option(p, metavar="DIR", default=None,
                   help="output directory (default: certs, with --zenoh certs/zenoh)")
    p.add_argument("--names", default=None,
                   help="comma-separated application names (default: "
                        f"{','.join(DEFAULT_NAMES)}; with --zenoh the identities "
                        f"{','.join(ZENOH_IDENTITIES)})")
    p.add_argument("--hosts", default=None,
                   help="comma-separated DNS names / IP addresses for subjectAltName "
                        f"(default: {','.join(default_hosts())}; with --zenoh also router)")
    p.add_argument("--zenoh", action="store_true",
                   help="make the Zenoh TLS set: a CA, the router's certificate and a client "
                        "certificate per identity (its CN), for tls/ endpoints")
    p.add_argument("--days", type=int, default=365, help="validity in days (default: 365)")
    p.add_argument("--force", action="store_true", help="replace existing files")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.zenoh:
        return run_zenoh(args)
    args.out = args.out or "certs"
    names = [n.strip() for n in (args.names or ",".join(DEFAULT_NAMES)).split(",") if n.strip()]
    hosts = [h.strip() for h in args.hosts.split(",") if h.strip()] if args.hosts else None
    written = write_cert_set(args.out, names, hosts=hosts, days=args.days, overwrite=args.force)
    print(f"certificates in {args.out}/ (keys are mode 0600; keep them private)")
    for f in written:
        fp = fingerprint(load_certificate(f.cert_der))
        print(f"  {f.name}: cert {f.cert_der} (+ {f.cert_pem.name}), key {f.key}, uri {f.uri}, "
              f"sha256 {fp[:16]}...")
    if len(written) >= 2:
        server, clients = written[0], written[1:]
        trust_clients = " ".join(f"--trust {c.cert_der}" for c in clients)
        print(f"server side: --cert {server.cert_der} --key {server.key} {trust_clients}")
        for c in clients:
            print(f"{c.name} side: cert {c.cert_der}, key {c.key}, trust {server.cert_der}")
    return 0


def run_zenoh(args: argparse.Namespace) -> int:
    out = args.out or "certs/zenoh"
    names = [n.strip() for n in (args.names or ",".join(ZENOH_IDENTITIES)).split(",") if n.strip()]
    hosts = [h.strip() for h in args.hosts.split(",") if h.strip()] if args.hosts else None
    written = write_zenoh_set(out, names, hosts=hosts, days=args.days, overwrite=args.force)
    print(f"Zenoh TLS certificates in {out}/ (keys are mode 0600; ca.key signs, keep it off "
          f"the hosts)")
    for f in written:
        cert = load_certificate(f.cert)
        print(f"  {f.name}: cert {f.cert}, key {f.key}, CN {common_name(cert)!r}, "
              f"sha256 {fingerprint(cert)[:16]}...")
    print(f"each host gets ca.pem and its identities' .pem / .key; then "
          f"DELTAPLAN_TLS_DIR={out} DELTAPLAN_ENDPOINT=tls/<router>:7447")
    return 0
