"""Materials of the synthetic world: a colour, a surface pattern and whether it glows.

Goal categories each get their own colour *and* pattern (a screen, rings, slots, ribs, ...) so
that an image encoder can tell them apart; furniture gets room-like wood, fabric and tile looks.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Material:
    """Base colour (RGB 0-255), pattern name (see ``render.PATTERNS``) and self-lit flag."""

    rgb: tuple[int, int, int]
    pattern: str = "plain"
    emissive: bool = False


MATERIALS: dict[str, Material] = {
    # furniture
    "counter_top": Material((214, 206, 190), "speckle"),
    "cabinet": Material((236, 232, 222), "cabinet"),
    "upper_cabinet": Material((226, 222, 212), "cabinet"),
    "stove_body": Material((58, 58, 62), "oven"),
    "hood": Material((170, 172, 176), "plain"),
    "table_wood": Material((150, 100, 60), "wood"),
    "dark_wood": Material((96, 64, 42), "wood"),
    "light_wood": Material((196, 158, 112), "wood"),
    "drawers": Material((170, 120, 80), "drawers"),
    "sofa": Material((62, 92, 150), "fabric"),
    "sofa_red": Material((150, 56, 52), "fabric"),
    "cushion": Material((220, 200, 150), "fabric"),
    "rug": Material((160, 60, 60), "rug"),
    "bookshelf": Material((120, 82, 50), "shelf"),
    "bed_frame": Material((110, 74, 48), "wood"),
    "blanket": Material((84, 130, 110), "blanket"),
    "pillow": Material((245, 245, 240), "plain"),
    "toilet": Material((246, 246, 246), "plain"),
    "bathtub": Material((240, 242, 246), "tub"),
    "vanity": Material((210, 214, 220), "cabinet"),
    "mirror": Material((180, 205, 225), "mirror"),
    "towel": Material((230, 120, 140), "ribs"),
    "plant_pot": Material((170, 90, 50), "plain"),
    "plant": Material((60, 140, 60), "speckle"),
    "metal": Material((160, 162, 168), "plain"),
    # goal categories: distinct colour + pattern each
    "AlarmClock": Material((210, 40, 40), "clock"),
    "Book": Material((30, 60, 160), "book"),
    "Bowl": Material((235, 170, 40), "ring"),
    "CellPhone": Material((20, 20, 24), "phone"),
    "Chair": Material((176, 112, 50), "slats"),
    "Armchair": Material((40, 140, 140), "fabric"),
    "CoffeeMachine": Material((30, 30, 34), "coffee"),
    "DeskLamp": Material((250, 230, 150), "plain", emissive=True),
    "LampBase": Material((60, 60, 70), "plain"),
    "FloorLamp": Material((255, 240, 190), "plain", emissive=True),
    "Fridge": Material((226, 230, 236), "fridge"),
    "GarbageCan": Material((70, 130, 80), "ribs"),
    "Kettle": Material((220, 90, 30), "ribs"),
    "Laptop": Material((185, 188, 196), "plain"),
    "LaptopScreen": Material((40, 40, 48), "screen"),
    "LightSwitch": Material((248, 248, 240), "switch"),
    "Microwave": Material((44, 44, 50), "microwave"),
    "Pan": Material((40, 40, 44), "ring"),
    "Plate": Material((250, 250, 250), "rim"),
    "Pot": Material((175, 180, 190), "pot"),
    "RemoteControl": Material((50, 50, 56), "buttons"),
    "Sink": Material((170, 178, 186), "basin"),
    "Faucet": Material((215, 218, 225), "plain"),
    "StoveBurner": Material((24, 24, 24), "burner"),
    "Television": Material((16, 16, 18), "tv"),
    "Toaster": Material((200, 40, 60), "slots"),
}

#: Wall colour, floor pattern and floor colours of each room type.
ROOM_STYLE: dict[str, dict] = {
    "kitchen": {"wall": (232, 226, 204), "floor": "tiles", "floor_rgb": ((210, 210, 204), (150, 150, 146))},
    "living_room": {"wall": (206, 216, 196), "floor": "planks", "floor_rgb": ((168, 120, 80), (140, 96, 62))},
    "bedroom": {"wall": (214, 200, 222), "floor": "planks", "floor_rgb": ((190, 150, 110), (160, 122, 86))},
    "bathroom": {"wall": (200, 222, 232), "floor": "small_tiles", "floor_rgb": ((238, 240, 242), (120, 150, 180))},
}


def palette() -> dict[str, list[int]]:
    """Material name -> RGB list, stored with the geometry for the top-down map."""
    return {name: list(m.rgb) for name, m in MATERIALS.items()}
