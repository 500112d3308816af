"""The simulated PLC as an OPC UA server (asyncua): the DeltaRobot object of
docs/plc-interface.md on top of :class:`services.plc_sim.model.PlcModel`.

Method calls run on the event loop (async callbacks), so they never race the cycle timer.
Every ``tick`` seconds the timer brings the model up to the wall clock and publishes the
variables that changed.

Security: either ``security=None`` -- explicitly insecure, NoSecurity endpoint, anonymous
access (loopback demos) -- or a :class:`ServerSecurity`: only Basic256Sha256 SignAndEncrypt,
only user name + password identity, and only clients whose certificate is in the trust list
(checked at CreateSession, and again at ActivateSession against the secure channel's peer
certificate so a session cannot be activated over an unsecured channel).
"""
from __future__ import annotations

import asyncio
import gc
import hmac
import logging
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar
from urllib.parse import urlparse

import numpy as np
from asyncua import Server, ua
from asyncua.common.callback import CallbackType
from asyncua.common.connection import TransportLimits
from asyncua.common.utils import ServiceError
from asyncua.crypto.permission_rules import User, UserRole
from asyncua.server.user_managers import UserManager
from cryptography import x509

from shared.backoff import BASE_S, CAP_S, Backoff, client_key
from shared.certs import TrustList, certificate_uri, file_format, load_certificate
from shared.plc_interface import (
    DEFAULT_ENDPOINT,
    INTERFACE_VERSION,
    METHODS,
    MOVING,
    NAMESPACE_URI,
    OBJECT_NAME,
    VARIABLES,
    WATCHDOG_TIMEOUT,
    WRITABLE_VARIABLES,
    PlcState,
)

from services.plc_sim import aspace_cache
from services.plc_sim.model import PlcModel, PlcParams, PlcRefused
from services.plc_sim.watchdog import Watchdog

log = logging.getLogger("plc_sim")

SIM_APPLICATION_URI = "urn:deltaplan:plc_sim"
T = TypeVar("T")


