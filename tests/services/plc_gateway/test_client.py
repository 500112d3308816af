"""PlcClient against an in-process simulated PLC on a free loopback port (insecure here; see
test_security.py for the secure link)."""
import asyncio

import numpy as np
import pytest
from asyncua import ua as opcua

from shared.errors import InputError, TransportError
from shared.plc_interface import PlcState, load_node_map, machine_limits

import services.plc_gateway.client as client_mod
from services.plc_gateway.client import ClientConfig, PlcClient, PlcError, PlcRefusedError, RetryPolicy
from services.plc_gateway.upload import Chunk, smooth_test_trajectory
from tests.services.plc_gateway.helpers import ROBOT, CuttingProxy, free_port, fresh

DT = ROBOT.cycle
LIMITS = machine_limits(ROBOT)
FAST_RETRY = RetryPolicy(attempts=4, initial_delay=0.05, max_delay=0.2)


def traj(n):
    return smooth_test_trajectory(LIMITS, n, DT)


def test_upload_execute_and_trace_within_the_servo_following_error(ua, sim):
    tau = 0.01
    p, v = traj(400)

    async def main():
        await fresh(sim, servo_tau=tau)
        async with PlcClient(sim.endpoint) as plc:
            seen = []
            report = await plc.upload(p, v, DT, progress=lambda d, n: seen.append((d, n)))
            assert report.samples == 400 and report.attempts == 1
            assert seen[0] == (0, 400) and seen[-1] == (400, 400)
            assert await plc.state() == PlcState.Loaded
            got_p, got_v = sim.model.trajectory
            assert np.array_equal(got_p, p) and np.array_equal(got_v, v)   # bit-exact
            await plc.start()
            assert await plc.state() == PlcState.Running
            await plc.wait_for_state(PlcState.Done, timeout=5)
            st = await plc.status()
            assert st.current_index == 399 and st.sample_count == 400 and st.trace_count == 400
            return await plc.read_trace()

    tp, tv = ua.run(main())
    assert tp.shape == (400, 5) and tv.shape == (400, 5)
    # first-order lag from rest at sample 0: |e| <= tau * max |dr/dt| (exact bound)
    bound = tau * np.abs(np.diff(p, axis=0)).max(axis=0) / DT
    err = np.abs(tp - p).max(axis=0)
    assert (err <= bound * (1 + 1e-9)).all()
    assert (err > 0.5 * bound).all()
    # actual velocity = the lag filter of d = dr/dt from rest: |tv[k] - d[k-1]| <=
    # a^k |d[0]| + a / (1 - a) max |d[j+1] - d[j]|, a = exp(-dt / tau); plus |d[k-1] - v[k]|
    d = np.diff(p, axis=0) / DT
    a = np.exp(-DT / tau)
    k = np.arange(1, 400)[:, None]
    vbound = (a ** k * np.abs(d[0]) + a / (1 - a) * np.abs(np.diff(d, axis=0)).max(axis=0)
              + np.abs(d - v[1:]).max(axis=0))
    assert (np.abs(tv[1:] - v[1:]) <= vbound * (1 + 1e-6)).all()


def test_chunking_follows_the_plc_limit_and_trace_reads_in_chunks(ua, sim):
    p, v = traj(1234)

    async def main():
        await fresh(sim, max_chunk_samples=300, servo_tau=0.0)
        async with PlcClient(ClientConfig(sim.endpoint, chunk_samples=5000)) as plc:
            assert plc.chunk_samples == 300
            report = await plc.upload(p, v, DT)
            assert report.chunks == 5 and report.chunk_samples == 300
            await plc.start()
            await plc.wait_for_state(PlcState.Done, timeout=5)
            return await plc.read_trace()

    tp, tv = ua.run(main())
    assert np.allclose(tp, p) and tp.shape == (1234, 5)


def _corrupting(monkeypatch, index=1):
    real = client_mod.iter_chunks

    def corrupted(plan):
        for i, ch in enumerate(real(plan)):
            if i == index:
                pos = list(ch.positions)
                pos[7] += 1e-6                           # one value changed in transit
                ch = Chunk(ch.offset, ch.count, pos, ch.velocities)
            yield ch

    monkeypatch.setattr(client_mod, "iter_chunks", corrupted)


