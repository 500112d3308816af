"""The console: an HTTP server (standard library) with a JSON API, and a Zenoh client behind it.

Standard library only (``http.server.ThreadingHTTPServer``): the app is a handful of static
files and small JSON answers on loopback, so a web framework would add a dependency and nothing
the operator sees.  Every plan goes through the bus (:func:`deltaplan.client.submit_points`), so
its numbers are the services' own.

Endpoints (JSON unless said otherwise; errors are ``{"error": {"message", "text", ...}}``)::

    GET  /                                   the app (static/index.html), /static/* its files
    GET  /api/info                           robot, limits, bus state, services alive and their health,
                                             the points table's columns
    POST /api/points/parse      {csv}        rows (and its limits line) of an imported points file, or the bad line
    POST /api/points/csv        {points, settings}  {csv}: the table as a points file (limits line of the settings)
    GET  /api/examples                       the shipped examples (name, title)
    GET  /api/examples/<name>                one: its rows and the settings of its limits line
    POST /api/plan              {points, settings}
                                             the plan (segments, series, violations) or the error
                                             with its table row / segment
    GET  /api/plan/<run>                     a plan made or opened earlier
    GET  /api/plan/<run>/files/<name>        trajectory.csv, machine.csv, report.json (download)
    POST /api/plan/<run>/upload|execute|abort
                                             publish Upload / Execute / Abort on the bus
    GET  /api/plan/<run>/execution           status, progress, live TCP, trace, deviation
    GET  /api/runs                           the recorded runs
    GET  /api/runs/<robot>/<run>             open one: its plan (as /api/plan) and execution
    POST /api/runs/<robot>/<run>/replay {speed}   -> {replay}: watch GET /api/plan/<replay>/execution
                                             publish its outcome on the bus again (background)

    GET  /api/session                        whether a login is needed, who is logged in, the role
    POST /api/login             {user, password}
                                             a session cookie, or 401 / 429 (too soon after a failure)
    POST /api/logout                         ends the session

Who may do what (:mod:`.auth`): with a login (off loopback, ``--require-login`` or a password
file), every API call but the three above needs a session (401 without one); a ``viewer`` may
read, only an ``operator`` may plan, upload, execute, abort and replay (403).  POSTs must be
``Content-Type: application/json`` and come from this server's own origin (``Origin``, else
``Referer``; without a login they are checked when the browser sends them, and the ``Host`` must
be a loopback name, against DNS rebinding): a web page elsewhere cannot make the robot move
through the operator's browser.  ``--tls-cert`` / ``--tls-key`` serve HTTPS.
"""
from __future__ import annotations

import argparse
import contextlib
import importlib.util
import logging
import mimetypes
import os
import re
import socket
import ssl
import sys
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from http.cookies import CookieError, SimpleCookie
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from shared import bus, keys, names, points
from shared.codec import DecodeError
from shared.config import RobotConfig, load_robot
from shared.errors import DeltaplanError, InputError, TransportError
from shared.joint_trajectory import JointTrajectory
from shared.messages import Abort, Alive, Deviation, Error, Execute, Message, Progress, Status, Trace, Upload, decode
from shared.plan_messages import Segments
from shared.points import PointTable
from shared.report import Report
from shared.segments import SegmentPlan
from shared.settings import PlanSettings
from shared.trajectory import TcpTrajectory

from deltaplan.client import RemoteError, submit_points
from services.console import api
from services.console import auth as _auth

log = logging.getLogger("deltaplan.console")

NAME = "console"
DEFAULT_HOST = _auth.DEFAULT_HOST
DEFAULT_PORT = 8080
ENV_RECORDINGS = "DELTAPLAN_RECORDINGS"
STATIC = Path(__file__).with_name("static")
#: the key kinds the console never decodes on its execution subscription (big or not its business)
_SKIP_KINDS = frozenset({"request", "segments", "task", "joint", "report", "error", "upload", "execute",
                         "abort"})
MAX_PLANS = 24
MAX_HEALTH = 64      # services whose health the console keeps
MAX_BODY = 8 * 1024 * 1024
NO_ANSWER_S = 4.0


def plotly_js() -> Path | None:
    """plotly.min.js: from the Python plotly package when installed, else the vendored copy."""
    spec = importlib.util.find_spec("plotly")
    if spec is not None and spec.submodule_search_locations:
        for loc in spec.submodule_search_locations:
            p = Path(loc) / "package_data" / "plotly.min.js"
            if p.is_file():
                return p
    p = STATIC / "plotly.min.js"
    return p if p.is_file() else None


# =========================================================================== state

@dataclass
class Planned:
    """A plan the console made or opened from a recording."""

    run: str
    task: TcpTrajectory
    joint: JointTrajectory
    report: Report
    plan: SegmentPlan | None
    table: PointTable | None
    settings: PlanSettings | None
    json: dict[str, Any]
    source: str = "plan"          # "plan" or "recording"


@dataclass
class Execution:
    """What the bus told of one run's execution side."""

    state: str | None = None
    detail: str = ""
    progress: float | None = None
    stage: str = ""
    index: int | None = None
    t: float | None = None
    tcp: list[float] | None = None
    positions: list[float] | None = None
    progress_count: int = 0
    history: list[dict[str, Any]] = field(default_factory=list)
    trace: Trace | None = None
    deviation: Deviation | None = None
    command: str | None = None
    command_mono: float | None = None
    updated_mono: float = field(default_factory=time.monotonic)
    asked_trace: bool = False


