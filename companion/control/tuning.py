"""Gain tuning: step-response costs on the full nonlinear closed loop, and the optimiser.

Pure apart from running the simulator: no printing, no clocks, no files. The driver
:func:`tune` reports every cost evaluation to a ``progress`` callback; the CLI
(``companion tune``) prints, times and writes the result.

Tuning blocks
-------------
A block is a set of gain tables that share one parameter vector, with the step
scenarios that score it. ``--axis`` names a block or a group of blocks:

=========  ===============  ======================================================================
block      gain tables      scenarios (each from hover, at 20 m altitude)
=========  ===============  ======================================================================
roll       attitude.roll    roll step 20 deg (2 s), roll step 5 deg (2 s)
pitch      attitude.pitch   pitch step 20 deg (2 s), pitch step 5 deg (2 s)
yaw        attitude.yaw     yaw step 45 deg (2.5 s), yaw step 10 deg (2.5 s)
xy         position.x = .y  x step 5 m (6 s), y step 1 m (5 s), hold in 5 m/s north wind (6 s)
z          position.z       climb 3 m (6 s), descent 1 m (5 s), hold in 3 m/s downdraft (6 s)
=========  ===============  ======================================================================

Groups: ``attitude`` = roll, pitch, yaw; ``position`` = xy, z; ``all`` = attitude then
position. Attitude scenarios are attitude-only runs (position loop bypassed, constant
set-point at hover thrust); position scenarios fly a plain step reference
(:class:`~companion.control.references.HoverReference` at the target, the vehicle starting
at the origin) through the full cascade with the current attitude gains, so position
blocks tuned after attitude blocks see the tuned attitude loop. Two step sizes per block:
the large one reaches the limits (moment, tilt, the position loop's error clamp), the
small one scores the linear regime. Position blocks also hold a point while a constant wind
blows from t = 0 (a step in drag force): the only scenario where an integrator earns its
keep, since the simulated controller knows the mass exactly.

Parameterisation
----------------
The implemented law depends on (k1, k2, c1, c2) only through (KP, KI, KD) of eq 23, i.e.
through the closed-loop poles ``(s + p)(s^2 + 2 zeta wn s + wn^2)`` with ``p = k2/k1``,
``2 zeta wn = c1 + c2``, ``wn^2 = c1 c2 + k1^2`` (the rate-mode loop, unused here, also
sees c2). Four raw gains therefore have one direction that changes nothing, which stalls a
simplex search. The optimiser works on ``x = log(wn, zeta[, p])`` instead and maps back
with :func:`companion.control.backstepping.gains_from_poles`, so every candidate has
k1, c1, c2 > 0 and k2 >= 0 (the backstepping gains stay positive by construction). PD
axes (k2 = 0) stay PD unless ``integral=True``, which starts them at ``p = wn / 10``; the
third coordinate is ``log(p / wn)``.

Bounds keep the time-scale separation the cascade needs in the real world, which a
noise-free simulation does not punish. Box bounds on x (Nelder-Mead clips to them):
``wn <= w_max``, ``zeta`` in [0.4, 2], ``p / wn`` in [0.05, 0.5] (an integrator that stays
meaningful, at most 20 / wn slow). And the fastest closed-loop pole (``wn (zeta +
sqrt(zeta^2 - 1))`` when overdamped) must not exceed ``w_max`` either: a candidate that
does is not flown and costs ``2 failure_cost * fastest / w_max``. ``w_max`` is
``attitude_bw_frac / tau_motor`` for attitude blocks (default 0.5 / tau: 25 rad/s for
os4_plus, 40 rad/s for x500_quadx) and ``position_bw_frac * min(wn_roll, wn_pitch)`` for
position blocks (default 1/4 of the current attitude bandwidth).

Cost (precisely)
----------------
For one scenario with step size ``d`` (rad or m), window ``T`` [s], error
``e(t) = y(t) - y_final`` of the stepped coordinate (Euler roll/pitch/yaw, or NED x/y/z)::

    J_s = ITAE / (|d| T^2 / 2)                               tracking, in [0, ~1]
        + w_u * mean_t (u(t) / u_lim)^2                      control effort
        + w_os * max(0, overshoot - overshoot_max)           overshoot constraint
        + w_sat * max(0, sat_frac - sat_max)                 mixer saturation constraint

``ITAE = int_0^T t |e| dt``; dividing by ``|d| T^2 / 2`` (the ITAE of a vehicle that never
moves) makes it dimensionless and independent of the step size. ``u`` is the axis moment
[N m] over the attitude controller's moment limit for attitude scenarios, and for
position scenarios the commanded acceleration of the axis
``a = g e_z - (T_sp / m) z_b(q_sp)`` [m/s^2] (from the attitude set-point sent to the
attitude loop) over its limit (``g tan(max_tilt)`` for x, y; ``T_max_frac T_max / m - g``
for z). ``overshoot`` is the fraction of the step beyond the target
(:func:`~companion.control.metrics.step_metrics`); ``sat_frac`` the fraction of attitude
ticks with the mixer saturated. A run that ends early (``nan``, ``fly_away``, ``crash``,
or a ValueError/ArithmeticError inside) costs ``J_s = failure_cost * (2 - flown / T)``
(between 100 and 200 by default: always worse than any flight, and shorter flights worse).
The block cost is the mean of ``J_s`` over its scenarios.

For "wind" scenarios ``y_final = y0`` (hold the start point), ``d`` is a 1 m deviation
scale and there is no overshoot term.

Optimiser
---------
:func:`scipy.optimize.minimize` with Nelder-Mead and bounds on x, an initial simplex of
+-0.3 (35 %) per coordinate, and restarts from the best point with a random simplex
(``numpy.random.default_rng(seed)``) while the evaluation budget ``max_evals`` lasts. The
best gains are rounded to 6 significant digits and evaluated once more, so the reported
"after" figures belong to exactly the gains that get written.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy import optimize

from companion.control import backstepping as bs
from companion.control.attitude import AttitudeSetpoint
from companion.control.gains import AxisGainsSpec, GainsFile, attitude_params
from companion.control.metrics import StepMetrics, step_metrics
from companion.control.references import HoverReference
from sitl_sim.closed_loop import ClosedLoopResult, simulate
from sitl_sim.physics.wind import Wind
from uavcore.airframe import GRAVITY_M_S2, Airframe
from uavcore.rotation import euler_zyx_from_quat, quat_from_euler_zyx

AxisName = Literal["roll", "pitch", "yaw", "x", "y", "z"]
BlockName = Literal["roll", "pitch", "yaw", "xy", "z"]

AXIS_TABLE: dict[str, tuple[str, str]] = {
    "roll": ("attitude", "roll"),
    "pitch": ("attitude", "pitch"),
    "yaw": ("attitude", "yaw"),
    "x": ("position", "x"),
    "y": ("position", "y"),
    "z": ("position", "z"),
}
"""Axis -> (section, table) of the gains file."""

GROUPS: dict[str, tuple[BlockName, ...]] = {
    "roll": ("roll",),
    "pitch": ("pitch",),
    "yaw": ("yaw",),
    "attitude": ("roll", "pitch", "yaw"),
    "xy": ("xy",),
    "z": ("z",),
    "position": ("xy", "z"),
    "all": ("roll", "pitch", "yaw", "xy", "z"),
}
"""``--axis`` choices -> the blocks tuned, in order."""

START_ALT_M = 20.0
"""Altitude of every scenario's start [m] (far from the ground)."""


