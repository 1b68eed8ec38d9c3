"""The pipelined lockstep (sitl_sim/lockstep.py) against the one-step loop it replaced.

Two in-process SITLs fly the same five-vehicle world with the same scripted client: one
runs ``Sitl.run`` (pipelined: each vehicle stepped as soon as its own answer is in), the
other a frozen copy of the loop ``Sitl.run`` had before (every vehicle's frames, then
wait for every answer). The client answers with random wall-time gaps between vehicles,
so the pipelined SITL really flies ticks in several groups (counted, so the test cannot
pass by never overlapping). The world has a vehicle-vehicle contact at start-up, a
vehicle flying into an obstacle, a vehicle flown on its telemetry, and a vehicle with
no companion (not a participant).

The ground-truth CSVs and events.jsonl must be byte-identical; so must the tlogs of the
vehicles without contacts. With contacts, each collision STATUSTEXT comes one tick
boundary later by design (the module doc), so those tlogs must hold the same messages,
stamps and fields apart from the sequence numbers, with each collision text stamped at
the end of the tick it happened in.
"""

from __future__ import annotations

import json
import random
import socket
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink import mavutil

from companion.control.gains import load_gains
from sitl_sim.clock import ClockConfig
from sitl_sim.mavlink.endpoint import PortPlan
from sitl_sim.runlog import RunLog
from sitl_sim.server import Sitl, SitlConfig
from tests.sitl.conftest import ROOT, free_port_offset
from tests.sitl.lockstep_client import (
    API_REMOTE_BASE,
    CMD_ARM,
    CMD_DO_SET_MODE,
    PX4_OFFBOARD,
    Answer,
    LockstepClient,
    Tick,
    altitude_hold_script,
    climb_and_tilt_script,
    links_for,
)
from uavcore.airframe import load_airframe
from uavcore.obstacle import Obstacle

pytestmark = pytest.mark.sitl

N = 5
PARTICIPANTS = (0, 1, 2, 3)
DURATION_S = 4.0
START_NED_M = np.array(
    [[0.0, 0.0, 0.0], [0.0, 0.5, 0.0], [0.0, 10.0, 0.0], [0.0, 20.0, 0.0], [0.0, 30.0, 0.0]]
)
"""vehicles 0 and 1 closer than their contact radii (0.31 m each); 2 next to the wall"""
WALL = Obstacle(-5.0, 5.0, 10.45, 12.0, 50.0, name="wall")
"""east of vehicle 2, which rolls right from 1.5 s (climb_and_tilt_script)"""


def reference_run(sitl: Sitl) -> None:
    """``Sitl.run``'s lockstep loop before the pipeline (frozen copy, no progress)."""
    clock = sitl.cfg.clock
    frames_per_tick = max(1, round(clock.lockstep_period_s * sitl.rates.attitude_hz))
    sitl._wait_for_answers(time.monotonic() + clock.lockstep_start_timeout_s)
    assert sitl.cfg.duration_s is not None
    while sitl.now_s < sitl.cfg.duration_s - 1e-9:
        for _ in range(frames_per_tick):
            sitl.frame()
        for ep in sitl.endpoints:
            ep.flush()
        sitl.log.write_taken()
        sitl._wait_for_answers(time.monotonic() + clock.lockstep_timeout_s)


def _sitl(log_dir: Path, period_ms: int) -> tuple[Sitl, int]:
    offset = free_port_offset(N)
    af = load_airframe(ROOT / "configs" / "vehicles" / "x500_quadx.toml")
    gains = load_gains(ROOT / "configs" / "gains" / "x500_quadx.toml")
    ports = PortPlan(14580 + offset, 14540 + offset, 18570 + offset, 14550 + offset,
                     gcs_link=False)  # fmt: skip
    cfg = SitlConfig(
        airframes=(af,) * N,
        gains=(gains,) * N,
        start_ned_m=START_NED_M,
        start_yaw_rad=np.zeros(N),
        clock=ClockConfig("lockstep", lockstep_period_s=period_ms / 1000.0),
        ports=ports,
        log_dir=log_dir,
        obstacles=(WALL,),
        duration_s=DURATION_S,
        lockstep_vehicles=PARTICIPANTS,
    )
    return Sitl(cfg), offset


def _fly(log_dir: Path, pipelined: bool, seed: int, period_ms: int) -> Sitl:
    sitl, offset = _sitl(log_dir, period_ms)
    # the client reads (and answers) its sockets in list order: last vehicle first, so
    # that in the pipelined SITL the vehicles' events of one frame happen out of order
    links = links_for(offset, len(PARTICIPANTS))[::-1]
    idle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # vehicle 4's telemetry sink
    idle.bind(("127.0.0.1", API_REMOTE_BASE + offset + N - 1))
    rng = random.Random(seed)
    hold = altitude_hold_script(2.0)

    def script(t: Tick) -> Answer:
        vehicle = len(PARTICIPANTS) - 1 - t.vehicle  # the client's index: reversed
        if rng.random() < 0.3:  # a slow companion now and then: answers come apart
            time.sleep(rng.uniform(0.0, 0.003))
        tick = Tick(vehicle, t.time_ms, t.latest)
        fly = hold(tick) if vehicle == 3 else climb_and_tilt_script(tick)
        # arm on the first tick, OFFBOARD on the second, whatever the period
        k = t.time_ms // period_ms
        cmds = (
            ((CMD_ARM, (1.0,)),) if k == 1 else ((CMD_DO_SET_MODE, PX4_OFFBOARD),) if k == 2 else ()
        )
        return Answer(fly.setpoint, cmds)

    client = LockstepClient(links, script, period_ms)
    errors: list[BaseException] = []

    def serve() -> None:
        try:
            if pipelined:
                sitl.run()
            else:
                reference_run(sitl)
        except BaseException as exc:  # reported by the test thread
            errors.append(exc)

    server = threading.Thread(target=serve, daemon=True)
    server.start()
    try:
        assert client.run(round(DURATION_S * 1000), wall_timeout_s=120.0), "the run stalled"
        server.join(timeout=30.0)
        assert not server.is_alive(), "the SITL did not finish"
        assert not errors, errors
    finally:
        client.close()
        idle.close()
        sitl.close()
    return sitl


