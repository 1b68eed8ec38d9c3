"""The vehicle's parameter table: per-persona definitions, validation, optional persistence.

Each persona serves the parameters its clients read (checklist 4.3, 4.5, 11) with the
real autopilot's name, type, unit and default where the real one exists, plus:

- the backstepping gains of the emulated attitude loop (``BS_ROLL_K1`` ... ``BS_YAW_C2``)
  and of the firmware's own position loop used in its automatic modes (``BS_POSX_K1``
  ... ``BS_POSZ_C2``), with defaults from the airframe's gains file;
- ArduPilot persona only: ``SIM_EKF_READY_T``, the simulated time after start until the
  "EKF/GPS" is ready and the vehicle can arm (real ArduCopter SITL: about 30 s;
  default here 2 s so that tests and demos do not wait).

Values are floats (an integral float for INT32). ``set`` refuses unknown names, NaN and
infinity, values outside [min, max] and, for INT32, non-integral values; it returns an
error text instead of raising. With ``persist_path`` every successful set rewrites a
small JSON file holding the values that differ from the defaults, and the store loads
it at construction (unknown or invalid entries in the file are skipped and listed in
:attr:`ParamStore.load_warnings`).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

from companion.control.gains import GainsFile
from sitl_sim.firmware.api import ParamType, ParamValue, Persona

I32 = ParamType.INT32
F32 = ParamType.REAL32

GAIN_AXES_ATTITUDE = ("ROLL", "PITCH", "YAW")
GAIN_AXES_POSITION = ("POSX", "POSY", "POSZ")
GAIN_TERMS = ("K1", "K2", "C1", "C2")


@dataclass(frozen=True)
class ParamSpec:
    """Definition of one parameter.

    Attributes:
        name: at most 16 characters.
        type: INT32 or REAL32.
        default: value at first boot.
        min, max: inclusive range.
        description: one line.
        unit: e.g. "m", "s", "cm/s" ("" when none).
    """

    name: str
    type: ParamType
    default: float
    min: float
    max: float
    description: str
    unit: str = ""

    def __post_init__(self) -> None:
        if not 0 < len(self.name) <= 16:
            raise ValueError(f"param name {self.name!r}: must be 1..16 characters")
        if not self.min <= self.default <= self.max:
            raise ValueError(
                f"{self.name}: default {self.default} outside [{self.min}, {self.max}]"
            )


def gain_name(axis: str, term: str) -> str:
    """Parameter name of one backstepping gain, e.g. ``gain_name("ROLL", "K1") == "BS_ROLL_K1"``."""
    return f"BS_{axis}_{term}"


def _gain_specs(gains: GainsFile | None) -> list[ParamSpec]:
    if gains is None:
        return []
    out = []
    tables = {
        "ROLL": gains.attitude.roll,
        "PITCH": gains.attitude.pitch,
        "YAW": gains.attitude.yaw,
        "POSX": gains.position.x,
        "POSY": gains.position.y,
        "POSZ": gains.position.z,
    }
    docs = {
        "K1": ("k1: error weight of chi1", "1/s", 1e-3),
        "K2": ("k2: integral weight of chi1 (0 = PD)", "1/s^2", 0.0),
        "C1": ("c1: first-step damping", "1/s", 1e-3),
        "C2": ("c2: second-step damping", "1/s", 1e-3),
    }
    for axis, table in tables.items():
        loop = "attitude" if axis in GAIN_AXES_ATTITUDE else "position (auto modes)"
        for term in GAIN_TERMS:
            doc, unit, lo = docs[term]
            value = float(getattr(table, term.lower()))
            out.append(
                ParamSpec(
                    gain_name(axis, term),
                    F32,
                    value,
                    lo,
                    max(1000.0, value),
                    f"Backstepping {loop} {axis.lower()} {doc}",
                    unit,
                )
            )
    return out


def px4_specs(gains: GainsFile | None = None, sysid: int = 1) -> list[ParamSpec]:
    """The PX4 persona's table (PX4 names, units and defaults; BAT1_* as PX4 >= 1.13)."""
    s = [
        ParamSpec("MAV_SYS_ID", I32, sysid, 1, 250, "MAVLink system ID"),
        ParamSpec("MIS_TAKEOFF_ALT", F32, 2.5, 0.0, 80.0, "Take-off altitude above home", "m"),
        ParamSpec("RTL_RETURN_ALT", F32, 60.0, 0.0, 150.0, "Return altitude above home", "m"),
        ParamSpec("COM_OF_LOSS_T", F32, 1.0, 0.0, 60.0, "Offboard signal loss timeout", "s"),
        ParamSpec(
            "COM_OBL_RC_ACT",
            I32,
            0,
            0,
            7,
            "Offboard loss action: 0 Position, 1 Altitude, 2 Stabilized, 3 Return, "
            "4 Land, 5 Hold, 6 Terminate, 7 Disarm (0-2 fly Hold without RC)",
        ),
        ParamSpec("COM_FAIL_ACT_T", F32, 5.0, 0.0, 25.0, "Hold time before failsafe action", "s"),
        ParamSpec(
            "COM_DISARM_PRFLT", F32, 10.0, -1.0, 20.0, "Auto-disarm if no take-off (<=0 off)", "s"
        ),
        ParamSpec(
            "COM_DISARM_LAND", F32, 2.0, -1.0, 20.0, "Auto-disarm after landing (<=0 off)", "s"
        ),
        ParamSpec(
            "MPC_LAND_SPEED", F32, 0.7, 0.2, 3.0, "Landing descent speed (below ALT2)", "m/s"
        ),
        ParamSpec("MPC_LAND_ALT1", F32, 10.0, 0.0, 122.0, "Land: start slowing down below", "m"),
        ParamSpec("MPC_LAND_ALT2", F32, 5.0, 0.0, 122.0, "Land: land speed below", "m"),
        ParamSpec("MPC_TKO_SPEED", F32, 1.5, 0.5, 5.0, "Take-off climb speed", "m/s"),
        ParamSpec("MPC_Z_V_AUTO_UP", F32, 3.0, 0.5, 8.0, "Auto climb speed (RTL)", "m/s"),
        ParamSpec("MPC_Z_V_AUTO_DN", F32, 1.5, 0.5, 4.0, "Auto descent speed", "m/s"),
        ParamSpec("MPC_XY_CRUISE", F32, 5.0, 0.5, 20.0, "Auto horizontal speed (RTL)", "m/s"),
        ParamSpec("MPC_ACC_HOR", F32, 3.0, 0.5, 15.0, "Auto horizontal acceleration", "m/s^2"),
        ParamSpec("MPC_ACC_UP_MAX", F32, 4.0, 0.5, 15.0, "Auto vertical acceleration", "m/s^2"),
        ParamSpec("BAT1_N_CELLS", I32, 4, 1, 14, "Battery cells in series"),
        ParamSpec("BAT1_CAPACITY", F32, 5000.0, 100.0, 100000.0, "Battery capacity", "mAh"),
        ParamSpec("BAT1_V_CHARGED", F32, 4.2, 3.0, 4.5, "Cell voltage when full", "V"),
        ParamSpec("BAT1_V_EMPTY", F32, 3.5, 2.5, 4.0, "Cell voltage when empty", "V"),
        ParamSpec("BAT1_R_INTERNAL", F32, 0.02, 0.0, 0.5, "Pack internal resistance", "Ohm"),
        ParamSpec("BAT_LOW_THR", F32, 0.15, 0.12, 0.5, "Low battery threshold (no arming)"),
        ParamSpec("BAT_CRIT_THR", F32, 0.07, 0.05, 0.5, "Critical battery threshold"),
        ParamSpec("BAT_EMERGEN_THR", F32, 0.05, 0.03, 0.5, "Emergency battery threshold"),
    ]
    return s + _gain_specs(gains)


