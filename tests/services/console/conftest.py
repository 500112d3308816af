"""The console's test stack: a router, the planning services, the recorder, the simulated PLC
and the gateway (when they exist), and the console itself, all real processes on free loopback
ports, started once for the console tests and torn down at the end.  The browser fixtures drive
Debian's chromium (/usr/bin/chromium) with playwright; playwright never downloads a browser."""
from __future__ import annotations

import contextlib
import importlib.util
import json
import shutil
import tempfile
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.conftest import REPO, Spawner, start_router

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
ARTIFACTS = REPO / "test-artifacts" / "console"
PLANNING = ("segmenter", "timescaler", "kinematics")
EXAMPLE = REPO / "examples" / "pick_and_place.csv"
#: the thesis's limits for the pick-and-place
LIMITS = {"v_max": "0.05", "a_max": "0.2", "j_max": "0.4"}
#: the users of the login tests (name, password); written by the users_file fixture
OPERATOR = ("operator", "operator-pass-1")
VIEWER = ("lab", "viewer-pass-1")


def missing_module(*modules: str) -> str | None:
    """The first of ``modules`` (``python -m`` entry points) that does not exist, or None."""
    for m in modules:
        try:
            if importlib.util.find_spec(f"{m}.__main__") is None:
                return m
        except (ImportError, ValueError):
            return m
    return None


@dataclass
class Stack:
    url: str
    endpoint: str
    recordings: Path
    gateway_missing: str | None   # the module that is missing, when the PLC side is not there
    console: object

    def get(self, path: str):
        with urllib.request.urlopen(self.url + path, timeout=30) as r:
            return r.status, r.headers, r.read()

    def get_json(self, path: str):
        try:
            status, _h, body = self.get(path)
        except urllib.error.HTTPError as e:
            return e.code, json.loads(e.read())
        return status, json.loads(body)

    def post(self, path: str, body, *, headers: dict | None = None):
        data = body if isinstance(body, bytes) else json.dumps(body).encode()
        req = urllib.request.Request(self.url + path, data=data, method="POST",
                                     headers=headers or {"Content-Type": "application/json"})
        try:
            with urllib.request.urlopen(req, timeout=60) as r:
                return r.status, json.loads(r.read())
        except urllib.error.HTTPError as e:
            return e.code, json.loads(e.read())


def _free_port() -> int:
    from shared.bus import free_port
    return free_port()


@pytest.fixture(scope="package")
def users_file(tmp_path_factory) -> Path:
    """A credentials file with an operator and a viewer (made as --set-password makes it)."""
    from services.console.auth import write_user
    path = tmp_path_factory.mktemp("console-users") / "users"
    write_user(path, OPERATOR[0], "operator", OPERATOR[1])
    write_user(path, VIEWER[0], "viewer", VIEWER[1])
    return path


def start_console(spawner: Spawner, *args: str, host: str = "127.0.0.1") -> tuple[str, object]:
    """A console process (``python -m services.console ARGS``) on a free port of ``host``; its URL
    as it printed it (loopback when it listens on every address) and the process."""
    for _attempt in range(3):
        port = _free_port()
        proc = spawner.python("-m", "services.console", "--host", host, "--port", str(port), *args, name="console")
        try:
            line = proc.wait_line(r"^console ready http", timeout=20, stream="stdout")
        except AssertionError:
            if proc.popen.poll() is not None and proc.popen.returncode != 4:
                raise
            proc.stop()
            continue
        url = line.split()[-1].replace("://0.0.0.0:", "://127.0.0.1:")
        return url, proc
    raise RuntimeError("the console did not start")


