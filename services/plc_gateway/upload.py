"""Pure helpers of the trajectory upload (numpy only): validation, chunking, checksum, sizes.

The wire format and the checksum are defined in :mod:`shared.plc_interface`
(``as_wire_arrays``, ``crc32_of``); this module cuts a trajectory into WriteChunk payloads.
"""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from shared.plc_interface import AXIS_COUNT, SAMPLE_BYTES, as_wire_arrays, crc32_of

__all__ = ["Chunk", "UploadPlan", "plan_upload", "iter_chunks", "chunk_samples_for_message",
           "crc32_of", "as_wire_arrays", "unflatten"]

#: Room left in an OPC UA message for headers, the request, padding and signature [bytes].
MESSAGE_OVERHEAD = 4096


@dataclass(frozen=True)
class Chunk:
    """One WriteChunk: samples ``offset .. offset + count - 1`` as flat sample-major lists of
    5 * count floats (what an OPC UA Double[] variant carries)."""

    offset: int
    count: int
    positions: list[float]
    velocities: list[float]


@dataclass(frozen=True)
class UploadPlan:
    """A validated trajectory ready to send: arrays (N, 5) float64, its CRC-32 and chunking."""

    positions: np.ndarray
    velocities: np.ndarray
    crc32: int
    chunk_samples: int

    @property
    def sample_count(self) -> int:
        return int(self.positions.shape[0])

    @property
    def chunk_count(self) -> int:
        return -(-self.sample_count // self.chunk_samples)

    @property
    def payload_bytes(self) -> int:
        """Bytes of trajectory data (positions + velocities, float64)."""
        return self.sample_count * SAMPLE_BYTES


def plan_upload(positions: np.ndarray, velocities: np.ndarray, chunk_samples: int) -> UploadPlan:
    """Validate (shape (N, 5), finite; ``ValueError`` otherwise), checksum and plan chunks."""
    if int(chunk_samples) < 1:
        raise ValueError(f"chunk size must be at least 1 sample, got {chunk_samples!r}")
    p, v = as_wire_arrays(positions, velocities)
    return UploadPlan(p, v, crc32_of(p, v), int(chunk_samples))


def iter_chunks(plan: UploadPlan) -> Iterator[Chunk]:
    """The WriteChunk payloads in order.  Each is built only when needed (``tolist`` of a
    contiguous slice: one C loop, no per-sample Python work)."""
    n, c = plan.sample_count, plan.chunk_samples
    for offset in range(0, n, c):
        end = min(offset + c, n)
        yield Chunk(offset, end - offset,
                    plan.positions[offset:end].reshape(-1).tolist(),
                    plan.velocities[offset:end].reshape(-1).tolist())


def chunk_samples_for_message(max_message_size: int) -> int:
    """Largest chunk [samples] whose WriteChunk request fits a negotiated OPC UA
    ``max_message_size`` [bytes] (0 = unlimited: returns a very large number)."""
    if max_message_size <= 0:
        return 1 << 30
    room = int(max_message_size) - MESSAGE_OVERHEAD
    # 2 arrays x (5 doubles per sample) + a 4-byte length each
    return max(1, room // SAMPLE_BYTES)


def unflatten(values: list[float] | None) -> np.ndarray:
    """A flat sample-major list of 5 * count floats as an array (count, 5)."""
    arr = np.asarray(values if values is not None else [], dtype=float)
    if arr.size % AXIS_COUNT:
        raise ValueError(f"{arr.size} values are not a multiple of {AXIS_COUNT}")
    return arr.reshape(-1, AXIS_COUNT)


def smooth_test_trajectory(limits, samples: int, cycle: float, *, speed: float = 0.5,
                           amplitude: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """A smooth machine trajectory inside ``limits`` (:class:`MachineLimits`) for tests and
    benchmarks: per axis a sine about the centre of the position box with ``amplitude`` times
    its half width and a peak speed of ``speed`` times the velocity limit (frequency capped at
    2 Hz).  Returns positions and velocities (samples, 5) at k * cycle."""
    lo = np.asarray(limits.position_min, dtype=float)
    hi = np.asarray(limits.position_max, dtype=float)
    vmax = np.asarray(limits.velocity_max, dtype=float)
    centre, amp = 0.5 * (lo + hi), amplitude * 0.5 * (hi - lo)
    w = np.minimum(speed * vmax / amp, 2 * np.pi * 2.0)
    phase = np.arange(AXIS_COUNT) * 0.7
    t = np.arange(samples)[:, None] * cycle
    arg = w * t + phase
    return centre + amp * np.sin(arg), amp * w * np.cos(arg)
