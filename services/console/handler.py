"""The console's HTTP plumbing, on Starlette (ASGI, served by uvicorn: :mod:`.server`): the
route table, who is asking (host, origin, session, role), the JSON body (typed, bounded), the
one place where an error becomes its status code, and the static files.  The routes themselves
are :mod:`.routes`; each runs in a worker thread (they wait on the bus and on scrypt), one
:class:`Handler` a request.

Status codes of a refusal: 400 the request is not what the route takes (not JSON, not an
object, nested too deep, a bad ``Content-Length``, a field of the wrong JSON type or an unknown
one, text beyond its bound, a bad name in the path); 422 a well-formed request whose values are
invalid (any :class:`~shared.errors.DeltaplanError` a route raises: a cell that is no number, a
point that breaks a rule, a limit above the robot's); 401 / 403 who is asking; 404 nothing
there; 413 / 415 / 411 the body's size, type and framing; 503 / 504 the bus.

Paths are matched as the client sent them (``raw_path``, not percent-decoded), so a name in a
route is checked as sent: ``%2e%2e`` and ``a%2fb`` are names :mod:`shared.names` refuses (400),
never a path that reaches elsewhere.
"""
from __future__ import annotations

import importlib.util
import logging
import mimetypes
import re
from collections.abc import Awaitable, Callable
from http.cookies import CookieError, SimpleCookie
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar
from urllib.parse import urlsplit

from starlette.applications import Starlette
from starlette.concurrency import run_in_threadpool
from starlette.convertors import Convertor, register_url_convertor
from starlette.requests import ClientDisconnect, Request
from starlette.responses import Response
from starlette.routing import Route
from starlette.types import ASGIApp, Receive, Scope, Send

from shared import names
from shared.errors import DeltaplanError, shorten

from services.console import auth as _auth
from services.console import json_body

if TYPE_CHECKING:
    from services.console.console import Console

log = logging.getLogger("deltaplan.console")

STATIC = Path(__file__).with_name("static")
#: the largest request body a route takes [bytes] (a route may take less: the login)
MAX_BODY = 8 * 1024 * 1024
#: the largest body of the routes anyone may call, logged in or not (login, logout) [bytes]
MAX_OPEN_BODY = 16 * 1024


def plotly_js() -> Path | None:
    """plotly.min.js: from the Python plotly package when installed, else the vendored copy."""
    spec = importlib.util.find_spec("plotly")
    if spec is not None and spec.submodule_search_locations:
        for loc in spec.submodule_search_locations:
            p = Path(loc) / "package_data" / "plotly.min.js"
            if p.is_file():
                return p
    p = STATIC / "plotly.min.js"
    return p if p.is_file() else None

#: (method, Starlette path, route method's name, the least role, its largest body [bytes]);
#: made by :func:`route`
_ROUTES: list[tuple[str, str, str, str | None, int]] = []
#: what a role may reach; None: anyone (the login itself)
_RANK = {None: 0, "viewer": 1, "operator": 2}
#: the path parameters that are names (shared.names): checked before the route runs
_NAMES = ("robot", "run")


def route(method: str, path: str, need: str | None = "viewer"):
    """An API route (a Starlette path, ``{run}`` a parameter); ``need`` the least role that may
    call it when the console has a login.  A route of any method but GET takes a JSON body
    (:meth:`Handler._body`) of at most :data:`MAX_BODY` bytes, :data:`MAX_OPEN_BODY` for a route
    anyone may call."""
    limit = MAX_OPEN_BODY if need is None else MAX_BODY

    def wrap(fn):
        _ROUTES.append((method, path, fn.__name__, need, limit))
        return fn
    return wrap


def _size(n: int) -> str:
    return f"{n // (1024 * 1024)} MiB" if n >= 1024 * 1024 else f"{n // 1024} KiB"


class _CommandConvertor(Convertor):
    """The commands of a plan's path (``/api/plan/<run>/upload``)."""

    regex = "upload|execute|abort"

    def convert(self, value: str) -> str:
        return value

    def to_string(self, value: str) -> str:
        return value


register_url_convertor("command", _CommandConvertor())


