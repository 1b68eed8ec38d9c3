"""uavcore.geo: exact WGS84 <-> local NED (pure)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uavcore.geo import (
    GeoPoint,
    NedFrame,
    ecef_from_geodetic,
    geodetic_from_ecef,
    geodetic_from_ned,
    ned_from_geodetic,
)

HOME = GeoPoint(47.397742, 8.545594, 488.0)


@settings(max_examples=300, deadline=None)
@given(
    lat=st.floats(-89.0, 89.0),
    lon=st.floats(-180.0, 180.0),
    alt=st.floats(-500.0, 9000.0),
    n=st.floats(-10_000.0, 10_000.0),
    e=st.floats(-10_000.0, 10_000.0),
    d=st.floats(-3000.0, 300.0),
)
def test_round_trip_below_1mm_at_10km(lat, lon, alt, n, e, d) -> None:
    home = GeoPoint(lat, lon, alt)
    ned = np.array([n, e, d])
    back = ned_from_geodetic(*geodetic_from_ned(ned, home), home)
    assert np.max(np.abs(back - ned)) < 1e-3


def test_known_geometry() -> None:
    # 1 arc-second of latitude at 47.4 deg is ~30.88 m; up is minus down
    lat, lon, alt = geodetic_from_ned(np.zeros(3), HOME)
    assert (lat, lon, alt) == pytest.approx((HOME.lat_deg, HOME.lon_deg, HOME.alt_m), abs=1e-9)
    ned = ned_from_geodetic(HOME.lat_deg + 1 / 3600, HOME.lon_deg, HOME.alt_m, HOME)
    assert ned[0] == pytest.approx(30.88, abs=0.02) and abs(ned[1]) < 1e-6
    ned = ned_from_geodetic(HOME.lat_deg, HOME.lon_deg, HOME.alt_m + 100.0, HOME)
    assert ned == pytest.approx([0.0, 0.0, -100.0], abs=1e-6)
    # 10 km east: the tangent plane drops below the ellipsoid by ~ d^2 / 2R = 7.8 m
    lat, lon, alt = geodetic_from_ned(np.array([0.0, 10_000.0, 0.0]), HOME)
    assert alt - HOME.alt_m == pytest.approx(7.85, abs=0.05)


def test_vectorised_matches_scalar() -> None:
    pts = np.array([[0.0, 0.0, 0.0], [100.0, -50.0, -10.0], [-9000.0, 4000.0, 20.0]])
    lat, lon, alt = geodetic_from_ned(pts, HOME)
    assert lat.shape == (3,)
    back = ned_from_geodetic(lat, lon, alt, HOME)
    assert back.shape == (3, 3) and np.allclose(back, pts, atol=1e-6)
    for i in range(3):
        assert geodetic_from_ned(pts[i], HOME) == pytest.approx((lat[i], lon[i], alt[i]))


def test_ecef_poles_and_equator() -> None:
    assert ecef_from_geodetic(0.0, 0.0, 0.0) == pytest.approx([6378137.0, 0.0, 0.0])
    assert ecef_from_geodetic(90.0, 0.0, 0.0)[2] == pytest.approx(6356752.314245, abs=1e-5)
    for lat in (-90.0, -45.0, 0.0, 60.0, 90.0):
        got = geodetic_from_ecef(ecef_from_geodetic(lat, 10.0, 123.0))
        assert float(got[0]) == pytest.approx(lat, abs=1e-9)
        assert float(got[2]) == pytest.approx(123.0, abs=1e-6)


def test_geopoint_validates() -> None:
    with pytest.raises(ValueError, match="lat_deg"):
        GeoPoint(91.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="alt_m"):
        GeoPoint(0.0, 0.0, math.nan)
    with pytest.raises(ValueError, match="shape"):
        geodetic_from_ned(np.zeros(2), HOME)


@settings(max_examples=200, deadline=None)
@given(
    n=st.floats(-20_000.0, 20_000.0),
    e=st.floats(-20_000.0, 20_000.0),
    d=st.floats(-5000.0, 500.0),
)
def test_scalar_frame_matches_vectorised(n, e, d) -> None:
    frame = NedFrame(HOME)
    lat, lon, alt = frame.geodetic(n, e, d)
    ref = geodetic_from_ned(np.array([n, e, d]), HOME)
    assert (lat, lon) == pytest.approx(ref[:2], abs=1e-11)
    assert alt == pytest.approx(ref[2], abs=1e-6)
    assert frame.ned(lat, lon, alt) == pytest.approx((n, e, d), abs=1e-6)