def test_corrupted_chunk_is_caught_by_the_crc_and_not_startable(ua, sim, monkeypatch):
    p, v = traj(3000)
    _corrupting(monkeypatch)

    async def main():
        async with PlcClient(sim.endpoint) as plc:
            with pytest.raises(PlcRefusedError, match=r"PLC refused Commit: CRC-32 mismatch") as info:
                await plc.upload(p, v, DT)
            assert info.value.status == "BadDataLost"
            assert await plc.state() == PlcState.Fault
            with pytest.raises(PlcRefusedError, match="PLC refused Start: PLC in Fault"):
                await plc.start()
            assert "CRC-32 mismatch" in await plc.fault_text()
            monkeypatch.undo()
            await plc.upload(p, v, DT)                   # a new BeginUpload clears the Fault
            assert await plc.state() == PlcState.Loaded

    ua.run(main())


def test_wrong_crc_is_refused(ua, sim, monkeypatch):
    p, v = traj(100)
    real = client_mod.plan_upload

    def wrong_crc(*a, **kw):
        plan = real(*a, **kw)
        return type(plan)(plan.positions, plan.velocities, plan.crc32 ^ 0x1, plan.chunk_samples)

    monkeypatch.setattr(client_mod, "plan_upload", wrong_crc)

    async def main():
        async with PlcClient(sim.endpoint) as plc:
            with pytest.raises(PlcRefusedError, match="CRC-32 mismatch"):
                await plc.upload(p, v, DT)
            with pytest.raises(PlcRefusedError, match="Start"):
                await plc.start()
            assert await plc.state() == PlcState.Fault

    ua.run(main())


def test_values_beyond_machine_limits_are_refused_at_commit(ua, sim):
    p, v = traj(500)
    p[321, 2] = LIMITS.position_max[2] + 10.0
    p[322:, 2] = p[321, 2]                               # no step error first: a position error
    v[320:, 2] = 0.0

    async def main():
        async with PlcClient(sim.endpoint) as plc:
            with pytest.raises(PlcRefusedError) as info:
                await plc.upload(p, v, DT)
            assert info.value.method == "Commit" and info.value.status == "BadOutOfRange"
            assert await plc.state() == PlcState.Fault
            with pytest.raises(PlcRefusedError):
                await plc.start()
            lim = await plc.limits()
            assert np.allclose(lim.position_max, LIMITS.position_max)
            return str(info.value)

    msg = ua.run(main())
    assert msg.startswith("PLC refused Commit: A3 ")
    assert "at sample 321 is above the upper limit" in msg and "\n" not in msg


def test_dropped_connection_mid_upload_leaves_the_plc_not_startable(ua, sim):
    p, v = traj(10000)

    async def main():
        async with CuttingProxy(int(sim.endpoint.rsplit(":", 1)[1])) as proxy:
            cfg = ClientConfig(proxy.endpoint, retry=RetryPolicy(attempts=1), timeout=2.0)
            plc = PlcClient(cfg)

            def cut_after_two_chunks(done, total):
                if done == 4000:
                    proxy.cut()

            with pytest.raises(TransportError) as info:
                await plc.upload(p, v, DT, progress=cut_after_two_chunks)
            assert proxy.endpoint in str(info.value) and "gave up after 1 attempt" in str(info.value)
            assert info.value.exit_code == 4
            assert sim.model.state == PlcState.Receiving and sim.model.uploaded_count == 4000
            async with PlcClient(sim.endpoint) as other:        # the PLC cannot start it
                with pytest.raises(PlcRefusedError, match=r"not committed \(4000 of 10000"):
                    await other.start()
                assert await other.state() == PlcState.Fault

    ua.run(main())