class Handler:
    """One request as the routes see it: its headers, client, session, and the answer they give
    (``_json`` / ``_send`` set :attr:`response`).  ``make_app`` makes a subclass carrying the
    console, auth, TLS flag and cookie name."""

    console: ClassVar[Console]  # set on the subclass made by make_app
    auth: ClassVar[_auth.Auth | None] = None  # None: no login (loopback only)
    tls: ClassVar[bool] = False
    cookie: ClassVar[str] = "deltaplan-console"

    def __init__(self, request: Request) -> None:
        self.request = request
        self.command = request.method
        self.headers = request.headers
        client = request.client
        self.client_address = (client.host, client.port) if client is not None else ("", 0)
        self.user: _auth.Session | None = None
        self.close_connection = False
        self.response: Response | None = None
        self.raw_body = b""   # read on the event loop before the route runs (_read_body)

    # ------------------------------------------------------------------ plumbing

    def _send(self, status: int, body: bytes | Response, ctype: str = "",
              headers: dict[str, str] | None = None) -> None:
        """The answer: ``body`` with its type, or a ready response (a stream), with the headers
        every answer has."""
        if isinstance(body, Response):
            response = body
        else:
            response = Response(body, status, media_type=None)
            response.headers["Content-Type"] = ctype
        h = response.headers
        h["X-Content-Type-Options"] = "nosniff"
        # no framing (a page elsewhere cannot overlay the buttons) and no Referer to other sites
        h["X-Frame-Options"] = "DENY"
        h["Content-Security-Policy"] = "frame-ancestors 'none'"
        h["Referrer-Policy"] = "same-origin"
        for k, v in (headers or {}).items():
            h[k] = v
        if self.close_connection:
            h["Connection"] = "close"
        self.response = response

    def _json(self, status: int, data: Any, headers: dict[str, str] | None = None) -> None:
        self._send(status, json_body.dumps(data), "application/json; charset=utf-8",
                   {"Cache-Control": "no-store", **(headers or {})})

    # ------------------------------------------------------------------ who is asking

    def _token(self) -> str | None:
        raw = self.headers.get("Cookie")
        if not raw:
            return None
        try:
            jar = SimpleCookie(raw)
        except CookieError:
            return None
        morsel = jar.get(self.cookie)
        return morsel.value if morsel is not None else None

    def _check_request(self, method: str, need: str | None) -> None:
        """Host, origin, session and role of a request (ApiError when refused)."""
        if self.auth is None:
            # no login: the console is on loopback; a page on another site that resolves its own
            # name to 127.0.0.1 (DNS rebinding) sends that name as Host
            host = urlsplit("//" + self.headers.get("Host", "")).hostname
            if host and not _auth.is_loopback(host):
                raise json_body.ApiError(403, f"the console without a login answers loopback names only, not {host!r}",
                                   kind="forbidden")
            if method not in ("GET", "HEAD"):
                origin = self.headers.get("Origin")
                if origin and urlsplit(origin).netloc != self.headers.get("Host", ""):
                    raise json_body.ApiError(403, f"requests from {origin} are not accepted", kind="forbidden")
            return
        if method not in ("GET", "HEAD"):
            why = _auth.same_origin(self.headers.get("Origin"), self.headers.get("Referer"),
                                    "https" if self.tls else "http", self.headers.get("Host", ""))
            if why:
                raise json_body.ApiError(403, why, kind="forbidden")
        self.user = self.auth.session(self._token())
        if need is None:
            return
        if self.user is None:
            raise json_body.ApiError(401, "log in first", kind="auth", login=True,
                               text="Your session has ended or you have not logged in: log in again.")
        if _RANK[self.user.role] < _RANK[need]:
            raise json_body.ApiError(403, f"{self.user.user} is a {self.user.role}: only an {need} may do this",
                               kind="forbidden", text=f"You are logged in as a {self.user.role}: only an "
                                                       f"{need} may do this.")

    async def _read_body(self, limit: int) -> bytes:
        """The request's body, read on the event loop (no worker thread waits on a slow
        client; uvicorn's protocol bounds the time it takes, :mod:`.server`), after its type,
        framing and size were checked from the headers alone: 415 not JSON, 411 a
        ``Transfer-Encoding``, 400 a bad ``Content-Length``, 413 over ``limit`` bytes (never
        read)."""
        ctype = self.headers.get("Content-Type", "").split(";")[0].strip().lower()
        if ctype != "application/json":
            raise json_body.ApiError(415, "send JSON (Content-Type: application/json)")
        if self.headers.get("Transfer-Encoding"):
            self.close_connection = True
            raise json_body.ApiError(411, "send the body with a Content-Length (no Transfer-Encoding)")
        try:
            n = int(self.headers.get("Content-Length", "0"))
        except ValueError:
            n = -1
        if n < 0:
            self.close_connection = True
            raise json_body.ApiError(400, "bad Content-Length")
        if n > limit:
            self.close_connection = True  # its body is not read: the connection cannot go on
            raise json_body.ApiError(413, f"request larger than {_size(limit)}")
        if n == 0:
            return b""
        try:
            return await self.request.body()      # (h11 hands over exactly n bytes)
        except ClientDisconnect:
            self.close_connection = True
            raise json_body.ApiError(400, "the request's body did not arrive whole") from None

    def _body(self) -> dict[str, Any]:
        """The request's JSON object (a route of any method but GET; its bytes were read and
        checked by :meth:`_read_body`); no body is ``{}``."""
        data = json_body.loads(self.raw_body or b"{}")
        if not isinstance(data, dict):
            raise json_body.ApiError(400, "the request must be a JSON object")
        return data

    async def answer(self, name: str | None, need: str | None, params: dict[str, str], limit: int) -> Response:
        """Answer with route ``name`` (None: no route; the page's files on GET): who is asking
        and the names in the path are checked and the body read on the event loop, then the
        route runs in a worker thread.  Every refusal becomes its status code here."""
        try:
            if name is not None:
                self._check_request(self.command, need)
                for part in _NAMES:
                    if part in params:
                        names.validate_name(params[part], part)  # '..', '%2e%2e', look-alikes: 400
                if self.command not in ("GET", "HEAD"):
                    self.raw_body = await self._read_body(limit)
            await run_in_threadpool(self._run, name, params)
        except Exception as exc:  # noqa: BLE001 - each kind its status code in _refuse; none escapes
            self._refuse(exc)
        assert self.response is not None
        return self.response

    def _run(self, name: str | None, params: dict[str, str]) -> None:
        if name is not None:
            getattr(self, name)(**params)
            return
        method, path = self.command, self.request.scope["path"]
        if method in ("GET", "HEAD") and not path.startswith("/api/"):
            self._check_request(method, None)  # the page and its files: the login form is on it
            self._static(path)
            return
        self._check_request(method, "viewer")  # no route: tell the unknown nothing
        raise json_body.ApiError(404, f"no {method} {path}")

    def _refuse(self, exc: Exception) -> None:
        """The answer to a refusal: its status code and one-line JSON (never a traceback)."""
        if isinstance(exc, json_body.ApiError):
            retry = exc.body.get("error", {}).pop("retry_after", None)
            if retry is not None:
                exc.body["error"]["retry_after"] = retry
            headers = {"Retry-After": str(retry)} if retry is not None else None
            self._json(exc.status, exc.body, headers)
        elif isinstance(exc, names.InvalidName):
            self._json(400, {"error": {"message": str(exc), "text": str(exc), "kind": exc.code,
                                       "field": exc.field}})
        elif isinstance(exc, DeltaplanError):
            self._json(422, {"error": {"message": str(exc), "text": str(exc), "kind": exc.code}})
        else:
            log.error("%s %s", self.command, self.request.scope["path"], exc_info=exc)
            first = shorten(str(exc).strip().split("\n", 1)[0])    # (one line: the log has the traceback)
            self._json(500, {"error": {"message": f"internal error: {type(exc).__name__}: {first}",
                                       "text": "Something went wrong inside the console; the log has details."}})

    # ------------------------------------------------------------------ static files

    def _static(self, path: str) -> None:
        if path in ("/", "/index.html"):
            target = STATIC / "index.html"
        elif path == "/static/plotly.min.js":
            js = plotly_js()
            if js is None:
                raise json_body.ApiError(404, "plotly.min.js is missing: install the plotly package or vendor the file")
            target = js
        elif path.startswith("/static/"):
            name = path[len("/static/"):]
            if not re.fullmatch(r"[A-Za-z0-9_.-]+", name) or name.startswith("."):
                raise json_body.ApiError(404, f"no file {path}")
            target = STATIC / name
        elif path == "/favicon.ico":
            self._send(204, b"", "image/x-icon")
            return
        else:
            raise json_body.ApiError(404, f"no page {path}")
        if not target.is_file():
            raise json_body.ApiError(404, f"no file {path}")
        ctype = mimetypes.guess_type(target.name)[0] or "application/octet-stream"
        if ctype.startswith("text/") or ctype.endswith("javascript"):
            ctype += "; charset=utf-8"
        cache = "max-age=86400" if target.name == "plotly.min.js" else "no-cache"
        self._send(200, target.read_bytes(), ctype, {"Cache-Control": cache})


