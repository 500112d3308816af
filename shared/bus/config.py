"""The Zenoh configuration of deltaplan: endpoints, client and router configs, TLS settings
and the identity of a process (docs/security.md)."""
from __future__ import annotations

import argparse
import json
import os
import re
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import zenoh

from shared.bus.policy import access_policy
from shared.errors import InputError, TransportError

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
ENV_ENDPOINT = "DELTAPLAN_ENDPOINT"
CONNECT_TIMEOUT_MS = 1500
#: How long a put with congestion control BLOCK may wait for room in a link's queue before
#: Zenoh closes that link (and drops what it holds) [us].  The router keeps Zenoh's 5 s, so a
#: consumer that stops reading (SIGSTOP, a hung process) is cut off by the router after 5 s;
#: the clients wait four times as long, so the backpressure that a stalled consumer (or two at
#: once: the router waits for each in turn) propagates through the router to every publisher
#: does not close a publisher's link first (with 5 s on both sides a stage's outputs queued in
#: its own link were silently lost: tests/load, docs/reliability.md).  The price: a put blocks
#: up to 20 s while the router itself does not read (stalled; a dead one closes the link).
ROUTER_BLOCK_CLOSE_US = 5_000_000
CLIENT_BLOCK_CLOSE_US = 20_000_000
#: How a link that goes silent (a cable pulled, a host's network down) is noticed and how soon
#: it is made again (docs/deployment.md, "Lost links").  The lease a process announces is how
#: long its peer waits for a word from it before closing the session; it sends ``KEEP_ALIVE``
#: keep-alives per lease, so a quiet link is never taken for a dead one.  The router announces
#: 3 s: a client that hears nothing from it for 3 s closes its session, and when the link
#: returns it connects again on a fresh connection, instead of waiting (up to Zenoh's 10 s)
#: for the old connection, whose TCP retransmission timer has backed off to seconds.  The
#: clients announce Zenoh's 10 s, so the router keeps a silent client's session for 10 s: while
#: the router waits up to :data:`ROUTER_BLOCK_CLOSE_US` for a stalled consumer it stops reading
#: the other clients, and with 3 s it closed healthy ones and lost their messages
#: (tests/load/test_backpressure.py failed).  A client whose session closed connects again after
#: ``RETRY_INIT_MS``, then at most every ``RETRY_MAX_MS`` (Zenoh's 1 s growing to 4 s); a router
#: meshed with ``--connect`` likewise.  Measured across hosts: tests/multihost/test_four_hosts.py.
ROUTER_LEASE_MS = 3000
CLIENT_LEASE_MS = 10000
KEEP_ALIVE = 4
RETRY_INIT_MS = 250
RETRY_MAX_MS = 1000
ENDPOINT_RE = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream)/.+$")
ENV_TLS_DIR = "DELTAPLAN_TLS_DIR"
ENV_IDENTITY = "DELTAPLAN_IDENTITY"
DEFAULT_IDENTITY = "operator"


def resolve_endpoint(endpoint: str | None = None) -> str:
    """``endpoint`` if given, else ``$DELTAPLAN_ENDPOINT``, else ``tcp/127.0.0.1:7447``."""
    ep = endpoint or os.environ.get(ENV_ENDPOINT) or DEFAULT_ENDPOINT
    return validate_endpoint(ep)


def validate_endpoint(endpoint: str) -> str:
    if not isinstance(endpoint, str) or not ENDPOINT_RE.match(endpoint.strip()):
        raise TransportError(f"endpoint {endpoint!r} is not a Zenoh locator such as "
                             f"tcp/127.0.0.1:7447", endpoint=str(endpoint))
    return endpoint.strip()


def add_endpoint_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--endpoint", metavar="LOCATOR", default=None,
                        help=f"Zenoh router endpoint (default: ${ENV_ENDPOINT} or "
                             f"{DEFAULT_ENDPOINT})")


