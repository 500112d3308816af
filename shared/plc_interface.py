"""The OPC UA interface between deltaplan and the robot's PLC: names, node ids, states, limits,
the checksum, and the node-id mapping a gateway uses to talk to a real controller.

Used by the simulated PLC (``services.plc_sim``) and by the client (``services.plc_gateway``);
docs/plc-interface.md is the same contract written for a PLC programmer.  This module imports
neither asyncua nor any service: node ids are OPC UA node-id *strings* (``"nsu=<uri>;s=..."``,
``"ns=3;s=..."``, ``"s=..."``, ``"i=..."``) that the client resolves against the server's
namespace array when it connects.

Wire format of a trajectory (sample-major, float64):
  ``positions[k, j]`` and ``velocities[k, j]``, k = 0..N-1 sample, j = 0..4 axis A1..A5, in
  machine units (``robot.machine``: deg or rad of the motor side, deg/s or rad/s).  A chunk of
  ``count`` samples starting at ``offset`` carries ``positions[offset:offset+count].ravel()``
  (5 * count doubles, axis fastest) and the same slice of velocities.
"""
from __future__ import annotations

import enum
import math
import os
import tomllib
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING

import numpy as np

from shared.errors import InputError

if TYPE_CHECKING:
    from shared.config import RobotConfig

INTERFACE_VERSION = "1.2"
NAMESPACE_URI = "urn:deltaplan:plc"
OBJECT_NAME = "DeltaRobot"
AXIS_COUNT = 5

DEFAULT_ENDPOINT = "opc.tcp://127.0.0.1:4840"
DEFAULT_CHUNK_SAMPLES = 2000      # samples per WriteChunk / ReadTrace call (160 kB of doubles)
DEFAULT_MAX_CHUNK_SAMPLES = 10000  # the simulated PLC's largest accepted chunk
DEFAULT_CAPACITY = 200_000         # samples the simulated PLC can hold (200 s at 1 ms)
DEFAULT_USERNAME = "deltaplan"
PASSWORD_ENV = "DELTAPLAN_PLC_PASSWORD"
DEFAULT_STREAM_CAPACITY = 4000    # samples of the simulated PLC's streaming ring buffer (4 s at 1 ms)
DEFAULT_STREAM_STOP_TIME = 0.5     # s, the simulated PLC's feed hold (controlled stop of a stream)
#: Bytes of one sample on the wire: 5 positions + 5 velocities, float64.
SAMPLE_BYTES = 2 * AXIS_COUNT * 8


class PlcState(enum.IntEnum):
    """Value of the ``State`` variable (Int32)."""

    Idle = 0        # no valid trajectory (after power-up or Abort)
    Receiving = 1   # BeginUpload accepted; chunks arrive; not startable
    Loaded = 2      # committed: complete, CRC-verified, within limits; startable
    Running = 3     # executing; CurrentIndex advances once per cycle
    Stopping = 4    # Stop received: decelerating along the path
    Stopped = 5     # at rest after a Stop; trajectory still loaded (startable from sample 0)
    Done = 6        # last sample reached; trajectory still loaded (startable again)
    Fault = 7       # a refused upload / start; FaultText says why; cleared by Abort or BeginUpload


class StreamState(enum.IntEnum):
    """Value of the ``StreamState`` variable (Int32): where a stream (``BeginStream``) is.

    The holds (Holding) are controlled stops along the buffered path, the feed hold of
    docs/plc-interface.md ("Streaming mode"); what ended them is the state after them."""

    Off = 0         # no stream: batch mode (or nothing loaded)
    Filling = 1     # BeginStream accepted; StreamWrite fills the ring; startable when enough
    Streaming = 2   # running, more samples expected
    Ending = 3      # running, EndStream marked the final sample
    Ended = 4       # the final sample was commanded (State Done)
    Holding = 5     # a feed hold (underrun, refused write, Stop, watchdog) is under way
    Underrun = 6    # stopped along the path after the ring ran dry before the end (State Fault)
    Refused = 7     # stopped along the path after a refused StreamWrite (State Fault)
    Stopped = 8     # stopped along the path by Stop (State Stopped) or the watchdog (State Fault)


#: States from which Start is accepted.
STARTABLE = frozenset({PlcState.Loaded, PlcState.Stopped, PlcState.Done})
#: States in which the robot moves along the trajectory.
MOVING = frozenset({PlcState.Running, PlcState.Stopping})


# --------------------------------------------------------------------------- the address space

