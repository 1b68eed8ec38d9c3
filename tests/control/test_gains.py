"""Gains files: shipped files load and are well designed; every bad-file kind is a ConfigError."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from companion.control import gains as gmod
from uavcore.airframe import load_airframe
from uavcore.schema import ConfigError

ROOT = Path(__file__).resolve().parents[2]
NAMES = ["os4_plus", "x500_quadx"]


def text(name: str = "os4_plus") -> str:
    return (ROOT / f"configs/gains/{name}.toml").read_text()


def write(tmp_path: Path, body: str) -> Path:
    p = tmp_path / "gains.toml"
    p.write_text(body)
    return p


def replace_in_table(body: str, table: str, key: str, new_line: str | None) -> str:
    """Replace (or delete, new_line=None) ``key = ...`` inside ``[table]``."""
    start = body.index(f"[{table}]\n")
    end = body.find("\n[", start + 1)
    end = len(body) if end < 0 else end
    section = body[start:end]
    pat = re.compile(rf"^{re.escape(key)}\s*=.*$", re.M)
    assert pat.search(section), (table, key)
    section = pat.sub("" if new_line is None else new_line, section, count=1)
    return body[:start] + section + body[end:]


@pytest.mark.parametrize("name", NAMES)
def test_shipped_gains_load_and_are_well_damped(name: str) -> None:
    g = gmod.load_gains(ROOT / f"configs/gains/{name}.toml")
    af = load_airframe(ROOT / f"configs/vehicles/{name}.toml")
    ap = gmod.attitude_params(g, af)
    pp = gmod.position_params(g, af)
    for axes, lo, hi in ((ap.gains[:2], 8.0, 15.0), (pp.gains[:2], 1.0, 2.0)):
        for ax in axes:
            roots = np.roots([1.0, ax.kd, ax.kp, ax.ki])
            pair = roots[np.abs(roots.imag) > 1e-9]
            assert len(pair) == 2
            wn = abs(pair[0])
            zeta = -pair[0].real / wn
            assert lo <= wn <= hi, (ax.axis, wn)
            assert 0.6 <= zeta <= 1.0, (ax.axis, zeta)
            assert np.all(roots.real < 0.0)
    assert ap.yaw.is_pd  # paper: PD for yaw
    assert np.all(ap.moment_limit_frd_n_m < gmod.max_moments_n_m(af))
    assert pp.thrust_max_n > af.body.mass_kg * 9.80665 / np.cos(pp.max_tilt_rad)


def test_max_moments_per_frame() -> None:
    plus = load_airframe(ROOT / "configs/vehicles/os4_plus.toml")
    m = gmod.max_moments_n_m(plus)
    assert m[0] == pytest.approx(0.23 * 3.13e-5 * 400.0**2)
    assert m[2] == pytest.approx(2 * 7.5e-7 * 400.0**2)
    x = load_airframe(ROOT / "configs/vehicles/x500_quadx.toml")
    mx = gmod.max_moments_n_m(x)
    assert mx[0] == pytest.approx(2 * 0.246 / np.sqrt(2) * 8.54858e-6 * 1000.0**2)


def test_airframe_mismatch_rejected() -> None:
    g = gmod.load_gains(ROOT / "configs/gains/os4_plus.toml")
    x500 = load_airframe(ROOT / "configs/vehicles/x500_quadx.toml")
    with pytest.raises(ValueError, match=r"info\.airframe"):
        gmod.attitude_params(g, x500)
    gmod.attitude_params(g, x500, strict=False)


def test_thrust_limit_below_weight_rejected(tmp_path: Path) -> None:
    body = replace_in_table(
        text("x500_quadx"), "position", "max_thrust_frac", "max_thrust_frac = 0.5"
    )
    g = gmod.load_gains(write(tmp_path, body))
    with pytest.raises(ValueError, match="max_thrust_frac"):
        gmod.position_params(g, load_airframe(ROOT / "configs/vehicles/x500_quadx.toml"))


@pytest.mark.parametrize(
    ("table", "key", "line", "want_key", "want_value"),
    [
        # missing key
        ("attitude.roll", "k1", None, "attitude.roll.k1", None),
        ("position", "max_tilt_deg", None, "position.max_tilt_deg", None),
        # unknown key
        ("position.z", "c2", "c2 = 2.9\nc3 = 1.0", "position.z.c3", None),
        # wrong type
        ("attitude.yaw", "k2", 'k2 = "zero"', "attitude.yaw.k2", "zero"),
        ("info", "name", "name = 3", "info.name", 3),
        # out of range: zero or negative k1, negative k2, c1 = 0, tilt >= 90
        ("attitude.pitch", "k1", "k1 = 0.0", "attitude.pitch.k1", 0.0),
        ("position.x", "k1", "k1 = -1.5", "position.x.k1", -1.5),
        ("position.y", "k2", "k2 = -0.1", "position.y.k2", -0.1),
        ("attitude.roll", "c1", "c1 = 0", "attitude.roll.c1", 0),
        ("position", "max_tilt_deg", "max_tilt_deg = 90.0", "position.max_tilt_deg", 90.0),
        (
            "attitude",
            "roll_pitch_moment_frac",
            "roll_pitch_moment_frac = 1.5",
            "attitude.roll_pitch_moment_frac",
            1.5,
        ),
        # cross-field rule (__post_init__)
        ("position", "min_thrust_frac", "min_thrust_frac = 0.95", "position.max_thrust_frac", 0.9),
    ],
)
def test_bad_files_name_the_key(
    tmp_path: Path, table: str, key: str, line: str | None, want_key: str, want_value: object
) -> None:
    body = replace_in_table(text(), table, key, line)
    path = write(tmp_path, body)
    with pytest.raises(ConfigError) as exc:
        gmod.load_gains(path)
    err = exc.value
    assert err.key == want_key
    assert err.value == want_value
    assert str(path) in str(err) and want_key in str(err)


def test_missing_table_and_bad_toml(tmp_path: Path) -> None:
    body = text()
    start = body.index("[attitude.yaw]")
    end = body.index("[position]")
    with pytest.raises(ConfigError) as exc:
        gmod.load_gains(write(tmp_path, body[:start] + body[end:]))
    assert exc.value.key == "attitude.yaw"
    with pytest.raises(ConfigError, match="not valid TOML"):
        gmod.load_gains(write(tmp_path, "[info\nname = 1"))
    with pytest.raises(ConfigError, match="file not found"):
        gmod.load_gains(tmp_path / "nope.toml")


def test_absolute_moment_limit_overrides_fraction(tmp_path: Path) -> None:
    body = text().replace("yaw_moment_frac = 0.3", "yaw_moment_frac = 0.3\nyaw_moment_n_m = 0.05")
    g = gmod.load_gains(write(tmp_path, body))
    ap = gmod.attitude_params(g, load_airframe(ROOT / "configs/vehicles/os4_plus.toml"))
    assert ap.moment_limit_frd_n_m[2] == 0.05


def test_integral_limit_from_accel_limit() -> None:
    g = gmod.load_gains(ROOT / "configs/gains/os4_plus.toml")
    ap = gmod.attitude_params(g, load_airframe(ROOT / "configs/vehicles/os4_plus.toml"))
    # |KI * int e| <= 10 rad/s^2
    assert ap.integral_limit_rad_x_s[0] * ap.roll.ki == pytest.approx(10.0)
    assert np.isinf(ap.integral_limit_rad_x_s[2])  # yaw is PD