ScenarioKind = Literal["step", "wind"]


@dataclass(frozen=True)
class StepScenario:
    """One closed-loop run from hover: a set-point step, or a wind step while holding position.

    Attributes:
        name: label for reports, e.g. "roll 20 deg".
        axis: the stepped (or scored) coordinate.
        size: "step": step size [rad for attitude axes, m for position axes] (NED sign: a
            climb is a negative z step); "wind": the deviation scale [m] normalising the ITAE.
        duration_s: simulated window [s], the step (or the wind onset) at t = 0.
        kind: "step" (set-point step, calm air) or "wind" (hold the start point while a
            constant wind ``wind_ned_m_s`` blows from t = 0: a step in drag force).
        wind_ned_m_s: wind velocity of a "wind" scenario [m/s] (north, east, down).
    """

    name: str
    axis: AxisName
    size: float
    duration_s: float
    kind: ScenarioKind = "step"
    wind_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def is_attitude(self) -> bool:
        """True for roll, pitch, yaw scenarios (attitude-only runs)."""
        return self.axis in ("roll", "pitch", "yaw")


@dataclass(frozen=True)
class Block:
    """Gain tables tuned together (one parameter vector) and the scenarios scoring them."""

    name: BlockName
    axes: tuple[AxisName, ...]
    scenarios: tuple[StepScenario, ...]

    @property
    def is_attitude(self) -> bool:
        """True for the attitude blocks."""
        return self.axes[0] in ("roll", "pitch", "yaw")


