"""The unsigned telemetry frames of one publish call, packed straight from the snapshot.

``TelemetryFrames.parts(msgid)`` gives what every unsigned frame of message ``msgid``
shares at the current publish call (``framing.frame_parts``: the payload packed,
trimmed and its CRC share computed), so that each link only adds its sequence number
(``framing.frame_of_parts``). The bytes are those of
``FrameEncoder.frame_args(*TelemetryEncoder.build_args(msgid), seq)``, and the parts
raise exactly where that does (the endpoint counts and skips the message).

The fast streams (ATTITUDE, ATTITUDE_QUATERNION, GLOBAL_POSITION_INT,
LOCAL_POSITION_NED and the 10 Hz GPS_RAW_INT, SERVO_OUTPUT_RAW, ACTUATOR_OUTPUT_STATUS,
TIMESYNC) have their own packers here, which read the encoder's per-call values
(``_Frame``) and pack the payload in wire order at once, without the
constructor-argument tuple; their values depend on the snapshot and the time only,
so a later ``build`` of the same id in the same call (a REQUEST_MESSAGE) gives the
same message. Every other id (the slow ones, and those that read the firmware, whose
answer a request must share) goes through ``TelemetryEncoder.build_args``.
"""

from __future__ import annotations

import logging
import math
from binascii import crc_hqx
from collections.abc import Callable

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl_sim.mavlink.framing import (
    _CRC_BE,
    _CRC_OF_HEAD,
    _HEAD,
    _REVERSED_BITS,
    _SEQ_BYTE,
    _SEQ_BYTE_REVERSED,
    FrameParts,
    _Layout,
    frame_ids,
    frame_parts,
    layout,
    payload_of_args,
)
from sitl_sim.mavlink.telemetry import (
    I32_MAX,
    I32_MIN,
    U16_MAX,
    TelemetryEncoder,
    _Frame,
    clamp_int,
)

log = logging.getLogger(__name__)

_ATTITUDE = layout(mavlink2.MAVLink_attitude_message)
_ATTITUDE_QUATERNION = layout(mavlink2.MAVLink_attitude_quaternion_message)
_GLOBAL_POSITION_INT = layout(mavlink2.MAVLink_global_position_int_message)
_LOCAL_POSITION_NED = layout(mavlink2.MAVLink_local_position_ned_message)
_GPS_RAW_INT = layout(mavlink2.MAVLink_gps_raw_int_message)
_SERVO_OUTPUT_RAW = layout(mavlink2.MAVLink_servo_output_raw_message)
_ACTUATOR_OUTPUT_STATUS = layout(mavlink2.MAVLink_actuator_output_status_message)
_TIMESYNC = layout(mavlink2.MAVLink_timesync_message)

_I16_MIN_F = -32768.0
_I16_MAX_F = 32767.0
_I32_MIN_F = float(I32_MIN)
_I32_MAX_F = float(I32_MAX)


