"""Who may use the console: the credentials file, sessions, login back-off and the same-origin check.

The credentials file (``--password-file`` or ``$DELTAPLAN_CONSOLE_PASSWORD_FILE``) holds salted
scrypt hashes only, one user a line, made by ``deltaplan console --set-password``::

    # deltaplan console users: name:role:scrypt$N$r$p$salt$hash (base64)
    operator:operator:scrypt$16384$8$1$...$...
    lab:viewer:scrypt$16384$8$1$...$...

Roles: ``viewer`` sees the plans, the runs and the progress of an execution; ``operator`` may
also plan, upload, execute, abort and replay.  A login gives a random session token in an
HttpOnly, SameSite=Strict cookie (Secure on HTTPS) that ends after ``idle`` seconds without a
request, ``lifetime`` seconds after the login, or at logout.  Failed logins are slowed per
client address (``backoff``); the password is compared in constant time, and a user who does
not exist costs the same hash as one who does.
"""
from __future__ import annotations

import base64
import getpass
import hashlib
import hmac
import ipaddress
import math
import os
import re
import secrets
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO
from urllib.parse import urlsplit

from shared.backoff import Backoff, client_key
from shared.errors import InputError

ENV_PASSWORD_FILE = "DELTAPLAN_CONSOLE_PASSWORD_FILE"
#: the address the console serves on by default (loopback: no login needed); here, not in the
#: server module, so `deltaplan up` checks the console's options without importing the server
DEFAULT_HOST = "127.0.0.1"
ROLES = ("viewer", "operator")
#: scrypt cost: 16 MiB and some 50 ms a hash on the testbed PCs
SCRYPT_N, SCRYPT_R, SCRYPT_P, SCRYPT_LEN = 2 ** 14, 8, 1, 32
SALT_BYTES = 16
MIN_PASSWORD = 8
IDLE_S = 60 * 60            # a session ends after an hour without a request ...
LIFETIME_S = 12 * 60 * 60   # ... and 12 h after its login at the latest
MAX_SESSIONS = 256
_USER = re.compile(r"^[A-Za-z0-9_.@-]{1,64}$")
_HASHES = threading.BoundedSemaphore(2)   # at most two scrypt computations at a time (16 MiB each)


# =========================================================================== hashing

def hash_password(password: str, *, n: int = SCRYPT_N, r: int = SCRYPT_R, p: int = SCRYPT_P) -> str:
    """``scrypt$N$r$p$salt$hash`` of ``password`` with a fresh random salt."""
    salt = secrets.token_bytes(SALT_BYTES)
    dk = hashlib.scrypt(password.encode(), salt=salt, n=n, r=r, p=p, dklen=SCRYPT_LEN, maxmem=0x7FFFFFFF)
    b64 = lambda b: base64.b64encode(b).decode()  # noqa: E731
    return f"scrypt${n}${r}${p}${b64(salt)}${b64(dk)}"


def _parse_hash(text: str) -> tuple[int, int, int, bytes, bytes]:
    parts = text.split("$")
    if len(parts) != 6 or parts[0] != "scrypt":
        raise ValueError("not a scrypt$N$r$p$salt$hash")
    n, r, p = (int(x) for x in parts[1:4])
    if n < 2 or n & (n - 1) or not 1 <= r <= 64 or not 1 <= p <= 16 or n > 2 ** 20:
        raise ValueError("bad scrypt parameters")
    salt, dk = base64.b64decode(parts[4], validate=True), base64.b64decode(parts[5], validate=True)
    if len(salt) < 8 or len(dk) < 16:
        raise ValueError("salt or hash too short")
    return n, r, p, salt, dk


def verify_password(password: str, stored: str) -> bool:
    """Whether ``password`` matches ``stored`` (compared in constant time)."""
    n, r, p, salt, dk = _parse_hash(stored)
    with _HASHES:
        got = hashlib.scrypt(password.encode(), salt=salt, n=n, r=r, p=p, dklen=len(dk), maxmem=0x7FFFFFFF)
    return hmac.compare_digest(got, dk)


# =========================================================================== the credentials file

@dataclass(frozen=True)
class User:
    name: str
    role: str
    hash: str


