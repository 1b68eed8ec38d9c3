"""MAVLink FTP (FILE_TRANSFER_PROTOCOL, msg 110): a read-only server per vehicle.

Why: MAVProxy (``param_ftp`` on by default), Mission Planner and pymavlink's
``mavftp`` fetch ArduPilot's parameters as the virtual file ``@PARAM/param.pck`` over
MAVLink FTP and fall back to PARAM_REQUEST_LIST only when FTP fails. A vehicle that
ignores FILE_TRANSFER_PROTOCOL makes MAVProxy retry its OpenFileRO ten times ("FTP:
request timed out", about 12 s before the parameters come). A real ArduPilot serves
the file (``libraries/GCS_MAVLink/GCS_FTP.cpp``, ``libraries/AP_Filesystem/
AP_Filesystem_Param.cpp``) and advertises MAV_PROTOCOL_CAPABILITY_FTP; a real PX4
answers an open of a file it does not have with a NAK (``src/modules/mavlink/
mavlink_ftp.cpp`` ``_process_request``: ENOENT becomes kErrFileNotFound). With either
answer MAVProxy falls back to PARAM_REQUEST_LIST at once.

What this server does (wire format: mavlink-devguide ``en/services/ftp.md``; payload
= seq u16, session u8, opcode u8, size u8, req_opcode u8, burst_complete u8, pad u8,
offset u32, data[239]; replies carry seq + 1, the request's session and opcode in
``req_opcode``):

- ArduPilot persona: the virtual tree ``/`` -> ``@PARAM/`` -> ``param.pck``.
  ``@PARAM/param.pck`` is ArduPilot's packed parameter file (format below), with the
  URI options ``?withdefaults=1``, ``start=N``, ``count=M``. OpenFileRO, ReadFile,
  BurstReadFile, ListDirectory, TerminateSession, ResetSessions as ArduPilot's
  GCS_FTP: up to 5 sessions keyed by (link, sysid, compid, session byte), one open
  file per session, a repeated request (same seq) gets the cached reply again, a
  burst sends the whole rest of the file (burst_complete on the last data packet)
  and then NAK EOF, as ArduPilot does.
- PX4 persona: an empty file system (PX4 1.15 has no ``@PARAM`` file): every open
  is NAK FileNotFound, as PX4 answers a missing file; the root lists as empty (EOF).
- Both: a missing path is NAK FileNotFound (ArduPilot's GCS_FTP and PX4 both map
  ENOENT to it); nothing can be written (create, write, remove, mkdir, rename,
  truncate are NAK FailErrno/EROFS); unknown opcodes are NAK Fail (ArduPilot) /
  UnknownCommand (PX4); CalcFileCRC32 is not offered (NAK Fail). Replies go to the
  requester's sysid and compid (both autopilots; MAVProxy drops an FTP reply whose
  target_component is not its own, 230).

The packed parameter file (``AP_Filesystem_Param.cpp``): header ``<HHH`` magic
0x671B (0x671C with defaults), num_params, total_params; then per parameter one byte
``type | flags << 4`` (type 3 INT32, 4 FLOAT; flag 1: a default follows the value),
one byte ``common_len | (name_len - 1) << 4`` (bytes shared with the previous name,
and the length of the rest), the rest of the name, the value (little endian) and,
with defaults, the default when it differs from the value. Zero pad bytes go before
an entry whose value would otherwise cross a read-size boundary (the size of the
first read fixes the layout, as in ArduPilot; later reads slice the same bytes). The
file size the open reports is ArduPilot's estimate, 12 bytes per parameter; clients
read until EOF. The file is built on the first read, from the values at that time.

Pure logic: ``FtpServer.handle`` takes a request payload and returns reply payloads;
the endpoint wraps them in FILE_TRANSFER_PROTOCOL messages (``handlers``).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Protocol

from sitl_sim.firmware.api import ParamType, ParamValue, Persona

PAYLOAD_LEN = 251
"""FILE_TRANSFER_PROTOCOL.payload length."""
HEADER_LEN = 12
DATA_LEN = PAYLOAD_LEN - HEADER_LEN
"""239: data bytes per payload."""
_HEADER = struct.Struct("<HBBBBBBI")

MAX_SESSIONS = 5
"""AP_MAVLINK_FTP_MAX_SESSIONS."""
SESSION_TIMEOUT_S = 3.0
"""An open session idle this long may be taken over (ArduPilot FTP_SESSION_TIMEOUT)."""
SESSION_KILL_S = 20.0
"""An open session idle this long is closed (ArduPilot FTP_SESSION_KILL_TIMEOUT)."""

PARAM_FILE = "@PARAM/param.pck"
PARAM_MAGIC = 0x671B
PARAM_MAGIC_DEFAULTS = 0x671C
PARAM_BYTES_ESTIMATE = 12
"""ArduPilot's stat() size of param.pck: 12 bytes per parameter."""
AP_TYPE_INT32 = 3
AP_TYPE_FLOAT = 4

