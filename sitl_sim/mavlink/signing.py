"""MAVLink 2 message signing for one vehicle (checklist section 8).

Key: a file holding 64 hex characters is the 32-byte key itself; any other file
content is a passphrase and the key is SHA-256 of its stripped text (as MAVProxy's
``signing setup <passphrase>``).

Outgoing: every frame is signed through pymavlink's encoder (``mav.signing``:
``secret_key``, ``sign_outgoing``, ``link_id``, ``timestamp``). ``link_id`` is the
link's index (0 API, 1 GCS), as PX4 uses its instance number. The timestamp is
pymavlink's convention, the wall clock in 10 us units since 2015-01-01, then +1
per frame; it only has to increase, so wall-clock time is fine even in lockstep
(it is the one non-deterministic byte range in a signed tlog).

Incoming: verified here on the raw frame (the parser's own check is off), so each
reason is counted separately and a forged frame cannot advance a stream's
timestamp (pymavlink records the timestamp before comparing signatures):

- unsigned: accepted only for RADIO_STATUS, RADIO, ADSB_VEHICLE and COLLISION;
- bad signature: dropped;
- replay: a timestamp not above the last good one for (link_id, sysid, compid);
- stale: a new stream more than 60 s behind our timestamp.

``SETUP_SIGNING`` (256) changes the key at run time; an all-zero key with a zero
timestamp disables signing. When signing is on, only a signed SETUP_SIGNING gets
here, so disabling needs the current key (PX4 behaviour).
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from uavcore.signing import SigningError, key_from_text, load_key  # noqa: F401 (re-exported)

SIGNING_EPOCH_UNIX_S = 1_420_070_400
"""2015-01-01T00:00:00Z, the signing timestamp's origin."""
NEW_STREAM_WINDOW = 6_000_000
"""A new stream may be at most 60 s (in 10 us units) behind our timestamp."""
ALWAYS_UNSIGNED_OK = frozenset(
    {
        mavlink2.MAVLINK_MSG_ID_RADIO_STATUS,
        mavlink2.MAVLINK_MSG_ID_RADIO,
        mavlink2.MAVLINK_MSG_ID_ADSB_VEHICLE,
        mavlink2.MAVLINK_MSG_ID_COLLISION,
    }
)
SIGNATURE_LEN = 13
IFLAG_SIGNED = 0x01


def wall_timestamp() -> int:
    """Signing timestamp now: wall clock in 10 us units since 2015-01-01."""
    return int((time.time() - SIGNING_EPOCH_UNIX_S) * 100_000)


@dataclass(frozen=True)
class SigningConfig:
    """Signing for one vehicle.

    Attributes:
        key: the 32-byte secret key.
    """

    key: bytes

    def __post_init__(self) -> None:
        if len(self.key) != 32:
            raise SigningError(f"signing key must be 32 bytes, got {len(self.key)}")

    @staticmethod
    def from_file(path: str | Path) -> SigningConfig:
        return SigningConfig(load_key(path))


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


class SigningState:
    """The vehicle's key, outgoing timestamp and per-stream incoming timestamps."""

    def __init__(self, config: SigningConfig | None) -> None:
        self.key: bytes | None = config.key if config is not None else None
        self.timestamp = wall_timestamp()
        self._streams: dict[tuple[int, int, int], int] = {}
        self._encoders: list[tuple[mavlink2.MAVLink, int]] = []

    @property
    def enabled(self) -> bool:
        return self.key is not None

    def attach(self, mav: mavlink2.MAVLink, link_id: int) -> None:
        """Make ``mav`` sign its output with this state (now and after key changes)."""
        self._encoders.append((mav, link_id))
        self._apply(mav, link_id)

    def _apply(self, mav: mavlink2.MAVLink, link_id: int) -> None:
        mav.signing.link_id = link_id & 0xFF
        if self.key is None:
            mav.signing.secret_key = None
            mav.signing.sign_outgoing = False
        else:
            mav.signing.secret_key = self.key
            mav.signing.sign_outgoing = True
            mav.signing.timestamp = max(mav.signing.timestamp, self.timestamp)

    def set_key(self, key: bytes | None, initial_timestamp: int = 0) -> None:
        """Change the key (None disables); ``initial_timestamp`` in 10 us units since 2015."""
        self.key = key
        self._streams.clear()
        self.timestamp = max(wall_timestamp(), int(initial_timestamp))
        for mav, link_id in self._encoders:
            mav.signing.timestamp = 0
            self._apply(mav, link_id)

    def check(self, frame: bytes | bytearray, msgid: int, sysid: int, compid: int) -> Verdict:
        """Verify one complete incoming frame (CRC already good)."""
        if self.key is None:
            return Verdict.OFF
        signed = len(frame) > SIGNATURE_LEN and frame[0] == 0xFD and frame[2] & IFLAG_SIGNED
        if not signed:
            return Verdict.UNSIGNED_ALLOWED if msgid in ALWAYS_UNSIGNED_OK else Verdict.UNSIGNED
        link_id = frame[-13]
        ts = int.from_bytes(frame[-12:-6], "little")
        digest = hashlib.sha256(self.key + bytes(frame[:-6])).digest()[:6]
        if digest != bytes(frame[-6:]):
            if msgid in ALWAYS_UNSIGNED_OK:
                return Verdict.UNSIGNED_ALLOWED
            return Verdict.BAD_SIGNATURE
        stream = (link_id, sysid, compid)
        last = self._streams.get(stream)
        if last is not None:
            if ts <= last:
                return Verdict.REPLAY
        elif ts + NEW_STREAM_WINDOW < self._current_timestamp():
            return Verdict.STALE
        self._streams[stream] = ts
        if ts > self.timestamp:
            self.timestamp = ts
            for mav, _ in self._encoders:
                mav.signing.timestamp = max(mav.signing.timestamp, ts)
        return Verdict.GOOD

    def _current_timestamp(self) -> int:
        cur = self.timestamp
        for mav, _ in self._encoders:
            cur = max(cur, mav.signing.timestamp)
        return cur