def test_dropped_connection_mid_upload_is_retried_from_the_start(ua, sim):
    p, v = traj(10000)

    async def main():
        async with CuttingProxy(int(sim.endpoint.rsplit(":", 1)[1])) as proxy:
            cfg = ClientConfig(proxy.endpoint, retry=FAST_RETRY, timeout=2.0)
            seen = []

            def progress(done, total):
                seen.append(done)
                if done == 6000 and proxy.cuts == 0:
                    proxy.cut()

            async with PlcClient(cfg) as plc:
                report = await plc.upload(p, v, DT, progress=progress)
                assert report.attempts == 2 and proxy.connections >= 2
                assert seen == [0, 2000, 4000, 6000, 0, 2000, 4000, 6000, 8000, 10000]
                assert await plc.state() == PlcState.Loaded
                got_p, got_v = sim.model.trajectory
                assert np.array_equal(got_p, p) and np.array_equal(got_v, v)
                await plc.start()
                assert await plc.state() == PlcState.Running
                await plc.abort()

    ua.run(main())


def test_gives_up_with_a_transport_error_naming_the_endpoint(ua, sim):
    url = f"opc.tcp://127.0.0.1:{free_port()}"               # nobody listens

    async def main():
        cfg = ClientConfig(url, retry=RetryPolicy(attempts=3, initial_delay=0.01), timeout=0.5)
        with pytest.raises(TransportError) as info:
            async with PlcClient(cfg):
                pass
        return info.value

    err = ua.run(main())
    assert str(err).startswith(f"PLC {url} did not answer (connect: ")
    assert "gave up after 3 attempts" in str(err) and err.exit_code == 4


def test_abort_during_execution(ua, sim):
    p, v = traj(5000)

    async def main():
        async with PlcClient(sim.endpoint) as plc:
            await plc.upload(p, v, DT)
            await plc.start()
            await asyncio.sleep(0.3)
            await plc.abort()
            assert await plc.state() == PlcState.Idle
            k = await plc.current_index()
            assert 100 < k < 2000
            await asyncio.sleep(0.1)
            assert await plc.current_index() == k                 # it stopped at once
            with pytest.raises(PlcRefusedError, match="no trajectory loaded"):
                await plc.start()
            await plc.abort()                                   # clears the Fault
            tp, _ = await plc.read_trace()
            assert tp.shape[0] == k + 1
            assert np.allclose(await plc.actual_positions(), p[k], atol=1.0)

    ua.run(main())


def test_stop_is_controlled_and_restart_works(ua, sim):
    p, v = traj(5000)

    async def main():
        await fresh(sim, stop_time=0.1)
        async with PlcClient(sim.endpoint) as plc:
            await plc.upload(p, v, DT)
            await plc.start()
            await asyncio.sleep(0.2)
            await plc.stop()
            assert await plc.wait_for_state(PlcState.Stopped, timeout=2) == PlcState.Stopped
            k = await plc.current_index()
            assert k < 1000
            await plc.start()                                   # still loaded
            assert await plc.state() == PlcState.Running
            with pytest.raises(PlcRefusedError, match="refused BeginUpload: the robot is moving"):
                await plc.upload(p[:10], v[:10], DT)
            assert await plc.state() == PlcState.Running        # a refusal does not stop it
            await plc.abort()

    ua.run(main())


def test_wait_for_state_raises_on_fault_and_bad_input_is_an_input_error(ua, sim):
    async def main():
        async with PlcClient(sim.endpoint) as plc:
            with pytest.raises(InputError, match=r"shape \(N, 5\)"):
                await plc.upload(np.zeros((3, 4)), np.zeros((3, 4)), DT)
            with pytest.raises(InputError, match=r"positions\[1, 2\] is not finite"):
                bad = np.zeros((3, 5))
                bad[1, 2] = np.nan
                await plc.upload(bad, np.zeros((3, 5)), DT)
            with pytest.raises(PlcRefusedError, match="does not match the PLC cycle"):
                await plc.upload(np.zeros((3, 5)), np.zeros((3, 5)), 0.004)
            with pytest.raises(PlcRefusedError, match="execution: BeginUpload: cycle"):
                await plc.wait_for_state(PlcState.Done, timeout=1)

    ua.run(main())


