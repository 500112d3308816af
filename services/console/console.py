"""The console's operations: what the HTTP routes ask of it (plan, files, commands, the
execution view, recorded runs, replays), on its state (:mod:`.state`) and its bus
(:mod:`.bus_link`).  Every plan goes through the bus (:func:`shared.client.submit_points`),
so its numbers are the services' own."""
from __future__ import annotations

import contextlib
import logging
import threading
import time
from pathlib import Path
from typing import Any

from shared import bus, keys, points
from shared.client import RemoteError, submit_points
from shared.config import RobotConfig
from shared.errors import InputError, TransportError
from shared.messages import Abort, Error, Execute, Upload
from shared.run_state import RunState

from services.console import error_json, json_body, plan_view, points_table, recordings, run_view
from services.console.bus_link import NAME, ConsoleBus
from services.console.state import Execution, Planned, RunCollector, RunViews

log = logging.getLogger("deltaplan.console")

#: seconds after a command without a word from the gateway: the app says it does not answer
NO_ANSWER_S = 4.0


class Console:
    """The console: its state (``views``) and its Zenoh side (``link``).  The bus is reached in
    the background: the app is served at once and tells the operator while the router cannot
    be reached."""

    def __init__(self, robot: RobotConfig, *, endpoint: str | None = None, recordings: str | Path = "recordings",
                 stage_timeout: float = 15.0) -> None:
        self.robot = robot
        self.endpoint = bus.resolve_endpoint(endpoint)
        self.recordings = Path(recordings)
        self.stage_timeout = stage_timeout
        self.views = RunViews()
        self.link = ConsoleBus(robot.name, self.endpoint, self.views)

    # ------------------------------------------------------------------ bus lifecycle

    def start(self) -> None:
        self.link.start()

    def wait_connected(self, timeout: float) -> bool:
        return self.link.wait_connected(timeout)

    def close(self) -> None:
        self.link.close()

    @property
    def session(self) -> Any:
        """The zenoh session while connected, else None."""
        return self.link.session

    # ------------------------------------------------------------------ API

    def info(self) -> dict[str, Any]:
        r = self.robot
        services = self.link.services()
        return {"robot": r.name, "description": r.description, "endpoint": self.endpoint,
                "bus": self.link.session is not None, "bus_error": self.link.bus_error, "services": services,
                "health": self.views.health_of(services),
                "recordings": str(self.recordings),
                "states": run_view.run_states_json(),
                "columns": points.columns(),   # the points table's columns (shared.points)
                "segment_kinds": plan_view.segment_kinds_json(),
                "defaults": {"v_max": r.tcp.velocity, "a_max": r.tcp.acceleration, "j_max": r.tcp.jerk,
                             "cycle": r.cycle,
                             # the robot's axis limits, A1..A5 (a session may set lower ones)
                             "axis_v_max": [a.velocity for a in r.axes],
                             "axis_a_max": [a.acceleration for a in r.axes],
                             "axis_j_max": [a.jerk for a in r.axes]}}

    def plan(self, body: dict[str, Any]) -> dict[str, Any]:
        try:
            settings = points_table.settings_from_json(body.get("settings"))
        except InputError as exc:
            raise json_body.ApiError.of(422, error_json.input_error_json(exc, table_rows=False)) from None
        try:
            table = points_table.table_from_rows(body.get("points"))
        except InputError as exc:
            raise json_body.ApiError.of(422, error_json.input_error_json(exc, table_rows=True)) from None
        try:
            table = table.with_frames(points_table.frames_from_json(body.get("frames")))
        except InputError as exc:
            raise json_body.ApiError.of(422, error_json.input_error_json(exc, table_rows=False)) from None
        error_json.check_robot_limits_json(settings, table, self.robot)     # 422: above the robot's
        session = self.link.require_session()
        run = keys.new_run_id()
        collector = RunCollector()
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
                segs = plan_view.segments_json(plan) if plan is not None else None
                raise json_body.ApiError.of(422, error_json.remote_error_json(err, table, segs),
                                      extra={"segments": segs, "run": run}) from None
            except TransportError as exc:
                raise json_body.ApiError(504, str(exc), kind="transport", stage=exc.context.get("stage"),
                                   text=f"No answer from the {exc.context.get('stage') or 'services'}. Is `deltaplan "
                                        f"up` running?") from None
            seg_msg = collector.wait("segments", 1.0)
        finally:
            with contextlib.suppress(Exception):
                sub.undeclare()
        plan = seg_msg.segment_plan() if seg_msg is not None else None
        out = plan_view.plan_json(run, result.task, result.joint, result.report, self.robot, plan=plan, table=table,
                            settings=settings, latency=result.latency)
        self.views.keep(Planned(run, result.task, result.joint, result.report, plan, table, settings, out))
        return out

    def planned(self, run: str) -> Planned:
        p = self.views.plan(run)
        if p is None:
            raise json_body.ApiError(404, f"no plan {run} in this console (plan again, or open it from Runs)")
        return p

    def files(self, run: str, name: str) -> bytes:
        p = self.planned(run)
        files = plan_view.plan_files(p.task, p.joint, p.report)
        if name == "machine.csv" and not p.report.ok:
            raise json_body.ApiError(404, "no machine.csv: the plan breaks a limit (trajectory.csv and report.json "
                                    "are there for diagnosis)")
        if name not in files:
            raise json_body.ApiError(404, f"no file {name!r}: choose one of {', '.join(files)}")
        return files[name]

    def command(self, run: str, what: str) -> dict[str, Any]:
        self.planned(run)
        self.link.require_session()
        cls = {"upload": Upload, "execute": Execute, "abort": Abort}[what]
        kw: dict[str, Any] = {"reason": "operator pressed Stop in the console"} if what == "abort" else {}
        msg = cls(run=run, robot=self.robot.name, source=NAME, **kw)
        self.views.command_sent(run, what)
        key = self.link.publish(msg)
        log.info("%s: published %s", run, key)
        return {"run": run, "published": key}

    def execution(self, run: str) -> dict[str, Any]:
        views = self.views
        with views.lock:
            ex = views.executions.get(run) or Execution()
            p = views.plans.get(run)
            samples = p.task.samples if p is not None else None
            out = run_view.execution_json([], ex.trace, ex.deviation)
            out.update({"state": ex.state, "detail": ex.detail, "progress": ex.progress, "stage": ex.stage,
                        "index": ex.index, "t": ex.t, "tcp": ex.tcp, "positions": ex.positions,
                        "samples": samples, "progress_count": ex.progress_count, "history": list(ex.history),
                        "command": ex.command, "ring": ex.ring, "streaming": ex.ring is not None})
            waiting = (ex.command_mono is not None and ex.updated_mono < ex.command_mono
                       and time.monotonic() - ex.command_mono > NO_ANSWER_S)
            ask = (ex.state in (RunState.DONE, RunState.ABORTED) and (ex.deviation is None or ex.trace is None)
                   and not ex.asked_trace and time.monotonic() - ex.updated_mono > 1.0
                   and self.link.session is not None)
            if ask:
                ex.asked_trace = True
        if ask:
            threading.Thread(target=self._ask_trace, args=(run,), name=f"trace-{run}", daemon=True).start()
        out["no_answer"] = bool(waiting)
        out["gateway"] = [s for s in self.link.services() if "gateway" in s]
        return out

    def _ask_trace(self, run: str) -> None:
        """The run ended but its Trace or Deviation did not come: ask the gateway, which answers
        ``get .../run/<run>/trace`` with both from its cache."""
        try:
            trace, dev = self.link.ask_trace(run, timeout=3.0)
            with self.views.lock:
                ex = self.views.execution(run)
                if trace is not None:
                    ex.trace = trace
                if dev is not None:
                    ex.deviation = dev
        except Exception:
            log.exception("asking the trace of %s", run)

    # ------------------------------------------------------------------ recordings

    def runs(self) -> dict[str, Any]:
        return {"recordings": str(self.recordings), "runs": recordings.list_recordings(self.recordings)}

    def open_run(self, robot: str, run: str) -> dict[str, Any]:
        rec = recordings.read_run(self.recordings, robot, run)
        dec = recordings.decode_run(rec)
        ex = run_view.execution_json(rec.statuses, rec.trace, rec.deviation, rings=rec.rings)
        out: dict[str, Any] = {"robot": robot, "run": run, "files": [p.name for p in rec.paths],
                               "problems": rec.problems, "execution": ex, "plan": None, "error": None,
                               "rows": points_table.rows_from_table(dec.table) if dec.table is not None else None,
                               "frames": points_table.frames_text(dec.table) if dec.table is not None else "",
                               "settings": dec.settings.to_dict() if dec.settings is not None else None}
        if rec.error is not None:
            segs = plan_view.segments_json(dec.plan) if dec.plan is not None else None
            out["error"] = error_json.remote_error_json(rec.error, dec.table, segs)
            out["segments"] = segs
        if dec.task is not None and dec.joint is not None and dec.report is not None and robot == self.robot.name:
            plan = plan_view.plan_json(run, dec.task, dec.joint, dec.report, self.robot, plan=dec.plan, table=dec.table,
                                 settings=dec.settings)
            self.views.keep(Planned(run, dec.task, dec.joint, dec.report, dec.plan, dec.table, dec.settings, plan,
                               source="recording"))
            out["plan"] = plan
        elif dec.task is not None and robot != self.robot.name:
            out["problems"].append(f"recorded for robot {robot}; this console plans for {self.robot.name}")
        return out

    def replay(self, robot: str, run: str, body: dict[str, Any]) -> dict[str, Any]:
        speed = body.get("speed", 1.0)
        if isinstance(speed, bool) or not isinstance(speed, (int, float)):
            raise json_body.ApiError(400, f"speed: must be a number, not {json_body.json_type(speed)}",
                                     field="speed", kind="input")
        if not speed >= 0 or speed == float("inf"):
            raise json_body.ApiError(422, f"speed: must be >= 0 (0: as fast as possible), not {speed!r}", field="speed",
                               kind="input")
        session = self.link.require_session()
        files = recordings._run_files(self.recordings, robot, run)
        if not files:
            raise json_body.ApiError(404, f"no recording of run {run} (robot {robot})")

        replay_id = keys.new_run_id()
        self.views.replaying(replay_id, run)     # its plan (the cycle of its ring) is the run's

        def work() -> None:
            try:
                # BLOCK, not the default DROP: a replay sends big messages back to back
                n = recordings.replay_run(self.recordings, robot, run,
                                   lambda k, p: self.link.put_blocking(session, k, p), speed=float(speed),
                                   replay_id=replay_id)
                log.info("replay %s: replayed %d messages of run %s", replay_id, n, run)
            except Exception:
                log.exception("replay of %s failed", run)
        threading.Thread(target=work, name=f"replay-{run}", daemon=True).start()
        # the replay is watched under its own id (GET /api/plan/<replay>/execution), never as the run
        return {"run": run, "replay": replay_id, "replaying": True, "kinds": list(recordings.REPLAY_KINDS)}
