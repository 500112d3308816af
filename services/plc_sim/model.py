"""The simulated PLC's logic, independent of OPC UA (pure numpy): the upload / execution state
machine of docs/plc-interface.md, the servo model and the trace.

Time is passed in explicitly (``now`` [s], any monotonic clock), so the model is exact and
testable without sleeping.  Python cannot tick at 1 ms; the server calls :meth:`PlcModel.advance`
every few milliseconds and the model processes every PLC cycle that has elapsed since the
last call as one vectorised block, so the result does not depend on the tick.

Conventions: machine units (``robot.machine``), arrays (N, 5) sample-major; cycle k of a run is
at time ``t0 + k * cycle`` and commands sample k; the trace holds the actual state at each cycle.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from shared.plc_interface import (
    AXIS_COUNT,
    DEFAULT_CAPACITY,
    DEFAULT_MAX_CHUNK_SAMPLES,
    DEFAULT_STREAM_CAPACITY,
    DEFAULT_STREAM_STOP_TIME,
    STARTABLE,
    MachineLimits,
    PlcState,
    StreamState,
    crc32_of,
    machine_limits,
)

from services.plc_sim.feed_hold import hold_cycles, hold_samples, hold_setpoints
from services.plc_sim.ring import Ring

AXIS_NAMES = ("A1", "A2", "A3", "A4", "A5")

#: Deliberate non-conformances of the simulated PLC, each named after the ``deltaplan plc-check``
#: clause that must catch it (test-only; docs/plc-interface.md, "Conformance"):
#: ``upload-chunks-crc`` Commit accepts a wrong CRC-32; ``partial-upload-not-startable`` Commit
#: accepts an incomplete upload; ``heartbeat-watchdog`` the watchdog never trips; ``stream-ring``
#: StreamWrite takes any Index; ``stream-underrun`` a dry ring ends Done, without the feed hold.
BREAKS = ("upload-chunks-crc", "partial-upload-not-startable", "heartbeat-watchdog", "stream-ring",
          "stream-underrun")


class PlcRefused(Exception):
    """A method call the PLC refuses.  ``status`` is the OPC UA status code name to answer with;
    ``fault`` tells whether the refusal put the PLC into Fault."""

    def __init__(self, message: str, *, status: str = "BadInvalidState", fault: bool = False) -> None:
        super().__init__(message)
        self.message = message
        self.status = status
        self.fault = fault


@dataclass(frozen=True)
class PlcParams:
    """Parameters of the simulated PLC.

    cycle: control cycle [s]; BeginUpload must announce the same.
    limits: machine position box and |velocity| limits checked at Commit.
    capacity: largest trajectory [samples].  max_chunk_samples: largest WriteChunk / ReadTrace.
    servo_tau: time constant of the first-order servo lag [s]; 0 = ideal axes.
    stop_time: duration of the controlled stop (path speed ramps 1 -> 0 as a half cosine) [s].
    start_tolerance: largest |actual - positions[0]| per axis accepted by Start [machine units];
        ``None``: the simulated axes are placed at the first sample on Start (no check).
    upload_timeout: seconds without BeginUpload / WriteChunk while Receiving before the PLC
        gives up on the upload (Fault); ``None``: wait forever.
    limit_rtol: relative tolerance of the limit checks (rounding of values exactly at a limit).
    step_rtol: relative tolerance of the acceleration derived from consecutive setpoints at
        Commit (a trajectory at its acceleration limit shows up to ``jerk * cycle / 2`` more in
        its second differences: 1 % on the RL5-1450's arms).
    home: machine positions (5,) of the axes at power-up [machine units]; ``None``: the centre
        of the position box.
    watchdog_stop_time: duration of the stop the watchdog commands (path speed 1 -> 0 as a
        half cosine, along the path, like Stop but faster) [s].
    breaks: deliberate non-conformances, for the tests of ``deltaplan plc-check`` only (a
        :data:`BREAKS` name each; the hidden ``--break CLAUSE`` of ``python -m services.plc_sim``).
    stream_capacity: slots of the streaming ring buffer [samples].
    stream_stop_time: duration of the feed hold of a stream (underrun, refused write, Stop) [s];
        the low-water mark is the samples it needs (:attr:`low_water`).
    """

    cycle: float
    limits: MachineLimits
    capacity: int = DEFAULT_CAPACITY
    max_chunk_samples: int = DEFAULT_MAX_CHUNK_SAMPLES
    servo_tau: float = 0.01
    stop_time: float = 0.2
    start_tolerance: float | None = None
    upload_timeout: float | None = 30.0
    limit_rtol: float = 1e-9
    step_rtol: float = 0.02
    home: tuple[float, ...] | None = None
    watchdog_stop_time: float = 0.025
    breaks: frozenset[str] = frozenset()
    stream_capacity: int = DEFAULT_STREAM_CAPACITY
    stream_stop_time: float = DEFAULT_STREAM_STOP_TIME

    @property
    def low_water(self) -> int:
        """``StreamLowWater``: samples ahead of the commanded one the feed hold needs."""
        return hold_samples(self.stream_stop_time, self.cycle)

    def __post_init__(self) -> None:
        if not self.cycle > 0:
            raise ValueError(f"cycle must be positive, got {self.cycle!r}")
        if self.servo_tau < 0:
            raise ValueError(f"servo_tau must not be negative, got {self.servo_tau!r}")
        if self.stop_time < 0 or self.watchdog_stop_time < 0:
            raise ValueError(f"stop times must not be negative, got {self.stop_time!r}, "
                             f"{self.watchdog_stop_time!r}")
        if self.home is not None and (len(self.home) != AXIS_COUNT
                                      or not all(math.isfinite(x) for x in self.home)):
            raise ValueError(f"home must be {AXIS_COUNT} finite machine positions, got {self.home!r}")
        if self.capacity < 1 or self.max_chunk_samples < 1:
            raise ValueError("capacity and max_chunk_samples must be positive")
        if not self.stream_stop_time >= self.watchdog_stop_time:
            raise ValueError(f"the stream stop time {self.stream_stop_time!r} s must be at least the "
                             f"watchdog's {self.watchdog_stop_time!r} s")
        if self.stream_capacity < self.low_water + 2:
            raise ValueError(f"a stream capacity of {self.stream_capacity} samples does not exceed the "
                             f"low-water mark {self.low_water} (stream stop time {self.stream_stop_time:g} s)")
        unknown = sorted(set(self.breaks) - set(BREAKS))
        if unknown:
            raise ValueError(f"unknown breakage {unknown[0]!r} (known: {', '.join(BREAKS)})")

    @classmethod
    def from_robot(cls, robot, **overrides) -> PlcParams:
        """Cycle and machine limits of a :class:`shared.config.RobotConfig`, plus overrides."""
        return replace(cls(cycle=robot.cycle, limits=machine_limits(robot)), **overrides)


class FirstOrderServo:
    """Position-controlled axes as a first-order lag ``dy/dt = (r(t) - y) / tau``.

    The reference r is linear between cycles (first-order hold), and the discretisation is
    exact: with ``a = exp(-dt/tau)`` and ``b = 1 - tau (1 - a) / dt``,
    ``y[k+1] = a y[k] + (1 - a) r[k] + b (r[k+1] - r[k])``; the actual velocity is the exact
    derivative ``(r[k] - y[k]) / tau``.  Following error bound (e = r - y, e(0) = 0):
    ``|e| <= tau * max |r[k+1] - r[k]| / dt`` at all times.  ``tau = 0``: y = r.

    Blocks are evaluated as ``y = a^(j+1) y0 + T @ u`` with the lower-triangular Toeplitz matrix
    ``T[j, i] = a^(j-i)`` of size ``block`` (no per-sample Python loop, no growing powers).
    """

    def __init__(self, tau: float, dt: float, block: int = 64) -> None:
        self.tau, self.dt = float(tau), float(dt)
        self.ideal = self.tau <= 1e-12
        self.block = block
        if not self.ideal:
            x = self.dt / self.tau
            self.a = math.exp(-x)
            self.one_minus_a = -math.expm1(-x)
            self.b = 1.0 - self.one_minus_a / x
            j = np.arange(block)
            diff = j[:, None] - j[None, :]
            with np.errstate(under="ignore"):
                self.T = np.where(diff >= 0, np.exp(-x * np.maximum(diff, 0)), 0.0)
                self.pw = np.exp(-x * (j + 1.0))

    def run(self, y0: np.ndarray, r_prev: np.ndarray, r: np.ndarray,
            v_ideal: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Advance from actual ``y0`` (5,) and reference ``r_prev`` (5,) through the references
        ``r`` (m, 5) of the next m cycles.  Returns actual positions and velocities (m, 5).
        ``v_ideal`` (m, 5): the velocities reported when tau = 0 (default: differences)."""
        m = r.shape[0]
        if self.ideal:
            if v_ideal is None:
                prev = np.vstack([r_prev[None, :], r[:-1]])
                v_ideal = (r - prev) / self.dt
            return r.copy(), np.array(v_ideal, dtype=float, copy=True)
        prev = np.empty_like(r)
        prev[0] = r_prev
        prev[1:] = r[:-1]
        u = self.one_minus_a * prev + self.b * (r - prev)
        y = np.empty_like(r)
        y_start = np.asarray(y0, dtype=float)
        for s in range(0, m, self.block):
            e = min(s + self.block, m)
            n = e - s
            y[s:e] = self.pw[:n, None] * y_start[None, :] + self.T[:n, :n] @ u[s:e]
            y_start = y[e - 1]
        v = (r - y) / self.tau
        return y, v

    def hold(self, y: np.ndarray, r: np.ndarray, elapsed: float) -> tuple[np.ndarray, np.ndarray]:
        """State after ``elapsed`` seconds with a constant reference ``r`` (5,)."""
        if self.ideal:
            return np.array(r, dtype=float), np.zeros(AXIS_COUNT)
        y1 = r + (y - r) * math.exp(-max(elapsed, 0.0) / self.tau)
        return y1, (r - y1) / self.tau


def _nonfinite(method: str, start: int, p: np.ndarray, v: np.ndarray) -> str | None:
    """The refusal of the first NaN or inf in the (count, 5) positions, then velocities, of a
    WriteChunk / StreamWrite from sample ``start``; None when all are finite."""
    for label, arr in (("position", p), ("velocity", v)):
        finite = np.isfinite(arr)
        if not finite.all():
            k, j = np.argwhere(~finite)[0]
            return f"{method}: {AXIS_NAMES[j]} {label} of sample {start + k} is not finite"
    return None


class PlcModel:
    """State machine, buffer, execution and trace of the simulated PLC.

    Every public method takes ``now`` [s] and first brings the simulation up to that time.
    Refusals raise :class:`PlcRefused`; those marked ``fault`` leave the PLC in Fault with
    ``fault_text`` set.  ``last_error`` holds the message of the last refusal either way.
    """

    def __init__(self, params: PlcParams, now: float = 0.0) -> None:
        self.p = params
        self.servo = FirstOrderServo(params.servo_tau, params.cycle)
        self.state = PlcState.Idle
        self.fault_text = ""
        self.last_error = ""
        self.sample_count = 0
        self.uploaded_count = 0
        self.current_index = 0
        self.pmin = np.asarray(params.limits.position_min, dtype=float)
        self.pmax = np.asarray(params.limits.position_max, dtype=float)
        self.vmax = np.asarray(params.limits.velocity_max, dtype=float)
        self.amax = np.asarray(params.limits.acceleration_max or np.full(AXIS_COUNT, np.inf), dtype=float)
        # Axes at rest at home (default: the centre of the position box) until a Start moves them.
        centre = (0.5 * (self.pmin + self.pmax) if params.home is None
                  else np.asarray(params.home, dtype=float))
        self.actual_positions = centre.copy()
        self.actual_velocities = np.zeros(AXIS_COUNT)
        self._r_hold = centre.copy()
        self._placed = False
        self._t_last = now
        self._t_activity = now
        self._pos = np.empty((0, AXIS_COUNT))
        self._vel = np.empty((0, AXIS_COUNT))
        self._written = np.zeros(0, dtype=bool)
        self._loaded = False
        self._trace_p = np.empty((0, AXIS_COUNT))
        self._trace_v = np.empty((0, AXIS_COUNT))
        self.trace_count = 0
        self._stop_cycles = int(math.ceil(params.stop_time / params.cycle - 1e-9))
        # the stop under way: its duration [s], cycles, and why (a watchdog stop ends in Fault)
        self._stop_T = params.stop_time
        self._stop_n = self._stop_cycles
        self._stop_reason = ""
        #: the watchdog stops: (model time, sample, reason) each
        self.watchdog_trips: list[tuple[float, int, str]] = []
        # run bookkeeping
        self._t0 = 0.0
        self._k = 0            # last processed cycle of the run
        self._k_stop = 0       # cycle at which Stop was accepted
        self._u_stop = 0.0     # path index at Stop
        self._r_last = centre.copy()  # reference of the last processed cycle
        # streaming mode (BeginStream): the ring of setpoints, None in batch mode
        self.ring: Ring | None = None
        self.stream_state = StreamState.Off
        self._stream_fault = StreamState.Refused   # the stream state a hold with a reason ends in

    # ----------------------------------------------------------------- refusals

    def _refuse(self, message: str, *, status: str = "BadInvalidState", fault: bool = False) -> None:
        self.last_error = message
        if fault:
            self.state = PlcState.Fault
            self.fault_text = message
            self._loaded = False
            if self.ring is not None:
                self.stream_state = StreamState.Refused
        raise PlcRefused(message, status=status, fault=fault)

    # ----------------------------------------------------------------- upload

    def begin_upload(self, sample_count: int, cycle: float, now: float) -> None:
        """Start receiving a trajectory of ``sample_count`` samples at ``cycle`` [s].  Discards
        any loaded trajectory and clears a Fault.  Refused while the robot moves."""
        self.advance(now)
        if self.state in (PlcState.Running, PlcState.Stopping):
            self._refuse(f"BeginUpload: the robot is moving (state {self.state.name})")
        self._t_activity = now
        self.fault_text = ""
        self._loaded = False
        self.ring = None
        self.stream_state = StreamState.Off
        self.sample_count = 0
        self.uploaded_count = 0
        self.state = PlcState.Receiving
        n = int(sample_count)
        if n < 1:
            self._refuse(f"BeginUpload: sample count {n} must be at least 1",
                         status="BadInvalidArgument", fault=True)
        if n > self.p.capacity:
            self._refuse(f"BeginUpload: {n} samples exceed the capacity of {self.p.capacity}",
                         status="BadOutOfRange", fault=True)
        if not (math.isfinite(cycle) and math.isclose(cycle, self.p.cycle, rel_tol=1e-9)):
            self._refuse(f"BeginUpload: cycle {cycle!r} s does not match the PLC cycle {self.p.cycle!r} s",
                         status="BadInvalidArgument", fault=True)
        self.sample_count = n
        self._pos = np.zeros((n, AXIS_COUNT))
        self._vel = np.zeros((n, AXIS_COUNT))
        self._written = np.zeros(n, dtype=bool)

    def _samples(self, method: str, at: str, start: int, positions, velocities,
                 refuse: Callable[[str, str], None]) -> tuple[np.ndarray, np.ndarray]:
        """The (count, 5) positions and velocities of a WriteChunk / StreamWrite of the flat
        sample-major ``positions`` / ``velocities`` from sample ``start`` (``at``: "offset" or
        "index", as the method names it); ``refuse(message, status)`` for arrays of wrong or
        different lengths and for more than MaxChunkSamples."""
        p: np.ndarray = np.asarray(positions, dtype=float).ravel()
        v: np.ndarray = np.asarray(velocities, dtype=float).ravel()
        if p.size != v.size or p.size % AXIS_COUNT or p.size == 0:
            refuse(f"{method}: at {at} {start}, {p.size} positions and {v.size} velocities are not the "
                   f"same non-zero multiple of {AXIS_COUNT}", "BadInvalidArgument")
        count = p.size // AXIS_COUNT
        if count > self.p.max_chunk_samples:
            refuse(f"{method}: at {at} {start}, {count} samples exceed MaxChunkSamples "
                   f"{self.p.max_chunk_samples}", "BadInvalidArgument")
        return p.reshape(count, AXIS_COUNT), v.reshape(count, AXIS_COUNT)

    def write_chunk(self, offset: int, positions, velocities, now: float) -> None:
        """Store ``count`` samples at ``offset``: ``positions`` and ``velocities`` are flat
        sequences of 5 * count values, sample-major.  Any bad chunk faults the upload."""
        self.advance(now)
        if self.state != PlcState.Receiving:
            self._refuse(f"WriteChunk: no upload in progress (state {self.state.name})")
        self._t_activity = now
        def fault(message: str, status: str) -> None:
            self._refuse(message, status=status, fault=True)
        p, v = self._samples("WriteChunk", "offset", offset, positions, velocities, fault)
        count = p.shape[0]
        if offset < 0 or offset + count > self.sample_count:
            self._refuse(f"WriteChunk: samples {offset}..{offset + count - 1} are outside "
                         f"0..{self.sample_count - 1}", status="BadOutOfRange", fault=True)
        problem = _nonfinite("WriteChunk", offset, p, v)
        if problem:
            fault(problem, "BadInvalidArgument")
        sl = slice(offset, offset + count)
        self._pos[sl] = p
        self._vel[sl] = v
        self.uploaded_count += int(np.count_nonzero(~self._written[sl]))
        self._written[sl] = True

    def commit(self, crc: int, now: float) -> None:
        """Verify the upload is complete, matches ``crc`` (see ``crc32_of``) and stays within
        the machine limits; then the trajectory is Loaded.  Anything else faults."""
        self.advance(now)
        if self.state != PlcState.Receiving:
            self._refuse(f"Commit: no upload in progress (state {self.state.name})")
        n = self.sample_count
        if self.uploaded_count != n and "partial-upload-not-startable" not in self.p.breaks:
            missing = int(np.argmin(self._written))
            self._refuse(f"Commit: incomplete upload, {self.uploaded_count} of {n} samples "
                         f"written (first missing: {missing})", status="BadInvalidState", fault=True)
        actual = crc32_of(self._pos, self._vel)
        if actual != (int(crc) & 0xFFFFFFFF) and "upload-chunks-crc" not in self.p.breaks:
            self._refuse(f"Commit: CRC-32 mismatch: received 0x{int(crc) & 0xFFFFFFFF:08X}, "
                         f"buffer has 0x{actual:08X}", status="BadDataLost", fault=True)
        problem = self._limit_violation(self._pos, self._vel)
        if problem:
            self._refuse(f"Commit: {problem}", status="BadOutOfRange", fault=True)
        self._loaded = True
        self.state = PlcState.Loaded

    def _limit_violation(self, pos: np.ndarray, vel: np.ndarray, base: int = 0) -> str:
        """First limit the samples ``pos``, ``vel`` (n, 5) break, as text naming the sample
        (``base`` + its row); "" if none."""
        tol = self.p.limit_rtol
        lo = self.pmin - tol * np.maximum(1.0, np.abs(self.pmin))
        hi = self.pmax + tol * np.maximum(1.0, np.abs(self.pmax))
        vhi = self.vmax * (1.0 + tol)
        # (mask, values, limit, what, relation, sample offset of the values)
        checks: list[tuple[np.ndarray, np.ndarray, np.ndarray, str, str, int]] = [
            (pos < lo, pos, self.pmin, "position", "below the lower limit", 0),
            (pos > hi, pos, self.pmax, "position", "above the upper limit", 0),
            (np.abs(vel) > vhi, vel, self.vmax, "velocity", "beyond the limit +-", 0),
        ]
        dt = self.p.cycle
        if len(pos) > 1:
            # the drive's own step checks on consecutive setpoints: the velocity and the
            # acceleration they imply (a jump the velocities do not show)
            step = np.abs(np.diff(pos, axis=0)) / dt
            vstep = self.vmax * (1.0 + 1e-6) + self.amax * dt / 2
            checks.append((step > vstep, step, self.vmax,
                           "velocity from consecutive setpoints", "beyond the limit", 1))
        if len(pos) > 2:
            acc = np.abs(np.diff(pos, n=2, axis=0)) / (dt * dt)
            checks.append((acc > self.amax * (1.0 + self.p.step_rtol), acc, self.amax,
                           "acceleration from consecutive setpoints", "beyond the limit", 1))
        for mask, values, limit, what, relation, offset in checks:
            if mask.any():
                k, j = np.argwhere(mask)[0]
                return (f"{AXIS_NAMES[j]} {what} {values[k, j]:.6g} at sample {base + k + offset} is "
                        f"{relation} {limit[j]:.6g}")
        return ""

    # ----------------------------------------------------------------- streaming

    def begin_stream(self, cycle: float, now: float) -> None:
        """Start a stream (docs/plc-interface.md, "Streaming mode"): an empty ring, write index
        0, State Receiving, StreamState Filling.  Discards any loaded trajectory and clears a
        Fault.  Refused while the robot moves."""
        self.advance(now)
        if self.state in (PlcState.Running, PlcState.Stopping):
            self._refuse(f"BeginStream: the robot is moving (state {self.state.name})")
        self._t_activity = now
        self.fault_text = ""
        self._loaded = False
        self.sample_count = self.uploaded_count = 0
        self._pos = np.empty((0, AXIS_COUNT))
        self._vel = np.empty((0, AXIS_COUNT))
        self._written = np.zeros(0, dtype=bool)
        self.ring = Ring(self.p.stream_capacity)
        self.stream_state = StreamState.Filling
        self._stream_fault = StreamState.Refused
        self.state = PlcState.Receiving
        if not (math.isfinite(cycle) and math.isclose(cycle, self.p.cycle, rel_tol=1e-9)):
            self._refuse(f"BeginStream: cycle {cycle!r} s does not match the PLC cycle {self.p.cycle!r} s",
                         status="BadInvalidArgument", fault=True)

    def _refuse_stream(self, message: str, status: str) -> None:
        """A bad StreamWrite: before Start, Fault at once; while running, a feed hold along the
        buffered path, then Fault (``FaultText`` = ``message`` and where it stopped)."""
        if self.state == PlcState.Running:
            self.last_error = message
            self._stream_fault = StreamState.Refused
            self._begin_stop(self.p.stream_stop_time, message)
            raise PlcRefused(message, status=status, fault=True)
        self._refuse(message, status=status, fault=True)

    def stream_write(self, index: int, positions, velocities, crc: int, now: float) -> None:
        """Append ``count`` samples at absolute ``index`` (must be the write index): flat
        sample-major sequences of 5 * count values and their CRC-32 (``crc32_of``).  Refused
        without Fault: another index, a full ring, no stream taking samples.  Refused into a
        feed hold and Fault (:meth:`_refuse_stream`): a malformed write, a wrong CRC, a value
        beyond a limit or a step the drive's checks refuse (across the previous write too)."""
        self.advance(now)
        ring = self.ring
        if (ring is None or ring.end_index is not None
                or self.stream_state not in (StreamState.Filling, StreamState.Streaming)):
            ended = f", ended at {ring.end_index}" if ring is not None and ring.end_index else ""
            self._refuse(f"StreamWrite: no stream takes samples (state {self.state.name}, stream "
                         f"{self.stream_state.name}{ended})")
        assert ring is not None
        self._t_activity = now
        p, v = self._samples("StreamWrite", "index", index, positions, velocities, self._refuse_stream)
        count = p.shape[0]
        w = ring.write_index
        if index != w and "stream-ring" not in self.p.breaks:
            self._refuse(f"StreamWrite: Index {index} is not the write index {w}",
                         status="BadOutOfRange")
        free = ring.free(self.current_index if self.state == PlcState.Running else 0)
        if count > free:
            self._refuse(f"StreamWrite: the ring is full: {count} samples at {index}, {free} free "
                         f"(capacity {ring.capacity}, read index {self.current_index})",
                         status="BadOutOfRange")
        problem = _nonfinite("StreamWrite", index, p, v)
        if problem:
            self._refuse_stream(problem, "BadInvalidArgument")
        actual = crc32_of(p, v)
        if actual != (int(crc) & 0xFFFFFFFF):
            self._refuse_stream(f"StreamWrite: CRC-32 mismatch at index {index}: received "
                                f"0x{int(crc) & 0xFFFFFFFF:08X}, the samples have 0x{actual:08X}",
                                "BadDataLost")
        tp, tv = ring.tail(2)
        problem = self._limit_violation(np.vstack([tp, p]), np.vstack([tv, v]), base=w - tp.shape[0])
        if problem:
            self._refuse_stream(f"StreamWrite: {problem}", "BadOutOfRange")
        ring.write(p, v)
        self.sample_count = self.uploaded_count = ring.write_index

    def end_stream(self, final_count: int, now: float) -> None:
        """Mark the end of the stream: ``final_count`` must be the samples written.  The PLC then
        runs to the final sample (Done) and no longer holds on a dry ring."""
        self.advance(now)
        ring = self.ring
        if (ring is None or ring.end_index is not None
                or self.stream_state not in (StreamState.Filling, StreamState.Streaming)):
            self._refuse(f"EndStream: no stream to end (state {self.state.name}, stream "
                         f"{self.stream_state.name})")
        assert ring is not None
        if final_count != ring.write_index or final_count < 1:
            self._refuse(f"EndStream: FinalCount {final_count} is not the {ring.write_index} samples "
                         f"written", status="BadOutOfRange")
        ring.end_index = int(final_count)
        if self.state == PlcState.Running:
            self.stream_state = StreamState.Ending

    def _start_stream(self, now: float) -> None:
        ring = self.ring
        assert ring is not None
        low = self.p.low_water
        if ring.write_index == 0 or (ring.end_index is None and ring.ahead(0) <= low):
            self._refuse(f"Start: the stream holds {ring.write_index} samples; it needs more than "
                         f"{low + 1} (the low-water mark {low} after the first) or EndStream")
        first = ring.samples(np.zeros(1, dtype=np.int64))[0][0]
        self._place(first)
        if self._trace_p.shape[0] < ring.capacity:
            self._trace_p = np.empty((ring.capacity, AXIS_COUNT))
            self._trace_v = np.empty((ring.capacity, AXIS_COUNT))
        self._begin_run(first, now)
        self.stream_state = StreamState.Streaming if ring.end_index is None else StreamState.Ending
        self._advance_stream(now)

    # ----------------------------------------------------------------- execution

    def _place(self, first: np.ndarray) -> None:
        """The first-sample rule at Start: refuse (Fault) a first sample further than the start
        tolerance, or (no tolerance) place the simulated axes at it."""
        if self.p.start_tolerance is not None:
            off = np.abs(self.actual_positions - first)
            if (off > self.p.start_tolerance).any():
                j = int(np.argmax(off))
                self._refuse(f"Start: {AXIS_NAMES[j]} is {off[j]:.6g} away from the first "
                             f"sample (tolerance {self.p.start_tolerance:g})", fault=True)
        else:
            self.actual_positions = first.copy()
            self.actual_velocities = np.zeros(AXIS_COUNT)
        self._placed = True

    def _begin_run(self, first: np.ndarray, now: float) -> None:
        self._trace_p[0] = self.actual_positions
        self._trace_v[0] = self.actual_velocities
        self.trace_count = 1
        self._t0 = now
        self._k = 0
        self._r_last = first.copy()
        self.current_index = 0
        self.state = PlcState.Running

    def start(self, now: float) -> None:
        """Run the loaded trajectory from sample 0.  Refused (and Fault) unless a complete,
        verified trajectory is loaded; refused without Fault while the robot moves."""
        self.advance(now)
        if self.state in (PlcState.Running, PlcState.Stopping):
            self._refuse(f"Start: already moving (state {self.state.name})")
        if (self.ring is not None and self.state == PlcState.Receiving
                and self.stream_state == StreamState.Filling):
            self._start_stream(now)
            return
        if self.state not in STARTABLE or not self._loaded:
            if self.state == PlcState.Fault:
                reason = f"PLC in Fault ({self.fault_text})"
            elif self.state == PlcState.Receiving:
                reason = (f"upload not committed ({self.uploaded_count} of {self.sample_count} "
                          f"samples received)")
            else:
                reason = f"no trajectory loaded (state {self.state.name})"
            self._refuse(f"Start: {reason}", fault=self.state != PlcState.Fault)
        first = self._pos[0]
        self._place(first)
        n = self.sample_count
        cap = n + max(self._stop_cycles, int(math.ceil(self.p.watchdog_stop_time / self.p.cycle))) + 1
        if self._trace_p.shape[0] < cap:
            self._trace_p = np.empty((cap, AXIS_COUNT))
            self._trace_v = np.empty((cap, AXIS_COUNT))
        self._begin_run(first, now)
        if n == 1:
            self._finish(PlcState.Done, self._t0)
            self.advance(now)

    def stop(self, now: float) -> None:
        """Controlled stop: the path speed ramps down to zero over ``stop_time`` along the path,
        then Stopped (or Done if the end comes first).  A no-op when not running."""
        self.advance(now)
        if self.state != PlcState.Running:
            return
        self._begin_stop(self.p.stop_time if self.ring is None else self.p.stream_stop_time, "")
        self.advance(now)

    def watchdog_stop(self, now: float, reason: str) -> bool:
        """The watchdog's stop: the path speed ramps 1 -> 0 along the path over
        ``watchdog_stop_time``, then Fault with ``FaultText`` = ``reason`` and where it stopped
        (Done if the path ends first).  ``LastError`` says ``reason`` from the trip on.  Only
        while Running (a Stop under way is left to finish); returns whether it tripped."""
        self.advance(now)
        if self.state != PlcState.Running:
            return False
        self.last_error = reason
        self._stream_fault = StreamState.Stopped
        self.watchdog_trips.append((now, self._k, reason))
        self._begin_stop(self.p.watchdog_stop_time, reason)
        self.advance(now)
        return True

    def _begin_stop(self, duration: float, reason: str) -> None:
        self._k_stop = self._k
        self._u_stop = float(self._k)
        self._stop_T = duration
        self._stop_n = int(math.ceil(duration / self.p.cycle - 1e-9))
        self._stop_reason = reason
        if self.ring is not None:
            self.stream_state = StreamState.Holding
        if self._stop_n == 0:
            self._end_stop(self._t0 + self._k * self.p.cycle)
            return
        self.state = PlcState.Stopping

    def _end_stop(self, t_end: float) -> None:
        if self.ring is not None:
            self.stream_state = self._stream_fault if self._stop_reason else StreamState.Stopped
            self._loaded = False        # a ring cannot be started again from its sample 0
        if self._stop_reason:
            self.fault_text = self.last_error = (f"{self._stop_reason}; stopped along the path at "
                                                 f"sample {self.current_index}")
            self._finish(PlcState.Fault, t_end)
            self._loaded = False
        else:
            self._finish(PlcState.Stopped, t_end)

    def abort(self, now: float) -> None:
        """Immediate stop: the reference freezes where it is, the trajectory is discarded, any
        Fault is cleared; state Idle.  The trace of the run so far stays readable."""
        self.advance(now)
        if self.state in (PlcState.Running, PlcState.Stopping):
            self._r_hold = self._r_last.copy()
            self._t_last = self._t0 + self._k * self.p.cycle
        self.state = PlcState.Idle
        self.fault_text = ""
        self._loaded = False
        self.ring = None
        self.stream_state = StreamState.Off
        self.sample_count = 0
        self.uploaded_count = 0
        self._written = np.zeros(0, dtype=bool)
        self.advance(now)

    def _finish(self, state: PlcState, t_end: float) -> None:
        self.state = state
        self._r_hold = self._r_last.copy()
        self._t_last = t_end

    def advance(self, now: float) -> None:
        """Process every cycle up to ``now``; update the actual values; time out a stalled
        upload."""
        if self.state == PlcState.Running:
            self._advance_running(now)
        if self.state == PlcState.Stopping:
            self._advance_stopping(now)
        if self.state not in (PlcState.Running, PlcState.Stopping) and now > self._t_last:
            self.actual_positions, self.actual_velocities = self.servo.hold(
                self.actual_positions, self._r_hold, now - self._t_last)
            self._t_last = now
        if (self.state == PlcState.Receiving and self.p.upload_timeout is not None
                and now - self._t_activity > self.p.upload_timeout):
            self.last_error = self.fault_text = (
                f"upload timed out: nothing received for {self.p.upload_timeout:g} s "
                f"({self.uploaded_count} of {self.sample_count} samples)")
            self.state = PlcState.Fault
            self._loaded = False
            if self.ring is not None:
                self.stream_state = StreamState.Refused

    def _target_cycle(self, now: float) -> int:
        return int(math.floor((now - self._t0) / self.p.cycle + 1e-9))

    def _record(self, y: np.ndarray, v: np.ndarray) -> None:
        n = self.trace_count
        m = y.shape[0]
        if n + m > self._trace_p.shape[0]:       # a stream: the trace grows with the run
            cap = max(2 * self._trace_p.shape[0], n + m)
            for name in ("_trace_p", "_trace_v"):
                grown = np.empty((cap, AXIS_COUNT))
                grown[:n] = getattr(self, name)[:n]
                setattr(self, name, grown)
        self._trace_p[n:n + m] = y
        self._trace_v[n:n + m] = v
        self.trace_count = n + m
        self.actual_positions = y[-1].copy()
        self.actual_velocities = v[-1].copy()

    def _advance_running(self, now: float) -> None:
        if self.ring is not None:
            self._advance_stream(now)
            return
        last = self.sample_count - 1
        target = min(self._target_cycle(now), last)
        if target <= self._k:
            return
        k0 = self._k
        r = self._pos[k0 + 1:target + 1]
        y, v = self.servo.run(self.actual_positions, self._pos[k0], r, self._vel[k0 + 1:target + 1])
        self._record(y, v)
        self._k = target
        self._r_last = r[-1].copy()
        self.current_index = target
        if target == last:
            self._finish(PlcState.Done, self._t0 + last * self.p.cycle)

    def _advance_stream(self, now: float) -> None:
        """Run the ring up to ``now``: to the final sample (Done) once ended; else up to the
        trip cycle, the one that leaves exactly LowWater samples ahead, and past it into the
        feed hold (underrun) when no sample came in time."""
        ring = self.ring
        assert ring is not None
        low, end = self.p.low_water, ring.end_index
        cycle_now = self._target_cycle(now)
        last = end - 1 if end is not None else ring.write_index - 1 - low
        target = min(cycle_now, last)
        if target > self._k:
            r, v = ring.samples(np.arange(self._k + 1, target + 1))
            y, vy = self.servo.run(self.actual_positions, self._r_last, r, v)
            self._record(y, vy)
            self._k = target
            self._r_last = r[-1].copy()
            self.current_index = target
        if end is not None and self._k >= end - 1:
            self.stream_state = StreamState.Ended
            self._finish(PlcState.Done, self._t0 + self._k * self.p.cycle)
        elif end is None and cycle_now > last and "stream-underrun" in self.p.breaks:
            self.stream_state = StreamState.Ended      # the broken PLC: stops dead, calls it done
            self._finish(PlcState.Done, self._t0 + self._k * self.p.cycle)
        elif end is None and cycle_now > last:
            reason = (f"stream underrun: {ring.ahead(self._k)} samples ahead at sample {self._k} "
                      f"(low-water mark {low}), {ring.write_index} written, no EndStream")
            self.last_error = reason
            self._stream_fault = StreamState.Underrun
            self._begin_stop(self.p.stream_stop_time, reason)
            self.advance(now)

    def _advance_stream_hold(self, now: float) -> None:
        """The feed hold of a stream (services/plc_sim/feed_hold.py) up to ``now``."""
        ring = self.ring
        assert ring is not None
        dt, T = self.p.cycle, self._stop_T
        k_end = self._k_stop + hold_cycles(T, dt)
        target = min(self._target_cycle(now), k_end)
        if target <= self._k:
            return
        k = np.arange(self._k + 1, target + 1)
        last = ring.write_index - 1
        r, v, u = hold_setpoints(ring.samples, self._k_stop, k - self._k_stop, T, dt, last=last)
        y, vy = self.servo.run(self.actual_positions, self._r_last, r, v)
        self._record(y, vy)
        self._k = int(k[-1])
        self._r_last = r[-1].copy()
        self.current_index = int(min(math.floor(u[-1] + 1e-9), last))
        if ring.end_index is not None and u[-1] >= last:
            self.stream_state = StreamState.Ended
            self._finish(PlcState.Done, self._t0 + self._k * dt)
        elif self._k >= k_end:
            self._end_stop(self._t0 + self._k * dt)

    def _advance_stopping(self, now: float) -> None:
        if self.ring is not None:
            self._advance_stream_hold(now)
            return
        dt, T = self.p.cycle, self._stop_T
        last = self.sample_count - 1
        k_end = self._k_stop + self._stop_n
        target = min(self._target_cycle(now), k_end)
        if target <= self._k:
            return
        k = np.arange(self._k + 1, target + 1)
        tau = np.minimum((k - self._k_stop) * dt, T)
        # path index: integral of the half-cosine speed ramp 0.5 (1 + cos(pi t / T))
        u = self._u_stop + (0.5 * tau + T / (2 * math.pi) * np.sin(math.pi * tau / T)) / dt
        rate = 0.5 * (1.0 + np.cos(math.pi * tau / T))
        reached_end = u >= last
        if reached_end.any():
            m = int(np.argmax(reached_end)) + 1
            k, u, rate = k[:m], np.minimum(u[:m], last), rate[:m]
        i0 = np.minimum(np.floor(u).astype(np.int64), max(last - 1, 0))
        i1 = np.minimum(i0 + 1, last)
        w = (u - i0)[:, None]
        r = self._pos[i0] + w * (self._pos[i1] - self._pos[i0])
        v_cmd = (self._vel[i0] + w * (self._vel[i1] - self._vel[i0])) * rate[:, None]
        y, v = self.servo.run(self.actual_positions, self._r_last, r, v_cmd)
        self._record(y, v)
        self._k = int(k[-1])
        self._r_last = r[-1].copy()
        self.current_index = int(min(math.floor(u[-1] + 1e-9), last))
        if u[-1] >= last:
            self.current_index = last
            self._finish(PlcState.Done, self._t0 + self._k * dt)
        elif self._k >= k_end:
            self._end_stop(self._t0 + self._k * dt)

    # ----------------------------------------------------------------- trace

    def read_trace(self, offset: int, count: int) -> tuple[np.ndarray, np.ndarray]:
        """Recorded actual positions and velocities of cycles offset..offset+count-1 of the
        last run, each (count, 5).  Count is clipped to what was recorded."""
        if count > self.p.max_chunk_samples:
            self._refuse(f"ReadTrace: {count} samples exceed MaxChunkSamples "
                         f"{self.p.max_chunk_samples}", status="BadInvalidArgument")
        if offset < 0 or (offset > self.trace_count):
            self._refuse(f"ReadTrace: offset {offset} is beyond the {self.trace_count} recorded "
                         f"cycles", status="BadOutOfRange")
        end = min(offset + max(count, 0), self.trace_count)
        return self._trace_p[offset:end], self._trace_v[offset:end]

    @property
    def trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        """The buffer (positions, velocities), each (SampleCount, 5)."""
        return self._pos, self._vel
