"""Open-loop demo flight of the physics: hover, a thrust step, and a pulse pair per moment axis.

    python -m sitl_sim.demo [--airframe configs/vehicles/os4_plus.toml] [--out out/demo]

One vehicle starts hovering at 10 m altitude (rotors at the hover speed, PWM
at the mixer's hover output). Every command goes through the production
path, ``Mixer.mix(thrust_n, moments_frd_n_m) -> pwm_us -> World``, with no
feedback. The flight, in order:

    hover 2 s                          drift should be zero
    collective +10 % for 1 s, hover    vertical acceleration vs dT/m with motor lag
    roll  +M then -M (0.3 s each)      angular acceleration vs M/I, cross-axis rates
    pitch +M then -M, hover
    yaw   +M then -M, hover

Each moment is sized for a ``PULSE_ANG_ACCEL_RAD_S2`` angular acceleration
(a ~10 deg attitude change). The attitude change is not undone, so the
vehicle drifts sideways afterwards; that is expected of an open-loop flight.
The summary compares each measured response with the simple-physics
prediction; the PNG shows position, attitude, body rates and PWM.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sitl_sim.physics.layout import POS, QUAT, RATES, ROTOR, STATE_SIZE, VEL
from sitl_sim.physics.mixer import Mixer
from sitl_sim.physics.world import World
from uavcore.airframe import GRAVITY_M_S2, Airframe, load_airframe
from uavcore.rotation import (
    euler_zyx_from_quat,
    quat_conjugate,
    quat_multiply,
    rotation_matrix,
    rotvec_from_quat,
)
from uavcore.schema import ConfigError

DEFAULT_AIRFRAME = Path("configs/vehicles/os4_plus.toml")
DEFAULT_OUT = Path("out/demo")

DT_S = 1e-3
"""Physics step [s]; the flight is recorded at every step."""
START_ALT_M = 10.0
HOVER_S = 2.0
THRUST_STEP_FRAC = 0.10
"""Collective step as a fraction of the hover thrust."""
THRUST_STEP_S = 1.0
PULSE_S = 0.3
"""Length of each moment pulse (and of its opposite pulse) [s]."""
PULSE_ANG_ACCEL_RAD_S2 = 2.0
"""Each moment is I * this [N m]: 2 rad/s^2 over 0.3 s + 0.3 s turns ~10 deg."""
SETTLE_S = 0.5
"""Hover between the steps [s]."""

AXES = ("roll", "pitch", "yaw")


@dataclass(frozen=True)
class Phase:
    """One constant-command segment of the flight."""

    name: str
    kind: str
    """'hover', 'thrust', 'roll', 'pitch' or 'yaw' (for shading)"""
    duration_s: float
    thrust_n: float
    moments_frd_n_m: tuple[float, float, float]


@dataclass(frozen=True)
class Flight:
    """Recorded flight: one sample per physics step, sample 0 is the initial state."""

    t_s: np.ndarray
    """(K,) [s]"""
    state: np.ndarray
    """(K, STATE_SIZE)"""
    pwm_us: np.ndarray
    """(K, 4) PWM held over the step that starts at each sample [us]"""
    phases: tuple[Phase, ...]
    starts_s: tuple[float, ...]
    """start time of each phase [s]"""
    saturated: tuple[bool, ...]
    wrench: tuple[np.ndarray, ...]
    """(U1 [N], U2, U3, U4 [N m]) that the mixer actually allocated, per phase"""


def build_phases(af: Airframe) -> tuple[Phase, ...]:
    """The flight plan for one airframe."""
    weight_n = af.body.mass_kg * GRAVITY_M_S2
    inertia = af.inertia_diag_kg_m2
    hover = Phase("hover", "hover", HOVER_S, weight_n, (0.0, 0.0, 0.0))
    phases = [
        hover,
        Phase(
            f"thrust +{THRUST_STEP_FRAC:.0%}",
            "thrust",
            THRUST_STEP_S,
            weight_n * (1.0 + THRUST_STEP_FRAC),
            (0.0, 0.0, 0.0),
        ),
        Phase("hover", "hover", SETTLE_S, weight_n, (0.0, 0.0, 0.0)),
    ]
    for k, axis in enumerate(AXES):
        m = [0.0, 0.0, 0.0]
        m[k] = float(inertia[k] * PULSE_ANG_ACCEL_RAD_S2)
        phases.append(Phase(f"{axis} +M", axis, PULSE_S, weight_n, (m[0], m[1], m[2])))
        phases.append(Phase(f"{axis} -M", axis, PULSE_S, weight_n, (-m[0], -m[1], -m[2])))
        phases.append(Phase("hover", "hover", SETTLE_S, weight_n, (0.0, 0.0, 0.0)))
    return tuple(phases)


def fly(af: Airframe, phases: Sequence[Phase]) -> Flight:
    """Fly the phases open loop: Mixer.mix -> PWM -> World, recording every step."""
    mixer = Mixer.from_airframe(af)
    world = World([af], start_pos_ned_m=np.array([[0.0, 0.0, -START_ALT_M]]), dt_s=DT_S)
    hover_mix = mixer.mix(af.body.mass_kg * GRAVITY_M_S2, np.zeros(3))
    world.set_vehicle(0, rotor_speed_rad_s=hover_mix.rotor_speed_rad_s)
    steps = [round(p.duration_s / DT_S) for p in phases]
    total = sum(steps)
    state = np.empty((total + 1, STATE_SIZE))
    pwm = np.empty((total + 1, 4))
    state[0] = world.state[0]
    starts, sats, wrenches = [], [], []
    k = 0
    for phase, n in zip(phases, steps, strict=True):
        out = mixer.mix(phase.thrust_n, np.asarray(phase.moments_frd_n_m))
        starts.append(k * DT_S)
        sats.append(out.saturated)
        wrenches.append(mixer.wrench(out.rotor_thrust_n))
        world.set_pwm(out.pwm_us[None, :])
        for _ in range(n):
            pwm[k] = world.pwm_us[0]
            world.step()
            k += 1
            state[k] = world.state[0]
    pwm[k] = pwm[k - 1]
    return Flight(
        t_s=np.arange(total + 1) * DT_S,
        state=state,
        pwm_us=pwm,
        phases=tuple(phases),
        starts_s=tuple(starts),
        saturated=tuple(sats),
        wrench=tuple(wrenches),
    )


# --- analysis --------------------------------------------------------------------------------


@dataclass(frozen=True)
class Row:
    """One line of the summary: a measured response and its prediction."""

    phase: str
    quantity: str
    unit: str
    measured: float
    predicted: float | None
    """None: shown for context, nothing predicted"""
    note: str = ""


def _index(flight: Flight, t_s: float) -> int:
    return round(t_s / DT_S)


def _slope(t: np.ndarray, y: np.ndarray) -> float:
    """Least-squares slope dy/dt."""
    return float(np.polyfit(t, y, 1)[0])


def _lag_thrust_integral(b: float, omega0: float, omega1: float, tau: float, t: float) -> float:
    """Integral over [0, t] of b Omega(t)^2 with a first-order rotor lag from omega0 to omega1."""
    d = omega0 - omega1
    return b * (
        omega1**2 * t
        + 2.0 * omega1 * d * tau * (1.0 - math.exp(-t / tau))
        + d * d * 0.5 * tau * (1.0 - math.exp(-2.0 * t / tau))
    )


def _lag_rise_time_s(omega0: float, omega1: float, tau: float, frac: float) -> float:
    """Time for b Omega^2 to cover ``frac`` of its step under the rotor lag."""
    target = omega0**2 + frac * (omega1**2 - omega0**2)
    # Omega(t) = omega1 + (omega0 - omega1) e^{-t/tau} reaches sqrt(target) at:
    return -tau * math.log((math.sqrt(target) - omega1) / (omega0 - omega1))


def analyse(af: Airframe, flight: Flight) -> list[Row]:
    """Measured responses against simple physics, phase by phase."""
    rows: list[Row] = []
    x = flight.state
    t = flight.t_s
    m = af.body.mass_kg
    tau = af.motor.time_constant_s
    b = af.rotor.thrust_coeff_n_s2
    inertia = af.inertia_diag_kg_m2
    jr = af.rotor.inertia_kg_m2
    weight_n = m * GRAVITY_M_S2
    k_drag_z = 0.5 * af.body.air_density_kg_m3 * af.body.drag_area_m2 * af.body.drag_coeff_z
    rates = x[:, RATES]
    vel = x[:, VEL]
    accel = np.gradient(vel, DT_S, axis=0)
    spin = af.rotor_layout()[1]
    deg = math.degrees

    # 1. hover drift
    i0, i1 = 0, _index(flight, flight.starts_s[1])
    drift = float(np.linalg.norm(x[i1, POS] - x[i0, POS]))
    rows.append(Row("hover 2 s", "position drift |dp|", "m", drift, 0.0, "trimmed hover"))
    rows.append(
        Row(
            "hover 2 s",
            "max body rate",
            "deg/s",
            deg(float(np.abs(rates[i0 : i1 + 1]).max())),
            0.0,
        )
    )

    # 2. thrust step
    ph = flight.phases[1]
    s0 = _index(flight, flight.starts_s[1])
    s1 = _index(flight, flight.starts_s[2])
    omega0 = af.hover_rotor_speed_rad_s
    omega1 = math.sqrt(ph.thrust_n / (4.0 * b))
    d_thrust = ph.thrust_n - weight_n
    up_acc = -accel[:, 2]
    up_vel = -vel[:, 2]
    tail = slice(s1 - round(0.2 / DT_S), s1)
    v_tail = up_vel[tail]
    drag_tail = float(np.mean(k_drag_z * v_tail * np.abs(v_tail))) / m
    rows.append(
        Row(
            ph.name,
            "up accel, last 0.2 s",
            "m/s^2",
            float(np.mean(up_acc[tail])),
            d_thrust / m - drag_tail,
            f"dT/m {d_thrust / m:.4f} - drag {drag_tail:.4f}",
        )
    )
    # 63 % rise of the vertical acceleration after the step
    a_final = float(np.mean(up_acc[tail])) + drag_tail
    seg = up_acc[s0:s1]
    j = int(np.argmax(seg >= 0.632 * a_final))  # first sample past 63.2 %, then interpolate
    rise = (j - 1 + (0.632 * a_final - seg[j - 1]) / (seg[j] - seg[j - 1])) * DT_S
    rows.append(
        Row(
            ph.name,
            "accel 63 % rise time",
            "ms",
            1e3 * float(rise),
            1e3 * _lag_rise_time_s(omega0, omega1, tau, 0.632),
            f"motor lag tau = {1e3 * tau:.1f} ms",
        )
    )
    drag_dv = float(np.sum(k_drag_z * up_vel[s0:s1] * np.abs(up_vel[s0:s1]))) * DT_S / m
    lag_dv = 4.0 * _lag_thrust_integral(b, omega0, omega1, tau, ph.duration_s) / m - (
        GRAVITY_M_S2 * ph.duration_s
    )
    rows.append(
        Row(
            ph.name,
            "up velocity gained",
            "m/s",
            float(up_vel[s1] - up_vel[s0]),
            lag_dv - drag_dv,
            f"no-lag dT/m*T {d_thrust / m * ph.duration_s:.4f}, drag -{drag_dv:.4f}",
        )
    )
    rows.append(
        Row(
            ph.name,
            "cross: max body rate",
            "deg/s",
            deg(float(np.abs(rates[s0 : s1 + 1]).max())),
            0.0,
        )
    )

    has_aero = af.rotor.hub_force_coeff_n_s2_rad_m > 0 or af.rotor.rolling_moment_coeff_n_s2_rad > 0
    aero_ctx = "drives the hub-force moments" if has_aero else "context (no hub forces here)"

    # 3. moment pulse pairs: phases (axis +M, axis -M, hover) from index 3 on
    for k, axis in enumerate(AXES):
        jp = 3 + 3 * k
        pos_ph = flight.phases[jp]
        p0 = _index(flight, flight.starts_s[jp])
        p1 = _index(flight, flight.starts_s[jp + 1])
        p2 = _index(flight, flight.starts_s[jp + 2])
        p3 = p2 + round(flight.phases[jp + 2].duration_s / DT_S)
        moment = float(flight.wrench[jp][1 + k])
        alpha = moment / inertia[k]
        label = f"{axis} +-M"
        sat = " SATURATED" if flight.saturated[jp] or flight.saturated[jp + 1] else ""
        # fit after the motor lag has settled (e^-8 = 3e-4), at least the second half
        win = slice(p0 + round(min(8.0 * tau, 0.5 * PULSE_S) / DT_S), p1 + 1)
        rows.append(
            Row(
                label,
                f"ang accel ({'pqr'[k]}), steady",
                "rad/s^2",
                _slope(t[win], rates[win, k]),
                alpha,
                f"M/I, M = {moment:.4g} N m{sat}",
            )
        )
        # Rate at the end of the +M pulse: moment delayed by the lag, plus for yaw
        # the reaction to the rotors' speed-up (angular momentum J_r Omega_r moves to the body).
        dur = pos_ph.duration_s
        pred_rate = alpha * (dur - tau * (1.0 - math.exp(-dur / tau)))
        note = "M/I (T - tau)"
        if k == 2:
            omega_r = x[:, ROTOR] @ spin
            reaction = jr * float(omega_r[p1] - omega_r[p0]) / inertia[2]
            pred_rate += reaction
            note += f" + J_r dOmega_r/Izz {reaction:.4f}"
        rows.append(
            Row(label, f"{'pqr'[k]} at end of +M", "rad/s", float(rates[p1, k]), pred_rate, note)
        )
        rows.append(
            Row(
                label,
                f"{'pqr'[k]} after -M + hover",
                "rad/s",
                float(rates[p3, k]),
                0.0,
                "opposite pulse stops it",
            )
        )
        # Turn about the body axis (not an Euler-angle difference: the earlier pulses
        # leave the vehicle tilted, which mixes body rotations into all three angles).
        turn = rotvec_from_quat(quat_multiply(quat_conjugate(x[p0, QUAT]), x[p3, QUAT]))
        rows.append(
            Row(
                label,
                f"turn about body {'xyz'[k]}",
                "deg",
                deg(float(turn[k])),
                deg(alpha * dur**2),
                "M/I T^2 (the lag does not change it)",
            )
        )
        # airspeed in the rotor plane: what the hub force and rolling moment act on
        vb = rotation_matrix(x[p3, QUAT]).T @ vel[p3]
        rows.append(
            Row(
                label,
                "in-plane speed at end",
                "m/s",
                float(np.hypot(vb[0], vb[1])),
                None,
                aero_ctx,
            )
        )
        others = [j for j in range(3) if j != k]
        main_peak = float(np.abs(rates[p0 : p3 + 1, k]).max())
        # change from the pulse start, so that rates carried over from earlier are not counted
        cross = np.abs(rates[p0 : p3 + 1][:, others] - rates[p0, others]).max(axis=0)
        for j, c in zip(others, cross, strict=True):
            rows.append(
                Row(
                    label,
                    f"cross: peak |d{'pqr'[j]}|",
                    "deg/s",
                    deg(float(c)),
                    0.0,
                    f"{100.0 * c / main_peak:.3f} % of peak |{'pqr'[k]}|",
                )
            )
    return rows


def aero_note(af: Airframe) -> str:
    """What the M/I predictions leave out for this airframe ("" when nothing)."""
    r, h = af.rotor, af.body.rotor_height_m
    omega = af.hover_rotor_speed_rad_s
    parts = []
    if r.hub_force_coeff_n_s2_rad_m > 0.0 and h != 0.0:
        per_speed = abs(h) * r.hub_force_coeff_n_s2_rad_m * 4.0 * omega
        m_roll = af.inertia_diag_kg_m2[0] * PULSE_ANG_ACCEL_RAD_S2
        parts.append(
            f"hub forces at the rotor height h = {h:g} m: a levelling moment\n"
            f"    h c_h 4 Omega = {per_speed:.4g} N m per m/s of in-plane airspeed "
            f"({100.0 * per_speed / m_roll:.0f} % of the roll pulse's M)"
        )
    if r.rolling_moment_coeff_n_s2_rad > 0.0:
        parts.append(
            f"rolling moments c_rm Omega v (c_rm = {r.rolling_moment_coeff_n_s2_rad:g}); they\n"
            "    cancel between CCW and CW rotors only at equal speeds (not in a yaw pulse)"
        )
    if not parts:
        return ""
    return (
        "note: the M/I predictions leave out the airframe's velocity-dependent moments:\n  - "
        + "\n  - ".join(parts)
        + "\n  the tilt left by each pulse pair makes the vehicle fly sideways, so they grow"
        "\n  during the flight and the later pulses start from a moving, rotating vehicle."
    )


def format_rows(rows: Sequence[Row]) -> str:
    """The summary table as text."""
    head = ("phase", "quantity", "unit", "measured", "predicted", "error", "prediction / note")
    cells = []
    for r in rows:
        if r.predicted is None:
            pred, err_txt = "-", ""
        else:
            err = r.measured - r.predicted
            rel = ""
            if abs(r.predicted) > 1e-9:
                rel = f" ({100.0 * err / abs(r.predicted):+.2f} %)"
            pred, err_txt = f"{r.predicted:.5g}", f"{err:+.3g}{rel}"
        cells.append((r.phase, r.quantity, r.unit, f"{r.measured:.5g}", pred, err_txt, r.note))
    widths = [max(len(c[i]) for c in [head, *cells]) for i in range(len(head))]
    right = {3, 4, 5}

    def line(c: Sequence[str]) -> str:
        parts = [c[i].rjust(w) if i in right else c[i].ljust(w) for i, w in enumerate(widths)]
        return "  ".join(parts).rstrip()

    out = [line(head), "  ".join("-" * w for w in widths)]
    last = None
    for r, c in zip(rows, cells, strict=True):
        if last is not None and r.phase != last:
            out.append("")
        out.append(line(c))
        last = r.phase
    return "\n".join(out)


# --- plot ------------------------------------------------------------------------------------

_SHADE = {"thrust": "tab:orange", "roll": "tab:red", "pitch": "tab:green", "yaw": "tab:purple"}


def plot(af: Airframe, flight: Flight, path: Path) -> None:
    """Position, attitude, body rates and PWM against time, phases shaded; PNG at ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = flight.t_s
    x = flight.state
    euler = np.degrees(euler_zyx_from_quat(x[:, QUAT]))
    rates = np.degrees(x[:, RATES])
    fig, axs = plt.subplots(4, 1, figsize=(11, 10), sharex=True, constrained_layout=True)
    series = [
        (x[:, POS], ("north", "east", "down"), "position NED [m]"),
        (euler, ("roll", "pitch", "yaw"), "attitude Z-Y-X [deg]"),
        (rates, ("p (roll)", "q (pitch)", "r (yaw)"), "body rates FRD [deg/s]"),
        (flight.pwm_us, tuple(f"M{i + 1}" for i in range(4)), "PWM [us]"),
    ]
    for ax, (data, names, ylabel) in zip(axs, series, strict=True):
        for j, name in enumerate(names):
            ax.plot(t, data[:, j], lw=1.2, label=name)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", fontsize=8, ncol=len(names))
    ends = (*flight.starts_s[1:], float(t[-1]))
    groups: list[tuple[str, float, float]] = []  # (label, start, end) of same-kind runs
    for ph, t0, t1 in zip(flight.phases, flight.starts_s, ends, strict=True):
        if ph.kind == "hover":
            continue
        for ax in axs:
            ax.axvspan(t0, t1, color=_SHADE[ph.kind], alpha=0.12 if "-" in ph.name else 0.2, lw=0)
        if groups and groups[-1][0].startswith(ph.kind) and groups[-1][2] == t0:
            groups[-1] = (f"{ph.kind} +M/-M", groups[-1][1], t1)
        else:
            groups.append((ph.name, t0, t1))
    for label, t0, t1 in groups:
        axs[0].annotate(
            label,
            xy=(0.5 * (t0 + t1), 1.0),
            xycoords=("data", "axes fraction"),
            ha="center",
            va="bottom",
            fontsize=8,
        )
    axs[-1].set_xlabel("time [s]")
    fig.suptitle(
        f"{af.name} ({af.airframe.frame}, {af.body.mass_kg:g} kg): open-loop steps "
        "through the mixer (shaded: commanded step; unshaded: hover thrust)",
        fontsize=10,
    )
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --- command line ----------------------------------------------------------------------------