_D = math.radians
BLOCKS: dict[BlockName, Block] = {
    "roll": Block(
        "roll",
        ("roll",),
        (
            StepScenario("roll 20 deg", "roll", _D(20), 2.0),
            StepScenario("roll 5 deg", "roll", _D(5), 2.0),
        ),
    ),
    "pitch": Block(
        "pitch",
        ("pitch",),
        (
            StepScenario("pitch 20 deg", "pitch", _D(20), 2.0),
            StepScenario("pitch 5 deg", "pitch", _D(5), 2.0),
        ),
    ),
    "yaw": Block(
        "yaw",
        ("yaw",),
        (
            StepScenario("yaw 45 deg", "yaw", _D(45), 2.5),
            StepScenario("yaw 10 deg", "yaw", _D(10), 2.5),
        ),
    ),
    "xy": Block(
        "xy",
        ("x", "y"),
        (
            StepScenario("x 5 m", "x", 5.0, 6.0),
            StepScenario("y 1 m", "y", 1.0, 5.0),
            StepScenario("x wind 5 m/s", "x", 1.0, 6.0, "wind", (5.0, 0.0, 0.0)),
        ),
    ),
    "z": Block(
        "z",
        ("z",),
        (
            StepScenario("climb 3 m", "z", -3.0, 6.0),
            StepScenario("descent 1 m", "z", 1.0, 5.0),
            StepScenario("z downdraft 3 m/s", "z", 1.0, 6.0, "wind", (0.0, 0.0, 3.0)),
        ),
    ),
}  # fmt: skip


@dataclass(frozen=True)
class CostOptions:
    """Weights and limits of the cost (see the module docstring).

    Attributes:
        effort_weight: w_u, weight of the mean squared normalised effort [1].
        overshoot_max_attitude: overshoot limit of attitude steps [fraction of the step].
        overshoot_max_position: overshoot limit of position steps [fraction of the step].
        overshoot_weight: w_os, cost per unit fraction of overshoot above the limit.
        saturation_max: allowed fraction of ticks with the mixer saturated [1].
        saturation_weight: w_sat, cost per unit fraction above that.
        failure_cost: cost scale of a run that does not fly its whole window.
    """

    effort_weight: float = 0.25
    overshoot_max_attitude: float = 0.10
    overshoot_max_position: float = 0.05
    overshoot_weight: float = 10.0
    saturation_max: float = 0.05
    saturation_weight: float = 10.0
    failure_cost: float = 100.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{f.name}: must be a finite number >= 0, got {v!r}")


@dataclass(frozen=True)
class TuneOptions:
    """Optimiser settings.

    Attributes:
        max_evals: cost evaluations per block (each runs every scenario of the block).
        seed: seed of the restart simplices.
        integral: give PD axes (k2 = 0) an integrator and tune it.
        attitude_bw_frac: attitude wn bound as a fraction of the motor bandwidth
            1 / tau_motor [1].
        position_bw_frac: position wn bound as a fraction of min(wn_roll, wn_pitch) [1].
        cost: the cost's weights and limits.
    """

    max_evals: int = 50
    seed: int = 0
    integral: bool = False
    attitude_bw_frac: float = 0.5
    position_bw_frac: float = 0.25
    cost: CostOptions = CostOptions()

    def __post_init__(self) -> None:
        if self.max_evals < 1:
            raise ValueError(f"max_evals: must be >= 1, got {self.max_evals}")
        for name in ("attitude_bw_frac", "position_bw_frac"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name}: must be a finite number > 0, got {v!r}")


