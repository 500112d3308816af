"""Zenoh over mutual TLS with the router's access control (shared.bus.access_policy).

A router process listens on ``tls/127.0.0.1:<port>`` with the deployment's certificates.  What
it must refuse: a client without a certificate, a client on plain TCP, a client whose
certificate another CA signed (even with the CN ``operator``).  What it must enforce on the
authenticated ones: only ``operator`` and ``console`` may put the commands the gateway executes
(``upload``, ``execute``, ``abort``) and the plan requests; each service only its own outputs;
any other identity nothing; a liveliness token claiming to be a service only from a service."""
import json
import subprocess
import sys
import threading
import time

import pytest
import zenoh

from shared import bus, keys
from shared.errors import TransportError

from tests.conftest import REPO, child_env, wait_until

ROBOT = "rl5-1450"
RUN = keys.new_run_id()
KINDS = keys.RUN_KINDS
PROGRESS = f"deltaplan/{ROBOT}/progress"

REPLAY = f"deltaplan/{ROBOT}/replay/{keys.new_run_id()}/{RUN}/status"   # a replay's key

# The policy, written out independently of the code that builds it: who may put which kind
# ("replay": a key of the replay key space, which no service consumes).
OPERATOR = {"request", "upload", "execute", "abort", "stream", "command", "replay"}
MAY_PUT = {
    "operator": OPERATOR,
    "console": OPERATOR,
    "replay": {"replay"},         # deltaplan replay: replays only, never a command
    "segmenter": {"segments", "error"},
    "timescaler": {"task", "task_window", "ack", "error"},
    "kinematics": {"joint", "report", "joint_window", "error"},
    "plc_gateway": {"status", "trace", "error", "progress"},
    "recorder": {"health"},       # deltaplan/<robot>/health/recorder only
    "supervisor": set(),
    "guest": set(),               # signed by the CA, named nowhere in the policy
}


