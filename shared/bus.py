"""Zenoh for deltaplan: configuration, sessions, typed publish / subscribe, liveliness, router.

Topology: one Zenoh **router** listens on an endpoint (``tcp/127.0.0.1:7447`` by default);
every deltaplan process is a **client** connecting to it.  Multicast scouting is off unless
asked for, so nothing but the configured endpoint is used; every port is configurable.  The
endpoint comes from ``--endpoint``, else ``$DELTAPLAN_ENDPOINT``, else the default.

The router is the Python package in router mode::

    python -m shared.bus router --listen tcp/127.0.0.1:7447     # prints "router ready <ep>"

Typical client use::

    with open_session(endpoint) as session:
        sub = subscribe(session, keys.run_prefix(robot, run), on_message)
        publish(session, request)             # key from the message's kind and envelope

A client that cannot reach the router raises :class:`TransportError` (exit code 4) naming the
endpoint.  Clients reconnect by themselves when the router restarts; their subscriptions and
liveliness tokens come back with them.

TLS (docs/security.md): a ``tls/<host>:<port>`` endpoint takes its certificates from
``$DELTAPLAN_TLS_DIR`` (made by ``deltaplan certs --zenoh``): every process presents the
certificate of its identity (``$DELTAPLAN_IDENTITY``, else the service of ``python -m
services.<name>``, else ``operator``) and checks the router's against the CA (mutual TLS); the
router, listening on ``tls/`` endpoints, checks every client's certificate against the same CA
and enforces :func:`access_policy` on their common names.
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import re
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import zenoh

from shared import keys
from shared.errors import DeltaplanError, InputError, TransportError

if TYPE_CHECKING:  # the message types are imported where they are used: the router needs none
    from shared.envelope import Message
    from shared.messages import Alive

log = logging.getLogger("deltaplan.bus")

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
ENDPOINT_RE = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream)/.+$")
ENV_TLS_DIR = "DELTAPLAN_TLS_DIR"
ENV_IDENTITY = "DELTAPLAN_IDENTITY"
DEFAULT_IDENTITY = "operator"


# =========================================================================== configuration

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
    return conf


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
    everything).  Without TLS there is no identity to check, and no access control."""
    eps = [validate_endpoint(e) for e in ([listen] if isinstance(listen, str) else list(listen))]
    others = [validate_endpoint(e) for e in connect]
    conf = _base_config("router", multicast)
    conf.insert_json5("transport/link/tx/queue/congestion_control/block/wait_before_close",
                      json.dumps(ROUTER_BLOCK_CLOSE_US))
    conf.insert_json5("listen/endpoints", json.dumps(eps))
    if others:
        conf.insert_json5("connect/endpoints", json.dumps(others))
    if any(is_tls(e) for e in eps + others):
        conf.insert_json5("transport/link/tls", json.dumps(
            tls_settings("router", tls_dir, server=True)))
        policy = access_policy() if acl is True else (acl or None)
        if policy:
            conf.insert_json5("access_control", json.dumps(policy))
    return conf


# =========================================================================== TLS and access control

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
                 server: bool = False) -> dict[str, Any]:
    """The ``transport/link/tls`` section for ``identity``: the CA (``ca.pem``) that every
    peer's certificate must chain to, this identity's certificate and key
    (``<identity>.pem`` / ``.key``) as the listening side (``server``: the router) or the
    connecting side, and mutual authentication.  Raises :class:`InputError` naming a missing
    file."""
    d = resolve_tls_dir(tls_dir)
    ca, cert, key = d / "ca.pem", d / f"{identity}.pem", d / f"{identity}.key"
    for path in (ca, cert, key):
        if not path.is_file():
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


#: Who may put what (the run kinds of each identity's outputs).  Every authenticated identity
#: may subscribe, query and receive everything under ``deltaplan/**``; see docs/security.md.
PUT_RIGHTS: dict[str, tuple[str, ...]] = {
    "commands": ("request", "upload", "execute", "abort"),
    "segmenter": ("segments", "error"),
    "timescaler": ("task", "error"),
    "kinematics": ("joint", "report", "error"),
    "plc_gateway": ("status", "trace", "error"),
}
OPERATORS = ("operator", "console")
#: the identity of ``deltaplan replay`` (an observation replay): it may put only the replay key
#: space ``deltaplan/<robot>/replay/**``, which no service consumes
REPLAY_IDENTITY = "replay"
SERVICES = ("segmenter", "timescaler", "kinematics", "recorder", "plc_gateway", "console")


