"""KnownPeers (companion/formation/known_peers.py) and the frame path of TroopMember:
the vectorised memory of the peers gives bit for bit what the per-peer loops over a
``{member: last view}`` dict gave (the reference implementations below are those
loops), and ``step_frame`` gives what ``step`` gives."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from companion.formation.known_peers import (
    ACC_ESTIMATE_LIMIT_M_S2,
    ACC_ESTIMATE_MAX_GAP_S,
    KnownPeers,
)
from companion.formation.leader_loss import elect_leader, first_fresh_member
from companion.formation.member import MemberOutput, Mode, OwnState, PeerView, TroopMember
from companion.formation.peer_frame import PeerFrame
from companion.formation.plan import TroopPlan, troop_plan
from companion.formation.separation import (
    SeparationCorrection,
    SeparationParams,
    separation_correction,
    separation_correction_rows,
)
from companion.mission import load_mission
from tests.conftest import ROOT

N = 12
OWN = 3
TIMEOUT_S = 1.0
SEP = SeparationParams(min_separation_m=10.0, margin_m=3.0)


def _views(rng: np.random.Generator, t_s: float, spread_m: float) -> dict[int, PeerView]:
    """A random subset of the peers (random order), some stale, some inside the reach."""
    members = [k for k in rng.permutation(N + 2).tolist() if rng.random() < 0.7]
    out = {}
    for k in members:  # ids N, N + 1 and OWN are not peers: ignored
        out[k] = PeerView(
            member=k,
            pos_ned_m=rng.uniform(-spread_m, spread_m, 3),
            vel_ned_m_s=rng.uniform(-3.0, 3.0, 3),
            age_s=float(rng.choice([0.0, rng.uniform(0.0, 0.3), rng.uniform(0.5, 2.0)])),
            mission_t_s=t_s,
        )
    return out


class _Reference:
    """The per-peer loops of TroopMember before KnownPeers (a dict of last views)."""

    def __init__(self) -> None:
        self.last_seen: dict[int, PeerView] = {}
        self.acc: dict[int, tuple[float, np.ndarray, np.ndarray]] = {}

    def ingest(self, t_s: float, peers: dict[int, PeerView]) -> None:
        peers = {k: v for k, v in peers.items() if k != OWN and 0 <= k < N}
        self.last_seen.update(peers)
        for k, v in peers.items():
            self._estimate_acc(k, t_s - v.age_s, v.vel_ned_m_s)

    def _estimate_acc(self, member: int, stamp_s: float, vel: np.ndarray) -> None:
        prev = self.acc.get(member)
        v = np.array(vel, dtype=float)
        if prev is None:
            self.acc[member] = (stamp_s, v, np.zeros(3))
            return
        dt = stamp_s - prev[0]
        if dt <= 1e-6:
            return
        a = (v - prev[1]) / dt if dt <= ACC_ESTIMATE_MAX_GAP_S else np.zeros(3)
        norm = float(np.linalg.norm(a))
        if norm > ACC_ESTIMATE_LIMIT_M_S2:
            a *= ACC_ESTIMATE_LIMIT_M_S2 / norm
        self.acc[member] = (stamp_s, v, a)

    def separation(self, own_pos: np.ndarray, own_vel: np.ndarray) -> SeparationCorrection:
        pos, vel = [], []
        for v in self.last_seen.values():
            if v.age_s < TIMEOUT_S:
                pos.append(v.pos_ned_m + v.vel_ned_m_s * v.age_s)
                vel.append(v.vel_ned_m_s)
            else:
                pos.append(v.pos_ned_m)
                vel.append(np.zeros(3))
        return separation_correction(own_pos, pos, SEP, own_vel, vel)

    def nearest(self, p: np.ndarray) -> int | None:
        if not self.last_seen:
            return None
        near = min(self.last_seen.values(), key=lambda v: float(np.linalg.norm(v.pos_ned_m - p)))
        return near.member


def _same(a: SeparationCorrection, b: SeparationCorrection) -> bool:
    return (
        a.active == b.active
        and a.dpos_ned_m.tobytes() == b.dpos_ned_m.tobytes()
        and a.dvel_ned_m_s.tobytes() == b.dvel_ned_m_s.tobytes()
        and a.dacc_ned_m_s2.tobytes() == b.dacc_ned_m_s2.tobytes()
    )


@pytest.mark.parametrize("seed", range(6))
def test_known_peers_match_the_per_peer_loops_bit_for_bit(seed: int) -> None:
    rng = np.random.default_rng(seed)
    known, ref = KnownPeers(N, OWN, TIMEOUT_S), _Reference()
    active = 0
    for k in range(300):
        t = 0.02 * k
        views = _views(rng, t, spread_m=25.0)
        known.ingest_views(t, views)
        ref.ingest(t, views)
        assert known.order == list(ref.last_seen)  # first heard first
        own_pos, own_vel = rng.uniform(-25.0, 25.0, 3), rng.uniform(-2.0, 2.0, 3)
        pos, vel = known.extrapolated()
        got = separation_correction_rows(own_pos, pos, SEP, own_vel, vel)
        want = ref.separation(own_pos, own_vel)
        assert _same(got, want), k
        active += got.active
        assert known.nearest(own_pos) == ref.nearest(own_pos)
        for m in range(N + 1):
            want_acc = ref.acc[m][2] if m in ref.acc else np.zeros(3)
            assert known.acc_of(m).tobytes() == want_acc.tobytes(), (k, m)
    assert active > 30  # the separation law did run


def test_acceleration_estimate_bound_and_gap_bit_for_bit() -> None:
    """Large velocity steps (bounded by norm), gaps over the limit (zero) and repeated
    views of one sample (no update), against the per-peer reference."""
    rng = np.random.default_rng(7)
    known, ref = KnownPeers(N, OWN, TIMEOUT_S), _Reference()
    stamps = np.zeros(N)
    vels = rng.uniform(-5.0, 5.0, (N, 3))
    clipped = 0
    for k in range(400):
        t = 0.02 * k
        for m in range(N):
            if rng.random() < 0.25:  # a new sample: big or small velocity change, odd gaps
                stamps[m] = t - float(rng.choice([0.0, 0.01, 0.02]))
                vels[m] = vels[m] + rng.normal(0.0, float(rng.choice([0.01, 0.5, 3.0])), 3)
        views = {m: PeerView(m, np.zeros(3), vels[m].copy(), float(t - stamps[m]))
                 for m in range(N) if rng.random() < 0.9}  # fmt: skip
        known.ingest_views(t, views)
        ref.ingest(t, views)
        for m in range(N):
            want = ref.acc[m][2] if m in ref.acc else np.zeros(3)
            assert known.acc_of(m).tobytes() == want.tobytes(), (k, m)
            clipped += bool(np.isclose(np.linalg.norm(want), ACC_ESTIMATE_LIMIT_M_S2))
    assert clipped > 50


def test_nearest_breaks_exact_ties_in_first_heard_order() -> None:
    known = KnownPeers(N, OWN, TIMEOUT_S)
    pts = {5: [0.0, 10.0, 0.0], 2: [0.0, -10.0, 0.0], 7: [10.0, 0.0, 0.0], 1: [3.0, 4.0, 20.0]}
    known.ingest_views(0.0, {m: PeerView(m, np.array(p), np.zeros(3), 0.0) for m, p in pts.items()})
    assert known.nearest(np.zeros(3)) == 5  # 5, 2 and 7 are all 10 m away: first heard
    assert known.nearest(np.array([0.0, -9.0, 0.0])) == 2
    assert KnownPeers(N, OWN, TIMEOUT_S).nearest(np.zeros(3)) is None


@pytest.mark.parametrize("seed", range(20))
def test_first_fresh_member_is_elect_leader(seed: int) -> None:
    rng = np.random.default_rng(seed)
    order = rng.permutation(N).tolist()
    rest = [m for m in order if rng.random() < 0.8]
    own = int(rng.choice(rest)) if rest and rng.random() < 0.8 else N + 5
    ages = {m: float(rng.uniform(0.0, 2.0)) for m in rest if rng.random() < 0.7}
    fresh = {m: a for m, a in ages.items() if a < TIMEOUT_S}
    want = elect_leader(rest, own, fresh, TIMEOUT_S)
    assert first_fresh_member(rest, own, lambda m: m in fresh) == want


# --- the frame path of TroopMember ----------------------------------------------------


@pytest.fixture(scope="module")
def plan() -> TroopPlan:
    return troop_plan(load_mission(Path(ROOT) / "configs" / "missions" / "paper_free.toml"))


def _out(o: MemberOutput) -> tuple[object, ...]:
    r = o.reference
    return (r.pos_ned_m.tobytes(), r.vel_ned_m_s.tobytes(), r.acc_ned_m_s2.tobytes(), r.yaw_rad,
            o.mode, o.leader, o.mission_t_s, o.finished, o.land_now, o.separation_active,
            o.approaching, o.notes)  # fmt: skip


@pytest.mark.parametrize("own", [0, 1, 2])
def test_step_frame_gives_what_step_gives(plan: TroopPlan, own: int) -> None:
    """A frame kept from tick to tick (rows replaced only when a sample changes, peers
    coming and going, the leader going silent) and the same views as a dict."""
    rng = np.random.default_rng(own)
    by_frame, by_dict = TroopMember(plan, own), TroopMember(plan, own)
    frame = PeerFrame()
    stamps: dict[int, float] = {}
    modes = set()
    for k in range(1500):
        t = 10.0 + 0.02 * k
        for m in (0, 1, 2, 9):  # 9 is outside the troop: ignored
            if m == own or (m == 0 and t > 30.0) or rng.random() > 0.25:
                continue  # the leader's companion stops at 30 s
            stamps[m] = t - 0.01
            p = np.array([2.0 * (t - 10.0) - 10.0 * min(m, 1), 10.0 * (m % 2) - 5.0, -10.0])
            frame.put(m, PeerView(m, p + rng.normal(0.0, 0.5, 3), np.array([2.0, 0.0, 0.0]),
                                  0.01, slot=m, mode=int(Mode.LEAD if m == 0 else Mode.FOLLOW),
                                  shape_code=5, mission_t_s=max(0.0, t - 12.0)))  # fmt: skip
        shown = [m for m in stamps if rng.random() < 0.95]  # now and then a peer is absent
        frame.set_present(shown)
        for m in shown:
            frame.age_s[m] = t - stamps[m]
        own_state = OwnState(np.array([2.0 * (t - 10.0), 3.0 * own, -10.0]), np.zeros(3))
        a = by_frame.step_frame(t, own_state, frame)
        b = by_dict.step(t, own_state, dict(frame.mapping()))
        assert _out(a) == _out(b), k
        modes.add(a.mode)
    assert Mode.FOLLOW in modes or own == 0
    assert by_frame.mode is by_dict.mode