def ardupilot_specs(gains: GainsFile | None = None, sysid: int = 1) -> list[ParamSpec]:
    """The ArduPilot persona's table (ArduCopter names, units and defaults)."""
    s = [
        ParamSpec("SYSID_THISMAV", I32, sysid, 1, 255, "MAVLink system ID"),
        ParamSpec(
            "GUID_OPTIONS",
            I32,
            0,
            0,
            4095,
            "Guided options bitmask; bit 3 (8): SET_ATTITUDE_TARGET thrust is thrust",
        ),
        ParamSpec("GUID_TIMEOUT", F32, 3.0, 0.1, 5.0, "Guided attitude target timeout", "s"),
        ParamSpec("WPNAV_SPEED", F32, 1000.0, 20.0, 2000.0, "Horizontal auto speed", "cm/s"),
        ParamSpec("WPNAV_SPEED_UP", F32, 250.0, 10.0, 1000.0, "Auto climb speed", "cm/s"),
        ParamSpec("WPNAV_SPEED_DN", F32, 150.0, 10.0, 500.0, "Auto descent speed", "cm/s"),
        ParamSpec("WPNAV_ACCEL", F32, 250.0, 50.0, 500.0, "Horizontal auto acceleration", "cm/s/s"),
        ParamSpec("WPNAV_ACCEL_Z", F32, 100.0, 50.0, 500.0, "Vertical auto acceleration", "cm/s/s"),
        ParamSpec("LAND_SPEED", I32, 50, 30, 200, "Final landing descent speed", "cm/s"),
        ParamSpec(
            "LAND_SPEED_HIGH",
            I32,
            0,
            0,
            500,
            "Landing speed above LAND_ALT_LOW (0: SPEED_DN)",
            "cm/s",
        ),
        ParamSpec("LAND_ALT_LOW", I32, 1000, 100, 10000, "Altitude of the final descent", "cm"),
        ParamSpec("DISARM_DELAY", I32, 10, 0, 127, "Auto-disarm delay when landed (0 off)", "s"),
        ParamSpec("RTL_ALT", I32, 1500, 30, 300000, "RTL return altitude", "cm"),
        ParamSpec("RTL_SPEED", I32, 0, 0, 2000, "RTL horizontal speed (0: WPNAV_SPEED)", "cm/s"),
        ParamSpec("BATT_CAPACITY", I32, 5000, 0, 100000, "Battery capacity", "mAh"),
        ParamSpec(
            "BATT_ARM_VOLT", F32, 14.2, 0.0, 60.0, "No arming below this voltage (0 off)", "V"
        ),
        ParamSpec("BATT_LOW_VOLT", F32, 14.4, 0.0, 60.0, "Low battery voltage", "V"),
        ParamSpec("BATT_CRT_VOLT", F32, 14.0, 0.0, 60.0, "Critical battery voltage", "V"),
        ParamSpec(
            "SIM_EKF_READY_T",
            F32,
            2.0,
            0.0,
            120.0,
            "SITL: time after start until EKF/GPS ready (real SITL ~30)",
            "s",
        ),
    ]
    # ArduCopter 4.5's arming-check bitmask, default 1 (all). GCSs read it: MAVProxy's arm
    # module says "Arming checks disabled" when neither ARMING_CHECK nor ARMING_SKIPCHK
    # exists. Honoured here: bit 0 (all) or bit 8 (256, battery level) keeps the
    # BATT_ARM_VOLT check; the EKF/GPS check stays mandatory (ArduCopter's
    # mandatory_checks). Last in the table, so the other indices stay as they were.
    arming_check = ParamSpec(
        "ARMING_CHECK", I32, 1, 0, 2**20 - 1, "Pre-arm checks bitmask (1 all, 0 none, 256 battery)"
    )
    return s + _gain_specs(gains) + [arming_check]