#: Variables of the DeltaRobot object: name -> (OPC UA built-in type, value rank, description).
#: Value rank -1 = scalar, 1 = one-dimensional array.
VARIABLES: Mapping[str, tuple[str, int, str]] = MappingProxyType({
    "InterfaceVersion": ("String", -1, "version of this interface, 'major.minor'"),
    "State": ("Int32", -1, "PlcState: 0 Idle, 1 Receiving, 2 Loaded, 3 Running, 4 Stopping, "
                           "5 Stopped, 6 Done, 7 Fault"),
    "FaultText": ("String", -1, "why the PLC is in Fault; empty otherwise"),
    "LastError": ("String", -1, "one line on the last refused method call (also without Fault)"),
    "Cycle": ("Double", -1, "control cycle of the PLC [s]"),
    "SampleCount": ("UInt32", -1, "samples announced by the last BeginUpload"),
    "UploadedCount": ("UInt32", -1, "distinct samples written since BeginUpload"),
    "CurrentIndex": ("UInt32", -1, "sample of the trajectory being commanded"),
    "TraceCount": ("UInt32", -1, "cycles recorded in the trace of the last run"),
    "ActualPositions": ("Double", 1, "actual machine positions A1..A5 [machine units]"),
    "ActualVelocities": ("Double", 1, "actual machine velocities A1..A5 [machine units/s]"),
    "MaxChunkSamples": ("UInt32", -1, "largest chunk (samples) WriteChunk / ReadTrace accept"),
    "Capacity": ("UInt32", -1, "largest trajectory (samples) the PLC can hold"),
    "PositionMin": ("Double", 1, "lower machine position limits A1..A5 checked at Commit"),
    "PositionMax": ("Double", 1, "upper machine position limits A1..A5 checked at Commit"),
    "VelocityMax": ("Double", 1, "|machine velocity| limits A1..A5 checked at Commit"),
    "Heartbeat": ("UInt32", -1, "written by the gateway while a run executes (a counter, a new value "
                                "every HEARTBEAT_PERIOD); the PLC stops the motion when it stays the "
                                "same for WatchdogTimeout"),
    "WatchdogTimeout": ("Double", -1, "the heartbeat timeout of the PLC's watchdog [s]; 0 = no watchdog"),
    "MovesToStart": ("Boolean", -1, "true: Start brings the axes to sample 0 itself, so the first "
                                    "sample need not be where the robot is (the simulated PLC "
                                    "without --start-tolerance)"),
    "StreamState": ("Int32", -1, "StreamState: 0 Off, 1 Filling, 2 Streaming, 3 Ending, 4 Ended, "
                                 "5 Holding, 6 Underrun, 7 Refused, 8 Stopped"),
    "StreamCapacity": ("UInt32", -1, "samples the streaming ring buffer holds"),
    "StreamLowWater": ("UInt32", -1, "samples ahead of the commanded one the PLC needs for its feed "
                                     "hold; a stream not ended that reaches it stops (underrun)"),
    "StreamWriteIndex": ("UInt32", -1, "samples written since BeginStream (the next StreamWrite's "
                                       "Index); advanced by the client's StreamWrite calls"),
    "StreamReadIndex": ("UInt32", -1, "sample of the stream being commanded (advanced by the PLC)"),
    "StreamEndIndex": ("UInt32", -1, "the final sample count given by EndStream; 0 = not ended"),
    "StreamStopTime": ("Double", -1, "duration of the feed hold [s]"),
})

#: Variables a client writes (all others are read-only for clients).
WRITABLE_VARIABLES = frozenset({"Heartbeat"})
#: How often the gateway writes a new Heartbeat value while a run executes [s].
HEARTBEAT_PERIOD = 0.01
#: The simulated PLC's default watchdog timeout [s of wall time].
WATCHDOG_TIMEOUT = 0.06

