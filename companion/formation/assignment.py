"""Slot assignment: which member flies to which slot of a new formation (minimum total travel).

Cost choice: **squared** Euclidean distance by default (``cost="squared"``). Minimising the
sum of squared distances (Turpin, Michael & Kumar, "CAPT", 2014) gives straight-line
transfers that do not cross each other when the members move synchronously and start and
goal points are well separated, and it penalises one long transfer more than several
short ones (more even arrival times). ``cost="plain"`` minimises the plain total distance
(total travel [m]) when that is what is wanted.

Deterministic tie-breaking: costs are quantised to 1e-9 of the largest entry, then, among
assignments of equal quantised cost, the one where the most members keep the slot with
their own index (member i -> slot i) wins; remaining ties are resolved by scipy's
deterministic ``linear_sum_assignment``. The result is a function of the inputs only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

Cost = Literal["squared", "plain"]

_REL_QUANTUM = 1e-9


@dataclass(frozen=True)
class SlotAssignment:
    """Result of :func:`assign_slots`.

    ``slot_of_member[i]`` is the slot index for member i; ``member_of_slot[k]`` its
    inverse. ``total_cost`` is the sum over members of the cost [m^2 for 'squared', m for
    'plain'], computed from the unquantised distances. ``total_distance_m`` is the plain
    total travel [m].
    """

    slot_of_member: tuple[int, ...]
    member_of_slot: tuple[int, ...]
    total_cost: float
    total_distance_m: float
    cost: Cost


def _cost_matrix(dist_m: NDArray[np.float64], cost: Cost | str) -> NDArray[np.float64]:
    if cost == "squared":
        return dist_m**2
    if cost == "plain":
        return dist_m
    raise ValueError(f"cost must be 'squared' or 'plain', got {cost!r}")


def assign_slots(
    members_pos_ned_m: ArrayLike,
    slots_pos_ned_m: ArrayLike,
    leader_member: int | None = 0,
    cost: Cost | str = "squared",
) -> SlotAssignment:
    """Assign n members to n slots minimising the total cost of straight transfers.

    ``members_pos_ned_m`` (n, d) and ``slots_pos_ned_m`` (n, d) [m], same d (2 or 3).
    Slot 0 is the leader's slot; with ``leader_member`` = i (default 0) member i keeps
    slot 0 and the others share slots 1..n-1; ``None`` lets any member take slot 0.
    """
    p = np.array(members_pos_ned_m, dtype=float)
    q = np.array(slots_pos_ned_m, dtype=float)
    if p.ndim != 2 or q.ndim != 2 or p.shape != q.shape or p.shape[0] < 1:
        raise ValueError(
            f"members and slots must be (n, d) arrays of equal shape, got {p.shape}, {q.shape}"
        )
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
        raise ValueError("member and slot positions must be finite")
    n = p.shape[0]
    if leader_member is not None and not 0 <= leader_member < n:
        raise ValueError(f"leader_member must be in [0, {n}), got {leader_member}")
    dist = np.linalg.norm(p[:, None, :] - q[None, :, :], axis=2)
    c = _cost_matrix(dist, cost)
    cmax = float(np.max(c))
    quantum = max(cmax * _REL_QUANTUM, 1e-300)
    c_int = np.round(c / quantum)
    # Lexicographic: primary = quantised cost, secondary = number of members off their index.
    off_index = 1.0 - np.eye(n)
    work = c_int * (n + 1) + off_index
    if leader_member is not None:
        # Forbid slot 0 to the others and the other slots to the leader.
        big = float(np.max(work)) * (n + 1) + 1.0
        work[:, 0] = big
        work[leader_member, :] = big
        work[leader_member, 0] = 0.0
    from scipy.optimize import linear_sum_assignment  # only at a shape change: ~20 MB

    rows, cols = linear_sum_assignment(work)
    slot_of_member = [0] * n
    for r, k in zip(rows.tolist(), cols.tolist(), strict=True):
        slot_of_member[r] = k
    member_of_slot = [0] * n
    for i, k in enumerate(slot_of_member):
        member_of_slot[k] = i
    idx = np.arange(n)
    sel = np.array(slot_of_member)
    return SlotAssignment(
        slot_of_member=tuple(slot_of_member),
        member_of_slot=tuple(member_of_slot),
        total_cost=float(np.sum(c[idx, sel])),
        total_distance_m=float(np.sum(dist[idx, sel])),
        cost="squared" if cost == "squared" else "plain",
    )