def _messages(tlog: Path) -> list[tuple[float, str, dict[str, Any]]]:
    """(tlog stamp, type, fields) of every message in a tlog (no sequence numbers)."""
    conn = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    out = []
    while (m := conn.recv_match()) is not None:
        fields = {k: v for k, v in m.to_dict().items() if k != "mavpackettype"}
        out.append((round(m._timestamp, 6), m.get_type(), fields))
    conn.close()
    return out


def _is_collision(msg: tuple[float, str, dict[str, Any]]) -> bool:
    return msg[1] == "STATUSTEXT" and str(msg[2]["text"]).startswith("Collision")


@pytest.mark.parametrize("period_ms", [20, 40])
def test_pipelined_lockstep_flies_as_the_one_step_loop(tmp_path: Path, period_ms: int) -> None:
    """With 40 ms ticks the 50 Hz ground-truth rows fall inside a tick, not at its end."""
    new = _fly(tmp_path / "new", pipelined=True, seed=1, period_ms=period_ms)
    old = _fly(tmp_path / "old", pipelined=False, seed=2, period_ms=period_ms)
    tick_s = period_ms / 1000.0
    assert new.pipeline is not None and new.pipeline.split_ticks > 10, "no overlap happened"
    assert new.summary.contacts == old.summary.contacts >= 2
    assert new.summary.frames == old.summary.frames == round(DURATION_S / 0.004)
    assert new.summary.lockstep_dropouts == old.summary.lockstep_dropouts == 0
    for name in ["events.jsonl"] + [f"vehicle{i}.csv" for i in range(N)]:
        a, b = (tmp_path / d / name for d in ("new", "old"))
        assert a.read_bytes() == b.read_bytes(), name
    events = (tmp_path / "new" / "events.jsonl").read_text()
    assert "Collision with vehicle 2" in events and "Collision with wall" in events
    for i in range(N):
        a, b = (tmp_path / d / f"vehicle{i}.tlog" for d in ("new", "old"))
        if i not in (0, 1, 2):  # no contacts: the same bytes
            assert a.read_bytes() == b.read_bytes(), f"vehicle{i}.tlog"
            continue
        msgs_new, msgs_old = _messages(a), _messages(b)
        hits_new = [m for m in msgs_new if _is_collision(m)]
        hits_old = [m for m in msgs_old if _is_collision(m)]
        assert hits_old and [m[2] for m in hits_new] == [m[2] for m in hits_old]
        for n, o in zip(hits_new, hits_old, strict=True):  # at the end of its tick
            assert n[0] == pytest.approx(np.ceil(o[0] / tick_s - 1e-6) * tick_s, abs=1e-6)
        rest_new = [m for m in msgs_new if not _is_collision(m)]
        rest_old = [m for m in msgs_old if not _is_collision(m)]
        assert len(rest_new) == len(rest_old) > 1000
        assert rest_new == rest_old, f"vehicle{i}.tlog"


def test_held_events_come_out_in_the_one_step_order(tmp_path: Path) -> None:
    """At one time: contacts (stamped at a frame's end), then the lockstep's drop-outs at
    that tick boundary vehicle by vehicle (an ended companion's is recorded when its
    goodbye arrives), then the next frame's firmware events vehicle by vehicle; contacts
    keep the order recorded (a contact's pair order is the kernel's)."""
    one_step_order = [
        (0.02, 0, "statustext", "a"), (0.02, 1, "statustext", "b"),
        (0.04, 2, "collision", "c"), (0.04, 0, "collision", "d"),
        (0.04, 1, "lockstep", "e"), (0.04, 3, "lockstep", "f"),
        (0.04, 0, "statustext", "g"), (0.04, 2, "statustext", "h"),
        (0.044, 1, "statustext", "i"),
    ]  # fmt: skip
    rng = random.Random(3)
    for _ in range(20):
        recorded = one_step_order[:]
        rng.shuffle(recorded)
        fixed = iter([e for e in one_step_order if e[2] == "collision"])
        # contacts are recorded in their own order, wherever they fall
        recorded = [next(fixed) if e[2] == "collision" else e for e in recorded]
        log = RunLog(tmp_path, 4)
        log.hold_events()
        for t, v, kind, text in recorded:
            log.event(t, v, kind, text)
        log.close()
        lines = (tmp_path / "events.jsonl").read_text().splitlines()
        assert [json.loads(ln)["text"] for ln in lines] == list("abcdefghi"), recorded
