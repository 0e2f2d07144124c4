"""Shapes of the 22 goal categories, built from boxes and vertical cylinders.

Each maker puts one instance centred at ``c`` (xz) resting at height ``y`` and facing the unit
axis direction ``n`` (the side with the screen, the door, the seat front...). Footprints
``SIZES[cat] = (width along the facing's perpendicular, depth along n, height)`` are what the
furnishers reserve on a surface.
"""

from __future__ import annotations

import numpy as np

from .layout import RoomBuilder, facing_code

SIZES: dict[str, tuple[float, float, float]] = {
    "AlarmClock": (0.16, 0.09, 0.11), "Book": (0.2, 0.27, 0.04), "Bowl": (0.18, 0.18, 0.07),
    "CellPhone": (0.08, 0.15, 0.012), "CoffeeMachine": (0.26, 0.3, 0.36), "DeskLamp": (0.2, 0.2, 0.45),
    "Kettle": (0.18, 0.24, 0.25), "Laptop": (0.34, 0.25, 0.25), "Microwave": (0.5, 0.36, 0.3),
    "Pan": (0.28, 0.5, 0.05), "Plate": (0.24, 0.24, 0.02), "Pot": (0.32, 0.24, 0.18),
    "RemoteControl": (0.05, 0.17, 0.025), "Toaster": (0.26, 0.18, 0.18), "Television": (1.0, 0.16, 0.66),
    "GarbageCan": (0.32, 0.32, 0.4), "FloorLamp": (0.4, 0.4, 1.7), "Chair": (0.46, 0.46, 0.95),
}