class TelemetryFrames:
    """Per publish call: the frame parts of each telemetry message (``parts``), cached.

    Args:
        telemetry: the vehicle's encoder (its per-call values and firmware builders).
        sysid: the sender's system id; compid: its component id.
    """

    def __init__(self, telemetry: TelemetryEncoder, sysid: int, compid: int) -> None:
        self._telemetry = telemetry
        self._sysid = sysid
        self._compid = compid
        self._f = telemetry.current
        self._cache: dict[int, FrameParts | None] = {}
        self._fast = {
            msgid: (pack, frame_ids(lay, sysid, compid), lay.crc_extra)
            for msgid, (lay, pack) in _PACKERS.items()
        }
        """msgid -> (payload packer, sysid .. msgid bytes, CRC extra) of the ids packed here"""

    def begin(self) -> None:
        """Start a publish call: after ``TelemetryEncoder.begin``, before any ``parts``."""
        self._f = self._telemetry.current
        self._cache.clear()

    def frames(self, due: list[int], seq: int) -> tuple[list[bytes], int, int]:
        """The unsigned frames of the ids ``due``, numbered from ``seq``, for one link.

        Returns (frames, the next seq, how many ids failed to build or pack). A failure
        is logged and skipped, and takes no seq; an id with nothing to say (None) too.
        The frame of each part is ``framing.frame_of_parts``, written out.
        """
        cache = self._cache
        fast_of = self._fast
        out: list[bytes] = []
        failed = 0
        for msgid in due:
            parts: FrameParts | None
            if msgid in cache:
                parts = cache[msgid]
            else:
                try:
                    fast = fast_of.get(msgid)
                    if fast is None:
                        parts = self.parts(msgid)
                    else:  # parts(msgid), written out for the fast streams
                        pack, ids, crc_extra = fast
                        full = pack(self._f)
                        payload = full.rstrip(b"\x00") or full[:1]
                        n = len(payload)
                        tail = ids + payload
                        parts = cache[msgid] = (
                            _HEAD[n],
                            _CRC_OF_HEAD[n],
                            tail,
                            (tail + crc_extra).translate(_REVERSED_BITS),
                        )
                except Exception:
                    log.exception("building message %d failed", msgid)
                    failed += 1
                    continue
            if parts is None:
                continue
            head, crc, tail, tail_reversed = parts
            crc = crc_hqx(tail_reversed, crc_hqx(_SEQ_BYTE_REVERSED[seq], crc))
            crc_bytes = _CRC_BE.pack(crc).translate(_REVERSED_BITS)
            out.append(b"".join((head, _SEQ_BYTE[seq], tail, crc_bytes)))
            seq = (seq + 1) & 0xFF
        return out, seq, failed

    def parts(self, msgid: int) -> FrameParts | None:
        """The parts of message ``msgid``'s frames now; None: nothing to send (or unknown).

        Raises where building or packing the message raises (not cached: each call does).
        """
        cache = self._cache
        if msgid in cache:
            return cache[msgid]
        fast = self._fast.get(msgid)
        if fast is None:
            built = self._telemetry.build_args(msgid)
            if built is None:
                cache[msgid] = None
                return None
            lay = layout(built[0])
            parts = frame_parts(lay, payload_of_args(lay, built[1]), self._sysid, self._compid)
        else:  # frame_parts, with the ids and the CRC extra of the layout prepared
            pack, ids, crc_extra = fast
            full = pack(self._f)
            payload = full.rstrip(b"\x00") or full[:1]
            n = len(payload)
            tail = ids + payload
            parts = _HEAD[n], _CRC_OF_HEAD[n], tail, (tail + crc_extra).translate(_REVERSED_BITS)
        cache[msgid] = parts
        return parts


# --- the packers: TelemetryEncoder's builders, packed in wire order ---------------------
# An integer clamp is written out as "round(v) if lo < v < hi else clamp_int(v, lo, hi)":
# the same value as clamp_int (NaN and the bounds take its slow path), one call fewer.


def _attitude(f: _Frame) -> bytes:
    r, p, y = f.euler
    w = f.rates_frd_rad_s
    return _ATTITUDE.payload.pack(f.time_boot_ms, r, p, y, w[0], w[1], w[2])


def _attitude_quaternion(f: _Frame) -> bytes:
    q = f.q_frd_to_ned
    w = f.rates_frd_rad_s
    return _ATTITUDE_QUATERNION.payload.pack(
        f.time_boot_ms, q[0], q[1], q[2], q[3], w[0], w[1], w[2], 0.0, 0.0, 0.0, 0.0
    )


def _local_position_ned(f: _Frame) -> bytes:
    p = f.pos_ned_m
    v = f.vel_ned_m_s
    return _LOCAL_POSITION_NED.payload.pack(f.time_boot_ms, p[0], p[1], p[2], v[0], v[1], v[2])


