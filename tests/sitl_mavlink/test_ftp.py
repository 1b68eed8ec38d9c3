"""MAVLink FTP (sitl_sim/mavlink/ftp.py) and the ArduPilot persona's FTP capability.

MAVProxy fetches parameters as ``@PARAM/param.pck`` over MAVLink FTP before it tries
PARAM_REQUEST_LIST; against a vehicle that ignores FILE_TRANSFER_PROTOCOL it retried
ten times and printed "FTP: request timed out" (about 12 s). Real ArduPilot serves the
file (libraries/GCS_MAVLink/GCS_FTP.cpp, libraries/AP_Filesystem/AP_Filesystem_Param.cpp)
and sets MAV_PROTOCOL_CAPABILITY_FTP; real PX4 answers a missing file with a NAK
(src/modules/mavlink/mavlink_ftp.cpp). The file is decoded here with pymavlink's own
MAVFTP decoder (the one MethodicConfigurator and mavftp use; MAVProxy's is the same).
"""

from __future__ import annotations

import struct
from pathlib import Path

import pytest
from pymavlink.mavftp import MAVFTP

from companion.control.gains import load_gains
from sitl_sim.firmware.api import ParamType, Persona
from sitl_sim.firmware.params import ParamStore
from sitl_sim.mavlink.ftp import (
    DATA_LEN,
    EINVAL,
    EROFS,
    PARAM_BYTES_ESTIMATE,
    Err,
    FtpServer,
    Op,
    pack_params,
)
from sitl_sim.mavlink.telemetry import ARDUPILOT_CAPABILITIES, PX4_CAPABILITIES
from tests.sitl_mavlink import CLIENT_COMPID, CLIENT_SYSID, FakeFirmware, Harness, mavlink2

MAV_PROTOCOL_CAPABILITY_FTP = 32
ROOT = Path(__file__).resolve().parents[2]
_HDR = struct.Struct("<HBBBBBBI")


def _store(**values: float) -> ParamStore:
    gains = load_gains(ROOT / "configs" / "gains" / "x500_quadx.toml")
    store = ParamStore(Persona.ARDUPILOT, gains)
    for name, v in values.items():
        assert not isinstance(store.set(name, v), str)
    return store


def _defaults(store: ParamStore) -> dict[str, float]:
    return {n: float(store.spec(n).default) for n in store.names()}


def _req(
    op: Op, *, seq: int = 7, session: int = 3, size: int = 0, offset: int = 0, data: bytes = b""
) -> bytes:
    return (_HDR.pack(seq, session, op, size or len(data), 0, 0, 0, offset) + data).ljust(
        251, b"\x00"
    )


def _open(name: str, **kw: int) -> bytes:
    return _req(Op.OPEN_FILE_RO, data=name.encode(), **kw)


def _parse(payload: bytes) -> tuple[int, int, int, int, int, int, int, bytes]:
    seq, session, opcode, size, req_op, burst, _pad, offset = _HDR.unpack_from(payload)
    return seq, session, opcode, size, req_op, burst, offset, payload[12 : 12 + size]


def _download(server: FtpServer, name: str, burst: int = DATA_LEN) -> bytes:
    (ack,) = server.handle(_open(name, seq=1), "gcs", 255, 230, 0.0)
    assert _parse(ack)[2] == Op.ACK
    replies = server.handle(_req(Op.BURST_READ_FILE, seq=2, size=burst), "gcs", 255, 230, 0.1)
    data = b"".join(_parse(r)[7] for r in replies if _parse(r)[2] == Op.ACK)
    assert _parse(replies[-1])[2] == Op.NAK and _parse(replies[-1])[7] == bytes([Err.EOF])
    return data


# --- the packed parameter file --------------------------------------------------------------


@pytest.mark.parametrize("with_defaults", [False, True])
def test_param_pck_decodes_to_the_parameter_table(with_defaults: bool) -> None:
    store = _store(GUID_OPTIONS=8, WPNAV_SPEED_UP=300.0, SYSID_THISMAV=3)
    data = pack_params(store, with_defaults=with_defaults, defaults=_defaults(store))
    pdata = MAVFTP.ftp_param_decode(data)
    assert pdata is not None
    got = {name.decode(): (value, ptype) for name, value, ptype in pdata.params}
    assert len(pdata.params) == store.count()
    for i in range(store.count()):
        pv = store.by_index(i)
        assert pv is not None
        value, ptype = got[pv.name]
        assert ptype == (3 if pv.type == ParamType.INT32 else 4)  # AP_PARAM_INT32 / FLOAT
        assert value == pytest.approx(pv.value, rel=1e-6), pv.name
    assert got["SYSID_THISMAV"] == (3, 3) and got["ARMING_CHECK"] == (1, 3)
    if with_defaults:
        assert pdata.defaults is not None
        defaults = {name.decode(): value for name, value, _ in pdata.defaults}
        assert defaults["GUID_OPTIONS"] == 0 and defaults["SYSID_THISMAV"] == 1
        assert defaults["WPNAV_SPEED_UP"] == pytest.approx(250.0)
        assert defaults["RTL_ALT"] == 1500  # unchanged: its value
    else:
        assert pdata.defaults is None
    magic, num, total = struct.unpack_from("<HHH", data)
    assert (magic, num, total) == (0x671C if with_defaults else 0x671B, total, store.count())


