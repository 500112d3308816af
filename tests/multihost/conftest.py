"""The four hosts of docs/deployment.md ("Four hosts, step by step") as network namespaces,
each running what that page runs on it, over plain TCP or over mutual TLS with the access
policy on:

* router host, 10.77.0.1: the Zenoh router, ``python -m shared.bus router`` (tcp) or a router
  from the generated zenohd file, ``python -m shared.bus zenohd-config`` (tls);
* planning host, 10.77.0.2: segmenter, timescaler, kinematics;
* cell host, 10.77.0.3: recorder, plc_gateway, and the simulated PLC on the cell's own loopback;
* operator host, 10.77.0.4: the ``deltaplan`` command line, and a watcher (_watch.py).

Over TLS each host gets only the certificates of its row of that page's table (a folder of its
own), the router's naming 10.77.0.1."""
from __future__ import annotations

import os
import re
import shutil
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from shared.bus.router import zenohd_text
from shared.certs import ZENOH_IDENTITIES, write_zenoh_set
from shared.config import load_robot

from tests.conftest import PY, REPO, Proc, child_env
from tests.multihost._netns import Network, unavailable

HOSTS = ("router", "planning", "cell", "operator")
PORT = 7447
ROBOT = load_robot().name
PLANNING = ("segmenter", "timescaler", "kinematics")
CELL = ("recorder", "plc_gateway")
SERVICES = (*PLANNING, *CELL)
#: the certificates of each host (docs/deployment.md, "Four hosts, step by step")
IDENTITIES = {"router": ("router",), "planning": PLANNING, "cell": CELL,
              "operator": ("console", "operator")}
#: the simulated PLC's clock runs this much faster than the wall clock (shorter motions)
TIME_SCALE = "4"
#: how long a host's link stays cut: longer than the lease, so that every session across it
#: ends (and is made again after it), whatever the timing
CUT_S = 4.0

REASON = unavailable()
#: set (CI does, .ci/run: root on the same kind of machine) to fail rather than skip the
#: multi-host tests when namespaces cannot be made, so that they never stop running unseen
REQUIRE_ENV = "DELTAPLAN_REQUIRE_NETNS"


def hosts_or_skip() -> None:
    """Skip the test, naming why, where network namespaces cannot be made (fail it instead
    with ``$DELTAPLAN_REQUIRE_NETNS`` set)."""
    if REASON is None:
        return
    if os.environ.get(REQUIRE_ENV):
        pytest.fail(f"${REQUIRE_ENV} is set, but {REASON}")
    pytest.skip(REASON)


@pytest.fixture(autouse=True)
def _hosts_can_be_made() -> None:
    hosts_or_skip()


@dataclass
class Deployment:
    """The running four hosts: ``transport`` ``tcp`` or ``tls``; ``endpoint`` the router's."""

    net: Network
    transport: str
    endpoint: str
    recordings: Path
    work: Path
    certs: Path | None
    watch: Proc | None = None

    def env(self, host: str, **extra: str) -> dict[str, str]:
        env = child_env(DELTAPLAN_ENDPOINT=self.endpoint, **extra)
        if self.certs is not None:
            env["DELTAPLAN_TLS_DIR"] = str(self.certs / host)
        return env

    def service(self, host: str, name: str, *args: str, **extra: str) -> Proc:
        return self.net.run(host, [PY, "-m", f"services.{name}", *args],
                            env=self.env(host, **extra), name=f"{host}: {name}")

    def deltaplan(self, *args: str, timeout: float = 60.0):
        """``deltaplan ARGS`` on the operator host, to its end (the completed process)."""
        return self.net.call("operator", [PY, "-m", "deltaplan", *args],
                             env=self.env("operator"), timeout=timeout)

    def out(self, name: str) -> Path:
        """A folder for ``deltaplan submit --out`` (the hosts share the file system)."""
        return self.work / name

    def answered(self, since: float) -> list[tuple[float, float, set[str]]]:
        """The watcher's ``answered`` polls sent at or after ``since`` (monotonic)."""
        assert self.watch is not None
        out = []
        for line in list(self.watch.stdout):
            m = re.match(r"^answered (\S+) (\S+) ?(\S*)$", line)
            if m and float(m.group(1)) >= since:
                out.append((float(m.group(1)), float(m.group(2)), set(filter(None, m.group(3).split(",")))))
        return out

    def changes(self, since: float, kind: str) -> dict[str, float]:
        """Service -> monotonic time of its first liveliness ``kind`` (up / down) after ``since``."""
        assert self.watch is not None
        out: dict[str, float] = {}
        for line in list(self.watch.stdout):
            parts = line.split()
            if len(parts) == 3 and parts[0] == kind and float(parts[1]) >= since:
                out.setdefault(parts[2].split("/", 1)[1], float(parts[1]))
        return out

    def wait_usable(self, since: float, services=SERVICES, timeout: float = 30.0) -> float:
        """The monotonic time of the first watcher poll sent after ``since`` that every one of
        ``services`` answered (a round trip through each one's session)."""
        deadline = time.monotonic() + timeout
        while True:
            for _t0, t1, names in self.answered(since):
                if set(services) <= names:
                    return t1
            if time.monotonic() > deadline:
                last = self.answered(since)[-1:] or "none"
                raise AssertionError(f"{self.transport}: {', '.join(services)} not all answering "
                                     f"within {timeout} s (last poll: {last})")
            time.sleep(0.05)


