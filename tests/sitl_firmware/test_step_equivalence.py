"""``VehicleFirmware.step`` (the checks skipped by their first test, the reused output)
against the step it replaced (frozen copy below), on random command, set-point and state
sequences of both personas: the same outputs, events and state after every step."""

from __future__ import annotations

import math
import random
from typing import Any

import numpy as np
import pytest

from sitl_sim.firmware import modes as M
from sitl_sim.firmware.api import (
    ARM_FORCE_MAGIC,
    Cmd,
    FirmwareOutput,
    StatusText,
    VehicleSnapshot,
)
from sitl_sim.firmware.commander import VehicleFirmware
from sitl_sim.firmware.modes import Behaviour

from .sim import attitude_target, command, make_firmware


def _reference_step(
    fw: VehicleFirmware, now_s: float, state: VehicleSnapshot, dt_s: float
) -> FirmwareOutput:
    """``VehicleFirmware.step`` as it was."""
    fw._now_s = now_s
    fw._snap = state
    fw._refresh_params()
    fw._update_battery(dt_s)
    fw._update_land_detector(now_s, state, dt_s)
    if fw._px4:
        fw._check_offboard_loss(now_s)
        fw._check_failsafe_action(now_s)
    else:
        fw._check_guided_timeout(now_s)
    fw._auto_disarm(now_s)
    sp = fw._setpoint(now_s, state, dt_s) if fw._armed else None
    fw._last_thrust_norm = 0.0 if sp is None else float(sp.thrust_norm)
    events: tuple[StatusText, ...] = ()
    if fw._events:
        events, fw._events = tuple(fw._events), []
    return FirmwareOutput(sp, events)


def _bits(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return (x.dtype.str, x.shape, x.tobytes())
    if isinstance(x, float):
        return repr(x)
    if isinstance(x, tuple | list):
        return [_bits(v) for v in x]
    return x


def _output(out: FirmwareOutput) -> Any:
    sp = out.setpoint
    view = None if sp is None else (type(sp).__name__, {k: _bits(v) for k, v in vars(sp).items()})
    return view, out.events


def _fw_state(fw: VehicleFirmware) -> Any:
    keep = (
        "_mode", "_armed", "_arm_time_s", "_took_off", "_terminated", "_landed",
        "_landed_since_s", "_air_time_s", "_ground_time_s", "_failsafe", "_failsafe_since_s",
        "_failsafe_acted", "_phase", "_goal", "_yaw_rad", "_pos_sp_time_s", "_bat_level",
        "_last_thrust_norm", "_last_warn_s", "_vert_fresh", "_guided_timed_out",
    )  # fmt: skip
    b = fw.battery()
    return [_bits(getattr(fw, k)) for k in keep] + [_bits(list(vars(b).values()))]


_BEHAVIOURS = (
    (Behaviour.OFFBOARD,) * 3
    + (Behaviour.HOLD, Behaviour.LAND, Behaviour.RTL, Behaviour.TAKEOFF)
    + (Behaviour.GUIDED, Behaviour.GUIDED_NOGPS)
)


def _event(rng: random.Random, fws: list[VehicleFirmware], now: float, quiet: bool) -> None:
    """One random input, given to every firmware alike (no set-points while ``quiet``)."""
    r = rng.random()
    if quiet and r < 0.5:
        return
    persona = fws[0].persona
    if r < 0.5:
        tgt = attitude_target(
            rng.uniform(-20, 20), rng.uniform(-20, 20), rng.uniform(-180, 180),
            thrust=rng.choice((rng.random(), 0.0, 1.5, math.nan)),
            type_mask=rng.choice((7, 7, 7, 0, 128, 135, 71)),
        )  # fmt: skip
        for fw in fws:
            fw.handle_attitude_target(tgt, now)
    elif r < 0.6:
        force = rng.choice((0.0, ARM_FORCE_MAGIC))
        arm = rng.choice((0.0, 1.0, 1.0))
        for fw in fws:
            fw.handle_command(command(Cmd.COMPONENT_ARM_DISARM, arm, force), now)
    elif r < 0.72:
        try:
            mode = M.mode_for_behaviour(persona, rng.choice(_BEHAVIOURS))
        except (KeyError, ValueError):
            return
        for fw in fws:
            fw._request_mode(mode, now)
    elif r < 0.76:
        cmd = rng.choice((Cmd.NAV_TAKEOFF, Cmd.NAV_LAND, Cmd.NAV_RETURN_TO_LAUNCH))
        params = [math.nan] * 6 + [rng.uniform(0, 20)]
        for fw in fws:
            fw.handle_command(command(cmd, *params), now)
    elif r < 0.8:
        name, value = rng.choice(
            [
                ("COM_OF_LOSS_T", rng.choice((0.05, 0.5, 1.0))),
                ("COM_OBL_RC_ACT", rng.choice((3, 4, 5, 6, 7))),
                ("COM_FAIL_ACT_T", rng.choice((0.0, 0.2))),
                ("BAT_LOW_THR", rng.choice((0.15, 0.999))),
                ("BAT_CRIT_THR", rng.choice((0.07, 0.998))),
                ("GUID_TIMEOUT", 0.1),
                ("BATT_LOW_VOLT", rng.choice((0.0, 16.7))),
                ("COM_DISARM_LAND", rng.choice((0.0, 0.3))),
            ]
        )
        for fw in fws:
            if fw.params.has(name):
                fw.params.set(name, value)


@pytest.mark.parametrize("persona", ["px4", "ardupilot"])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_step_matches_the_reference(persona: str, seed: int) -> None:
    rng = random.Random(seed * 10 + (persona == "px4"))
    new, ref = make_firmware(persona), make_firmware(persona)
    fws = [new, ref]
    pos = np.zeros(3)
    on_ground = True
    now, dt = 0.0, 0.004
    quiet = calm = False
    for k in range(6000):
        now += dt
        if k % 400 == 0:  # phases: set-points or none (offboard loss), calm or not (landing)
            quiet, calm = rng.random() < 0.4, rng.random() < 0.5
        if rng.random() < 0.08:
            _event(rng, fws, now, quiet)
        if rng.random() < 0.003:
            on_ground = not on_ground
        sigma = 0.05 if calm else (0.2 if rng.random() < 0.7 else 2.0)
        vel = np.array([rng.gauss(0, sigma) for _ in range(3)])
        if rng.random() < 0.003:
            vel[rng.randrange(3)] = math.nan
        pos = pos + np.nan_to_num(vel) * dt
        q = np.array([1.0, 0.0, 0.0, 0.0])
        power = rng.choice((240.0, 240.0, 5e4, math.nan, -1.0))
        outs = []
        for fw in fws:
            snap = VehicleSnapshot(pos.copy(), vel.copy(), q.copy(), np.zeros(3), on_ground)
            fw.set_shaft_power_w(power)
            step = fw.step if fw is new else (lambda t, s, d, fw=fw: _reference_step(fw, t, s, d))
            try:
                outs.append(_output(step(now, snap, dt)))
            except ValueError as exc:  # NaN velocity into the position loop: both raise
                outs.append(repr(exc))
        assert outs[0] == outs[1], k
        assert _fw_state(new) == _fw_state(ref), k
    assert new.battery().remaining_frac < 0.999
