"""Sample <-> integer wire fields of GLOBAL_POSITION_INT, through the mission frame (pure).

GLOBAL_POSITION_INT carries the position as WGS84 lat/lon [1e-7 deg] and altitude [mm],
``relative_alt`` [mm] above the mission origin, velocity NED [cm/s] and heading
[cdeg, 0..35999]. :class:`uavcore.geo.NedFrame` converts both ways (exact through ECEF),
so the round trip is limited by the integer steps only: 1e-7 deg is 1.1 cm of latitude,
so a position comes back within 0.6 cm horizontally and 0.5 mm vertically, a velocity
within 0.5 cm/s per axis.

No pymavlink, no sockets: the link packs these integers into messages.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from uavcore.geo import NedFrame

LAT_E7_MAX = 900_000_000
LON_E7_MAX = 1_800_000_000
INT16_MAX = 32767
INT32_MAX = 2**31 - 1
HDG_UNKNOWN = 65535
"""GLOBAL_POSITION_INT.hdg when the heading is not known."""


@dataclass(frozen=True)
class GlobalPositionFields:
    """The integer fields of GLOBAL_POSITION_INT.

    Attributes:
        time_boot_ms: the state's time [ms].
        lat_e7, lon_e7: WGS84 latitude and longitude [1e-7 deg].
        alt_mm: altitude [mm] (the mission frame's altitude convention, see uavcore.geo).
        relative_alt_mm: height above the mission origin [mm] (= -down).
        vx_cm_s, vy_cm_s, vz_cm_s: velocity north, east, down [cm/s].
        hdg_cdeg: heading 0..35999 [cdeg], or 65535 (unknown).
    """

    time_boot_ms: int
    lat_e7: int
    lon_e7: int
    alt_mm: int
    relative_alt_mm: int
    vx_cm_s: int
    vy_cm_s: int
    vz_cm_s: int
    hdg_cdeg: int


def heading_cdeg(yaw_rad: float) -> int:
    """Heading [cdeg, 0..35999] of a yaw [rad] (0 = north, positive towards east)."""
    return round(math.degrees(yaw_rad) % 360.0 * 100.0) % 36000


def _int16(name: str, v: float) -> int:
    i = round(v)
    if not -INT16_MAX <= i <= INT16_MAX:
        raise ValueError(f"{name} = {v!r} does not fit int16")
    return i


def encode_position(
    stamp_ms: int,
    pos_ned_m: np.ndarray,
    vel_ned_m_s: np.ndarray,
    yaw_rad: float,
    frame: NedFrame,
) -> GlobalPositionFields:
    """GLOBAL_POSITION_INT fields of a mission-frame state (ValueError if it does not fit)."""
    n, e, d = (float(x) for x in pos_ned_m)
    lat, lon, alt = frame.geodetic(n, e, d)
    alt_mm = round(alt * 1000.0)
    rel_mm = round(-d * 1000.0)
    if abs(alt_mm) > INT32_MAX or abs(rel_mm) > INT32_MAX:
        raise ValueError(f"altitude {alt:.1f} m does not fit GLOBAL_POSITION_INT")
    return GlobalPositionFields(
        time_boot_ms=int(stamp_ms),
        lat_e7=round(lat * 1e7),
        lon_e7=round(lon * 1e7),
        alt_mm=alt_mm,
        relative_alt_mm=rel_mm,
        vx_cm_s=_int16("vx", float(vel_ned_m_s[0]) * 100.0),
        vy_cm_s=_int16("vy", float(vel_ned_m_s[1]) * 100.0),
        vz_cm_s=_int16("vz", float(vel_ned_m_s[2]) * 100.0),
        hdg_cdeg=heading_cdeg(yaw_rad),
    )


def position_fields(
    stamp_ms: int,
    pos_ned_m: tuple[float, float, float] | list[float],
    vel_ned_m_s: tuple[float, float, float] | list[float],
    yaw_rad: float,
    frame: NedFrame,
) -> tuple[int, int, int, int, int, int, int, int, int]:
    """:func:`encode_position` of plain floats (a sample's ``pos_ned_m.tolist()`` and
    ``vel_ned_m_s.tolist()``), as the tuple of the fields in wire order (time_boot_ms
    first); the same values and the same ValueErrors."""
    n, e, d = pos_ned_m
    lat, lon, alt = frame.geodetic(n, e, d)
    alt_mm = round(alt * 1000.0)
    rel_mm = round(-d * 1000.0)
    if abs(alt_mm) > INT32_MAX or abs(rel_mm) > INT32_MAX:
        raise ValueError(f"altitude {alt:.1f} m does not fit GLOBAL_POSITION_INT")
    vn, ve, vd = vel_ned_m_s
    vx = round(vn * 100.0)
    if not -INT16_MAX <= vx <= INT16_MAX:
        _int16("vx", vn * 100.0)  # raises
    vy = round(ve * 100.0)
    if not -INT16_MAX <= vy <= INT16_MAX:
        _int16("vy", ve * 100.0)
    vz = round(vd * 100.0)
    if not -INT16_MAX <= vz <= INT16_MAX:
        _int16("vz", vd * 100.0)
    hdg = round(math.degrees(yaw_rad) % 360.0 * 100.0) % 36000  # heading_cdeg
    return (stamp_ms, round(lat * 1e7), round(lon * 1e7), alt_mm, rel_mm, vx, vy, vz, hdg)


def decode_position(f: GlobalPositionFields, frame: NedFrame) -> tuple[np.ndarray, np.ndarray]:
    """(pos_ned_m, vel_ned_m_s) of GLOBAL_POSITION_INT fields; ValueError if out of range.

    Out of range: latitude beyond +-90 deg, longitude beyond +-180 deg, a heading that is
    neither 0..35999 nor 65535. (The sample's own checks bound the distance and speed.)
    """
    pos, vel = position_values(
        f.lat_e7, f.lon_e7, f.alt_mm, f.vx_cm_s, f.vy_cm_s, f.vz_cm_s, f.hdg_cdeg, frame
    )
    return np.array(pos), np.array(vel)


def position_values(
    lat_e7: int,
    lon_e7: int,
    alt_mm: int,
    vx_cm_s: int,
    vy_cm_s: int,
    vz_cm_s: int,
    hdg_cdeg: int,
    frame: NedFrame,
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """:func:`decode_position` of the integer fields, as plain floats (no arrays):
    ((north, east, down) [m], (vn, ve, vd) [m/s]); ValueError if out of range."""
    if not -LAT_E7_MAX <= lat_e7 <= LAT_E7_MAX:
        raise ValueError(f"latitude {lat_e7 / 1e7} deg out of range")
    if not -LON_E7_MAX <= lon_e7 <= LON_E7_MAX:
        raise ValueError(f"longitude {lon_e7 / 1e7} deg out of range")
    if not (0 <= hdg_cdeg <= 35999 or hdg_cdeg == HDG_UNKNOWN):
        raise ValueError(f"heading {hdg_cdeg} cdeg out of range")
    pos = frame.ned(lat_e7 / 1e7, lon_e7 / 1e7, alt_mm / 1000.0)
    return pos, (vx_cm_s / 100.0, vy_cm_s / 100.0, vz_cm_s / 100.0)


def wire_state(
    pos_ned_m: tuple[float, float, float] | list[float],
    vel_ned_m_s: tuple[float, float, float] | list[float],
    yaw_rad: float,
    frame: NedFrame,
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """A state as its receivers decode it: (pos_ned_m [m], vel_ned_m_s [m/s]) after the
    round trip through the integer fields (the same floats a peer's sample holds);
    ValueError when it does not fit GLOBAL_POSITION_INT."""
    f = position_fields(0, pos_ned_m, vel_ned_m_s, yaw_rad, frame)
    _, lat, lon, alt, _, vx, vy, vz, hdg = f
    return position_values(lat, lon, alt, vx, vy, vz, hdg, frame)