def _frame(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = np.asarray(n, dtype=np.float64)
    return np.array([n[1], -n[0]]), n


def lrect(c: np.ndarray, n: np.ndarray, a0: float, a1: float, b0: float, b1: float) -> np.ndarray:
    """World rect of the local rect ``[a0, a1] x [b0, b1]`` around ``c`` (b along ``n``)."""
    t, n = _frame(n)
    pts = np.array([c + a * t + b * n for a in (a0, a1) for b in (b0, b1)])
    return np.array([pts[:, 0].min(), pts[:, 1].min(), pts[:, 0].max(), pts[:, 1].max()])


def _pt(c: np.ndarray, n: np.ndarray, a: float, b: float) -> np.ndarray:
    t, n = _frame(n)
    return c + a * t + b * n


def put(b: RoomBuilder, cat: str, c: np.ndarray, y: float, n: np.ndarray, blocks: bool | None = None,
        variant: str = "") -> int:
    """Add one ``cat`` instance; returns its object index."""
    o = b.new_object(cat)
    fc = facing_code(n)
    small = blocks if blocks is not None else False
    maker = _MAKERS[cat]
    maker(b, o, np.asarray(c, dtype=np.float64), y, np.asarray(n, dtype=np.float64), fc, small, variant)
    return o


def _simple_box(mat: str, w: float, d: float, h: float, front: bool = True):
    def make(b, o, c, y, n, fc, blocks, variant):
        b.box(lrect(c, n, -w / 2, w / 2, -d / 2, d / 2), y, y + h, mat, o, blocks, fc if front else -1)
    return make


def _alarm(b, o, c, y, n, fc, blocks, variant):
    b.box(lrect(c, n, -0.08, 0.08, -0.045, 0.045), y, y + 0.11, "AlarmClock", o, blocks, fc)
    for a in (-0.05, 0.05):
        p = _pt(c, n, a, 0.0)
        b.cyl(p[0], p[1], 0.025, y + 0.11, y + 0.14, "Faucet", o, blocks)


def _lamp(b, o, c, y, n, fc, blocks, variant):
    b.cyl(c[0], c[1], 0.07, y, y + 0.03, "LampBase", o, blocks)
    b.cyl(c[0], c[1], 0.012, y + 0.03, y + 0.3, "LampBase", o, blocks)
    b.cyl(c[0], c[1], 0.1, y + 0.28, y + 0.45, "DeskLamp", o, blocks)


def _floor_lamp(b, o, c, y, n, fc, blocks, variant):
    b.cyl(c[0], c[1], 0.16, y, y + 0.04, "LampBase", o, True)
    b.cyl(c[0], c[1], 0.022, y + 0.04, y + 1.4, "LampBase", o, True)
    b.cyl(c[0], c[1], 0.2, y + 1.35, y + 1.7, "FloorLamp", o, False)


def _kettle(b, o, c, y, n, fc, blocks, variant):
    b.cyl(c[0], c[1], 0.085, y, y + 0.2, "Kettle", o, blocks)
    b.box(lrect(c, n, -0.015, 0.015, -0.06, 0.06), y + 0.2, y + 0.25, "LampBase", o, blocks)
    b.box(lrect(c, n, -0.015, 0.015, 0.08, 0.12), y + 0.1, y + 0.16, "Kettle", o, blocks)


def _laptop(b, o, c, y, n, fc, blocks, variant):
    b.box(lrect(c, n, -0.17, 0.17, -0.12, 0.12), y, y + 0.02, "Laptop", o, blocks, -1)
    b.box(lrect(c, n, -0.17, 0.17, -0.125, -0.11), y + 0.02, y + 0.25, "LaptopScreen", o, blocks, fc)


def _pan(b, o, c, y, n, fc, blocks, variant):
    b.cyl(c[0], c[1], 0.13, y, y + 0.045, "Pan", o, blocks)
    b.box(lrect(c, n, -0.015, 0.015, 0.12, 0.32), y + 0.03, y + 0.045, "LampBase", o, blocks)


def _pot(b, o, c, y, n, fc, blocks, variant):
    b.cyl(c[0], c[1], 0.12, y, y + 0.17, "Pot", o, blocks)
    for a0, a1 in ((0.11, 0.16), (-0.16, -0.11)):
        b.box(lrect(c, n, a0, a1, -0.02, 0.02), y + 0.13, y + 0.15, "LampBase", o, blocks)


def _disc(mat: str, r: float, h: float):
    def make(b, o, c, y, n, fc, blocks, variant):
        b.cyl(c[0], c[1], r, y, y + h, mat, o, blocks)
    return make


def _garbage(b, o, c, y, n, fc, blocks, variant):
    r, h = (0.19, 0.55) if variant == "large" else (0.15, 0.38)
    b.cyl(c[0], c[1], r, y, y + h, "GarbageCan", o, True)
    b.cyl(c[0], c[1], r + 0.01, y + h, y + h + 0.02, "LampBase", o, True)


def _tv(b, o, c, y, n, fc, blocks, variant):
    b.box(lrect(c, n, -0.5, 0.5, -0.03, 0.03), y + 0.06, y + 0.66, "Television", o, False, fc)
    b.box(lrect(c, n, -0.04, 0.04, -0.03, 0.03), y, y + 0.06, "LampBase", o, False)
    b.box(lrect(c, n, -0.18, 0.18, -0.08, 0.08), y, y + 0.015, "LampBase", o, False)


def _chair(b, o, c, y, n, fc, blocks, variant):
    if variant == "arm":
        b.box(lrect(c, n, -0.4, 0.4, -0.4, 0.4), y, y + 0.42, "Armchair", o, True, fc)
        b.box(lrect(c, n, -0.4, 0.4, -0.4, -0.22), y + 0.42, y + 0.88, "Armchair", o, True, -1)
        for a0, a1 in ((-0.4, -0.3), (0.3, 0.4)):
            b.box(lrect(c, n, a0, a1, -0.22, 0.4), y + 0.42, y + 0.62, "Armchair", o, True, -1)
        return
    b.box(lrect(c, n, -0.23, 0.23, -0.23, 0.23), y + 0.42, y + 0.47, "Chair", o, True, -1)
    b.box(lrect(c, n, -0.23, 0.23, -0.23, -0.19), y + 0.47, y + 0.95, "Chair", o, True, fc)
    for a in (-0.21, 0.19):
        for bb in (-0.21, 0.19):
            b.box(lrect(c, n, a, a + 0.04, bb, bb + 0.04), y, y + 0.42, "dark_wood", o, True, -1)


def _sink(b, o, c, y, n, fc, blocks, variant):
    w, d = (0.5, 0.38) if variant != "small" else (0.42, 0.32)
    b.box(lrect(c, n, -w / 2, w / 2, -d / 2, d / 2), y, y + 0.02, "Sink", o, False, -1)
    f = _pt(c, n, 0.0, -d / 2 - 0.05)
    b.cyl(f[0], f[1], 0.02, y, y + 0.28, "Faucet", o, False)
    b.box(lrect(f, n, -0.015, 0.015, 0.0, 0.14), y + 0.25, y + 0.28, "Faucet", o, False)


def _burner(b, o, c, y, n, fc, blocks, variant):
    b.cyl(c[0], c[1], 0.09, y, y + 0.015, "StoveBurner", o, False)


_MAKERS = {
    "AlarmClock": _alarm, "Book": _simple_box("Book", 0.2, 0.27, 0.04, front=False),
    "Bowl": _disc("Bowl", 0.09, 0.07), "CellPhone": _simple_box("CellPhone", 0.075, 0.15, 0.012, False),
    "Chair": _chair, "CoffeeMachine": _simple_box("CoffeeMachine", 0.26, 0.3, 0.36),
    "DeskLamp": _lamp, "FloorLamp": _floor_lamp, "GarbageCan": _garbage, "Kettle": _kettle,
    "Laptop": _laptop, "Microwave": _simple_box("Microwave", 0.5, 0.36, 0.3), "Pan": _pan,
    "Plate": _disc("Plate", 0.12, 0.018), "Pot": _pot,
    "RemoteControl": _simple_box("RemoteControl", 0.05, 0.17, 0.025, False), "Sink": _sink,
    "StoveBurner": _burner, "Television": _tv, "Toaster": _simple_box("Toaster", 0.26, 0.18, 0.18),
}


def on_surface(b: RoomBuilder, cat: str, surfaces: list, n: np.ndarray | None = None) -> int | None:
    """Put ``cat`` on the first of ``surfaces`` with room for it (facing ``n`` or the surface's own)."""
    w, d, _ = SIZES[cat]
    for s in surfaces:
        facing = n if n is not None else s.facing
        ww, dd = (w, d) if abs(facing[1]) > 0.5 else (d, w)
        c = b.surface_spot(s, ww, dd)
        if c is not None:
            return put(b, cat, c, s.y, facing)
    return None