#: Methods of the DeltaRobot object: name -> (input arguments, output arguments), each argument
#: (name, OPC UA built-in type, value rank, description).
METHODS: Mapping[str, tuple[tuple[tuple[str, str, int, str], ...], tuple[tuple[str, str, int, str], ...]]] = \
    MappingProxyType({
        "BeginUpload": ((("SampleCount", "UInt32", -1, "samples N of the trajectory"),
                         ("Cycle", "Double", -1, "sample spacing [s]; must equal the PLC cycle")), ()),
        "WriteChunk": ((("Offset", "UInt32", -1, "index of the first sample of the chunk"),
                        ("Positions", "Double", 1, "5*count machine positions, sample-major"),
                        ("Velocities", "Double", 1, "5*count machine velocities, sample-major")), ()),
        "Commit": ((("Crc32", "UInt32", -1, "CRC-32 of the whole trajectory (see crc32_of)"),), ()),
        "Start": ((), ()),
        "Stop": ((), ()),
        "Abort": ((), ()),
        "BeginStream": ((("Cycle", "Double", -1, "sample spacing [s]; must equal the PLC cycle"),), ()),
        "StreamWrite": ((("Index", "UInt32", -1, "absolute index of the first sample: must equal "
                                                 "StreamWriteIndex"),
                         ("Positions", "Double", 1, "5*count machine positions, sample-major"),
                         ("Velocities", "Double", 1, "5*count machine velocities, sample-major"),
                         ("Crc32", "UInt32", -1, "CRC-32 of these samples (see crc32_of)")), ()),
        "EndStream": ((("FinalCount", "UInt32", -1, "samples of the whole stream: must equal "
                                                     "StreamWriteIndex"),), ()),
        "ReadTrace": ((("Offset", "UInt32", -1, "first recorded cycle"),
                       ("Count", "UInt32", -1, "cycles to read (at most MaxChunkSamples)")),
                      (("Positions", "Double", 1, "5*count actual machine positions, sample-major"),
                       ("Velocities", "Double", 1, "5*count actual machine velocities, sample-major"))),
    })

#: The streaming mode's variables and methods (interface 1.2): a PLC without streaming maps them
#: to "" (it keeps the batch upload).
STREAM_VARIABLES = frozenset({"StreamState", "StreamCapacity", "StreamLowWater", "StreamWriteIndex",
                              "StreamReadIndex", "StreamEndIndex", "StreamStopTime"})
STREAM_METHODS = frozenset({"BeginStream", "StreamWrite", "EndStream"})
#: Methods a gateway may map to "" (the streaming ones).
OPTIONAL_METHODS = STREAM_METHODS

#: Variables a gateway may map to "" when the real controller does not offer them.
OPTIONAL_VARIABLES = frozenset({"InterfaceVersion", "LastError", "Cycle", "MaxChunkSamples",
                                "Capacity", "PositionMin", "PositionMax", "VelocityMax",
                                "TraceCount", "UploadedCount", "Heartbeat", "WatchdogTimeout",
                                "MovesToStart", *STREAM_VARIABLES})


def default_node_id(name: str) -> str:
    """Node id (relative to the namespace) of the object (``OBJECT_NAME``) or of one of its
    variables / methods: ``s=DeltaRobot`` and ``s=DeltaRobot.<Name>``."""
    if name == OBJECT_NAME:
        return f"s={OBJECT_NAME}"
    if name not in VARIABLES and name not in METHODS:
        raise KeyError(name)
    return f"s={OBJECT_NAME}.{name}"


@dataclass(frozen=True)
class NodeMap:
    """Where each element of the interface lives in a server's address space.

    ``nodes`` maps the logical name (``"DeltaRobot"`` for the object, each variable and method
    name) to an OPC UA node-id string.  A string without ``ns=`` or ``nsu=`` is relative to
    ``namespace_uri``; ``""`` marks an optional variable as absent.  ``states`` maps each
    :class:`PlcState` name to the integer the controller uses for it.
    """

    namespace_uri: str = NAMESPACE_URI
    nodes: Mapping[str, str] = field(default_factory=lambda: MappingProxyType(
        {n: default_node_id(n) for n in (OBJECT_NAME, *VARIABLES, *METHODS)}))
    states: Mapping[str, int] = field(default_factory=lambda: MappingProxyType(
        {s.name: int(s) for s in PlcState}))

    def node_id(self, name: str) -> str:
        """Absolute node-id string of ``name`` (``nsu=...;`` prefixed when relative); ``""`` if
        the element is mapped as absent."""
        raw = self.nodes[name]
        if not raw:
            return ""
        if raw.startswith(("ns=", "nsu=")):
            return raw
        return f"nsu={self.namespace_uri};{raw}"

    def state_of(self, value: int) -> PlcState:
        """The :class:`PlcState` of a raw State value (raises ``ValueError`` if unknown)."""
        for name, raw in self.states.items():
            if raw == value:
                return PlcState[name]
        raise ValueError(f"unknown PLC state value {value!r}")