class _RunCollector:
    """The Segments and Error messages of one run being planned (submit_points has its own
    watcher; this one keeps what it does not hand back)."""

    def __init__(self) -> None:
        self.segments: Segments | None = None
        self.error: Error | None = None
        self.cond = threading.Condition()

    def on_message(self, _key: str, msg: Message) -> None:
        with self.cond:
            if isinstance(msg, Segments) and self.segments is None:
                self.segments = msg
            elif isinstance(msg, Error) and self.error is None:
                self.error = msg
            self.cond.notify_all()

    def wait(self, attr: str, timeout: float) -> Any:
        deadline = time.monotonic() + timeout
        with self.cond:
            while getattr(self, attr) is None:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self.cond.wait(left)
            return getattr(self, attr)


# =========================================================================== the console

class Console:
    """The console's state and its Zenoh side.  The bus is reached in the background: the app
    is served at once and tells the operator while the router cannot be reached."""

    def __init__(self, robot: RobotConfig, *, endpoint: str | None = None, recordings: str | Path = "recordings",
                 stage_timeout: float = 15.0) -> None:
        self.robot = robot
        self.endpoint = bus.resolve_endpoint(endpoint)
        self.recordings = Path(recordings)
        self.stage_timeout = stage_timeout
        self.plans: OrderedDict[str, Planned] = OrderedDict()
        self.executions: dict[str, Execution] = {}
        self.lock = threading.RLock()
        self.session: Any = None                      # the zenoh session while connected
        self.bus_error: str | None = None
        self.active_run: str | None = None
        self.health: dict[str, dict[str, Any]] = {}   # service -> its last health report
        self._stop = threading.Event()
        self._stack = contextlib.ExitStack()
        self._watcher: bus.AliveWatcher | None = None
        self._thread: threading.Thread | None = None
        self._connected = threading.Event()

    # ------------------------------------------------------------------ bus lifecycle

    def start(self) -> None:
        self._thread = threading.Thread(target=self._connect_loop, name="console-bus", daemon=True)
        self._thread.start()

    def wait_connected(self, timeout: float) -> bool:
        return self._connected.wait(timeout)

    def _connect_loop(self) -> None:
        while not self._stop.is_set():
            try:
                self._connect()
                self.bus_error = None
                self._connected.set()
                log.info("connected to the router at %s", self.endpoint)
                return
            except TransportError as exc:
                if self.bus_error != str(exc):
                    log.warning("%s (retrying)", exc)
                self.bus_error = str(exc)
                self._stop.wait(2.0)

    def _connect(self) -> None:
        session = self._stack.enter_context(bus.open_session(self.endpoint))
        name = self.robot.name
        subs = [
            session.declare_subscriber(f"{keys.ROOT}/{name}/run/*/*", self._on_run_sample),
            bus.subscribe(session, keys.progress_key(name), self._on_progress),
            # a replay's observations (its own key space, its own id): shown as the replay's
            session.declare_subscriber(keys.replay_pattern(name), self._on_replay_sample),
            bus.subscribe(session, keys.health_pattern(name), self._on_health),
        ]
        self._watcher = bus.AliveWatcher(session, name)
        info = Alive(service=NAME, version=_version(), pid=os.getpid(), host=socket.gethostname(),
                     started_ns=time.time_ns(), input_kind="", output_kind="", robot=name, source=NAME)
        subs.append(bus.serve_alive(session, info))
        subs.append(bus.declare_alive(session, name, NAME))
        self._subs = subs
        self.session = session

    def close(self) -> None:
        self._stop.set()
        if self._watcher is not None:
            self._watcher.close()
        for s in getattr(self, "_subs", []):
            with contextlib.suppress(Exception):
                s.undeclare()
        self.session = None
        self._stack.close()

    def require_session(self):
        if self.session is None:
            raise api.ApiError(503, "The planning services cannot be reached: "
                               + (self.bus_error or f"still connecting to the router at {self.endpoint}"),
                               kind="transport", text="The planning services cannot be reached. Is `deltaplan up` "
                                                      "running?")
        return self.session

    # ------------------------------------------------------------------ subscriptions

    def _on_run_sample(self, sample) -> None:
        try:
            key = str(sample.key_expr)
            kind = key.rsplit("/", 1)[-1]
            if kind in _SKIP_KINDS or sample.kind != _PUT:
                return
            msg = decode(sample.payload.to_bytes())
        except DecodeError as exc:
            log.debug("%s: %s", key, exc)
            return
        except Exception:
            log.exception("run sample")
            return
        self._observed(key.split("/")[3], msg)

    def _on_replay_sample(self, sample) -> None:
        """A replay's message: into the execution view of the replay's id, never of the run."""
        try:
            rk = keys.parse_replay_key(str(sample.key_expr))
            if rk is None or rk.kind in _SKIP_KINDS or sample.kind != _PUT:
                return
            msg = decode(sample.payload.to_bytes())
        except DecodeError as exc:
            log.debug("%s: %s", sample.key_expr, exc)
            return
        except Exception:
            log.exception("replay sample")
            return
        if isinstance(msg, Progress):
            self._on_progress("", msg.with_envelope(run=rk.replay))
        else:
            self._observed(rk.replay, msg)

    def _observed(self, run: str, msg: Message) -> None:
        if isinstance(msg, Status):
            self._on_status(run, msg)
        elif isinstance(msg, Trace):
            with self.lock:
                self._execution(run).trace = msg
        elif isinstance(msg, Deviation):
            with self.lock:
                self._execution(run).deviation = msg

    def _execution(self, run: str) -> Execution:
        ex = self.executions.get(run)
        if ex is None:
            ex = self.executions[run] = Execution()
            if len(self.executions) > 4 * MAX_PLANS:
                self.executions.pop(next(iter(self.executions)))
        return ex

    def _on_status(self, run: str, msg: Status) -> None:
        with self.lock:
            ex = self._execution(run)
            ex.state, ex.detail, ex.progress, ex.stage = msg.state, msg.detail, msg.progress, msg.stage
            ex.updated_mono = time.monotonic()
            if not ex.history or ex.history[-1]["state"] != msg.state or ex.history[-1]["detail"] != msg.detail:
                ex.history.append({"state": msg.state, "detail": msg.detail, "stamp_ns": msg.stamp_ns})
                del ex.history[:-50]

    def _on_progress(self, _key: str, msg: Message) -> None:
        if not isinstance(msg, Progress):
            return
        with self.lock:
            run = msg.run or self.active_run
            if not run:
                return
            ex = self._execution(run)
            ex.index, ex.t = msg.index, msg.t
            ex.tcp = [float(x) for x in msg.tcp]
            ex.positions = [float(x) for x in msg.positions]
            ex.progress_count += 1
            ex.updated_mono = time.monotonic()

    def _on_health(self, key: str, msg: Message) -> None:
        """A service's health (its Alive) or the Error it published when it degraded."""
        parsed = keys.try_parse_key(key)
        if parsed is None or parsed.service is None:
            return
        with self.lock:
            if parsed.service not in self.health and len(self.health) >= MAX_HEALTH:
                return                   # a flood of made-up service names: keep what we have
            h = self.health.setdefault(parsed.service, {"health": "ok", "detail": "", "error": None})
            if isinstance(msg, Alive):
                h["health"], h["detail"] = msg.health, msg.detail
            elif isinstance(msg, Error):
                h["error"] = {"code": msg.code, "message": msg.message, "stamp_ns": msg.stamp_ns}

    # ------------------------------------------------------------------ API

    def info(self) -> dict[str, Any]:
        r = self.robot
        services = sorted(self._watcher.services(r.name)) if self._watcher is not None else []
        with self.lock:
            health = {s: dict(h) for s, h in self.health.items() if s in services}
        return {"robot": r.name, "description": r.description, "endpoint": self.endpoint,
                "bus": self.session is not None, "bus_error": self.bus_error, "services": services,
                "health": health,
                "recordings": str(self.recordings),
                "columns": points.columns(),   # the points table's columns (shared.points)
                "defaults": {"v_max": r.tcp.velocity, "a_max": r.tcp.acceleration, "j_max": r.tcp.jerk,
                             "cycle": r.cycle}}

    def _keep(self, planned: Planned) -> None:
        with self.lock:
            self.plans[planned.run] = planned
            self.plans.move_to_end(planned.run)
            while len(self.plans) > MAX_PLANS:
                self.plans.popitem(last=False)

    def plan(self, body: dict[str, Any]) -> dict[str, Any]:
        try:
            settings = api.settings_from_json(body.get("settings"))
        except InputError as exc:
            raise api.ApiError.of(422, api.input_error_json(exc, table_rows=False)) from None
        try:
            table = api.table_from_rows(body.get("points"))
        except InputError as exc:
            raise api.ApiError.of(422, api.input_error_json(exc, table_rows=True)) from None
        api.check_robot_limits_json(settings, table, self.robot)     # 400: above the robot's
        session = self.require_session()
        run = keys.new_run_id()
        collector = _RunCollector()
        sub = bus.subscribe(session, keys.run_prefix(self.robot.name, run), collector.on_message)
        try:
            try:
                result = submit_points(session, table, settings, self.robot.name, run=run,
                                       stage_timeout=self.stage_timeout)
            except RemoteError as exc:
                err = collector.wait("error", 1.0) or Error(
                    stage=exc.stage, code=exc.code, message=exc.message.split(": ", 1)[-1],
                    point=exc.context.get("point"), segment=exc.context.get("segment"))
                seg_msg = collector.segments
                plan = seg_msg.segment_plan() if seg_msg is not None else None
                segs = api.segments_json(plan) if plan is not None else None
                raise api.ApiError.of(422, api.remote_error_json(err, table, segs),
                                      extra={"segments": segs, "run": run}) from None
            except TransportError as exc:
                raise api.ApiError(504, str(exc), kind="transport", stage=exc.context.get("stage"),
                                   text=f"No answer from the {exc.context.get('stage') or 'services'}. Is `deltaplan "
                                        f"up` running?") from None
            seg_msg = collector.wait("segments", 1.0)
        finally:
            with contextlib.suppress(Exception):
                sub.undeclare()
        plan = seg_msg.segment_plan() if seg_msg is not None else None
        out = api.plan_json(run, result.task, result.joint, result.report, self.robot, plan=plan, table=table,
                            settings=settings, latency=result.latency)
        self._keep(Planned(run, result.task, result.joint, result.report, plan, table, settings, out))
        return out

    def planned(self, run: str) -> Planned:
        with self.lock:
            p = self.plans.get(run)
        if p is None:
            raise api.ApiError(404, f"no plan {run} in this console (plan again, or open it from Runs)")
        return p

    def files(self, run: str, name: str) -> bytes:
        p = self.planned(run)
        files = api.plan_files(p.task, p.joint, p.report)
        if name == "machine.csv" and not p.report.ok:
            raise api.ApiError(404, "no machine.csv: the plan breaks a limit (trajectory.csv and report.json "
                                    "are there for diagnosis)")
        if name not in files:
            raise api.ApiError(404, f"no file {name!r}: choose one of {', '.join(files)}")
        return files[name]

    def command(self, run: str, what: str) -> dict[str, Any]:
        self.planned(run)
        session = self.require_session()
        cls = {"upload": Upload, "execute": Execute, "abort": Abort}[what]
        kw: dict[str, Any] = {"reason": "operator pressed Stop in the console"} if what == "abort" else {}
        msg = cls(run=run, robot=self.robot.name, source=NAME, **kw)
        with self.lock:
            ex = self._execution(run)
            if what == "upload":  # a new upload starts the story of this run afresh
                ex.state, ex.detail, ex.progress, ex.index, ex.t, ex.tcp = None, "", None, None, None, None
                ex.trace, ex.deviation, ex.progress_count = None, None, 0
            if what == "execute":
                ex.index, ex.t, ex.tcp, ex.trace, ex.deviation, ex.progress_count = None, None, None, None, None, 0
            ex.command, ex.command_mono = what, time.monotonic()
            if what in ("upload", "execute"):
                ex.asked_trace = False
            if what in ("upload", "execute"):
                self.active_run = run
        key = bus.publish(session, msg)
        log.info("%s: published %s", run, key)
        return {"run": run, "published": key}

    def execution(self, run: str) -> dict[str, Any]:
        with self.lock:
            ex = self.executions.get(run) or Execution()
            p = self.plans.get(run)
            samples = p.task.samples if p is not None else None
            out = api.execution_json([], ex.trace, ex.deviation)
            out.update({"state": ex.state, "detail": ex.detail, "progress": ex.progress, "stage": ex.stage,
                        "index": ex.index, "t": ex.t, "tcp": ex.tcp, "positions": ex.positions,
                        "samples": samples, "progress_count": ex.progress_count, "history": list(ex.history),
                        "command": ex.command})
            waiting = (ex.command_mono is not None and ex.updated_mono < ex.command_mono
                       and time.monotonic() - ex.command_mono > NO_ANSWER_S)
            ask = (ex.state in ("done", "aborted") and (ex.deviation is None or ex.trace is None)
                   and not ex.asked_trace and time.monotonic() - ex.updated_mono > 1.0 and self.session is not None)
            if ask:
                ex.asked_trace = True
        if ask:
            threading.Thread(target=self._ask_trace, args=(run,), name=f"trace-{run}", daemon=True).start()
        out["no_answer"] = bool(waiting)
        gateway = [s for s in (self._watcher.services(self.robot.name) if self._watcher else ()) if "gateway" in s]
        out["gateway"] = gateway
        return out

    def _ask_trace(self, run: str) -> None:
        """The run ended but its Trace or Deviation did not come: ask the gateway, which answers
        ``get .../run/<run>/trace`` with both from its cache."""
        session = self.session
        if session is None:
            return
        try:
            trace, dev = bus.ask_trace(session, self.robot.name, run, timeout=3.0)
            with self.lock:
                ex = self._execution(run)
                if trace is not None:
                    ex.trace = trace
                if dev is not None:
                    ex.deviation = dev
        except Exception:
            log.exception("asking the trace of %s", run)

    # ------------------------------------------------------------------ recordings

    def runs(self) -> dict[str, Any]:
        return {"recordings": str(self.recordings), "runs": api.list_recordings(self.recordings)}

    def open_run(self, robot: str, run: str) -> dict[str, Any]:
        rec = api.read_run(self.recordings, robot, run)
        dec = api.decode_run(rec)
        ex = api.execution_json(rec.statuses, rec.trace, rec.deviation)
        out: dict[str, Any] = {"robot": robot, "run": run, "files": [p.name for p in rec.paths],
                               "problems": rec.problems, "execution": ex, "plan": None, "error": None,
                               "rows": api.rows_from_table(dec.table) if dec.table is not None else None,
                               "settings": dec.settings.to_dict() if dec.settings is not None else None}
        if rec.error is not None:
            segs = api.segments_json(dec.plan) if dec.plan is not None else None
            out["error"] = api.remote_error_json(rec.error, dec.table, segs)
            out["segments"] = segs
        if dec.task is not None and dec.joint is not None and dec.report is not None and robot == self.robot.name:
            plan = api.plan_json(run, dec.task, dec.joint, dec.report, self.robot, plan=dec.plan, table=dec.table,
                                 settings=dec.settings)
            self._keep(Planned(run, dec.task, dec.joint, dec.report, dec.plan, dec.table, dec.settings, plan,
                               source="recording"))
            out["plan"] = plan
        elif dec.task is not None and robot != self.robot.name:
            out["problems"].append(f"recorded for robot {robot}; this console plans for {self.robot.name}")
        return out

    def replay(self, robot: str, run: str, body: dict[str, Any]) -> dict[str, Any]:
        session = self.require_session()
        speed = body.get("speed", 1.0)
        if isinstance(speed, bool) or not isinstance(speed, (int, float)) or speed < 0:
            raise api.ApiError(400, "speed must be a number >= 0 (0: as fast as possible)")
        files = api._run_files(self.recordings, robot, run)
        if not files:
            raise api.ApiError(404, f"no recording of run {run} (robot {robot})")

        replay_id = keys.new_run_id()

        def work() -> None:
            try:
                # BLOCK, not the default DROP: a replay sends big messages back to back
                n = api.replay_run(self.recordings, robot, run,
                                   lambda k, p: session.put(k, p, congestion_control=_BLOCK), speed=float(speed),
                                   replay_id=replay_id)
                log.info("replay %s: replayed %d messages of run %s", replay_id, n, run)
            except Exception:
                log.exception("replay of %s failed", run)
        threading.Thread(target=work, name=f"replay-{run}", daemon=True).start()
        # the replay is watched under its own id (GET /api/plan/<replay>/execution), never as the run
        return {"run": run, "replay": replay_id, "replaying": True, "kinds": list(api.REPLAY_KINDS)}


