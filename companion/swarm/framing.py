"""MAVLink 2 frames in and out of a UDP socket: packing with signing, parsing with checks.

:class:`Encoder` packs messages from one (sysid, compid) with its own sequence number
and, with a key, signs every frame (link_id 0; timestamp in 10 us units since
2015-01-01, pymavlink's +1 per frame, never behind the wall clock nor behind any good
timestamp received, as the signing spec asks): pymavlink message objects
(:meth:`Encoder.pack`) and raw state payloads (:meth:`Encoder.pack_payload`, the same
bytes without the objects) share that sequence and timestamp.

:class:`Decoder` parses datagrams with one pymavlink parser per source address (each
datagram on its own: a frame cut at the end of a datagram is counted, not carried over)
and, with a key, verifies every frame with :class:`uavcore.signing.FrameVerifier`; no
unsigned message is allowed. Nothing it is given can raise out of it.

:meth:`Decoder.decode_frames` is the link's general receive path (a datagram that is
exactly one publish goes through :mod:`companion.swarm.datagram` first, and comes here
when any of its checks fails, already split by :func:`state_frames` and signature-checked
with the same verifier). A datagram made only of whole
MAVLink 2 packets of the state messages (:data:`companion.swarm.packets.STATE_SPECS`)
with good CRCs, which is every publish, takes the fast path: split by the headers
(:func:`uavcore.mavlink_frames.split_frames`), CRC-checked, verified with the same
verifier, and unpacked with ``struct``. Anything else (garbage, a cut or bad-CRC frame,
MAVLink 1, other messages such as commands) is decided before any signature is checked
and goes, whole, through the pymavlink path above, so what is accepted, rejected and
counted is the same on both paths.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any, NamedTuple

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.swarm.packets import (
    STATE_SPECS,
    MessageSpec,
    build_packet,
    build_packets,
    state_fields,
)
from uavcore.mavlink_frames import split_frames
from uavcore.signing import (
    FrameVerifier,
    Verdict,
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

    def pack_payload(self, spec: MessageSpec, payload: bytes) -> bytes:
        """The frame of a full-length payload of ``spec``'s message: the bytes
        :meth:`pack` makes of the same message (advances seq, and the timestamp if signed)."""
        mav = self.mav
        if mav.signing.sign_outgoing:
            ts = self.timestamp()
            frame = build_packet(
                spec,
                payload,
                mav.seq,
                mav.srcSystem,
                mav.srcComponent,
                mav.signing.secret_key,
                mav.signing.link_id,
                ts,
            )
            mav.signing.timestamp = ts + 1
        else:
            frame = build_packet(spec, payload, mav.seq, mav.srcSystem, mav.srcComponent)
        mav.seq = (mav.seq + 1) % 256
        return frame

    def pack_payloads(self, payloads: list[tuple[MessageSpec, bytes]]) -> list[bytes]:
        """:meth:`pack_payload` of each (message, full payload), in order: the same frames
        (unsigned ones built in one loop)."""
        mav = self.mav
        if mav.signing.sign_outgoing:
            return [self.pack_payload(spec, payload) for spec, payload in payloads]
        seq = mav.seq
        frames = build_packets(payloads, seq, mav.srcSystem, mav.srcComponent)
        mav.seq = (seq + len(frames)) % 256
        return frames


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


class Received(NamedTuple):
    """One frame of a datagram that parsed and passed the signature check.

    Attributes:
        frame: the raw frame as received (signature included).
        msgid, sysid, compid: from its header.
        fields: a state message's fields in wire order
            (:func:`companion.swarm.packets.state_fields`), or None for other messages.
        message: the pymavlink message of other messages (None for state messages).
    """

    frame: bytes | bytearray
    msgid: int
    sysid: int
    compid: int
    fields: tuple[Any, ...] | None
    message: Any


@dataclass
class DecodedFrames:
    """What one datagram held, for the link (:meth:`Decoder.decode_frames`).

    Attributes:
        frames: frames that parsed (CRC good) and passed the signature check, in order.
        bad: undecodable input, as :attr:`Decoded.bad`.
        rejected: signature verdicts of the frames dropped by the check.
    """

    frames: list[Received] = field(default_factory=list)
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

    def decode_frames(self, data: bytes, addr: Address, now_timestamp: int) -> DecodedFrames:
        """Parse one datagram from ``addr`` for the link (fast path, else pymavlink's);
        ``now_timestamp`` is our signing time [10 us]."""
        fast = self._decode_states(data, now_timestamp)
        if fast is not None:
            return fast
        d = self.decode(data, addr, now_timestamp)
        out = DecodedFrames(bad=d.bad, rejected=d.rejected)
        for msg in d.messages:
            msgid = msg.get_msgId()
            spec = STATE_SPECS.get(msgid)
            fields = None if spec is None else tuple(getattr(msg, n) for n in spec.field_names)
            out.frames.append(
                Received(
                    msg.get_msgbuf(),
                    msgid,
                    msg.get_srcSystem(),
                    msg.get_srcComponent(),
                    fields,
                    None if spec is not None else msg,
                )
            )
        return out

    def _decode_states(self, data: bytes, now_timestamp: int) -> DecodedFrames | None:
        """The fast path: None (nothing checked yet) unless ``data`` is whole MAVLink 2
        state packets with good CRCs."""
        parsed = state_frames(data)
        if parsed is None:
            return None
        if self.verifier.key is None:  # the verifier would say OFF to every frame
            return DecodedFrames(parsed)
        check = self.verifier.check
        return sort_by_verdict(
            parsed, [check(r.frame, r.msgid, r.sysid, r.compid, now_timestamp) for r in parsed]
        )


def state_frames(data: bytes) -> list[Received] | None:
    """The frames of ``data`` if it is whole MAVLink 2 state packets with good CRCs
    (fields unpacked, signatures not checked), else None."""
    split = split_frames(data)
    if split.garbage_runs or split.rest != len(data) or not split.frames:
        return None
    parsed = []
    for f in split.frames:
        fields = state_fields(f.data, f.msgid, f.incompat_flags)
        if fields is None:
            return None
        parsed.append(Received(f.data, f.msgid, f.sysid, f.compid, fields, None))
    return parsed


def sort_by_verdict(parsed: list[Received], verdicts: list[Verdict]) -> DecodedFrames:
    """The frames whose signature check (``verdicts``, one per frame) accepted them, and
    the verdicts of the others."""
    out = DecodedFrames()
    for r, verdict in zip(parsed, verdicts, strict=True):
        if verdict.accepted:
            out.frames.append(r)
        else:
            out.rejected.append(verdict)
    return out
