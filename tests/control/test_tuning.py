"""Gain tuning: the gains writer, the cost, the optimiser from a poor start, and the CLI."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.control import backstepping as bs
from companion.control import tuning as T
from companion.control.gains import AxisGainsSpec, GainsFile, load_gains
from companion.control.gains_writer import gains_to_toml, write_gains
from uavcore.airframe import Airframe, load_airframe

ROOT = Path(__file__).resolve().parents[2]
GAINS_DIR = ROOT / "configs" / "gains"
HAND = {name: GAINS_DIR / f"{name}.toml" for name in ("os4_plus", "x500_quadx")}


@pytest.fixture(scope="module")
def os4_air() -> Airframe:
    return load_airframe(ROOT / "configs" / "vehicles" / "os4_plus.toml")


@pytest.fixture(scope="module")
def os4_hand() -> GainsFile:
    return load_gains(HAND["os4_plus"])


def _scaled(gains: GainsFile, axes: tuple[T.AxisName, ...], wn_factor: float) -> GainsFile:
    """``gains`` with the natural frequency of ``axes`` scaled (zeta and p / wn kept)."""
    for ax in axes:
        wn, zeta, p = T.poles_of(T.axis_gains(gains, ax))
        g = bs.gains_from_poles(wn * wn_factor, zeta, p * wn_factor, axis=ax)
        gains = T.with_axis_gains(gains, ax, g)
    return gains


def _itae(ev: T.Evaluation) -> float:
    """Sum of the normalised ITAE terms of an evaluation (tracking only, no penalties)."""
    return sum(s.itae_norm for s in ev.scenarios)


# Gains writer ---------------------------------------------------------------------------------


@pytest.mark.parametrize("path", sorted(GAINS_DIR.glob("*.toml")), ids=lambda p: p.stem)
def test_writer_round_trip_shipped_files(path: Path, tmp_path: Path) -> None:
    g = load_gains(path)
    out = tmp_path / "g.toml"
    write_gains(out, g, header="line one\nline two")
    assert load_gains(out) == g
    text = out.read_text()
    assert text.startswith("# line one\n# line two\n")
    assert "[attitude.roll]" in text and "[position.z]" in text


def test_writer_round_trip_optional_fields_and_odd_strings(
    os4_hand: GainsFile, tmp_path: Path
) -> None:
    info = dataclasses.replace(os4_hand.info, description='quote " back \\ nl \n tab \t \x01 é')
    att = dataclasses.replace(os4_hand.attitude, roll_pitch_moment_n_m=0.4, yaw_moment_n_m=0.05)
    g = dataclasses.replace(os4_hand, info=info, attitude=att)
    out = tmp_path / "g.toml"
    write_gains(out, g)
    assert load_gains(out) == g


@settings(max_examples=40, deadline=None)
@given(
    k=st.lists(st.floats(1e-6, 1e6), min_size=3, max_size=3),
    k2=st.one_of(st.just(0.0), st.floats(1e-9, 1e6)),
    name=st.text(max_size=20),
)
def test_writer_round_trip_property(k: list[float], k2: float, name: str) -> None:
    import tempfile

    g0 = load_gains(HAND["os4_plus"])
    spec = AxisGainsSpec(k1=k[0], k2=k2, c1=k[1], c2=k[2])
    pos = dataclasses.replace(g0.position, z=spec)
    g = dataclasses.replace(g0, info=dataclasses.replace(g0.info, name=name), position=pos)
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "g.toml"
        p.write_text(gains_to_toml(g), encoding="utf-8")
        assert load_gains(p) == g


# Parameterisation -----------------------------------------------------------------------------


def test_pole_parameterisation_round_trip(os4_hand: GainsFile) -> None:
    for ax in ("roll", "yaw", "x", "z"):
        g = T.axis_gains(os4_hand, ax)
        wn, zeta, p = T.poles_of(g)
        again = bs.gains_from_poles(wn, zeta, p, axis=ax)
        for a, b in ((g.kp, again.kp), (g.ki, again.ki), (g.kd, again.kd)):
            assert a == pytest.approx(b, rel=1e-4, abs=1e-9)


def test_with_axis_gains_replaces_one_table(os4_hand: GainsFile) -> None:
    g = bs.AxisGains(1.0, 0.0, 2.0, 3.0, axis="yaw")
    out = T.with_axis_gains(os4_hand, "yaw", g)
    assert out.attitude.yaw == AxisGainsSpec(1.0, 0.0, 2.0, 3.0)
    assert out.attitude.roll == os4_hand.attitude.roll
    assert out.position == os4_hand.position


# Cost -----------------------------------------------------------------------------------------


def test_cost_ranks_sluggish_and_oscillatory_worse(os4_air: Airframe, os4_hand: GainsFile) -> None:
    block = T.BLOCKS["roll"]
    shipped = T.evaluate(os4_air, os4_hand, block)
    sluggish = T.evaluate(os4_air, _scaled(os4_hand, ("roll",), 0.25), block)
    wn, _, p = T.poles_of(T.axis_gains(os4_hand, "roll"))
    osc_gains = T.with_axis_gains(os4_hand, "roll", bs.gains_from_poles(wn, 0.15, p, "roll"))
    oscillatory = T.evaluate(os4_air, osc_gains, block)
    assert shipped.ok and sluggish.ok and oscillatory.ok
    assert sluggish.cost > shipped.cost
    assert _itae(sluggish) > 3.0 * _itae(shipped)
    assert oscillatory.cost > 2.0 * shipped.cost
    for s in shipped.scenarios:
        assert s.metrics is not None and math.isfinite(s.cost) and s.cost > 0.0


def test_unstable_gains_give_the_failure_penalty(os4_air: Airframe, os4_hand: GainsFile) -> None:
    # Attitude gains far beyond the motor and loop bandwidth: the vehicle tumbles in the
    # first position scenario and hits the ground.
    g = os4_hand
    for ax in ("roll", "pitch"):
        g = T.with_axis_gains(g, ax, bs.gains_from_poles(400.0, 0.05, 2.0, ax))
    cost = T.CostOptions()
    res = T.scenario_cost(os4_air, g, T.StepScenario("x 5 m", "x", 5.0, 6.0), cost)
    assert res.status != "ok"
    assert res.metrics is None
    assert cost.failure_cost <= res.cost <= 2.0 * cost.failure_cost
    ok = T.scenario_cost(os4_air, os4_hand, T.StepScenario("x 5 m", "x", 5.0, 6.0), cost)
    assert ok.status == "ok" and ok.cost < cost.failure_cost


# Optimiser ------------------------------------------------------------------------------------


def test_tuner_recovers_attitude_from_poor_start(os4_air: Airframe, os4_hand: GainsFile) -> None:
    block = T.BLOCKS["roll"]
    poor = _scaled(os4_hand, ("roll",), 0.3)
    shipped_cost = T.evaluate(os4_air, os4_hand, block).cost
    events: list[T.Progress] = []
    tuned, res = T.tune_block(os4_air, poor, block, T.TuneOptions(max_evals=40), events.append)
    assert res.before.cost > shipped_cost  # the start really is poor:
    assert _itae(res.before) > 3.0 * _itae(T.evaluate(os4_air, os4_hand, block))
    assert res.after.cost <= 1.02 * shipped_cost
    assert res.after.ok
    assert len(events) == 40 and events[-1].best_cost == min(e.cost for e in events)
    assert [e.n_eval for e in events] == list(range(1, 41))
    # only the roll table changed; the result is exactly what was evaluated
    assert tuned.attitude.pitch == poor.attitude.pitch and tuned.position == poor.position
    assert T.evaluate(os4_air, tuned, block).cost == pytest.approx(res.after.cost)
    g = T.axis_gains(tuned, "roll")
    assert g.k1 > 0 and g.k2 > 0 and g.c1 > 0 and g.c2 > 0


@pytest.mark.slow
def test_tuner_recovers_position_from_poor_start(os4_air: Airframe, os4_hand: GainsFile) -> None:
    block = T.BLOCKS["z"]
    poor = _scaled(os4_hand, ("z",), 0.3)
    shipped_cost = T.evaluate(os4_air, os4_hand, block).cost
    tuned, res = T.tune_block(os4_air, poor, block, T.TuneOptions(max_evals=30))
    assert res.before.cost > 2.0 * shipped_cost  # the start really is poor
    assert res.after.cost <= 1.02 * shipped_cost
    assert T.axis_gains(tuned, "z").is_pd  # a PD axis stays PD without integral=True


def test_tuner_keeps_start_when_budget_finds_nothing_better(
    os4_air: Airframe, os4_hand: GainsFile
) -> None:
    # One evaluation (the start itself): the result cannot be worse than the start.
    _, res = T.tune_block(os4_air, os4_hand, T.BLOCKS["yaw"], T.TuneOptions(max_evals=1))
    assert res.after.cost <= res.before.cost


def test_options_are_validated() -> None:
    with pytest.raises(ValueError, match="max_evals"):
        T.TuneOptions(max_evals=0)
    with pytest.raises(ValueError, match="effort_weight"):
        T.CostOptions(effort_weight=-1.0)


# CLI ------------------------------------------------------------------------------------------


def _companion(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "companion", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )


def test_cli_tune_one_axis_writes_a_loadable_file(tmp_path: Path) -> None:
    out = tmp_path / "tuned.toml"
    r = _companion("tune", "--airframe", "os4_plus", "--axis", "yaw", "--max-evals", "4",
                   "--out", str(out))  # fmt: skip
    assert r.returncode == 0, r.stderr
    g = load_gains(out)
    hand = load_gains(HAND["os4_plus"])
    assert g.info.name == "os4_plus_tuned" and g.info.airframe == "os4_plus"
    assert g.attitude.roll == hand.attitude.roll and g.position == hand.position
    assert "[yaw] eval" in r.stderr
    assert "yaw: cost" in r.stdout
    assert out.read_text().startswith("# Tuned gains for airframe 'os4_plus'")
    # refuses to overwrite without --force
    again = _companion("tune", "--airframe", "os4_plus", "--axis", "yaw", "--max-evals", "1",
                       "--out", str(out))  # fmt: skip
    assert again.returncode == 2 and "--force" in again.stderr


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        ((), "give --config FILE"),
        (("tune", "--airframe", "os4_plus", "--axis", "rol", "--out", "X"), "--axis"),
        (("tune", "--airframe", "no_such_frame", "--axis", "roll", "--out", "X"), "airframe"),
        (("tune", "--airframe", "os4_plus", "--axis", "roll"), "--out"),
        (("tune", "--airframe", "os4_plus", "--axis", "roll", "--from", "missing.toml",
          "--out", "X"), "file not found"),
        (("tune", "--airframe", "os4_plus", "--axis", "roll", "--from",
          "configs/gains/x500_quadx.toml", "--out", "X"), "info.airframe"),
        (("tune", "--airframe", "os4_plus", "--axis", "roll", "--max-evals", "0",
          "--out", "X"), "--max-evals"),
        (("tune", "--airframe", "os4_plus", "--axis", "roll", "--out", "/no/such/dir/g.toml"),
         "does not exist"),
    ],
)  # fmt: skip
def test_cli_bad_arguments_exit_2_with_one_line(args: tuple[str, ...], needle: str) -> None:
    r = _companion(*args)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("companion: error:")
    assert needle in lines[0]
    assert "Traceback" not in r.stderr


def test_cli_help_exits_0() -> None:
    r = _companion("tune", "--help")
    assert r.returncode == 0
    assert "--max-evals" in r.stdout


@pytest.mark.parametrize("name", ["os4_plus", "x500_quadx"])
def test_shipped_tuned_gains_beat_the_hand_gains(name: str) -> None:
    air = load_airframe(ROOT / "configs" / "vehicles" / f"{name}.toml")
    tuned = load_gains(GAINS_DIR / f"{name}_tuned.toml")
    hand = load_gains(HAND[name])
    assert tuned.info.airframe == name and tuned.info.name == f"{name}_tuned"
    for block in ("roll", "yaw"):
        assert (
            T.evaluate(air, tuned, T.BLOCKS[block]).cost
            <= T.evaluate(air, hand, T.BLOCKS[block]).cost
        )
