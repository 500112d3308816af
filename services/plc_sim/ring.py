"""The streaming mode's ring buffer of setpoints (pure numpy), docs/plc-interface.md
"Streaming mode".

Samples carry absolute indices 0, 1, 2, ... since BeginStream; sample i lives in slot
``i % capacity``.  ``write_index`` is the number of samples written (the next write's index);
the PLC's read index is the sample it commands.  A slot is free again once the read index has
passed its sample, so at most ``capacity`` samples from the read index on are held.
"""
from __future__ import annotations

import numpy as np

from shared.plc_interface import AXIS_COUNT


class Ring:
    """``capacity`` samples of 5 machine positions and velocities."""

    def __init__(self, capacity: int) -> None:
        if capacity < 2:
            raise ValueError(f"a ring needs at least 2 slots, got {capacity!r}")
        self.capacity = int(capacity)
        self._pos = np.zeros((self.capacity, AXIS_COUNT))
        self._vel = np.zeros((self.capacity, AXIS_COUNT))
        self.write_index = 0
        self.end_index: int | None = None

    def free(self, read_index: int) -> int:
        """Samples a write may add while sample ``read_index`` is commanded."""
        return self.capacity - (self.write_index - read_index)

    def ahead(self, read_index: int) -> int:
        """Samples buffered after the commanded one."""
        return self.write_index - 1 - read_index

    def write(self, positions: np.ndarray, velocities: np.ndarray) -> None:
        """Append (count, 5) positions and velocities at ``write_index`` (the caller checked
        the room with :meth:`free`)."""
        count = positions.shape[0]
        slots = (self.write_index + np.arange(count)) % self.capacity
        self._pos[slots] = positions
        self._vel[slots] = velocities
        self.write_index += count

    def tail(self, count: int) -> tuple[np.ndarray, np.ndarray]:
        """The last ``count`` samples written (fewer at the start), each (m, 5)."""
        start = max(self.write_index - count, 0)
        return self.samples(np.arange(start, self.write_index))

    def samples(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities (len(idx), 5) of the absolute sample indices ``idx``,
        clipped to the samples written (a hold interpolating at the last sample reads it)."""
        i = np.clip(np.asarray(idx, dtype=np.int64), 0, max(self.write_index - 1, 0)) % self.capacity
        return self._pos[i], self._vel[i]