def raw_client(endpoint: str, tls: dict | None) -> zenoh.Config:
    """A client configuration with exactly the TLS settings given (none: no certificate)."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("connect/timeout_ms", "1500")
    if tls is not None:
        conf.insert_json5("transport/link/tls", json.dumps(tls))
    return conf


def refused(conf: zenoh.Config) -> bool:
    try:
        session = zenoh.open(conf)
    except zenoh.ZError:
        return True
    session.close()
    return False


class Inbox:
    """Everything a session receives under deltaplan/**, as (key, payload)."""

    def __init__(self, session) -> None:
        self.lock = threading.Lock()
        self.items: list[tuple[str, bytes]] = []
        self.sub = bus.subscribe_raw(session, "deltaplan/**", self._on)

    def _on(self, key: str, payload: bytes, _t: int) -> None:
        with self.lock:
            self.items.append((key, payload))

    def payloads(self) -> set[bytes]:
        with self.lock:
            return {p for _k, p in self.items}


def test_an_authorised_identity_connects_over_tls(tls_router, zenoh_certs):
    endpoint, _ = tls_router
    with bus.open_session(endpoint, identity="operator", tls_dir=zenoh_certs) as s:
        assert s.info.zid() is not None


def test_without_a_certificate_there_is_no_connection(tls_router, zenoh_certs):
    endpoint, port = tls_router
    ca = str(zenoh_certs / "ca.pem")
    assert refused(raw_client(endpoint, {"root_ca_certificate": ca}))          # no client cert
    assert refused(raw_client(endpoint, {"root_ca_certificate": ca, "enable_mtls": True}))
    assert refused(raw_client(f"tcp/127.0.0.1:{port}", None))                   # plain TCP
    with pytest.raises(TransportError, match="cannot reach the Zenoh router"):
        with bus.open_session(f"tcp/127.0.0.1:{port}"):
            pass


def test_a_certificate_of_another_ca_is_refused_even_as_operator(tls_router, zenoh_certs,
                                                                   foreign_certs):
    endpoint, _ = tls_router
    with pytest.raises(TransportError, match="as 'operator'"):
        with bus.open_session(endpoint, identity="operator", tls_dir=foreign_certs):
            pass
    # foreign client certificate, our CA to check the router: the router refuses
    mixed = {"root_ca_certificate": str(zenoh_certs / "ca.pem"), "enable_mtls": True,
             "connect_certificate": str(foreign_certs / "operator.pem"),
             "connect_private_key": str(foreign_certs / "operator.key")}
    assert refused(raw_client(endpoint, mixed))
    # our client certificate, the router checked against the foreign CA: the client refuses
    mixed = {"root_ca_certificate": str(foreign_certs / "ca.pem"), "enable_mtls": True,
             "connect_certificate": str(zenoh_certs / "operator.pem"),
             "connect_private_key": str(zenoh_certs / "operator.key")}
    assert refused(raw_client(endpoint, mixed))


def test_only_operators_may_command_the_gateway_keys(tls_router, zenoh_certs):
    """The gist: a non-authorised certificate cannot put on an upload key, an authorised one can."""
    endpoint, _ = tls_router
    key = keys.run_key(ROBOT, RUN, "upload")
    with bus.open_session(endpoint, identity="plc_gateway", tls_dir=zenoh_certs) as gw:
        inbox = Inbox(gw)
        for ident in ("kinematics", "guest", "replay", "operator"):
            with bus.open_session(endpoint, identity=ident, tls_dir=zenoh_certs) as s:
                bus.put_matched(s, key, f"upload from {ident}".encode(), 2.0)
        wait_until(lambda: b"upload from operator" in inbox.payloads(), 5, what="the operator's upload")
        time.sleep(0.3)
        assert inbox.payloads() == {b"upload from operator"}


def test_each_identity_may_put_exactly_its_kinds(tls_router, zenoh_certs):
    endpoint, _ = tls_router
    with bus.open_session(endpoint, identity="recorder", tls_dir=zenoh_certs) as watcher:
        inbox = Inbox(watcher)
        sent = set()
        for ident in MAY_PUT:
            with bus.open_session(endpoint, identity=ident, tls_dir=zenoh_certs) as s:
                bus.wait_matching(s, keys.run_key(ROBOT, RUN, "request"))
                for kind in (*KINDS, "progress", "replay", "health"):
                    key = {"progress": PROGRESS, "replay": REPLAY,
                           "health": keys.health_key(ROBOT, "recorder")}.get(kind) or \
                        keys.run_key(ROBOT, RUN, kind)
                    payload = f"{ident}:{kind}".encode()
                    bus.put_raw(s, key, payload)
                    sent.add(payload)
                bus.put_raw(s, "deltaplan/other/thing", f"{ident}:other".encode())
                bus.put_raw(s, keys.health_key(ROBOT, "plc_gateway"), f"{ident}:gw-health".encode())
        want = {f"{i}:{k}".encode() for i, ks in MAY_PUT.items() for k in ks}
        wait_until(lambda: want <= inbox.payloads(), 10, what="every allowed put")
        time.sleep(0.5)
        got = inbox.payloads()
        assert got == want, {"denied but should pass": sorted(want - got),
                             "passed but should be denied": sorted(got - want)}


def test_deletes_are_denied_to_everyone(tls_router, zenoh_certs):
    endpoint, _ = tls_router
    key = keys.run_key(ROBOT, RUN, "upload")
    seen = []
    with bus.open_session(endpoint, identity="plc_gateway", tls_dir=zenoh_certs) as gw:
        sub = gw.declare_subscriber("deltaplan/**", lambda sample: seen.append(sample.kind))
        with bus.open_session(endpoint, identity="operator", tls_dir=zenoh_certs) as op:
            bus.wait_matching(op, key)
            op.delete(key)
            bus.put_raw(op, key, b"after")
        wait_until(lambda: zenoh.SampleKind.PUT in seen, 5, what="the put after the delete")
        sub.undeclare()
    assert seen == [zenoh.SampleKind.PUT]


def test_only_services_may_claim_to_be_alive(tls_router, zenoh_certs):
    endpoint, _ = tls_router
    with bus.open_session(endpoint, identity="supervisor", tls_dir=zenoh_certs) as sup:
        watcher = bus.AliveWatcher(sup, ROBOT)
        with bus.open_session(endpoint, identity="guest", tls_dir=zenoh_certs) as guest, \
                bus.open_session(endpoint, identity="segmenter", tls_dir=zenoh_certs) as seg:
            forged = bus.declare_alive(guest, ROBOT, "plc_gateway")
            real = bus.declare_alive(seg, ROBOT, "segmenter")
            assert not watcher.wait_for(ROBOT, ["segmenter"], 5)
            time.sleep(0.3)
            assert watcher.services(ROBOT) == {"segmenter"}
            forged.undeclare()
            real.undeclare()
        watcher.close()


def test_configuration_mistakes_are_named(monkeypatch, zenoh_certs, tmp_path):
    from shared.errors import InputError
    monkeypatch.delenv(bus.ENV_TLS_DIR, raising=False)
    monkeypatch.delenv(bus.ENV_IDENTITY, raising=False)
    with pytest.raises(InputError, match=r"needs certificates: set \$DELTAPLAN_TLS_DIR"):
        bus.client_config("tls/127.0.0.1:7447")
    with pytest.raises(InputError, match="no nobody.pem .* for identity 'nobody'") as info:
        bus.client_config("tls/127.0.0.1:7447", identity="nobody", tls_dir=zenoh_certs)
    assert info.value.exit_code == 2
    with pytest.raises(InputError, match="no ca.pem"):
        bus.router_config("tls/127.0.0.1:7447", tls_dir=tmp_path)
    (tmp_path / "ca.pem").write_bytes((zenoh_certs / "ca.pem").read_bytes())
    with pytest.raises(InputError, match=r"no router.pem .*`deltaplan certs --zenoh --out \S+` makes it"):
        bus.router_config("tls/127.0.0.1:7447", tls_dir=tmp_path)
    # plain TCP needs none of it, and has no access control (nothing to check it against)
    assert json.loads(bus.router_config("tcp/127.0.0.1:7447").get_json("access_control"))["enabled"] is False


def test_identity_comes_from_the_environment_the_service_or_is_the_operator(monkeypatch):
    monkeypatch.delenv(bus.ENV_IDENTITY, raising=False)
    assert bus.resolve_identity() == "operator"                 # pytest is not a service
    assert bus.resolve_identity("console") == "console"
    monkeypatch.setenv(bus.ENV_IDENTITY, "plc_gateway")
    assert bus.resolve_identity() == "plc_gateway"
    assert bus.resolve_identity("console") == "console"
    # as `python -m services.<name>` the identity is the service's name (its __main__'s spec)
    out = subprocess.run([sys.executable, "-c", "import sys, types, shared.bus as b;"
                          "m = sys.modules['__main__'];"
                          "m.__spec__ = types.SimpleNamespace(name='services.segmenter.__main__');"
                          "print(b.resolve_identity())"],
                         capture_output=True, text=True, env=child_env(), cwd=str(REPO), timeout=30)
    assert out.stdout.strip() == "segmenter", out.stderr