def _base_config(mode: str, multicast: bool) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "true" if multicast else "false")
    for path, value in link_settings(router=mode == "router").items():
        conf.insert_json5(path, json.dumps(value))
    return conf


def link_settings(router: bool = False) -> dict[str, Any]:
    """The lease, keep-alive and reconnect settings of a deltaplan client or (``router``) the
    router, as ``{path: value}`` (see :data:`ROUTER_LEASE_MS`)."""
    lease = ROUTER_LEASE_MS if router else CLIENT_LEASE_MS
    return {"transport/link/tx/lease": lease, "transport/link/tx/keep_alive": KEEP_ALIVE,
            "connect/retry": {"period_init_ms": RETRY_INIT_MS, "period_max_ms": RETRY_MAX_MS,
                              "period_increase_factor": 2}}


def client_config(endpoint: str | None = None, *, multicast: bool = False,
                  timeout_ms: int = CONNECT_TIMEOUT_MS, identity: str | None = None,
                  tls_dir: str | Path | None = None) -> zenoh.Config:
    """Client mode, connecting to ``endpoint`` only.  A blocked put waits up to
    :data:`CLIENT_BLOCK_CLOSE_US` before Zenoh gives up on the link (see there).  A ``tls/``
    endpoint is mutual TLS with the certificate of ``identity`` (:func:`resolve_identity`)
    from ``tls_dir`` (default ``$DELTAPLAN_TLS_DIR``)."""
    ep = resolve_endpoint(endpoint)
    conf = _base_config("client", multicast)
    conf.insert_json5("transport/link/tx/queue/congestion_control/block/wait_before_close",
                      json.dumps(CLIENT_BLOCK_CLOSE_US))
    conf.insert_json5("connect/endpoints", json.dumps([ep]))
    conf.insert_json5("connect/timeout_ms", json.dumps(int(timeout_ms)))
    if is_tls(ep):
        conf.insert_json5("transport/link/tls", json.dumps(
            tls_settings(resolve_identity(identity), tls_dir, server=False)))
    return conf


def router_config(listen: str | Iterable[str], *, multicast: bool = False,
                  connect: Iterable[str] = (), tls_dir: str | Path | None = None,
                  acl: dict | None | bool = True) -> zenoh.Config:
    """Router mode, listening on ``listen`` (one locator or several); ``connect`` lists other
    routers to mesh with (multi-host deployments).  When an endpoint is ``tls/``: mutual TLS
    with ``router.pem`` from ``tls_dir`` (default ``$DELTAPLAN_TLS_DIR``), and access control:
    ``acl=True`` the deltaplan policy (:func:`access_policy`), a dict another
    ``access_control`` section, ``False`` / ``None`` none (every authenticated client may do
    everything).  Without TLS there is no identity to check, and no access control.  The
    settings are :func:`router_settings`'s."""
    conf = zenoh.Config()
    for path, value in router_settings(listen, multicast=multicast, connect=connect,
                                       tls_dir=tls_dir, acl=acl).items():
        conf.insert_json5(path, json.dumps(value))
    return conf


def router_settings(listen: str | Iterable[str], *, multicast: bool = False,
                    connect: Iterable[str] = (), tls_dir: str | Path | None = None,
                    acl: dict | None | bool = True, check_files: bool = True) -> dict[str, Any]:
    """The router's configuration as ``{path: value}`` (``path`` a Zenoh config path such as
    ``listen/endpoints``), in the order they apply: what :func:`router_config` inserts and
    :func:`zenohd_config` writes for the ``zenohd`` binary.  ``check_files=False``: the TLS
    files are named but not looked for (a config for another machine or a container)."""
    eps = [validate_endpoint(e) for e in ([listen] if isinstance(listen, str) else list(listen))]
    others = [validate_endpoint(e) for e in connect]
    out: dict[str, Any] = {"mode": "router", "scouting/multicast/enabled": bool(multicast),
                           **link_settings(router=True),
                           "transport/link/tx/queue/congestion_control/block/wait_before_close":
                               ROUTER_BLOCK_CLOSE_US,
                           "listen/endpoints": eps}
    if others:
        out["connect/endpoints"] = others
    if any(is_tls(e) for e in eps + others):
        out["transport/link/tls"] = tls_settings("router", tls_dir, server=True,
                                                 check_files=check_files)
        policy = access_policy() if acl is True else (acl or None)
        if policy:
            out["access_control"] = policy
    return out


