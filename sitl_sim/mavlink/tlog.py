"""Telemetry log (.tlog) writer: every frame sent and received, in simulated time.

Format (as MAVProxy/QGC write it, read by pymavlink's ``mavlogdump.py`` and
MAVExplorer): for each frame, an 8-byte big-endian unsigned timestamp in
microseconds since the Unix epoch, then the raw MAVLink frame bytes.

The timestamp is ``(SIM_EPOCH_UNIX_S + now_s) * 1e6``: simulated time from a fixed
epoch, so a lockstep run writes the same log every time (bar signature bytes,
whose timestamps follow the wall clock, see ``signing``).
"""

from __future__ import annotations

import struct
from pathlib import Path
from typing import BinaryIO

from sitl_sim.mavlink.telemetry import SIM_EPOCH_UNIX_S

_TS = struct.Struct(">Q")


class TlogWriter:
    """Appends timestamped frames to one .tlog file (buffered; ``close`` flushes)."""

    def __init__(self, path: str | Path, epoch_unix_s: float = SIM_EPOCH_UNIX_S) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._epoch_us = round(epoch_unix_s * 1e6)
        self._f: BinaryIO | None = open(self.path, "wb")  # noqa: SIM115 (closed in close())
        self.frames = 0

    def write(self, now_s: float, frame: bytes | bytearray) -> None:
        """Log one raw frame at simulated time ``now_s`` [s]."""
        if self._f is None:
            return
        t_us = self._epoch_us + max(0, round(now_s * 1e6))
        self._f.write(_TS.pack(t_us))
        self._f.write(frame)
        self.frames += 1

    def flush(self) -> None:
        if self._f is not None:
            self._f.flush()

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None