def _certs(base: Path, router_ip: str) -> Path:
    """The deployment's certificates made once, then copied host by host: only each host's."""
    made = base / "all"
    write_zenoh_set(made, ZENOH_IDENTITIES, hosts=[router_ip])
    for host, names in IDENTITIES.items():
        d = base / host
        d.mkdir(mode=0o700)
        shutil.copy2(made / "ca.pem", d / "ca.pem")
        for name in names:
            for ext in ("pem", "key"):
                shutil.copy2(made / f"{name}.{ext}", d / f"{name}.{ext}")
    return base


@pytest.fixture(scope="module", params=["tcp", "tls"])
def deployment(request, tmp_path_factory) -> Iterator[Deployment]:
    hosts_or_skip()                 # set up before the autouse fixture: it is module-scoped
    transport = request.param
    work = tmp_path_factory.mktemp(f"four-hosts-{transport}")
    with Network(HOSTS) as net:
        ip = net.address("router")
        endpoint = f"{transport}/{ip}:{PORT}"
        certs = _certs(work / "certs", ip) if transport == "tls" else None
        dep = Deployment(net, transport, endpoint, work / "recordings", work, certs)
        # 2. the router host
        if certs is None:
            router = net.run("router", [PY, "-m", "shared.bus", "router", "--listen", endpoint],
                             env=dep.env("router"), name="router")
        else:
            conf = work / "zenohd.json5"
            conf.write_text(zenohd_text([f"tls/0.0.0.0:{PORT}"], str(certs / "router")))
            router = net.run("router", [PY, "-m", "tests.multihost._zenohd", str(conf)],
                             env=dep.env("router"), name="zenohd")
        router.wait_line(r"^router ready", timeout=20, stream="stdout")
        # 4. the cell host: the recorder first, the PLC (simulated), then the gateway;
        # 5. the planning host; 7. a watcher on the operator host, for the whole test
        dep.service("cell", "recorder", "--recordings", str(dep.recordings))
        plc = "opc.tcp://127.0.0.1:4840"
        sim = dep.service("cell", "plc_sim", "--plc-endpoint", plc, "--insecure",
                          DELTAPLAN_PLC_TIME_SCALE=TIME_SCALE)
        for name in PLANNING:
            dep.service("planning", name)
        dep.watch = net.run("operator", [PY, "-m", "tests.multihost._watch", "--every", "0.1",
                                         "--timeout", "0.3"], env=dep.env("operator"),
                            name="watcher")
        sim.wait_line(r"^plc_sim ready", timeout=30, stream="stdout")
        dep.service("cell", "plc_gateway", "--plc", plc, "--insecure")
        dep.wait_usable(0.0, timeout=60)
        yield dep


def kinds_recorded(recordings: Path, run: str) -> dict[str, int]:
    """Messages per kind in the recording of ``run`` (its parts), read back."""
    from shared.mcap_io import read_recording
    out: dict[str, int] = {}
    for path in sorted((recordings / ROBOT).glob(f"{run}*.mcap")):
        for m in read_recording(path).raw():
            kind = m.topic.rsplit("/", 1)[-1]
            out[kind] = out.get(kind, 0) + 1
    return out


EXAMPLES = REPO / "examples"