EINVAL = 22
EROFS = 30


class Op(IntEnum):
    """FTP opcodes (mavlink-devguide, MAV_FTP_OPCODE)."""

    NONE = 0
    TERMINATE_SESSION = 1
    RESET_SESSIONS = 2
    LIST_DIRECTORY = 3
    OPEN_FILE_RO = 4
    READ_FILE = 5
    CREATE_FILE = 6
    WRITE_FILE = 7
    REMOVE_FILE = 8
    CREATE_DIRECTORY = 9
    REMOVE_DIRECTORY = 10
    OPEN_FILE_WO = 11
    TRUNCATE_FILE = 12
    RENAME = 13
    CALC_FILE_CRC32 = 14
    BURST_READ_FILE = 15
    ACK = 128
    NAK = 129


class Err(IntEnum):
    """FTP NAK error codes (MAV_FTP_ERR)."""

    NONE = 0
    FAIL = 1
    FAIL_ERRNO = 2
    INVALID_DATA_SIZE = 3
    INVALID_SESSION = 4
    NO_SESSIONS_AVAILABLE = 5
    EOF = 6
    UNKNOWN_COMMAND = 7
    FILE_EXISTS = 8
    FILE_PROTECTED = 9
    FILE_NOT_FOUND = 10


_WRITE_OPS = frozenset(
    {
        Op.CREATE_FILE,
        Op.WRITE_FILE,
        Op.REMOVE_FILE,
        Op.CREATE_DIRECTORY,
        Op.REMOVE_DIRECTORY,
        Op.OPEN_FILE_WO,
        Op.TRUNCATE_FILE,
        Op.RENAME,
    }
)


class ParamSource(Protocol):
    """The part of the firmware's parameter table the file is packed from."""

    def count(self) -> int: ...

    def by_index(self, index: int) -> ParamValue | None: ...


@dataclass
class Request:
    """One decoded FTP payload."""

    seq: int
    session: int
    opcode: int
    size: int
    req_opcode: int
    burst_complete: int
    offset: int
    data: bytes

    @classmethod
    def decode(cls, payload: bytes) -> Request:
        raw = bytes(payload[:PAYLOAD_LEN]).ljust(PAYLOAD_LEN, b"\x00")
        seq, session, opcode, size, req_op, burst, _pad, offset = _HEADER.unpack_from(raw)
        return cls(seq, session, opcode, size, req_op, burst, offset, raw[HEADER_LEN:])

    def name(self) -> str | None:
        """The path in ``data`` (``size`` bytes, a trailing NUL allowed), None if malformed."""
        if self.size == 0 or self.size > DATA_LEN:
            return None
        text = self.data[: self.size].split(b"\x00", 1)[0]
        if len(text) == 0 or len(text) < self.size - 1:
            return None  # NULs inside the name
        return text.decode("ascii", errors="replace")


