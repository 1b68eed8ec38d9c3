"""`fleet run`'s checks before anything starts: a rejected run writes nothing, names the
option or file, and exits 2; an earlier run's folder is replaced, any other is refused."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from companion.formation.plan import TroopPlan, troop_plan
from companion.mission import load_mission
from fleet.cli import failed_member_lines, last_error_line
from fleet.cli import main as fleet_main
from fleet.setup import (
    ClockChoice,
    _mission_with_vehicles,
    claim_run_folder,
    prepare_run,
    slot_starts,
)
from uavcore.schema import ConfigError

ROOT = Path(__file__).resolve().parents[2]
MISSIONS = ROOT / "configs" / "missions"
FREE = MISSIONS / "paper_free.toml"
LOCKSTEP = ClockChoice("lockstep")


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--crash", "7@10"], "members are 0..2"),
        (["--crash", "1@-5"], "T must be a time >= 0 s"),
        (["--timeout", "0"], "'--timeout' = 0.0"),
        (["--timeout", "-5"], "'--timeout' = -5.0"),
        (["--vehicles", "65"], "must be in 1..64"),
        (["--vehicles", "0"], "'--vehicles' = 0: must be in 1..64"),  # it flew the mission's 3
        (["--vehicles", "1000"], "must be in 1..64"),
        (["--airframe", "nosuch.toml"], "'--airframe' = 'nosuch.toml': no such file"),
        (["--gains", "/nope.toml"], "'--gains' = '/nope.toml': no such file"),
        (["--airframe", str(FREE)], "unknown key"),  # a mission is not an airframe
        (
            ["--airframe", str(ROOT / "configs/vehicles/os4_plus.toml")],
            "these gains are for airframe 'x500_quadx'",
        ),
        (["--start", "/nope.toml"], "'--start' = '/nope.toml': no such file"),
        (["--start", str(ROOT / "configs/fleet/paper_free/member0.toml")], "not a start file"),
    ],
)
def test_a_rejected_run_says_why_and_leaves_no_folder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], needle: str
) -> None:
    out = tmp_path / "run"
    assert fleet_main(["run", str(FREE), "--out", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err and err.count("\n") == 1, err
    assert not out.exists()


def test_a_start_file_needs_one_point_per_vehicle(tmp_path: Path) -> None:
    start = tmp_path / "start.toml"
    start.write_text("[[vehicle]]\nnorth_m = 0.0\neast_m = 0.0\n")
    with pytest.raises(ConfigError, match="1 start point"):
        prepare_run(FREE, tmp_path / "run", LOCKSTEP, start_file=start)
    assert not (tmp_path / "run").exists()
    # three points are used as given
    start.write_text("".join(f"[[vehicle]]\nnorth_m = {-20.0 * k}\neast_m = 0.0\n"
                             for k in range(3)))  # fmt: skip
    plan = prepare_run(FREE, tmp_path / "run", LOCKSTEP, start_file=start)
    assert (plan.out / "start.toml").read_text() == start.read_text()
    if plan.port_lease is not None:
        plan.port_lease.release()


def test_an_earlier_run_is_replaced_and_other_folders_are_refused(tmp_path: Path) -> None:
    out = tmp_path / "run"
    plan = prepare_run(FREE, out, LOCKSTEP)
    assert not plan.replaced
    if plan.port_lease is not None:
        plan.port_lease.release()
    (out / "member2").mkdir()
    (out / "member2" / "loop.csv").write_text("stale")
    assert claim_run_folder(out)  # an earlier run: emptied
    assert list(out.iterdir()) == []
    assert not claim_run_folder(out)  # empty: nothing to replace
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    with pytest.raises(ConfigError, match="holds other files"):
        claim_run_folder(mine)
    assert (mine / "notes.txt").read_text() == "keep me"
    with pytest.raises(ConfigError, match="is a file"):
        claim_run_folder(mine / "notes.txt")


def test_the_replaced_run_leaves_nothing_of_a_bigger_one(tmp_path: Path) -> None:
    out = tmp_path / "run"
    mission = tmp_path / "m.toml"
    from tests.troop_missions import straight_troop

    mission.write_text(straight_troop(vehicles=3, shape="line", spacing_m=15.0))
    first = prepare_run(mission, out, LOCKSTEP)
    (out / "member2").mkdir()
    if first.port_lease is not None:
        first.port_lease.release()
    second = prepare_run(mission, out, LOCKSTEP, vehicles=2)
    if second.port_lease is not None:
        second.port_lease.release()
    assert second.replaced
    assert not (out / "member2.toml").exists() and not (out / "member2").exists()


def test_duplicate_obstacle_names_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    text = (MISSIONS / "paper_obstacles.toml").read_text()
    assert text.count('name = "block A"') == 1 and 'name = "block B"' in text
    bad = tmp_path / "m.toml"
    bad.write_text(text.replace('name = "block B"', 'name = "block A"'))
    assert fleet_main(["run", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "'block A' is given to 2 obstacles" in err and not (tmp_path / "o").exists()


def test_a_companion_config_is_not_a_mission(capsys: pytest.CaptureFixture[str]) -> None:
    assert fleet_main(["run", str(ROOT / "configs" / "fleet" / "sitl_px4.toml")]) == 2
    assert "is a companion config" in capsys.readouterr().err
    assert fleet_main(["run", str(ROOT / "configs")]) == 2
    assert "is a folder" in capsys.readouterr().err


def test_a_failed_member_is_quoted_from_its_output(tmp_path: Path) -> None:
    plan = prepare_run(FREE, tmp_path / "run", LOCKSTEP)
    if plan.port_lease is not None:
        plan.port_lease.release()
    (plan.out / "member1.out").write_text(
        "[member1] phase takeoff\n[member1] error: fault injection: exiting with status 9\n"
        "[member1] bye\n"
    )
    (plan.out / "member2.out").write_text("")
    lines = failed_member_lines(plan, [0, 9, -9], interrupted=False)
    assert lines == [
        "member1 exited 9: [member1] error: fault injection: exiting with status 9 (member1.out)",
        "member2 exited -9 (member2.out)",
    ]
    assert failed_member_lines(plan, [0, 9, -9], interrupted=True) == []
    assert last_error_line(tmp_path / "none.out") == ""


def _diamond_plan(tmp_path: Path, n: int) -> TroopPlan:
    text = FREE.read_text().replace('shape = "paper"', 'shape = "diamond"')
    text = text.replace("spacing_m = 10.0", "spacing_m = 15.0")
    path = tmp_path / f"diamond{n}.toml"
    path.write_text(_mission_with_vehicles(text, n))
    return troop_plan(load_mission(path), source=path)


@pytest.mark.parametrize("n", [3, 5, 12, 48, 64])
def test_generated_starts_are_apart_from_the_slots_but_not_far(tmp_path: Path, n: int) -> None:
    """Each start is its slot pushed out from the troop start by half its distance, at
    most two spacings (48 vehicles: the farthest started 83 m out and could not converge
    by the deadline); no two starts are closer than their slots."""
    plan = _diamond_plan(tmp_path, n)
    start_ne = np.array(plan.spec.start_ne_m, dtype=float)
    slots = plan.offsets(plan.spec.shape, plan.spec.spacing_m)[:, :2]
    starts = slot_starts(plan) - start_ne
    push = np.linalg.norm(starts - slots, axis=1)
    r = np.linalg.norm(slots, axis=1)
    assert np.allclose(push, np.minimum(0.5 * r, 30.0))
    assert push.max() <= 30.0 + 1e-9
    if r.max() <= 60.0:  # small troops: the slots scaled by 1.5, as before
        assert np.allclose(starts, 1.5 * slots)
    i, j = np.triu_indices(n, 1)
    assert np.all(np.linalg.norm(starts[i] - starts[j], axis=1)
                  >= np.linalg.norm(slots[i] - slots[j], axis=1) - 1e-9)  # fmt: skip


def test_exit_codes_of_a_large_fleet_are_summarised() -> None:
    from fleet.cli import exit_codes_text

    assert exit_codes_text([0, 0, 5]) == "[0, 0, 5]"
    assert exit_codes_text([0] * 48) == "all 0 (48 members)"
    codes: list[int | None] = [0] * 48
    codes[3], codes[9] = 5, None
    assert exit_codes_text(codes) == "0 except member3: 5, member9: None (48 members)"
    many = exit_codes_text([5] * 20)
    assert many.startswith("0 except member0: 5,") and many.endswith("and 10 more (20 members)")


def test_many_report_failures_are_cut_to_a_count(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from types import SimpleNamespace

    import fleet.report as report
    from fleet import cli

    result = SimpleNamespace(passed=False, files=[], failures=[f"criterion {k}" for k in range(40)])
    monkeypatch.setattr(report, "build_report", lambda run_dir: result)
    assert cli._report(tmp_path) == cli.EXIT_FAILED
    out = capsys.readouterr().out.splitlines()
    assert sum(ln.startswith("report: FAILED") for ln in out) == cli.SHOWN_REPORT_FAILURES
    assert out[-1] == f"report: ... and 28 more failure(s): {tmp_path / 'report' / 'report.md'}"