def test_param_pck_start_and_count_select_a_slice() -> None:
    store = _store()
    data = pack_params(store, start=5, count=7)
    _, num, total = struct.unpack_from("<HHH", data)
    assert (num, total) == (7, store.count())
    # pymavlink checks count == total, so decode the slice's names by hand
    names, last, pos = [], b"", 6
    while pos < len(data):
        if data[pos] == 0:
            pos += 1
            continue
        ptype, plen = data[pos] & 0x0F, data[pos + 1]
        common, rest_len = plen & 0x0F, (plen >> 4) + 1
        name = last[:common] + data[pos + 2 : pos + 2 + rest_len]
        names.append(name.decode())
        last = name
        pos += 2 + rest_len + (4 if ptype in (3, 4) else 0)
    assert names == list(store.names()[5:12])


@pytest.mark.parametrize("read_size", [7, 13, 80, 110, DATA_LEN])
def test_pad_bytes_keep_every_value_inside_one_read(read_size: int) -> None:
    """AP_Filesystem_Param: no value may straddle a read-size boundary."""
    store = _store()
    data = pack_params(store, read_size=read_size)
    assert MAVFTP.ftp_param_decode(data) is not None
    pos, straddles = 6, 0
    while pos < len(data):
        if data[pos] == 0:
            pos += 1
            continue
        rest_len = (data[pos + 1] >> 4) + 1
        value_at = pos + 2 + rest_len
        if value_at // read_size != (value_at + 3) // read_size:
            straddles += 1
        pos = value_at + 4
    assert straddles == 0


# --- the protocol -----------------------------------------------------------------------------


def test_open_burst_read_terminate_as_ardupilot() -> None:
    store = _store()
    server = FtpServer(Persona.ARDUPILOT, store, _defaults(store))
    (ack,) = server.handle(_open("@PARAM/param.pck?withdefaults=1", seq=10), "gcs", 255, 230, 0.0)
    seq, session, opcode, size, req_op, _, _, data = _parse(ack)
    assert (seq, session, opcode, req_op, size) == (11, 3, Op.ACK, Op.OPEN_FILE_RO, 4)
    assert struct.unpack("<I", data)[0] == PARAM_BYTES_ESTIMATE * store.count()  # AP's stat()

    replies = server.handle(_req(Op.BURST_READ_FILE, seq=11, size=80), "gcs", 255, 230, 0.1)
    parsed = [_parse(r) for r in replies]
    acks, (nak,) = parsed[:-1], parsed[-1:]
    assert [p[0] for p in parsed] == list(range(12, 12 + len(parsed)))  # seq per packet
    assert all(p[2] == Op.ACK and p[4] == Op.BURST_READ_FILE for p in acks)
    assert [p[6] for p in acks] == [80 * i for i in range(len(acks))]  # offsets
    assert [p[5] for p in acks] == [0] * (len(acks) - 1) + [1]  # burst_complete on the last
    assert nak[2] == Op.NAK and nak[7] == bytes([Err.EOF])
    content = b"".join(p[7] for p in acks)
    want = pack_params(store, with_defaults=True, defaults=_defaults(store), read_size=80)
    assert content == want

    # ReadFile of a gap, any size, from the same bytes
    (r,) = server.handle(_req(Op.READ_FILE, seq=40, size=50, offset=100), "gcs", 255, 230, 0.2)
    assert _parse(r)[2] == Op.ACK and _parse(r)[7] == want[100:150]
    (r,) = server.handle(_req(Op.READ_FILE, seq=41, size=50, offset=len(want)), "gcs", 255, 230, 0)
    assert _parse(r)[2] == Op.NAK and _parse(r)[7] == bytes([Err.EOF])

    # one file per session; a repeated request (same seq) gets the same answer
    (r1,) = server.handle(_open("@PARAM/param.pck", seq=50), "gcs", 255, 230, 0.3)
    assert _parse(r1)[2] == Op.NAK and _parse(r1)[7] == bytes([Err.FAIL])
    (r2,) = server.handle(_open("@PARAM/param.pck", seq=50), "gcs", 255, 230, 0.3)
    assert r2 == r1
    (t,) = server.handle(_req(Op.TERMINATE_SESSION, seq=60), "gcs", 255, 230, 0.4)
    assert _parse(t)[2] == Op.ACK and _parse(t)[4] == Op.TERMINATE_SESSION
    (r,) = server.handle(_req(Op.READ_FILE, seq=61, size=10), "gcs", 255, 230, 0.4)
    assert _parse(r)[2] == Op.NAK and _parse(r)[7] == bytes([Err.FILE_NOT_FOUND])


