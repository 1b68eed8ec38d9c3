"""MAVLink 2 frames in and out of a UDP socket: packing with signing, parsing with checks.

:class:`Encoder` packs pymavlink messages from one (sysid, compid) with its own sequence
number and, with a key, signs every frame (link_id 0; timestamp in 10 us units since
2015-01-01, pymavlink's +1 per frame, never behind the wall clock nor behind any good
timestamp received, as the signing spec asks).

:class:`Decoder` parses datagrams with one pymavlink parser per source address (each
datagram on its own: a frame cut at the end of a datagram is counted, not carried over)
and, with a key, verifies every frame with :class:`uavcore.signing.FrameVerifier`; no
unsigned message is allowed. Nothing it is given can raise out of it.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from uavcore.signing import (
    FrameVerifier,
    Verdict,
    is_signed,
    signature_timestamp,
    wall_timestamp,
)

LINK_ID = 0
"""Signing link_id of every frame we send."""
MAX_PARSERS = 64
"""Parsers kept (one per source address; the least recently used is dropped)."""

Address = tuple[str, int]


class Encoder:
    """Packs messages as (sysid, compid), signed when ``key`` is given.

    Args:
        sysid: our system id.
        compid: our component id.
        key: 32-byte signing key, or None (unsigned).
    """

    def __init__(self, sysid: int, compid: int, key: bytes | None = None) -> None:
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        if key is not None:
            if len(key) != 32:
                raise ValueError(f"signing key must be 32 bytes, got {len(key)}")
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = LINK_ID
            self.mav.signing.timestamp = wall_timestamp()

    @property
    def signing(self) -> bool:
        return bool(self.mav.signing.sign_outgoing)

    def timestamp(self) -> int:
        """Our current signing timestamp (never behind the wall clock) [10 us]."""
        return max(int(self.mav.signing.timestamp), wall_timestamp())

    def advance(self, timestamp: int) -> None:
        """Never sign below a good timestamp we received [10 us]."""
        if timestamp > self.mav.signing.timestamp:
            self.mav.signing.timestamp = timestamp

    def pack(self, msg: Any) -> bytes:
        """The frame of one pymavlink message (advances seq, and the timestamp if signed)."""
        if self.signing:
            self.mav.signing.timestamp = self.timestamp()
        frame = bytes(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256
        return frame


@dataclass
class Decoded:
    """What one datagram held.

    Attributes:
        messages: pymavlink messages that parsed (CRC good) and passed the signature check.
        bad: undecodable input: garbage bytes, bad CRC or length, unknown message ids,
            a frame cut by the end of the datagram.
        rejected: signature verdicts of the frames dropped by the check.
    """

    messages: list[Any] = field(default_factory=list)
    bad: int = 0
    rejected: list[Verdict] = field(default_factory=list)


class Decoder:
    """Parses datagrams, one parser per source address, and checks signatures.

    Args:
        key: 32-byte signing key (every frame must be signed with it), or None.
    """

    def __init__(self, key: bytes | None = None) -> None:
        self.verifier = FrameVerifier(key)
        self._parsers: OrderedDict[Address, mavlink2.MAVLink] = OrderedDict()

    def _parser(self, addr: Address) -> mavlink2.MAVLink:
        p = self._parsers.get(addr)
        if p is None:
            p = mavlink2.MAVLink(None)
            p.robust_parsing = True
            self._parsers[addr] = p
            while len(self._parsers) > MAX_PARSERS:
                self._parsers.popitem(last=False)
        else:
            self._parsers.move_to_end(addr)
        p.buf = bytearray()
        p.buf_index = 0
        p.expected_length = mavlink2.HEADER_LEN_V1 + 2
        p.have_prefix_error = False
        return p

    def decode(self, data: bytes, addr: Address, now_timestamp: int) -> Decoded:
        """Parse one datagram from ``addr``; ``now_timestamp`` is our signing time [10 us]."""
        out = Decoded()
        parser = self._parser(addr)
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:  # pymavlink raises MAVError, struct.error, IndexError, ...
            out.bad += 1
            return out
        if parser.buf_len() > 0:
            out.bad += 1
        for msg in msgs:
            try:
                msgid = msg.get_msgId()
                if msgid < 0:  # BAD_DATA, UNKNOWN
                    out.bad += 1
                    continue
                frame = msg.get_msgbuf()
                verdict = self.verifier.check(
                    frame, msgid, msg.get_srcSystem(), msg.get_srcComponent(), now_timestamp
                )
            except Exception:
                out.bad += 1
                continue
            if verdict.accepted:
                out.messages.append(msg)
            else:
                out.rejected.append(verdict)
        return out

    @staticmethod
    def timestamp_of(msg: Any) -> int | None:
        """The signing timestamp of a received message, None if it is unsigned."""
        frame = msg.get_msgbuf()
        return signature_timestamp(frame) if is_signed(frame) else None