async def _without_gc(init: Awaitable[T]) -> T:
    """Await ``init`` (asyncua's ``Server.init``: the OPC UA standard address space, some 6,000
    nodes and 500,000 objects, built on a worker thread) with the cyclic garbage collector off:
    its passes over the growing heap, which holds no garbage yet, were a third of the simulated
    PLC's start-up (1.7-2.0 s of CPU, 1.1 s without).  Process-wide, for that second only."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        return await init
    finally:
        if enabled:
            gc.enable()


@dataclass(frozen=True)
class ServerSecurity:
    """Secure mode of the simulated PLC.

    certificate / private_key: the server's own certificate (DER or PEM) and key (PEM).
    trust: certificate files or directories of the clients allowed to connect.
    username / password: the one account accepted (password compared in constant time).
    backoff: (base, cap) [s] of the wait after wrong passwords from one client address
    (shared.backoff: base * 2^(n-1) after the n-th in a row, at most cap; as the console's login).
    """

    certificate: Path
    private_key: Path
    trust: tuple[Path, ...]
    username: str
    password: str = field(repr=False)
    backoff: tuple[float, float] = (BASE_S, CAP_S)


@dataclass(frozen=True)
class SimConfig:
    """Everything the simulated PLC process needs.

    endpoint: ``opc.tcp://host:port`` to listen on.  params: the PLC model.
    security: ``None`` = insecure (explicit choice).  tick: timer period [s] (5-10 ms).
    max_message_size: largest OPC UA message accepted [bytes] (a real controller's limit).
    watchdog_timeout: the heartbeat timeout [s of wall time] (services/plc_sim/watchdog.py);
    ``None``: no watchdog.
    address_space_cache: the folder of the cache of asyncua's standard address space
    (services/plc_sim/aspace_cache.py); ``None``: built at every start.
    """

    params: PlcParams
    endpoint: str = DEFAULT_ENDPOINT
    security: ServerSecurity | None = None
    tick: float = 0.005
    max_message_size: int = 16 * 1024 * 1024
    watchdog_timeout: float | None = WATCHDOG_TIMEOUT
    address_space_cache: Path | None = None


class _PasswordUsers(UserManager):
    """Accepts one user name / password, and only over a channel secured with a trusted
    client certificate.  Wrong user names or passwords are backed off per client address
    (:class:`shared.backoff.Backoff`): while a client waits, its sessions are refused without
    looking at the password.  ``peer`` is the address of the session being activated (set
    around ``activate_session`` by :func:`_track_peers`; ``None`` when called directly)."""

    def __init__(self, username: str, password: str, trust: TrustList,
                 backoff: tuple[float, float] = (BASE_S, CAP_S)) -> None:
        self._user = username.encode()
        self._password = password.encode()
        self._trust = trust
        self.backoff = Backoff(*backoff)
        self.peer: Any = None

    def get_user(self, iserver: Any, username: str | None = None, password: str | None = None,
                 certificate: Any = None) -> User | None:
        if certificate is None:
            log.warning("refused a session on a channel without a client certificate")
            return None
        try:
            cert = x509.load_der_x509_certificate(bytes(certificate))
        except ValueError:
            return None
        if cert not in self._trust:
            log.warning("refused a session: client certificate not trusted")
            return None
        client = client_key(self.peer) if self.peer is not None else "unknown client"
        wait = self.backoff.begin(client)
        if wait:
            log.warning("refused a session from %s: too many wrong passwords, %.1f s to wait", client, wait)
            return None
        user_ok = hmac.compare_digest((username or "").encode(), self._user)
        pw_ok = hmac.compare_digest((password or "").encode(), self._password)
        wait = self.backoff.end(client, user_ok and pw_ok)
        if not (user_ok and pw_ok):
            log.warning("refused a session from %s: wrong user name or password (%d in a row, next "
                        "try in %.1f s)", client, self.backoff.failures(client), wait)
            return None
        return User(role=UserRole.User, name=username)


def _track_peers(iserver: Any, users: _PasswordUsers) -> None:
    """Tell ``users`` the peer address of each session while it is activated: asyncua hands the
    user manager no session, and activate_session runs to its end on the event loop, so the
    peer set around it is the one of the credentials being checked."""
    create = iserver.create_session

    def create_session(name: Any, *args: Any, **kwargs: Any) -> Any:
        session = create(name, *args, **kwargs)
        activate = session.activate_session

        def activate_session(*a: Any, **kw: Any) -> Any:
            users.peer = name       # the transport's peer name: (host, port)
            try:
                return activate(*a, **kw)
            finally:
                users.peer = None
        session.activate_session = activate_session
        return session
    iserver.create_session = create_session


def _variant_type(name: str) -> ua.VariantType:
    return getattr(ua.VariantType, name)


def _argument(name: str, typ: str, rank: int, desc: str) -> ua.Argument:
    arg = ua.Argument()
    arg.Name = name
    arg.DataType = ua.NodeId(_variant_type(typ).value)  # type: ignore[arg-type]  # asyncua annotates its own int/str subclasses
    arg.ValueRank = rank
    arg.ArrayDimensions = [0] if rank == 1 else []
    arg.Description = ua.LocalizedText(desc)
    return arg


class PlcSimServer:
    """The simulated PLC.  ``async with PlcSimServer(config) as sim: ...`` or start()/stop().

    ``sim.model`` is the :class:`PlcModel` (for tests); ``sim.endpoint`` the URL served.
    ``clock`` is the model's (simulated) time, ``wall`` the real time the watchdog measures
    heartbeats in.  ``sim.watchdog_log`` records each watchdog stop as ``(wall time, gap [s],
    sample)``; ``sim.state_log`` every state change the timer saw as ``(wall time, PlcState)``."""

    def __init__(self, config: SimConfig, *, clock: Callable[[], float] = time.monotonic,
                 wall: Callable[[], float] = time.monotonic) -> None:
        self.config = config
        self._clock = clock
        self._wall = wall
        self.model = PlcModel(config.params, now=clock())
        self.watchdog = Watchdog(config.watchdog_timeout)
        self.watchdog_log: list[tuple[float, float, int]] = []
        self.state_log: list[tuple[float, PlcState]] = []
        self._last_tick = wall()
        self._server: Server | None = None
        self._nodes: dict[str, tuple[ua.NodeId, ua.VariantType]] = {}
        self._published: dict[str, Any] = {}
        self._ticker: asyncio.Task | None = None
        self._users: _PasswordUsers | None = None

    @property
    def endpoint(self) -> str:
        return self.config.endpoint

    async def __aenter__(self) -> PlcSimServer:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.stop()

    # ----------------------------------------------------------------- set-up

    async def start(self) -> None:
        cfg = self.config
        url = urlparse(cfg.endpoint)
        if url.scheme != "opc.tcp" or not url.hostname or not url.port:
            raise ValueError(f"endpoint must look like opc.tcp://host:port, got {cfg.endpoint!r}")
        server = Server()
        server.limits = TransportLimits(max_recv_buffer=65535, max_send_buffer=65535,
                                        max_chunk_count=cfg.max_message_size // 65535 + 1,
                                        max_message_size=cfg.max_message_size)
        how = await _without_gc(aspace_cache.init_server(server, cfg.address_space_cache))
        log.info("standard address space: %s (cache %s)", how, cfg.address_space_cache)
        # No 1 Hz ServerStatus.CurrentTime task: it makes stop() wait up to a second.
        server.disable_clock(True)
        server.set_endpoint(cfg.endpoint)
        server.set_server_name("deltaplan simulated PLC")
        sec = cfg.security
        if sec is None:
            await server.set_application_uri(SIM_APPLICATION_URI)
            server.set_security_policy([ua.SecurityPolicyType.NoSecurity])
            server.set_identity_tokens([ua.AnonymousIdentityToken])
        else:
            cert = load_certificate(sec.certificate)
            await server.set_application_uri(certificate_uri(cert) or SIM_APPLICATION_URI)
            await server.load_certificate(str(sec.certificate), format=file_format(sec.certificate))
            await server.load_private_key(str(sec.private_key), format=file_format(sec.private_key))
            trust = TrustList.from_paths(sec.trust)
            if not len(trust):
                raise ValueError("secure mode needs at least one trusted client certificate")
            server.set_security_policy([ua.SecurityPolicyType.Basic256Sha256_SignAndEncrypt])
            server.set_identity_tokens([ua.UserNameIdentityToken])
            self._users = _PasswordUsers(sec.username, sec.password, trust, sec.backoff)
            server.iserver.set_user_manager(self._users)
            _track_peers(server.iserver, self._users)

            async def validate(cert: x509.Certificate, app: ua.ApplicationDescription) -> None:
                reason = trust.check(cert, app.ApplicationUri)
                if reason:
                    log.warning("refused client: %s", reason)
                    raise ServiceError(ua.StatusCodes.BadCertificateUntrusted)

            server.set_certificate_validator(validate)
        await self.build_address_space(server)
        await server.start()
        self._server = server
        await self._publish(force=True)
        self._ticker = asyncio.create_task(self._tick_loop(), name="plc_sim tick")

    async def build_address_space(self, server: Server) -> None:
        """Add the interface's namespace and the DeltaRobot object (its variables with their
        values now, its methods bound to this PLC) to ``server`` (initialised, not necessarily
        started); services/plc_sim/nodeset.py exports the same to NodeSet2 XML."""
        idx = await server.register_namespace(NAMESPACE_URI)
        obj = await server.nodes.objects.add_object(ua.NodeId(OBJECT_NAME, idx),  # type: ignore[arg-type]  # asyncua annotates its own int/str subclasses
                                                    ua.QualifiedName(OBJECT_NAME, idx))
        for name, (typ, rank, desc) in VARIABLES.items():
            vt = _variant_type(typ)
            value = self._value(name)
            node = await obj.add_variable(ua.NodeId(f"{OBJECT_NAME}.{name}", idx),  # type: ignore[arg-type]  # asyncua annotates its own int/str subclasses
                                          ua.QualifiedName(name, idx), ua.Variant(value, vt))
            await node.write_attribute(ua.AttributeIds.Description,
                                       ua.DataValue(ua.Variant(ua.LocalizedText(desc))))
            if rank == 1:
                await node.write_value_rank(1)
                await node.write_array_dimensions([5])  # type: ignore[arg-type]  # asyncua annotates int, takes the list
            if name in WRITABLE_VARIABLES:
                await node.set_writable()
            self._nodes[name] = (node.nodeid, vt)
        server.subscribe_server_callback(CallbackType.PostWrite, self._on_write)
        handlers: dict[str, Callable[..., Any]] = {
            "BeginUpload": self._begin_upload, "WriteChunk": self._write_chunk,
            "Commit": self._commit, "Start": self._start, "Stop": self._stop,
            "Abort": self._abort, "ReadTrace": self._read_trace,
            "BeginStream": self._begin_stream, "StreamWrite": self._stream_write,
            "EndStream": self._end_stream,
        }
        for name, (inputs, outputs) in METHODS.items():
            method = await obj.add_method(ua.NodeId(f"{OBJECT_NAME}.{name}", idx), ua.QualifiedName(name, idx),  # type: ignore[arg-type]  # asyncua annotates its own int/str subclasses
                                          self._method(name, inputs, handlers[name]),
                                          [_argument(*a) for a in inputs], [_argument(*a) for a in outputs])
            for prop in await method.get_properties():
                # InputArguments / OutputArguments are arrays of Argument (OPC 10000-3 5.6);
                # asyncua leaves their ValueRank at 0 (one or more dimensions)
                await prop.write_value_rank(1)
                await prop.write_array_dimensions([0])  # type: ignore[arg-type]  # asyncua annotates int, takes the list

    async def power_cycle(self, params: PlcParams | None = None) -> None:
        """Restart the PLC logic as after power-up (Idle, empty buffer and trace), optionally
        with new parameters, and publish its variables; the OPC UA server and its sessions
        keep running."""
        self.model = PlcModel(params or self.model.p, now=self._clock())
        if self._users is not None:
            self._users.backoff.clear()  # a power cycle forgets the failed logins
        self.watchdog.disarm()
        await self._publish(force=True)

    # ----------------------------------------------------------------- variables

    def _value(self, name: str) -> Any:
        m, p = self.model, self.model.p
        values = {
            "InterfaceVersion": INTERFACE_VERSION,
            "State": int(m.state),
            "FaultText": m.fault_text,
            "LastError": m.last_error,
            "Cycle": float(p.cycle),
            "SampleCount": m.sample_count,
            "UploadedCount": m.uploaded_count,
            "CurrentIndex": m.current_index,
            "TraceCount": m.trace_count,
            "MaxChunkSamples": p.max_chunk_samples,
            "Capacity": p.capacity,
            "WatchdogTimeout": float(self.config.watchdog_timeout or 0.0),
            "MovesToStart": p.start_tolerance is None,
            "StreamState": int(m.stream_state),
            "StreamCapacity": p.stream_capacity,
            "StreamLowWater": p.low_water,
            "StreamWriteIndex": m.ring.write_index if m.ring is not None else 0,
            "StreamReadIndex": m.current_index if m.ring is not None else 0,
            "StreamEndIndex": (m.ring.end_index or 0) if m.ring is not None else 0,
            "StreamStopTime": float(p.stream_stop_time),
        }
        if name == "Heartbeat":
            return int(self.watchdog.last_value or 0)
        if name in values:
            return values[name]
        arrays = {
            "ActualPositions": m.actual_positions,
            "ActualVelocities": m.actual_velocities,
            "PositionMin": p.limits.position_min,
            "PositionMax": p.limits.position_max,
            "VelocityMax": p.limits.velocity_max,
        }
        return [float(x) for x in np.asarray(arrays[name], dtype=float)]

    async def _publish(self, force: bool = False) -> None:
        if self._server is None:
            return
        for name, (nodeid, vt) in self._nodes.items():
            if name in WRITABLE_VARIABLES and not force:
                continue            # the clients' to write
            value = self._value(name)
            if not force and self._published.get(name) == value:
                continue
            self._published[name] = value
            await self._server.write_attribute_value(nodeid, ua.DataValue(ua.Variant(value, vt)))

    async def _tick_loop(self) -> None:
        while True:
            await asyncio.sleep(self.config.tick)
            try:
                self.tick()
                await self._publish()
            except Exception:  # pragma: no cover - keep the PLC alive, but say so
                log.exception("plc_sim tick failed")

    def tick(self) -> None:
        """One timer step: bring the model up to the clock, then the watchdog.

        A tick that comes late by more than half the timeout (this Python process was not
        scheduled: a real PLC's cycle never is late) does not judge the heartbeat: writes that
        arrived meanwhile wait unread in the socket, and the next, punctual tick sees them."""
        w = self._wall()
        late = w - self._last_tick > max(0.5 * (self.config.watchdog_timeout or 0.0), 4 * self.config.tick)
        self._last_tick = w
        m = self.model
        m.advance(self._clock())
        if m.state not in MOVING:
            self.watchdog.disarm()
        elif not late and "heartbeat-watchdog" not in m.p.breaks:
            gap = self.watchdog.expired(w)
            if gap is not None:
                self.watchdog.disarm()
                timeout = self.config.watchdog_timeout or 0.0  # set: the watchdog expired
                reason = (f"watchdog: no heartbeat for {gap * 1000:.0f} ms (timeout "
                          f"{timeout * 1000:.0f} ms)")
                if m.watchdog_stop(self._clock(), reason):
                    self.watchdog_log.append((w, gap, m.current_index))
                    log.warning("%s at sample %d: stopping", reason, m.current_index)
        if not self.state_log or self.state_log[-1][1] != m.state:
            self.state_log.append((w, m.state))

    async def _on_write(self, event: Any, _dispatcher: Any) -> None:
        """PostWrite of any client: a Heartbeat value feeds the watchdog."""
        hb = self._nodes.get("Heartbeat")
        if hb is None:
            return
        results = list(event.response_params or [])
        for i, item in enumerate(getattr(event.request_params, "NodesToWrite", []) or []):
            if item.NodeId != hb[0] or item.AttributeId != ua.AttributeIds.Value:
                continue
            if i < len(results) and not results[i].is_good():
                continue
            value = getattr(getattr(item.Value, "Value", None), "Value", None)
            if isinstance(value, bool) or not isinstance(value, int):
                self.model.last_error = f"Heartbeat: {value!r:.40} is not an unsigned integer"
                continue
            self.watchdog.beat(value, self._wall(), self.model.state in MOVING)

    # ----------------------------------------------------------------- methods

    def _method(self, name: str, inputs: tuple, handler: Callable[..., Any]):
        kinds = [(arg[0], arg[1], arg[2]) for arg in inputs]

        async def callback(parent: ua.NodeId, *args: ua.Variant) -> Any:
            if len(args) != len(kinds):
                return ua.StatusCode(ua.StatusCodes.BadArgumentsMissing if len(args) < len(kinds)  # type: ignore[arg-type]  # asyncua annotates its own int/str subclasses
                                     else ua.StatusCodes.BadTooManyArguments)
            values = []
            for (arg_name, typ, rank), var in zip(kinds, args):
                value = var.Value
                if rank == 1:
                    if value is None:
                        value = []
                    if not isinstance(value, (list, tuple)):
                        return self._bad_argument(name, f"{arg_name} must be an array")
                elif typ == "UInt32":
                    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                        return self._bad_argument(name, f"{arg_name} must be an unsigned integer")
                elif typ == "Double":
                    if isinstance(value, bool) or not isinstance(value, (int, float)):
                        return self._bad_argument(name, f"{arg_name} must be a number")
                    value = float(value)
                values.append(value)
            try:
                result = handler(*values)
            except PlcRefused as exc:
                log.info("%s", exc.message)
                await self._publish()
                return ua.StatusCode(getattr(ua.StatusCodes, exc.status))
            await self._publish()
            return result if result is not None else []

        callback.__name__ = f"method_{name}"
        return callback

    def _bad_argument(self, method: str, message: str) -> ua.StatusCode:
        self.model.last_error = f"{method}: {message}"
        return ua.StatusCode(ua.StatusCodes.BadInvalidArgument)  # type: ignore[arg-type]  # asyncua annotates its own int/str subclasses

    def _begin_upload(self, sample_count: int, cycle: float) -> None:
        self.model.begin_upload(sample_count, cycle, self._clock())

    def _write_chunk(self, offset: int, positions: list, velocities: list) -> None:
        self.model.write_chunk(offset, positions, velocities, self._clock())

    def _commit(self, crc: int) -> None:
        self.model.commit(crc, self._clock())

    def _begin_stream(self, cycle: float) -> None:
        self.model.begin_stream(cycle, self._clock())

    def _stream_write(self, index: int, positions: list, velocities: list, crc: int) -> None:
        self.model.stream_write(index, positions, velocities, crc, self._clock())

    def _end_stream(self, final_count: int) -> None:
        self.model.end_stream(final_count, self._clock())

    def _start(self) -> None:
        self.model.start(self._clock())
        self.watchdog.arm(self._wall())
        self.state_log.append((self._wall(), self.model.state))

    def _stop(self) -> None:
        self.model.stop(self._clock())

    def _abort(self) -> None:
        self.model.abort(self._clock())

    def _read_trace(self, offset: int, count: int) -> list[ua.Variant]:
        self.model.advance(self._clock())
        p, v = self.model.read_trace(offset, count)
        return [ua.Variant(p.ravel().tolist(), ua.VariantType.Double),
                ua.Variant(v.ravel().tolist(), ua.VariantType.Double)]

    # ----------------------------------------------------------------- shutdown

    async def stop(self) -> None:
        if self._ticker is not None:
            self._ticker.cancel()
            try:
                await self._ticker
            except asyncio.CancelledError:
                pass
            self._ticker = None
        if self._server is not None:
            server, self._server = self._server, None
            await server.stop()

    async def run_until(self, stop: asyncio.Event) -> None:
        """Serve until ``stop`` is set, then shut down cleanly."""
        try:
            await stop.wait()
        finally:
            await self.stop()

    @property
    def state(self) -> PlcState:
        return self.model.state