def reply_payload(
    req: Request,
    opcode: Op,
    data: bytes = b"",
    *,
    seq: int | None = None,
    offset: int | None = None,
    burst_complete: bool = False,
) -> bytes:
    """A reply payload for ``req`` (seq + 1, its session and opcode as ``req_opcode``)."""
    data = data[:DATA_LEN]
    header = _HEADER.pack(
        ((req.seq + 1) if seq is None else seq) & 0xFFFF,
        req.session & 0xFF,
        int(opcode),
        len(data),
        req.opcode & 0xFF,
        1 if burst_complete else 0,
        0,
        (req.offset if offset is None else offset) & 0xFFFFFFFF,
    )
    return (header + data).ljust(PAYLOAD_LEN, b"\x00")


def pack_params(
    params: ParamSource,
    *,
    with_defaults: bool = False,
    defaults: dict[str, float] | None = None,
    start: int = 0,
    count: int = 0,
    read_size: int = DATA_LEN,
) -> bytes:
    """ArduPilot's ``param.pck`` for ``params`` (see the module doc); ``count`` 0 = all.

    ``defaults`` gives each parameter's default (needed for ``with_defaults``; a name
    missing from it counts as at its default). ``read_size`` places the pad bytes.
    """
    total = int(params.count())
    num = max(0, total - start)
    if count > 0:
        num = min(num, count)
    out = bytearray(
        struct.pack("<HHH", PARAM_MAGIC_DEFAULTS if with_defaults else PARAM_MAGIC, num, total)
    )
    last = b""
    for index in range(start, start + num):
        pv = params.by_index(index)
        if pv is None:
            break
        name = pv.name.encode("ascii", errors="replace")[:16]
        common = 0
        while common < min(len(name), len(last), 15) and name[common] == last[common]:
            common += 1
        if common == len(name):  # the name is a prefix of the previous one
            common -= 1
        rest = name[common:]
        if pv.type == ParamType.INT32:
            ap_type, fmt = AP_TYPE_INT32, "<i"
            value = bytes(struct.pack(fmt, _i32(pv.value)))
        else:
            ap_type, fmt = AP_TYPE_FLOAT, "<f"
            value = bytes(struct.pack(fmt, float(pv.value)))
        default_bytes = b""
        if with_defaults and defaults is not None and pv.name in defaults:
            d = defaults[pv.name]
            if d != pv.value:
                default_bytes = bytes(
                    struct.pack(fmt, _i32(d) if ap_type == AP_TYPE_INT32 else float(d))
                )
        flags = 1 if default_bytes else 0
        entry = (
            bytes([ap_type | flags << 4, common | (len(rest) - 1) << 4])
            + rest
            + value
            + default_bytes
        )
        type_len = len(value)
        end_mod = (len(out) + len(entry)) % read_size
        if 0 < end_mod < type_len:  # keep the value inside one read (ArduPilot's pad rule)
            out += bytes(type_len - end_mod)
        out += entry
        last = name
    return bytes(out)


def _i32(x: float) -> int:
    v = round(x) if x == x and abs(x) != float("inf") else 0
    return max(-(2**31), min(2**31 - 1, int(v)))


def _parse_param_options(path: str) -> tuple[bool, int, int] | None:
    """(with_defaults, start, count) from ``param.pck?...``; None for a bad value.

    As ArduPilot: ``start=``, ``count=`` (< 65535) and ``withdefaults=`` (0 or 1) are
    read anywhere after the ``?``; anything else there is skipped.
    """
    _, _, query = path.partition("?")
    with_defaults, start, count = False, 0, 0
    for part in query.replace("?", "&").split("&"):
        key, _, value = part.partition("=")
        if key not in ("start", "count", "withdefaults"):
            continue
        digits = ""
        for ch in value:
            if not ch.isdigit():
                break
            digits += ch
        v = int(digits) if digits else 0
        if key == "withdefaults":
            if v > 1:
                return None
            with_defaults = v == 1
        elif v >= 65535:
            return None
        elif key == "start":
            start = v
        else:
            count = v
    return with_defaults, start, count


@dataclass
class _OpenFile:
    with_defaults: bool
    start: int
    count: int
    content: bytes | None = None
    """built on the first read"""