# ====================================================================== the ASGI app

def _endpoint(handler: type[Handler], name: str | None, need: str | None, limit: int
              ) -> Callable[[Request], Awaitable[Response]]:
    async def endpoint(request: Request) -> Response:
        params = {k: str(v) for k, v in request.path_params.items()} if name is not None else {}
        return await handler(request).answer(name, need, params, limit)
    return endpoint


def _raw_path(app: ASGIApp) -> ASGIApp:
    """Route on the path as the client sent it (not percent-decoded): see the module's doc."""
    async def asgi(scope: Scope, receive: Receive, send: Send) -> None:
        raw = scope.get("raw_path")
        if scope["type"] in ("http", "websocket") and raw:
            scope = {**scope, "path": raw.decode("latin-1").split("?", 1)[0]}
        await app(scope, receive, send)
    return asgi


def make_app(handler: type[Handler]) -> ASGIApp:
    """The ASGI app of ``handler`` (a subclass carrying console, auth, tls and cookie): its
    routes (:func:`route`); any other path or method is the page's files on GET, else a 404,
    answered by the handler as every answer (its checks first, JSON, the headers)."""
    routes = [Route(path, _endpoint(handler, name, need, limit), methods=[method])
              for method, path, name, need, limit in _ROUTES]
    other = _endpoint(handler, None, None, 0)

    async def no_route(request: Request, _exc: Exception) -> Response:
        return await other(request)
    # (Starlette's own 404 and 405, of a path no route has and of a method a route does not take)
    return _raw_path(Starlette(routes=routes, exception_handlers={404: no_route, 405: no_route}))
