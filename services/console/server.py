"""The console: an HTTP server (Starlette on uvicorn) with a JSON API, and a Zenoh client behind it.

The modules: :mod:`.handler` (HTTP plumbing, the route table, status codes), :mod:`.routes`
(the API routes), :mod:`.console` (the operations), :mod:`.state` (plans, executions, health),
:mod:`.bus_link` (the Zenoh side), :mod:`.json_body`, :mod:`.points_table`, :mod:`.error_json`,
:mod:`.plan_view`, :mod:`.recordings`, :mod:`.run_view` (JSON in and out, free of HTTP and Zenoh),
:mod:`.live` (the event streams), :mod:`.auth` (logins); this one makes and runs the server.

Starlette (ASGI) on uvicorn: the routes run in worker threads, the live progress is pushed as
server-sent events (:mod:`.live`: a coroutine each, no thread), and uvicorn's h11 protocol is
given the bounds it lacks (a request must arrive whole within :data:`REQUEST_TIMEOUT_S`, an idle
connection is closed after :data:`IDLE_TIMEOUT_S`).  Every plan goes through the bus
(:func:`shared.client.submit_points`), so its numbers are the services' own.

Endpoints (JSON unless said otherwise; errors are ``{"error": {"message", "text", ...}}``)::

    GET  /                                   the app (static/index.html), /static/* its files
    GET  /api/info                           robot, limits, bus state, services alive and their health,
                                             the run states (how the app shows each),
                                             the points table's columns, the segment kinds
    POST /api/points/parse      {csv}        rows (and its limits line) of an imported points file, or the bad line
    POST /api/points/csv        {points, settings}  {csv}: the table as a points file (limits line of the settings)
    GET  /api/examples                       the shipped examples (name, title)
    GET  /api/examples/<name>                one: its rows and the settings of its limits line
    POST /api/plan              {points, settings}
                                             the plan (segments, series, violations) or the error
                                             with its table row / segment
    GET  /api/plan/<run>                     a plan made or opened earlier
    GET  /api/plan/<run>/files/<name>        trajectory.csv, machine.csv, report.json (download)
    POST /api/plan/<run>/upload|execute|abort
                                             publish Upload / Execute / Abort on the bus
    GET  /api/plan/<run>/execution           status, progress, live TCP, trace, deviation
    GET  /api/plan/<run>/events              the same pushed as server-sent events, every Progress one
    GET  /api/runs                           the recorded runs
    GET  /api/runs/<robot>/<run>             open one: its plan (as /api/plan) and execution
    POST /api/runs/<robot>/<run>/replay {speed}   -> {replay}: watch GET /api/plan/<replay>/events
                                             publish its outcome on the bus again (background)

    GET  /api/session                        whether a login is needed, who is logged in, the role
    POST /api/login             {user, password}
                                             a session cookie, or 401 / 429 (too soon after a failure)
    POST /api/logout                         ends the session

Who may do what (:mod:`.auth`): with a login (off loopback, ``--require-login`` or a password
file), every API call but the three above needs a session (401 without one); a ``viewer`` may
read, only an ``operator`` may plan, upload, execute, abort and replay (403).  POSTs must be
``Content-Type: application/json`` and come from this server's own origin (``Origin``, else
``Referer``; without a login they are checked when the browser sends them, and the ``Host`` must
be a loopback name, against DNS rebinding): a web page elsewhere cannot make the robot move
through the operator's browser.  ``--tls-cert`` / ``--tls-key`` serve HTTPS.
"""
from __future__ import annotations

import argparse
import asyncio
import logging
import os
import socket
import ssl
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from shared import bus
from shared.config import load_robot
from shared.errors import DeltaplanError, InputError, TransportError, shorten

from services.console import auth as _auth
from services.console import json_body, live
from services.console.console import Console
from services.console.handler import MAX_BODY, make_app, plotly_js
from services.console.routes import ConsoleHandler

log = logging.getLogger("deltaplan.console")

NAME = "console"
DEFAULT_HOST = _auth.DEFAULT_HOST
DEFAULT_PORT = 8080
ENV_RECORDINGS = "DELTAPLAN_RECORDINGS"


