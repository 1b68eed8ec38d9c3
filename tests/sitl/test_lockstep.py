"""Lockstep clock against the real process (contract: sitl_sim/clock.py docstring).

A scripted client (tests/sitl/lockstep_client.py) arms, switches to OFFBOARD and flies a
fixed programme. Checked: two runs write identical logs; simulated time stops while the
client is silent; a client silent for --lockstep-timeout is dropped and its vehicle
fails safe in simulated time (and rejoins when it answers again); a run is faster than
real time.
"""

from __future__ import annotations

import json
import select
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.control.gains import load_gains
from sitl_sim.clock import ClockConfig, ClockKind, Pacer
from sitl_sim.mavlink.endpoint import PortPlan
from sitl_sim.server import Sitl, SitlConfig
from tests.sitl.conftest import ROOT, SitlProcess, free_port_offset
from tests.sitl.lockstep_client import (
    Answer,
    LockstepClient,
    Setpoint,
    VehicleLink,
    altitude_hold_script,
    climb_and_tilt_script,
    links_for,
)
from uavcore.airframe import load_airframe

pytestmark = pytest.mark.sitl

PX4_OFFBOARD_MODE = 0x00060000
PX4_LOITER_MODE = 0x03040000
MAV_STATE_CRITICAL = 5


def _events(folder: Path) -> list[dict]:
    return [json.loads(ln) for ln in (folder / "events.jsonl").read_text().splitlines()]


def _fly_logged_run(sitl_process, log_dir: Path, n: int, duration_s: float) -> LockstepClient:  # type: ignore[no-untyped-def]
    sim: SitlProcess = sitl_process(
        "--quiet", "--clock", "lockstep", "--duration", str(duration_s),
        "--log-dir", str(log_dir), vehicles=n,
    )  # fmt: skip
    hold = altitude_hold_script(3.0)
    client = LockstepClient(
        links_for(sim.offset, n),
        lambda t: climb_and_tilt_script(t) if t.vehicle == 0 else hold(t),
    )
    try:
        assert client.run(round(duration_s * 1000), wall_timeout_s=60.0), "lockstep run stalled"
        assert sim.proc.wait(timeout=20) == 0, sim.output()
    finally:
        client.close()
    return client