def test_a_default_burst_download_is_the_packed_file() -> None:
    """MAVProxy's burst size (239, the whole data field), as it asks for the file."""
    store = _store(GUID_OPTIONS=8)
    server = FtpServer(Persona.ARDUPILOT, store, _defaults(store))
    data = _download(server, "@PARAM/param.pck?withdefaults=1")
    assert data == pack_params(store, with_defaults=True, defaults=_defaults(store))
    pdata = MAVFTP.ftp_param_decode(data)
    assert pdata is not None and len(pdata.params) == store.count()


def test_sessions_are_per_client_and_reset_closes_them() -> None:
    store = _store()
    server = FtpServer(Persona.ARDUPILOT, store)
    for who in [(255, 230, 1), (255, 230, 2), (245, 190, 1)]:
        (a,) = server.handle(_open("@PARAM/param.pck", session=who[2]), "gcs", who[0], who[1], 0)
        assert _parse(a)[2] == Op.ACK, who
    (r,) = server.handle(_req(Op.RESET_SESSIONS, seq=9), "gcs", 255, 230, 0.0)
    assert _parse(r)[2] == Op.ACK
    (a,) = server.handle(_open("@PARAM/param.pck", session=1, seq=20), "gcs", 255, 230, 0)
    assert _parse(a)[2] == Op.ACK  # its session was closed by the reset
    (b,) = server.handle(_open("@PARAM/param.pck", session=1, seq=21), "gcs", 245, 190, 0)
    assert _parse(b)[7] == bytes([Err.FAIL])  # another client's session: still open
    (c,) = server.handle(_open("@PARAM/param.pck", session=1, seq=22), "gcs", 245, 190, 3.5)
    assert _parse(c)[2] == Op.ACK  # idle > 3 s: the open is taken again (GCS_FTP)


def test_read_only_and_missing_paths() -> None:
    store = _store()
    server = FtpServer(Persona.ARDUPILOT, store)
    for name in ("/APM/LOGS/1.BIN", "@SYS/threads.txt", "param.pck"):
        (r,) = server.handle(_open(name, seq=1, session=9), "gcs", 255, 230, 0.0)
        assert _parse(r)[2] == Op.NAK and _parse(r)[7] == bytes([Err.FILE_NOT_FOUND]), name
    (r,) = server.handle(_open("@PARAM/param.pck?withdefaults=2", seq=2), "gcs", 255, 230, 0)
    assert _parse(r)[7] == bytes([Err.FAIL_ERRNO, EINVAL])
    for op in (Op.CREATE_FILE, Op.WRITE_FILE, Op.REMOVE_FILE, Op.CREATE_DIRECTORY, Op.RENAME):
        (r,) = server.handle(_req(op, seq=int(op) * 3, data=b"x.txt"), "gcs", 255, 230, 0.0)
        assert _parse(r)[7] == bytes([Err.FAIL_ERRNO, EROFS]), op
    (r,) = server.handle(_req(Op.LIST_DIRECTORY, seq=90, data=b"@PARAM"), "gcs", 255, 230, 0)
    assert _parse(r)[2] == Op.ACK and _parse(r)[7] == b"Fparam.pck\t%d\x00" % (12 * store.count())
    list_next = _req(Op.LIST_DIRECTORY, seq=91, offset=1, data=b"@PARAM")
    (r,) = server.handle(list_next, "gcs", 255, 230, 0)
    assert _parse(r)[7] == bytes([Err.EOF])
    (r,) = server.handle(_req(Op.LIST_DIRECTORY, seq=92, data=b"/"), "gcs", 255, 230, 0)
    assert _parse(r)[7] == b"D@PARAM\x00"


