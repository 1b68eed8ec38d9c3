"""Flight modes of the two personas: wire encodings, what each mode flies, HEARTBEAT fields.

PX4 (mavlink-checklist 2.1): ``custom_mode`` carries the main mode in bits 16-23 and
the sub mode in bits 24-31 (low 16 bits zero), e.g. OFFBOARD ``0x00060000``,
AUTO.TAKEOFF ``0x02040000``, AUTO.LOITER ``0x03040000``, AUTO.LAND ``0x06040000``.
DO_SET_MODE carries (param1 base mode with CUSTOM_MODE_ENABLED, param2 main, param3 sub).

ArduCopter (checklist 6.2): ``custom_mode`` is the mode number (GUIDED 4, LOITER 5,
RTL 6, LAND 9, GUIDED_NOGPS 20, ...); DO_SET_MODE carries (param1 base mode with
CUSTOM_MODE_ENABLED, param2 mode number).

Every mode the firmware knows is a :class:`ModeSpec` saying what the firmware flies in
it (:class:`Behaviour`) and whether it can be selected and armed in without an RC
transmitter (the bundled SITL has none: modes that take the sticks are refused, as a
real autopilot without RC refuses them).

HEARTBEAT ``base_mode`` (checklist 1.2, 6.1):

- PX4 (``commander``/``mavlink`` ``get_mavlink_mode_state``): CUSTOM_MODE_ENABLED always;
  the auto modes and OFFBOARD add AUTO|GUIDED|STABILIZE (so Hold disarmed is 29, armed
  157); POSCTL adds MANUAL_INPUT|STABILIZE|GUIDED, ALTCTL/STABILIZED MANUAL_INPUT|STABILIZE,
  MANUAL/ACRO MANUAL_INPUT (+STABILIZE for MANUAL on a multicopter); +ARMED 128.
- ArduCopter (``GCS_MAVLink_Copter::base_mode``): STABILIZE|MANUAL_INPUT|CUSTOM (81),
  +GUIDED while the horizontal position controller runs, +ARMED 128.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum, StrEnum

from sitl_sim.firmware.api import (
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_MODE_FLAG_GUIDED_ENABLED,
    MAV_MODE_FLAG_MANUAL_INPUT_ENABLED,
    MAV_MODE_FLAG_STABILIZE_ENABLED,
    Persona,
)

MAV_MODE_FLAG_AUTO_ENABLED = 4
"""MAV_MODE_FLAG_AUTO_ENABLED (common.xml); not in api.py because only this module uses it."""

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12


class Px4MainMode(IntEnum):
    """PX4_CUSTOM_MAIN_MODE (px4_custom_mode.h)."""

    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7
    RATTITUDE_LEGACY = 8
    SIMPLE = 9
    TERMINATION = 10


class Px4AutoSubMode(IntEnum):
    """PX4_CUSTOM_SUB_MODE_AUTO (px4_custom_mode.h)."""

    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6
    FOLLOW_TARGET = 8
    PRECLAND = 9
    VTOL_TAKEOFF = 10


class CopterMode(IntEnum):
    """ArduCopter flight mode numbers (``Mode::Number``, checklist 6.2)."""

    STABILIZE = 0
    ACRO = 1
    ALT_HOLD = 2
    AUTO = 3
    GUIDED = 4
    LOITER = 5
    RTL = 6
    CIRCLE = 7
    LAND = 9
    DRIFT = 11
    SPORT = 13
    FLIP = 14
    AUTOTUNE = 15
    POSHOLD = 16
    BRAKE = 17
    THROW = 18
    AVOID_ADSB = 19
    GUIDED_NOGPS = 20
    SMART_RTL = 21
    FLOWHOLD = 22
    FOLLOW = 23
    ZIGZAG = 24
    SYSTEMID = 25
    AUTOROTATE = 26
    AUTO_RTL = 27
    TURTLE = 28


class Behaviour(StrEnum):
    """What the firmware flies in a mode (persona-neutral)."""

    OFFBOARD = "offboard"
    """PX4 OFFBOARD: the last accepted SET_ATTITUDE_TARGET"""
    GUIDED = "guided"
    """ArduCopter GUIDED: position hold (or its own take-off) until an attitude target
    arrives, then the guided-angle controller"""
    GUIDED_NOGPS = "guided_nogps"
    """ArduCopter GUIDED_NOGPS: level + hold altitude until an attitude target arrives"""
    TAKEOFF = "takeoff"
    HOLD = "hold"
    LAND = "land"
    RTL = "rtl"
    UNFLYABLE = "unflyable"
    """needs RC sticks or a mission; only ever the boot mode of the ArduPilot persona"""


@dataclass(frozen=True)
class ModeSpec:
    """One flight mode of one persona.

    Attributes:
        persona: PX4 or ArduPilot.
        custom_mode: HEARTBEAT custom_mode.
        name: pymavlink's name ("OFFBOARD", "AUTO.LOITER", "GUIDED", ...).
        label: the name the autopilot uses in its own messages ("Offboard", "Hold").
        behaviour: what the firmware flies.
        selectable: can be commanded without RC (else refused).
        can_arm: arming is allowed in this mode.
        needs_position: needs a position estimate (ArduPilot: refused before EKF ready).
        base_flags: HEARTBEAT base_mode bits other than ARMED (ArduPilot's GUIDED bit is
            added at run time).
        reject_text: why it is refused when not selectable (STATUSTEXT, <= 50 chars).
    """

    persona: Persona
    custom_mode: int
    name: str
    label: str
    behaviour: Behaviour
    selectable: bool = True
    can_arm: bool = True
    needs_position: bool = False
    base_flags: int = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    reject_text: str = ""


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4 custom_mode from main and sub mode: ``main << 16 | sub << 24``."""
    return ((int(main) & 0xFF) << 16) | ((int(sub) & 0xFF) << 24)


