"""The secure simulated PLC backs off wrong passwords per client address (shared.backoff, the
console login's rule), over real OPC UA (Basic256Sha256 SignAndEncrypt) with the gateway's client:
after a wrong password even the right one is refused until the wait is over; the wait doubles;
a power cycle forgets."""
import asyncio
import dataclasses
import logging

import pytest

from shared.certs import write_cert_set

from services.plc_gateway.client import ClientConfig, ClientSecurity, PlcAccessDenied, PlcClient, RetryPolicy
from tests.services.plc_gateway.helpers import PASSWORD, LoopThread, server_security, sim_server


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    d = tmp_path_factory.mktemp("certs")
    write_cert_set(d, ["server", "gateway"], hosts=["localhost", "127.0.0.1"])
    return d


@pytest.fixture(scope="module")
def ua():
    loop = LoopThread()
    yield loop
    loop.close()


def _security(certs, password):
    return ClientSecurity(certificate=certs / "gateway.der", private_key=certs / "gateway.key",
                          trust=(certs / "server.der",), username="deltaplan", password=password)


async def _try(sim, certs, password) -> str:
    """'ok', or the refusal's text."""
    cfg = ClientConfig(sim.endpoint, security=_security(certs, password), retry=RetryPolicy(attempts=1),
                       timeout=5.0)
    try:
        async with PlcClient(cfg) as plc:
            await plc.state()
        return "ok"
    except PlcAccessDenied as exc:
        return str(exc)


def test_a_wrong_password_blocks_the_client_even_with_the_right_one_until_power_cycle(ua, certs, caplog):
    sec = dataclasses.replace(server_security(certs), backoff=(30.0, 60.0))  # no wait ends in this test

    async def main():
        async with sim_server(sec) as sim:
            assert await _try(sim, certs, PASSWORD) == "ok"
            first = await _try(sim, certs, "wrong")
            assert "BadUserAccessDenied" in first
            assert sim._users.backoff.failures("127.0.0.1") == 1
            again = await _try(sim, certs, PASSWORD)           # the right password, too soon
            assert "BadUserAccessDenied" in again
            assert sim._users.backoff.failures("127.0.0.1") == 1   # not checked, not counted
            await sim.power_cycle()
            assert await _try(sim, certs, PASSWORD) == "ok"

    with caplog.at_level(logging.WARNING, logger="plc_sim"):
        ua.run(main(), timeout=120)
    text = caplog.text
    assert "wrong user name or password (1 in a row, next try in" in text
    assert "too many wrong passwords" in text


def test_the_wait_doubles_and_the_right_password_passes_once_it_is_over(ua, certs):
    sec = dataclasses.replace(server_security(certs), backoff=(0.2, 0.8))

    async def main():
        async with sim_server(sec) as sim:
            b = sim._users.backoff
            assert [b.delay(n) for n in (1, 2, 3, 4)] == [0.2, 0.4, 0.8, 0.8]
            tries = 0
            for n in (1, 2, 3):
                # wrong passwords over OPC UA: those inside the wait are refused unchecked, the
                # first after it is the n-th failure in a row
                while b.failures("127.0.0.1") < n:
                    assert "BadUserAccessDenied" in await _try(sim, certs, "wrong")
                    tries += 1
                    assert tries < 300, "the back-off never ended"
                assert b.failures("127.0.0.1") == n
            results = []
            while not results or results[-1] != "ok":
                results.append(await _try(sim, certs, PASSWORD))
                assert len(results) < 300, results[-3:]
                await asyncio.sleep(0.05)
            assert b.failures("127.0.0.1") == 0     # a success forgets the client

    ua.run(main(), timeout=240)
