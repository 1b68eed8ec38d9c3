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

The raw-frame check itself is :class:`uavcore.signing.FrameVerifier` (shared with the
companion's swarm link); this module adds the vehicle's outgoing timestamp, the
pymavlink encoders it keeps signing, and the unsigned-message allowlist.

``SETUP_SIGNING`` (256) changes the key at run time; an all-zero key with a zero
timestamp disables signing. When signing is on, only a signed SETUP_SIGNING gets
here, so disabling needs the current key (PX4 behaviour).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from uavcore.signing import (  # noqa: F401 (re-exported: sitl_sim's public names)
    IFLAG_SIGNED,
    NEW_STREAM_WINDOW,
    SIGNATURE_LEN,
    SIGNING_EPOCH_UNIX_S,
    FrameVerifier,
    SigningError,
    Verdict,
    key_from_text,
    load_key,
    signature_timestamp,
    wall_timestamp,
)

ALWAYS_UNSIGNED_OK = frozenset(
    {
        mavlink2.MAVLINK_MSG_ID_RADIO_STATUS,
        mavlink2.MAVLINK_MSG_ID_RADIO,
        mavlink2.MAVLINK_MSG_ID_ADSB_VEHICLE,
        mavlink2.MAVLINK_MSG_ID_COLLISION,
    }
)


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


class SigningState:
    """The vehicle's key, outgoing timestamp and per-stream incoming timestamps."""

    def __init__(self, config: SigningConfig | None) -> None:
        self._verifier = FrameVerifier(
            config.key if config is not None else None, ALWAYS_UNSIGNED_OK
        )
        self.timestamp = wall_timestamp()
        self._encoders: list[tuple[mavlink2.MAVLink, int]] = []

    @property
    def key(self) -> bytes | None:
        """The current key (None: signing off)."""
        return self._verifier.key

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
        self._verifier.reset(key)
        self.timestamp = max(wall_timestamp(), int(initial_timestamp))
        for mav, link_id in self._encoders:
            mav.signing.timestamp = 0
            self._apply(mav, link_id)

    def check(self, frame: bytes | bytearray, msgid: int, sysid: int, compid: int) -> Verdict:
        """Verify one complete incoming frame (CRC already good)."""
        if self.key is None:
            return Verdict.OFF
        verdict = self._verifier.check(frame, msgid, sysid, compid, self._current_timestamp())
        if verdict is Verdict.GOOD:
            ts = signature_timestamp(frame)
            if ts > self.timestamp:
                self.timestamp = ts
                for mav, _ in self._encoders:
                    mav.signing.timestamp = max(mav.signing.timestamp, ts)
        return verdict

    def _current_timestamp(self) -> int:
        cur = self.timestamp
        for mav, _ in self._encoders:
            cur = max(cur, mav.signing.timestamp)
        return cur