def px4_main_sub(custom_mode: int) -> tuple[int, int]:
    """(main, sub) of a PX4 custom_mode."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


_AUTO_FLAGS = (
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    | MAV_MODE_FLAG_AUTO_ENABLED
    | MAV_MODE_FLAG_GUIDED_ENABLED
    | MAV_MODE_FLAG_STABILIZE_ENABLED
)
_PX4_MANUAL_TEXT = "not possible: no RC"


def _px4(
    main: Px4MainMode,
    sub: int,
    name: str,
    label: str,
    behaviour: Behaviour,
    flags: int,
    *,
    selectable: bool = True,
    can_arm: bool = True,
    why: str = _PX4_MANUAL_TEXT,
) -> ModeSpec:
    text = "" if selectable else f"Switching to {label} is {why}"
    return ModeSpec(
        Persona.PX4,
        px4_custom_mode(main, sub),
        name,
        label,
        behaviour,
        selectable=selectable,
        can_arm=can_arm,
        base_flags=flags | MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        reject_text=text[:50],
    )


_MI = MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
_ST = MAV_MODE_FLAG_STABILIZE_ENABLED
_GU = MAV_MODE_FLAG_GUIDED_ENABLED
_U = Behaviour.UNFLYABLE
_M = Px4MainMode
_S = Px4AutoSubMode

PX4_MODES: tuple[ModeSpec, ...] = (
    _px4(_M.MANUAL, 0, "MANUAL", "Manual", _U, _MI | _ST, selectable=False),
    _px4(_M.ALTCTL, 0, "ALTCTL", "Altitude", _U, _MI | _ST, selectable=False),
    _px4(_M.POSCTL, 0, "POSCTL", "Position", _U, _MI | _ST | _GU, selectable=False),
    _px4(_M.ACRO, 0, "ACRO", "Acro", _U, _MI, selectable=False),
    _px4(_M.STABILIZED, 0, "STABILIZED", "Stabilized", _U, _MI | _ST, selectable=False),
    _px4(_M.OFFBOARD, 0, "OFFBOARD", "Offboard", Behaviour.OFFBOARD, _AUTO_FLAGS),
    _px4(_M.AUTO, _S.TAKEOFF, "AUTO.TAKEOFF", "Takeoff", Behaviour.TAKEOFF, _AUTO_FLAGS),
    _px4(_M.AUTO, _S.LOITER, "AUTO.LOITER", "Hold", Behaviour.HOLD, _AUTO_FLAGS),
    _px4(
        _M.AUTO,
        _S.MISSION,
        "AUTO.MISSION",
        "Mission",
        _U,
        _AUTO_FLAGS,
        selectable=False,
        why="not possible: no mission",
    ),
    _px4(_M.AUTO, _S.RTL, "AUTO.RTL", "Return", Behaviour.RTL, _AUTO_FLAGS, can_arm=False),
    _px4(_M.AUTO, _S.LAND, "AUTO.LAND", "Land", Behaviour.LAND, _AUTO_FLAGS, can_arm=False),
    _px4(
        _M.AUTO,
        _S.FOLLOW_TARGET,
        "AUTO.FOLLOW_TARGET",
        "Follow Target",
        _U,
        _AUTO_FLAGS,
        selectable=False,
        why="not supported",
    ),
    _px4(
        _M.AUTO,
        _S.PRECLAND,
        "AUTO.PRECLAND",
        "Precision Land",
        _U,
        _AUTO_FLAGS,
        selectable=False,
        why="not supported",
    ),
)

_AP_BASE = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | _ST | _MI


def _ap(
    mode: CopterMode,
    behaviour: Behaviour,
    *,
    selectable: bool = True,
    can_arm: bool = True,
    needs_position: bool = False,
    why: str = "requires RC",
) -> ModeSpec:
    text = "" if selectable else f"Mode change to {mode.name} failed: {why}"
    return ModeSpec(
        Persona.ARDUPILOT,
        int(mode),
        mode.name,
        mode.name,
        behaviour,
        selectable=selectable,
        can_arm=can_arm,
        needs_position=needs_position,
        base_flags=_AP_BASE,
        reject_text=text[:50],
    )


_C = CopterMode
COPTER_MODES: tuple[ModeSpec, ...] = (
    # STABILIZE is the boot mode; without RC it can be selected only on the ground, disarmed
    # (see VehicleFirmware), and arming in it is refused.
    _ap(_C.STABILIZE, _U, can_arm=False),
    _ap(_C.ACRO, _U, selectable=False),
    _ap(_C.ALT_HOLD, _U, selectable=False),
    _ap(_C.AUTO, _U, selectable=False, why="no mission"),
    _ap(_C.GUIDED, Behaviour.GUIDED, needs_position=True),
    _ap(_C.LOITER, Behaviour.HOLD, needs_position=True),
    _ap(_C.RTL, Behaviour.RTL, can_arm=False, needs_position=True),
    _ap(_C.LAND, Behaviour.LAND, can_arm=False),
    _ap(_C.POSHOLD, Behaviour.HOLD, needs_position=True),
    _ap(_C.BRAKE, Behaviour.HOLD, can_arm=False, needs_position=True),
    _ap(_C.GUIDED_NOGPS, Behaviour.GUIDED_NOGPS),
    *(
        _ap(m, _U, selectable=False, why="not supported")
        for m in (
            _C.CIRCLE,
            _C.DRIFT,
            _C.SPORT,
            _C.FLIP,
            _C.AUTOTUNE,
            _C.THROW,
            _C.AVOID_ADSB,
            _C.SMART_RTL,
            _C.FLOWHOLD,
            _C.FOLLOW,
            _C.ZIGZAG,
            _C.SYSTEMID,
            _C.AUTOROTATE,
            _C.AUTO_RTL,
            _C.TURTLE,
        )
    ),
)

_BY_CUSTOM: dict[tuple[Persona, int], ModeSpec] = {
    (m.persona, m.custom_mode): m for m in (*PX4_MODES, *COPTER_MODES)
}


def mode_by_custom(persona: Persona, custom_mode: int) -> ModeSpec | None:
    """The mode with this HEARTBEAT custom_mode, or None."""
    return _BY_CUSTOM.get((persona, int(custom_mode)))


def boot_mode(persona: Persona) -> ModeSpec:
    """The mode at power-on: PX4 Hold (AUTO.LOITER, what PX4 SITL shows without RC);
    ArduCopter STABILIZE."""
    if persona == Persona.PX4:
        return mode_for(persona, "AUTO.LOITER")
    return mode_for(persona, "STABILIZE")


def mode_for(persona: Persona, name: str) -> ModeSpec:
    """The mode of ``persona`` named ``name`` (pymavlink's names); KeyError if unknown."""
    table = PX4_MODES if persona == Persona.PX4 else COPTER_MODES
    for m in table:
        if m.name == name:
            return m
    raise KeyError(f"{persona.value} has no mode {name!r}")


def mode_for_behaviour(persona: Persona, behaviour: Behaviour) -> ModeSpec:
    """The persona's primary mode for an automatic behaviour (failsafes, NAV_* commands).

    ArduPilot has no separate take-off mode: its take-off runs inside GUIDED.
    """
    names = {
        Persona.PX4: {
            Behaviour.TAKEOFF: "AUTO.TAKEOFF",
            Behaviour.HOLD: "AUTO.LOITER",
            Behaviour.LAND: "AUTO.LAND",
            Behaviour.RTL: "AUTO.RTL",
            Behaviour.OFFBOARD: "OFFBOARD",
        },
        Persona.ARDUPILOT: {
            Behaviour.TAKEOFF: "GUIDED",
            Behaviour.GUIDED: "GUIDED",
            Behaviour.GUIDED_NOGPS: "GUIDED_NOGPS",
            Behaviour.HOLD: "LOITER",
            Behaviour.LAND: "LAND",
            Behaviour.RTL: "RTL",
        },
    }
    return mode_for(persona, names[persona][behaviour])


@dataclass(frozen=True)
class ModeRequest:
    """A decoded DO_SET_MODE: the mode asked for, or why it could not be decoded."""

    mode: ModeSpec | None
    error: str = ""
    """non-empty when ``mode`` is None"""
    unsupported: bool = False
    """True when the request is not a custom-mode request at all"""


def _int_param(x: float) -> int | None:
    if not math.isfinite(x) or abs(x - round(x)) > 1e-3 or x < 0:
        return None
    return round(x)


def decode_set_mode(persona: Persona, p1: float, p2: float, p3: float) -> ModeRequest:
    """Decode DO_SET_MODE params (base mode, custom main / mode number, custom sub).

    PX4: param1 must have CUSTOM_MODE_ENABLED (MAVSDK sends 1, +128 when armed; the armed
    bit is ignored), param2 the main mode, param3 the sub mode (only AUTO uses it; NaN or
    0 elsewhere). ArduPilot: param1 with CUSTOM_MODE_ENABLED, param2 the mode number.
    A base mode without the custom bit is not supported (ArduPilot answers UNSUPPORTED).
    """
    base = _int_param(p1)
    if base is None or not base & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return ModeRequest(None, "Only custom modes are supported", unsupported=True)
    main = _int_param(p2)
    if main is None:
        return ModeRequest(None, f"Unknown mode {p2}")
    if persona == Persona.PX4:
        sub = _int_param(p3) if math.isfinite(p3) else 0
        if main != Px4MainMode.AUTO:
            sub = 0
        if sub is None:
            return ModeRequest(None, f"Unknown sub mode {p3}")
        m = mode_by_custom(persona, px4_custom_mode(main, sub))
        if m is None:
            return ModeRequest(None, f"Unknown mode {main}/{sub}")
        return ModeRequest(m)
    m = mode_by_custom(persona, main)
    if m is None:
        return ModeRequest(None, f"No such mode {main}")
    return ModeRequest(m)