def tls_context(cert: str | Path, key: str | Path) -> ssl.SSLContext:
    """A server TLS context (TLS 1.2 at least) of a PEM certificate (chain) and key, e.g. made by
    ``deltaplan certs --names console``; an :class:`InputError` naming the file when one is bad."""
    for what, path in (("certificate", cert), ("key", key)):
        if not Path(path).is_file():
            raise InputError(f"no TLS {what} file", path=str(path))
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    ctx.minimum_version = ssl.TLSVersion.TLSv1_2
    try:
        ctx.load_cert_chain(str(cert), str(key))
    except (ssl.SSLError, OSError) as exc:
        raise InputError(f"cannot use the TLS certificate and key ({cert}, {key}): "
                         f"{getattr(exc, 'reason', None) or exc} (PEM files, the key matching the certificate)",
                         path=str(cert)) from None
    return ctx


#: seconds a client may take to send a whole request (head and body) once its first byte came
REQUEST_TIMEOUT_S = 30.0
#: seconds a connection may stay open without a request (after connecting, between requests)
IDLE_TIMEOUT_S = 15
#: connections (and requests in progress) at once; one more request is answered 503
MAX_CONNECTIONS = 128


def _protocol(request_timeout: float) -> type:
    """uvicorn's h11 protocol with two changes.  A request must arrive whole within
    ``request_timeout`` s of its first byte, else the connection is closed (uvicorn has no
    such bound: a client sending a header line a minute, or a body a byte a minute, would keep
    its connection, and a route reading that body, forever); and a connection that never sends
    a byte is closed after uvicorn's keep-alive time, as between requests.  Its own refusals (a
    request h11 cannot parse: a bad ``Content-Length``, a malformed header, a head over 16 KiB)
    are answered as the console answers, in JSON naming what was wrong, and the connection
    closed."""
    import h11
    from uvicorn.protocols.http.h11_impl import H11Protocol

    class ConsoleH11(H11Protocol):
        request_timer: asyncio.TimerHandle | None = None

        def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
            super().connection_made(transport)
            self.timeout_keep_alive_task = self.loop.call_later(self.timeout_keep_alive,
                                                                self.timeout_keep_alive_handler)

        def data_received(self, data: bytes) -> None:
            arriving = self.conn.their_state is h11.IDLE     # (the first bytes of a request)
            super().data_received(data)
            if self.conn.their_state in (h11.IDLE, h11.SEND_BODY) and not self.transport.is_closing():
                if arriving and self.request_timer is None:
                    self.request_timer = self.loop.call_later(request_timeout, self.request_timed_out)
            else:
                self.stop_request_timer()

        def stop_request_timer(self) -> None:
            if self.request_timer is not None:
                self.request_timer.cancel()
                self.request_timer = None

        def request_timed_out(self) -> None:
            self.request_timer = None
            if not self.transport.is_closing():
                log.debug("%s: the request did not arrive within %.0f s: closed", self.client, request_timeout)
                self.transport.close()

        def connection_lost(self, exc: Exception | None) -> None:
            self.stop_request_timer()
            super().connection_lost(exc)

        def send_400_response(self, msg: str) -> None:
            exc = sys.exc_info()[1]     # (called in uvicorn's ``except h11.RemoteProtocolError``)
            why = shorten(str(exc)) if exc is not None and str(exc) else msg
            body = json_body.dumps({"error": {"message": f"not a valid HTTP request: {why}", "kind": "input"}})
            headers = [(b"content-type", b"application/json; charset=utf-8"),
                       (b"content-length", str(len(body)).encode()), (b"connection", b"close"),
                       (b"x-content-type-options", b"nosniff"), (b"x-frame-options", b"DENY")]
            for event in (h11.Response(status_code=400, headers=headers, reason=b"Bad Request"),
                          h11.Data(data=body), h11.EndOfMessage()):
                self.transport.write(self.conn.send(event) or b"")
            self.transport.close()

    return ConsoleH11