def read_users(path: str | Path) -> dict[str, User]:
    """The users of a credentials file; an :class:`InputError` naming the file and line if it is
    bad (a password in clear text, say) or holds nobody."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot read the console's password file: {exc.strerror or exc}", path=str(p)) from None
    users: dict[str, User] = {}
    for i, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split(":")
        if len(parts) != 3:
            raise InputError("expected name:role:scrypt$... (make the file with deltaplan console --set-password; "
                             "it holds hashes, never a password)", path=str(p), row=i)
        name, role, stored = parts
        if not _USER.match(name):
            raise InputError(f"bad user name {name!r}", path=str(p), row=i)
        if role not in ROLES:
            raise InputError(f"role {role!r} is not one of {', '.join(ROLES)}", path=str(p), row=i)
        try:
            _parse_hash(stored)
        except (ValueError, TypeError) as exc:
            raise InputError(f"user {name}: {exc} (make it with deltaplan console --set-password)",
                             path=str(p), row=i) from None
        users[name] = User(name, role, stored)
    if not users:
        raise InputError("no users in the console's password file (add one with deltaplan console --set-password)",
                         path=str(p))
    return users


def write_user(path: str | Path, name: str, role: str, password: str) -> None:
    """Add ``name`` (or replace its role and password) in the credentials file, written anew
    with mode 0600."""
    if not _USER.match(name):
        raise InputError(f"bad user name {name!r}: letters, digits and _.@- only")
    if role not in ROLES:
        raise InputError(f"role {role!r} is not one of {', '.join(ROLES)}")
    if len(password) < MIN_PASSWORD:
        raise InputError(f"the password is too short (at least {MIN_PASSWORD} characters)")
    p = Path(path)
    users = read_users(p) if p.exists() and p.stat().st_size else {}
    users[name] = User(name, role, hash_password(password))
    lines = ["# deltaplan console users: name:role:scrypt$N$r$p$salt$hash (base64); "
             "made by deltaplan console --set-password"]
    lines += [f"{u.name}:{u.role}:{u.hash}" for u in users.values()]
    tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write("\n".join(lines) + "\n")
        os.chmod(tmp, 0o600)
        os.replace(tmp, p)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise InputError(f"cannot write the console's password file: {exc.strerror or exc}", path=str(p)) from None


def read_new_password(stdin: TextIO | None = None, err: TextIO | None = None) -> str:
    """The new password: asked twice on a terminal, else the first line of stdin."""
    stdin = stdin or sys.stdin
    if stdin.isatty():
        first = getpass.getpass("new console password: ", stream=err)
        if getpass.getpass("again: ", stream=err) != first:
            raise InputError("the two passwords differ")
        return first
    line = stdin.readline()
    if not line:
        raise InputError("no password on stdin")
    return line.rstrip("\r\n")


def set_password(path: str | Path | None, name: str, role: str | None) -> int:
    """``deltaplan console --set-password``: one line on stdout saying what was written."""
    if not path:
        raise InputError(f"--set-password needs --password-file FILE (or ${ENV_PASSWORD_FILE})")
    role = role or ("viewer" if name == "viewer" else "operator")
    write_user(path, name, role, read_new_password())
    print(f"console: {name} ({role}) written to {path} (a salted scrypt hash, mode 0600); "
          f"restart the console to use it")
    return 0


# =========================================================================== policy

def is_loopback(host: str) -> bool:
    h = host.strip("[]")
    if h == "localhost":
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        return False


def password_file_from(option: str | None) -> str | None:
    return option or os.environ.get(ENV_PASSWORD_FILE) or None


def check_config(host: str, password_file: str | None, require_login: bool, *, prefix: str = "--") -> bool:
    """Whether the console needs a login; an :class:`InputError` when it needs one and has no
    credentials.  A login is needed off loopback, with ``require_login``, or whenever a
    password file is configured.  ``prefix``: of the option names in the message
    (``--console-`` for ``deltaplan up``)."""
    if password_file:
        read_users(password_file)
        return True
    if require_login or not is_loopback(host):
        why = f"{prefix}require-login" if require_login and is_loopback(host) else f"listening on {host}"
        raise InputError(f"the console needs a login when {why}: give {prefix}password-file FILE (or "
                         f"${ENV_PASSWORD_FILE}), made by deltaplan console --set-password --password-file FILE")
    return False


# =========================================================================== sessions and back-off

@dataclass
class Session:
    token: str
    user: str
    role: str
    created: float
    seen: float

    def expires(self, idle: float, lifetime: float) -> float:
        return min(self.seen + idle, self.created + lifetime)


class LoginRefused(Exception):
    def __init__(self, status: int, message: str, retry_after: float = 0.0) -> None:
        super().__init__(message)
        self.status, self.message, self.retry_after = status, message, retry_after


@dataclass
class Auth:
    """The users, the open sessions and the failed logins of one console."""

    users: dict[str, User]
    idle: float = IDLE_S
    lifetime: float = LIFETIME_S
    #: back-off after the n-th failure in a row from one address: base * 2^(n-1), at most cap
    #: (shared.backoff: the same rule as the simulated PLC's)
    backoff: tuple[float, float] = (1.0, 60.0)
    sessions: dict[str, Session] = field(default_factory=dict)
    lock: threading.Lock = field(default_factory=threading.Lock)
    _dummy: str = field(default_factory=lambda: hash_password(secrets.token_urlsafe(16)))
    failures: Backoff = field(init=False)

    def __post_init__(self) -> None:
        self.failures = Backoff(*self.backoff)

    @classmethod
    def from_file(cls, path: str | Path, **kw) -> Auth:
        return cls(read_users(path), **kw)

    def _client(self, address: str) -> str:
        """The back-off key of a client: its address (an IPv6 client by its /64)."""
        return client_key(address)

    def login(self, address: str, name: str, password: str) -> Session:
        """A new session, or :class:`LoginRefused` (401 wrong name or password, 429 too soon
        after a failure from this address)."""
        key = self._client(address)
        wait = self.failures.begin(key)
        if wait:
            wait = max(wait, 1.0)
            raise LoginRefused(429, f"too many failed logins from {address}: try again in {math.ceil(wait)} s",
                               retry_after=wait)
        ok = False
        try:
            user = self.users.get(name)
            ok = verify_password(password, user.hash if user else self._dummy) and user is not None
        finally:
            wait = self.failures.end(key, ok)
        if not ok or user is None:
            raise LoginRefused(401, "wrong user name or password", retry_after=wait)
        now = time.monotonic()
        with self.lock:
            self._prune(now)
            if len(self.sessions) >= MAX_SESSIONS:  # the oldest session makes room
                del self.sessions[min(self.sessions.values(), key=lambda s: s.seen).token]
            s = Session(secrets.token_urlsafe(32), user.name, user.role, now, now)
            self.sessions[s.token] = s
            return s

    def _prune(self, now: float) -> None:
        for t in [t for t, s in self.sessions.items() if s.expires(self.idle, self.lifetime) <= now]:
            del self.sessions[t]

    def session(self, token: str | None) -> Session | None:
        """The live session of ``token`` (its idle time starts again), or None."""
        if not token:
            return None
        now = time.monotonic()
        with self.lock:
            s = self.sessions.get(token)
            if s is None:
                return None
            if s.expires(self.idle, self.lifetime) <= now:
                del self.sessions[token]
                return None
            s.seen = now
            return s

    def logout(self, token: str | None) -> bool:
        with self.lock:
            return self.sessions.pop(token or "", None) is not None


# =========================================================================== same origin

def same_origin(origin: str | None, referer: str | None, scheme: str, host: str) -> str | None:
    """None when the request comes from ``scheme://host`` by its Origin (else its Referer), or why
    not.  A request with neither is refused: browsers send an Origin with every POST."""
    source = origin if origin else referer
    if not source:
        return "a request that changes something must come from the console's page (no Origin or Referer)"
    if source == "null":
        return "requests from an opaque origin (Origin: null) are not accepted"
    parts = urlsplit(source)
    if parts.scheme != scheme or parts.netloc.lower() != host.lower():
        return f"requests from {parts.scheme}://{parts.netloc} are not accepted"
    return None


__all__ = ["Auth", "LoginRefused", "Session", "User", "check_config", "hash_password", "is_loopback",
           "read_users", "same_origin", "set_password", "verify_password", "write_user"]
