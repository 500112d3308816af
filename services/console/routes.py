"""The console's API routes: one method per route on :class:`ConsoleHandler`, registered with
:func:`~services.console.handler.route` (method, path pattern, the least role that may call
it).  Each answers JSON from :class:`~services.console.console.Console`; refusals are raised
(:class:`~services.console.json_body.ApiError`, :class:`~shared.errors.DeltaplanError`) and turned
into their status code by the handler."""
from __future__ import annotations

import logging
from typing import Any, ClassVar

from shared.errors import InputError

from services.console import auth as _auth
from services.console import error_json, json_body, live, points_table, robot_view
from services.console.handler import Handler, route

log = logging.getLogger("deltaplan.console")


class ConsoleHandler(Handler):
    """The routes (``make_server`` makes a subclass carrying the console, auth, cookie and the
    event streams open)."""

    streams: ClassVar[live.Streams] = live.Streams()   # make_server gives each server its own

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
            raise json_body.ApiError(400, "send {user, password} as text", kind="auth")
        address = self.client_address[0]
        try:
            s = self.auth.login(address, name.strip(), password)
        except _auth.LoginRefused as exc:
            log.warning("login refused: %r from %s (%s)", name[:64], address, exc.message)
            raise json_body.ApiError(exc.status, exc.message, kind="auth", login=True,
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
            raise json_body.ApiError(400, "filename: must be text of at most 255 characters", field="filename")
        try:
            parsed = points_table.parse_csv_file(body.get("csv"), filename or "points.csv")
        except InputError as exc:
            raise json_body.ApiError.of(422, error_json.input_error_json(exc, table_rows=False)) from None
        self._json(200, parsed)

    @route("GET", "/api/examples")
    def get_examples(self) -> None:
        self._json(200, {"examples": points_table.list_examples()})

    @route("GET", "/api/examples/{name}")
    def get_example(self, name: str) -> None:
        self._json(200, points_table.example_json(name))

    @route("POST", "/api/points/csv")
    def post_csv(self) -> None:
        body = self._body()
        rows = points_table.check_rows(body.get("points"))
        try:
            settings = points_table.settings_from_json(body.get("settings"))
        except InputError as exc:
            raise json_body.ApiError.of(422, error_json.input_error_json(exc, table_rows=False)) from None
        try:
            frames = points_table.frames_from_json(body.get("frames"))
        except InputError as exc:
            raise json_body.ApiError.of(422, error_json.input_error_json(exc, table_rows=False)) from None
        # the limit fields as the file's limits line, the frames as its frame lines: the exported
        # file plans as the console does
        self._json(200, {"csv": points_table.limits_comment(settings) + points_table.frames_comment(frames)
                         + points_table.rows_to_csv(rows)})

    @route("POST", "/api/plan", need="operator")
    def post_plan(self) -> None:
        self._json(200, self.console.plan(self._body()))

    @route("GET", "/api/plan/{run}")
    def get_plan(self, run: str) -> None:
        self._json(200, self.console.planned(run).json)

    @route("GET", "/api/plan/{run}/files/{name}")
    def get_file(self, run: str, name: str) -> None:
        data = self.console.files(run, name)
        ctype = "application/json" if name.endswith(".json") else "text/csv; charset=utf-8"
        self._send(200, data, ctype, {"Content-Disposition": f'attachment; filename="{run}-{name}"',
                                      "Cache-Control": "no-store"})

    @route("POST", "/api/plan/{run}/{what:command}", need="operator")
    def post_command(self, run: str, what: str) -> None:
        self._body()
        self._json(200, self.console.command(run, what))

    @route("GET", "/api/plan/{run}/execution")
    def get_execution(self, run: str) -> None:
        self._json(200, self.console.execution(run))

    @route("GET", "/api/plan/{run}/events")
    def get_events(self, run: str) -> None:
        """The execution of ``run`` pushed as server-sent events (:mod:`.live`) while the page
        watches; the session is checked again each second (a logout ends the stream).  At most
        :data:`~.live.MAX_STREAMS_PER_SESSION` of a session, :data:`~.live.MAX_STREAMS` in all
        (429)."""
        if self.command == "HEAD":
            self._send(200, b"", "text/event-stream", {"Cache-Control": "no-store"})
            return
        token, auth = self._token(), self.auth
        alive = (lambda: True) if auth is None else (lambda: auth.session(token) is not None)
        self._send(200, live.event_stream(self.console, run, alive, self.streams,
                                          token if auth is not None else None))

    @route("GET", "/api/runs")
    def get_runs(self) -> None:
        self._json(200, self.console.runs())

    @route("GET", "/api/runs/{robot}/{run}")
    def get_run(self, robot: str, run: str) -> None:
        self._json(200, self.console.open_run(robot, run))

    @route("POST", "/api/runs/{robot}/{run}/replay", need="operator")
    def post_replay(self, robot: str, run: str) -> None:
        self._json(200, self.console.replay(robot, run, self._body()))

    # ------------------------------------------------------------------ the robot model

    @route("GET", "/api/robot")
    def get_robot(self) -> None:
        tool = self.request.query_params.get("tool") or None      # a plan's tool (robot_poses.tool)
        self._json(200, robot_view.model_json(robot_view.with_tool(self.console.robot, tool)))

    @route("POST", "/api/robot/poses")
    def post_robot_poses(self) -> None:
        q = robot_view.joints_from_json(self._body().get("q"))
        self._json(200, robot_view.poses_json(q, self.console.robot))