def _global_position_int(f: _Frame) -> bytes:
    lat, lon, alt = f.geo_int
    down = f.pos_ned_m[2]
    vn, ve, vd = f.vel_ned_m_s
    yaw = f.euler[2]
    yaw_deg = math.degrees(yaw) % 360.0 if math.isfinite(yaw) else math.nan
    rel = -down * 1000.0
    hdg = yaw_deg * 100.0
    vx, vy, vz = vn * 100.0, ve * 100.0, vd * 100.0
    return _GLOBAL_POSITION_INT.payload.pack(
        f.time_boot_ms,
        lat,
        lon,
        alt,
        round(rel) if _I32_MIN_F < rel < _I32_MAX_F else clamp_int(rel, I32_MIN, I32_MAX),
        round(vx) if _I16_MIN_F < vx < _I16_MAX_F else clamp_int(vx, -32768, 32767),
        round(vy) if _I16_MIN_F < vy < _I16_MAX_F else clamp_int(vy, -32768, 32767),
        round(vz) if _I16_MIN_F < vz < _I16_MAX_F else clamp_int(vz, -32768, 32767),
        round(hdg) if 0.0 < hdg < 35999.0 else clamp_int(hdg, 0, 35999, nan=U16_MAX),
    )


def _gps_raw_int(f: _Frame) -> bytes:
    lat, lon, alt = f.geo_int
    vn, ve, _ = f.vel_ned_m_s
    ground_speed = math.hypot(vn, ve)
    cog = math.degrees(math.atan2(ve, vn)) % 360.0
    return _GPS_RAW_INT.payload.pack(
        f.time_usec,
        lat,
        lon,
        alt,
        70,  # eph (HDOP x 100)
        100,  # epv (VDOP x 100)
        clamp_int(ground_speed * 100.0, 0, 65534, nan=U16_MAX),
        clamp_int(cog * 100.0, 0, 35999, nan=U16_MAX) if ground_speed > 0.1 else U16_MAX,
        3,  # GPS_FIX_TYPE_3D_FIX
        12,  # satellites visible
        alt,  # alt_ellipsoid
        500,  # h_acc [mm]
        800,  # v_acc [mm]
        150,  # vel_acc [mm/s]
        0,
        0,
    )


def _servo_output_raw(f: _Frame) -> bytes:
    pwm: list[float] = np.asarray(f.snap.servo_pwm_us, dtype=float).ravel()[:16].tolist()
    raw = [round(x) if 0.0 < x < 65535.0 else clamp_int(x, 0, 65535) for x in pwm]
    raw += [0] * (16 - len(raw))
    return _SERVO_OUTPUT_RAW.payload.pack(f.time_usec & 0xFFFFFFFF, *raw[:8], 0, *raw[8:])


def _actuator_output_status(f: _Frame) -> bytes:
    act: list[float] = np.asarray(f.snap.actuator_norm, dtype=float).ravel()[:32].tolist()
    n = len(act)
    return _ACTUATOR_OUTPUT_STATUS.payload.pack(
        f.time_usec, (1 << n) - 1, *act, *([0.0] * (32 - n))
    )


def _timesync(f: _Frame) -> bytes:
    """A TIMESYNC request as PX4's onboard link sends: tc1 = 0, ts1 = our time [ns]."""
    return _TIMESYNC.payload.pack(0, max(1, round(f.now_s * 1e9)))


_PACKERS: dict[int, tuple[_Layout, Callable[[_Frame], bytes]]] = {
    mavlink2.MAVLINK_MSG_ID_ATTITUDE: (_ATTITUDE, _attitude),
    mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: (_ATTITUDE_QUATERNION, _attitude_quaternion),
    mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: (_GLOBAL_POSITION_INT, _global_position_int),
    mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: (_LOCAL_POSITION_NED, _local_position_ned),
    mavlink2.MAVLINK_MSG_ID_GPS_RAW_INT: (_GPS_RAW_INT, _gps_raw_int),
    mavlink2.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: (_SERVO_OUTPUT_RAW, _servo_output_raw),
    mavlink2.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: (
        _ACTUATOR_OUTPUT_STATUS,
        _actuator_output_status,
    ),
    mavlink2.MAVLINK_MSG_ID_TIMESYNC: (_TIMESYNC, _timesync),
}
"""The ids packed here: (layout, packer of the whole payload from the per-call values)."""