def test_node_map_file_maps_the_interface(ua, sim, tmp_path):
    good = tmp_path / "map.toml"
    good.write_text('[nodes]\nnamespace_uri = "urn:deltaplan:plc"\n'
                    'State = "nsu=urn:deltaplan:plc;s=DeltaRobot.State"\n'
                    'LastError = ""\nMaxChunkSamples = ""\n')
    wrong_ns = tmp_path / "wrong.toml"
    wrong_ns.write_text('[nodes]\nnamespace_uri = "urn:vendor:plc"\n')
    p, v = traj(50)

    async def main():
        async with PlcClient(ClientConfig(sim.endpoint, node_map=load_node_map(good))) as plc:
            await plc.upload(p, v, DT)
            # without LastError the refusal text comes from FaultText
            with pytest.raises(PlcRefusedError, match="refused Commit: incomplete upload, 0 of 50"):
                await plc._call("BeginUpload", *_begin(50))
                await plc._call("Commit", _u32(1))
        with pytest.raises(PlcError, match="has no namespace 'urn:vendor:plc'"):
            async with PlcClient(ClientConfig(sim.endpoint, node_map=load_node_map(wrong_ns),
                                              retry=RetryPolicy(attempts=1))):
                pass

    ua.run(main())


def _u32(x):
    return opcua.Variant(x, opcua.VariantType.UInt32)


def _begin(n):
    return _u32(n), opcua.Variant(DT, opcua.VariantType.Double)


def test_retries_while_the_plc_starts_are_waiting_not_failures(ua, sim, caplog):
    """The gateway started before its PLC: the PLC (the simulator behind a relay that opens
    0.4 s after the first attempt) is not there yet.  Those first retries are logged at info as
    waiting for the PLC, never as failures; a connection lost after the first one is a warning
    (the grace is over)."""
    import logging
    caplog.set_level(logging.INFO, logger="plc_gateway.client")
    proxy = CuttingProxy(int(sim.endpoint.rsplit(":", 1)[1]))
    cfg = ClientConfig(proxy.endpoint, timeout=2.0,
                       retry=RetryPolicy(attempts=10, initial_delay=0.1, max_delay=0.2))

    async def main():
        plc = PlcClient(cfg)
        connecting = asyncio.ensure_future(plc.connect())
        await asyncio.sleep(0.4)
        async with proxy:
            await connecting                       # the PLC is up: connected
            starting = [r for r in caplog.records if r.name == "plc_gateway.client"]
            assert await plc.state() == PlcState.Idle
            proxy.cut()                            # now a real failure
            assert await plc.state() == PlcState.Idle
            await plc.disconnect()
        return starting

    starting = ua.run(main())
    assert starting and all(r.levelno == logging.INFO for r in starting), \
        [(r.levelname, r.getMessage()) for r in starting]
    assert all(r.getMessage().startswith(f"waiting for the PLC at {proxy.endpoint} to start (connect: ")
               for r in starting)
    later = [r for r in caplog.records if r.name == "plc_gateway.client" and r not in starting]
    assert [r.levelno for r in later] == [logging.WARNING] and "failed" in later[0].getMessage()


def test_after_the_startup_grace_a_retry_is_a_failure(ua, caplog):
    import logging
    caplog.set_level(logging.INFO, logger="plc_gateway.client")
    url = f"opc.tcp://127.0.0.1:{free_port()}"               # nobody listens, ever

    async def main(grace):
        cfg = ClientConfig(url, timeout=0.5,
                           retry=RetryPolicy(attempts=3, initial_delay=0.01, startup_grace=grace))
        with pytest.raises(TransportError, match="gave up after 3 attempts"):
            await PlcClient(cfg).connect()

    ua.run(main(0.0))
    assert [r.levelno for r in caplog.records if r.name == "plc_gateway.client"] == [logging.WARNING] * 2
    caplog.clear()
    ua.run(main(60.0))                               # within the grace: waiting, then the error
    assert [r.levelno for r in caplog.records if r.name == "plc_gateway.client"] == [logging.INFO] * 2
