"""A .tlog writer for the swarm link: every frame sent and received.

Format (pymavlink's ``mavlogfile``, read by ``mavlogdump.py`` and MAVExplorer): per
frame, an 8-byte big-endian Unix time in microseconds (wall clock), then the raw frame.
"""

from __future__ import annotations

import struct
import time
from pathlib import Path
from typing import BinaryIO

_TS = struct.Struct(">Q")


class TlogFile:
    """Appends timestamped frames to one file (buffered; :meth:`close` flushes)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)
        self._f: BinaryIO | None = path.open("wb")
        self.frames = 0

    def write(self, frame: bytes | bytearray) -> None:
        """Log one raw frame at the wall clock's current time."""
        if self._f is None:
            return
        self._f.write(_TS.pack(int(time.time() * 1e6)))
        self._f.write(frame)
        self.frames += 1

    def write_frames(self, frames: list[bytes]) -> None:
        """Log raw frames (one datagram's) in one write, all at the wall clock's time."""
        if self._f is None or not frames:
            return
        stamp = _TS.pack(int(time.time() * 1e6))
        self._f.write(stamp + stamp.join(frames))
        self.frames += len(frames)

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None