_PUT: Any
_BLOCK: Any
try:
    import zenoh as _zenoh
    _PUT = _zenoh.SampleKind.PUT
    _BLOCK = _zenoh.CongestionControl.BLOCK
except Exception:  # pragma: no cover  # noqa: BLE001 - any zenoh without these names
    _PUT = _BLOCK = None


def _version() -> str:
    from shared.service import package_version
    return package_version()


# =========================================================================== HTTP

_ROUTES: list[tuple[str, re.Pattern, str, str | None]] = []
#: what a role may reach; None: anyone (the login itself)
_RANK = {None: 0, "viewer": 1, "operator": 2}


def route(method: str, pattern: str, need: str | None = "viewer"):
    """An API route; ``need`` the least role that may call it when the console has a login."""
    def wrap(fn):
        _ROUTES.append((method, re.compile(f"^{pattern}$"), fn.__name__, need))
        return fn
    return wrap


_NAME = r"([^/]+)"
#: route parts that are names (shared.names): checked, by their group name, before the handler
_RUN = r"(?P<run>[^/]+)"
_ROBOT = r"(?P<robot>[^/]+)"


class Handler(BaseHTTPRequestHandler):
    server_version = "deltaplan-console"
    protocol_version = "HTTP/1.1"
    timeout = 60  # s without a byte from the client (a TLS handshake included): the connection is dropped
    console: Console  # set on the subclass made by make_server
    auth: _auth.Auth | None = None  # None: no login (loopback only)
    tls: bool = False
    cookie: str = "deltaplan-console"
    user: _auth.Session | None = None

    # ------------------------------------------------------------------ plumbing

    def log_message(self, format: str, *args: Any) -> None:
        log.debug("%s %s", self.address_string(), format % args)

    def _send(self, status: int, body: bytes, ctype: str, headers: dict[str, str] | None = None) -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("X-Content-Type-Options", "nosniff")
        # no framing (a page elsewhere cannot overlay the buttons) and no Referer to other sites
        self.send_header("X-Frame-Options", "DENY")
        self.send_header("Content-Security-Policy", "frame-ancestors 'none'")
        self.send_header("Referrer-Policy", "same-origin")
        for k, v in (headers or {}).items():
            self.send_header(k, v)
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, status: int, data: Any, headers: dict[str, str] | None = None) -> None:
        self._send(status, api.dumps(data), "application/json; charset=utf-8",
                   {"Cache-Control": "no-store", **(headers or {})})

    # ------------------------------------------------------------------ who is asking

    def _token(self) -> str | None:
        raw = self.headers.get("Cookie")
        if not raw:
            return None
        try:
            jar = SimpleCookie(raw)
        except CookieError:
            return None
        morsel = jar.get(self.cookie)
        return morsel.value if morsel is not None else None

    def _check_request(self, method: str, need: str | None) -> None:
        """Host, origin, session and role of a request (ApiError when refused)."""
        if self.auth is None:
            # no login: the console is on loopback; a page on another site that resolves its own
            # name to 127.0.0.1 (DNS rebinding) sends that name as Host
            host = urlsplit("//" + self.headers.get("Host", "")).hostname
            if host and not _auth.is_loopback(host):
                raise api.ApiError(403, f"the console without a login answers loopback names only, not {host!r}",
                                   kind="forbidden")
            if method not in ("GET", "HEAD"):
                origin = self.headers.get("Origin")
                if origin and urlsplit(origin).netloc != self.headers.get("Host", ""):
                    raise api.ApiError(403, f"requests from {origin} are not accepted", kind="forbidden")
            return
        if method not in ("GET", "HEAD"):
            why = _auth.same_origin(self.headers.get("Origin"), self.headers.get("Referer"),
                                    "https" if self.tls else "http", self.headers.get("Host", ""))
            if why:
                raise api.ApiError(403, why, kind="forbidden")
        self.user = self.auth.session(self._token())
        if need is None:
            return
        if self.user is None:
            raise api.ApiError(401, "log in first", kind="auth", login=True,
                               text="Your session has ended or you have not logged in: log in again.")
        if _RANK[self.user.role] < _RANK[need]:
            raise api.ApiError(403, f"{self.user.user} is a {self.user.role}: only an {need} may do this",
                               kind="forbidden", text=f"You are logged in as a {self.user.role}: only an "
                                                       f"{need} may do this.")

    def _body(self) -> dict[str, Any]:
        ctype = self.headers.get("Content-Type", "").split(";")[0].strip().lower()
        if ctype != "application/json":
            raise api.ApiError(415, "send JSON (Content-Type: application/json)")
        if self.headers.get("Transfer-Encoding"):
            self.close_connection = True
            raise api.ApiError(411, "send the body with a Content-Length (no Transfer-Encoding)")
        try:
            n = int(self.headers.get("Content-Length", "0"))
        except ValueError:
            n = -1
        if n < 0:  # rfile.read(-1) would read until the client closes: unbounded
            self.close_connection = True
            raise api.ApiError(400, "bad Content-Length")
        if n > MAX_BODY:
            self.close_connection = True  # its body is not read: the connection cannot go on
            raise api.ApiError(413, f"request larger than {MAX_BODY // (1024 * 1024)} MiB")
        raw = self.rfile.read(n) if n else b"{}"
        data = api.loads(raw)
        if not isinstance(data, dict):
            raise api.ApiError(400, "the request must be a JSON object")
        return data

    def _dispatch(self, method: str) -> None:
        path = urlsplit(self.path).path
        try:
            for m, rx, name, need in _ROUTES:
                if m == method or (m == "GET" and method == "HEAD"):
                    match = rx.match(path)
                    if match:
                        self._check_request(method, need)
                        for part, value in match.groupdict().items():
                            names.validate_name(value, part)  # '..', '%2e%2e', look-alikes: 400
                        getattr(self, name)(*match.groups())
                        return
            if method in ("GET", "HEAD") and not path.startswith("/api/"):
                self._check_request(method, None)  # the page and its files: the login form is on it
                self._static(path)
                return
            self._check_request(method, "viewer")  # no route: tell the unknown nothing
            raise api.ApiError(404, f"no {method} {path}")
        except api.ApiError as exc:
            retry = exc.body.get("error", {}).pop("retry_after", None)
            if retry is not None:
                exc.body["error"]["retry_after"] = retry
            headers = {"Retry-After": str(retry)} if retry is not None else None
            self._json(exc.status, exc.body, headers)
        except names.InvalidName as exc:
            self._json(400, {"error": {"message": str(exc), "text": str(exc), "kind": exc.code,
                                       "field": exc.field}})
        except DeltaplanError as exc:
            self._json(422, {"error": {"message": str(exc), "text": str(exc), "kind": exc.code}})
        except (BrokenPipeError, ConnectionResetError):
            pass
        except Exception as exc:
            log.exception("%s %s", method, path)
            with contextlib.suppress(Exception):
                self._json(500, {"error": {"message": f"internal error: {type(exc).__name__}: {exc}",
                                           "text": "Something went wrong inside the console; the log has details."}})

    def do_GET(self) -> None:
        self._dispatch("GET")

    def do_HEAD(self) -> None:
        self._dispatch("HEAD")

    def do_POST(self) -> None:
        self._dispatch("POST")

    def do_PUT(self) -> None:
        self._dispatch("PUT")

    def do_DELETE(self) -> None:
        self._dispatch("DELETE")

    # ------------------------------------------------------------------ static files

    def _static(self, path: str) -> None:
        if path in ("/", "/index.html"):
            target = STATIC / "index.html"
        elif path == "/static/plotly.min.js":
            js = plotly_js()
            if js is None:
                raise api.ApiError(404, "plotly.min.js is missing: install the plotly package or vendor the file")
            target = js
        elif path.startswith("/static/"):
            name = path[len("/static/"):]
            if not re.fullmatch(r"[A-Za-z0-9_.-]+", name) or name.startswith("."):
                raise api.ApiError(404, f"no file {path}")
            target = STATIC / name
        elif path == "/favicon.ico":
            self._send(204, b"", "image/x-icon")
            return
        else:
            raise api.ApiError(404, f"no page {path}")
        if not target.is_file():
            raise api.ApiError(404, f"no file {path}")
        ctype = mimetypes.guess_type(target.name)[0] or "application/octet-stream"
        if ctype.startswith("text/") or ctype.endswith("javascript"):
            ctype += "; charset=utf-8"
        cache = "max-age=86400" if target.name == "plotly.min.js" else "no-cache"
        self._send(200, target.read_bytes(), ctype, {"Cache-Control": cache})

    # ------------------------------------------------------------------ API routes

    # ------------------------------------------------------------------ login

    def _cookie(self, value: str, max_age: int) -> str:
        return (f"{self.cookie}={value}; Path=/; HttpOnly; SameSite=Strict; Max-Age={max_age}"
                + ("; Secure" if self.tls else ""))

    def _who(self) -> dict[str, Any]:
        if self.auth is None:
            return {"login": False, "user": None, "role": "operator", "tls": self.tls}
        u = self.user
        return {"login": True, "user": u.user if u else None, "role": u.role if u else None, "tls": self.tls,
                "idle_s": self.auth.idle}

    @route("GET", "/api/session", need=None)
    def get_session(self) -> None:
        self._json(200, self._who())

    @route("POST", "/api/login", need=None)
    def post_login(self) -> None:
        body = self._body()
        if self.auth is None:
            self._json(200, self._who())
            return
        name, password = body.get("user"), body.get("password")
        if not isinstance(name, str) or not isinstance(password, str) or len(password) > 1024:
            raise api.ApiError(400, "send {user, password} as text", kind="auth")
        address = self.client_address[0]
        try:
            s = self.auth.login(address, name.strip(), password)
        except _auth.LoginRefused as exc:
            log.warning("login refused: %r from %s (%s)", name[:64], address, exc.message)
            raise api.ApiError(exc.status, exc.message, kind="auth", login=True,
                               retry_after=max(1, int(exc.retry_after + 0.999)) if exc.status == 429 else None,
                               text="Wrong user name or password." if exc.status == 401 else
                               f"Too many failed logins: wait {max(1, int(exc.retry_after + 0.999))} s.") from None
        if self.user is not None:  # a new login replaces the session this browser had
            self.auth.logout(self.user.token)
        log.info("login: %s (%s) from %s", s.user, s.role, address)
        self.user = s
        self._json(200, self._who(), {"Set-Cookie": self._cookie(s.token, int(self.auth.lifetime))})

    @route("POST", "/api/logout", need=None)
    def post_logout(self) -> None:
        self._body()
        if self.auth is not None and self.user is not None:
            self.auth.logout(self.user.token)
            log.info("logout: %s", self.user.user)
            self.user = None
        self._json(200, self._who(), {"Set-Cookie": self._cookie("", 0)} if self.auth is not None else None)

    # ------------------------------------------------------------------ the app

    @route("GET", "/api/info")
    def get_info(self) -> None:
        self._json(200, self.console.info())

    @route("POST", "/api/points/parse")
    def post_parse(self) -> None:
        body = self._body()
        filename = body.get("filename")
        if not (filename is None or isinstance(filename, str)) or len(filename or "") > 255:
            raise api.ApiError(400, "filename: must be text of at most 255 characters", field="filename")
        try:
            parsed = api.parse_csv_file(body.get("csv"), filename or "points.csv")
        except InputError as exc:
            raise api.ApiError.of(422, api.input_error_json(exc, table_rows=False)) from None
        self._json(200, parsed)

    @route("GET", "/api/examples")
    def get_examples(self) -> None:
        self._json(200, {"examples": api.list_examples()})

    @route("GET", f"/api/examples/{_NAME}")
    def get_example(self, name: str) -> None:
        self._json(200, api.example_json(name))

    @route("POST", "/api/points/csv")
    def post_csv(self) -> None:
        body = self._body()
        rows = api.check_rows(body.get("points"))
        try:
            settings = api.settings_from_json(body.get("settings"))
        except InputError as exc:
            raise api.ApiError.of(422, api.input_error_json(exc, table_rows=False)) from None
        # the limit fields as the file's limits line: the exported file plans as the console does
        self._json(200, {"csv": api.limits_comment(settings) + api.rows_to_csv(rows)})

    @route("POST", "/api/plan", need="operator")
    def post_plan(self) -> None:
        self._json(200, self.console.plan(self._body()))

    @route("GET", f"/api/plan/{_RUN}")
    def get_plan(self, run: str) -> None:
        self._json(200, self.console.planned(run).json)

    @route("GET", f"/api/plan/{_RUN}/files/{_NAME}")
    def get_file(self, run: str, name: str) -> None:
        data = self.console.files(run, name)
        ctype = "application/json" if name.endswith(".json") else "text/csv; charset=utf-8"
        self._send(200, data, ctype, {"Content-Disposition": f'attachment; filename="{run}-{name}"',
                                      "Cache-Control": "no-store"})

    @route("POST", f"/api/plan/{_RUN}/(upload|execute|abort)", need="operator")
    def post_command(self, run: str, what: str) -> None:
        self._body()
        self._json(200, self.console.command(run, what))

    @route("GET", f"/api/plan/{_RUN}/execution")
    def get_execution(self, run: str) -> None:
        self._json(200, self.console.execution(run))

    @route("GET", "/api/runs")
    def get_runs(self) -> None:
        self._json(200, self.console.runs())

    @route("GET", f"/api/runs/{_ROBOT}/{_RUN}")
    def get_run(self, robot: str, run: str) -> None:
        self._json(200, self.console.open_run(robot, run))

    @route("POST", f"/api/runs/{_ROBOT}/{_RUN}/replay", need="operator")
    def post_replay(self, robot: str, run: str) -> None:
        self._json(200, self.console.replay(robot, run, self._body()))


