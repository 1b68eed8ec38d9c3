"""Telemetry log (.tlog) writer: every frame sent and received, in simulated time.

Format (as MAVProxy/QGC write it, read by pymavlink's ``mavlogdump.py`` and
MAVExplorer): for each frame, an 8-byte big-endian unsigned timestamp in
microseconds since the Unix epoch, then the raw MAVLink frame bytes.

The timestamp is ``(SIM_EPOCH_UNIX_S + now_s) * 1e6``: simulated time from a fixed
epoch, so a lockstep run writes the same log every time (bar signature bytes,
whose timestamps follow the wall clock, see ``signing``).
"""

from __future__ import annotations

import math
import struct
from pathlib import Path
from typing import BinaryIO

from sitl_sim.mavlink.telemetry import SIM_EPOCH_UNIX_S

_TS = struct.Struct(">Q")
BUFFER_BYTES = 1 << 16
"""Records are gathered in memory and written to the file in pieces of about this size."""


class TlogWriter:
    """Appends timestamped frames to one .tlog file (buffered; ``flush``, ``close`` write out).

    The records are kept in one in-memory buffer, written to the file once it holds
    ``BUFFER_BYTES``; the timestamp of the last ``now_s`` is reused while it does not
    change (every frame of a publish call has the same one).
    """

    def __init__(self, path: str | Path, epoch_unix_s: float = SIM_EPOCH_UNIX_S) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._epoch_us = round(epoch_unix_s * 1e6)
        self._f: BinaryIO | None = open(self.path, "wb")  # noqa: SIM115 (closed in close())
        self._buf = bytearray()
        self._stamp_now_s = math.nan
        """simulated time [s] of ``_stamp`` (NaN: none yet)"""
        self._stamp = b""
        """the packed timestamp of ``_stamp_now_s``"""
        self.frames = 0

    def write(self, now_s: float, frame: bytes | bytearray) -> None:
        """Log one raw frame at simulated time ``now_s`` [s]."""
        if self._f is None:
            return
        if now_s != self._stamp_now_s:
            self._stamp = _TS.pack(self._epoch_us + max(0, round(now_s * 1e6)))
            self._stamp_now_s = now_s
        buf = self._buf
        buf += self._stamp
        buf += frame
        self.frames += 1
        if len(buf) >= BUFFER_BYTES:
            self._f.write(buf)
            buf.clear()

    def write_frames(self, now_s: float, frames: list[bytes]) -> None:
        """Log raw frames, in order, all at simulated time ``now_s`` [s] (``write`` of each)."""
        if self._f is None:
            return
        if now_s != self._stamp_now_s:
            self._stamp = _TS.pack(self._epoch_us + max(0, round(now_s * 1e6)))
            self._stamp_now_s = now_s
        stamp = self._stamp
        buf = self._buf
        buf += stamp
        buf += stamp.join(frames)
        self.frames += len(frames)
        if len(buf) >= BUFFER_BYTES:
            self._f.write(buf)
            buf.clear()

    def flush(self) -> None:
        """Write the buffered records to the file and flush it."""
        if self._f is not None:
            self._write_out(self._f)
            self._f.flush()

    def close(self) -> None:
        if self._f is not None:
            self._write_out(self._f)
            self._f.close()
            self._f = None

    def _write_out(self, f: BinaryIO) -> None:
        if self._buf:
            f.write(self._buf)
            self._buf.clear()
