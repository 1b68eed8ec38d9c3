"""Pass/fail: the report's metrics against the mission's ``[criteria]`` (CriteriaSpec).

Threshold meanings (companion/mission.py): ``min_clearance_m = -1`` is the ``[avoidance]``
safety distance, ``min_distance_m = -1`` the ``[formation]`` min_separation_m;
``velocity_error_max_m_s``, ``tracking_rmse_max_m`` and ``real_time_factor_min`` = 0 are
not checked. Besides the criteria, every member must have exited with code 0, the run
must hold one member folder per troop vehicle, the run must have ended by itself
(run.json), the troop path must have been flown to its end (when the run ended
normally) and no log may stop before the end of its writer (:mod:`fleet.report.integrity`).
A checked metric that could not be measured (None) fails, except the real-time factor and
contacts when the run folder has no run.json / SITL events (then "not measured", listed
but not failed), and except a flight metric of a run that did not end normally (the run's
end fails instead: an early Ctrl-C leaves the formation metrics unmeasured; one failure
says why, not one per metric).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any

from companion.mission import MissionFile
from fleet.launch import NORMAL_END


@dataclass(frozen=True)
class Check:
    """One criterion.

    Attributes:
        key: metric key in metrics.json (with a ``[name]`` suffix for per-item checks).
        label: what is checked, in words.
        value: measured value (None: not measured).
        op: "<=", ">=" or "==": how value must compare with ``limit``.
        limit: the threshold.
        unit: unit of value and limit ("" for counts).
        source: where the threshold comes from.
        checked: False when the criterion is off or not measurable here.
        passed: the verdict (True when not checked).
        detail: where / when the value was found.
        shown: the value in words, shown instead of the number ("" : the number).
        expected: the threshold in words, shown instead of ``op limit`` ("": those).
    """

    key: str
    label: str
    value: float | None
    op: str
    limit: float
    unit: str
    source: str
    checked: bool = True
    passed: bool = True
    detail: str = ""
    shown: str = ""
    expected: str = ""

    def failure(self) -> str:
        """Human-readable failure line: metric, value, threshold."""
        u = f" {self.unit}" if self.unit else ""
        val = "not measured" if self.value is None else f"{_num(self.value, self.unit)}{u}"
        val = self.shown or val
        where = f" ({self.detail})" if self.detail else ""
        must = self.expected or f"must be {self.op} {self.limit:g}{u}"
        return f"{self.label}: {val}{where}; {must} ({self.source})"


def _check(
    key: str,
    label: str,
    value: float | None,
    op: str,
    limit: float,
    unit: str,
    source: str,
    detail: str = "",
    optional: bool = False,
) -> Check:
    if value is None:
        return Check(
            key,
            label,
            None,
            op,
            limit,
            unit,
            source,
            checked=not optional,
            passed=optional,
            detail=detail,
        )
    if op == "==":
        ok = value == limit
    else:
        ok = value <= limit + 1e-9 if op == "<=" else value >= limit - 1e-9
    return Check(key, label, value, op, limit, unit, source, passed=ok, detail=detail)


def _off(key: str, label: str, value: float | None, op: str, unit: str, source: str) -> Check:
    return Check(key, label, value, op, 0.0, unit, source, checked=False)


def thresholds(mission: MissionFile) -> dict[str, Any]:
    """The mission's criteria with -1 resolved (keys with units; 0 = not checked where
    CriteriaSpec says so), as written to metrics.json."""
    c = mission.criteria
    f = mission.formation
    clr = mission.avoidance.safety_distance_m if c.min_clearance_m < 0 else c.min_clearance_m
    dist = (
        (f.min_separation_m if f is not None else 0.0) if c.min_distance_m < 0 else c.min_distance_m
    )
    return {
        "separation_error_max_m": c.separation_error_max_m,
        "convergence_time_max_s": c.convergence_time_max_s,
        "velocity_error_max_m_s": c.velocity_error_max_m_s,
        "tracking_rmse_max_m": c.tracking_rmse_max_m,
        "min_clearance_m": clr,
        "min_distance_m": dist,
        "collisions_max": c.collisions_max,
        "real_time_factor_min": c.real_time_factor_min,
    }


def _run_end_check(metrics: dict[str, Any]) -> list[Check]:
    """How the run ended (run.json); none without a record."""
    end = metrics.get("run_end") or {}
    if end.get("normal") is None:
        return []
    reason = end.get("reason") or ("interrupted" if end.get("interrupted") else "?")
    ok = bool(end["normal"])
    return [
        Check("run_end", "how the run ended", 0.0 if ok else 1.0, "==", 0.0, "",
              "run.json reason", passed=ok, shown=str(reason),
              expected=f"expected '{NORMAL_END}'")
    ]  # fmt: skip


def _mission_flown_check(metrics: dict[str, Any]) -> list[Check]:
    """The troop path flown to its end; not checked when the run did not end normally."""
    dur, flown = metrics.get("mission_path_duration_s"), metrics.get("mission_flown_s")
    if dur is None:
        return []
    key, label = "mission_not_flown_s", "troop path not flown (path duration - mission flown)"
    tol = float(metrics.get("mission_not_flown_tolerance_s") or 0.0)
    short = metrics.get("mission_not_flown_s")
    detail = f"{flown:.2f} s flown of a {dur:.2f} s path" if flown is not None else "nobody led"
    if (metrics.get("run_end") or {}).get("normal") is False:
        k = _off(key, label, short, "<=", "s", "the run did not end normally: not checked")
        return [replace(k, detail=detail)]
    return [_check(key, label, short, "<=", tol, "s", "the troop path is flown to its end",
                   detail)]  # fmt: skip


_LOG_KINDS = {
    "loop.csv": "member control logs (loop.csv) reach the member's end",
    "troop.csv": "troop logs (troop.csv) reach the end of the mission phase",
    "vehicle csv": "SITL ground truth (sitl/vehicle<i>.csv) reaches the SITL's end",
}


def _log_checks(metrics: dict[str, Any]) -> list[Check]:
    """Per kind of log: how many files stop before the end of their writer."""
    out = []
    checked = metrics.get("logs_checked") or {}
    cut = metrics.get("logs_cut_short") or []
    for kind, label in _LOG_KINDS.items():
        if not checked.get(kind):
            continue
        bad = [c for c in cut if c["kind"] == kind]
        detail = "; ".join(c["text"] for c in bad[:3])
        if len(bad) > 3:
            detail += f"; and {len(bad) - 3} more (metrics.json logs_cut_short)"
        out.append(
            _check(f"logs_cut_short[{kind}]", f"{label}: files cut short", float(len(bad)),
                   "==", 0.0, "", f"every log reaches its writer's end; {checked[kind]} checked",
                   detail)
        )  # fmt: skip
    return out


def evaluate(metrics: dict[str, Any], mission: MissionFile) -> list[Check]:
    """The checks of ``metrics`` (:func:`fleet.report.metrics.run_metrics`) for ``mission``."""
    c = mission.criteria
    f = mission.formation
    out: list[Check] = _run_end_check(metrics) + _log_checks(metrics)
    out += _mission_flown_check(metrics)
    for name, fol in metrics["followers"].items():
        ex, ey = fol["steady_state_error_x_m"], fol["steady_state_error_y_m"]
        worst = None if ex is None or ey is None else float(max(ex, ey))
        t_ss = fol["steady_state_from_s"]
        out.append(
            _check(
                f"followers.{name}.steady_state_error_m",
                f"steady-state separation error, {name}",
                worst,
                "<=",
                c.separation_error_max_m,
                "m",
                "criteria.separation_error_max_m",
                f"X {ex:.3f} m, Y {ey:.3f} m, from mission time {_s(t_ss)} s"
                if worst is not None
                else f"no sample while following from mission time {_s(t_ss)} s on (it never "
                "stayed in the band, so the steady state starts at the convergence deadline)"
                if fol["samples_used"] and fol["convergence_time_s"] is None
                else "no sample while following",
            )
        )
        out.append(
            _check(
                f"followers.{name}.convergence_time_s",
                f"convergence time, {name}",
                fol["convergence_time_s"],
                "<=",
                c.convergence_time_max_s,
                "s",
                "criteria.convergence_time_max_s",
                ""
                if fol["convergence_time_s"] is not None
                else "never stayed in the band"
                if fol["samples_used"]
                else "no sample while following",
            )
        )
        label = f"velocity error (RMS, horizontal), {name}"
        key = f"followers.{name}.velocity_error_rms_m_s"
        if c.velocity_error_max_m_s > 0:
            out.append(
                _check(
                    key,
                    label,
                    fol["velocity_error_rms_m_s"],
                    "<=",
                    c.velocity_error_max_m_s,
                    "m/s",
                    "criteria.velocity_error_max_m_s",
                )
            )
        else:
            out.append(
                _off(
                    key,
                    label,
                    fol["velocity_error_rms_m_s"],
                    "<=",
                    "m/s",
                    "criteria.velocity_error_max_m_s = 0: not checked",
                )
            )
    label = "leader tracking RMSE (3-D, mission phase)"
    if c.tracking_rmse_max_m > 0:
        out.append(
            _check(
                "leader_tracking_rmse_m",
                label,
                metrics["leader_tracking_rmse_m"],
                "<=",
                c.tracking_rmse_max_m,
                "m",
                "criteria.tracking_rmse_max_m",
            )
        )
    else:
        out.append(
            _off(
                "leader_tracking_rmse_m",
                label,
                metrics["leader_tracking_rmse_m"],
                "<=",
                "m",
                "criteria.tracking_rmse_max_m = 0: not checked",
            )
        )
    lim = thresholds(mission)
    clr = lim["min_clearance_m"]
    clr_src = (
        "[avoidance] safety_distance_m" if c.min_clearance_m < 0 else "criteria.min_clearance_m"
    )
    for name, v in metrics["min_clearance_m"].items():
        who, when = metrics["min_clearance_member"][name], metrics["min_clearance_t_s"][name]
        detail = (
            f"member{who} at mission time {_s(when)} s" if who is not None else "no airborne data"
        )
        out.append(
            _check(
                f"min_clearance_m[{name}]",
                f"minimum clearance from {name}",
                v,
                ">=",
                clr,
                "m",
                clr_src,
                detail,
            )
        )
    if len(metrics["exit_codes"]) > 1 or (f is not None and f.vehicles > 1):
        dmin = lim["min_distance_m"]
        dsrc = "[formation] min_separation_m" if c.min_distance_m < 0 else "criteria.min_distance_m"
        pair, when = metrics["min_distance_members"], metrics["min_distance_t_s"]
        detail = f"members {pair[0]} and {pair[1]} at mission time {_s(when)} s" if pair else ""
        out.append(
            _check(
                "min_distance_m",
                "minimum inter-vehicle distance (airborne)",
                metrics["min_distance_m"],
                ">=",
                dmin,
                "m",
                dsrc,
                detail,
            )
        )
    coll = metrics["collisions"]
    first = metrics["collision_events"][0] if metrics["collision_events"] else None
    detail = (
        ""
        if first is None
        else f"first: {first.get('text', '')} at sim time {_s(first.get('t_s'))} s"
    )
    if coll is None:
        detail = "no SITL events.jsonl"
    out.append(
        _check(
            "collisions",
            "contacts reported by the SITL",
            None if coll is None else float(coll),
            "<=",
            float(c.collisions_max),
            "",
            "criteria.collisions_max",
            detail,
            optional=True,
        )
    )
    rtf = metrics["real_time_factor"]
    if c.real_time_factor_min > 0:
        out.append(
            _check(
                "real_time_factor",
                "real-time factor (sim / wall time)",
                rtf,
                ">=",
                c.real_time_factor_min,
                "",
                "criteria.real_time_factor_min",
                "" if rtf is not None else "no run.json",
                optional=True,
            )
        )
    else:
        out.append(
            _off(
                "real_time_factor",
                "real-time factor (sim / wall time)",
                rtf,
                ">=",
                "",
                "criteria.real_time_factor_min = 0: not checked",
            )
        )
    for name, code in metrics["exit_codes"].items():
        reason = metrics["exit_reasons"].get(name)
        out.append(
            _check(
                f"exit_codes.{name}",
                f"exit code, {name}",
                None if code is None else float(code),
                "==",
                0.0,
                "",
                "every member exits with 0",
                (reason or "")
                if code is not None
                else f"no exit code ({reason or 'no summary.json'})",
            )
        )
    if f is not None:
        out.append(
            _check(
                "members_found",
                "members with logs",
                float(metrics["members_found"]),
                ">=",
                float(f.vehicles),
                "",
                "[formation] vehicles",
                "missing: " + ", ".join(metrics["members_missing"])
                if metrics["members_missing"]
                else "",
            )
        )
    if (metrics.get("run_end") or {}).get("normal") is False:
        out = [_after_abnormal_end(k) for k in out]
    return out


_ALWAYS_CHECKED = ("run_end", "logs_cut_short", "exit_codes.", "members_found")
"""Check keys that stay checked when not measured, also after an abnormal end."""


def _after_abnormal_end(k: Check) -> Check:
    """An unmeasured flight metric of a run that did not end normally: not checked."""
    if k.value is not None or not k.checked or k.key.startswith(_ALWAYS_CHECKED):
        return k
    return replace(k, checked=False, passed=True,
                   detail="not measured: the run did not end normally")  # fmt: skip


def _num(x: float, unit: str) -> str:
    """A value for a message: 3 decimals with a unit, as an integer-like count without."""
    return f"{x:.3f}" if unit else f"{x:g}"


def _s(x: object) -> str:
    return "?" if x is None else f"{x:.2f}" if isinstance(x, float) else str(x)


def summarize(checks: list[Check]) -> tuple[bool, list[str], list[dict[str, Any]]]:
    """(passed, failure lines, checks as dicts for metrics.json)."""
    failures = [k.failure() for k in checks if k.checked and not k.passed]
    return not failures, failures, [asdict(k) for k in checks]