class _Server(ThreadingHTTPServer):
    daemon_threads = True

    def handle_error(self, request, client_address) -> None:
        # a client that goes away or fails the TLS handshake is not the console's problem
        exc = sys.exc_info()[1]
        if isinstance(exc, (ssl.SSLError, ConnectionError, TimeoutError, OSError)):
            log.debug("%s: %s", client_address[0], exc)
        else:
            log.exception("request from %s", client_address[0])


def tls_context(cert: str | Path, key: str | Path) -> ssl.SSLContext:
    """A server TLS context (TLS 1.2 at least) of a PEM certificate (chain) and key, e.g. made by
    ``deltaplan certs --names console``; an :class:`InputError` naming the file when one is bad."""
    for what, path in (("certificate", cert), ("key", key)):
        if not Path(path).is_file():
            raise InputError(f"no TLS {what} file", path=str(path))
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    ctx.minimum_version = ssl.TLSVersion.TLSv1_2
    try:
        ctx.load_cert_chain(str(cert), str(key))
    except (ssl.SSLError, OSError) as exc:
        raise InputError(f"cannot use the TLS certificate and key ({cert}, {key}): "
                         f"{getattr(exc, 'reason', None) or exc} (PEM files, the key matching the certificate)",
                         path=str(cert)) from None
    return ctx