def test_two_lockstep_runs_write_identical_logs(sitl_process, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    runs = [tmp_path / "a", tmp_path / "b"]
    clients = [_fly_logged_run(sitl_process, d, n=2, duration_s=6.0) for d in runs]
    # the flight happened: both armed, in OFFBOARD, airborne
    for c in clients:
        for v in c.vehicles:
            assert [(a.command, a.result) for a in v.acks] == [(400, 0), (176, 0)]
            hb = v.latest["HEARTBEAT"]
            assert hb.custom_mode == PX4_OFFBOARD_MODE and hb.base_mode & 128
        assert -c.vehicles[1].latest["LOCAL_POSITION_NED"].z > 1.5  # altitude hold near 3 m
    a, b = runs
    names = sorted(p.name for p in a.iterdir())
    assert names == [
        "events.jsonl",
        "vehicle0.csv",
        "vehicle0.tlog",
        "vehicle1.csv",
        "vehicle1.tlog",
    ]
    assert names == sorted(p.name for p in b.iterdir())
    for name in names:
        assert (a / name).read_bytes() == (b / name).read_bytes(), f"{name} differs between runs"
    assert not [e for e in _events(a) if e["kind"] == "lockstep"]  # nobody was dropped


def test_world_does_not_advance_while_the_client_is_silent(sitl_process) -> None:  # type: ignore[no-untyped-def]
    # a lockstep timeout far beyond the silences below: only our answers pace the world
    sim: SitlProcess = sitl_process("--quiet", "--clock", "lockstep", "--lockstep-timeout", "60")
    client = LockstepClient(links_for(sim.offset, 1), climb_and_tilt_script)
    v = client.vehicles[0]
    try:
        assert client.run(2000, wall_timeout_s=30.0)
        rx_before = v.link.rx_messages
        # silent: the world makes the one tick our answer to 2000 ms allowed, to 2020 ms
        # (however long it takes to get there), and then waits there
        client.pump(10.0, answer=False, stop=lambda: v.newest_ms >= 2020)
        client.pump(1.0, answer=False)
        assert v.newest_ms == 2020, f"simulated time at {v.newest_ms} ms after 1 s of silence"
        assert v.link.rx_messages - rx_before < 30  # one tick's telemetry (about 7 messages)
        # and it goes on when answered; our answer to 2500 ms allows one more tick (the
        # world may already be there when run() returns), then it waits at 2520 again
        assert client.run(2500, wall_timeout_s=30.0)
        client.pump(10.0, answer=False, stop=lambda: v.newest_ms >= 2520)
        client.pump(1.0, answer=False)
        assert v.newest_ms == 2520, f"simulated time at {v.newest_ms} ms after answering 2500"
    finally:
        client.close()


def _one_logged_client(sitl_process, log_dir: Path, timeout_s: float, script=climb_and_tilt_script):  # type: ignore[no-untyped-def]
    """A lockstep SITL (``--lockstep-timeout timeout_s``, logs in ``log_dir``) and one
    client on ``script`` (default: the climb-and-tilt script): (sim, client, its vehicle)."""
    sim: SitlProcess = sitl_process(
        "--quiet", "--clock", "lockstep", "--lockstep-timeout", f"{timeout_s:g}",
        "--log-dir", str(log_dir),
    )  # fmt: skip
    client = LockstepClient(links_for(sim.offset, 1), script)
    return sim, client, client.vehicles[0]


def test_a_silent_client_is_dropped_and_its_vehicle_fails_safe(sitl_process, tmp_path) -> None:  # type: ignore[no-untyped-def]
    answered_3000: list[float] = []

    def script(t):  # type: ignore[no-untyped-def]
        if t.time_ms == 3000:  # our last answer goes out right after this: the silence starts
            answered_3000.append(time.monotonic())
        return climb_and_tilt_script(t)

    sim, client, v = _one_logged_client(sitl_process, tmp_path / "log", 1.0, script)
    try:
        assert client.run(3000, wall_timeout_s=30.0)
        assert v.latest["HEARTBEAT"].custom_mode == PX4_OFFBOARD_MODE
        # the SITL waits for tick 3020 only after our answer to 3000 arrived: the wall
        # timeout (1 s) runs from later than this
        (t_silent,) = answered_3000
        dropped_after: list[float] = []

        def failed_safe() -> bool:
            if not dropped_after and any("Lockstep" in t for _, t in v.texts):
                dropped_after.append(time.monotonic() - t_silent)
            hb = v.latest["HEARTBEAT"]
            return hb.custom_mode != PX4_OFFBOARD_MODE and hb.system_status == MAV_STATE_CRITICAL

        assert client.pump(10.0, answer=False, stop=failed_safe), "vehicle did not fail safe"
        # --lockstep-timeout 1, not the default 5 s (a loaded machine may be late to tell)
        assert dropped_after and 0.9 <= dropped_after[0] <= 4.0, dropped_after
        assert v.latest["HEARTBEAT"].custom_mode == PX4_LOITER_MODE
        texts = [t for _, t in v.texts]
        assert "Lockstep: companion silent, continuing without it" in texts
        assert any(t.startswith("Failsafe: offboard lost") for t in texts)

    finally:
        client.close()
        sim.stop()
    events = _events(tmp_path / "log")
    drop = [e for e in events if e["kind"] == "lockstep" and "silent" in e["text"]]
    assert [e["t_s"] for e in drop] == [3.02]  # dropped while waiting for tick 3020
    fs = [e for e in events if e["text"].startswith("Failsafe: offboard lost")]
    # the last setpoint arrived at 3.000 s; COM_OF_LOSS_T = 1 s of simulated time, seen
    # at the first firmware step after it (PX4 firmware steps every 20 ms between inputs)
    assert fs and 4.0 < fs[0]["t_s"] <= 4.02, fs


def test_a_client_that_powers_off_is_not_waited_for(sitl_process, tmp_path) -> None:  # type: ignore[no-untyped-def]
    """HEARTBEAT MAV_STATE_POWEROFF (what a companion sends as it ends): no lockstep
    timeout for it, an INFO text instead of the drop-out warning, and with every
    participant ended the world stops advancing (no free-running tail)."""
    sim, client, v = _one_logged_client(sitl_process, tmp_path / "log", 30.0)
    try:
        assert client.run(2000, wall_timeout_s=30.0)
        v.link.send(v.link.mav.heartbeat_encode(18, 8, 0, 0, mavlink2.MAV_STATE_POWEROFF))
        t0 = time.monotonic()
        ended = "Lockstep: companion ended, no longer waited for"
        assert client.pump(20.0, answer=False, stop=lambda: any(t == ended for _, t in v.texts))
        assert time.monotonic() - t0 < 15.0  # not the 30 s timeout
        client.pump(0.5, answer=False)
        stamp = v.newest_ms
        client.pump(1.0, answer=False)
        assert v.newest_ms == stamp, "the world ran on with every companion ended"
    finally:
        client.close()
        sim.stop()
    events = [e for e in _events(tmp_path / "log") if e["kind"] == "lockstep"]
    assert [e["text"] for e in events] == [ended]


def test_a_dropped_client_rejoins_when_it_answers_again(sitl_process) -> None:  # type: ignore[no-untyped-def]
    sim: SitlProcess = sitl_process("--quiet", "--clock", "lockstep", "--lockstep-timeout", "1")
    client = LockstepClient(links_for(sim.offset, 1), climb_and_tilt_script)
    v = client.vehicles[0]
    try:
        assert client.run(1000, wall_timeout_s=30.0)
        assert client.pump(5.0, answer=False, stop=lambda: any("Lockstep" in t for _, t in v.texts))
        v.next_tick_ms = 0  # answer the newest telemetry from now on, every tick
        client.pump(2.0, answer=True)
        stamp = v.newest_ms
        # back in lockstep: the world waits for us again. Half the lockstep timeout (1 s,
        # counted from our last answer, before this pump starts): a pump as long as the
        # timeout could see the world drop us again and run on at its end (a CI failure)
        client.pump(0.5, answer=False)
        assert v.newest_ms - stamp <= 20, f"world ran on {v.newest_ms - stamp} ms without us"
    finally:
        client.close()


def test_lockstep_runs_faster_than_real_time(sitl_process) -> None:  # type: ignore[no-untyped-def]
    sim: SitlProcess = sitl_process("--quiet", "--clock", "lockstep")
    client = LockstepClient(links_for(sim.offset, 1), climb_and_tilt_script)
    try:
        t0 = time.monotonic()
        assert client.run(10_000, wall_timeout_s=60.0)
        wall = time.monotonic() - t0
    finally:
        client.close()
    assert 10.0 / wall > 1.0, f"lockstep ran at x{10.0 / wall:.2f}"


def _param_list_run(sitl_process, log_dir: Path, one_datagram: bool, gap_s: float) -> None:  # type: ignore[no-untyped-def]
    sim: SitlProcess = sitl_process(
        "--quiet", "--clock", "lockstep", "--duration", "1", "--log-dir", str(log_dir)
    )  # fmt: skip
    links = links_for(sim.offset, 1)

    def script(t):  # type: ignore[no-untyped-def]
        a = climb_and_tilt_script(t)
        if t.time_ms == 100:  # a QGC-like client asks for the parameters mid-flight
            return Answer(a.setpoint, a.commands, (links[0].mav.param_request_list_encode(1, 1),))
        return a

    client = LockstepClient(links, script, one_datagram=one_datagram, gap_s=gap_s)
    try:
        assert client.run(1000, wall_timeout_s=30.0)
        assert sim.proc.wait(timeout=20) == 0
    finally:
        client.close()


def test_tlog_is_identical_however_a_ticks_answer_is_split(sitl_process, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    _param_list_run(sitl_process, tmp_path / "a", one_datagram=True, gap_s=0.0)
    _param_list_run(sitl_process, tmp_path / "b", one_datagram=False, gap_s=0.005)
    for name in ("vehicle0.csv", "events.jsonl"):  # the flight itself is the same
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    a, b = (tmp_path / d / "vehicle0.tlog" for d in "ab")
    assert a.read_bytes() == b.read_bytes(), "tlog depends on the client's wall timing"


def _in_process_sitl(kind: ClockKind, duration_s: float | None = None) -> tuple[Sitl, int]:
    offset = free_port_offset(1)
    af = load_airframe(ROOT / "configs" / "vehicles" / "x500_quadx.toml")
    gains = load_gains(ROOT / "configs" / "gains" / "x500_quadx.toml")
    ports = PortPlan(14580 + offset, 14540 + offset, 18570 + offset, 14550 + offset)
    cfg = SitlConfig(airframes=(af,), gains=(gains,), start_ned_m=np.zeros((1, 3)),
                     start_yaw_rad=np.zeros(1), clock=ClockConfig(kind), ports=ports,
                     duration_s=duration_s)  # fmt: skip
    return Sitl(cfg), offset


@pytest.mark.parametrize("kind", ["lockstep", "realtime"])
def test_lockstep_reads_its_sockets_at_tick_boundaries_only(kind: ClockKind) -> None:
    """A message arriving during a tick is handled when the tick ends (realtime: next frame)."""
    sitl, offset = _in_process_sitl(kind)
    (link,) = links_for(offset, 1)
    try:
        ep = sitl.endpoints[0]
        link.setpoint(20, Setpoint(thrust=0.0))  # answers tick 20 ms before it is computed
        ready, _, _ = select.select(ep.sockets(), [], [], 2.0)
        assert ready, "the datagram did not arrive"
        for _ in range(5):  # one tick of 20 ms
            sitl.frame()
        if kind == "lockstep":
            assert ep.last_setpoint_time_boot_ms is None  # not read while computing the tick
            sitl._wait_for_answers(time.monotonic() + 2.0)
        assert ep.last_setpoint_time_boot_ms == 20
        assert round(sitl.now_s * 1000) == 20 and sitl.summary.lockstep_dropouts == 0
    finally:
        link.close()
        sitl.close()


def _datagram_stamps(link: VehicleLink) -> list[list[int]]:
    """The ``time_boot_ms`` of the messages in each datagram waiting on ``link``."""
    out = []
    while select.select([link.sock], [], [], 0.5)[0]:
        parser = mavlink2.MAVLink(None)
        msgs = parser.parse_buffer(link.sock.recv(65535)) or []
        out.append([m.time_boot_ms for m in msgs if hasattr(m, "time_boot_ms")])
    return out


def test_lockstep_sends_a_ticks_telemetry_in_one_datagram_at_its_end() -> None:
    """Five frames of telemetry (100 Hz ATTITUDE, 50 Hz positions...), each message with
    its own frame's stamp, reach the participant as one datagram when the tick is done."""
    sitl, offset = _in_process_sitl("lockstep", duration_s=0.04)
    (link,) = links_for(offset, 1)
    try:
        _datagram_stamps(link)  # the at-rest picture sent at start-up
        for t_ms in (0, 20, 40):  # the answers to the start and to both ticks, in advance
            link.setpoint(t_ms, Setpoint(thrust=0.0))
        sitl.run()
        ticks = _datagram_stamps(link)
        assert len(ticks) == 2, f"expected one datagram per tick, got {ticks}"
        for k, stamps in enumerate(ticks, start=1):
            assert max(stamps) == 20 * k and min(stamps) > 20 * (k - 1)
            assert len(set(stamps)) >= 2, stamps  # messages of several frames
    finally:
        link.close()
        sitl.close()


def test_lockstep_summary_keeps_the_start_up_wait_apart() -> None:
    """The wait for every participant's first set-point is counted (``start_wait_s``), and
    ``flight_factor`` leaves it out: the benchmarks' in-flight figure (bench/fleet.py)."""
    sitl, offset = _in_process_sitl("lockstep", duration_s=0.04)
    (link,) = links_for(offset, 1)
    late_s = 0.3

    def answer_late() -> None:
        for t_ms in (0, 20, 40):
            link.setpoint(t_ms, Setpoint(thrust=0.0))

    timer = threading.Timer(late_s, answer_late)
    try:
        t_armed = time.monotonic()
        timer.start()
        s = sitl.run()
        # run() began (its wall0) after the timer started, at the latest this much later
        started_by = time.monotonic() - s.wall_time_s - t_armed
        assert s.start_wait_s >= late_s - started_by and s.start_sim_s == 0.0
        assert round(s.sim_time_s * 1000) == 40
        assert s.flight_factor == pytest.approx(s.sim_time_s / (s.wall_time_s - s.start_wait_s))
        assert s.flight_factor > s.real_time_factor
        assert 0.0 < s.loop_cpu_s < s.wall_time_s - s.start_wait_s + 0.05  # the flight's CPU
    finally:
        timer.cancel()
        link.close()
        sitl.close()


def test_pacer_counts_the_time_it_gives_up_on(monkeypatch: pytest.MonkeyPatch) -> None:
    """More than a second behind, the pacer restarts from where the world is and counts
    the simulated time it gave up (x2: twice the wall seconds); less, it catches up."""
    now = [100.0]
    monkeypatch.setattr(time, "monotonic", lambda: now[0])
    monkeypatch.setattr(time, "sleep", lambda s: now.__setitem__(0, now[0] + s))
    pacer = Pacer(2.0)
    pacer.restart(0.0)
    now[0] += 0.9  # 0.9 s behind the pace of sim 0.0: caught up, nothing lost
    pacer.wait_until(0.0)
    assert pacer.lost_s == 0.0
    now[0] += 2.6  # 2.5 s behind the pace of sim 2.0 (due at wall 101.0)
    pacer.wait_until(2.0)
    assert pacer.lost_s == pytest.approx(5.0)  # 2.5 wall s at x2
    pacer.wait_until(3.0)  # paced from sim 2.0 at wall 103.5 on: sleeps 0.5 s
    assert now[0] == pytest.approx(104.0) and pacer.lost_s == pytest.approx(5.0)


def test_realtime_summary_keeps_the_start_up_apart() -> None:
    """With the real-time clock the world runs while its companions start; the summary
    marks when every vehicle had its first set-point, and ``flight_factor`` counts from
    there (bench/fleet.py's in-flight figure): about 1 when the world kept up."""
    duration_s = 3.0  # a flight of seconds: the factor is not one stall's
    sitl, offset = _in_process_sitl("realtime", duration_s=duration_s)
    (link,) = links_for(offset, 1)
    late_s = 0.3
    timer = threading.Timer(late_s, lambda: link.setpoint(300, Setpoint(thrust=0.0)))
    try:
        t_armed = time.monotonic()
        timer.start()
        s = sitl.run()
        # run() began (its wall0) after the timer started, at the latest this much later
        started_by = time.monotonic() - s.wall_time_s - t_armed
        assert s.start_wait_s >= late_s - started_by
        # marked within START_CHECK_FRAMES (0.1 s of simulated time) of the set-point's
        # arrival, in the world's own time (a lagging world reads it at an earlier one)
        arrived_s = sitl.endpoints[0].last_setpoint_now_s
        assert arrived_s is not None and 0.0 < arrived_s < duration_s - 0.5, arrived_s
        assert arrived_s <= s.start_sim_s <= arrived_s + 0.1 + 1e-9, (arrived_s, s.start_sim_s)
        wall_s = s.wall_time_s - s.start_wait_s
        assert s.flight_factor == pytest.approx((s.sim_time_s - s.start_sim_s) / wall_s)
        # paced, not free-running (a shared machine may lag: no timing figure is judged)
        assert 0.3 < s.flight_factor < 2.0
        # never ahead of the wall clock; behind it by less than the second after which
        # the pacer gives the time up (and counts it: 0 unless the machine stalled)
        behind_s = s.wall_time_s - (s.sim_time_s + s.paced_lost_s)
        assert -0.01 < behind_s < 1.05, (s.wall_time_s, s.sim_time_s, s.paced_lost_s)
        assert 0.0 < s.loop_cpu_s < wall_s + 0.05  # the flight's CPU only
    finally:
        timer.cancel()
        link.close()
        sitl.close()


def test_realtime_summary_without_a_client_counts_the_whole_run() -> None:
    """No companion ever sends a set-point (a GCS alone): no start mark, the whole run."""
    sitl, _ = _in_process_sitl("realtime", duration_s=0.2)
    try:
        s = sitl.run()
        assert s.start_wait_s == 0.0 and s.start_sim_s == 0.0
        assert s.flight_factor == pytest.approx(s.real_time_factor)
    finally:
        sitl.close()
