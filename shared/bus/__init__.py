"""Zenoh for deltaplan: configuration, sessions, typed publish / subscribe, liveliness, router.

This package is the facade that callers import (``from shared import bus``: ``bus.open_session``,
``bus.publish``...); the code lives in one module per concept: :mod:`shared.bus.config` (endpoints,
client and router configs, TLS), :mod:`shared.bus.policy` (the router's access control),
:mod:`shared.bus.session`, :mod:`shared.bus.pubsub`, :mod:`shared.bus.liveliness`,
:mod:`shared.bus.process` (stop flag, free port) and :mod:`shared.bus.router` (the router process).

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

from shared.bus.config import (
    CLIENT_BLOCK_CLOSE_US,
    CONNECT_TIMEOUT_MS,
    DEFAULT_ENDPOINT,
    DEFAULT_IDENTITY,
    ENDPOINT_RE,
    ENV_ENDPOINT,
    ENV_IDENTITY,
    ENV_TLS_DIR,
    ROUTER_BLOCK_CLOSE_US,
    add_endpoint_option,
    client_config,
    is_tls,
    resolve_endpoint,
    resolve_identity,
    resolve_tls_dir,
    router_config,
    tls_settings,
    validate_endpoint,
)
from shared.bus.liveliness import (
    AliveWatcher,
    alive_services,
    alive_tokens,
    declare_alive,
    query_alive,
    serve_alive,
    wait_alive,
)
from shared.bus.policy import (
    OPERATORS,
    PUT_RIGHTS,
    REPLAY_IDENTITY,
    SERVICES,
    access_policy,
)
from shared.bus.process import (
    StopFlag,
    free_port,
)
from shared.bus.pubsub import (
    ErrorHandler,
    Handler,
    RawHandler,
    ask_trace,
    congestion_for,
    is_matching,
    key_of,
    publish,
    put_matched,
    put_raw,
    subscribe,
    subscribe_raw,
    wait_matching,
)
from shared.bus.router import (
    run_router,
)
from shared.bus.session import (
    open_session,
)

__all__ = [
    "DEFAULT_ENDPOINT",
    "ENV_ENDPOINT",
    "CONNECT_TIMEOUT_MS",
    "ROUTER_BLOCK_CLOSE_US",
    "CLIENT_BLOCK_CLOSE_US",
    "ENDPOINT_RE",
    "ENV_TLS_DIR",
    "ENV_IDENTITY",
    "DEFAULT_IDENTITY",
    "resolve_endpoint",
    "validate_endpoint",
    "add_endpoint_option",
    "client_config",
    "router_config",
    "is_tls",
    "resolve_identity",
    "resolve_tls_dir",
    "tls_settings",
    "declare_alive",
    "serve_alive",
    "alive_services",
    "alive_tokens",
    "query_alive",
    "AliveWatcher",
    "wait_alive",
    "PUT_RIGHTS",
    "OPERATORS",
    "REPLAY_IDENTITY",
    "SERVICES",
    "access_policy",
    "StopFlag",
    "free_port",
    "key_of",
    "publish",
    "congestion_for",
    "put_raw",
    "is_matching",
    "put_matched",
    "wait_matching",
    "Handler",
    "ErrorHandler",
    "RawHandler",
    "subscribe_raw",
    "subscribe",
    "ask_trace",
    "run_router",
    "open_session",
]