@dataclass(frozen=True)
class ScenarioResult:
    """Score of one scenario.

    Attributes:
        scenario: what was flown.
        status: closed-loop exit status ("ok", "nan", "fly_away", "crash") or "error"
            (a ValueError/ArithmeticError was raised inside the loop).
        message: the closed loop's message.
        metrics: step metrics of the stepped coordinate (None when not ok, and for
            "wind" scenarios).
        peak_error: largest |y - y_final| after the first crossing of y_final for steps
            (the overshoot, in axis units), largest |y - y0| for "wind" [rad or m]
            (NaN when not ok).
        final_error: |y - y_final| at the end of the window [rad or m] (NaN when not ok).
        itae_norm: ITAE / (|d| T^2 / 2) [1].
        effort: mean squared normalised effort [1].
        saturation_frac: fraction of ticks with the mixer saturated [1].
        cost: J_s.
    """

    scenario: StepScenario
    status: str
    message: str
    metrics: StepMetrics | None
    peak_error: float
    final_error: float
    itae_norm: float
    effort: float
    saturation_frac: float
    cost: float


@dataclass(frozen=True)
class Evaluation:
    """Cost of one gain set on one block: the mean of the scenario costs."""

    cost: float
    scenarios: tuple[ScenarioResult, ...]

    @property
    def ok(self) -> bool:
        """True when every scenario flew its whole window."""
        return all(s.status == "ok" for s in self.scenarios)


@dataclass(frozen=True)
class Progress:
    """Reported to the progress callback after every evaluation.

    Attributes:
        block: the block being tuned.
        n_eval: evaluations so far in this block (1-based).
        max_evals: the budget of the block.
        cost: this candidate's cost.
        best_cost: the best cost so far (this one included).
        improved: this candidate is the new best.
        gains: this candidate's gains, one per axis of the block.
    """

    block: BlockName
    n_eval: int
    max_evals: int
    cost: float
    best_cost: float
    improved: bool
    gains: tuple[bs.AxisGains, ...]


ProgressCallback = Callable[[Progress], None]


@dataclass(frozen=True)
class BlockResult:
    """Outcome of tuning one block: start and final gains and evaluations."""

    block: Block
    gains_before: tuple[bs.AxisGains, ...]
    gains_after: tuple[bs.AxisGains, ...]
    before: Evaluation
    after: Evaluation
    n_evals: int


@dataclass(frozen=True)
class TuneResult:
    """Outcome of :func:`tune`: the tuned gains file and one result per block."""

    gains: GainsFile
    blocks: tuple[BlockResult, ...]


# Gains file access ----------------------------------------------------------------------------


def axis_gains(gains: GainsFile, axis: AxisName) -> bs.AxisGains:
    """The law parameters of ``axis`` in ``gains``."""
    section, table = AXIS_TABLE[axis]
    spec_: AxisGainsSpec = getattr(getattr(gains, section), table)
    return spec_.to_gains(axis)


def with_axis_gains(gains: GainsFile, axis: AxisName, g: bs.AxisGains) -> GainsFile:
    """A copy of ``gains`` with the table of ``axis`` replaced by ``g``."""
    section, table = AXIS_TABLE[axis]
    new_spec = AxisGainsSpec(k1=g.k1, k2=g.k2, c1=g.c1, c2=g.c2)
    new_section = dataclasses.replace(getattr(gains, section), **{table: new_spec})
    return dataclasses.replace(gains, **{section: new_section})


def poles_of(g: bs.AxisGains) -> tuple[float, float, float]:
    """(wn [rad/s], zeta [1], p [rad/s]) of the loop ``(s + p)(s^2 + 2 zeta wn s + wn^2)``."""
    wn = math.sqrt(g.c1 * g.c2 + g.k1 * g.k1)
    return wn, (g.c1 + g.c2) / (2.0 * wn), g.k2 / g.k1


def fastest_pole_rad_s(g: bs.AxisGains) -> float:
    """Magnitude of the fastest closed-loop pole [rad/s]: wn (zeta + sqrt(zeta^2 - 1)) if
    the quadratic is overdamped, else wn; at least the integrator pole p."""
    wn, zeta, p = poles_of(g)
    fast = wn * (zeta + math.sqrt(zeta * zeta - 1.0)) if zeta > 1.0 else wn
    return max(fast, p)


