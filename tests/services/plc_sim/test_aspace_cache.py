"""The cache of asyncua's standard address space (services/plc_sim/aspace_cache.py): built on a
miss, used on a hit, rebuilt when partial or corrupt, keyed by asyncua's version; a server
started from it holds the same standard nodes as one built at its start.  Each test has its
own cache folder (tmp_path)."""
import asyncio
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
from pathlib import Path

import asyncua
import pytest
from asyncua import Client, Server, ua

from services.plc_sim import aspace_cache
from services.plc_sim.aspace_cache import SHELF, cache_key, default_cache_dir, init_server, problem

ROOT = Path(__file__).resolve().parents[3]


def _init(cache_dir):
    """(what init_server did, the initialised server)."""
    async def go():
        server = Server()
        return await init_server(server, cache_dir), server
    return asyncio.run(go())


def _folder(cache_dir: Path) -> Path:
    return cache_dir / cache_key()


def _node(server, nodeid):
    """What a client sees of a node: its attributes' values and references, every time in them
    (the DataValues' timestamps, the server status's start and current time) left out."""
    data = server.iserver.aspace[nodeid]
    attrs = {int(k): re.sub(r"datetime\.datetime\([^)]*\)", "TIME", repr(v.value.Value if v.value else None))
             for k, v in data.attributes.items()}
    refs = sorted((r.ReferenceTypeId.to_string(), r.NodeId.to_string(), r.IsForward) for r in data.references)
    return attrs, refs


def test_default_cache_dir_follows_the_environment():
    assert default_cache_dir({"DELTAPLAN_CACHE_DIR": "/x/y"}) == Path("/x/y")
    assert default_cache_dir({"DELTAPLAN_CACHE_DIR": "off"}) is None
    assert default_cache_dir({"DELTAPLAN_CACHE_DIR": ""}) is None
    assert default_cache_dir({"XDG_CACHE_HOME": "/c"}) == Path("/c/deltaplan")
    assert default_cache_dir({}) == Path.home() / ".cache" / "deltaplan"


def test_the_key_names_asyncua_and_python():
    key = cache_key()
    assert f"asyncua-{asyncua.__version__}-" in key
    assert f"-py{sys.version_info.major}.{sys.version_info.minor}-" in key


def test_no_cache_dir_builds_as_asyncua_does(tmp_path):
    how, server = _init(None)
    assert how == "off"
    assert len(server.iserver.aspace._nodes) > 6000      # the whole space in memory
    assert list(tmp_path.iterdir()) == []


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """A cache built once for the module's tests (3-4 s a build): its folder and the server
    that built it."""
    cache_dir = tmp_path_factory.mktemp("aspace")
    how, server = _init(cache_dir)
    assert how == "built"
    return cache_dir, server


def _copy(built, tmp_path: Path) -> Path:
    """The module's built cache copied into a test's own folder (its cache dir)."""
    shutil.copytree(_folder(built[0]), _folder(tmp_path))
    return _folder(tmp_path)


def test_a_miss_builds_the_cache_and_a_hit_gives_the_same_nodes(built):
    cache_dir, fresh = built
    folder = _folder(cache_dir)
    assert problem(folder) is None
    manifest = json.loads((folder / SHELF).read_text())
    assert manifest["key"] == folder.name and manifest["files"]
    assert sorted(p.name for p in cache_dir.iterdir()) == [folder.name]    # no build folder left
    how, cached = _init(cache_dir)
    assert how == "hit"
    assert len(cached.iserver.aspace._nodes) < 200        # loaded lazily, node by node
    ids = list(fresh.iserver.aspace._nodes.keys())
    assert len(ids) > 6000
    for nodeid in ids:
        assert _node(cached, nodeid) == _node(fresh, nodeid), nodeid


def _damage(folder: Path, damage: str) -> None:
    dat = max((p for p in folder.iterdir() if p.name != SHELF), key=lambda p: p.stat().st_size)
    if damage == "flip":
        with open(dat, "r+b") as f:
            f.seek(dat.stat().st_size // 3)
            b = f.read(1)
            f.seek(-1, os.SEEK_CUR)
            f.write(bytes([b[0] ^ 0x40]))
    elif damage == "delete":
        dat.unlink()
    else:
        (folder / SHELF).write_text("{not json")


@pytest.mark.parametrize("damage", ["flip", "delete", "manifest"])
def test_a_partial_or_corrupt_cache_is_found_out(built, tmp_path, damage):
    folder = _copy(built, tmp_path)
    assert problem(folder) is None
    _damage(folder, damage)
    assert problem(folder) is not None


def test_a_corrupt_cache_is_rebuilt_and_other_folders_are_left_or_swept(built, tmp_path):
    """One rebuild (of a flipped byte) for three rules: the cache rebuilt whole, another
    version's cache left alone, a stale build folder swept and a running build's kept."""
    folder = _copy(built, tmp_path)
    _damage(folder, "flip")
    other = tmp_path / "opcua-standard-nodes-asyncua-0.0.1-py3.0-v1"
    other.mkdir()
    (other / SHELF).write_text("{}")
    stale = tmp_path / ".build-dead"
    stale.mkdir()
    (stale / "std.dat").write_bytes(b"x")
    old = stale.stat().st_mtime - aspace_cache.STALE_S - 1
    os.utime(stale, (old, old))
    running = tmp_path / ".build-running"
    running.mkdir()
    how, server = _init(tmp_path)
    assert how == "built"
    assert problem(folder) is None
    assert _node(server, ua.NodeId(ua.ObjectIds.ObjectsFolder))[1]
    assert (other / SHELF).read_text() == "{}"
    assert not stale.exists() and running.exists()
    assert {p.name for p in tmp_path.iterdir() if p.name.startswith(".")} == {".build-running"}


def test_an_unwritable_cache_dir_still_starts(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    how, server = _init(blocker / "cache")
    assert how == "unwritable"
    assert len(server.iserver.aspace._nodes) > 6000


def _free_endpoint():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"opc.tcp://127.0.0.1:{s.getsockname()[1]}"


def test_the_process_builds_then_uses_the_cache(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "DELTAPLAN_CACHE_DIR": str(tmp_path)}

    async def read_state(url):
        async with Client(url) as c:
            return await c.get_node(ua.NodeId(ua.ObjectIds.Server_ServerStatus_State)).read_value()

    logs = []
    for i in range(2):
        url = _free_endpoint()
        log = tmp_path / f"log{i}"        # a file: asyncua's INFO lines would fill a pipe
        with open(log, "w") as err:
            proc = subprocess.Popen([sys.executable, "-m", "services.plc_sim", "--insecure", "--plc-endpoint",
                                     url, "--log-level", "INFO"], cwd=ROOT, env=env, stdin=subprocess.DEVNULL,
                                    stdout=subprocess.PIPE, stderr=err, text=True)
            try:
                assert proc.stdout.readline().strip() == f"plc_sim ready {url}"
                assert asyncio.run(read_state(url)) == ua.ServerState.Running
            finally:
                proc.send_signal(signal.SIGINT)
                proc.communicate(timeout=20)
        logs.append(log.read_text())
        assert proc.returncode == 0, logs[-1][-2000:]
        assert problem(_folder(tmp_path)) is None
    assert "standard address space: built" in logs[0]
    assert "standard address space: hit" in logs[1]