def test_px4_persona_has_no_param_file() -> None:
    """PX4 1.15 has no @PARAM file: the open is NAK FileNotFound, so clients fall back."""
    server = FtpServer(Persona.PX4, FakeFirmware().params)
    (r,) = server.handle(_open("@PARAM/param.pck?withdefaults=1", seq=0), "gcs", 255, 230, 0)
    seq, _, opcode, _, req_op, _, _, data = _parse(r)
    assert (seq, opcode, req_op, data) == (1, Op.NAK, Op.OPEN_FILE_RO, bytes([Err.FILE_NOT_FOUND]))
    (r,) = server.handle(_req(Op.TERMINATE_SESSION, seq=1), "gcs", 255, 230, 0)
    assert _parse(r)[7] == bytes([Err.INVALID_SESSION])  # PX4: nothing open
    (r,) = server.handle(_req(Op.LIST_DIRECTORY, seq=2, data=b"/"), "gcs", 255, 230, 0)
    assert _parse(r)[7] == bytes([Err.EOF])  # an empty directory


# --- through an endpoint, and the capability bit ------------------------------------------------


@pytest.fixture
def ap():
    harness = Harness(FakeFirmware(persona=Persona.ARDUPILOT, by_default=False))
    try:
        yield harness
    finally:
        harness.close()


@pytest.mark.sitl
def test_ftp_replies_come_back_to_the_sender_on_its_link(ap: Harness) -> None:
    ap.hello()
    payload = _open("@PARAM/param.pck", seq=4, session=12)
    got = ap.request(
        lambda mav: mav.file_transfer_protocol_send(0, 1, 1, list(payload)),
        {"FILE_TRANSFER_PROTOCOL"},
        sim_s=0.01,
    )
    assert len(got) == 1
    m = got[0]
    assert (m.target_system, m.target_component, m.target_network) == (
        CLIENT_SYSID,
        CLIENT_COMPID,
        0,
    )
    assert m.get_srcSystem() == 1 and m.get_srcComponent() == 1
    seq, session, opcode, *_ = _parse(bytes(m.payload))
    assert (seq, session, opcode) == (5, 12, Op.ACK)
    # for another system: no answer
    got = ap.request(
        lambda mav: mav.file_transfer_protocol_send(0, 9, 1, list(payload)),
        {"FILE_TRANSFER_PROTOCOL"},
        sim_s=0.01,
    )
    assert got == []


@pytest.mark.sitl
def test_ardupilot_advertises_ftp_px4_does_not(ap: Harness) -> None:
    """ArduPilot sets MAV_PROTOCOL_CAPABILITY_FTP (a real ArduCopter's AUTOPILOT_VERSION,
    e.g. capabilities 61935 as quoted in MAVProxy's mavproxy_useralerts.py, has bit 32);
    checklist 1.4: "Add FTP only if you implement MAVLink FTP"."""
    ap.hello()
    got = ap.request(
        lambda mav: mav.command_long_send(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0),
        {"AUTOPILOT_VERSION"},
        sim_s=0.01,
    )
    assert got and got[0].capabilities == ARDUPILOT_CAPABILITIES
    assert got[0].capabilities & MAV_PROTOCOL_CAPABILITY_FTP
    assert not PX4_CAPABILITIES & MAV_PROTOCOL_CAPABILITY_FTP
    assert mavlink2.MAV_PROTOCOL_CAPABILITY_FTP == MAV_PROTOCOL_CAPABILITY_FTP


@pytest.mark.parametrize("persona", [Persona.ARDUPILOT, Persona.PX4])
def test_garbage_requests_are_answered_or_ignored_never_raise(persona: Persona) -> None:
    """Bad input on the wire never crashes the SITL: random payloads, every opcode with
    random sizes, offsets and sessions (sizes past the data field, offsets past the file),
    and payloads of the wrong length."""
    import random

    gains = load_gains(ROOT / "configs" / "gains" / "x500_quadx.toml")
    store = ParamStore(persona, gains)
    server = FtpServer(persona, store, _defaults(store))
    rng = random.Random(20261215)
    replies = 0
    for k in range(3000):
        if k % 3 == 0:
            payload = bytes(rng.randrange(256) for _ in range(251))
        else:
            op = rng.choice(list(Op))
            data = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 240)))
            if k % 2:
                data = b"@PARAM/param.pck"[: rng.randrange(1, 17)]
            seq, session, size = rng.randrange(65536), rng.randrange(256), rng.randrange(256)
            offset = rng.randrange(2**32)
            payload = _req(op, seq=seq, session=session, size=size, offset=offset, data=data)
        if k % 50 == 0:
            payload = payload[: rng.randrange(0, 251)]
        for r in server.handle(payload, "gcs", rng.randrange(256), rng.randrange(256), k * 0.01):
            assert len(r) == 251
            replies += 1
    assert replies > 1000  # most were answered (ACK or NAK), as both autopilots do