def _run_keys(robot: str, kinds: Iterable[str]) -> list[str]:
    return [f"{keys.ROOT}/{robot}/run/*/{k}" for k in kinds]


def access_policy(robot: str = "*", *, operators: Iterable[str] = OPERATORS) -> dict[str, Any]:
    """The router's ``access_control`` section: default deny; what each certificate common
    name may do (docs/security.md has the table):

    * every authenticated identity: subscribe, query, liveliness subscribe / query on
      ``deltaplan/**``, and receive (egress) everything there;
    * ``operators`` (``operator``, ``console``): put the commands ``request``, ``upload``,
      ``execute``, ``abort``, and replays (``deltaplan/<robot>/replay/**``); never a stage's
      or the gateway's outputs;
    * ``replay`` (``deltaplan replay``): put replays only;
    * each stage its outputs and ``error``; ``plc_gateway`` ``status``, ``trace``, ``error``,
      progress;
    * the services (and the console) their liveliness tokens and queryables (``alive``, the
      gateway's ``trace``) and the replies to them;
    * anything else, including every put of a certificate not named here (``recorder``,
      ``supervisor`` or any other CN the CA signed), is denied."""
    ops = list(operators)
    everything = [f"{keys.ROOT}/**"]
    progress = [f"{keys.ROOT}/{robot}/progress"]
    replays = [f"{keys.ROOT}/{robot}/{keys.REPLAY}/**"]
    rules = [
        {"id": "deliver", "permission": "allow", "flows": ["egress"],
         "messages": ["put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                      "liveliness_token", "declare_liveliness_subscriber", "liveliness_query"],
         "key_exprs": everything},
        {"id": "observe", "permission": "allow", "flows": ["ingress"],
         "messages": ["declare_subscriber", "query", "declare_liveliness_subscriber",
                      "liveliness_query"],
         "key_exprs": everything},
        {"id": "serve", "permission": "allow", "flows": ["ingress"],
         "messages": ["liveliness_token", "declare_queryable", "reply"], "key_exprs": everything},
        {"id": "put-commands", "permission": "allow", "flows": ["ingress"], "messages": ["put"],
         "key_exprs": _run_keys(robot, PUT_RIGHTS["commands"]) + replays},
        {"id": "put-replays", "permission": "allow", "flows": ["ingress"], "messages": ["put"],
         "key_exprs": replays},
    ]
    tls = {"link_protocols": ["tls"]}      # a client on another link has no certificate
    subjects = [{"id": "authenticated", **tls},
                {"id": "operators", "cert_common_names": ops, **tls},
                {"id": "services", "cert_common_names": list(SERVICES), **tls},
                {"id": "replayers", "cert_common_names": [REPLAY_IDENTITY], **tls}]
    policies = [{"id": "everyone-observes", "rules": ["deliver", "observe"],
                 "subjects": ["authenticated"]},
                {"id": "services-serve", "rules": ["serve"], "subjects": ["services"]},
                {"id": "operators-command", "rules": ["put-commands"], "subjects": ["operators"]},
                {"id": "replayers-replay", "rules": ["put-replays"], "subjects": ["replayers"]}]
    # the recorder: its own health key only (the Alive when its health changes, an Error when
    # it cannot write or drops messages)
    rules.append({"id": "put-recorder", "permission": "allow", "flows": ["ingress"],
                  "messages": ["put"], "key_exprs": [f"{keys.ROOT}/{robot}/health/recorder"]})
    subjects.append({"id": "recorder", "cert_common_names": ["recorder"], **tls})
    policies.append({"id": "recorder-health", "rules": ["put-recorder"], "subjects": ["recorder"]})
    for name in ("segmenter", "timescaler", "kinematics", "plc_gateway"):
        extra = progress if name == "plc_gateway" else []
        rules.append({"id": f"put-{name}", "permission": "allow", "flows": ["ingress"],
                      "messages": ["put"], "key_exprs": _run_keys(robot, PUT_RIGHTS[name]) + extra})
        subjects.append({"id": name, "cert_common_names": [name], **tls})
        policies.append({"id": f"{name}-outputs", "rules": [f"put-{name}"], "subjects": [name]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


@contextmanager
def open_session(endpoint: str | None = None, *, mode: str = "client",
                 listen: str | Iterable[str] | None = None,
                 multicast: bool = False, identity: str | None = None,
                 tls_dir: str | Path | None = None) -> Iterator[zenoh.Session]:
    """A Zenoh session, closed on exit.  Client mode connects to ``endpoint``; router mode
    listens on ``listen`` (default: the endpoint).  On a ``tls/`` endpoint the session is
    ``identity`` (:func:`resolve_identity`) with the certificates in ``tls_dir`` (default
    ``$DELTAPLAN_TLS_DIR``).  Raises :class:`TransportError` (:class:`InputError` for a
    missing certificate)."""
    if mode == "client":
        ep = resolve_endpoint(endpoint)
        conf = client_config(ep, multicast=multicast, identity=identity, tls_dir=tls_dir)
        what = f"cannot reach the Zenoh router at {ep}"
        if is_tls(ep):
            what += (f" as {resolve_identity(identity)!r} (TLS: is the router's certificate "
                     f"signed by the same CA, and this one?)")
    elif mode == "router":
        eps = listen if listen is not None else resolve_endpoint(endpoint)
        conf = router_config(eps, multicast=multicast, tls_dir=tls_dir)
        what = f"cannot listen on {eps if isinstance(eps, str) else ', '.join(eps)}"
    else:
        raise ValueError(f"mode must be 'client' or 'router', got {mode!r}")
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as exc:
        first = str(exc).split(" at ")[0].strip()
        raise TransportError(f"{what} ({first})", endpoint=str(endpoint or listen)) from None
    try:
        yield session
    finally:
        _AliveHub.forget(session)
        try:
            session.close()
        except Exception:  # pragma: no cover  # noqa: BLE001 - closing never matters more than the cause
            pass


# =========================================================================== publish / subscribe

def key_of(msg: Message, kind: str | None = None) -> str:
    """The key a message goes to: ``kind`` (default: its type's KIND) under its envelope's
    robot and run."""
    k = kind or msg.KIND
    if not k:
        raise DeltaplanError(f"{msg.SCHEMA} has no default kind: give the key or the kind")
    return keys.kind_key(msg.robot, msg.run or None, k)


def publish(session: zenoh.Session, msg: Message, key: str | None = None, *,
            kind: str | None = None, wait_matched: float = 0.0) -> str:
    """Encode and put ``msg``; the key is ``key``, or derived from ``kind`` / the message type
    (see :func:`key_of`).  With ``wait_matched`` > 0, first wait up to that long for a matching
    subscriber to be known (:func:`put_matched`; for long-lived sessions talking to services
    that may have just restarted).  Returns the key."""
    k = key or key_of(msg, kind)
    if wait_matched > 0:
        put_matched(session, k, msg.to_msgpack(), wait_matched)
    else:
        put_raw(session, k, msg.to_msgpack())
    return k


def congestion_for(key: str) -> zenoh.CongestionControl:
    """BLOCK for everything (a plan or a command must never be dropped because a queue was
    full: Zenoh's default, DROP, loses large messages under load), DROP for live progress
    (``deltaplan/<robot>/progress``: only the latest sample matters).  A replay's progress
    (``deltaplan/<robot>/replay/<replay>/<run>/progress``) is a recording played back, whose every
    message its own file must hold: BLOCK too."""
    parts = key.split("/")
    live = len(parts) == 3 and parts[0] == keys.ROOT and parts[2] == "progress"
    return zenoh.CongestionControl.DROP if live else zenoh.CongestionControl.BLOCK


def put_raw(session: zenoh.Session, key: str, payload: bytes) -> None:
    """``session.put`` with deltaplan's congestion control (:func:`congestion_for`)."""
    session.put(key, payload, congestion_control=congestion_for(key))


def is_matching(pub) -> bool:
    """Whether a publisher's session knows a subscriber matching its key."""
    return _matching(pub)


def _matching(pub) -> bool:
    # (zenoh-python 1.10 returns a MatchingStatus here, not the bool its stub announces)
    status = pub.matching_status
    return bool(getattr(status, "matching", status))


def put_matched(session: zenoh.Session, key: str, payload: bytes, wait: float = 1.0) -> bool:
    """Put ``payload`` on ``key`` once the session knows a matching subscriber, waiting up to
    ``wait`` seconds for one (then putting anyway).  Returns whether one was known.  This closes
    the window in which a long-lived session drops a put meant for a service that has just
    (re)started; see :func:`wait_matching`."""
    pub = session.declare_publisher(key, congestion_control=congestion_for(key))
    try:
        matched = _matching(pub)
        if not matched and wait > 0:
            deadline = time.monotonic() + wait
            while not matched and time.monotonic() < deadline:
                time.sleep(0.005)
                matched = _matching(pub)
        pub.put(payload)
        return matched
    finally:
        pub.undeclare()


def wait_matching(session: zenoh.Session, key: str, timeout: float = 5.0) -> bool:
    """Wait until ``session`` knows of a subscriber matching the concrete ``key``; ``True`` if
    one is known within ``timeout``.

    Zenoh drops a put at its source when the session knows no matching subscriber.  A session
    opened after the subscriber was declared knows it from the start; one that was already open
    learns of it a moment after its declaration.  So before sending a request to a service that
    has just started (seen by its log line or even its liveliness token), wait here.  Subscribers
    of this same session count too."""
    pub = session.declare_publisher(key)
    try:
        deadline = time.monotonic() + timeout
        while not _matching(pub):
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.01)
        return True
    finally:
        pub.undeclare()


Handler = Callable[[str, "Message"], Any]
ErrorHandler = Callable[[str, bytes, DeltaplanError], Any]
RawHandler = Callable[[str, bytes, int], Any]


def subscribe_raw(session: zenoh.Session, keyexpr: str, callback: RawHandler):
    """Subscribe to raw payloads: ``callback(key, payload_bytes, receive_time_ns)``.  Runs on
    Zenoh's callback thread: keep it short (queue the work).  Delete samples are skipped.
    Keep the returned subscriber referenced (or it is undeclared)."""
    def on_sample(sample: zenoh.Sample) -> None:
        now = time.time_ns()
        if sample.kind != zenoh.SampleKind.PUT:
            return
        try:
            callback(str(sample.key_expr), sample.payload.to_bytes(), now)
        except Exception:  # a callback must never take the session down
            log.exception("subscriber callback for %s failed", keyexpr)
    return session.declare_subscriber(keyexpr, on_sample)


def subscribe(session: zenoh.Session, keyexpr: str, callback: Handler,
              on_error: ErrorHandler | None = None):
    """Subscribe to decoded messages: ``callback(key, message)``; a payload that does not
    decode goes to ``on_error(key, payload, DecodeError)`` (default: one log line)."""
    from shared.codec import DecodeError
    from shared.registry import decode

    def on_raw(key: str, payload: bytes, _now: int) -> None:
        try:
            msg = decode(payload)
        except DecodeError as exc:
            if on_error is not None:
                on_error(key, payload, exc)
            else:
                log.warning("%s: %s", key, exc)
            return
        callback(key, msg)
    return subscribe_raw(session, keyexpr, on_raw)


def ask_trace(session: zenoh.Session, robot: str, run: str, timeout: float = 3.0):
    """The ``(Trace, Deviation)`` of a run from the plc_gateway that holds them (it answers
    ``get .../run/<run>/trace`` from its cache); ``None`` for what no one answered with.
    Both answer on the same key, so the get asks for every reply (no consolidation: with it
    only one of the two would survive)."""
    from shared.codec import DecodeError
    from shared.messages import Deviation, Trace
    from shared.registry import decode
    trace = dev = None
    replies = session.get(keys.run_key(robot, run, "trace"), timeout=timeout,
                          consolidation=zenoh.ConsolidationMode.NONE)
    for reply in replies:
        if reply.ok is None:
            continue
        try:
            msg = decode(reply.ok.payload.to_bytes())
        except DecodeError:
            continue
        if isinstance(msg, Trace):
            trace = msg
        elif isinstance(msg, Deviation):
            dev = msg
    return trace, dev


# =========================================================================== liveliness

def declare_alive(session: zenoh.Session, robot: str, service: str):
    """The liveliness token ``deltaplan/<robot>/alive/<service>`` (keep it referenced)."""
    return session.liveliness().declare_token(keys.alive_key(robot, service))


def serve_alive(session: zenoh.Session, info: Alive | Callable[[], Alive]):
    """Answer ``get`` on ``deltaplan/<robot>/alive/<service>`` with ``info`` (name, version...),
    or with what ``info()`` returns at each query (a service whose health changes: the
    recorder).  Returns the queryable (keep it referenced)."""
    current = info if callable(info) else None
    first = info() if callable(info) else info
    key = keys.alive_key(first.robot, first.service)
    payload = first.to_msgpack()

    def on_query(query: zenoh.Query) -> None:
        try:
            query.reply(key, payload if current is None else current().to_msgpack())
        except Exception:  # pragma: no cover  # noqa: BLE001 - the asker may be gone
            pass
    return session.declare_queryable(key, on_query)


def alive_services(session: zenoh.Session, robot: str | None = None,
                   timeout: float = 1.0, settle: float = 0.2) -> list[tuple[str, str]]:
    """``(robot, service)`` of every liveliness token alive now.

    Reads the session's one liveliness subscriber (:class:`_AliveHub`), giving a subscriber
    declared just now ``settle`` seconds for the history to arrive, and merges a liveliness
    ``get`` (``timeout`` seconds) for what the history may not have delivered yet."""
    hub = _AliveHub.of(session)
    out = set(alive_tokens(session, robot, timeout))
    left = settle - (time.monotonic() - hub.declared)
    if left > 0:
        time.sleep(left)
    return sorted(out | {(r, s) for r, s in hub.snapshot() if robot is None or r == robot})


def alive_tokens(session: zenoh.Session, robot: str | None = None,
                 timeout: float = 1.0) -> list[tuple[str, str]]:
    """``(robot, service)`` of every liveliness token the router holds, by one liveliness
    ``get``: it returns as soon as the router has answered (``timeout`` bounds a router that
    does not), so a one-shot question (``deltaplan status``) needs no fixed wait.  On a session
    that has just declared its liveliness subscriber (:class:`_AliveHub`) the reply came back
    empty or partial in 2 of 6 trials (zenoh 1.10): such a session asks
    :func:`alive_services`, which merges the subscriber's history after ``settle``."""
    out = set()
    for reply in session.liveliness().get(keys.alive_pattern(robot), timeout=timeout):
        if reply.ok is not None:
            p = keys.try_parse_key(str(reply.ok.key_expr))
            if p is not None and p.kind == "alive" and p.service is not None:
                out.add((p.robot, p.service))
    return sorted(out)


def query_alive(session: zenoh.Session, robot: str | None = None,
                timeout: float = 1.0) -> list[Alive]:
    """The :class:`Alive` info of every service answering on its alive queryable."""
    from shared.codec import DecodeError
    from shared.messages import Alive
    found: dict[tuple[str, str, int], Alive] = {}
    replies = session.get(keys.alive_pattern(robot), timeout=timeout,
                          consolidation=zenoh.ConsolidationMode.NONE)
    for reply in replies:
        if reply.ok is None:
            continue
        try:
            info = Alive.from_msgpack(reply.ok.payload.to_bytes())
        except DecodeError as exc:
            log.warning("%s: %s", reply.ok.key_expr, exc)
            continue
        found[(info.robot, info.service, info.pid)] = info
    return sorted(found.values(), key=lambda a: (a.robot, a.service, a.pid))


class _AliveHub:
    """The one liveliness subscriber of a session (``deltaplan/*/alive/*``, history included),
    shared by every :class:`AliveWatcher` on it and kept until the session closes.

    Why one: with zenoh 1.10 a session that declares and undeclares several liveliness
    subscribers sometimes loses a remote token's undeclaration for good -- the session goes on
    reporting a dead service as alive while a new session sees it gone (about 4 % of trials of
    tests/shared/test_bus.py::test_liveliness_watch_and_wait), and a liveliness ``get`` on such
    a session may complete with no reply.  A session with a single, never-undeclared
    liveliness subscriber has not shown either (docs/reliability.md)."""

    _hubs: dict[int, _AliveHub] = {}
    _lock = threading.Lock()

    def __init__(self, session: zenoh.Session) -> None:
        self.session = session
        self.alive: set[tuple[str, str]] = set()
        self.cond = threading.Condition()
        self._listeners: list[Callable[[str, str, bool], Any]] = []
        self.declared = time.monotonic()
        self._sub = session.liveliness().declare_subscriber(
            keys.alive_pattern(None), self._on_sample, history=True)

    @classmethod
    def of(cls, session: zenoh.Session) -> _AliveHub:
        """The hub of ``session``, declared on first use (hubs of closed sessions dropped)."""
        with cls._lock:
            for key in [k for k, h in cls._hubs.items() if h.session.is_closed()]:
                del cls._hubs[key]
            hub = cls._hubs.get(id(session))
            if hub is None or hub.session is not session:
                hub = cls._hubs[id(session)] = cls(session)
            return hub

    @classmethod
    def forget(cls, session: zenoh.Session) -> None:
        """Drop the hub of a session about to close (the subscriber goes with the session)."""
        with cls._lock:
            hub = cls._hubs.get(id(session))
            if hub is not None and hub.session is session:
                del cls._hubs[id(session)]

    def _on_sample(self, sample: zenoh.Sample) -> None:
        p = keys.try_parse_key(str(sample.key_expr))
        if p is None or p.kind != "alive" or p.service is None:
            return
        up = sample.kind == zenoh.SampleKind.PUT
        with self.cond:
            if up:
                self.alive.add((p.robot, p.service))
            else:
                self.alive.discard((p.robot, p.service))
            listeners = list(self._listeners)
            self.cond.notify_all()
        for listener in listeners:
            listener(p.robot, p.service, up)

    def snapshot(self) -> set[tuple[str, str]]:
        with self.cond:
            return set(self.alive)

    def add_listener(self, listener: Callable[[str, str, bool], Any]) -> None:
        """Register ``listener(robot, service, up)``, first called (here, under the lock, so
        no change can slip in between) for every token alive now."""
        with self.cond:
            for r, s in sorted(self.alive):
                listener(r, s, True)
            self._listeners.append(listener)

    def remove_listener(self, listener: Callable[[str, str, bool], Any]) -> None:
        with self.cond:
            if listener in self._listeners:
                self._listeners.remove(listener)


class AliveWatcher:
    """Tracks liveliness tokens of one robot (or all: ``robot=None``), history included.

    ``alive`` is the set of ``(robot, service)`` alive now; :meth:`wait_for` blocks until
    given services are alive; ``on_change(robot, service, up)`` is called on each change
    (first for every token already alive).  Watchers on one session share its single
    liveliness subscriber (:class:`_AliveHub`); :meth:`close` detaches this one."""

    def __init__(self, session: zenoh.Session, robot: str | None = None,
                 on_change: Callable[[str, str, bool], Any] | None = None) -> None:
        self._robot = robot
        self._on_change = on_change
        self._hub = _AliveHub.of(session)
        self._cond = self._hub.cond
        self._closed = False
        self._hub.add_listener(self._on)

    def _on(self, robot: str, service: str, up: bool) -> None:
        if self._closed or (self._robot is not None and robot != self._robot):
            return
        if self._on_change is not None:
            try:
                self._on_change(robot, service, up)
            except Exception:  # pragma: no cover
                log.exception("liveliness callback failed")

    @property
    def alive(self) -> set[tuple[str, str]]:
        return {(r, s) for r, s in self._hub.snapshot()
                if self._robot is None or r == self._robot}

    def services(self, robot: str | None = None) -> set[str]:
        return {s for r, s in self.alive if robot is None or r == robot}

    def wait_for(self, robot: str, services: Iterable[str], timeout: float,
                 stop: threading.Event | None = None) -> set[str]:
        """Block until every service in ``services`` is alive for ``robot``; return the ones
        still missing when ``timeout`` passed or ``stop`` was set (empty set = all alive)."""
        want = set(services)
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                missing = want - {s for r, s in self._hub.alive if r == robot}
                left = deadline - time.monotonic()
                if not missing or left <= 0 or (stop is not None and stop.is_set()):
                    return missing
                self._cond.wait(min(left, 0.2))

    def close(self) -> None:
        self._closed = True
        self._hub.remove_listener(self._on)


def wait_alive(session: zenoh.Session, robot: str, services: Iterable[str],
               timeout: float = 10.0) -> None:
    """Wait until every named service of ``robot`` has its liveliness token; raise
    :class:`TransportError` naming the missing ones after ``timeout`` seconds."""
    watcher = AliveWatcher(session, robot)
    try:
        missing = watcher.wait_for(robot, services, timeout)
    finally:
        watcher.close()
    if missing:
        raise TransportError(f"no liveliness token after {timeout:g} s from: "
                             f"{', '.join(sorted(missing))}")


# =========================================================================== process helpers

class StopFlag:
    """SIGINT / SIGTERM set an event instead of raising: ``while not stop.wait(0.5): ...``.
    Install from the main thread."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.signal: int | None = None
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handle)

    def _handle(self, signum: int, _frame: Any) -> None:
        self.signal = signum
        self.event.set()

    def wait(self, timeout: float | None = None) -> bool:
        return self.event.wait(timeout)

    def is_set(self) -> bool:
        return self.event.is_set()

    def set(self) -> None:
        self.event.set()


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on ``host`` now (for tests and ``deltaplan up --endpoint tcp/...:0``)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


# =========================================================================== router process

def run_router(listen: list[str], *, multicast: bool = False, connect: Iterable[str] = (),
               ready: Callable[[str], Any] | None = None, tls_dir: str | Path | None = None,
               acl: dict | bool | None = True) -> int:
    """Run a Zenoh router until SIGINT / SIGTERM (or, under ``deltaplan up``, the death of its
    parent: :func:`shared.lifetime.watch_parent`).  Prints ``router ready <endpoint>``."""
    from shared.lifetime import watch_parent
    stop = StopFlag()
    watch_parent(stop)
    conf = router_config(listen, multicast=multicast, connect=connect, tls_dir=tls_dir, acl=acl)
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as exc:
        first = str(exc).split(" at ")[0].strip()
        raise TransportError(f"cannot listen on {', '.join(listen)} ({first})") from None
    try:
        line = f"router ready {' '.join(listen)}"
        print(line, flush=True)
        if ready is not None:
            ready(line)
        while not stop.wait(0.5):
            pass
    finally:
        session.close()
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m shared.bus",
                                     description="deltaplan's Zenoh helpers")
    sub = parser.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("router", help="run a Zenoh router (the Python package in router mode)")
    r.add_argument("--listen", action="append", metavar="LOCATOR",
                   help=f"endpoint to listen on, repeatable (default: ${ENV_ENDPOINT} or "
                        f"{DEFAULT_ENDPOINT})")
    r.add_argument("--connect", action="append", default=[], metavar="LOCATOR",
                   help="another router to connect to (multi-host meshes)")
    r.add_argument("--multicast", action="store_true", help="enable multicast scouting")
    r.add_argument("--tls-dir", metavar="DIR", default=None,
                   help=f"certificates for tls/ endpoints (default ${ENV_TLS_DIR}): ca.pem, "
                        f"router.pem, router.key")
    r.add_argument("--acl", metavar="FILE", default=None,
                   help="JSON(5) file with the access_control section to enforce on tls/ "
                        "endpoints (default: the deltaplan policy, docs/security.md)")
    r.add_argument("--no-acl", action="store_true",
                   help="no access control on tls/ endpoints (every authenticated client may "
                        "do everything)")
    args = parser.parse_args(argv)
    try:
        listen = [validate_endpoint(e) for e in (args.listen or [resolve_endpoint(None)])]
        acl: dict | bool = not args.no_acl
        if args.acl:
            try:
                import json as _json
                acl = _json.loads(Path(args.acl).read_text())
            except (OSError, ValueError) as exc:
                raise InputError(f"--acl: cannot read {args.acl}: {exc}") from None
        return run_router(listen, multicast=args.multicast, connect=args.connect,
                          tls_dir=args.tls_dir, acl=acl)
    except DeltaplanError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code


if __name__ == "__main__":
    sys.exit(main())