ParamListener = Callable[[str, float], None]


class ParamStore:
    """A persona's parameter table; implements :class:`sitl_sim.firmware.api.Params`.

    The order of the table is fixed at construction, so indices are stable.
    """

    def __init__(
        self,
        persona: Persona,
        gains: GainsFile | None = None,
        *,
        sysid: int = 1,
        defaults: Mapping[str, float] | None = None,
        persist_path: str | Path | None = None,
    ) -> None:
        """Build the table.

        Args:
            persona: which table to serve.
            gains: the airframe's gains file (defaults of the BS_* gains); None omits them.
            sysid: default of MAV_SYS_ID / SYSID_THISMAV.
            defaults: replacement defaults for this vehicle (e.g. ``{"SIM_EKF_READY_T": 0}``
                in tests); validated like a set (ValueError when invalid), never persisted.
            persist_path: JSON file to load at start (if present) and rewrite on every
                successful set; None keeps the values in memory only.
        """
        self.persona = Persona(persona)
        specs = (
            px4_specs(gains, sysid)
            if self.persona == Persona.PX4
            else ardupilot_specs(gains, sysid)
        )
        self._specs: list[ParamSpec] = specs
        self._index = {sp.name: i for i, sp in enumerate(specs)}
        self._values = [float(sp.default) for sp in specs]
        for name, value in (defaults or {}).items():
            err = self._check(name, value)
            if err:
                raise ValueError(f"defaults: {err}")
            i = self._index[name]
            v = self._coerce(i, value)
            self._values[i] = v
            sp = self._specs[i]
            self._specs[i] = ParamSpec(sp.name, sp.type, v, sp.min, sp.max, sp.description, sp.unit)
        self._listeners: list[ParamListener] = []
        self.version = 0
        """incremented on every successful set (rebuild derived objects when it changes)"""
        self.persist_path = None if persist_path is None else Path(persist_path)
        self.load_warnings: list[str] = []
        if self.persist_path is not None and self.persist_path.exists():
            self._load()

    # -- the Params protocol ------------------------------------------------------------------
    def count(self) -> int:
        """Number of parameters."""
        return len(self._specs)

    def by_index(self, index: int) -> ParamValue | None:
        """The parameter at ``index`` (0-based), or None when out of range."""
        if not 0 <= index < len(self._specs):
            return None
        sp = self._specs[index]
        return ParamValue(sp.name, self._values[index], sp.type, index, len(self._specs))

    def by_name(self, name: str) -> ParamValue | None:
        """The parameter called ``name`` (exact, case-sensitive), or None."""
        i = self._index.get(name)
        return None if i is None else self.by_index(i)

    def set(self, name: str, value: float) -> ParamValue | str:
        """Set a parameter; returns the new value, or an error text (nothing changed)."""
        err = self._check(name, value)
        if err:
            return err
        i = self._index[name]
        v = self._coerce(i, value)
        changed = v != self._values[i]
        self._values[i] = v
        if changed:
            self.version += 1
            if self.persist_path is not None:
                self.save()
            for cb in list(self._listeners):
                cb(name, v)
        out = self.by_index(i)
        assert out is not None
        return out

    # -- extras --------------------------------------------------------------------------------
    def get(self, name: str) -> float:
        """The current value of ``name``; KeyError when unknown."""
        return self._values[self._index[name]]

    def spec(self, name: str) -> ParamSpec:
        """The definition of ``name``; KeyError when unknown."""
        return self._specs[self._index[name]]

    def names(self) -> tuple[str, ...]:
        """All names in table order."""
        return tuple(sp.name for sp in self._specs)

    def has(self, name: str) -> bool:
        """True when ``name`` is in the table."""
        return name in self._index

    def subscribe(self, callback: ParamListener) -> None:
        """Call ``callback(name, new_value)`` after every set that changes a value."""
        self._listeners.append(callback)

    def non_default(self) -> dict[str, float]:
        """The values that differ from their defaults (what is persisted)."""
        return {
            sp.name: v for sp, v in zip(self._specs, self._values, strict=True) if v != sp.default
        }

    def save(self) -> None:
        """Write the non-default values to ``persist_path`` (atomically)."""
        if self.persist_path is None:
            return
        path = self.persist_path
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        data = {"persona": self.persona.value, "params": self.non_default()}
        tmp.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
        os.replace(tmp, path)

    # -- internals -----------------------------------------------------------------------------
    def _check(self, name: str, value: float) -> str:
        i = self._index.get(name)
        if i is None:
            return f"{name}: unknown parameter"
        sp = self._specs[i]
        try:
            v = float(value)
        except (TypeError, ValueError):
            return f"{name}: not a number: {value!r}"
        if not math.isfinite(v):
            return f"{name}: must be finite, got {v}"
        if sp.type == I32 and abs(v - round(v)) > 1e-6:
            return f"{name}: must be an integer, got {v}"
        if not sp.min <= v <= sp.max:
            return f"{name}: {v:g} out of range [{sp.min:g}, {sp.max:g}]"
        return ""

    def _coerce(self, i: int, value: float) -> float:
        v = float(value)
        return float(round(v)) if self._specs[i].type == I32 else v

    def _load(self) -> None:
        assert self.persist_path is not None
        try:
            data = json.loads(self.persist_path.read_text())
            params = data["params"]
            if not isinstance(params, dict):
                raise TypeError("params is not a table")
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ValueError(f"{self.persist_path}: unreadable parameter file: {exc}") from exc
        for name, value in params.items():
            err = self._check(str(name), value)
            if err:
                self.load_warnings.append(f"{self.persist_path}: skipped {err}")
                continue
            i = self._index[name]
            self._values[i] = self._coerce(i, value)
