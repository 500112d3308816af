"""Hosts as Linux network namespaces, for tests of a deployment spread over several machines.

    with Network(["router", "planning", "cell", "operator"]) as net:
        proc = net.run("router", [PY, "-m", "shared.bus", "router", "--listen",
                                  f"tcp/{net.address('router')}:7447"])
        net.cut("planning")          # the planning host's cable pulled at the switch
        net.restore("planning")

Every host is a namespace ``<tag>-h<k>`` with loopback and one interface ``eth0`` at
``10.77.0.<k>/24`` (k = 1, 2, ... in the order given), and its processes run under the host's
name (``hostname``, in a UTS namespace of their own); the other end of its veth pair is port
``p<k>`` of the bridge ``br0`` in a switch namespace ``<tag>-sw``, so the test machine's own
network is never touched.  :meth:`Network.cut` sets the host's switch port down (both
directions dead, the host's ``eth0`` loses its carrier, its sockets stay open: a pulled cable),
:meth:`Network.restore` sets it up again.

The tag ``dpmh-<pid>-<random>`` is unique to the test process, so a crashed run never collides
with the next; a new :class:`Network` first removes what a dead test process left behind (its
tag names a pid that no longer runs).  Teardown (on leaving the ``with``, and at interpreter exit
for a network still up, such as after Ctrl-C) kills every process inside the namespaces, which
only this module started there, and deletes them.

:func:`unavailable` says why namespaces cannot be made here (not root, no ``ip``), or ``None``.
"""
from __future__ import annotations

import atexit
import os
import re
import secrets
import shutil
import signal
import subprocess
import time
from collections.abc import Sequence
from pathlib import Path

from tests.conftest import Proc, child_env

SUBNET = "10.77.0"
PREFIX = "dpmh"
_TAG_RE = re.compile(rf"^{PREFIX}-(\d+)-[0-9a-f]+-(?:sw|h\d+)$")
_LIVE: list[Network] = []


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    done = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10)
    if check and done.returncode != 0:
        raise NetnsError(f"ip {' '.join(args)}: {done.stderr.strip() or done.returncode}")
    return done


class NetnsError(RuntimeError):
    """An ``ip`` command failed while building or changing the network."""


def unavailable() -> str | None:
    """Why this machine cannot make network namespaces for the test (``None``: it can)."""
    if not hasattr(os, "geteuid") or os.geteuid() != 0:
        return "network namespaces need root (ip netns add); run the multi-host tests as root"
    for tool, package in (("ip", "iproute2"), ("unshare", "util-linux")):
        if shutil.which(tool) is None:
            return f"no `{tool}` command ({package}) to make the hosts with"
    probe = f"{PREFIX}-{os.getpid()}-probe-sw"
    try:
        _ip("netns", "add", probe)
        _ip("-n", probe, "link", "add", "br0", "type", "bridge")
    except (NetnsError, OSError, subprocess.TimeoutExpired) as exc:
        return f"cannot make a network namespace with a bridge here: {exc}"
    finally:
        _ip("netns", "del", probe, check=False)
    return None


def _pids(ns: str) -> list[int]:
    done = _ip("netns", "pids", ns, check=False)
    return [int(p) for p in done.stdout.split()] if done.returncode == 0 else []


