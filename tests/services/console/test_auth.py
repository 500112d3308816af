"""Who may use the console (services.console.auth and the server's checks): the credentials
file and --set-password, the refusal to serve off loopback without one, 401 without a session,
wrong passwords refused and slowed, a viewer who cannot move the robot, requests from another
origin refused, logout and expiry, and HTTPS with a certificate from shared.certs.  The HTTP
tests talk to a real server: in process (make_server with the real handler), or the console
process itself (python -m services.console / deltaplan console / deltaplan up)."""
from __future__ import annotations

import contextlib
import json
import ssl
import stat
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from shared import bus
from shared.certs import write_cert_set
from shared.config import load_robot
from shared.errors import InputError

from services.console import auth
from services.console.server import Console, make_server, tls_context, url_of
from tests.conftest import REPO, child_env
from tests.services.console.conftest import OPERATOR, VIEWER, start_console

ROBOT = load_robot(None)


# ============================================================================ helpers

class Client:
    """A browser-like HTTP client: keeps the session cookie, sends the console's own Origin on
    every POST unless told otherwise."""

    def __init__(self, url: str, context: ssl.SSLContext | None = None) -> None:
        self.url, self.context, self.cookie = url, context, None
        self.set_cookie: str | None = None

    def request(self, method: str, path: str, body=None, *, origin: str | None = "self", headers=None):
        h = {"Content-Type": "application/json"} if body is not None else {}
        if origin == "self":
            h["Origin"] = self.url
        elif origin is not None:
            h["Origin"] = origin
        if self.cookie:
            h["Cookie"] = self.cookie
        h.update(headers or {})
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(self.url + path, data=data, method=method, headers=h)
        try:
            with urllib.request.urlopen(req, timeout=20, context=self.context) as r:
                status, hdrs, raw = r.status, r.headers, r.read()
        except urllib.error.HTTPError as e:
            status, hdrs, raw = e.code, e.headers, e.read()
        cookie = hdrs.get("Set-Cookie")
        if cookie:
            self.set_cookie = cookie
            value = cookie.split(";")[0]
            self.cookie = value if value.split("=", 1)[1] else None
        return status, hdrs, (json.loads(raw) if raw and hdrs.get("Content-Type", "").startswith("application/json")
                              else raw)

    def get(self, path: str, **kw):
        return self.request("GET", path, **kw)

    def post(self, path: str, body=None, **kw):
        return self.request("POST", path, {} if body is None else body, **kw)

    def login(self, user: tuple[str, str]):
        return self.post("/api/login", {"user": user[0], "password": user[1]})


@contextlib.contextmanager
def serving(users_file: Path | None, *, tls: ssl.SSLContext | None = None, **auth_kw):
    """An in-process console (no bus) with a login from ``users_file`` (None: without one)."""
    console = Console(ROBOT, endpoint=f"tcp/127.0.0.1:{bus.free_port()}", recordings="/nonexistent")
    a = auth.Auth.from_file(users_file, **auth_kw) if users_file is not None else None
    server = make_server(console, "127.0.0.1", 0, auth=a, tls=tls)
    threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True).start()
    try:
        yield url_of(server)
    finally:
        server.shutdown()
        server.server_close()


@pytest.fixture
def secured(users_file):
    with serving(users_file, backoff=(0.6, 5.0)) as url:
        yield url


def run_cli(*args: str, stdin: str = "", env: dict | None = None, timeout: float = 30):
    return subprocess.run([sys.executable, "-m", *args], input=stdin, capture_output=True, text=True,
                          timeout=timeout, cwd=str(REPO), env=env or child_env())


# ============================================================================ credentials

def test_passwords_are_stored_as_salted_scrypt_hashes():
    a, b = auth.hash_password("same password"), auth.hash_password("same password")
    assert a.startswith("scrypt$16384$8$1$") and a != b  # salted
    assert auth.verify_password("same password", a) and auth.verify_password("same password", b)
    assert not auth.verify_password("same passwore", a)
    with pytest.raises(ValueError):
        auth.verify_password("x", "plain text")


