"""Slot assignment: which member flies to which slot of a new formation (minimum total travel).

Cost choice: **squared** Euclidean distance by default (``cost="squared"``). Minimising the
sum of squared distances (Turpin, Michael & Kumar, "CAPT", 2014) gives straight-line
transfers that do not cross each other when the members move synchronously and start and
goal points are well separated, and it penalises one long transfer more than several
short ones (more even arrival times). ``cost="plain"`` minimises the plain total distance
(total travel [m]) when that is what is wanted.

Deterministic tie-breaking: costs are quantised to 1e-9 of the largest entry, then, among
assignments of equal quantised cost, the one where the most members keep the slot with
their own index (member i -> slot i) wins; remaining ties go to the lowest column index
as :func:`min_cost_assignment` meets them. The result is a function of the inputs only.

The solver is our own (:func:`min_cost_assignment`, shortest augmenting paths with
potentials, O(n^3), numpy-vectorised over columns: about 3 ms for 64 members here), not
scipy's ``linear_sum_assignment``. Importing ``scipy.optimize`` takes 0.45 s and ~20 MB;
done lazily at the first shape change, every member of a large troop paid it at the same
moment on a shared machine, and a lockstep world dropped them all for silence (16
vehicles: every follower lost offboard and aborted). Imported at start-up it would cost
every companion that memory for a rare event. tests/formation/test_assignment.py checks
the solver against scipy on random and tied matrices.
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
    slot_of_member = min_cost_assignment(work)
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


def min_cost_assignment(cost: NDArray[np.float64]) -> list[int]:
    """The column of each row (n,) of a minimum-sum assignment of the square ``cost``
    (n, n) matrix (finite entries): Kuhn-Munkres with row and column potentials, one
    shortest augmenting path per row (Dijkstra over the columns, vectorised). Exact for
    integer-valued costs below 2**53 (``assign_slots``' quantised costs). Ties: the lowest
    column index reached first. Deterministic.
    """
    a = np.asarray(cost, dtype=float)
    n = a.shape[0]
    if a.shape != (n, n):
        raise ValueError(f"cost must be square, got {a.shape}")
    u = np.zeros(n + 1)  # row potentials (1-based; 0 = the virtual row)
    v = np.zeros(n + 1)  # column potentials (column 0 = the virtual column)
    row_of_col = np.zeros(n + 1, dtype=np.int64)  # 0 = free
    way = np.zeros(n + 1, dtype=np.int64)
    for i in range(1, n + 1):
        row_of_col[0] = i
        j0 = 0
        minv = np.full(n + 1, np.inf)
        used = np.zeros(n + 1, dtype=bool)
        while True:
            used[j0] = True
            i0 = row_of_col[j0]
            free = ~used
            free[0] = False
            reduced = a[i0 - 1] - u[i0] - v[1:]
            better = free[1:] & (reduced < minv[1:])
            minv[1:][better] = reduced[better]
            way[1:][better] = j0
            masked = np.where(free, minv, np.inf)
            j1 = int(np.argmin(masked))
            delta = masked[j1]
            u[row_of_col[used]] += delta
            v[used] -= delta
            minv[free] -= delta
            j0 = j1
            if row_of_col[j0] == 0:
                break
        while j0:  # augment along the path
            j1 = int(way[j0])
            row_of_col[j0] = row_of_col[j1]
            j0 = j1
    col_of_row = [0] * n
    for j in range(1, n + 1):
        col_of_row[int(row_of_col[j]) - 1] = j - 1
    return col_of_row
