"""MAVLink 2 signing, shared by the SITL, the companion's autopilot link and the swarm link.

Keys: a key file holding 64 hex characters is the 32-byte key itself; any other file
content is a passphrase and the key is SHA-256 of its stripped text (as MAVProxy's
``signing setup <passphrase>``).

Incoming frames: :class:`FrameVerifier` checks the signature trailer of a raw frame
(link_id, 48-bit timestamp in 10 us units since 2015-01-01, first 6 bytes of
SHA-256(key + frame without the last 6 bytes)) and rejects replays and stale new
streams, with one :class:`Verdict` per reason. Pure: no pymavlink, no sockets; the
callers feed it frames their parser has already CRC-checked.
"""

from __future__ import annotations

import hashlib
import re
import time
from enum import StrEnum
from pathlib import Path

_HEX64 = re.compile(r"^[0-9a-fA-F]{64}$")


class SigningError(ValueError):
    """A key file that cannot be used (missing, empty)."""


def key_from_text(text: str) -> bytes:
    """The 32-byte key of a key file's text (64 hex chars, else SHA-256 of the stripped text)."""
    s = text.strip()
    if not s:
        raise SigningError("signing key file is empty")
    if _HEX64.match(s):
        return bytes.fromhex(s)
    return hashlib.sha256(s.encode("utf-8")).digest()


def load_key(path: str | Path) -> bytes:
    """Read a key file (see module doc); SigningError names the file on failure."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise SigningError(f"cannot read signing key file {p}: {e}") from e
    try:
        return key_from_text(text)
    except SigningError as e:
        raise SigningError(f"{p}: {e}") from e


# --- incoming-frame verification (pure: bytes in, verdict out) --------------------------

SIGNING_EPOCH_UNIX_S = 1_420_070_400
"""2015-01-01T00:00:00Z, the signing timestamp's origin [s since the Unix epoch]."""
NEW_STREAM_WINDOW = 6_000_000
"""A new stream may be at most 60 s (in 10 us units) behind our timestamp."""
SIGNATURE_LEN = 13
"""Signature trailer of a signed MAVLink 2 frame: link_id (1), timestamp (6), sig (6) [bytes]."""
IFLAG_SIGNED = 0x01
"""MAVLink 2 incompat flag of a signed frame."""
MAGIC_V2 = 0xFD


def wall_timestamp() -> int:
    """Signing timestamp now: wall clock in 10 us units since 2015-01-01."""
    return int((time.time() - SIGNING_EPOCH_UNIX_S) * 100_000)


def is_signed(frame: bytes | bytearray) -> bool:
    """True if ``frame`` is a MAVLink 2 frame with the signed flag and room for a trailer."""
    return len(frame) > SIGNATURE_LEN and frame[0] == MAGIC_V2 and bool(frame[2] & IFLAG_SIGNED)


def signature_timestamp(frame: bytes | bytearray) -> int:
    """The signing timestamp of a signed frame [10 us units since 2015-01-01]."""
    return int.from_bytes(frame[-12:-6], "little")


class Verdict(StrEnum):
    """What the signature check decided for one incoming frame."""

    OFF = "off"
    """signing disabled: accepted"""
    GOOD = "good"
    UNSIGNED_ALLOWED = "unsigned_allowed"
    UNSIGNED = "unsigned"
    BAD_SIGNATURE = "bad_signature"
    REPLAY = "replay"
    STALE = "stale"

    @property
    def accepted(self) -> bool:
        return self in (Verdict.OFF, Verdict.GOOD, Verdict.UNSIGNED_ALLOWED)


class FrameVerifier:
    """Verifies incoming frames against one key and the last timestamp of every stream.

    Works on complete raw frames (CRC already checked by the parser), so each reason is
    told apart and a forged frame cannot advance a stream's timestamp:

    - no key: every frame is accepted (``OFF``);
    - unsigned: ``UNSIGNED_ALLOWED`` for a message id in ``unsigned_ok``, else ``UNSIGNED``;
    - bad signature: ``BAD_SIGNATURE`` (``UNSIGNED_ALLOWED`` for ``unsigned_ok`` ids);
    - replay: a timestamp not above the last good one of (link_id, sysid, compid);
    - stale: a new stream more than 60 s (``NEW_STREAM_WINDOW``) behind ``now_timestamp``.

    Args:
        key: the 32-byte secret key, or None (signing off).
        unsigned_ok: message ids accepted without a (valid) signature.
    """

    def __init__(self, key: bytes | None, unsigned_ok: frozenset[int] = frozenset()) -> None:
        self.key = key
        self.unsigned_ok = unsigned_ok
        self._streams: dict[tuple[int, int, int], int] = {}

    def reset(self, key: bytes | None) -> None:
        """Use ``key`` (None: off) and forget every stream's timestamp."""
        self.key = key
        self._streams.clear()

    def check(
        self, frame: bytes | bytearray, msgid: int, sysid: int, compid: int, now_timestamp: int
    ) -> Verdict:
        """Verify one complete frame; ``now_timestamp`` is our current signing timestamp."""
        if self.key is None:
            return Verdict.OFF
        if not is_signed(frame):
            return Verdict.UNSIGNED_ALLOWED if msgid in self.unsigned_ok else Verdict.UNSIGNED
        link_id = frame[-13]
        ts = signature_timestamp(frame)
        digest = hashlib.sha256(self.key + bytes(frame[:-6])).digest()[:6]
        if digest != bytes(frame[-6:]):
            if msgid in self.unsigned_ok:
                return Verdict.UNSIGNED_ALLOWED
            return Verdict.BAD_SIGNATURE
        stream = (link_id, sysid, compid)
        last = self._streams.get(stream)
        if last is not None:
            if ts <= last:
                return Verdict.REPLAY
        elif ts + NEW_STREAM_WINDOW < now_timestamp:
            return Verdict.STALE
        self._streams[stream] = ts
        return Verdict.GOOD
