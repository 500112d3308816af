import logging
import time

import pytest

from shared import bus
from shared.certs import write_cert_set

from services.plc_sim.server import PlcSimServer
from tests.conftest import Spawner, start_router
from tests.services.plc_gateway.helpers import LoopThread, fresh, server_security, sim_config

#: the simulated PLC's clock in the stream stack, times the wall clock (at 20x it underran under
#: a load average of 21 on 2 cores)
SCALE = 4.0
#: the processes of the running stream stack by name (their output, for a failing test's message)
#: and its router's ``endpoint``
STREAM_PROCS: dict = {}


@pytest.fixture(scope="session")
def certs(tmp_path_factory):
    """Certificates for a server, the gateway, an intruder (trusted by nobody) and a rogue
    server (not trusted by the gateway)."""
    d = tmp_path_factory.mktemp("certs")
    write_cert_set(d, ["server", "gateway", "intruder", "rogue"], hosts=["localhost", "127.0.0.1"])
    return d


@pytest.fixture(scope="session")
def ua():
    """The event loop (in a thread) on which the shared simulated PLCs and the clients run."""
    loop = LoopThread()
    yield loop
    loop.close()


def _serve(ua, config):
    sim = PlcSimServer(config)
    ua.run(sim.start())
    return sim


@pytest.fixture(scope="session")
def _insecure_sim(ua):
    sim = _serve(ua, sim_config())
    yield sim
    ua.run(sim.stop())


@pytest.fixture(scope="session")
def _secure_sim(ua, certs):
    sim = _serve(ua, sim_config(server_security(certs)))
    yield sim
    ua.run(sim.stop())


async def _power_cycle(sim):
    await fresh(sim)


@pytest.fixture
def sim(ua, _insecure_sim):
    """An insecure simulated PLC, freshly power-cycled with the default parameters."""
    ua.run(_power_cycle(_insecure_sim))
    return _insecure_sim


@pytest.fixture
def secure_sim(ua, _secure_sim):
    """A secure simulated PLC (server.der, trusts gateway.der, user deltaplan), power-cycled."""
    ua.run(_power_cycle(_secure_sim))
    return _secure_sim


@pytest.fixture(autouse=True)
def _quiet_asyncua():
    # asyncua logs refused sessions and dropped sockets at ERROR; that is what these tests do.
    logger = logging.getLogger("asyncua")
    old = logger.level
    logger.setLevel(logging.CRITICAL)
    yield
    logger.setLevel(old)


@pytest.fixture(scope="module")
def stream_stack(ua, tmp_path_factory):
    """A Zenoh router, the planning stages, the recorder and the gateway (``--stream``) as
    processes; the simulated PLC (ideal axes, :data:`SCALE` x real time) on the test's loop.
    Yields (session, sim, recordings, the router's endpoint)."""
    from tests.services.plc_gateway.test_service import NAME, _warm_up
    spawner = Spawner()
    recordings = tmp_path_factory.mktemp("recordings")
    t0 = time.monotonic()
    sim = PlcSimServer(sim_config(servo_tau=0.0), clock=lambda: t0 + (time.monotonic() - t0) * SCALE)
    try:
        ua.run(sim.start())
        endpoint, _router = start_router(spawner)
        STREAM_PROCS["endpoint"] = endpoint
        for stage in ("segmenter", "timescaler", "kinematics"):
            STREAM_PROCS[stage] = spawner.python("-m", f"services.{stage}", "--endpoint", endpoint, name=stage)
        STREAM_PROCS["recorder"] = spawner.python("-m", "services.recorder", "--endpoint", endpoint,
                                                  "--recordings", str(recordings), name="recorder")
        gw = spawner.python("-m", "services.plc_gateway", "--endpoint", endpoint, "--plc",
                            sim.endpoint, "--insecure", "--plan-wait", "0.5", "--stream",
                            name="plc_gateway")
        STREAM_PROCS["plc_gateway"] = gw
        with bus.open_session(endpoint) as session:
            bus.wait_alive(session, NAME, ["segmenter", "timescaler", "kinematics", "plc_gateway",
                                           "recorder"], timeout=20)
            gw.wait_line(r"connected to the PLC", timeout=10)
            _warm_up(session)
            yield session, sim, recordings, endpoint
    finally:
        STREAM_PROCS.clear()
        spawner.close()
        ua.run(sim.stop())