@contextlib.contextmanager
def running_stack(tmp_path_factory, gateway_args: tuple[str, ...] = ()) -> Iterator[Stack]:
    """The whole stack as processes (router, planning, recorder, the simulated PLC at 4x time
    scale and the gateway when they exist, the console), torn down on leaving; ``gateway_args``
    go to the gateway (``--stream``: the streaming mode)."""
    spawner = Spawner()
    try:
        endpoint, _router = start_router(spawner)
        recordings = tmp_path_factory.mktemp("recordings")
        ep = ["--endpoint", endpoint]
        for name in PLANNING:
            spawner.python("-m", f"services.{name}", *ep, name=name)
        spawner.python("-m", "services.recorder", *ep, "--recordings", str(recordings), "--linger", "0.5",
                       name="recorder")
        gateway_missing = missing_module("services.plc_sim", "services.plc_gateway")
        if gateway_missing is None:
            plc = f"opc.tcp://127.0.0.1:{_free_port()}"
            sim = spawner.python("-m", "services.plc_sim", "--endpoint", plc, "--insecure", "--time-scale", "4",
                                 name="plc_sim")
            sim.wait_line(r"^plc_sim ready", timeout=20, stream="stdout")
            spawner.python("-m", "services.plc_gateway", *ep, "--plc", plc, "--insecure", *gateway_args,
                           name="plc_gateway")
        console = None
        for _attempt in range(3):
            port = _free_port()
            console = spawner.python("-m", "services.console", *ep, "--port", str(port),
                                     "--recordings", str(recordings), name="console")
            try:
                console.wait_line(r"^console ready http://", timeout=20, stream="stdout")
                break
            except AssertionError:
                console.stop()
        else:
            raise RuntimeError("the console did not start")
        s = Stack(f"http://127.0.0.1:{port}", endpoint, recordings, gateway_missing, console)
        want = set(PLANNING) | {"recorder", "console"} | ({"plc_gateway"} if gateway_missing is None else set())
        deadline = time.monotonic() + 30
        while True:
            _st, info = s.get_json("/api/info")
            if info.get("bus") and want <= set(info.get("services", [])):
                break
            if time.monotonic() > deadline:
                raise AssertionError(f"services not alive after 30 s: {info}")
            time.sleep(0.1)
        yield s
    finally:
        spawner.close()


@pytest.fixture(scope="package")
def stack(tmp_path_factory):
    with running_stack(tmp_path_factory) as s:
        yield s


@pytest.fixture
def stack_with_plc(stack):
    if stack.gateway_missing:
        pytest.skip(f"{stack.gateway_missing} does not exist yet (python -m {stack.gateway_missing}): "
                    "no PLC side to upload to")
    return stack


# ----------------------------------------------------------------------------- browser

@pytest.fixture(scope="package")
def browser_context():
    if not Path(CHROMIUM).exists():
        pytest.skip(f"{CHROMIUM} is missing: run .ci/install-browser.sh")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("the playwright package is missing: run .ci/install-browser.sh")
    user_data = tempfile.mkdtemp(prefix="deltaplan-chromium-")
    pw = sync_playwright().start()
    try:
        ctx = pw.chromium.launch_persistent_context(user_data, executable_path=CHROMIUM, args=CHROMIUM_ARGS,
                                                    headless=True, viewport={"width": 1440, "height": 1000},
                                                    accept_downloads=True,
                                                    # the login test's HTTPS console has a self-signed certificate
                                                    ignore_https_errors=True)
    except Exception as exc:  # noqa: BLE001 - a browser that cannot start is an environment problem
        pw.stop()
        shutil.rmtree(user_data, ignore_errors=True)
        pytest.skip(f"chromium does not start: {exc}")
    ctx.set_default_timeout(20_000)
    yield ctx
    ctx.close()
    pw.stop()
    shutil.rmtree(user_data, ignore_errors=True)


@contextlib.contextmanager
def console_page(browser_context, stack: Stack):
    """A fresh page on ``stack``'s console with nothing saved from earlier tests; no JavaScript
    error on it when it closes."""
    pg = browser_context.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda exc: errors.append(str(exc)))
    pg.add_init_script("try { localStorage.clear(); } catch (e) {}")
    pg.goto(stack.url + "/")
    pg.wait_for_function("window.deltaplanConsole !== undefined")
    pg.errors = errors
    yield pg
    pg.close()
    assert not errors, f"JavaScript errors on the page: {errors}"


@pytest.fixture
def page(browser_context, stack):
    """A fresh page on the console with nothing saved from earlier tests."""
    with console_page(browser_context, stack) as pg:
        yield pg


def shot(page, name: str) -> Path:
    """A full-page screenshot kept as a test artefact (test-artifacts/console/<name>.png)."""
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    path = ARTIFACTS / f"{name}.png"
    page.evaluate("window.scrollTo(0, 0)")  # sticky header and action bar at the top of the picture
    page.wait_for_timeout(300)  # let plotly finish drawing (WebGL text labels come last)
    page.screenshot(path=str(path), full_page=True)
    return path