def load_node_map(path: str | Path | None) -> NodeMap:
    """Read a node-id mapping (TOML, see docs/plc-interface.md) or return the default.

    File layout::

        [nodes]
        namespace_uri = "urn:vendor:plc"          # for ids without ns= / nsu=
        DeltaRobot = "s=MAIN.fbDelta"             # the object the methods are called on
        State = "s=MAIN.fbDelta.nState"
        BeginUpload = "ns=4;s=MAIN.fbDelta#BeginUpload"
        LastError = ""                            # optional variable: absent
        [states]                                  # optional: the controller's numbering
        Idle = 0
        Fault = 99

    Unknown names, non-strings and missing mandatory nodes that cannot default are errors
    (:class:`InputError` naming the file and the field).  Names left out keep their default node id.
    """
    if path is None:
        return NodeMap()
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except OSError as exc:
        raise InputError(f"cannot read node map: {exc.strerror}", path=str(p)) from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"node map is not valid TOML: {exc}", path=str(p)) from None

    def bad(where: str, message: str, value: object = None) -> InputError:
        return InputError(f"{where}: {message}", path=str(p), value=value)

    unknown_top = set(data) - {"nodes", "states"}
    if unknown_top:
        raise bad(sorted(unknown_top)[0], "unknown table (expected [nodes], [states])")
    base = NodeMap()
    for key in ("nodes", "states"):
        if not isinstance(data.get(key, {}), dict):
            raise bad(key, "must be a table")
    table = dict(data.get("nodes", {}))
    ns = table.pop("namespace_uri", base.namespace_uri)
    if not isinstance(ns, str) or not ns:
        raise bad("nodes.namespace_uri", "must be a non-empty string", ns)
    nodes = dict(base.nodes)
    for key, value in table.items():
        if key not in nodes:
            raise bad(f"nodes.{key}", f"unknown element (known: {', '.join(nodes)})", key)
        if not isinstance(value, str):
            raise bad(f"nodes.{key}", f"must be a node-id string, got {value!r}", value)
        if value == "" and key not in OPTIONAL_VARIABLES and key not in OPTIONAL_METHODS:
            raise bad(f"nodes.{key}", "is mandatory and cannot be absent", value)
        nodes[key] = value
    states = dict(base.states)
    for key, value in data.get("states", {}).items():
        if key not in states:
            raise bad(f"states.{key}", f"unknown state (known: {', '.join(states)})", key)
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad(f"states.{key}", f"must be an integer, got {value!r}", value)
        states[key] = value
    if len(set(states.values())) != len(states):
        raise bad("states", "two states share one value", dict(states))
    return replace(base, namespace_uri=ns, nodes=MappingProxyType(nodes),
                   states=MappingProxyType(states))


# --------------------------------------------------------------------------- checksum

