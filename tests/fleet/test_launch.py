"""The launcher's user-facing behaviour: errors, ports of concurrent runs, Ctrl-C, no orphans."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fleet.cli import main as fleet_main
from fleet.setup import API_LOCAL, ClockChoice, free_port_offset, lease_port_offset, prepare_run
from sitl_sim.mavlink.endpoint import PortPlan, check_fleet_ports
from tests.troop_missions import straight_troop
from uavcore.localhost import PortLease, udp_port_free

ROOT = Path(__file__).resolve().parents[2]
MISSIONS = ROOT / "configs" / "missions"


def test_bad_arguments_give_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert fleet_main(["run", str(tmp_path / "nope.toml")]) == 2
    err = capsys.readouterr().err
    assert "nope.toml" in err and "no such mission file" in err and "Traceback" not in err
    assert fleet_main(["run", str(MISSIONS / "paper_free.toml"), "--crash", "x"]) == 2
    assert "--crash" in capsys.readouterr().err
    bad = tmp_path / "m.toml"
    text = (MISSIONS / "paper_free.toml").read_text()
    bad.write_text(text.replace('shape = "paper"', 'shape = "hexagon"'))
    assert fleet_main(["run", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "formation.shape" in err and "hexagon" in err
    # the paper troop is exactly three vehicles
    assert fleet_main(["run", str(MISSIONS / "paper_free.toml"), "--vehicles", "4",
                       "--out", str(tmp_path / "o4")]) == 2  # fmt: skip
    assert "--vehicles 4" in capsys.readouterr().err


def test_a_second_run_takes_another_port_block(tmp_path: Path) -> None:
    first = free_port_offset(3)
    held = []
    try:  # what a running fleet holds: the SITL's API sockets
        for i in range(3):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", API_LOCAL + first + i))
            held.append(s)
        second = free_port_offset(3)
        assert second != first
        plan = prepare_run(MISSIONS / "paper_free.toml", tmp_path / "run", ClockChoice("lockstep"))
        assert plan.port_offset != first
        text = (tmp_path / "run" / "member0.toml").read_text()
        assert f"udpout:127.0.0.1:{API_LOCAL + plan.port_offset}" in text
    finally:
        for s in held:
            s.close()


def _children_of(pid: int) -> list[int]:
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout
    return [int(x) for x in out.split()]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is not alive
        state = Path(f"/proc/{pid}/stat").read_text().split()[2]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.sitl
@pytest.mark.parametrize(
    ("signum", "code", "said"), [(signal.SIGINT, 130, "Ctrl-C"), (signal.SIGTERM, 143, "SIGTERM")]
)
def test_ctrl_c_commands_land_stops_everything_and_leaves_no_orphans(
    tmp_path: Path, signum: int, code: int, said: str
) -> None:
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "fleet", "run", str(MISSIONS / "paper_free.toml"), "--out",
         str(out), "--no-report"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    children: list[int] = []
    try:
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline:  # until the companions are flying
            children = _children_of(proc.pid)
            logs = list(out.glob("member*/events.log"))
            if len(children) >= 4 and logs and "phase takeoff" in logs[0].read_text():
                break
            time.sleep(0.2)
        assert len(children) >= 4, "the SITL and three companions did not start"
        proc.send_signal(signum)
        text, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == code, text  # 128 + the signal, as a shell reports it
    assert f"interrupted ({said})" in text
    time.sleep(0.5)
    assert not [c for c in children if _alive(c)], "processes left behind"
    run = (out / "run.json").read_text()
    assert '"interrupted": true' in run and f'"signal": "{said}"' in run
    # member 0 was taking off: its companion commanded LAND before exiting
    assert "safe state: land" in (out / "member0" / "events.log").read_text()


def test_two_launchers_planning_at_once_take_different_blocks(tmp_path: Path) -> None:
    # the race seen with two `fleet run`s started seconds apart: both probed the same free
    # block before either SITL had bound it, and their vehicles answered each other
    first, lease = lease_port_offset(3)
    try:  # nothing is bound yet: only the lease tells the second launcher to move on
        assert all(udp_port_free(API_LOCAL + first + i) for i in range(3))
        plan = prepare_run(MISSIONS / "paper_free.toml", tmp_path / "run", ClockChoice("lockstep"))
        assert plan.port_offset != first
        assert plan.port_lease is not None
        plan.port_lease.release()
    finally:
        lease.release()
    again, lease2 = lease_port_offset(3, first)  # given back: the block is free again
    lease2.release()
    assert again == first


def test_a_lease_is_exclusive_across_processes() -> None:
    lease = PortLease.take("offset-test-exclusive")
    assert lease is not None
    code = ("import sys; from uavcore.localhost import PortLease; "
            "sys.exit(0 if PortLease.take('offset-test-exclusive') is None else 1)")  # fmt: skip
    try:
        assert subprocess.run([sys.executable, "-c", code], timeout=60).returncode == 0
    finally:
        lease.release()
    code_free = code.replace("is None else 1", "is not None else 1")
    assert subprocess.run([sys.executable, "-c", code_free], timeout=60).returncode == 0


def test_companions_start_nicer_than_the_world(tmp_path: Path) -> None:
    from fleet.launch import MEMBER_NICE, start_child

    cmd = [sys.executable, "-c", "import os; print(os.nice(0))"]
    plain = start_child("sitl", cmd, tmp_path / "a.out", tmp_path)
    nicer = start_child("member0", cmd, tmp_path / "b.out", tmp_path, MEMBER_NICE)
    try:
        assert plain.proc.wait(timeout=60) == 0 and nicer.proc.wait(timeout=60) == 0
    finally:
        plain.stop()
        nicer.stop()
    base, low = (int((tmp_path / f).read_text()) for f in ("a.out", "b.out"))
    assert base == os.nice(0)
    assert low == min(base + MEMBER_NICE, 19)


@pytest.mark.parametrize("n", [40, 41, 64])
def test_fleets_beyond_40_vehicles_get_api_ports_that_do_not_collide(
    tmp_path: Path, n: int
) -> None:
    mission = tmp_path / "m.toml"
    mission.write_text(straight_troop("big", vehicles=n, shape="line", spacing_m=15.0))
    plan = prepare_run(mission, tmp_path / "run", ClockChoice("lockstep"))
    cmd = plan.sitl_cmd
    base = int(cmd[cmd.index("--api-remote-base") + 1]) if "--api-remote-base" in cmd else 14540
    assert base == (14540 if n <= 40 else 14580 + n)
    off = plan.port_offset
    check_fleet_ports(n, PortPlan(api_local_base=14580 + off, api_remote_base=base + off,
                                  gcs_link=False))  # fmt: skip
    if n > 40:  # PX4's 14540 + i would reach vehicle 0's 14580
        with pytest.raises(ValueError, match="is also vehicle 0 API local"):
            check_fleet_ports(n, PortPlan(gcs_link=False))
    last = (tmp_path / "run" / f"member{n - 1}.toml").read_text()
    assert f"udpout:127.0.0.1:{API_LOCAL + off + n - 1}" in last
