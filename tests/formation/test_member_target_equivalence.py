"""The follower's target in floats (TroopMember._follow_target) gives the bits of the
array code it replaced, frozen below (do not optimise it), and the same errors.

Random and hostile cases: both frames, offsets in and out of a shape transition, random
acceleration estimates, leader views with random state, age, yaw and yaw rate, NaN and
infinities, and views that are not float arrays (which take the array code).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest

from companion.control.references import ReferenceSample
from companion.formation.member import Mode, PeerView, TroopMember, _Transition
from companion.formation.plan import TroopPlan, troop_plan
from companion.mission import load_mission
from tests.conftest import ROOT

CASES = 4000
MISSION = ROOT / "configs" / "missions" / "paper_free.toml"


# --- frozen: the code before the float rewrite (member.py, follower.py, shapes.py) ---------


def _frozen_as_vector(x: Any, n: int, name: str) -> np.ndarray:
    a = np.array(x, dtype=float)
    if a.shape != (n,):
        raise ValueError(f"{name}: expected {n} numbers, got shape {np.shape(x)}")
    if not all(map(math.isfinite, a.tolist())):
        raise ValueError(f"{name}: must be finite, got {a.tolist()}")
    a.setflags(write=False)
    return a


def _frozen_rotate(offsets_m: Any, leader_yaw_rad: float, frame: str) -> np.ndarray:
    off = np.array(offsets_m, dtype=float)
    if frame == "mission":
        return off
    if frame != "heading":
        raise ValueError(f"frame must be 'mission' or 'heading', got {frame!r}")
    if not math.isfinite(leader_yaw_rad):
        raise ValueError(f"leader_yaw_rad must be finite, got {leader_yaw_rad!r}")
    c, s = math.cos(leader_yaw_rad), math.sin(leader_yaw_rad)
    out = off.copy()
    out[:, 0] = c * off[:, 0] - s * off[:, 1]
    out[:, 1] = s * off[:, 0] + c * off[:, 1]
    return out


def _frozen_peer_state(pos: Any, vel: Any, acc: Any, yaw: float, yaw_rate: float) -> dict:
    state = {
        "pos": _frozen_as_vector(pos, 3, "pos_ned_m"),
        "vel": _frozen_as_vector(vel, 3, "vel_ned_m_s"),
        "acc": _frozen_as_vector(acc, 3, "acc_ned_m_s2"),
        "yaw": yaw,
        "yaw_rate": yaw_rate,
        "yaw_acc": 0.0,
    }
    for key, name in (("yaw", "yaw_rad"), ("yaw_rate", "yaw_rate_rad_s")):
        if not math.isfinite(state[key]):
            raise ValueError(f"{name}: must be finite, got {state[key]!r}")
    return state


def _frozen_follower_reference(leader: dict, offset_m: Any, frame: str) -> ReferenceSample:
    off = _frozen_as_vector(offset_m, 3, "offset_m")
    r = _frozen_rotate(off[None, :], leader["yaw"], frame)[0]
    pos = leader["pos"] + r
    vel = leader["vel"].copy()
    acc = leader["acc"].copy()
    if frame == "heading":
        w = leader["yaw_rate"]
        dw = leader["yaw_acc"]
        perp = np.array([-r[1], r[0], 0.0])
        vel = vel + w * perp
        acc = acc + dw * perp - w * w * np.array([r[0], r[1], 0.0])
    return ReferenceSample(pos_ned_m=pos, vel_ned_m_s=vel, acc_ned_m_s2=acc, yaw_rad=leader["yaw"])


def _frozen_follow_target(m: TroopMember, t_s: float, leader: PeerView, age_s: float) -> Any:
    frame = m.plan.spec.frame
    yaw = m.plan.yaw_rad
    off, rate, lead_off = m._own_offset(t_s)
    age = age_s
    a = m._known.acc_of(leader.member)
    pos = leader.pos_ned_m + leader.vel_ned_m_s * age + 0.5 * a * age * age
    yaw_l = leader.yaw_rad + leader.yaw_rate_rad_s * age
    state = _frozen_peer_state(pos, leader.vel_ned_m_s + a * age, a, yaw_l,
                               leader.yaw_rate_rad_s)  # fmt: skip
    ref = _frozen_follower_reference(state, off - lead_off, frame)
    dv = _frozen_rotate(rate[None, :], yaw_l, frame)[0]
    return ReferenceSample(ref.pos_ned_m, ref.vel_ned_m_s + dv, ref.acc_ned_m_s2, yaw)


# --- the comparison -------------------------------------------------------------------------


def _plan(frame: str) -> TroopPlan:
    m = load_mission(MISSION)
    assert m.formation is not None
    spec = dataclasses.replace(m.formation, frame=frame)  # type: ignore[arg-type]
    return troop_plan(dataclasses.replace(m, formation=spec))


def _hostile(rng: np.random.Generator, x: float) -> float:
    return float(rng.choice([math.nan, math.inf, -math.inf, 1e308])) if rng.random() < 0.5 else x


def _case(rng: np.random.Generator, plan: TroopPlan) -> tuple[TroopMember, float, PeerView, float]:
    m = TroopMember(plan, int(rng.integers(1, plan.n)))
    m._mode = Mode.FOLLOW
    m._leader = 0
    n = plan.n
    m._member_off = rng.normal(scale=rng.choice([1.0, 20.0]), size=(n, 3))
    t_s = float(rng.uniform(0.0, 100.0))
    if rng.random() < 0.3:  # within a shape change: offsets and rates from min_jerk
        m._transition = _Transition(t_s - float(rng.uniform(0.0, 5.0)),
                                    rng.normal(scale=10.0, size=(n, 3)),
                                    rng.normal(scale=10.0, size=(n, 3)), 4.0)  # fmt: skip
    known = m._known
    r = known._add(0)
    known._acc[r] = rng.normal(scale=rng.choice([0.0, 0.5, 3.0]), size=3)
    pos = rng.normal(scale=50.0, size=3)
    vel = rng.normal(scale=rng.choice([0.0, 1.0, 5.0]), size=3)
    yaw = float(rng.uniform(-4.0, 4.0))
    yaw_rate = float(rng.choice([0.0, rng.normal(scale=0.5)]))
    age = float(rng.choice([0.0, 0.02, rng.uniform(0.0, 3.0)]))
    hostile = rng.random() < 0.15
    if hostile:
        which = int(rng.integers(0, 6))
        if which == 0:
            pos[int(rng.integers(0, 3))] = _hostile(rng, 0.0)
        elif which == 1:
            vel[int(rng.integers(0, 3))] = _hostile(rng, 0.0)
        elif which == 2:
            yaw = _hostile(rng, yaw)
        elif which == 3:
            yaw_rate = _hostile(rng, yaw_rate)
        elif which == 4:
            known._acc[r, int(rng.integers(0, 3))] = _hostile(rng, 0.0)
        else:
            m._member_off[int(rng.integers(0, n)), int(rng.integers(0, 3))] = _hostile(rng, 0.0)
    p_arg: Any = pos
    if rng.random() < 0.05:  # not a float array: the array code
        p_arg = pos.tolist() if rng.random() < 0.5 else pos.astype(np.float32)
    view = PeerView(member=0, pos_ned_m=p_arg, vel_ned_m_s=vel, age_s=age, yaw_rad=yaw,
                    yaw_rate_rad_s=yaw_rate, mode=int(Mode.LEAD), mission_t_s=10.0)  # fmt: skip
    return m, t_s, view, age


def _run(fn: Any, *args: Any) -> Any:
    try:
        ref = fn(*args)
    except (ValueError, TypeError) as exc:
        return ("raised", type(exc).__name__, str(exc))
    bits = []
    for a in (ref.pos_ned_m, ref.vel_ned_m_s, ref.acc_ned_m_s2):
        assert a.dtype == np.float64 and a.shape == (3,) and not a.flags.writeable
        bits.append(a.tobytes())
    return ("ok", *bits, np.float64(ref.yaw_rad).tobytes())


@pytest.mark.parametrize("frame", ["mission", "heading"])
def test_follow_target_is_bitwise_the_original(frame: str) -> None:
    plan = _plan(frame)
    rng = np.random.default_rng(20261215 + len(frame))
    raised = 0
    for _ in range(CASES):
        m, t_s, view, age = _case(rng, plan)
        # same member state for both (the transition may end on the first call)
        m2 = TroopMember(plan, m.member)
        m2.__dict__.update({k: v for k, v in m.__dict__.items()})
        m2._transition = dataclasses.replace(m._transition) if m._transition else None
        new = _run(m._target, t_s, None, view, age)
        old = _run(_frozen_follow_target, m2, t_s, view, age)
        assert new == old, (frame, t_s, view)
        raised += new[0] == "raised"
    assert 0 < raised < CASES // 4  # hostile cases did reach the checks


def test_fast_path_is_taken_for_float_views() -> None:
    """The ordinary case does not fall back to the array code."""
    plan = _plan("heading")
    rng = np.random.default_rng(3)
    for _ in range(50):
        m, t_s, view, age = _case(rng, plan)
        if isinstance(view.pos_ned_m, np.ndarray) and view.pos_ned_m.dtype == np.float64:
            try:
                _frozen_follow_target(m, t_s, view, age)
            except ValueError:
                continue
            big = [view.pos_ned_m, view.vel_ned_m_s, m._member_off, m._known._acc]
            if max(float(np.max(np.abs(a))) for a in big) > 1e300:
                continue  # may overflow the fast path's finite sum: the array code
            assert m._follow_target(t_s, view, age) is not None


# --- the leader's target and the tabulated path --------------------------------------------


def _frozen_lead_target(m: TroopMember, t_s: float) -> ReferenceSample:
    frame = m.plan.spec.frame
    off, rate, _ = m._own_offset(t_s)
    p = m.plan.path.reference.sample(max(m._mission_t, 0.0))
    r = _frozen_rotate(np.vstack([off, rate]), p.yaw_rad, frame)
    return ReferenceSample(p.pos_ned_m + r[0], p.vel_ned_m_s + r[1], p.acc_ned_m_s2, p.yaw_rad)


def _frozen_tabulated_sample(ref: Any, t_s: float) -> ReferenceSample:
    t = ref.t_s
    if t_s <= t[0]:
        i, w = 0, 0.0
    elif t_s >= t[-1]:
        last = len(t) - 1
        return ReferenceSample(ref.pos_ned_m[last], np.zeros(3), np.zeros(3), ref.yaw_rad)
    else:
        i = int(np.searchsorted(t, t_s, side="right")) - 1
        w = (t_s - t[i]) / (t[i + 1] - t[i])
    j = min(i + 1, len(t) - 1)

    def lerp(a: Any) -> Any:
        return (1.0 - w) * a[i] + w * a[j]

    return ReferenceSample(
        lerp(ref.pos_ned_m), lerp(ref.vel_ned_m_s), lerp(ref.acc_ned_m_s2), ref.yaw_rad
    )


def _obstacle_plan(frame: str) -> TroopPlan:
    path = ROOT / "configs" / "missions" / "paper_obstacles.toml"
    m = load_mission(path)
    assert m.formation is not None
    spec = dataclasses.replace(m.formation, frame=frame)  # type: ignore[arg-type]
    return troop_plan(dataclasses.replace(m, formation=spec), path)


def _yawed_plan(frame: str) -> TroopPlan:
    """A plan whose path turns the offsets: a tabulated path at yaw 0.7 rad."""
    plan = _obstacle_plan(frame)
    ref = dataclasses.replace(plan.path.reference, yaw_rad=0.7)  # type: ignore[type-var]
    return dataclasses.replace(plan, path=dataclasses.replace(plan.path, reference=ref))


@pytest.mark.parametrize("frame", ["mission", "heading"])
@pytest.mark.parametrize("mission", ["free", "obstacles", "yawed"])
def test_lead_target_is_bitwise_the_original(frame: str, mission: str) -> None:
    plan = {"free": _plan, "obstacles": _obstacle_plan, "yawed": _yawed_plan}[mission](frame)
    rng = np.random.default_rng(7 + len(frame) + len(mission))
    raised = 0
    for _ in range(1500):
        m, t_s, _, _ = _case(rng, plan)
        m._mode = Mode.LEAD
        m._mission_t = float(rng.choice([-1.0, rng.uniform(0.0, plan.path.duration_s + 5.0)]))
        m2 = TroopMember(plan, m.member)
        m2.__dict__.update(m.__dict__)
        m2._transition = dataclasses.replace(m._transition) if m._transition else None
        new = _run(m._target, t_s, None, None, 0.0)
        old = _run(_frozen_lead_target, m2, t_s)
        assert new == old, (frame, mission, t_s)
        raised += new[0] == "raised"
    assert raised > 0  # the hostile offsets reached the checks


def test_tabulated_sample_is_bitwise_the_original() -> None:
    ref = _obstacle_plan("mission").path.reference
    t = ref.t_s
    rng = np.random.default_rng(5)
    times = [float(x) for x in rng.uniform(-1.0, float(t[-1]) + 1.0, size=3000)]
    times += [float(x) for x in t[:50]] + [float(t[-1]), float(t[0]), 0.0]
    for t_s in times:
        assert _run(ref.sample, t_s) == _run(_frozen_tabulated_sample, ref, t_s), t_s