def zenohd_config(listen: str | Iterable[str], *, tls_dir: str | Path, connect: Iterable[str] = (),
                  acl: dict | None | bool = True) -> dict[str, Any]:
    """The configuration file of the ``zenohd`` router binary (the ``eclipse/zenohd`` image:
    ``zenohd -c FILE``), the same settings as deltaplan's own router (:func:`router_settings`)
    nested into the JSON5 tree; ``tls_dir`` is where the router's ``ca.pem``, ``router.pem``
    and ``router.key`` will be (not looked for here)."""
    tree: dict[str, Any] = {}
    for path, value in router_settings(listen, connect=connect, tls_dir=tls_dir, acl=acl,
                                       check_files=False).items():
        *parents, leaf = path.split("/")
        node = tree
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return tree


def is_tls(endpoint: str) -> bool:
    return endpoint.strip().startswith("tls/")


def resolve_identity(identity: str | None = None) -> str:
    """Who this process is on a TLS bus (the CN of its certificate): ``identity``, else
    ``$DELTAPLAN_IDENTITY``, else ``<name>`` when running as ``python -m services.<name>``,
    else ``operator`` (the command line's user)."""
    if identity:
        return identity
    env = os.environ.get(ENV_IDENTITY, "").strip()
    if env:
        return env
    main = sys.modules.get("__main__")
    spec = getattr(main, "__spec__", None)
    name = getattr(spec, "name", "") or ""
    parts = name.split(".")
    if len(parts) >= 2 and parts[0] == "services" and parts[1]:
        return parts[1]
    return DEFAULT_IDENTITY


def resolve_tls_dir(tls_dir: str | Path | None = None) -> Path:
    d = tls_dir or os.environ.get(ENV_TLS_DIR)
    if not d:
        raise InputError(f"a tls/ endpoint needs certificates: set ${ENV_TLS_DIR} to the folder "
                          f"made by `deltaplan certs --zenoh` (docs/security.md)")
    return Path(d)


def tls_settings(identity: str, tls_dir: str | Path | None = None, *,
                 server: bool = False, check_files: bool = True) -> dict[str, Any]:
    """The ``transport/link/tls`` section for ``identity``: the CA (``ca.pem``) that every
    peer's certificate must chain to, this identity's certificate and key
    (``<identity>.pem`` / ``.key``) as the listening side (``server``: the router) or the
    connecting side, and mutual authentication.  Raises :class:`InputError` naming a missing
    file (unless ``check_files`` is False: a config for another machine)."""
    d = resolve_tls_dir(tls_dir)
    ca, cert, key = d / "ca.pem", d / f"{identity}.pem", d / f"{identity}.key"
    for path in (ca, cert, key):
        if check_files and not path.is_file():
            how = (f"--names {identity}" if path != ca and identity != "router" else "").strip()
            raise InputError(f"TLS: no {path.name} in {d} for identity {identity!r} "
                             f"(`deltaplan certs --zenoh --out {d}{' ' + how if how else ''}` "
                             f"makes it)")
    out: dict[str, Any] = {"root_ca_certificate": str(ca), "enable_mtls": True,
                           "connect_certificate": str(cert), "connect_private_key": str(key),
                           "verify_name_on_connect": True}
    if server:
        out.update({"listen_certificate": str(cert), "listen_private_key": str(key)})
    return out
