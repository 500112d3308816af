"""The secure PLC link: Basic256Sha256 SignAndEncrypt, user name + password, CA-less trust lists
on both sides; and the refusals (wrong password, anonymous, untrusted certificate, no
encryption)."""
import numpy as np
import pytest

from shared.certs import TrustList, load_certificate
from shared.errors import InputError, TransportError
from shared.plc_interface import PlcState, machine_limits

from services.plc_gateway.client import ClientConfig, ClientSecurity, PlcAccessDenied, PlcClient, RetryPolicy
from services.plc_gateway.upload import smooth_test_trajectory
from services.plc_sim.server import _PasswordUsers
from tests.services.plc_gateway.helpers import PASSWORD, ROBOT, server_security, sim_server

NO_RETRY = RetryPolicy(attempts=1)


def security(certs, *, name="gateway", server="server", username="deltaplan", password=PASSWORD):
    return ClientSecurity(certificate=certs / f"{name}.der", private_key=certs / f"{name}.key",
                          trust=(certs / f"{server}.der",), username=username, password=password)


def cfg(sim, sec, **kw):
    return ClientConfig(sim.endpoint, security=sec, retry=NO_RETRY, timeout=3.0, **kw)


def test_secure_upload_and_run(ua, secure_sim, certs):
    p, v = smooth_test_trajectory(machine_limits(ROBOT), 300, ROBOT.cycle)

    async def main():
        sec = ClientSecurity.from_dir(certs, password=PASSWORD)
        async with PlcClient(cfg(secure_sim, sec)) as plc:
            report = await plc.upload(p, v, ROBOT.cycle)
            assert report.samples == 300
            await plc.start()
            await plc.wait_for_state(PlcState.Done, timeout=5)
            tp, _ = await plc.read_trace()
        assert np.array_equal(secure_sim.model.trajectory[0], p)
        return tp

    assert ua.run(main()).shape == (300, 5)


def test_the_heartbeat_works_over_sign_and_encrypt_and_the_watchdog_stops_a_silent_client(ua, secure_sim, certs):
    """The gateway's user may write Heartbeat on the secure PLC (the only writable variable);
    when the writes stop, the watchdog stops the run."""
    p, v = smooth_test_trajectory(machine_limits(ROBOT), 3000, ROBOT.cycle)

    async def main():
        import asyncio
        sec = ClientSecurity.from_dir(certs, password=PASSWORD)
        async with PlcClient(cfg(secure_sim, sec)) as plc:
            await plc.upload(p, v, ROBOT.cycle)
            assert await plc.heartbeat(1)
            await plc.start()
            for k in range(2, 12):
                assert await plc.heartbeat(k)
                await asyncio.sleep(0.01)
            assert secure_sim.watchdog.armed and secure_sim.watchdog.beats >= 11
            await plc.wait_for_state(PlcState.Fault, timeout=5)
            return await plc.fault_text()

    text = ua.run(main())
    assert text.startswith("watchdog: no heartbeat for "), text


def _refused(ua, sim, sec, match, config=None):
    async def main():
        with pytest.raises(PlcAccessDenied) as info:
            async with PlcClient(config or cfg(sim, sec)) as plc:
                await plc.state()
        return info.value

    err = ua.run(main())
    assert err.exit_code == 4 and sim.endpoint in str(err)
    assert "\n" not in str(err)
    if match:
        assert match in str(err), str(err)
    return err


def test_wrong_password_is_refused(ua, secure_sim, certs):
    _refused(ua, secure_sim, security(certs, password="wrong"), "BadUserAccessDenied")


def test_wrong_user_name_is_refused(ua, secure_sim, certs):
    _refused(ua, secure_sim, security(certs, username="admin"), "BadUserAccessDenied")


def test_anonymous_client_is_refused(ua, secure_sim, certs):
    # encrypted channel with a trusted certificate, but no user name: an anonymous session
    _refused(ua, secure_sim, security(certs, username="", password=""), "BadIdentityTokenRejected")


def test_untrusted_client_certificate_is_refused(ua, secure_sim, certs):
    _refused(ua, secure_sim, security(certs, name="intruder"), "BadCertificateUntrusted")


def test_unencrypted_client_is_refused(ua, secure_sim):
    err = _refused(ua, secure_sim, None, None)
    assert "No matching endpoints" in str(err) or "denied" in str(err)


def test_client_refuses_an_untrusted_server(ua, certs):
    async def main():
        async with sim_server(server_security(certs, server="rogue")) as rogue:
            with pytest.raises(PlcAccessDenied, match="is not trusted: certificate .* is not in the trust list"):
                async with PlcClient(cfg(rogue, security(certs))):
                    pass

    ua.run(main())


def test_client_demands_encryption_from_an_insecure_server(ua, sim, certs):
    async def main():
        with pytest.raises(PlcAccessDenied, match="offers no Basic256Sha256 SignAndEncrypt endpoint"):
            async with PlcClient(cfg(sim, security(certs))):
                pass

    ua.run(main())


def test_sessions_over_an_unsecured_channel_are_refused_even_with_the_password(certs):
    # the user manager also demands the secure channel's trusted peer certificate
    users = _PasswordUsers("deltaplan", PASSWORD, TrustList.from_paths([certs / "gateway.der"]))
    trusted = (certs / "gateway.der").read_bytes()
    untrusted = (certs / "intruder.der").read_bytes()
    assert users.get_user(None, "deltaplan", PASSWORD, certificate=None) is None
    assert users.get_user(None, "deltaplan", PASSWORD, certificate=untrusted) is None
    assert users.get_user(None, "deltaplan", PASSWORD, certificate=trusted).name == "deltaplan"
    assert users.get_user(None, "deltaplan", "nope", certificate=trusted) is None  # (then backed off)


def test_from_dir_needs_a_password(certs, monkeypatch):
    monkeypatch.delenv("DELTAPLAN_PLC_PASSWORD", raising=False)
    with pytest.raises(InputError, match="no PLC password"):
        ClientSecurity.from_dir(certs)
    monkeypatch.setenv("DELTAPLAN_PLC_PASSWORD", "from-env")
    assert ClientSecurity.from_dir(certs).password == "from-env"
    assert "from-env" not in repr(ClientSecurity.from_dir(certs))


def test_trust_list_checks_validity_and_uri(certs):
    trust = TrustList.from_paths([certs])                    # a directory: every certificate
    assert len(trust) == 4
    gw = load_certificate(certs / "gateway.pem")
    assert trust.check(gw, "urn:deltaplan:gateway") is None
    assert "the peer claims" in trust.check(gw, "urn:deltaplan:server")
    assert isinstance(PlcAccessDenied("x"), TransportError)