class ConsoleServer:
    """The console's HTTP(S) server: the Starlette app (:func:`~.handler.make_app`) on uvicorn,
    on a socket bound when made (so a taken port is an ``OSError`` at once).  ``serve_forever``
    runs it in the calling thread (its own event loop) until ``shutdown`` (from another thread),
    which waits for it to stop; ``server_close`` closes the socket.  The bounds of a client:
    ``request_timeout`` s to send a request, ``idle_timeout`` s without one, ``max_connections``
    at once (:data:`REQUEST_TIMEOUT_S`, :data:`IDLE_TIMEOUT_S`, :data:`MAX_CONNECTIONS`).
    ``streams``: the app's event streams, ended first by ``shutdown``."""

    def __init__(self, app: Any, sock: socket.socket, tls: ssl.SSLContext | None, *,
                 request_timeout: float = REQUEST_TIMEOUT_S, idle_timeout: int = IDLE_TIMEOUT_S,
                 max_connections: int = MAX_CONNECTIONS, streams: live.Streams | None = None) -> None:
        import uvicorn
        self.socket, self.tls, self.streams = sock, tls, streams
        self.server_address = sock.getsockname()
        config = uvicorn.Config(app, http=_protocol(request_timeout), log_config=None, access_log=False,
                                lifespan="off", server_header=False, timeout_keep_alive=idle_timeout,
                                limit_concurrency=max_connections,
                                # (open event streams end at once: shutdown stops them)
                                timeout_graceful_shutdown=2)
        config.load()
        config.ssl = tls     # our context (TLS 1.2 at least), not one uvicorn makes of file names
        self._uvicorn = uvicorn.Server(config)
        self._started = threading.Event()
        self._stopped = threading.Event()

    def serve_forever(self, poll_interval: float = 0.25) -> None:
        """Serve until :meth:`shutdown` (``poll_interval``: kept for the callers of the
        standard library's server; uvicorn looks every 0.1 s)."""
        self._started.set()
        try:
            self._uvicorn.run(sockets=[self.socket])
        finally:
            self._stopped.set()

    def shutdown(self) -> None:
        if self.streams is not None:
            self.streams.stop()
        self._uvicorn.should_exit = True
        if self._started.is_set():
            self._stopped.wait(10.0)

    def server_close(self) -> None:
        self.socket.close()


