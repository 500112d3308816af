"""Test helpers: free loopback ports, an event loop in a thread (so one simulated PLC can
serve many tests: an asyncua server takes about a second to build its address space), an
in-process simulated PLC, a TCP relay that can cut connections like a pulled cable."""
from __future__ import annotations

import asyncio
import contextlib
import socket
import threading
from collections.abc import AsyncIterator, Coroutine
from typing import Any

from shared.config import load_robot
from shared.plc_interface import WATCHDOG_TIMEOUT

from services.plc_sim.model import PlcParams
from services.plc_sim.server import PlcSimServer, ServerSecurity, SimConfig

ROBOT = load_robot()
PASSWORD = "correct horse battery staple"


class LoopThread:
    """An asyncio event loop running in a daemon thread; :meth:`run` runs a coroutine on it."""

    def __init__(self) -> None:
        self.loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self.loop.run_forever, name="test-loop", daemon=True)
        self._thread.start()

    def run(self, coro: Coroutine[Any, Any, Any], timeout: float = 30.0) -> Any:
        fut = asyncio.run_coroutine_threadsafe(coro, self.loop)
        try:
            return fut.result(timeout)
        except TimeoutError:
            fut.cancel()
            raise

    def close(self) -> None:
        self.loop.call_soon_threadsafe(self.loop.stop)
        self._thread.join(5)
        self.loop.close()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def endpoint() -> str:
    return f"opc.tcp://127.0.0.1:{free_port()}"


def server_security(certs, *, server: str = "server", trust=("gateway",),
                    password: str = PASSWORD) -> ServerSecurity:
    return ServerSecurity(certificate=certs / f"{server}.der", private_key=certs / f"{server}.key",
                          trust=tuple(certs / f"{t}.der" for t in trust), username="deltaplan",
                          password=password)


def sim_config(security: ServerSecurity | None = None, *, tick: float = 0.005,
               watchdog_timeout: float | None = WATCHDOG_TIMEOUT, **params) -> SimConfig:
    return SimConfig(params=PlcParams.from_robot(ROBOT, **params), endpoint=endpoint(),
                     security=security, tick=tick, watchdog_timeout=watchdog_timeout)


async def fresh(sim: PlcSimServer, **params) -> PlcSimServer:
    """Power-cycle a running simulated PLC with the default parameters plus ``params``."""
    await sim.power_cycle(PlcParams.from_robot(ROBOT, **params))
    return sim


@contextlib.asynccontextmanager
async def sim_server(security: ServerSecurity | None = None, *, tick: float = 0.005,
                     **params) -> AsyncIterator[PlcSimServer]:
    """A simulated PLC on a free loopback port for the duration of the block."""
    async with PlcSimServer(sim_config(security, tick=tick, **params)) as sim:
        yield sim


class CuttingProxy:
    """A TCP relay from a free loopback port to ``target_port``.  :meth:`cut` aborts every
    connection open at that moment (both directions, no FIN: like a pulled cable); new
    connections are relayed normally."""

    def __init__(self, target_port: int) -> None:
        self.target_port = target_port
        self.port = free_port()
        self._server: asyncio.AbstractServer | None = None
        self._links: list[tuple[asyncio.StreamWriter, asyncio.StreamWriter]] = []
        self._tasks: set[asyncio.Task] = set()
        self.connections = 0
        self.cuts = 0

    @property
    def endpoint(self) -> str:
        return f"opc.tcp://127.0.0.1:{self.port}"

    async def __aenter__(self) -> CuttingProxy:
        self._server = await asyncio.start_server(self._handle, "127.0.0.1", self.port)
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.cut()
        if self._server is not None:
            self._server.close()
            await self._server.wait_closed()
        for t in list(self._tasks):
            t.cancel()

    def cut(self) -> None:
        for a, b in self._links:
            for w in (a, b):
                w.transport.abort()
        if self._links:
            self.cuts += 1
        self._links.clear()

    async def _handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.connections += 1
        try:
            up_r, up_w = await asyncio.open_connection("127.0.0.1", self.target_port)
        except OSError:
            writer.transport.abort()
            return
        self._links.append((writer, up_w))
        for src, dst, upstream in ((reader, up_w, True), (up_r, writer, False)):
            task = asyncio.ensure_future(self._pump(src, dst, upstream))
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)

    def _sent(self, nbytes: int) -> None:
        """Called after ``nbytes`` went upstream (client -> server); a hook for subclasses."""

    async def _pump(self, src: asyncio.StreamReader, dst: asyncio.StreamWriter,
                    upstream: bool) -> None:
        try:
            while data := await src.read(65536):
                dst.write(data)
                await dst.drain()
                if upstream:
                    self._sent(len(data))
        except (ConnectionError, OSError):
            pass
        finally:
            dst.transport.abort()