def make_server(console: Console, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, *,
                auth: _auth.Auth | None = None, tls: ssl.SSLContext | None = None) -> ThreadingHTTPServer:
    """The HTTP(S) server of ``console`` (bound, not yet serving).  ``auth`` None: no login (keep
    it on loopback).  ``OSError`` if the port is taken."""
    server = _Server((host, port), Handler, bind_and_activate=True)
    port = server.server_address[1]
    name = f"__Host-deltaplan-console-{port}" if tls is not None else f"deltaplan-console-{port}"
    server.RequestHandlerClass = type("ConsoleHandler", (Handler,), {"console": console, "auth": auth,
                                                                     "tls": tls is not None, "cookie": name})
    if tls is not None:
        # the handshake happens in the request's own thread (a slow client holds up only itself)
        server.socket = tls.wrap_socket(server.socket, server_side=True, do_handshake_on_connect=False)
    return server


def url_of(server: ThreadingHTTPServer) -> str:
    host, port = server.server_address[:2]
    if isinstance(host, bytes):  # (an AF_UNIX address; not one of ours)
        host = host.decode()
    scheme = "https" if isinstance(server.socket, ssl.SSLSocket) else "http"
    return f"{scheme}://{host}:{port}"


def serve(*, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, endpoint: str | None = None,
          robot_file: str | None = None, recordings: str | Path | None = None,
          password_file: str | None = None, require_login: bool = False,
          tls_cert: str | None = None, tls_key: str | None = None,
          ready: Callable[[str], Any] | None = None, stop: threading.Event | bus.StopFlag | None = None) -> int:
    """Run the console until SIGINT / SIGTERM (or ``stop``); prints ``console ready <url>``."""
    from shared.service import watch_parent
    if bool(tls_cert) != bool(tls_key):
        raise InputError("give both --tls-cert and --tls-key, or neither")
    tls = tls_context(tls_cert, tls_key) if tls_cert and tls_key else None
    password_file = _auth.password_file_from(password_file)
    login = _auth.check_config(host, password_file, require_login)
    auth = _auth.Auth.from_file(password_file) if login and password_file else None  # (login: a file)
    robot = load_robot(robot_file)
    if stop is None:
        stop = bus.StopFlag()
    watch_parent(stop)
    console = Console(robot, endpoint=endpoint,
                      recordings=recordings or os.environ.get(ENV_RECORDINGS, "recordings"))
    try:
        server = make_server(console, host, port, auth=auth, tls=tls)
    except OSError as exc:
        raise TransportError(f"cannot serve on {host}:{port}: {exc.strerror or exc} (choose another --port)",
                             endpoint=f"{host}:{port}") from None
    if auth is not None and tls is None and not _auth.is_loopback(host):
        log.warning("warning: the login on %s:%s is plain HTTP: passwords and session cookies cross the network "
                    "unencrypted (give --tls-cert and --tls-key)", host, server.server_address[1])
    if auth is not None:
        roles = sorted({u.role for u in auth.users.values()})
        log.info("login required: %d user(s) (%s) from %s", len(auth.users), ", ".join(roles), password_file)
    console.start()
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.25}, name="console-http",
                              daemon=True)
    thread.start()
    line = f"console ready {url_of(server)}"
    print(line, flush=True)
    if ready is not None:
        ready(line)
    try:
        while not stop.wait(0.5):
            pass
    finally:
        server.shutdown()
        server.server_close()
        console.close()
        log.info("stopped")
    return 0


