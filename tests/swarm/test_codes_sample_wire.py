"""Pure parts of the swarm link: fm_status/fm_shape codes, sample checks, the GPI round trip."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.formation.shapes import SHAPES
from companion.swarm.codes import (
    DecisionCode,
    PhaseCode,
    pack_shape,
    pack_status,
    unpack_shape,
    unpack_status,
)
from companion.swarm.sample import shape_params_error
from companion.swarm.wire import (
    GlobalPositionFields,
    decode_position,
    encode_position,
    heading_cdeg,
)
from uavcore.geo import GeoPoint, NedFrame

from .conftest import FRAME, make_sample


@pytest.mark.parametrize(
    "fields", [(0, 0, 0, 0), (255, 255, 255, 127), (7, 2, 3, 1), (1, 0, 255, 64)]
)
def test_status_round_trip(fields: tuple[int, int, int, int]) -> None:
    value = pack_status(*fields)
    assert 0 <= value < 2**31  # a non-negative int32 (NAMED_VALUE_INT.value)
    assert tuple(unpack_status(value)) == fields


@pytest.mark.parametrize("fields", [(0, 0), (255, 65535), (6, 1), (3, 300)])
def test_shape_round_trip(fields: tuple[int, int]) -> None:
    value = pack_shape(*fields)
    assert 0 <= value < 2**24
    assert tuple(unpack_shape(value)) == fields


@pytest.mark.parametrize(
    ("args", "name"),
    [((256, 0, 0, 0), "phase"), ((0, -1, 0, 0), "slot"), ((0, 0, 0, 128), "decision")],
)
def test_status_range_checks(args: tuple[int, int, int, int], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        pack_status(*args)


def test_unpack_rejects_out_of_range() -> None:
    for bad in (-1, 2**31):
        with pytest.raises(ValueError):
            unpack_status(bad)
    for bad in (-1, 2**24):
        with pytest.raises(ValueError):
            unpack_shape(bad)
    with pytest.raises(ValueError, match="generation"):
        pack_shape(0, 65536)


def test_phase_and_decision_codes_by_name() -> None:
    assert PhaseCode.of("mission") is PhaseCode.MISSION
    assert PhaseCode.of("nonsense") is PhaseCode.UNKNOWN
    assert DecisionCode.of("follow") is DecisionCode.FOLLOW
    assert max(DecisionCode) <= 127 and max(PhaseCode) <= 255


def test_sample_checks() -> None:
    s = make_sample()
    assert not s.pos_ned_m.flags.writeable
    for kw in (
        {"pos_ned_m": np.array([np.nan, 0.0, 0.0])},
        {"pos_ned_m": np.array([2e5, 0.0, 0.0])},
        {"vel_ned_m_s": np.array([0.0, 400.0, 0.0])},
        {"vel_ned_m_s": np.zeros(2)},
        {"roll_rad": math.inf},
        {"yaw_rate_rad_s": math.nan},
        {"mission_t_s": -0.5},
        {"mission_t_s": math.nan},
        {"health": 9},
        {"shape_code": len(SHAPES)},
        {"decision": 128},
        {"sysid": 256},
        {"stamp_ms": -1},
    ):
        with pytest.raises(ValueError):
            make_sample(**kw)
    assert make_sample(mission_t_s=-1.0).mission_t_s == -1.0
    assert make_sample(sysid=0).sysid == 0  # our own, before publish


def test_sample_checks_of_types_and_the_other_fields() -> None:
    for kw in (
        {"slot": True},  # a bool is not an integer code
        {"member": 1.0},
        {"phase": 256},
        {"shape_generation": -1},
        {"vel_ned_m_s": np.array([0.0, 0.0, -math.inf])},
        {"pos_ned_m": np.array([0.0, 99_999.0, 1000.0])},  # beyond 100 km in 3-D
        {"pitch_rad": 7.0},
        {"yaw_rad": math.nan},
        {"yaw_rate_rad_s": 101.0},
        {"spacing_m": -1.0},
        {"spacing_m": math.inf},
        {"received_wall_s": math.nan},
    ):
        with pytest.raises(ValueError):
            make_sample(**kw)
    s = make_sample(slot=np.int64(3), phase=PhaseCode.MISSION, pos_ned_m=[[1.0], [2.0], [3.0]])
    assert s.slot == 3 and s.phase == 7 and s.pos_ned_m.shape == (3,)
    assert s.pos_ned_m.dtype == np.float64 and not s.vel_ned_m_s.flags.writeable


@pytest.mark.parametrize(
    "pos",
    [
        (0.0, 0.0, 0.0),
        (12.345, -67.891, -25.432),
        (-950.7, 1203.3, -120.0),
        (25_000.0, -40_000.0, -3000.0),
        (99_000.0, 0.0, 10.0),
    ],
)
@pytest.mark.parametrize("origin_lat", [47.397742, -33.9, 0.0, 78.2])
def test_position_round_trip_within_2cm(pos: tuple[float, float, float], origin_lat: float) -> None:
    frame = NedFrame(GeoPoint(origin_lat, 8.545594, 488.0))
    vel = np.array([3.217, -1.004, 0.456])
    f = encode_position(5, np.array(pos), vel, 1.0, frame)
    p, v = decode_position(f, frame)
    assert float(np.linalg.norm(p - np.array(pos))) < 0.02
    assert float(np.max(np.abs(v - vel))) <= 0.005 + 1e-12
    assert f.relative_alt_mm == round(-pos[2] * 1000)


def test_heading() -> None:
    assert heading_cdeg(0.0) == 0
    assert heading_cdeg(-math.pi / 2) == 27000
    assert heading_cdeg(math.pi) == 18000
    assert heading_cdeg(2 * math.pi - 1e-9) == 0
    assert all(0 <= heading_cdeg(y) <= 35999 for y in np.linspace(-7.0, 7.0, 999))


def test_decode_rejects_out_of_range_fields() -> None:
    good = encode_position(5, np.zeros(3), np.zeros(3), 0.0, FRAME)
    for change in ({"lat_e7": 950_000_000}, {"lon_e7": -1_800_000_001}, {"hdg_cdeg": 36000}):
        bad = GlobalPositionFields(**{**good.__dict__, **change})
        with pytest.raises(ValueError):
            decode_position(bad, FRAME)
    unknown_hdg = GlobalPositionFields(**{**good.__dict__, "hdg_cdeg": 65535})
    decode_position(unknown_hdg, FRAME)


def test_shape_params() -> None:
    assert shape_params_error(0.0, 0.0) is None
    assert shape_params_error(float(len(SHAPES) - 1), 12.5) is None
    for p1, p2 in ((math.nan, 0.0), (1.5, 0.0), (-1.0, 0.0), (len(SHAPES), 0.0), (0.0, -1.0),
                   (0.0, math.inf), (0.0, 5000.0)):  # fmt: skip
        assert shape_params_error(p1, p2) is not None
