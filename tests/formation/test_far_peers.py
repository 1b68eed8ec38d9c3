"""Far peers at a lower rate: the pure near/far rule and the config checks around it."""

from __future__ import annotations

import random
from pathlib import Path

import pytest

from companion.config import load_config
from companion.formation.far_peers import (
    FAR_PEER_EXTRA_M,
    BoundaryState,
    far_period_error,
    is_near,
    period_start_ms,
)
from companion.formation.member import STEER_BAND_M
from companion.mission import load_mission
from tests.troop_missions import straight_troop
from uavcore.schema import ConfigError

ROOT = Path(__file__).resolve().parents[2]


def _at(sysid: int, n: float, vel: tuple[float, float, float] = (0.0, 0.0, 0.0),
        leads: bool = False) -> BoundaryState:  # fmt: skip
    return BoundaryState(sysid, (n, 0.0, -10.0), vel, leads)


def test_the_decision_is_the_same_on_both_sides_to_the_bit() -> None:
    rng = random.Random(7)
    for _ in range(20_000):
        a = BoundaryState(rng.randint(1, 50), tuple(rng.uniform(-80, 80) for _ in range(3)),
                          tuple(rng.uniform(-6, 6) for _ in range(3)), False)  # type: ignore[arg-type]  # fmt: skip
        b = BoundaryState(rng.randint(51, 99), tuple(rng.uniform(-80, 80) for _ in range(3)),
                          tuple(rng.uniform(-6, 6) for _ in range(3)), False)  # type: ignore[arg-type]  # fmt: skip
        assert is_near(a, b, 30.0, 0.5) is is_near(b, a, 30.0, 0.5)


def test_distance_and_speed_bound() -> None:
    far_m, period_s = 30.0, 0.5
    assert is_near(_at(1, 0.0), _at(2, 29.99), far_m, period_s)
    assert not is_near(_at(1, 0.0), _at(2, 30.01), far_m, period_s)
    # 2 + 2 m/s closing over two periods' worth: the reach grows by 2 x 0.5 x 4 = 4 m
    a, b = _at(1, 0.0, (2.0, 0.0, 0.0)), _at(2, 33.9, (0.0, -2.0, 0.0))
    assert is_near(a, b, far_m, period_s)
    assert not is_near(a, _at(2, 34.1, (0.0, -2.0, 0.0)), far_m, period_s)


def test_leaders_and_unknown_states_are_always_near() -> None:
    far = _at(2, 500.0)
    assert is_near(_at(1, 0.0, leads=True), far, 30.0, 0.5)
    assert is_near(_at(1, 0.0), far._replace(leads=True), 30.0, 0.5)
    assert is_near(None, far, 30.0, 0.5) and is_near(far, None, 30.0, 0.5)
    assert not is_near(_at(1, 0.0), far, 30.0, 0.5)


def test_period_start_and_far_period_limit() -> None:
    assert [period_start_ms(t, 500) for t in (0, 499, 500, 1020)] == [0, 0, 500, 1000]
    assert far_period_error(5, 10.0, 1.0) is None  # 0.5 s = leader_timeout_s / 2
    why = far_period_error(6, 10.0, 1.0)
    assert why is not None and "0.6 s" in why and "leader_timeout_s / 2 = 0.5 s" in why
    assert far_period_error(6, 20.0, 1.0) is None


def test_the_margin_covers_the_steering_band() -> None:
    assert FAR_PEER_EXTRA_M >= STEER_BAND_M + 2.0


def _mission(tmp_path: Path, extra: str) -> Path:
    p = tmp_path / "m.toml"
    p.write_text(straight_troop("far", extra=extra))
    return p


def test_far_peer_m_inside_the_separation_reach_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as e:
        load_mission(_mission(tmp_path, "far_peer_m = 15.0\n"))
    assert e.value.key == "formation.far_peer_m" and e.value.value == 15.0
    assert "at least" in str(e.value) and "20 m" in str(e.value)  # 10 + 3 + 7
    assert load_mission(_mission(tmp_path, "far_peer_m = 20.0\n")).formation.far_peer_m == 20.0
    assert load_mission(_mission(tmp_path, "")).formation.far_peer_m == 0.0  # off by default


def test_a_far_period_longer_than_half_the_leader_timeout_is_refused(tmp_path: Path) -> None:
    m = _mission(tmp_path, "far_peer_m = 30.0\nfar_peer_every = 6\n")
    src = ROOT / "configs" / "fleet" / "field_troop" / "member0.toml"
    text = src.read_text().replace('file = "../../missions/paper_free.toml"', f'file = "{m}"')
    text = text.replace('"../../', f'"{ROOT / "configs"}/')  # the copy is elsewhere
    cfg = tmp_path / "member0.toml"
    cfg.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_config(cfg)
    assert e.value.path == str(cfg) and e.value.key == "swarm.publish_hz"
    assert "far_peer_every = 6" in str(e.value) and "0.6 s" in str(e.value)
    cfg.write_text(text.replace("publish_hz = 10.0", "publish_hz = 20.0"))
    assert load_config(cfg).mission.formation.far_peer_every == 6