class _Parser(argparse.ArgumentParser):
    """argparse whose errors become ConfigError (printed as one line, exit 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise ConfigError("command line", "", None, message)


def _parse(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = _Parser(
        prog="python -m sitl_sim.demo",
        description="Open-loop physics demo: hover, thrust step, roll/pitch/yaw pulses; "
        "prints measured vs predicted responses and writes a PNG plot.",
    )
    parser.add_argument(
        "--airframe",
        type=Path,
        default=DEFAULT_AIRFRAME,
        metavar="PATH",
        help=f"airframe TOML file (default: {DEFAULT_AIRFRAME})",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_OUT,
        metavar="DIR",
        help=f"output directory for the plot (default: {DEFAULT_OUT})",
    )
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the demo; returns the exit status (0 ok, 2 bad arguments or airframe file)."""
    try:
        args = _parse(argv)
        try:
            af = load_airframe(args.airframe)
        except (OSError, UnicodeDecodeError) as exc:
            # uavcore.schema.read_toml converts missing files and TOML syntax errors;
            # unreadable and non-UTF-8 files still arrive here.
            why = exc.strerror if isinstance(exc, OSError) else "not UTF-8 text"
            raise ConfigError(args.airframe, "", None, f"cannot read ({why})") from None
        try:
            args.out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(
                "command line", "--out", str(args.out), f"cannot create directory ({exc.strerror})"
            ) from None
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except SystemExit as exc:  # --help
        return int(exc.code or 0)

    phases = build_phases(af)
    mixer = Mixer.from_airframe(af)
    hover = mixer.mix(af.body.mass_kg * GRAVITY_M_S2, np.zeros(3))
    print(
        f"airframe {af.name} ({af.airframe.frame}, {af.body.mass_kg:g} kg) from {args.airframe}\n"
        f"hover: {af.hover_rotor_speed_rad_s:.1f} rad/s per rotor, "
        f"PWM {hover.pwm_us.mean():.1f} us, thrust/weight {1.0 / af.hover_thrust_norm:.2f}"
    )
    total_s = sum(p.duration_s for p in phases)
    print(
        f"flying {len(phases)} phases, {total_s:.1f} s open loop "
        f"(Mixer.mix -> PWM -> World, dt {1e3 * DT_S:g} ms) ..."
    )
    flight = fly(af, phases)
    sat = [p.name for p, s in zip(phases, flight.saturated, strict=True) if s]
    if sat:
        print(f"warning: mixer saturated in: {', '.join(sat)} (predictions use what it gave)")
    rows = analyse(af, flight)
    print()
    print(format_rows(rows))
    note = aero_note(af)
    if note:
        print("\n" + note)
    print()
    path = args.out / f"demo_{af.name}.png"
    plot(af, flight, path)
    print(f"plot: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
