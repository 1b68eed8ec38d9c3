"""WGS84 geodetic <-> local NED about a home point, exact through ECEF (pure numpy).

Conventions
-----------
- ``GeoPoint(lat_deg, lon_deg, alt_m)``: latitude and longitude in degrees (WGS84),
  altitude in metres. The altitude is used as the height above the WGS84 ellipsoid;
  no geoid model is applied. Home and every point use the same convention, so an
  AMSL altitude works as long as it is used consistently (the geoid undulation is
  constant to millimetres over a flying field, so local geometry stays exact).
- Local NED: metres North, East, Down in the tangent plane of the ellipsoid at home,
  origin at home. ``down`` is positive below home.
- Both directions go through Earth-centred Earth-fixed (ECEF) coordinates, with the
  closed-form (Heikkinen / Zhu) ECEF -> geodetic solution, so there is no flat-Earth
  approximation: the round-trip error is at the nanometre level at 10 km and far
  below a millimetre at 1000 km.
- Functions accept one point or stacks: ``ned_from_geodetic`` takes scalars or
  arrays of the same shape and returns ``(..., 3)``; ``geodetic_from_ned`` takes
  ``(3,)`` or ``(..., 3)`` and returns a tuple of floats or arrays.

Only numpy and math; no I/O. Used by the SITL's MAVLink layer (GLOBAL_POSITION_INT,
GPS_RAW_INT, HOME_POSITION) and by the companion to build its mission frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

WGS84_A_M = 6378137.0
"""WGS84 semi-major axis [m]."""
WGS84_F = 1.0 / 298.257223563
"""WGS84 flattening [-]."""
WGS84_B_M = WGS84_A_M * (1.0 - WGS84_F)
"""WGS84 semi-minor axis [m]."""
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)
"""First eccentricity squared [-]."""
WGS84_EP2 = WGS84_E2 / (1.0 - WGS84_E2)
"""Second eccentricity squared [-]."""


@dataclass(frozen=True)
class GeoPoint:
    """A WGS84 position.

    Attributes:
        lat_deg: latitude [deg], -90..90.
        lon_deg: longitude [deg], -180..180.
        alt_m: altitude [m] (treated as height above the ellipsoid; see module doc).
    """

    lat_deg: float
    lon_deg: float
    alt_m: float

    def __post_init__(self) -> None:
        for name in ("lat_deg", "lon_deg", "alt_m"):
            v = getattr(self, name)
            if not math.isfinite(v):
                raise ValueError(f"GeoPoint.{name} must be finite, got {v!r}")
        if not -90.0 <= self.lat_deg <= 90.0:
            raise ValueError(f"GeoPoint.lat_deg must be in [-90, 90], got {self.lat_deg}")
        if not -180.0 <= self.lon_deg <= 180.0:
            raise ValueError(f"GeoPoint.lon_deg must be in [-180, 180], got {self.lon_deg}")


def ecef_from_geodetic(lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike) -> FloatArray:
    """ECEF position [m], shape ``(..., 3)``, of geodetic coordinates (deg, deg, m)."""
    lat = np.radians(np.asarray(lat_deg, dtype=float))
    lon = np.radians(np.asarray(lon_deg, dtype=float))
    h = np.asarray(alt_m, dtype=float)
    sin_lat = np.sin(lat)
    cos_lat = np.cos(lat)
    n = WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * sin_lat * sin_lat)
    x = (n + h) * cos_lat * np.cos(lon)
    y = (n + h) * cos_lat * np.sin(lon)
    z = (n * (1.0 - WGS84_E2) + h) * sin_lat
    return np.stack(np.broadcast_arrays(x, y, z), axis=-1)


def geodetic_from_ecef(ecef_m: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Geodetic (lat_deg, lon_deg, alt_m) of ECEF positions ``(..., 3)`` [m].

    Closed form (Heikkinen 1982, as given by Zhu 1993): exact to rounding for any
    point farther than ~43 km from the Earth's centre.
    """
    p_ecef = np.asarray(ecef_m, dtype=float)
    x = p_ecef[..., 0]
    y = p_ecef[..., 1]
    z = p_ecef[..., 2]
    a = WGS84_A_M
    b = WGS84_B_M
    e2 = WGS84_E2
    r2 = x * x + y * y
    r = np.sqrt(r2)
    ee2 = a * a - b * b
    f = 54.0 * b * b * z * z
    g = r2 + (1.0 - e2) * z * z - e2 * ee2
    c = e2 * e2 * f * r2 / (g * g * g)
    s = np.cbrt(1.0 + c + np.sqrt(c * c + 2.0 * c))
    k = s + 1.0 + 1.0 / s
    p = f / (3.0 * k * k * g * g)
    q = np.sqrt(1.0 + 2.0 * e2 * e2 * p)
    r0 = -(p * e2 * r) / (1.0 + q) + np.sqrt(
        np.maximum(
            0.5 * a * a * (1.0 + 1.0 / q) - p * (1.0 - e2) * z * z / (q * (1.0 + q)) - 0.5 * p * r2,
            0.0,
        )
    )
    dr = r - e2 * r0
    u = np.sqrt(dr * dr + z * z)
    v = np.sqrt(dr * dr + (1.0 - e2) * z * z)
    z0 = b * b * z / (a * v)
    alt = u * (1.0 - b * b / (a * v))
    lat = np.arctan2(z + WGS84_EP2 * z0, r)
    lon = np.arctan2(y, x)
    return np.degrees(lat), np.degrees(lon), alt