def round_gains(g: bs.AxisGains, digits: int = 6) -> bs.AxisGains:
    """``g`` with each parameter rounded to ``digits`` significant digits (k2 = 0 kept)."""

    def r(v: float) -> float:
        return float(f"{v:.{digits}g}")

    return bs.AxisGains(k1=r(g.k1), k2=r(g.k2), c1=r(g.c1), c2=r(g.c2), axis=g.axis)


# Cost -----------------------------------------------------------------------------------------


def fly_scenario(airframe: Airframe, gains: GainsFile, sc: StepScenario) -> ClosedLoopResult:
    """Fly scenario ``sc`` from hover at START_ALT_M in closed loop (full nonlinear model)."""
    start = np.array([0.0, 0.0, -START_ALT_M])
    if sc.is_attitude:
        angles = [0.0, 0.0, 0.0]
        angles[("roll", "pitch", "yaw").index(sc.axis)] = sc.size
        sp = AttitudeSetpoint(quat_from_euler_zyx(*angles), airframe.hover_thrust_norm)
        return simulate(
            airframe, gains, sc.duration_s, attitude_command=lambda _t: sp, start_pos_ned_m=start
        )
    target = start.copy()
    wind = None
    if sc.kind == "step":
        target[("x", "y", "z").index(sc.axis)] += sc.size
    else:
        wind = Wind(constant_ned_m_s=sc.wind_ned_m_s)
    ref = HoverReference((float(target[0]), float(target[1]), float(target[2])))
    return simulate(airframe, gains, sc.duration_s, reference=ref, start_pos_ned_m=start, wind=wind)


def _effort(airframe: Airframe, gains: GainsFile, sc: StepScenario, res: ClosedLoopResult) -> float:
    """Mean squared normalised effort of the stepped axis (see the module docstring)."""
    if sc.is_attitude:
        i = ("roll", "pitch", "yaw").index(sc.axis)
        limit = float(attitude_params(gains, airframe, strict=False).moment_limit_frd_n_m[i])
        u = res.moments_frd_n_m[:, i] / limit
        return float(np.mean(u * u))
    i = ("x", "y", "z").index(sc.axis)
    q = res.q_sp_frd_to_ned
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    z_b = np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], axis=-1)
    mass = airframe.body.mass_kg
    thrust_n = res.thrust_norm * airframe.max_thrust_n
    acc = -(thrust_n / mass)[:, None] * z_b
    acc[:, 2] += GRAVITY_M_S2
    if i < 2:
        limit = GRAVITY_M_S2 * math.tan(math.radians(gains.position.max_tilt_deg))
    else:
        limit = gains.position.max_thrust_frac * airframe.max_thrust_n / mass - GRAVITY_M_S2
    u = acc[:, i] / limit
    return float(np.mean(u * u))


def scenario_signal(sc: StepScenario, res: ClosedLoopResult) -> tuple[np.ndarray, float, float]:
    """(samples of the stepped coordinate, y0, y_final)."""
    if sc.is_attitude:
        i = ("roll", "pitch", "yaw").index(sc.axis)
        return euler_zyx_from_quat(res.q_frd_to_ned)[:, i], 0.0, sc.size
    i = ("x", "y", "z").index(sc.axis)
    y0 = -START_ALT_M if i == 2 else 0.0
    return res.pos_ned_m[:, i], y0, y0 + (sc.size if sc.kind == "step" else 0.0)