def test_set_password_writes_a_hash_only_with_mode_0600(tmp_path):
    path = tmp_path / "users"
    r = run_cli("deltaplan", "console", "--set-password", "--password-file", str(path), "--user", "lab",
                "--role", "viewer", stdin="viewer secret\n")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().startswith(f"console: lab (viewer) written to {path}")
    env = child_env(**{auth.ENV_PASSWORD_FILE: str(path)})  # the file from the environment
    r = run_cli("services.console", "--set-password", stdin="operator secret\n", env=env)
    assert r.returncode == 0, r.stderr
    text = path.read_text()
    assert "secret" not in text and stat.S_IMODE(path.stat().st_mode) == 0o600
    users = auth.read_users(path)
    assert {u.name: u.role for u in users.values()} == {"lab": "viewer", "operator": "operator"}
    assert auth.verify_password("viewer secret", users["lab"].hash)
    # changing a password replaces the line
    r = run_cli("deltaplan", "console", "--set-password", "--password-file", str(path), "--user", "lab",
                "--role", "viewer", stdin="another secret\n")
    users = auth.read_users(path)
    assert len(users) == 2 and auth.verify_password("another secret", users["lab"].hash)
    r = run_cli("deltaplan", "console", "--set-password", "--password-file", str(path), stdin="short\n")
    assert r.returncode == 2 and r.stderr.strip() == "error: the password is too short (at least 8 characters)"


def test_a_password_in_clear_text_is_refused_naming_the_line(tmp_path):
    path = tmp_path / "users"
    path.write_text("# users\noperator:hunter22hunter22\n")
    with pytest.raises(InputError, match=r"users, row 2: expected name:role:scrypt"):
        auth.read_users(path)
    path.write_text("operator:admin:" + auth.hash_password("x" * 8) + "\n")
    with pytest.raises(InputError, match="role 'admin' is not one of viewer, operator"):
        auth.read_users(path)


def test_the_console_refuses_to_serve_off_loopback_without_a_password(tmp_path):
    for argv in (["deltaplan", "console", "--host", "0.0.0.0"],
                 ["services.console", "--host", "10.0.0.7", "--port", "0"],
                 ["deltaplan", "console", "--require-login"]):
        r = run_cli(*argv, timeout=20)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1, (argv, r.stderr)
        assert "the console needs a login" in lines[0] and "--password-file FILE" in lines[0]
        assert "console ready" not in r.stdout
    r = run_cli("deltaplan", "console", "--tls-cert", str(tmp_path / "none.pem"), "--tls-key",
                str(tmp_path / "none.key"))
    assert r.returncode == 2 and r.stderr.strip() == f"error: {tmp_path / 'none.pem'}: no TLS certificate file"


# ============================================================================ sessions over HTTP

def test_without_a_session_the_api_answers_401_with_json_and_the_page_shows_a_login(secured):
    c = Client(secured)
    for path in ("/api/info", "/api/runs", "/api/plan/r1", "/api/plan/r1/execution", "/api/nothing"):
        status, headers, body = c.get(path)
        assert status == 401 and headers["Content-Type"].startswith("application/json"), path
        assert body["error"]["kind"] == "auth" and body["error"]["message"] == "log in first"
    for path in ("/api/plan", "/api/plan/r1/execute", "/api/plan/r1/abort", "/api/runs/rl5-1450/r1/replay",
                 "/api/points/csv"):
        assert c.post(path, {"points": []})[0] == 401, path
    status, _h, page = c.get("/")
    assert status == 200 and b'id="login-form"' in page and b'type="password"' in page
    assert c.get("/static/app.js")[0] == 200
    assert c.get("/api/session")[2] == {"login": True, "user": None, "role": None, "tls": False,
                                       "idle_s": auth.IDLE_S}
    # a made-up cookie is no session
    c.cookie = "deltaplan-console-1=" + "A" * 43
    assert c.get("/api/info")[0] == 401


def test_a_login_gives_an_httponly_samesite_strict_cookie(secured):
    c = Client(secured)
    status, _h, who = c.login(OPERATOR)
    assert status == 200 and who["user"] == "operator" and who["role"] == "operator"
    attrs = [a.strip() for a in c.set_cookie.split(";")]
    port = secured.rsplit(":", 1)[1]
    name, token = attrs[0].split("=", 1)
    assert name == f"deltaplan-console-{port}" and len(token) >= 40
    assert {"HttpOnly", "SameSite=Strict", "Path=/", f"Max-Age={auth.LIFETIME_S}"} <= set(attrs)
    assert "Secure" not in attrs  # plain HTTP: a Secure cookie would never come back
    assert c.get("/api/info")[0] == 200 and c.get("/api/session")[2]["user"] == "operator"
    # the operator gets past every check: the run is unknown, not forbidden
    assert c.post("/api/plan/r1/execute")[0] == 404
    assert c.post("/api/plan", {"points": []})[0] == 422
    # a second login gets a new token and ends the first session
    first = c.cookie
    assert c.login(VIEWER)[0] == 200 and c.cookie != first
    assert Client(secured).get("/api/info", headers={"Cookie": first})[0] == 401


