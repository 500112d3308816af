"""OPC UA client of the robot's PLC (asyncio, asyncua): chunked, checksummed, atomic upload;
start / stop / abort; status; trace.  The interface is docs/plc-interface.md.

    async with PlcClient(ClientConfig(endpoint, security=ClientSecurity.from_dir("certs"))) as plc:
        report = await plc.upload(positions, velocities, cycle=0.001, progress=print)
        await plc.start()
        await plc.wait_for_state(PlcState.Done, timeout=30)
        trace_p, trace_v = await plc.read_trace()

Arrays are (N, 5) float64 in machine units, sample-major.  Errors are typed and one line:

- :class:`PlcRefusedError` -- the PLC answered and said no (``PLC refused Commit: <text>``);
  never retried.
- :class:`PlcAccessDenied` -- security refused the connection (password, certificate, policy);
  never retried.
- :class:`shared.errors.TransportError` -- the PLC did not answer; raised after the bounded
  reconnect attempts of :class:`RetryPolicy`, naming the endpoint.

A dropped connection during :meth:`PlcClient.upload` restarts the whole upload from
BeginUpload on a new connection (the PLC never commits a partial buffer).  Idempotent calls
(reads, Stop, Abort) are retried the same way; Start is not (a lost reply would otherwise
start twice).
"""
from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Awaitable, Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from asyncua import Client, ua
from asyncua.common.utils import ServiceError
from asyncua.crypto import security_policies, uacrypto
from cryptography import x509

from shared.certs import TrustList, certificate_uri, file_format, load_certificate
from shared.errors import DeltaplanError, InputError, TransportError
from shared.plc_interface import (
    AXIS_COUNT,
    DEFAULT_CHUNK_SAMPLES,
    DEFAULT_ENDPOINT,
    DEFAULT_USERNAME,
    INTERFACE_VERSION,
    OBJECT_NAME,
    STREAM_METHODS,
    STREAM_VARIABLES,
    MachineLimits,
    NodeMap,
    PlcState,
    StreamState,
    crc32_of,
    resolve_password,
)
from shared.run_state import ErrorCode

from services.plc_gateway.upload import (
    UploadPlan,
    as_wire_arrays,
    chunk_samples_for_message,
    iter_chunks,
    plan_upload,
    unflatten,
)

log = logging.getLogger("plc_gateway.client")
T = TypeVar("T")

ProgressCallback = Callable[[int, int], Any]

_SECURITY_CODES = frozenset(getattr(ua.StatusCodes, n) for n in (
    "BadUserAccessDenied", "BadIdentityTokenRejected", "BadIdentityTokenInvalid",
    "BadCertificateUntrusted", "BadCertificateInvalid", "BadCertificateUriInvalid",
    "BadCertificateTimeInvalid", "BadCertificateUseNotAllowed", "BadCertificateRevoked",
    "BadSecurityChecksFailed", "BadSecurityPolicyRejected", "BadSecurityModeRejected",
    "BadNoValidCertificates", "BadCertificateHostNameInvalid", "BadApplicationSignatureInvalid",
) if hasattr(ua.StatusCodes, n))

_TRANSPORT_CODES = frozenset(getattr(ua.StatusCodes, n) for n in (
    "BadConnectionClosed", "BadSecureChannelClosed", "BadSecureChannelIdInvalid",
    "BadSessionClosed", "BadSessionIdInvalid", "BadSessionNotActivated", "BadTimeout",
    "BadServerHalted", "BadCommunicationError", "BadNotConnected", "BadShutdown",
    "BadServerNotConnected", "BadTooManySessions", "BadConnectionRejected", "BadRequestTimeout",
    "BadTcpInternalError", "BadDisconnect",
) if hasattr(ua.StatusCodes, n))



#: what a PLC without a (writable) Heartbeat answers to its write: an interface 1.0 PLC
_NO_HEARTBEAT = frozenset(getattr(ua.StatusCodes, n) for n in (
    "BadNodeIdUnknown", "BadUserAccessDenied", "BadNotWritable", "BadAttributeIdInvalid")
    if hasattr(ua.StatusCodes, n))


# --------------------------------------------------------------------------- errors

class PlcError(DeltaplanError):
    """Base of the PLC client's own errors (exit code 4, like the transport errors)."""

    exit_code = 4
    code = ErrorCode.PLC


class PlcRefusedError(PlcError):
    """The PLC refused a method call.  ``method``, ``status`` (OPC UA code name) and ``text``
    (the PLC's LastError / FaultText) say what and why."""

    code = ErrorCode.PLC_REFUSED

    def __init__(self, method: str, text: str, status: str = "", endpoint: str = "") -> None:
        super().__init__(f"PLC refused {method}: {text}", method=method, status=status,
                         endpoint=endpoint)
        self.method, self.text, self.status, self.endpoint = method, text, status, endpoint


class PlcAccessDenied(TransportError):
    """Security refused the connection: wrong user name or password, anonymous access, an
    untrusted certificate on either side, or no endpoint with the configured security."""

    code = ErrorCode.PLC_ACCESS_DENIED