def scenario_cost(
    airframe: Airframe, gains: GainsFile, sc: StepScenario, cost: CostOptions = CostOptions()
) -> ScenarioResult:
    """Fly ``sc`` with ``gains`` and score it (J_s of the module docstring).

    A closed loop that fails (status not ok, or a ValueError/ArithmeticError raised inside
    the loop) gives the failure cost; it never raises.
    """
    try:
        with np.errstate(all="ignore"):
            res = fly_scenario(airframe, gains, sc)
    except (ValueError, ArithmeticError) as exc:
        nan = math.nan
        return ScenarioResult(
            sc, "error", str(exc), None, nan, nan, nan, nan, nan, 2.0 * cost.failure_cost
        )
    if not res.ok:
        flown = len(res.t_s) / max(1, round(sc.duration_s * res.rates.attitude_hz))
        return ScenarioResult(
            sc,
            res.status,
            res.message,
            None,
            math.nan,
            math.nan,
            math.nan,
            math.nan,
            math.nan,
            cost.failure_cost * (2.0 - min(1.0, flown)),
        )
    y, y0, y_final = scenario_signal(sc, res)
    err = np.abs(y - y_final)
    effort = _effort(airframe, gains, sc, res)
    sat = float(np.mean(res.mixer_saturated))
    m: StepMetrics | None = None
    overshoot_excess = 0.0
    if sc.kind == "step":
        m = step_metrics(res.t_s, y, y0, y_final)
        itae = m.itae
        peak = m.overshoot_frac * abs(sc.size)
        os_max = cost.overshoot_max_attitude if sc.is_attitude else cost.overshoot_max_position
        overshoot_excess = max(0.0, m.overshoot_frac - os_max)
    else:
        itae = float(np.trapezoid(res.t_s * err, res.t_s))
        peak = float(err.max())
    itae_norm = itae / (abs(sc.size) * sc.duration_s**2 / 2.0)
    j = (
        itae_norm
        + cost.effort_weight * effort
        + cost.overshoot_weight * overshoot_excess
        + cost.saturation_weight * max(0.0, sat - cost.saturation_max)
    )
    if not math.isfinite(j):
        j = 2.0 * cost.failure_cost
    return ScenarioResult(sc, "ok", res.message, m, peak, float(err[-1]), itae_norm, effort, sat, j)


def evaluate(
    airframe: Airframe, gains: GainsFile, block: Block, cost: CostOptions = CostOptions()
) -> Evaluation:
    """Cost of ``gains`` on ``block``: the mean of its scenario costs."""
    results = tuple(scenario_cost(airframe, gains, sc, cost) for sc in block.scenarios)
    return Evaluation(float(np.mean([r.cost for r in results])), results)


# Optimiser ------------------------------------------------------------------------------------


def parameter_bounds(
    airframe: Airframe, gains: GainsFile, block: Block, options: TuneOptions, integral: bool
) -> list[tuple[float, float]]:
    """Bounds of x = log(wn, zeta[, p]) for ``block`` (see the module docstring)."""
    if block.is_attitude:
        wn_max = options.attitude_bw_frac / airframe.motor.time_constant_s
        wn_min = 0.5
    else:
        wn_att = min(
            poles_of(axis_gains(gains, "roll"))[0], poles_of(axis_gains(gains, "pitch"))[0]
        )
        wn_max = options.position_bw_frac * wn_att
        wn_min = 0.05
    b = [(math.log(wn_min), math.log(wn_max)), ZETA_BOUNDS_LOG]
    if integral:
        b.append(INTEGRAL_RATIO_BOUNDS_LOG)
    return b


ZETA_BOUNDS_LOG = (math.log(0.4), math.log(2.0))
"""Bounds of log(zeta)."""
INTEGRAL_RATIO_BOUNDS_LOG = (math.log(0.05), math.log(0.5))
"""Bounds of log(p / wn): the integrator pole between 1/20 and 1/2 of wn."""


def _to_x(g: bs.AxisGains, integral: bool) -> np.ndarray:
    wn, zeta, p = poles_of(g)
    if integral and p == 0.0:
        p = wn / 10.0
    v = [wn, zeta, p / wn] if integral else [wn, zeta]
    return np.log(np.array(v))


def _from_x(x: np.ndarray, axis: str) -> bs.AxisGains:
    wn, zeta = math.exp(float(x[0])), math.exp(float(x[1]))
    p = wn * math.exp(float(x[2])) if len(x) > 2 else 0.0
    return bs.gains_from_poles(wn, zeta, p, axis=axis)


class _BudgetSpentError(Exception):
    """Raised inside the objective when the evaluation budget is spent."""


