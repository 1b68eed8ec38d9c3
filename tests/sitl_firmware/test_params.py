"""Parameter store: tables, set validation, persistence, gains to the attitude loop."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from companion.control.gains import load_gains
from sitl_sim.firmware.api import ParamType, Persona
from sitl_sim.firmware.params import ParamStore

from .sim import ROOT, make_firmware

GAINS = load_gains(ROOT / "configs" / "gains" / "x500_quadx.toml")


@pytest.mark.parametrize("persona", [Persona.PX4, Persona.ARDUPILOT])
def test_table_is_consistent(persona: Persona) -> None:
    ps = ParamStore(persona, GAINS)
    n = ps.count()
    assert n > 20
    names = set()
    for i in range(n):
        pv = ps.by_index(i)
        assert pv is not None
        assert (pv.index, pv.count) == (i, n)
        assert len(pv.name) <= 16 and pv.name not in names
        names.add(pv.name)
        assert pv.type in (ParamType.INT32, ParamType.REAL32)
        if pv.type == ParamType.INT32:
            assert pv.value == round(pv.value)
        assert ps.by_name(pv.name) == pv
    assert ps.by_index(n) is None and ps.by_index(-1) is None
    assert ps.by_name("NOPE") is None


def test_px4_defaults_served_as_px4() -> None:
    ps = ParamStore(Persona.PX4, GAINS, sysid=3)
    want = {
        "MIS_TAKEOFF_ALT": (2.5, ParamType.REAL32),
        "RTL_RETURN_ALT": (60.0, ParamType.REAL32),
        "COM_OF_LOSS_T": (1.0, ParamType.REAL32),
        "COM_OBL_RC_ACT": (0.0, ParamType.INT32),
        "COM_FAIL_ACT_T": (5.0, ParamType.REAL32),
        "COM_DISARM_PRFLT": (10.0, ParamType.REAL32),
        "COM_DISARM_LAND": (2.0, ParamType.REAL32),
        "MPC_LAND_SPEED": (0.7, ParamType.REAL32),
        "MAV_SYS_ID": (3.0, ParamType.INT32),
        "BS_ROLL_K1": (GAINS.attitude.roll.k1, ParamType.REAL32),
        "BS_POSZ_C2": (GAINS.position.z.c2, ParamType.REAL32),
    }
    for name, (value, typ) in want.items():
        pv = ps.by_name(name)
        assert pv is not None, name
        assert (pv.value, pv.type) == (pytest.approx(value), typ), name


def test_ardupilot_defaults() -> None:
    ps = ParamStore(Persona.ARDUPILOT, GAINS)
    for name, value in {"GUID_OPTIONS": 0, "GUID_TIMEOUT": 3.0, "WPNAV_SPEED_UP": 250,
                        "WPNAV_SPEED_DN": 150, "LAND_SPEED": 50, "DISARM_DELAY": 10,
                        "RTL_ALT": 1500, "SYSID_THISMAV": 1}.items():  # fmt: skip
        assert ps.get(name) == value, name
    assert not ps.has("COM_OF_LOSS_T")


def test_set_validation() -> None:
    ps = ParamStore(Persona.PX4, GAINS)
    v0 = ps.version
    for name, value, needle in [
        ("NOT_A_PARAM", 1.0, "unknown"),
        ("COM_OF_LOSS_T", math.nan, "finite"),
        ("COM_OF_LOSS_T", math.inf, "finite"),
        ("COM_OF_LOSS_T", -1.0, "out of range"),
        ("COM_OBL_RC_ACT", 9, "out of range"),
        ("COM_OBL_RC_ACT", 2.5, "integer"),
        ("BS_ROLL_K1", 0.0, "out of range"),
    ]:
        err = ps.set(name, value)
        assert isinstance(err, str) and needle in err, (name, err)
    assert ps.version == v0
    assert ps.get("COM_OF_LOSS_T") == 1.0
    pv = ps.set("COM_OF_LOSS_T", 3.0)
    assert not isinstance(pv, str) and pv.value == 3.0 and ps.version == v0 + 1
    pv = ps.set("COM_OBL_RC_ACT", 4.0)
    assert not isinstance(pv, str) and pv.value == 4.0 and pv.type == ParamType.INT32


def test_defaults_override_and_listener() -> None:
    ps = ParamStore(Persona.ARDUPILOT, GAINS, defaults={"SIM_EKF_READY_T": 0.0})
    assert ps.get("SIM_EKF_READY_T") == 0.0 and ps.non_default() == {}
    with pytest.raises(ValueError, match="GUID_TIMEOUT"):
        ParamStore(Persona.ARDUPILOT, GAINS, defaults={"GUID_TIMEOUT": 99.0})
    seen: list[tuple[str, float]] = []
    ps.subscribe(lambda n, v: seen.append((n, v)))
    ps.set("GUID_OPTIONS", 8)
    ps.set("GUID_OPTIONS", 8)  # no change: no callback
    assert seen == [("GUID_OPTIONS", 8.0)]


def test_persistence_roundtrip(tmp_path: Path) -> None:
    path = tmp_path / "v1" / "params.json"
    ps = ParamStore(Persona.PX4, GAINS, persist_path=path)
    assert not path.exists()
    assert not isinstance(ps.set("MIS_TAKEOFF_ALT", 4.0), str)
    assert isinstance(ps.set("MIS_TAKEOFF_ALT", -3.0), str)
    data = json.loads(path.read_text())
    assert data == {"persona": "px4", "params": {"MIS_TAKEOFF_ALT": 4.0}}
    again = ParamStore(Persona.PX4, GAINS, persist_path=path)
    assert again.get("MIS_TAKEOFF_ALT") == 4.0
    # a hand-edited file with junk: junk skipped and reported, good values kept
    path.write_text(
        json.dumps({"params": {"MIS_TAKEOFF_ALT": 5.0, "BOGUS": 1, "COM_OF_LOSS_T": -9}})
    )
    third = ParamStore(Persona.PX4, GAINS, persist_path=path)
    assert third.get("MIS_TAKEOFF_ALT") == 5.0 and third.get("COM_OF_LOSS_T") == 1.0
    assert len(third.load_warnings) == 2
    path.write_text("{not json")
    with pytest.raises(ValueError, match="unreadable"):
        ParamStore(Persona.PX4, GAINS, persist_path=path)


def test_gain_params_rebuild_attitude_params() -> None:
    fw = make_firmware("px4")
    before = fw.attitude_params()
    assert before.roll.k1 == pytest.approx(GAINS.attitude.roll.k1)
    v = fw.params_version
    assert not isinstance(fw.params.set("BS_ROLL_K1", 9.0), str)
    assert fw.params_version == v + 1
    after = fw.attitude_params()
    assert after.roll.k1 == 9.0 and after.pitch.k1 == before.pitch.k1
    assert not isinstance(fw.params.set("BS_POSZ_K2", 0.0), str)
    assert fw.position_params().z.k2 == 0.0
