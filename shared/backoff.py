"""Back-off after failed logins, per client: the one rule of the console's login and the
simulated PLC's user name / password check.

After the n-th failure in a row from one client, that client may not try again for
``min(cap, base * 2 ** (n - 1))`` seconds (1, 2, 4, ... 60 s by default); while it waits, or while
one of its attempts is being checked, a new attempt is refused at once without looking at the
password; a success forgets the client.  A client is its address (an IPv6 client by its /64,
an IPv4-mapped IPv6 address as the IPv4 one: :func:`client_key`).  At most ``max_clients``
clients are remembered (those no longer waiting are forgotten first).
"""
from __future__ import annotations

import ipaddress
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

BASE_S = 1.0
CAP_S = 60.0
MAX_CLIENTS = 10_000


def client_key(address: object) -> str:
    """The back-off key of a client address (``"10.0.0.5"``, an IPv6 text, a ``(host, port)``
    peer name): its IP, an IPv6 client by its /64; anything else as text."""
    if isinstance(address, (tuple, list)) and address:
        address = address[0]
    try:
        ip = ipaddress.ip_address(str(address))
    except ValueError:
        return str(address)
    if ip.version == 6:
        if ip.ipv4_mapped is not None:
            return str(ip.ipv4_mapped)
        return str(ipaddress.ip_network(f"{ip}/64", strict=False))
    return str(ip)


@dataclass
class _Client:
    count: int = 0
    until: float = 0.0      # clock time before which this client may not try again
    busy: bool = False      # an attempt of this client is being checked now


class Backoff:
    """Failed attempts per client (thread-safe).  ``begin(key)`` before checking a password,
    ``end(key, ok)`` after it."""

    def __init__(self, base: float = BASE_S, cap: float = CAP_S, *, max_clients: int = MAX_CLIENTS,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not (0 <= base <= cap):
            raise ValueError(f"back-off: need 0 <= base <= cap, got {base}, {cap}")
        self.base, self.cap, self.max_clients, self.clock = float(base), float(cap), max_clients, clock
        self._clients: dict[str, _Client] = {}
        self._lock = threading.Lock()

    def delay(self, failures: int) -> float:
        """The wait [s] after ``failures`` failures in a row."""
        return min(self.cap, self.base * 2 ** (failures - 1)) if failures > 0 else 0.0

    def begin(self, key: str) -> float:
        """0.0 when ``key`` may try now (its attempt is then marked as being checked), else the
        seconds it must still wait (at least a small positive number)."""
        now = self.clock()
        with self._lock:
            c = self._clients.get(key)
            if c is not None and (c.busy or now < c.until):
                return max(c.until - now, 1e-3)
            if c is None:
                if len(self._clients) >= self.max_clients:
                    self._forget_idle(now)
                c = self._clients[key] = _Client()
            c.busy = True
            return 0.0

    def end(self, key: str, ok: bool) -> float:
        """The attempt of ``key`` begun with :meth:`begin` ended: a success forgets the client,
        a failure doubles its wait.  Returns the wait [s] now imposed (0.0 after a success)."""
        now = self.clock()
        with self._lock:
            c = self._clients.get(key)
            if ok or c is None:
                self._clients.pop(key, None)
                return 0.0
            c.busy = False
            c.count += 1
            c.until = now + self.delay(c.count)
            return c.until - now

    def failures(self, key: str) -> int:
        with self._lock:
            c = self._clients.get(key)
            return c.count if c is not None else 0

    def clear(self) -> None:
        """Forget every client (a power cycle)."""
        with self._lock:
            self._clients.clear()

    def _forget_idle(self, now: float) -> None:
        for k in [k for k, c in self._clients.items() if c.until < now and not c.busy]:
            del self._clients[k]