def tune_block(
    airframe: Airframe,
    gains: GainsFile,
    block: Block,
    options: TuneOptions = TuneOptions(),
    progress: ProgressCallback | None = None,
) -> tuple[GainsFile, BlockResult]:
    """Tune the gains of ``block``, all other gains fixed; returns (new gains, result).

    Uses at most ``options.max_evals + 2`` evaluations (the start, the budget, and the
    final check of the rounded gains). The result never has a higher cost than the start
    gains: if no candidate beats them, the start gains are kept.
    """
    lead = block.axes[0]
    g0 = axis_gains(gains, lead)
    integral = options.integral or not g0.is_pd
    bounds = parameter_bounds(airframe, gains, block, options, integral)
    pole_max = math.exp(bounds[0][1])
    lo = np.array([b[0] for b in bounds])
    hi = np.array([b[1] for b in bounds])

    def apply(g: bs.AxisGains) -> GainsFile:
        out = gains
        for ax in block.axes:
            out = with_axis_gains(out, ax, dataclasses.replace(g, axis=ax))
        return out

    before = evaluate(airframe, gains, block, options.cost)
    best_x = np.clip(_to_x(g0, integral), lo, hi)
    best_cost = math.inf
    n = 0

    calls = 0

    def objective(x: np.ndarray) -> float:
        nonlocal n, best_cost, best_x, calls
        calls += 1
        if n >= options.max_evals or calls > 20 * options.max_evals:
            raise _BudgetSpentError
        x = np.clip(x, lo, hi)
        g = _from_x(x, lead)
        fast = fastest_pole_rad_s(g)
        if fast > pole_max:  # infeasible: not flown, not counted
            return 2.0 * options.cost.failure_cost * fast / pole_max
        j = evaluate(airframe, apply(g), block, options.cost).cost
        n += 1
        improved = j < best_cost
        if improved:
            best_cost, best_x = j, x.copy()
        if progress is not None:
            gs = tuple(dataclasses.replace(g, axis=ax) for ax in block.axes)
            progress(Progress(block.name, n, options.max_evals, j, best_cost, improved, gs))
        return j

    rng = np.random.default_rng(options.seed)
    dim = len(bounds)
    start = best_x.copy()
    first = True
    while n < options.max_evals:
        if first:
            steps = 0.3 * np.eye(dim)
        else:  # restart: random signed simplex around the best point
            steps = 0.3 * np.diag(rng.choice([-1.0, 1.0], size=dim)) * rng.uniform(0.5, 1.5, dim)
        first = False
        simplex = np.clip(np.vstack([start, start + steps]), lo, hi)
        try:
            optimize.minimize(
                objective,
                start,
                method="Nelder-Mead",
                bounds=list(zip(lo, hi, strict=True)),
                options={
                    "initial_simplex": simplex,
                    "maxfev": options.max_evals,
                    "xatol": 1e-3,
                    "fatol": 1e-5,
                },
            )
        except _BudgetSpentError:
            break
        start = best_x.copy()

    g_best = round_gains(_from_x(best_x, lead)) if math.isfinite(best_cost) else g0
    tuned = apply(g_best)
    after = evaluate(airframe, tuned, block, options.cost)
    if after.cost > before.cost:  # nothing beat the start gains
        g_best, tuned, after = g0, gains, before
    result = BlockResult(
        block=block,
        gains_before=tuple(axis_gains(gains, ax) for ax in block.axes),
        gains_after=tuple(axis_gains(tuned, ax) for ax in block.axes),
        before=before,
        after=after,
        n_evals=n + 2,
    )
    return tuned, result


def tune(
    airframe: Airframe,
    gains: GainsFile,
    blocks: Sequence[BlockName],
    options: TuneOptions = TuneOptions(),
    progress: ProgressCallback | None = None,
) -> TuneResult:
    """Tune ``blocks`` in order (each with the gains tuned so far); see the module docstring.

    Args:
        airframe: the vehicle flown by the simulator.
        gains: the start gains (all other gains stay as they are).
        blocks: names from :data:`BLOCKS` (``GROUPS[axis]`` expands a ``--axis`` choice).
        options: budget, seed, integral flag, bounds and cost weights.
        progress: called after every evaluation (no output of its own here).
    """
    results = []
    current = gains
    for name in blocks:
        if name not in BLOCKS:
            raise ValueError(f"blocks: unknown block {name!r}; known: {', '.join(BLOCKS)}")
        current, res = tune_block(airframe, current, BLOCKS[name], options, progress)
        results.append(res)
    return TuneResult(current, tuple(results))