def as_wire_arrays(positions: np.ndarray, velocities: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Validate and convert a trajectory to C-contiguous little-endian float64 arrays (N, 5).

    Raises ``ValueError`` for a wrong shape, an empty trajectory or a non-finite value."""
    p = np.ascontiguousarray(positions, dtype="<f8")
    v = np.ascontiguousarray(velocities, dtype="<f8")
    if p.ndim != 2 or p.shape[1] != AXIS_COUNT or p.shape[0] == 0:
        raise ValueError(f"positions must have shape (N, {AXIS_COUNT}) with N >= 1, got {p.shape}")
    if v.shape != p.shape:
        raise ValueError(f"velocities must have the shape of positions {p.shape}, got {v.shape}")
    for label, arr in (("positions", p), ("velocities", v)):
        bad = ~np.isfinite(arr)
        if bad.any():
            k, j = np.argwhere(bad)[0]
            raise ValueError(f"{label}[{k}, {j}] is not finite ({arr[k, j]!r})")
    return p, v


def crc32_of(positions: np.ndarray, velocities: np.ndarray) -> int:
    """CRC-32 of a trajectory, as ``Commit`` expects it.

    Definition: zlib's CRC-32 (ISO-HDLC: polynomial 0x04C11DB7 reflected, init 0xFFFFFFFF,
    final xor 0xFFFFFFFF; ``zlib.crc32``, ``binascii.crc32``) over the bytes of
    ``positions`` (N, 5) followed by the bytes of ``velocities`` (N, 5), each written
    sample-major (sample 0 axes A1..A5, sample 1 ..., i.e. C order) as IEEE-754 float64
    little-endian.  Returned as an unsigned 32-bit integer.
    """
    p = np.ascontiguousarray(positions, dtype="<f8")
    v = np.ascontiguousarray(velocities, dtype="<f8")
    return zlib.crc32(v.data.cast("B"), zlib.crc32(p.data.cast("B"))) & 0xFFFFFFFF


# --------------------------------------------------------------------------- machine limits

@dataclass(frozen=True)
class MachineLimits:
    """Per-axis box of machine positions [machine units], |velocities| [machine units/s] and
    |accelerations| [machine units/s^2] the PLC accepts; shapes (5,) (``acceleration_max``
    empty: not known, e.g. read from a PLC that does not publish it)."""

    position_min: tuple[float, ...]
    position_max: tuple[float, ...]
    velocity_max: tuple[float, ...]
    acceleration_max: tuple[float, ...] = ()


def _derivative_bound(robot: RobotConfig, j: int, attr: str) -> float:
    """Bound of |d^r m_j / dt^r| from the joint limits ``attr`` (``velocity``, ``acceleration``;
    A5's are of the shaft v5): see :func:`machine_limits`."""
    axes, m, drives = robot.axes, robot.machine[j], robot.drives
    f, lim, lim4 = m.unit_factor, getattr(axes[j], attr), getattr(axes[3], attr)
    if j == 3:
        return f * abs(m.gear + m.coupling) * lim4
    if j == 4:
        proportional = math.isclose(m.gear * drives.coupling_a4, m.coupling * drives.gear_a5,
                                    rel_tol=1e-12, abs_tol=1e-12)
        if proportional:
            return f * abs(m.gear / drives.gear_a5) * lim
        lim5 = (lim + abs(drives.coupling_a4) * lim4) / drives.gear_a5
        return f * (abs(m.gear) * lim5 + abs(m.coupling) * lim4)
    return f * (abs(m.gear) * lim + abs(m.coupling) * lim4)


def machine_limits(robot: RobotConfig) -> MachineLimits:
    """A conservative machine-coordinate box from the joint limits of ``robot``
    (:class:`shared.config.RobotConfig`).

    Machine map per axis j: ``m_j = f_j * (gear_j * q_j + coupling_j * q4) + offset_j``
    (f_j = 180/pi for deg).  Positions: interval arithmetic over the joint box
    ``q_j in axes[j].position``, ``q4 in axes[3].position`` (exact for the box; for A5 this is the
    range of the coupled shaft, wider than any reachable pose).  Velocities (and likewise
    accelerations, with the acceleration limits): ``|dm_j/dt| <= f_j * (|gear_j| * vq_j +
    |coupling_j| * vq4)`` with vq the joint speed limits; for A5 the configured limit is of the
    shaft ``v5 = coupling_a4 q4 + gear_a5 q5``, so when the machine map of A5 is proportional to
    v5 (the default) the limit is exactly ``f_5 * |gear_5 / gear_a5| * v5_max``, otherwise q5's
    speed is bounded by ``(v5_max + |coupling_a4| vq4) / gear_a5``.
    """
    axes, mach = robot.axes, robot.machine
    lo4, hi4 = axes[3].position
    pmin, pmax = [], []
    for j, (ax, m) in enumerate(zip(axes, mach)):
        f = m.unit_factor
        lo, hi = ax.position
        if j == 3:
            g = m.gear + m.coupling
            a, b = g * lo, g * hi
            c = d = 0.0
        else:
            a, b = m.gear * lo, m.gear * hi
            c, d = m.coupling * lo4, m.coupling * hi4
        pmin.append(f * (min(a, b) + min(c, d)) + m.offset)
        pmax.append(f * (max(a, b) + max(c, d)) + m.offset)
    vmax = tuple(_derivative_bound(robot, j, "velocity") for j in range(len(axes)))
    amax = tuple(_derivative_bound(robot, j, "acceleration") for j in range(len(axes)))
    return MachineLimits(tuple(pmin), tuple(pmax), vmax, amax)


# --------------------------------------------------------------------------- secrets

def resolve_password(file: str | Path | None = None, env: str = PASSWORD_ENV) -> str | None:
    """The PLC password: the first line of ``file`` if given, else the environment variable
    ``env``; ``None`` if neither is set.  Never take a password on the command line."""
    if file is not None:
        try:
            text = Path(file).read_text()
        except OSError as exc:
            raise InputError(f"cannot read password file: {exc.strerror}", path=str(file)) from None
        lines = text.splitlines()
        return lines[0] if lines else ""
    return os.environ.get(env)