def _ned_rotation(home: GeoPoint) -> FloatArray:
    """Rotation matrix taking ECEF vectors to NED at ``home`` (rows: N, E, D)."""
    lat = math.radians(home.lat_deg)
    lon = math.radians(home.lon_deg)
    sl, cl = math.sin(lat), math.cos(lat)
    so, co = math.sin(lon), math.cos(lon)
    return np.array(
        [
            [-sl * co, -sl * so, cl],
            [-so, co, 0.0],
            [-cl * co, -cl * so, -sl],
        ]
    )


def ned_from_geodetic(
    lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike, home: GeoPoint
) -> FloatArray:
    """Local NED position [m] about ``home`` of geodetic coordinates (deg, deg, m).

    Returns shape ``(3,)`` for scalars, ``(..., 3)`` for arrays.
    """
    ecef = ecef_from_geodetic(lat_deg, lon_deg, alt_m)
    ecef0 = ecef_from_geodetic(home.lat_deg, home.lon_deg, home.alt_m)
    rot = _ned_rotation(home)
    out: FloatArray = (ecef - ecef0) @ rot.T
    return out


def geodetic_from_ned(
    ned_m: ArrayLike, home: GeoPoint
) -> tuple[float, float, float] | tuple[FloatArray, FloatArray, FloatArray]:
    """Geodetic (lat_deg, lon_deg, alt_m) of local NED positions [m] about ``home``.

    ``ned_m`` is ``(3,)`` (returns three floats) or ``(..., 3)`` (returns three arrays).
    """
    ned = np.asarray(ned_m, dtype=float)
    if ned.shape[-1:] != (3,):
        raise ValueError(f"ned_m: expected shape (..., 3), got {ned.shape}")
    ecef0 = ecef_from_geodetic(home.lat_deg, home.lon_deg, home.alt_m)
    ecef = ecef0 + ned @ _ned_rotation(home)
    lat, lon, alt = geodetic_from_ecef(ecef)
    if ned.ndim == 1:
        return float(lat), float(lon), float(alt)
    return lat, lon, alt


class NedFrame:
    """A home's local NED frame with its ECEF origin and rotation precomputed.

    The scalar methods use ``math`` only (about 10x faster than the numpy functions
    for one point), for per-message telemetry; results equal the module functions.
    """

    def __init__(self, home: GeoPoint) -> None:
        self.home = home
        e0 = ecef_from_geodetic(home.lat_deg, home.lon_deg, home.alt_m)
        self._x0, self._y0, self._z0 = (float(v) for v in e0)
        self._r = [[float(v) for v in row] for row in _ned_rotation(home)]

    def geodetic(self, north_m: float, east_m: float, down_m: float) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_m) of one NED point [m] about home."""
        r = self._r
        x = self._x0 + r[0][0] * north_m + r[1][0] * east_m + r[2][0] * down_m
        y = self._y0 + r[0][1] * north_m + r[1][1] * east_m + r[2][1] * down_m
        z = self._z0 + r[0][2] * north_m + r[1][2] * east_m + r[2][2] * down_m
        return _geodetic_from_ecef_scalar(x, y, z)

    def ned(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        """(north_m, east_m, down_m) of one geodetic point about home."""
        lat = math.radians(lat_deg)
        lon = math.radians(lon_deg)
        sl = math.sin(lat)
        n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * sl * sl)
        cl = math.cos(lat)
        dx = (n + alt_m) * cl * math.cos(lon) - self._x0
        dy = (n + alt_m) * cl * math.sin(lon) - self._y0
        dz = (n * (1.0 - WGS84_E2) + alt_m) * sl - self._z0
        r = self._r
        return (
            r[0][0] * dx + r[0][1] * dy + r[0][2] * dz,
            r[1][0] * dx + r[1][1] * dy + r[1][2] * dz,
            r[2][0] * dx + r[2][1] * dy + r[2][2] * dz,
        )


def _geodetic_from_ecef_scalar(x: float, y: float, z: float) -> tuple[float, float, float]:
    """Scalar ``geodetic_from_ecef`` (same closed form, math only)."""
    a = WGS84_A_M
    b = WGS84_B_M
    e2 = WGS84_E2
    r2 = x * x + y * y
    r = math.sqrt(r2)
    f = 54.0 * b * b * z * z
    g = r2 + (1.0 - e2) * z * z - e2 * (a * a - b * b)
    c = e2 * e2 * f * r2 / (g * g * g)
    s = (1.0 + c + math.sqrt(c * c + 2.0 * c)) ** (1.0 / 3.0)
    k = s + 1.0 + 1.0 / s
    p = f / (3.0 * k * k * g * g)
    q = math.sqrt(1.0 + 2.0 * e2 * e2 * p)
    inner = 0.5 * a * a * (1.0 + 1.0 / q) - p * (1.0 - e2) * z * z / (q * (1.0 + q)) - 0.5 * p * r2
    r0 = -(p * e2 * r) / (1.0 + q) + math.sqrt(max(inner, 0.0))
    dr = r - e2 * r0
    u = math.sqrt(dr * dr + z * z)
    v = math.sqrt(dr * dr + (1.0 - e2) * z * z)
    z0 = b * b * z / (a * v)
    alt = u * (1.0 - b * b / (a * v))
    return (
        math.degrees(math.atan2(z + WGS84_EP2 * z0, r)),
        math.degrees(math.atan2(y, x)),
        alt,
    )
