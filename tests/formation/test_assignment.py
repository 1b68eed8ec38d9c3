"""Slot assignment: optimal vs brute force, leader kept, deterministic ties."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from companion.formation.assignment import assign_slots
from companion.formation.shapes import slot_positions_ned_m


def _brute_force(p: np.ndarray, q: np.ndarray, leader: int | None, cost: str) -> float:
    n = len(p)
    d = np.linalg.norm(p[:, None] - q[None], axis=2)
    c = d**2 if cost == "squared" else d
    best = np.inf
    for perm in itertools.permutations(range(n)):
        if leader is not None and perm[leader] != 0:
            continue
        best = min(best, float(sum(c[i, perm[i]] for i in range(n))))
    return best


coords = st.floats(-100.0, 100.0, allow_nan=False, allow_infinity=False)


@settings(max_examples=150, deadline=None)
@given(
    data=st.data(),
    n=st.integers(1, 5),
    cost=st.sampled_from(["squared", "plain"]),
    leader=st.sampled_from([0, None, "last"]),
)
def test_optimal_vs_brute_force(data: st.DataObject, n: int, cost: str, leader: object) -> None:
    p = data.draw(arrays(float, (n, 3), elements=coords))
    q = data.draw(arrays(float, (n, 3), elements=coords))
    lead: int | None = n - 1 if leader == "last" else leader  # type: ignore[assignment]
    a = assign_slots(p, q, leader_member=lead, cost=cost)
    assert sorted(a.slot_of_member) == list(range(n))
    for i, k in enumerate(a.slot_of_member):
        assert a.member_of_slot[k] == i
    if lead is not None:
        assert a.slot_of_member[lead] == 0
    best = _brute_force(p, q, lead, cost)
    assert a.total_cost <= best + 1e-6 * max(1.0, best)


def test_leader_kept_even_when_costly() -> None:
    # Member 0 is nearest slot 1 and member 1 nearest slot 0; the leader flag wins.
    members = np.array([[-10.0, 10.0, 0.0], [0.0, 0.0, 0.0]])
    slots = np.array([[0.0, 0.0, 0.0], [-10.0, 10.0, 0.0]])
    kept = assign_slots(members, slots, leader_member=0)
    assert kept.slot_of_member == (0, 1)
    free = assign_slots(members, slots, leader_member=None)
    assert free.slot_of_member == (1, 0)
    assert free.total_cost == pytest.approx(0.0)
    assert kept.total_distance_m == pytest.approx(2 * np.hypot(10, 10))


def test_reconfiguration_line_to_column() -> None:
    line = slot_positions_ned_m("line", 3, 10.0, [0, 0, -10], 0.0, "mission")
    column = slot_positions_ned_m("column", 3, 10.0, [0, 0, -10], 0.0, "mission")
    a = assign_slots(line, column)
    # Squared cost: 1 -> 1 (200 m^2) + 2 -> 2 (500 m^2) ties with the swap (500 + 200):
    # the tie keeps each member on its own index.
    assert a.slot_of_member == (0, 1, 2)
    assert a.total_cost == pytest.approx(700.0)
    # Column slot 1 shifted west, slot 2 east by 1 m: no tie any more, the swap wins.
    shift = np.array([[0.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 1.0, 0.0]])
    b = assign_slots(line, column + shift)
    assert b.slot_of_member == (0, 2, 1)


def test_ties_prefer_own_index_and_are_deterministic() -> None:
    # Four members at the corners of a square, slots at the same corners rotated: the
    # identity and the rotation tie only when members already sit on the slots.
    q = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0]])
    center = np.full((4, 3), 0.5)
    center[:, 2] = 0.0
    # All members at the square's centre: every assignment ties; own index wins.
    a = assign_slots(center, q, leader_member=None)
    assert a.slot_of_member == (0, 1, 2, 3)
    b = assign_slots(center, q, leader_member=None)
    assert a == b
    # Float noise below the quantum does not flip it.
    c = assign_slots(center + 1e-15, q, leader_member=None)
    assert c.slot_of_member == (0, 1, 2, 3)


@pytest.mark.parametrize(
    ("p", "q", "kw", "match"),
    [
        (np.zeros((2, 3)), np.zeros((3, 3)), {}, "equal shape"),
        (np.zeros((2, 3)), np.zeros((2, 3)), {"leader_member": 2}, "leader_member"),
        (np.zeros((2, 3)), np.zeros((2, 3)), {"cost": "cubic"}, "cost"),
        (np.full((2, 3), np.nan), np.zeros((2, 3)), {}, "finite"),
    ],
)
def test_bad_inputs(p: np.ndarray, q: np.ndarray, kw: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        assign_slots(p, q, **kw)  # type: ignore[arg-type]


@pytest.mark.parametrize("kind", ["uniform", "ties", "quantised"])
def test_solver_matches_scipy_on_random_matrices(kind: str) -> None:
    """min_cost_assignment reaches scipy's optimum on random matrices, tied ones too
    (small integers), and on assign_slots' quantised lexicographic costs (exact)."""
    from scipy.optimize import linear_sum_assignment

    from companion.formation.assignment import min_cost_assignment

    rng = np.random.default_rng({"uniform": 1, "ties": 2, "quantised": 3}[kind])
    for _ in range(300):
        n = int(rng.integers(1, 25))
        if kind == "uniform":
            a = rng.random((n, n)) * 100.0
        elif kind == "ties":
            a = rng.integers(0, 4, (n, n)).astype(float)
        else:
            a = np.round(rng.random((n, n)) * 1e9) * (n + 1) + (1.0 - np.eye(n))
        cols = min_cost_assignment(a)
        assert sorted(cols) == list(range(n))
        r, c = linear_sum_assignment(a)
        mine, ref = float(a[np.arange(n), cols].sum()), float(a[r, c].sum())
        if kind == "uniform":
            assert mine == pytest.approx(ref, rel=1e-12)
            assert cols == c.tolist()  # a unique optimum (continuous costs): the same one
        else:
            assert mine == ref  # integer-valued: exact


def test_a_shape_change_does_not_import_scipy() -> None:
    """Assigning slots in flight must not load scipy.optimize (0.45 s, ~20 MB): with many
    members importing it at once, a lockstep world dropped them all for silence."""
    import subprocess
    import sys

    code = (
        "import sys, numpy as np\n"
        "from companion.formation.assignment import assign_slots\n"
        "p = np.random.default_rng(0).random((64, 3)) * 100\n"
        "a = assign_slots(p, p[::-1].copy())\n"
        "assert sorted(a.slot_of_member) == list(range(64))\n"
        "print('scipy' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, check=True)  # fmt: skip
    assert out.stdout.strip() == "False", out.stdout + out.stderr