def test_a_wrong_password_is_refused_and_slowed(secured):
    c = Client(secured)
    t0 = time.monotonic()
    status, _h, body = c.login((OPERATOR[0], "operator-pass-2"))
    t_known = time.monotonic() - t0
    assert status == 401 and body["error"]["text"] == "Wrong user name or password."
    assert c.cookie is None and c.get("/api/info")[0] == 401
    # at once again, even with the right password: too soon (the back-off is per address)
    status, headers, body = c.login(OPERATOR)
    assert status == 429 and int(headers["Retry-After"]) >= 1 and "too many failed logins" in body["error"]["message"]
    assert c.cookie is None
    time.sleep(0.7)
    # a user that does not exist: refused the same way, after a hash of the same cost
    t0 = time.monotonic()
    status, _h, body = c.login(("nobody", OPERATOR[1]))
    t_unknown = time.monotonic() - t0
    assert status == 401 and body["error"]["text"] == "Wrong user name or password."
    assert t_known > 0.01 and t_unknown > 0.01  # scrypt ran for both (some 50 ms each)
    # the second failure in a row doubles the wait: after 0.7 s it is still too soon
    time.sleep(0.7)
    assert c.login(OPERATOR)[0] == 429
    time.sleep(0.7)
    assert c.login(OPERATOR)[0] == 200 and c.get("/api/info")[0] == 200
    # a success ends the back-off
    assert Client(secured).login((OPERATOR[0], "wrong-again"))[0] == 401


def test_a_viewer_sees_plans_and_runs_but_cannot_plan_upload_execute_or_abort(secured):
    c = Client(secured)
    status, _h, who = c.login(VIEWER)
    assert status == 200 and (who["user"], who["role"]) == ("lab", "viewer")
    assert c.get("/api/info")[0] == 200 and c.get("/api/runs")[0] == 200
    assert c.get("/api/plan/r1")[0] == 404 and c.get("/api/plan/r1/execution")[0] == 200
    assert c.post("/api/points/csv", {"points": []})[0] == 200   # a pure conversion, nothing moves
    for path in ("/api/plan", "/api/plan/r1/upload", "/api/plan/r1/execute", "/api/plan/r1/abort",
                 "/api/runs/rl5-1450/r1/replay"):
        status, _h, body = c.post(path, {"points": []})
        assert status == 403, path
        assert body["error"]["message"] == "lab is a viewer: only an operator may do this"


def test_a_request_from_another_origin_is_refused_even_with_a_session(secured):
    c = Client(secured)
    assert c.login(OPERATOR)[0] == 200
    for origin in ("http://evil.example", "null", secured.replace("http://", "https://"),
                   secured.replace("127.0.0.1", "localhost")):
        status, _h, body = c.post("/api/plan/r1/execute", origin=origin)
        assert status == 403 and body["error"]["kind"] == "forbidden", origin
    # neither Origin nor Referer: refused; the Referer of the console's own page: accepted
    status, _h, body = c.post("/api/plan/r1/execute", origin=None)
    assert status == 403 and "no Origin or Referer" in body["error"]["message"]
    assert c.post("/api/plan/r1/execute", origin=None, headers={"Referer": secured + "/"})[0] == 404
    assert c.post("/api/plan/r1/execute", origin=None, headers={"Referer": "http://evil.example/"})[0] == 403
    # a login from another site (login CSRF) is refused before the password is looked at
    other = Client(secured)
    status, _h, _b = other.post("/api/login", {"user": OPERATOR[0], "password": OPERATOR[1]},
                                origin="http://evil.example")
    assert status == 403 and other.cookie is None
    # the answers forbid framing (a page elsewhere cannot lay its buttons over ours)
    _s, headers, _b = c.get("/")
    assert headers["X-Frame-Options"] == "DENY" and "frame-ancestors 'none'" in headers["Content-Security-Policy"]


def test_logout_ends_the_session(secured):
    c = Client(secured)
    assert c.login(OPERATOR)[0] == 200
    token = c.cookie
    assert c.get("/api/info")[0] == 200
    status, _h, who = c.post("/api/logout")
    assert status == 200 and who["user"] is None and "Max-Age=0" in c.set_cookie and c.cookie is None
    c.cookie = token  # the old cookie, kept by someone
    assert c.get("/api/info")[0] == 401 and c.post("/api/plan/r1/abort")[0] == 401


