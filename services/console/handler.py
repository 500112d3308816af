"""The console's HTTP plumbing (standard library ``http.server``): the route table, who is
asking (host, origin, session, role), the JSON body (typed, bounded), the one place where an
error becomes its status code, and the static files.  The routes themselves are
:mod:`.routes`.

Status codes of a refusal: 400 the request is not what the route takes (not JSON, not an
object, nested too deep, a bad ``Content-Length``, a field of the wrong JSON type or an unknown
one, text beyond its bound, a bad name in the path); 422 a well-formed request whose values are
invalid (any :class:`~shared.errors.DeltaplanError` a route raises: a cell that is no number, a
point that breaks a rule, a limit above the robot's); 401 / 403 who is asking; 404 nothing
there; 413 / 415 / 411 the body's size, type and framing; 503 / 504 the bus.
"""
from __future__ import annotations

import contextlib
import importlib.util
import logging
import mimetypes
import re
from http.cookies import CookieError, SimpleCookie
from http.server import BaseHTTPRequestHandler
from pathlib import Path
from typing import TYPE_CHECKING, Any
from urllib.parse import urlsplit

from shared import names
from shared.errors import DeltaplanError

from services.console import auth as _auth
from services.console import json_body

if TYPE_CHECKING:
    from services.console.console import Console

log = logging.getLogger("deltaplan.console")

STATIC = Path(__file__).with_name("static")
MAX_BODY = 8 * 1024 * 1024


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

_ROUTES: list[tuple[str, re.Pattern, str, str | None]] = []
#: what a role may reach; None: anyone (the login itself)
_RANK = {None: 0, "viewer": 1, "operator": 2}


def route(method: str, pattern: str, need: str | None = "viewer"):
    """An API route; ``need`` the least role that may call it when the console has a login."""
    def wrap(fn):
        _ROUTES.append((method, re.compile(f"^{pattern}$"), fn.__name__, need))
        return fn
    return wrap


_NAME = r"([^/]+)"
#: route parts that are names (shared.names): checked, by their group name, before the handler
_RUN = r"(?P<run>[^/]+)"
_ROBOT = r"(?P<robot>[^/]+)"


class Handler(BaseHTTPRequestHandler):
    server_version = "deltaplan-console"
    protocol_version = "HTTP/1.1"
    timeout = 60  # s without a byte from the client (a TLS handshake included): the connection is dropped
    console: Console  # set on the subclass made by make_server
    auth: _auth.Auth | None = None  # None: no login (loopback only)
    tls: bool = False
    cookie: str = "deltaplan-console"
    user: _auth.Session | None = None

    # ------------------------------------------------------------------ plumbing

    def log_message(self, format: str, *args: Any) -> None:
        log.debug("%s %s", self.address_string(), format % args)

    def _send(self, status: int, body: bytes, ctype: str, headers: dict[str, str] | None = None) -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("X-Content-Type-Options", "nosniff")
        # no framing (a page elsewhere cannot overlay the buttons) and no Referer to other sites
        self.send_header("X-Frame-Options", "DENY")
        self.send_header("Content-Security-Policy", "frame-ancestors 'none'")
        self.send_header("Referrer-Policy", "same-origin")
        for k, v in (headers or {}).items():
            self.send_header(k, v)
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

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

    def _body(self) -> dict[str, Any]:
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
        if n < 0:  # rfile.read(-1) would read until the client closes: unbounded
            self.close_connection = True
            raise json_body.ApiError(400, "bad Content-Length")
        if n > MAX_BODY:
            self.close_connection = True  # its body is not read: the connection cannot go on
            raise json_body.ApiError(413, f"request larger than {MAX_BODY // (1024 * 1024)} MiB")
        raw = self.rfile.read(n) if n else b"{}"
        data = json_body.loads(raw)
        if not isinstance(data, dict):
            raise json_body.ApiError(400, "the request must be a JSON object")
        return data

    def _dispatch(self, method: str) -> None:
        path = urlsplit(self.path).path
        try:
            for m, rx, name, need in _ROUTES:
                if m == method or (m == "GET" and method == "HEAD"):
                    match = rx.match(path)
                    if match:
                        self._check_request(method, need)
                        for part, value in match.groupdict().items():
                            names.validate_name(value, part)  # '..', '%2e%2e', look-alikes: 400
                        getattr(self, name)(*match.groups())
                        return
            if method in ("GET", "HEAD") and not path.startswith("/api/"):
                self._check_request(method, None)  # the page and its files: the login form is on it
                self._static(path)
                return
            self._check_request(method, "viewer")  # no route: tell the unknown nothing
            raise json_body.ApiError(404, f"no {method} {path}")
        except json_body.ApiError as exc:
            retry = exc.body.get("error", {}).pop("retry_after", None)
            if retry is not None:
                exc.body["error"]["retry_after"] = retry
            headers = {"Retry-After": str(retry)} if retry is not None else None
            self._json(exc.status, exc.body, headers)
        except names.InvalidName as exc:
            self._json(400, {"error": {"message": str(exc), "text": str(exc), "kind": exc.code,
                                       "field": exc.field}})
        except DeltaplanError as exc:
            self._json(422, {"error": {"message": str(exc), "text": str(exc), "kind": exc.code}})
        except (BrokenPipeError, ConnectionResetError):
            pass
        except Exception as exc:
            log.exception("%s %s", method, path)
            with contextlib.suppress(Exception):
                self._json(500, {"error": {"message": f"internal error: {type(exc).__name__}: {exc}",
                                           "text": "Something went wrong inside the console; the log has details."}})

    def do_GET(self) -> None:
        self._dispatch("GET")

    def do_HEAD(self) -> None:
        self._dispatch("HEAD")

    def do_POST(self) -> None:
        self._dispatch("POST")

    def do_PUT(self) -> None:
        self._dispatch("PUT")

    def do_DELETE(self) -> None:
        self._dispatch("DELETE")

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
