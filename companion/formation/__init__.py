"""Formation math (pure): slot shapes, slot assignment, the obstacle detour, the follower
reference (``follower``), the inter-vehicle separation term (``separation``) and the
leader-loss rule (``leader_loss``); import those three from their modules.

No I/O, no clocks: numpy/scipy only. Mission frame is NED in metres (``pos_ned_m``); the
plan view used by the obstacle detour is (north, east) in metres (``*_ne_m``).
"""

from companion.formation.assignment import SlotAssignment, assign_slots
from companion.formation.detour import (
    DEFAULT_SAFETY_DISTANCE_M,
    DetourCircle,
    RectangleObstacle,
    detour_circle,
    detour_path_ne_m,
    detour_point_ne_m,
    path_clearance_m,
    validate_mission,
)
from companion.formation.shapes import (
    DEFAULT_SPACING_M,
    SHAPES,
    formation_extent_m,
    slot_offsets_m,
    slot_positions_ned_m,
)

__all__ = [
    "DEFAULT_SAFETY_DISTANCE_M",
    "DEFAULT_SPACING_M",
    "SHAPES",
    "DetourCircle",
    "RectangleObstacle",
    "SlotAssignment",
    "assign_slots",
    "detour_circle",
    "detour_path_ne_m",
    "detour_point_ne_m",
    "formation_extent_m",
    "path_clearance_m",
    "slot_offsets_m",
    "slot_positions_ned_m",
    "validate_mission",
]