def test_a_session_ends_after_its_idle_time(users_file):
    with serving(users_file, idle=0.6) as url:
        c = Client(url)
        assert c.login(OPERATOR)[0] == 200
        for _ in range(3):  # each request starts the idle time again
            time.sleep(0.3)
            assert c.get("/api/info")[0] == 200
        time.sleep(0.9)
        assert c.get("/api/info")[0] == 401


def test_the_open_console_answers_loopback_names_only(tmp_path):
    """Without a login (loopback), a page whose own name resolves to 127.0.0.1 (DNS rebinding)
    sends that name as Host: refused, GET and POST."""
    with serving(None) as url:
        port = url.rsplit(":", 1)[1]
        c = Client(url)
        assert c.get("/api/info")[0] == 200
        assert c.get("/api/session")[2]["login"] is False
        for host in (f"evil.example:{port}", f"10.0.0.7:{port}"):
            assert c.get("/api/info", headers={"Host": host})[0] == 403, host
            assert c.post("/api/plan/r1/execute", origin=f"http://{host}", headers={"Host": host})[0] == 403
        assert c.get("/api/info", headers={"Host": f"localhost:{port}"})[0] == 200


# ============================================================================ HTTPS

@pytest.fixture(scope="module")
def console_cert(tmp_path_factory):
    """A certificate as `deltaplan certs --names console --hosts 127.0.0.1,localhost` makes it."""
    out = tmp_path_factory.mktemp("console-certs")
    (files,) = write_cert_set(out, ["console"], hosts=["127.0.0.1", "localhost"])
    return files


def test_https_in_process_with_a_certificate_from_shared_certs(users_file, console_cert):
    with serving(users_file, tls=tls_context(console_cert.cert_pem, console_cert.key)) as url:
        assert url.startswith("https://")
        trusting = ssl.create_default_context(cafile=str(console_cert.cert_pem))
        c = Client(url, trusting)
        assert c.get("/api/session")[2]["tls"] is True
        assert c.login(OPERATOR)[0] == 200
        attrs = [a.strip() for a in c.set_cookie.split(";")]
        assert attrs[0].startswith(f"__Host-deltaplan-console-{url.rsplit(':', 1)[1]}=") and "Secure" in attrs
        assert c.get("/api/info")[0] == 200
        # an http:// Origin is another origin than the https:// page
        assert c.post("/api/plan/r1/execute", origin=url.replace("https:", "http:"))[0] == 403
        # a client that does not trust the certificate does not connect; nor does plain HTTP
        with pytest.raises(urllib.error.URLError, match="CERTIFICATE_VERIFY_FAILED"):
            Client(url, ssl.create_default_context()).get("/api/session")
        with pytest.raises((urllib.error.URLError, ConnectionError, OSError)):
            Client(url.replace("https:", "http:")).get("/api/session")
        assert c.get("/api/info")[0] == 200  # the server still serves after the bad clients


def test_the_console_process_serves_https_with_a_login(spawn, users_file, console_cert):
    url, proc = start_console(spawn, "--endpoint", f"tcp/127.0.0.1:{bus.free_port()}", "--password-file",
                              str(users_file), "--tls-cert", str(console_cert.cert_pem), "--tls-key",
                              str(console_cert.key))
    assert url.startswith("https://127.0.0.1:")
    c = Client(url, ssl.create_default_context(cafile=str(console_cert.cert_pem)))
    assert c.get("/api/info")[0] == 401  # a password file on loopback: the login is on
    assert c.login(VIEWER)[0] == 200 and c.get("/api/info")[0] == 200
    assert c.post("/api/plan/r1/execute")[0] == 403
    assert not any("plain HTTP" in line for line in proc.stderr)
    assert any("login required: 2 user(s) (operator, viewer)" in line for line in proc.stderr), proc.stderr


def test_a_login_over_plain_http_off_loopback_warns_once(spawn, users_file):
    url, proc = start_console(spawn, "--endpoint", f"tcp/127.0.0.1:{bus.free_port()}", "--password-file",
                              str(users_file), host="0.0.0.0")
    warnings = [line for line in proc.stderr if "warning" in line]
    assert len(warnings) == 1 and "plain HTTP" in warnings[0] and "--tls-cert" in warnings[0], proc.stderr
    c = Client(url)
    assert c.get("/api/info")[0] == 401
    assert c.login(OPERATOR)[0] == 200 and c.get("/api/info")[0] == 200
