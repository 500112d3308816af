"""The hosts of the multi-host tests (tests/multihost/_netns.py): addresses and host names,
a cut link, and a teardown that leaves nothing behind, after a failure too and after a test
process that died without its teardown."""
from __future__ import annotations

import subprocess

import pytest

from tests.conftest import PY, REPO, child_env
from tests.multihost import _netns
from tests.multihost._netns import PREFIX, Network, remove_stale, unavailable


def _namespaces() -> set[str]:
    out = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True, check=True)
    return {line.split()[0] for line in out.stdout.splitlines() if line.strip()}


def test_hosts_have_their_address_and_name_and_a_cut_drops_the_carrier():
    with Network(["alpha", "beta"]) as net:
        assert net.call("beta", ["hostname"]).stdout.strip() == "beta"
        show = net.call("beta", ["ip", "-4", "-o", "addr", "show", "eth0"]).stdout
        assert "inet 10.77.0.2/24" in show, show
        assert net.address("alpha") == "10.77.0.1"
        net.cut("beta")
        link = net.call("beta", ["ip", "-o", "link", "show", "eth0"]).stdout
        assert "NO-CARRIER" in link, link
        net.restore("beta")
        link = net.call("beta", ["ip", "-o", "link", "show", "eth0"]).stdout
        assert "NO-CARRIER" not in link and "LOWER_UP" in link, link
        assert "NO-CARRIER" not in net.call("alpha", ["ip", "-o", "link", "show", "eth0"]).stdout


def test_a_failing_test_leaves_no_namespace_and_no_process():
    with pytest.raises(RuntimeError, match="the test failed"):
        with Network(["alpha", "beta"]) as net:
            sleeper = net.run("alpha", ["sleep", "60"])
            names = {net.switch, net.namespace("alpha"), net.namespace("beta")}
            assert names <= _namespaces()
            raise RuntimeError("the test failed")
    assert not names & _namespaces()
    assert sleeper.popen.poll() is not None


def test_what_a_dead_test_process_left_is_removed_and_a_live_ones_kept():
    gone = subprocess.Popen(["true"])
    gone.wait()
    stale = f"{PREFIX}-{gone.pid}-abc123-sw"
    live = f"{PREFIX}-1-abc123-sw"                # pid 1 runs
    for name in (stale, live):
        subprocess.run(["ip", "netns", "add", name], check=True)
    try:
        assert stale in remove_stale()
        left = _namespaces()
        assert stale not in left and live in left
    finally:
        for name in (stale, live):
            subprocess.run(["ip", "netns", "del", name], capture_output=True)


def test_ctrl_c_in_the_middle_of_a_test_leaves_no_namespace():
    """A KeyboardInterrupt that skips every teardown (the network is never left by ``with``):
    the interpreter's exit removes it."""
    code = ("import os, signal, time\n"
            "from tests.multihost._netns import Network\n"
            "net = Network(['alpha']).__enter__()\n"
            "net.run('alpha', ['sleep', '60'])\n"
            "print(net.switch, net.namespace('alpha'), flush=True)\n"
            "os.kill(os.getpid(), signal.SIGINT)\n"
            "time.sleep(30)\n")
    done = subprocess.run([PY, "-c", code], capture_output=True, text=True, timeout=30,
                          env=child_env(), cwd=str(REPO))
    assert "KeyboardInterrupt" in done.stderr, done.stderr
    names = set(done.stdout.split())
    assert len(names) == 2 and not names & _namespaces(), (names, done.stderr)


def test_without_root_the_tests_skip_saying_why(monkeypatch):
    monkeypatch.setattr(_netns.os, "geteuid", lambda: 1000)
    assert "need root" in (unavailable() or "")
    monkeypatch.undo()
    monkeypatch.setattr(_netns.shutil, "which", lambda tool: None if tool == "ip" else "/bin/x")
    assert "no `ip` command (iproute2)" in (unavailable() or "")