@dataclass
class _Session:
    last_active_s: float
    file: _OpenFile | None = None
    last_request: tuple[int, int] | None = None
    """(seq, opcode) of the last request answered from the cache-able replies"""
    last_replies: list[bytes] = field(default_factory=list)


class FtpServer:
    """One vehicle's MAVLink FTP server (see the module doc)."""

    def __init__(
        self,
        persona: Persona,
        params: ParamSource,
        defaults: dict[str, float] | None = None,
    ) -> None:
        self.persona = Persona(persona)
        self.params = params
        self.defaults = defaults
        self._sessions: dict[tuple[str, int, int, int], _Session] = {}

    @property
    def _ap(self) -> bool:
        return self.persona == Persona.ARDUPILOT

    # --- entry point ------------------------------------------------------------------

    def handle(
        self, payload: bytes, link: str, sysid: int, compid: int, now_s: float
    ) -> list[bytes]:
        """Reply payloads (251 bytes each) to one request payload, in sending order."""
        req = Request.decode(payload)
        self._expire(now_s)
        if req.opcode in (Op.ACK, Op.NAK):
            return []  # replies are not requests (ArduPilot eats them)
        if req.opcode == Op.RESET_SESSIONS:
            for key in [k for k in self._sessions if k[:3] == (link, sysid, compid)]:
                del self._sessions[key]
            return [reply_payload(req, Op.ACK)]
        key = (link, sysid, compid, req.session)
        session = self._sessions.get(key)
        if session is not None and session.last_request == (req.seq, req.opcode):
            session.last_active_s = now_s
            return list(session.last_replies)  # a repeat: the same answer again
        if session is None:
            if not self._make_room(now_s):
                return [reply_payload(req, Op.NAK, bytes([Err.NO_SESSIONS_AVAILABLE]))]
            session = _Session(now_s)
            self._sessions[key] = session
        replies = self._dispatch(req, session, now_s)
        session.last_active_s = now_s
        if req.opcode != Op.BURST_READ_FILE:
            session.last_request = (req.seq, req.opcode)
            session.last_replies = list(replies)
        if session.file is None and req.opcode == Op.TERMINATE_SESSION:
            self._sessions.pop(key, None)
        return replies

    # --- sessions ---------------------------------------------------------------------

    def _expire(self, now_s: float) -> None:
        for key, s in list(self._sessions.items()):
            if now_s - s.last_active_s > SESSION_KILL_S:
                del self._sessions[key]

    def _make_room(self, now_s: float) -> bool:
        if len(self._sessions) < MAX_SESSIONS:
            return True
        key, oldest = min(self._sessions.items(), key=lambda kv: kv[1].last_active_s)
        if oldest.file is not None and now_s - oldest.last_active_s < SESSION_TIMEOUT_S:
            return False
        del self._sessions[key]
        return True

    # --- operations -------------------------------------------------------------------

    def _nak(self, req: Request, err: Err, errno: int | None = None) -> list[bytes]:
        data = bytes([err]) if errno is None else bytes([err, errno & 0xFF])
        return [reply_payload(req, Op.NAK, data)]

    def _not_found(self, req: Request) -> list[bytes]:
        return self._nak(req, Err.FILE_NOT_FOUND)  # both map ENOENT to FileNotFound

    def _dispatch(self, req: Request, session: _Session, now_s: float) -> list[bytes]:
        if req.size > DATA_LEN:
            return self._nak(req, Err.INVALID_DATA_SIZE)
        op = req.opcode
        if op == Op.NONE:
            return [reply_payload(req, Op.ACK)]
        if op == Op.TERMINATE_SESSION:
            if session.file is None and not self._ap:
                return self._nak(req, Err.INVALID_SESSION)  # PX4: nothing open
            session.file = None
            return [reply_payload(req, Op.ACK)]
        if op == Op.LIST_DIRECTORY:
            return self._list(req)
        if op == Op.OPEN_FILE_RO:
            return self._open(req, session, now_s)
        if op in (Op.READ_FILE, Op.BURST_READ_FILE):
            return self._read(req, session, burst=op == Op.BURST_READ_FILE)
        if op in _WRITE_OPS:
            return self._nak(req, Err.FAIL_ERRNO, EROFS)
        if op == Op.CALC_FILE_CRC32:
            name = req.name()
            if name is None:
                return self._nak(req, Err.INVALID_DATA_SIZE)
            if self._path_kind(name) is None:
                return self._not_found(req)
            return self._nak(req, Err.FAIL)
        return self._nak(req, Err.FAIL if self._ap else Err.UNKNOWN_COMMAND)

    def _path_kind(self, path: str) -> str | None:
        """The kind of ``path`` in this persona's tree: "dir", "param" or None (none)."""
        p = path.strip("/")
        if p == "":
            return "dir"
        if not self._ap:
            return None
        if p == "@PARAM":
            return "dir"
        base = p.split("?", 1)[0]
        return "param" if base == PARAM_FILE else None

    def _list(self, req: Request) -> list[bytes]:
        name = req.name()
        if name is None:
            return self._nak(req, Err.INVALID_DATA_SIZE)
        if self._path_kind(name) != "dir":
            return self._not_found(req)
        p = name.strip("/")
        entries: list[bytes] = []
        if self._ap and p == "":
            entries = [b"D@PARAM\x00"]
        elif self._ap:
            size = PARAM_BYTES_ESTIMATE * int(self.params.count())
            entries = [f"Fparam.pck\t{size}".encode() + b"\x00"]
        chosen = entries[req.offset :] if req.offset < len(entries) else []
        if not chosen:
            return self._nak(req, Err.EOF)  # past the end, or an empty directory
        data = b"".join(chosen)[:DATA_LEN]
        return [reply_payload(req, Op.ACK, data)]

    def _open(self, req: Request, session: _Session, now_s: float) -> list[bytes]:
        if session.file is not None and now_s - session.last_active_s > SESSION_TIMEOUT_S:
            session.file = None  # idle: the client lost the open's reply (as GCS_FTP)
        if session.file is not None:
            return self._nak(req, Err.FAIL)  # one file per session
        name = req.name()
        if name is None:
            return self._nak(req, Err.INVALID_DATA_SIZE)
        if self._path_kind(name) != "param":
            return self._not_found(req)
        opts = _parse_param_options(name)
        if opts is None:
            return self._nak(req, Err.FAIL_ERRNO, EINVAL)
        session.file = _OpenFile(*opts)
        size = PARAM_BYTES_ESTIMATE * int(self.params.count())
        return [reply_payload(req, Op.ACK, struct.pack("<I", size))]

    def _read(self, req: Request, session: _Session, *, burst: bool) -> list[bytes]:
        f = session.file
        if f is None:
            return self._nak(req, Err.FILE_NOT_FOUND if self._ap else Err.INVALID_SESSION)
        max_read = min(DATA_LEN, req.size or DATA_LEN) if burst else min(DATA_LEN, req.size)
        if f.content is None:
            if f.start >= int(self.params.count()):
                return self._nak(req, Err.FAIL_ERRNO, EINVAL)
            f.content = pack_params(
                self.params,
                with_defaults=f.with_defaults,
                defaults=self.defaults,
                start=f.start,
                count=f.count,
                read_size=max(1, max_read),
            )
        content = f.content
        if not burst:
            chunk = content[req.offset : req.offset + max_read] if max_read > 0 else b""
            if not chunk:
                return self._nak(req, Err.EOF)
            return [reply_payload(req, Op.ACK, chunk)]
        if max_read <= 0:
            return self._nak(req, Err.EOF)
        replies: list[bytes] = []
        seq = req.seq + 1
        offset = req.offset
        while True:
            chunk = content[offset : offset + max_read]
            if not chunk:
                replies.append(reply_payload(req, Op.NAK, bytes([Err.EOF]), seq=seq, offset=offset))
                return replies
            last = len(chunk) < max_read
            replies.append(
                reply_payload(req, Op.ACK, chunk, seq=seq, offset=offset, burst_complete=last)
            )
            seq += 1
            offset += len(chunk)