def _remove(namespaces: Sequence[str]) -> None:
    """Kill what runs inside ``namespaces`` (SIGKILL) and delete them; never raises."""
    for ns in namespaces:
        for pid in _pids(ns):
            try:
                os.kill(pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
    for ns in namespaces:
        for _ in range(50):            # a killed process leaves its namespace a moment later
            if not _pids(ns):
                break
            time.sleep(0.02)
        _ip("netns", "del", ns, check=False)


def remove_stale() -> list[str]:
    """Delete the namespaces of test processes that are gone (returns their names)."""
    done = _ip("netns", "list", check=False)
    stale = []
    for line in done.stdout.splitlines():
        name = line.split()[0] if line.split() else ""
        m = _TAG_RE.match(name)
        if m is None or int(m.group(1)) == os.getpid():
            continue
        try:
            os.kill(int(m.group(1)), 0)
        except ProcessLookupError:
            stale.append(name)
        except PermissionError:
            pass
    _remove(stale)
    return stale


class Network:
    """``hosts`` (names) as namespaces on one bridged /24 (see the module's docstring)."""

    def __init__(self, hosts: Sequence[str]) -> None:
        if len(set(hosts)) != len(hosts) or not 0 < len(hosts) < 250:
            raise ValueError(f"hosts must be 1 to 249 distinct names, got {list(hosts)}")
        self.hosts = list(hosts)
        self.tag = f"{PREFIX}-{os.getpid()}-{secrets.token_hex(3)}"
        self.switch = f"{self.tag}-sw"
        self.procs: list[Proc] = []
        self._made: list[str] = []

    # ----------------------------------------------------------------- names
    def index(self, host: str) -> int:
        """``k`` of ``host``: its address ``10.77.0.<k>``, its switch port ``p<k>``."""
        return self.hosts.index(host) + 1

    def namespace(self, host: str) -> str:
        return f"{self.tag}-h{self.index(host)}"

    def address(self, host: str) -> str:
        return f"{SUBNET}.{self.index(host)}"

    # ----------------------------------------------------------------- lifetime
    def __enter__(self) -> Network:
        remove_stale()
        _LIVE.append(self)
        try:
            self._build()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _build(self) -> None:
        sw = self.switch
        _ip("netns", "add", sw)
        self._made.append(sw)
        _ip("-n", sw, "link", "set", "lo", "up")
        _ip("-n", sw, "link", "add", "br0", "type", "bridge")
        _ip("-n", sw, "link", "set", "br0", "up")
        for host in self.hosts:
            ns, k = self.namespace(host), self.index(host)
            _ip("netns", "add", ns)
            self._made.append(ns)
            _ip("-n", sw, "link", "add", f"p{k}", "type", "veth", "peer", "name", "eth0",
                "netns", ns)
            _ip("-n", sw, "link", "set", f"p{k}", "master", "br0", "up")
            _ip("-n", ns, "link", "set", "lo", "up")
            _ip("-n", ns, "addr", "add", f"{self.address(host)}/24", "dev", "eth0")
            _ip("-n", ns, "link", "set", "eth0", "up")

    def close(self) -> None:
        """Stop the processes (SIGTERM, then SIGKILL), delete the namespaces; idempotent."""
        for p in self.procs:                     # all at once: they stop in parallel
            if p.popen.poll() is None:
                try:
                    p.popen.send_signal(signal.SIGTERM)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + 3.0
        for p in self.procs:
            try:
                p.popen.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
            p.kill_group()
            p.stop(signal.SIGKILL, timeout=2.0)
        self.procs.clear()
        _remove(list(reversed(self._made)))
        self._made.clear()
        if self in _LIVE:
            _LIVE.remove(self)

    # ----------------------------------------------------------------- processes
    def run(self, host: str, args: Sequence[str], *, env: dict[str, str] | None = None,
            name: str = "", cwd: Path | None = None) -> Proc:
        """Start ``args`` inside ``host`` (``ip netns exec``); stopped by :meth:`close`."""
        kw = {"cwd": cwd} if cwd is not None else {}
        proc = Proc(self._inside(host, args),
                    env=env or child_env(), name=name or f"{host}: {' '.join(args[:4])}", **kw)
        self.procs.append(proc)
        return proc

    def call(self, host: str, args: Sequence[str], *, env: dict[str, str] | None = None,
             timeout: float = 60.0) -> subprocess.CompletedProcess:
        """Run ``args`` inside ``host`` to its end: the completed process (text output)."""
        return subprocess.run(self._inside(host, args),
                              capture_output=True, text=True, env=env or child_env(),
                              timeout=timeout, stdin=subprocess.DEVNULL)

    def _inside(self, host: str, args: Sequence[str]) -> list[str]:
        """``args`` run in ``host``'s network namespace, under its own host name (a UTS
        namespace of its own: ``socket.gethostname()`` is ``host`` there)."""
        return ["ip", "netns", "exec", self.namespace(host), "unshare", "--uts", "--",
                "sh", "-c", 'hostname "$0" && exec "$@"', host, *args]

    # ----------------------------------------------------------------- links
    def cut(self, host: str) -> None:
        """Pull ``host``'s cable at the switch: nothing reaches it or leaves it."""
        _ip("-n", self.switch, "link", "set", f"p{self.index(host)}", "down")

    def restore(self, host: str) -> None:
        """Plug ``host``'s cable back in."""
        _ip("-n", self.switch, "link", "set", f"p{self.index(host)}", "up")


@atexit.register
def _close_all() -> None:        # e.g. after Ctrl-C, when fixtures may not have torn down
    for net in list(_LIVE):
        net.close()
