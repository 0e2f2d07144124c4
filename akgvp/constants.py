"""Protocol constants shared by every stage (paper Sec. II, IV-A; public HOZ/L-sTDE code)."""

from __future__ import annotations

#: Action order of the environment and of every navigator's logits (Done = index 5).
ACTIONS: tuple[str, ...] = ("MoveAhead", "RotateLeft", "RotateRight", "LookDown", "LookUp", "Done")
MOVE_ACTIONS: tuple[str, ...] = ACTIONS[:5]
MOVE_AHEAD: int = 0
DONE: int = 5
N_ACTIONS: int = 6

#: The paper's 22 goal categories (Sec. IV-A), in this fixed order everywhere.
CATEGORIES: tuple[str, ...] = (
    "AlarmClock", "Book", "Bowl", "CellPhone", "Chair", "CoffeeMachine", "DeskLamp",
    "FloorLamp", "Fridge", "GarbageCan", "Kettle", "Laptop", "LightSwitch", "Microwave",
    "Pan", "Plate", "Pot", "RemoteControl", "Sink", "StoveBurner", "Television", "Toaster",
)
CATEGORY_INDEX: dict[str, int] = {c: i for i, c in enumerate(CATEGORIES)}

#: Categories held out from training in the zero-shot experiment (Table II).
ZERO_SHOT_HELD_OUT: tuple[str, ...] = ("Bowl", "DeskLamp", "Laptop", "LightSwitch", "Plate", "StoveBurner")
#: The 16 categories the zero-shot family trains and selects checkpoints on.
ZERO_SHOT_SEEN: tuple[str, ...] = tuple(c for c in CATEGORIES if c not in ZERO_SHOT_HELD_OUT)

#: Room types and their iTHOR FloorPlan number offsets (FloorPlan1-30 are kitchens, ...).
ROOM_TYPES: tuple[str, ...] = ("kitchen", "living_room", "bedroom", "bathroom")
ROOM_OFFSET: dict[str, int] = {"kitchen": 0, "living_room": 200, "bedroom": 300, "bathroom": 400}

#: Agent pose discretisation (public offline data): 8 headings of 45 deg, horizons 0 and 30
#: (positive horizon = camera pitched down, as in AI2-THOR).
ROTATIONS: tuple[int, ...] = (0, 45, 90, 135, 180, 225, 270, 315)
HORIZONS: tuple[int, ...] = (0, 30)
VIEWS_PER_POSITION: int = len(ROTATIONS) * len(HORIZONS)

#: Success is Done while a target instance is visible within this distance (metres).
VISIBILITY_DISTANCE: float = 1.5


def scene_name(room_type: str, number: int) -> str:
    """iTHOR name of the ``number``-th (1..30) scene of ``room_type``: ``("bedroom", 3) -> "FloorPlan303"``."""
    if room_type not in ROOM_OFFSET:
        raise ValueError(f"room type must be one of {ROOM_TYPES}, got {room_type!r}")
    if not 1 <= number <= 30:
        raise ValueError(f"scene number must be in 1..30, got {number}")
    return f"FloorPlan{ROOM_OFFSET[room_type] + number}"


def is_ithor_name(name: str) -> bool:
    """``name`` is ``FloorPlanN`` with N one of iTHOR's 1-30, 201-230, 301-330, 401-430."""
    import re

    if not re.fullmatch(r"FloorPlan\d+", name):
        return False
    n = int(name.removeprefix("FloorPlan"))
    return any(ROOM_OFFSET[rt] < n <= ROOM_OFFSET[rt] + 30 for rt in ROOM_TYPES)


def room_type_of(name: str) -> str:
    """Room type of an iTHOR scene name: ``"FloorPlan215" -> "living_room"``."""
    n = int(name.removeprefix("FloorPlan"))
    for room_type in reversed(ROOM_TYPES):
        if n > ROOM_OFFSET[room_type]:
            return room_type
    raise ValueError(f"not an iTHOR FloorPlan name: {name!r}")


def scene_number(name: str) -> int:
    """Number 1..30 of a scene within its room type: ``"FloorPlan215" -> 15``."""
    return int(name.removeprefix("FloorPlan")) - ROOM_OFFSET[room_type_of(name)]