def make_server(console: Console, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, *,
                auth: _auth.Auth | None = None, tls: ssl.SSLContext | None = None,
                streams: live.Streams | None = None, **bounds: Any) -> ConsoleServer:
    """The HTTP(S) server of ``console`` (bound, not yet serving).  ``auth`` None: no login (keep
    it on loopback).  ``streams``: the bound of its event streams (default
    :class:`~.live.Streams`'s); ``bounds``: those of :class:`ConsoleServer`.  ``OSError`` if the
    port is taken."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host, port))
        sock.listen(128)
    except OSError:
        sock.close()
        raise
    port = sock.getsockname()[1]
    name = f"__Host-deltaplan-console-{port}" if tls is not None else f"deltaplan-console-{port}"
    streams = streams if streams is not None else live.Streams()
    handler = type("ConsoleHandler", (ConsoleHandler,), {"console": console, "auth": auth,
                                                         "tls": tls is not None, "cookie": name,
                                                         "streams": streams})
    return ConsoleServer(make_app(handler), sock, tls, streams=streams, **bounds)


def url_of(server: ConsoleServer) -> str:
    host, port = server.server_address[:2]
    scheme = "https" if server.tls is not None else "http"
    return f"{scheme}://{'[' + host + ']' if ':' in host else host}:{port}"


def serve(*, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, endpoint: str | None = None,
          robot_file: str | None = None, recordings: str | Path | None = None,
          password_file: str | None = None, require_login: bool = False,
          tls_cert: str | None = None, tls_key: str | None = None,
          ready: Callable[[str], Any] | None = None, stop: threading.Event | bus.StopFlag | None = None) -> int:
    """Run the console until SIGINT / SIGTERM (or ``stop``); prints ``console ready <url>``."""
    from shared.service import serve_until_stopped, watch_parent
    if bool(tls_cert) != bool(tls_key):
        raise InputError("give both --tls-cert and --tls-key, or neither")
    tls = tls_context(tls_cert, tls_key) if tls_cert and tls_key else None
    password_file = _auth.password_file_from(password_file)
    login = _auth.check_config(host, password_file, require_login)
    auth = _auth.Auth.from_file(password_file) if login and password_file else None  # (login: a file)
    robot = load_robot(robot_file)
    if stop is None:
        stop = bus.StopFlag()
    watch_parent(stop)
    console = Console(robot, endpoint=endpoint,
                      recordings=recordings or os.environ.get(ENV_RECORDINGS, "recordings"))
    try:
        server = make_server(console, host, port, auth=auth, tls=tls)
    except OSError as exc:
        raise TransportError(f"cannot serve on {host}:{port}: {exc.strerror or exc} (choose another --port)",
                             endpoint=f"{host}:{port}") from None
    if auth is not None and tls is None and not _auth.is_loopback(host):
        log.warning("warning: the login on %s:%s is plain HTTP: passwords and session cookies cross the network "
                    "unencrypted (give --tls-cert and --tls-key)", host, server.server_address[1])
    if auth is not None:
        roles = sorted({u.role for u in auth.users.values()})
        log.info("login required: %d user(s) (%s) from %s", len(auth.users), ", ".join(roles), password_file)
    console.start()
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.25}, name="console-http",
                              daemon=True)
    thread.start()
    line = f"console ready {url_of(server)}"
    print(line, flush=True)
    try:
        serve_until_stopped(stop, ready, line)
    finally:
        server.shutdown()
        server.server_close()
        console.close()
        log.info("stopped")
    return 0


def build_parser(prog: str = "python -m services.console") -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog, description="deltaplan's web console: plan, check, upload and "
                                                       "run trajectories from a browser")
    add_options(p)
    return p


def add_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--host", default=DEFAULT_HOST, help=f"address to serve on (default {DEFAULT_HOST}; any other "
                                                        "needs --password-file)")
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"HTTP port (default {DEFAULT_PORT})")
    bus.add_endpoint_option(p)
    p.add_argument("--robot", metavar="FILE", default=None,
                   help="robot config (TOML); default: the shipped CIIRC RL5-1450")
    p.add_argument("--recordings", metavar="DIR", default=None,
                   help=f"folder of the recorder's MCAP files (default ${ENV_RECORDINGS} or ./recordings)")
    g = p.add_argument_group("login and HTTPS (docs/security.md)")
    g.add_argument("--password-file", metavar="FILE", default=None,
                   help=f"the console's users as salted hashes (default ${_auth.ENV_PASSWORD_FILE}); when given, "
                        "every request needs a login")
    g.add_argument("--require-login", action="store_true",
                   help="require a login on loopback too (off loopback it always is)")
    g.add_argument("--tls-cert", metavar="PEM", default=None,
                   help="serve HTTPS with this certificate (e.g. deltaplan certs --names console)")
    g.add_argument("--tls-key", metavar="PEM", default=None, help="the certificate's private key")
    g.add_argument("--set-password", action="store_true",
                   help="add a user (or change its password) in --password-file, reading the password from the "
                        "terminal or stdin, and exit")
    g.add_argument("--user", default="operator", help="with --set-password: the user name (default operator)")
    g.add_argument("--role", choices=_auth.ROLES, default=None,
                   help="with --set-password: operator (plan, upload, execute, abort) or viewer (read only); "
                        "default operator, viewer for the user viewer")
    p.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))


def run_from_args(args: argparse.Namespace) -> int:
    from shared.service import setup_logging
    if args.set_password:
        return _auth.set_password(_auth.password_file_from(args.password_file), args.user, args.role)
    setup_logging(NAME, args.log_level)
    return serve(host=args.host, port=args.port, endpoint=args.endpoint, robot_file=args.robot,
                 recordings=args.recordings, password_file=args.password_file, require_login=args.require_login,
                 tls_cert=args.tls_cert, tls_key=args.tls_key)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return run_from_args(args)
    except DeltaplanError as exc:
        print(f"{NAME}: error: {exc}", file=sys.stderr)
        return exc.exit_code


__all__ = ["MAX_BODY", "Console", "ConsoleServer", "add_options", "main", "make_server", "plotly_js",
           "run_from_args", "serve", "tls_context", "url_of"]