class _Retryable(Exception):
    """Internal: a transport failure worth reconnecting for."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


# --------------------------------------------------------------------------- configuration

@dataclass(frozen=True)
class ClientSecurity:
    """Basic256Sha256 SignAndEncrypt with user name and password.

    certificate / private_key: this client's certificate (DER or PEM) and key (PEM).
    trust: certificate files or directories of the PLC servers this client accepts.
    username / password: the PLC account (take the password from a file or the environment,
    :func:`shared.plc_interface.resolve_password`, never from the command line).
    """

    certificate: Path
    private_key: Path
    trust: tuple[Path, ...]
    username: str = DEFAULT_USERNAME
    password: str = field(default="", repr=False)

    @classmethod
    def from_dir(cls, certs_dir: str | Path, *, name: str = "gateway", server: str = "server",
                 username: str = DEFAULT_USERNAME, password: str | None = None,
                 password_file: str | Path | None = None) -> ClientSecurity:
        """The layout of ``deltaplan certs``: ``<dir>/<name>.der|.key``, trusting
        ``<dir>/<server>.der``; password from ``password``, else ``password_file``, else
        ``$DELTAPLAN_PLC_PASSWORD``."""
        d = Path(certs_dir)
        pw = password if password is not None else resolve_password(password_file)
        if not pw:
            raise InputError("no PLC password: set $DELTAPLAN_PLC_PASSWORD or give a password file")
        return cls(d / f"{name}.der", d / f"{name}.key", (d / f"{server}.der",), username, pw)


@dataclass(frozen=True)
class RetryPolicy:
    """Reconnect with exponential back-off: ``attempts`` tries in all (1 = no retry), the
    first retry after ``initial_delay`` s, each next one ``factor`` times later, at most
    ``max_delay`` s apart.  ``startup_grace`` [s]: until the client first connected, and for
    this long after its first attempt, a retry is expected (the PLC, or its simulator started
    beside the gateway, is starting): logged at info as "waiting for the PLC at ...", not as a
    failure; the attempts and delays are the same."""

    attempts: int = 5
    initial_delay: float = 0.2
    max_delay: float = 5.0
    factor: float = 2.0
    startup_grace: float = 10.0

    def delays(self) -> Iterable[float]:
        d = self.initial_delay
        for _ in range(max(self.attempts - 1, 0)):
            yield d
            d = min(d * self.factor, self.max_delay)


@dataclass(frozen=True)
class ClientConfig:
    """endpoint: ``opc.tcp://host:port``.  security: ``None`` = unencrypted, anonymous (must be
    chosen explicitly; the PLC must offer it).  node_map: where the interface lives on the
    server.  chunk_samples: samples per WriteChunk / ReadTrace (reduced automatically to the
    PLC's MaxChunkSamples and to the negotiated message size).  timeout: per request [s]."""

    endpoint: str = DEFAULT_ENDPOINT
    security: ClientSecurity | None = None
    node_map: NodeMap = field(default_factory=NodeMap)
    chunk_samples: int = DEFAULT_CHUNK_SAMPLES
    timeout: float = 5.0
    retry: RetryPolicy = field(default_factory=RetryPolicy)
    application_name: str = "deltaplan gateway"


@dataclass(frozen=True)
class UploadReport:
    """What an upload took: samples, chunks, payload bytes, wall time [s], connection
    attempts, the CRC-32 committed and the chunk size used [samples]."""

    samples: int
    chunks: int
    payload_bytes: int
    seconds: float
    attempts: int
    crc32: int
    chunk_samples: int

    @property
    def mb_per_s(self) -> float:
        return self.payload_bytes / 1e6 / self.seconds if self.seconds > 0 else float("inf")


@dataclass(frozen=True)
class PlcStatus:
    """One consistent read of the PLC's status variables."""

    state: PlcState
    current_index: int
    sample_count: int
    uploaded_count: int | None
    trace_count: int | None
    fault_text: str
    actual_positions: np.ndarray
    actual_velocities: np.ndarray


@dataclass(frozen=True)
class StreamLimits:
    """What a streaming PLC offers: ring ``capacity`` and ``low_water`` mark [samples], the
    feed hold's ``stop_time`` [s]."""

    capacity: int
    low_water: int
    stop_time: float


@dataclass(frozen=True)
class StreamStatus:
    """One consistent read of a stream: the PLC's state, the stream's, its indices (write:
    samples written; read: the sample commanded; end: the final count, 0 = not ended), the
    fault text and the actual positions (5,)."""

    state: PlcState
    stream_state: StreamState
    write_index: int
    read_index: int
    end_index: int
    fault_text: str
    actual_positions: np.ndarray

    @property
    def ahead(self) -> int:
        """Samples buffered after the commanded one."""
        return self.write_index - 1 - self.read_index


# --------------------------------------------------------------------------- the client

class PlcClient:
    """Client of one PLC.  Use as ``async with PlcClient(config) as plc`` or call
    :meth:`connect` / :meth:`disconnect`.  Not safe for concurrent use from several tasks."""

    def __init__(self, config: ClientConfig | str = DEFAULT_ENDPOINT) -> None:
        self.config = ClientConfig(endpoint=config) if isinstance(config, str) else config
        self._client: Client | None = None
        self._ids: dict[str, ua.NodeId | None] = {}
        self._object: ua.NodeId | None = None
        self._chunk = self.config.chunk_samples
        self._trust: TrustList | None = None
        self._attempt = 0
        self._ever_connected = False          # the startup grace ends with the first connection
        self._first_try: float | None = None  # monotonic time of the first attempt [s]
        # Connections opened so far (a reconnect increments it) and the server's
        # ServerStatus.StartTime read at the last one (None: not offered): a caller that sees
        # ``connections`` change knows the link was lost in between, and a changed
        # ``server_started`` says the PLC itself restarted (its state and buffers are new).
        self.connections = 0
        self.server_started: Any = None
        if self.config.chunk_samples < 1:
            raise InputError(f"chunk size must be at least 1 sample, got {self.config.chunk_samples}")

    @property
    def endpoint(self) -> str:
        return self.config.endpoint

    @property
    def connected(self) -> bool:
        return self._client is not None

    @property
    def chunk_samples(self) -> int:
        """Chunk size in use [samples] (after the limits learnt at connect)."""
        return self._chunk

    async def __aenter__(self) -> PlcClient:
        await self.connect()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.disconnect()

    # ----------------------------------------------------------------- connection

    async def connect(self) -> None:
        """Connect (with the retry policy); raises TransportError / PlcAccessDenied."""
        await self._with_retry("connect", lambda: asyncio.sleep(0))

    async def disconnect(self) -> None:
        """Close the session and the connection (quietly if the link is already gone)."""
        client, self._client = self._client, None
        if client is None:
            return
        for step in (client.close_session, client.close_secure_channel):
            try:
                await asyncio.wait_for(step(), timeout=min(self.config.timeout, 2.0))
            except Exception:  # noqa: BLE001 - a dead link cannot be closed politely
                pass
        client.disconnect_socket()

    async def _open(self) -> None:
        cfg = self.config
        client = Client(cfg.endpoint, timeout=cfg.timeout)
        client.name = client.description = cfg.application_name
        client.session_timeout = 60_000  # ms: a dead gateway's session expires after a minute
        sec = cfg.security
        if sec is not None:
            await self._configure_security(client, sec)
        else:
            client.application_uri = "urn:deltaplan:gateway"
        try:
            await client.connect()
        except BaseException:
            client.disconnect_socket()
            raise
        self._client = client
        try:
            await self._resolve_nodes(client)
        except BaseException:
            await self.disconnect()
            raise
        self.server_started = await self._start_time(client)
        self.connections += 1

    async def _start_time(self, client: Client) -> Any:
        """The server's ServerStatus.StartTime (mandatory in OPC UA), or None."""
        try:
            node = client.get_node(ua.NodeId(ua.ObjectIds.Server_ServerStatus_StartTime, 0))  # type: ignore[arg-type]  # asyncua annotates its own int/str subclasses
            return await asyncio.wait_for(node.read_value(), timeout=self.config.timeout)
        except asyncio.CancelledError:
            raise
        except Exception:  # noqa: BLE001 - optional: the restart check falls back on the state
            return None

    async def _configure_security(self, client: Client, sec: ClientSecurity) -> None:
        own = load_certificate(sec.certificate)
        uri = certificate_uri(own)
        if not uri:
            raise InputError("certificate has no application URI in subjectAltName",
                             path=str(sec.certificate))
        client.application_uri = uri
        if self._trust is None:
            self._trust = TrustList.from_paths(sec.trust)
        trust = self._trust
        if not len(trust):
            raise InputError("no trusted PLC certificate given")
        # Discover the server's certificate over an unsecured channel (GetEndpoints only) and
        # check it against our trust list before sending anything secret.
        probe = Client(self.config.endpoint, timeout=self.config.timeout)
        endpoints = await probe.connect_and_get_server_endpoints()
        policy = security_policies.SecurityPolicyBasic256Sha256
        mode = ua.MessageSecurityMode.SignAndEncrypt
        ep = next((e for e in endpoints if e.SecurityPolicyUri == policy.URI
                   and e.SecurityMode == mode), None)
        if ep is None:
            offered = ", ".join(sorted({f"{e.SecurityPolicyUri.rsplit('#', 1)[-1]}/"
                                        f"{e.SecurityMode.name}" for e in endpoints}))
            raise PlcAccessDenied(f"PLC {self.endpoint} offers no Basic256Sha256 SignAndEncrypt "
                                  f"endpoint (offers: {offered})", endpoint=self.endpoint)
        server_der = bytes(ep.ServerCertificate or b"")
        try:
            server_cert = x509.load_der_x509_certificate(server_der)
        except ValueError:
            raise PlcAccessDenied(f"PLC {self.endpoint} sent no valid certificate",
                                  endpoint=self.endpoint) from None
        reason = trust.check(server_cert, ep.Server.ApplicationUri)
        if reason:
            raise PlcAccessDenied(f"PLC {self.endpoint} is not trusted: {reason}",
                                  endpoint=self.endpoint)

        async def validate(cert: x509.Certificate, app: ua.ApplicationDescription) -> None:
            if trust.check(cert, app.ApplicationUri):
                raise ServiceError(ua.StatusCodes.BadCertificateUntrusted)

        client.certificate_validator = validate
        client.set_user(sec.username)
        client.set_password(sec.password)
        await client.set_security(
            policy,
            certificate=uacrypto.CertProperties(str(sec.certificate), file_format(sec.certificate)),
            private_key=uacrypto.CertProperties(str(sec.private_key), file_format(sec.private_key)),
            server_certificate=uacrypto.CertProperties(server_der, "der"), mode=mode)

    async def _resolve_nodes(self, client: Client) -> None:
        nm = self.config.node_map
        namespaces = await client.get_namespace_array()

        def resolve(name: str) -> ua.NodeId | None:
            text = nm.node_id(name)
            if not text:
                return None
            node = ua.NodeId.from_string(text)
            uri = getattr(node, "NamespaceUri", None)
            if uri:
                if uri not in namespaces:
                    raise PlcError(f"PLC {self.endpoint} has no namespace {uri!r} (for {name}); "
                                   f"is it a deltaplan PLC, or does it need a node map?",
                                   endpoint=self.endpoint)
                return ua.NodeId(Identifier=node.Identifier, NamespaceIndex=namespaces.index(uri),  # type: ignore[arg-type]  # asyncua annotates its own int/str subclasses
                                 NodeIdType=node.NodeIdType)
            return ua.NodeId(Identifier=node.Identifier, NamespaceIndex=node.NamespaceIndex,
                             NodeIdType=node.NodeIdType)

        self._object = resolve(OBJECT_NAME)
        self._ids = {name: resolve(name) for name in nm.nodes if name != OBJECT_NAME}
        version, max_chunk = await self._read_optional(["InterfaceVersion", "MaxChunkSamples"])
        if version is not None and str(version).split(".")[0] != INTERFACE_VERSION.split(".")[0]:
            raise PlcError(f"PLC {self.endpoint} implements interface {version}, this client "
                           f"{INTERFACE_VERSION}", endpoint=self.endpoint)
        chunk = self.config.chunk_samples
        if isinstance(max_chunk, int) and max_chunk > 0:
            chunk = min(chunk, max_chunk)
        limits = getattr(getattr(getattr(client.uaclient, "protocol", None), "_connection", None),
                         "_limits", None)
        max_msg = int(getattr(limits, "max_message_size", 0) or 0)
        self._chunk = max(1, min(chunk, chunk_samples_for_message(max_msg)))

    # ----------------------------------------------------------------- retry machinery

    def _classify(self, exc: BaseException) -> BaseException:
        """Map a low-level exception to ours: a _Retryable, or an error to raise as is."""
        if isinstance(exc, (DeltaplanError, _Retryable)):
            return exc
        if isinstance(exc, ua.UaStatusCodeError):
            code = getattr(exc, "code", None)
            name = ua.StatusCode(code).name if code is not None else type(exc).__name__
            if code in _SECURITY_CODES:
                hint = {
                    "BadUserAccessDenied": "wrong user name or password, or this client's "
                                           "certificate is not trusted by the PLC",
                    "BadIdentityTokenRejected": "the PLC does not accept this kind of login "
                                                "(anonymous?)",
                    "BadCertificateUntrusted": "a certificate is not in the peer's trust list",
                }.get(name, "security check failed")
                return PlcAccessDenied(f"PLC {self.endpoint} denied access: {name} ({hint})",
                                       endpoint=self.endpoint, status=name)
            if code in _TRANSPORT_CODES:
                return _Retryable(name)
            return PlcError(f"PLC {self.endpoint}: {name}", endpoint=self.endpoint, status=name)
        if isinstance(exc, (ConnectionError, OSError, asyncio.TimeoutError, TimeoutError,
                            EOFError)):
            return _Retryable(f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__)
        if isinstance(exc, ua.UaError):
            text = str(exc)
            if "No matching endpoints" in text or "certificate mismatch" in text.lower():
                return PlcAccessDenied(f"PLC {self.endpoint}: {text}", endpoint=self.endpoint)
            return _Retryable(f"{type(exc).__name__}: {text}")
        return exc

    async def _with_retry(self, what: str, op: Callable[[], Awaitable[T]], *,
                          retry: bool = True) -> T:
        """Run ``op`` on a live connection; on a transport failure reconnect with back-off and
        run it again from the start, up to the retry policy's attempts."""
        delays = iter(self.config.retry.delays() if retry else ())
        attempt = 0
        while True:
            attempt += 1
            self._first_try = time.monotonic() if self._first_try is None else self._first_try
            try:
                if self._client is None:
                    await self._open()
                self._attempt = attempt
                self._ever_connected = True
                return await op()
            except asyncio.CancelledError:
                raise
            except BaseException as raw:
                exc = self._classify(raw)
                if not isinstance(exc, _Retryable):
                    if isinstance(exc, PlcAccessDenied):
                        await self.disconnect()
                    if exc is raw:
                        raise
                    raise exc from None
                await self.disconnect()
                delay = next(delays, None)
                if delay is None:
                    tries = f"after {attempt} attempt{'s' if attempt > 1 else ''}"
                    raise TransportError(f"PLC {self.endpoint} did not answer ({what}: "
                                         f"{exc.reason}); gave up {tries}",
                                         endpoint=self.endpoint, attempts=attempt) from None
                if self._starting():
                    log.info("waiting for the PLC at %s to start (%s: %s); trying again in "
                             "%.2f s (attempt %d)", self.endpoint, what, exc.reason, delay, attempt + 1)
                else:
                    log.warning("PLC %s: %s failed (%s); reconnecting in %.2f s (attempt %d)",
                                self.endpoint, what, exc.reason, delay, attempt + 1)
                await asyncio.sleep(delay)

    def _starting(self) -> bool:
        """Whether a failed attempt is an expected one of the start-up: never connected yet,
        and within the retry policy's ``startup_grace`` of the first attempt."""
        first = self._first_try if self._first_try is not None else time.monotonic()
        return not self._ever_connected and time.monotonic() - first < self.config.retry.startup_grace

    # ----------------------------------------------------------------- primitives

    def _node(self, name: str) -> ua.NodeId:
        node = self._ids.get(name)
        if node is None:
            raise PlcError(f"PLC {self.endpoint}: {name} is not mapped", endpoint=self.endpoint)
        return node

    async def _call(self, method: str, *args: ua.Variant) -> list[Any]:
        assert self._client is not None
        req = ua.CallMethodRequest()
        req.ObjectId = self._object
        req.MethodId = self._node(method)
        req.InputArguments = list(args)
        result = (await self._client.uaclient.call([req]))[0]
        status = result.StatusCode
        if status.is_good():
            return [v.Value for v in (result.OutputArguments or [])]
        if status.value in _TRANSPORT_CODES:
            raise _Retryable(status.name)
        text = await self._refusal_text()
        if text.startswith(f"{method}: "):  # the PLC names the method itself
            text = text[len(method) + 2:]
        raise PlcRefusedError(method, text or status.name, status.name, self.endpoint)

    async def _refusal_text(self) -> str:
        try:
            last, fault = await self._read_optional(["LastError", "FaultText"])
        except Exception:  # noqa: BLE001 - the refusal matters more than its text
            return ""
        return str(last or fault or "")

    async def _read_optional(self, names: list[str]) -> list[Any]:
        """Values of ``names``; None for those mapped as absent."""
        assert self._client is not None
        present = [(i, self._ids.get(n)) for i, n in enumerate(names)]
        ids = [(i, nid) for i, nid in present if nid is not None]
        out: list[Any] = [None] * len(names)
        if not ids:
            return out
        params = ua.ReadParameters()
        for _, nid in ids:
            rv = ua.ReadValueId()
            rv.NodeId = nid
            rv.AttributeId = ua.AttributeIds.Value
            params.NodesToRead.append(rv)
        results = await self._client.uaclient.read(params)
        for (i, _), dv in zip(ids, results):
            if dv.StatusCode is not None and not dv.StatusCode.is_good():
                if dv.StatusCode.value in _TRANSPORT_CODES:
                    raise _Retryable(dv.StatusCode.name)
                raise PlcError(f"PLC {self.endpoint}: reading {names[i]}: {dv.StatusCode.name}",
                               endpoint=self.endpoint)
            out[i] = dv.Value.Value if dv.Value is not None else None
        return out

    async def _read(self, names: list[str]) -> list[Any]:
        for n in names:
            self._node(n)
        return await self._read_optional(names)

    # ----------------------------------------------------------------- raw access (plc-check)

    async def call(self, method: str, *args: ua.Variant) -> list[Any]:
        """Call ``method`` with exactly these arguments, once (no retry, no validation): for the
        conformance kit, which sends wrong arguments on purpose.  Raises PlcRefusedError (with
        the Bad status) or TransportError."""
        return await self._with_retry(method, lambda: self._call(method, *args), retry=False)

    async def read_raw(self, names: list[str], attribute: int = ua.AttributeIds.Value
                       ) -> dict[str, tuple[str, Any]]:
        """Read ``attribute`` (default the Value) of each of ``names`` without judging it:
        name -> (status code name, the ``ua.Variant`` or None); names mapped as absent are
        left out."""

        async def read() -> dict[str, tuple[str, Any]]:
            assert self._client is not None
            ids = [(n, self._ids.get(n)) for n in names]
            ids = [(n, nid) for n, nid in ids if nid is not None]
            params = ua.ReadParameters()
            for _, nid in ids:
                rv = ua.ReadValueId()
                rv.NodeId = nid
                rv.AttributeId = attribute
                params.NodesToRead.append(rv)
            results = await self._client.uaclient.read(params) if ids else []
            out: dict[str, tuple[str, Any]] = {}
            for (n, _), dv in zip(ids, results):
                code = dv.StatusCode if dv.StatusCode is not None else ua.StatusCode()
                if code.value in _TRANSPORT_CODES:
                    raise _Retryable(code.name)
                out[n] = (code.name, dv.Value)
            return out

        return await self._with_retry("read", read)

    # ----------------------------------------------------------------- upload

    async def upload(self, positions: np.ndarray, velocities: np.ndarray, cycle: float,
                     progress: ProgressCallback | None = None) -> UploadReport:
        """Upload a trajectory atomically: BeginUpload, WriteChunk..., Commit(CRC-32).

        positions, velocities: (N, 5) machine units and machine units/s, sample k at k*cycle.
        cycle: sample spacing [s] (the PLC refuses one that is not its cycle).
        progress(done, total): called with samples sent so far (restarts at 0 on a retry).
        After a dropped connection the upload starts again from BeginUpload on a new
        connection.  Returns an :class:`UploadReport`; the PLC is then Loaded.
        """
        try:
            plan = plan_upload(positions, velocities, self.config.chunk_samples)
        except ValueError as exc:
            raise InputError(f"trajectory for the PLC: {exc}") from None
        t0 = time.perf_counter()
        used: list[int] = []

        async def once() -> None:
            p = plan if plan.chunk_samples == self._chunk else UploadPlan(
                plan.positions, plan.velocities, plan.crc32, self._chunk)
            used[:] = [p.chunk_samples]
            await self._upload_once(p, float(cycle), progress)

        await self._with_retry("upload", once)
        chunk = used[0]
        return UploadReport(samples=plan.sample_count, chunks=-(-plan.sample_count // chunk),
                            payload_bytes=plan.payload_bytes, seconds=time.perf_counter() - t0,
                            attempts=self._attempt, crc32=plan.crc32, chunk_samples=chunk)

    async def _upload_once(self, plan: UploadPlan, cycle: float,
                           progress: ProgressCallback | None) -> None:
        n = plan.sample_count
        await self._call("BeginUpload", ua.Variant(n, ua.VariantType.UInt32),
                         ua.Variant(cycle, ua.VariantType.Double))
        if progress is not None:
            progress(0, n)
        for chunk in iter_chunks(plan):
            await self._call("WriteChunk", ua.Variant(chunk.offset, ua.VariantType.UInt32),
                             ua.Variant(chunk.positions, ua.VariantType.Double, is_array=True),
                             ua.Variant(chunk.velocities, ua.VariantType.Double, is_array=True))
            if progress is not None:
                progress(chunk.offset + chunk.count, n)
        await self._call("Commit", ua.Variant(plan.crc32, ua.VariantType.UInt32))

    # ----------------------------------------------------------------- commands

    async def start(self) -> None:
        """Start the loaded trajectory.  Not retried after a lost reply: check :meth:`state`."""
        await self._with_retry("Start", lambda: self._call("Start"), retry=False)

    async def stop(self) -> None:
        """Controlled stop along the path (a no-op when not running)."""
        await self._with_retry("Stop", lambda: self._call("Stop"))

    async def abort(self) -> None:
        """Immediate stop; the PLC discards the trajectory and goes to Idle."""
        await self._with_retry("Abort", lambda: self._call("Abort"))

    # ----------------------------------------------------------------- reads

    async def state(self) -> PlcState:
        """The PLC's state."""
        (raw,) = await self._with_retry("read State", lambda: self._read(["State"]))
        return self.config.node_map.state_of(int(raw))

    async def peek_state(self) -> PlcState:
        """The PLC's state by one read on the open connection: no retry, no reconnect (an
        observer's question, ``deltaplan status``, never disturbs the link).  Raises
        ``TransportError`` when not connected."""
        if self._client is None:
            raise TransportError(f"PLC {self.endpoint}: not connected", endpoint=self.endpoint)
        (raw,) = await self._read(["State"])
        return self.config.node_map.state_of(int(raw))

    async def current_index(self) -> int:
        """Index of the sample being commanded."""
        (raw,) = await self._with_retry("read CurrentIndex", lambda: self._read(["CurrentIndex"]))
        return int(raw)

    async def fault_text(self) -> str:
        (raw,) = await self._with_retry("read FaultText", lambda: self._read(["FaultText"]))
        return str(raw or "")

    async def actual_positions(self) -> np.ndarray:
        """Actual machine positions A1..A5, shape (5,)."""
        (raw,) = await self._with_retry("read ActualPositions",
                                        lambda: self._read(["ActualPositions"]))
        return _axes(raw)

    async def actual_velocities(self) -> np.ndarray:
        """Actual machine velocities A1..A5, shape (5,)."""
        (raw,) = await self._with_retry("read ActualVelocities",
                                        lambda: self._read(["ActualVelocities"]))
        return _axes(raw)

    async def moves_to_start(self) -> bool:
        """Whether the PLC brings the axes to sample 0 itself on Start (its optional
        ``MovesToStart``; False when it does not publish it): only then may a trajectory start
        away from where the robot is."""
        try:
            (raw,) = await self._with_retry("read MovesToStart", lambda: self._read_optional(["MovesToStart"]))
        except PlcError as exc:
            if exc.context.get("status") != "BadNodeIdUnknown" and "BadNodeIdUnknown" not in str(exc):
                raise
            return False                 # an interface 1.0 PLC: it does not move to the start
        return bool(raw) if isinstance(raw, bool) else False

    async def heartbeat(self, counter: int, *, retry: bool = True) -> bool:
        """Write ``counter`` (mod 2^32) to the PLC's ``Heartbeat`` (its watchdog stops the
        motion when the value stays the same too long); False when the PLC maps no Heartbeat.
        ``retry`` False: one attempt, no reconnecting."""
        nid = self._ids.get("Heartbeat")
        if nid is None:
            return False
        value = ua.DataValue(ua.Variant(int(counter) & 0xFFFFFFFF, ua.VariantType.UInt32))

        async def write() -> bool:
            assert self._client is not None
            params = ua.WriteParameters()
            item = ua.WriteValue()
            item.NodeId = nid
            item.AttributeId = ua.AttributeIds.Value
            item.Value = value
            params.NodesToWrite.append(item)
            (status,) = await self._client.uaclient.write(params)
            if status.value in _NO_HEARTBEAT:
                self._ids["Heartbeat"] = None        # an interface 1.0 PLC: no watchdog there
                log.warning("PLC %s takes no Heartbeat (%s): its motion has no watchdog",
                            self.endpoint, status.name)
                return False
            if not status.is_good():
                if status.value in _TRANSPORT_CODES:
                    raise _Retryable(status.name)
                raise PlcError(f"PLC {self.endpoint}: writing Heartbeat: {status.name}",
                               endpoint=self.endpoint, status=status.name)
            return True

        return await self._with_retry("write Heartbeat", write, retry=retry)

    async def status(self) -> PlcStatus:
        """State, progress and actual values in one Read request (for live progress)."""
        names = ["State", "CurrentIndex", "SampleCount", "UploadedCount", "TraceCount",
                 "FaultText", "ActualPositions", "ActualVelocities"]

        async def read() -> list[Any]:
            for n in ("State", "CurrentIndex", "SampleCount", "FaultText", "ActualPositions"):
                self._node(n)
            return await self._read_optional(names)

        st, idx, n, up, tc, fault, ap, av = await self._with_retry("read status", read)
        return PlcStatus(self.config.node_map.state_of(int(st)), int(idx), int(n),
                         None if up is None else int(up), None if tc is None else int(tc),
                         str(fault or ""), _axes(ap),
                         _axes(av) if av is not None else np.full(AXIS_COUNT, np.nan))

    # ----------------------------------------------------------------- streaming

    def has_streaming(self) -> bool:
        """Whether the node map (and, once connected, the PLC) offers the streaming mode."""
        return all(self._ids.get(n) is not None for n in (*STREAM_METHODS, *STREAM_VARIABLES))

    async def stream_limits(self) -> StreamLimits:
        """The ring's capacity, low-water mark and feed-hold time; ``PlcError`` when the PLC
        has no streaming mode (it keeps the batch upload)."""
        async def read() -> list[Any]:
            if not self.has_streaming():
                raise PlcError(f"PLC {self.endpoint} has no streaming mode (interface 1.2 "
                               f"StreamWrite ...): use the batch upload", endpoint=self.endpoint)
            return await self._read_optional(["StreamCapacity", "StreamLowWater", "StreamStopTime"])
        try:
            cap, low, stop = await self._with_retry("read stream limits", read)
        except PlcError as exc:
            if "BadNodeIdUnknown" in str(exc):
                raise PlcError(f"PLC {self.endpoint} has no streaming mode (it answers "
                               f"BadNodeIdUnknown): use the batch upload", endpoint=self.endpoint) from None
            raise
        return StreamLimits(int(cap), int(low), float(stop))

    async def begin_stream(self, cycle: float) -> None:
        """BeginStream: an empty ring, write index 0 (refused while the robot moves)."""
        await self._with_retry("BeginStream", lambda: self._call(
            "BeginStream", ua.Variant(float(cycle), ua.VariantType.Double)))

    async def stream_write(self, index: int, positions: np.ndarray, velocities: np.ndarray) -> int:
        """StreamWrite of samples (count, 5) at absolute ``index`` with their CRC-32; returns the
        next index.  Not retried (a lost reply may have stored them: read the write index)."""
        try:
            p, v = as_wire_arrays(positions, velocities)
        except ValueError as exc:
            raise InputError(f"stream window at {index}: {exc}") from None
        args = (ua.Variant(int(index), ua.VariantType.UInt32),
                ua.Variant(p.reshape(-1).tolist(), ua.VariantType.Double, is_array=True),
                ua.Variant(v.reshape(-1).tolist(), ua.VariantType.Double, is_array=True),
                ua.Variant(crc32_of(p, v), ua.VariantType.UInt32))
        await self._with_retry("StreamWrite", lambda: self._call("StreamWrite", *args), retry=False)
        return int(index) + p.shape[0]

    async def end_stream(self, final_count: int) -> None:
        """EndStream: the stream has ``final_count`` samples; the PLC runs to the last."""
        await self._with_retry("EndStream", lambda: self._call(
            "EndStream", ua.Variant(int(final_count), ua.VariantType.UInt32)))

    async def stream_status(self) -> StreamStatus:
        """State, stream state, indices, fault text and actual positions in one Read."""
        names = ["State", "StreamState", "StreamWriteIndex", "StreamReadIndex", "StreamEndIndex",
                 "FaultText", "ActualPositions"]
        st, ss, w, r, e, fault, ap = await self._with_retry("read stream status",
                                                            lambda: self._read(names))
        return StreamStatus(self.config.node_map.state_of(int(st)), StreamState(int(ss)), int(w),
                            int(r), int(e), str(fault or ""), _axes(ap))

    async def limits(self) -> MachineLimits | None:
        """The machine limits the PLC checks at Commit, or None if it does not publish them."""
        lo, hi, vmax = await self._with_retry(
            "read limits", lambda: self._read_optional(["PositionMin", "PositionMax", "VelocityMax"]))
        if lo is None or hi is None or vmax is None:
            return None
        return MachineLimits(tuple(map(float, lo)), tuple(map(float, hi)), tuple(map(float, vmax)))

    async def read_trace_from(self, offset: int, most: int) -> tuple[np.ndarray, np.ndarray]:
        """Trace records ``offset ..`` of the last run, at most ``most`` (fewer when fewer are
        recorded yet): positions and velocities, each (M, 5) machine units.  A run's trace read
        in parts while it runs (a streamed run's)."""

        async def read() -> tuple[np.ndarray, np.ndarray]:
            (count,) = await self._read(["TraceCount"])
            end = min(int(count), offset + max(most, 0))
            ps, vs = [np.empty((0, AXIS_COUNT))], [np.empty((0, AXIS_COUNT))]
            for at in range(offset, end, self._chunk):
                p, v = await self._call("ReadTrace", ua.Variant(at, ua.VariantType.UInt32),
                                        ua.Variant(min(self._chunk, end - at), ua.VariantType.UInt32))
                ps.append(unflatten(p))
                vs.append(unflatten(v))
            return np.concatenate(ps), np.concatenate(vs)

        return await self._with_retry("ReadTrace", read)

    async def read_trace(self) -> tuple[np.ndarray, np.ndarray]:
        """The trace of the last run: actual positions and velocities per cycle, each (M, 5)
        with M = TraceCount (cycle k at k * cycle after Start; k = sample k while running)."""

        async def read() -> tuple[np.ndarray, np.ndarray]:
            (count,) = await self._read(["TraceCount"])
            count = int(count)
            ps, vs = [], []
            for offset in range(0, count, self._chunk):
                n = min(self._chunk, count - offset)
                p, v = await self._call("ReadTrace", ua.Variant(offset, ua.VariantType.UInt32),
                                        ua.Variant(n, ua.VariantType.UInt32))
                ps.append(unflatten(p))
                vs.append(unflatten(v))
            if not ps:
                return np.empty((0, AXIS_COUNT)), np.empty((0, AXIS_COUNT))
            return np.concatenate(ps), np.concatenate(vs)

        return await self._with_retry("ReadTrace", read)

    async def wait_for_state(self, *states: PlcState, timeout: float,
                             poll: float = 0.02) -> PlcState:
        """Poll until the PLC is in one of ``states`` and return it.  Raises PlcRefusedError if
        it goes to Fault (unless Fault is awaited) and TransportError after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while True:
            st = await self.state()
            if st in states:
                return st
            if st == PlcState.Fault:
                raise PlcRefusedError("execution", await self.fault_text() or "Fault",
                                      "Fault", self.endpoint)
            if time.monotonic() >= deadline:
                want = " or ".join(s.name for s in states)
                raise TransportError(f"PLC {self.endpoint} did not reach {want} within "
                                     f"{timeout:g} s (state {st.name})", endpoint=self.endpoint)
            await asyncio.sleep(poll)


def _axes(raw: Any) -> np.ndarray:
    arr = np.asarray(raw if raw is not None else [], dtype=float).ravel()
    if arr.size != AXIS_COUNT:
        raise PlcError(f"PLC sent {arr.size} axis values, expected {AXIS_COUNT}")
    return arr
