"""Airframe files: each kind of mistake gets one clear message naming file, key, value, rule."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import AIRFRAME_FILES, ROOT
from uavcore.airframe import Airframe, load_airframe
from uavcore.schema import ConfigError

OS4 = (ROOT / "configs" / "vehicles" / "os4_plus.toml").read_text()


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    return p


def _error(tmp_path: Path, text: str) -> ConfigError:
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_airframe(path)
    assert str(path) in str(info.value)
    return info.value


def test_shipped_airframes_load(airframe: Airframe) -> None:
    assert airframe.max_thrust_n > airframe.body.mass_kg * 9.8
    assert 0.0 < airframe.hover_thrust_norm < 1.0


def test_shipped_airframes_are_the_ones_the_issue_names() -> None:
    frames = {load_airframe(p).airframe.frame for p in AIRFRAME_FILES}
    assert {"plus", "quad_x"} <= frames
    os4 = load_airframe(ROOT / "configs" / "vehicles" / "os4_plus.toml")
    assert (os4.body.mass_kg, os4.body.arm_length_m) == (0.65, 0.23)
    assert os4.rotor.thrust_coeff_n_s2 == 3.13e-5 and os4.rotor.drag_torque_coeff_n_m_s2 == 7.5e-7


def test_every_field_names_its_unit_or_is_dimensionless() -> None:
    """Keys carry their unit (suffix) so a field engineer never guesses."""
    import dataclasses

    from uavcore import airframe as A

    unitless = {"name", "frame", "description", "drag_coeff_x", "drag_coeff_y", "drag_coeff_z"}
    for cls in (A.Body, A.Rotor, A.Motor, A.AirframeInfo):
        for f in dataclasses.fields(cls):
            if f.name in unitless:
                continue
            assert re.search(
                r"_(kg|m|m2|kg_m2|kg_m3|s|us|rad_s|n_s2|n_m_s2|n_s2_rad_m|n_s2_rad)$", f.name
            ), f.name
            assert f.metadata.get("unit"), f.name


def test_missing_key(tmp_path: Path) -> None:
    err = _error(tmp_path, OS4.replace("mass_kg = 0.65\n", ""))
    assert err.key == "body.mass_kg" and "missing" in str(err)


def test_unknown_key(tmp_path: Path) -> None:
    err = _error(tmp_path, OS4.replace("mass_kg = 0.65", "mass_kg = 0.65\nmas_kg = 1.0"))
    assert err.key == "body.mas_kg" and "unknown key" in str(err) and "mass_kg" in str(err)


def test_unknown_table(tmp_path: Path) -> None:
    err = _error(tmp_path, OS4 + "\n[battery]\ncells = 4\n")
    assert err.key == "battery"


def test_wrong_type(tmp_path: Path) -> None:
    err = _error(tmp_path, OS4.replace("mass_kg = 0.65", 'mass_kg = "heavy"'))
    assert err.key == "body.mass_kg" and err.value == "heavy" and "number" in str(err)


def test_wrong_type_for_an_integer(tmp_path: Path) -> None:
    err = _error(tmp_path, OS4.replace("pwm_min_us = 1000", "pwm_min_us = 1000.5"))
    assert err.key == "motor.pwm_min_us" and "integer" in str(err)


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        ("mass_kg = 0.65", "mass_kg = -0.65", "body.mass_kg"),
        ("time_constant_s = 0.02", "time_constant_s = 0.0", "motor.time_constant_s"),
        ("inertia_xx_kg_m2 = 7.5e-3", "inertia_xx_kg_m2 = nan", "body.inertia_xx_kg_m2"),
        ('frame = "plus"', 'frame = "hexa"', "airframe.frame"),
    ],
)
def test_out_of_range(tmp_path: Path, old: str, new: str, key: str) -> None:
    err = _error(tmp_path, OS4.replace(old, new))
    assert err.key == key
    assert "must be" in str(err)


def test_hover_thrust_above_max_thrust_is_non_physical(tmp_path: Path) -> None:
    err = _error(
        tmp_path, OS4.replace("speed_at_pwm_max_rad_s = 400.0", "speed_at_pwm_max_rad_s = 220.0")
    )
    assert err.key == "motor.speed_at_pwm_max_rad_s"
    assert "non-physical" in str(err) and "cannot hover" in str(err)


def test_inertia_violating_the_triangle_inequality_is_non_physical(tmp_path: Path) -> None:
    err = _error(tmp_path, OS4.replace("inertia_zz_kg_m2 = 1.3e-2", "inertia_zz_kg_m2 = 2.0e-2"))
    assert err.key == "body.inertia_zz_kg_m2" and "non-physical" in str(err)


def test_pwm_range_must_be_increasing(tmp_path: Path) -> None:
    err = _error(tmp_path, OS4.replace("pwm_max_us = 2000", "pwm_max_us = 900"))
    assert err.key == "motor.pwm_max_us"


def test_not_toml_and_missing_file(tmp_path: Path) -> None:
    err = _error(tmp_path, "this is = = not toml")
    assert "not valid TOML" in str(err)
    with pytest.raises(ConfigError, match="file not found"):
        load_airframe(tmp_path / "nope.toml")


@pytest.mark.parametrize(
    "text",
    [
        OS4.replace("mass_kg = 0.65\n", ""),
        OS4.replace("mass_kg = 0.65", 'mass_kg = "x"'),
        OS4.replace("speed_at_pwm_max_rad_s = 400.0", "speed_at_pwm_max_rad_s = 100.0"),
    ],
)
def test_the_demo_cli_reports_a_bad_airframe_in_one_line_without_traceback(
    tmp_path: Path, text: str
) -> None:
    path = _write(tmp_path, text)
    proc = subprocess.run(
        [sys.executable, "-m", "sitl_sim.demo", "--airframe", str(path), "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and str(path) in lines[0] and "error" in lines[0]
