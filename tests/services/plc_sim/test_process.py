"""``python -m services.plc_sim`` as a real process: ready line, address space, upload and run
through the client, clean shutdown on SIGTERM / SIGINT, configuration errors."""
import asyncio
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from asyncua import Client, ua

from shared.certs import write_cert_set
from shared.config import load_robot
from shared.plc_interface import METHODS, NAMESPACE_URI, OBJECT_NAME, VARIABLES, PlcState, machine_limits

from services.plc_gateway.client import ClientConfig, ClientSecurity, PlcAccessDenied, PlcClient, RetryPolicy
from services.plc_gateway.upload import smooth_test_trajectory

ROOT = Path(__file__).resolve().parents[3]
ROBOT = load_robot()


def _free_endpoint():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"opc.tcp://127.0.0.1:{s.getsockname()[1]}"


def _spawn(*args, env=None):
    full_env = {**os.environ, "PYTHONPATH": str(ROOT), **(env or {})}
    return subprocess.Popen([sys.executable, "-m", "services.plc_sim", *args], cwd=ROOT,
                            env=full_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_ready(proc, timeout=20.0):
    import selectors
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    if not sel.select(timeout):
        proc.kill()
        pytest.fail(f"plc_sim not ready after {timeout} s: {proc.stderr.read()}")
    return proc.stdout.readline().strip()


def _stop(proc, sig):
    proc.send_signal(sig)
    try:
        out, err = proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        pytest.fail("plc_sim did not stop")
    return proc.returncode, out, err


async def _browse(url):
    async with Client(url) as c:
        idx = await c.get_namespace_index(NAMESPACE_URI)
        obj = c.get_node(ua.NodeId(OBJECT_NAME, idx))
        names = {(await ch.read_browse_name()).Name: ch for ch in await obj.get_children()}
        args = {}
        for m in METHODS:
            props = {(await p.read_browse_name()).Name: p for p in await names[m].get_properties()}
            if "InputArguments" in props:
                args[m] = [a.Name for a in await props["InputArguments"].read_value()]
        return set(names), args


def test_insecure_process_serves_the_interface_and_stops_cleanly():
    url = _free_endpoint()
    proc = _spawn("--insecure", "--endpoint", url, "--servo-tau", "0.002")
    try:
        assert _wait_ready(proc) == f"plc_sim ready {url}"
        clash = _spawn("--insecure", "--endpoint", url)          # the port is taken
        assert clash.wait(timeout=30) == 4
        assert "cannot listen on" in clash.stderr.read()
        names, args = asyncio.run(_browse(url))
        assert set(VARIABLES) | set(METHODS) <= names
        assert args["WriteChunk"] == ["Offset", "Positions", "Velocities"]
        assert args["BeginUpload"] == ["SampleCount", "Cycle"] and args["Commit"] == ["Crc32"]

        p, v = smooth_test_trajectory(machine_limits(ROBOT), 200, ROBOT.cycle)

        async def run():
            async with PlcClient(url) as plc:
                await plc.upload(p, v, ROBOT.cycle)
                await plc.start()
                await plc.wait_for_state(PlcState.Done, timeout=5)
                return await plc.read_trace()

        tp, tv = asyncio.run(run())
        assert tp.shape == (200, 5)
    finally:
        code, out, err = _stop(proc, signal.SIGTERM)
    assert code == 0, err
    assert out == ""                                             # the ready line was the only one


def test_secure_process_with_a_certs_directory(tmp_path):
    write_cert_set(tmp_path, ["server", "gateway"], hosts=["127.0.0.1"])
    url = _free_endpoint()
    env = {"DELTAPLAN_PLC_PASSWORD": "s3cret"}
    proc = _spawn("--certs", str(tmp_path), "--endpoint", url, env=env)
    try:
        assert _wait_ready(proc) == f"plc_sim ready {url}"

        async def run():
            ok = ClientConfig(url, security=ClientSecurity.from_dir(tmp_path, password="s3cret"))
            async with PlcClient(ok) as plc:
                state = await plc.state()
            bad = ClientConfig(url, security=ClientSecurity.from_dir(tmp_path, password="guess"),
                               retry=RetryPolicy(attempts=1))
            with pytest.raises(PlcAccessDenied, match="BadUserAccessDenied"):
                async with PlcClient(bad):
                    pass
            return state

        assert asyncio.run(run()) == PlcState.Idle
    finally:
        code, out, err = _stop(proc, signal.SIGINT)
    assert code == 0, err


def test_the_certs_directory_comes_from_the_environment_as_for_the_gateway(tmp_path):
    # `deltaplan up --plc-secure` passes no certificate options: both processes read
    # $DELTAPLAN_PLC_CERTS and $DELTAPLAN_PLC_PASSWORD
    write_cert_set(tmp_path, ["server", "gateway"], hosts=["127.0.0.1"])
    url = _free_endpoint()
    proc = _spawn("--endpoint", url, env={"DELTAPLAN_PLC_PASSWORD": "s3cret", "DELTAPLAN_PLC_CERTS": str(tmp_path)})
    try:
        assert _wait_ready(proc) == f"plc_sim ready {url}"

        async def run():
            cfg = ClientConfig(url, security=ClientSecurity.from_dir(tmp_path, password="s3cret"))
            async with PlcClient(cfg) as plc:
                return await plc.state()

        assert asyncio.run(run()) == PlcState.Idle
    finally:
        code, out, err = _stop(proc, signal.SIGINT)
    assert code == 0, err


@pytest.mark.parametrize("args, env, message", [
    (["--cert", "x.der", "--key", "x.key", "--trust", "g.der"], {}, "no password"),
    (["--insecure", "--cert", "x.der"], {}, "--insecure cannot be combined"),
    ([], {"DELTAPLAN_PLC_PASSWORD": "x"}, "secure mode needs --cert and --key"),
    (["--insecure", "--servo-tau", "-1"], {}, "servo_tau must not be negative"),
])
def test_configuration_errors_exit_2_with_one_line(args, env, message):
    environ = {k: v for k, v in os.environ.items() if k != "DELTAPLAN_PLC_PASSWORD"}
    proc = subprocess.run([sys.executable, "-m", "services.plc_sim", *args], cwd=ROOT,
                          env={**environ, "PYTHONPATH": str(ROOT), **env},
                          capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2
    assert proc.stderr.startswith("error: ") and message in proc.stderr
    assert proc.stderr.count("\n") == 1