def build_parser(prog: str = "python -m services.console") -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog, description="deltaplan's web console: plan, check, upload and "
                                                       "run trajectories from a browser")
    add_options(p)
    return p


def add_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--host", default=DEFAULT_HOST, help=f"address to serve on (default {DEFAULT_HOST}; any other "
                                                        "needs --password-file)")
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"HTTP port (default {DEFAULT_PORT})")
    bus.add_endpoint_option(p)
    p.add_argument("--robot", metavar="FILE", default=None,
                   help="robot config (TOML); default: the shipped CIIRC RL5-1450")
    p.add_argument("--recordings", metavar="DIR", default=None,
                   help=f"folder of the recorder's MCAP files (default ${ENV_RECORDINGS} or ./recordings)")
    g = p.add_argument_group("login and HTTPS (docs/security.md)")
    g.add_argument("--password-file", metavar="FILE", default=None,
                   help=f"the console's users as salted hashes (default ${_auth.ENV_PASSWORD_FILE}); when given, "
                        "every request needs a login")
    g.add_argument("--require-login", action="store_true",
                   help="require a login on loopback too (off loopback it always is)")
    g.add_argument("--tls-cert", metavar="PEM", default=None,
                   help="serve HTTPS with this certificate (e.g. deltaplan certs --names console)")
    g.add_argument("--tls-key", metavar="PEM", default=None, help="the certificate's private key")
    g.add_argument("--set-password", action="store_true",
                   help="add a user (or change its password) in --password-file, reading the password from the "
                        "terminal or stdin, and exit")
    g.add_argument("--user", default="operator", help="with --set-password: the user name (default operator)")
    g.add_argument("--role", choices=_auth.ROLES, default=None,
                   help="with --set-password: operator (plan, upload, execute, abort) or viewer (read only); "
                        "default operator, viewer for the user viewer")
    p.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))


def run_from_args(args: argparse.Namespace) -> int:
    from shared.service import setup_logging
    if args.set_password:
        return _auth.set_password(_auth.password_file_from(args.password_file), args.user, args.role)
    setup_logging(NAME, args.log_level)
    return serve(host=args.host, port=args.port, endpoint=args.endpoint, robot_file=args.robot,
                 recordings=args.recordings, password_file=args.password_file, require_login=args.require_login,
                 tls_cert=args.tls_cert, tls_key=args.tls_key)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return run_from_args(args)
    except DeltaplanError as exc:
        print(f"{NAME}: error: {exc}", file=sys.stderr)
        return exc.exit_code


__all__ = ["Console", "make_server", "serve", "main", "plotly_js"]
