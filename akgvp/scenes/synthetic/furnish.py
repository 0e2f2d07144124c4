"""Furnishing of the four room types: room-type priors plus layout regularities.

Priors (presence odds per category) follow the target counts of the public test episodes
(DESIGN.md): e.g. kitchens always have stove burners, a sink, a fridge; bedrooms usually a
cell phone, an alarm clock, a laptop. Regularities make zones of co-occurring objects: the stove
sits inside a counter run with counters on both sides and pans/pots on its burners, the fridge
ends the run, kettle/toaster/coffee machine/microwave stand on the counters; the TV faces the
sofa across a coffee table with the remote on it; lamp and alarm clock stand on the nightstand
by the bed; the light switch is beside the door; the bathroom sink is in a vanity under a mirror.
"""

from __future__ import annotations

import numpy as np

from .layout import Frame, RoomBuilder, Surface
from .objects import on_surface, put

PRIORS: dict[str, dict[str, float]] = {
    "kitchen": {"CoffeeMachine": 0.8, "Pan": 0.7, "Pot": 0.6, "Plate": 0.65, "Bowl": 0.65,
                "Microwave": 0.7, "Toaster": 0.5, "Kettle": 0.35, "Chair": 0.3, "CellPhone": 0.15,
                "GarbageCan": 0.9},
    "living_room": {"FloorLamp": 0.8, "Chair": 0.85, "Laptop": 0.6, "RemoteControl": 0.8,
                    "GarbageCan": 0.65, "DeskLamp": 0.25, "CellPhone": 0.15},
    "bedroom": {"CellPhone": 0.8, "AlarmClock": 0.8, "GarbageCan": 0.75, "Laptop": 0.75,
                "Book": 0.75, "Chair": 0.55, "DeskLamp": 0.35},
    "bathroom": {"GarbageCan": 0.85},
}


def furnish(room_type: str, rng: np.random.Generator, scale: float) -> RoomBuilder:
    """A furnished room of ``room_type`` drawn from ``rng``."""
    b = RoomBuilder(room_type, rng, scale)
    door(b)
    {"kitchen": kitchen, "living_room": living_room, "bedroom": bedroom, "bathroom": bathroom}[room_type](b)
    window(b)
    return b


def _p(b: RoomBuilder, cat: str) -> bool:
    return bool(b.rng.random() < PRIORS[b.room_type].get(cat, 0.0))


def _walls_by_length(b: RoomBuilder) -> list[int]:
    return sorted(range(len(b.walls)), key=lambda w: -b.wall_length(w))


def door(b: RoomBuilder) -> None:
    """A door (0.9 m) on a random wall, a keep-out in front of it and the light switch beside it."""
    cands = [w for w in range(len(b.walls)) if b.wall_length(w) >= 1.4]
    w = cands[b.rng.integers(len(cands))]
    f, length = b.wall_frame(w), b.wall_length(w)
    a0 = float(b.rng.uniform(0.15, length - 1.05))
    b.openings.append({"wall": int(w), "kind": "door", "u": [a0, a0 + 0.9], "y": [0.0, 2.05]})
    b.claim(f.rect(a0 - 0.1, a0 + 1.0, 0.0, 0.9), w, (a0 - 0.15, a0 + 1.05))
    a = a0 + 1.05 if a0 + 1.2 < length else a0 - 0.15
    o = b.new_object("LightSwitch")
    b.box(f.rect(a - 0.04, a + 0.04, 0.0, 0.015), 1.2, 1.32, "LightSwitch", o, False, f.front)
    b.wall_used.setdefault(w, []).append((a - 0.1, a + 0.1))


def window(b: RoomBuilder) -> None:
    """A window on a wall stretch with nothing tall in front of it (not in every room)."""
    if b.rng.random() > {"bathroom": 0.35}.get(b.room_type, 0.75):
        return
    y0 = 1.4 if b.room_type == "bathroom" else 0.95
    tall = [fp for fp, top in zip(_footprints(b), _tops(b), strict=True) if top > y0 - 0.05]
    for w in _walls_by_length(b)[:4]:
        f, length = b.wall_frame(w), b.wall_length(w)
        width = min(1.3, length - 0.5)
        if width < 0.7:
            continue
        a0 = float(b.rng.uniform(0.25, length - width - 0.25)) if length - width > 0.5 else 0.25
        zone = f.rect(a0, a0 + width, 0.0, 0.5)
        busy = any(zone[0] < q[2] and q[0] < zone[2] and zone[1] < q[3] and q[1] < zone[3] for q in tall)
        clash = any(op["wall"] == w and a0 < op["u"][1] + 0.2 and op["u"][0] - 0.2 < a0 + width for op in b.openings)
        if not busy and not clash:
            b.openings.append({"wall": int(w), "kind": "window", "u": [a0, a0 + width], "y": [y0, 2.05]})
            return


def _footprints(b: RoomBuilder) -> list[np.ndarray]:
    out = [np.array([x[0], x[2], x[3], x[5]]) for x in b.boxes]
    return out + [np.array([c[0] - c[2], c[1] - c[2], c[0] + c[2], c[1] + c[2]]) for c in b.cyls]


def _tops(b: RoomBuilder) -> list[float]:
    return [x[4] for x in b.boxes] + [c[4] for c in b.cyls]


# ---------------------------------------------------------------- kitchen
def _counter(b: RoomBuilder, f: Frame, a0: float, w: float, kind: str = "counter") -> Surface:
    """One 0.6 m deep base module at ``[a0, a0 + w]`` along ``f``; returns its top."""
    body = b.box(f.rect(a0, a0 + w, 0.0, 0.6), 0.0, 0.86, "stove_body" if kind == "stove" else "cabinet", front=f.front)
    top = b.box(f.rect(a0, a0 + w, 0.0, 0.63), 0.86, 0.9, "stove_body" if kind == "stove" else "counter_top")
    b.add_furniture("Stove" if kind == "stove" else "Counter", [body, top])
    return Surface(f.rect(a0, a0 + w, 0.05, 0.6), 0.9, kind, facing=f.n.copy())


def _run(b: RoomBuilder, f: Frame, a0: float, modules: list[str], upper: bool) -> list[Surface]:
    """A counter run of 0.6 m modules (``counter`` | ``stove`` | ``sink``) from ``a0`` on."""
    tops, a = [], a0
    for kind in modules:
        s = _counter(b, f, a, 0.6, kind)
        if kind == "stove":
            for da, db in ((0.16, 0.18), (0.44, 0.18), (0.16, 0.44), (0.44, 0.44)):
                put(b, "StoveBurner", f.point(a + da, db), 0.9, f.n)
                b.burners.append(f.point(a + da, db))
            hood = b.box(f.rect(a, a + 0.6, 0.0, 0.5), 1.7, 2.0, "hood", blocks=False)
            b.add_furniture("Hood", [hood])
        elif kind == "sink":
            put(b, "Sink", f.point(a + 0.3, 0.33), 0.9, f.n)
        elif upper:
            cab = b.box(f.rect(a, a + 0.6, 0.0, 0.35), 1.45, 2.1, "upper_cabinet", blocks=False, front=f.front)
            b.add_furniture("Cabinet", [cab])
        s.kind = kind
        tops.append(s)
        a += 0.6
    b.claim(f.rect(a0, a, 0.0, 0.63), f.wall, (a0, a))
    return tops


def kitchen(b: RoomBuilder) -> None:
    rng = b.rng
    tops: list[Surface] = []
    for n_mod in (5, 4, 3):
        slot = b.wall_slot(0.8 + 0.6 * n_mod, 0.72, walls=_walls_by_length(b)[:3], at="end", front_clear=0.7)
        if slot is not None:
            break
    if slot is None:
        raise ValueError("no wall long enough for the counter run")
    f, a0 = slot
    fridge_first = bool(rng.integers(2))
    fa = a0 if fridge_first else a0 + 0.6 * n_mod
    ra = a0 + 0.8 if fridge_first else a0
    o = b.new_object("Fridge")
    b.box(f.rect(fa + 0.02, fa + 0.78, 0.0, 0.72), 0.0, 1.85, "Fridge", o, True, f.front)
    b.claim(f.rect(fa, fa + 0.8, 0.0, 0.72), f.wall, (fa, fa + 0.8))
    stove = int(rng.integers(1, n_mod - 1))
    modules = ["counter"] * n_mod
    modules[stove] = "stove"
    second = b.wall_slot(0.6 * 3, 0.63, at="end", front_clear=0.7) if rng.random() < 0.65 else None
    if second is None:
        modules[rng.choice([i for i in range(n_mod) if abs(i - stove) > 1] or [n_mod - 1])] = "sink"
    if modules.count("sink") == 0 and second is None:
        modules[-1 if stove != n_mod - 1 else 0] = "sink"
    tops += _run(b, f, ra, modules, upper=rng.random() < 0.75)
    if second is not None:
        f2, a2 = second
        mods = ["counter", "sink", "counter"] if "sink" not in modules else ["counter"] * 3
        tops += _run(b, f2, a2, mods, upper=rng.random() < 0.5)
    _kitchen_items(b, tops, f, fa)


def _kitchen_items(b: RoomBuilder, tops: list[Surface], f: Frame, fridge_a: float) -> None:
    burner_xz = b.burners
    stove_top = next(s for s in tops if s.kind == "stove")
    free_burners = list(b.rng.permutation(len(burner_xz)))
    for cat in ("Pan", "Pot", "Kettle"):
        if _p(b, cat) and free_burners and (cat != "Kettle" or b.rng.random() < 0.5):
            put(b, cat, burner_xz[free_burners.pop()], 0.915, stove_top.facing)
    counters = [s for s in tops if s.kind == "counter"]
    order = list(b.rng.permutation(len(counters)))
    for cat in ("CoffeeMachine", "Microwave", "Toaster", "Kettle", "Bowl", "Plate", "CellPhone"):
        if cat in b.objects and cat == "Kettle":
            continue
        if _p(b, cat):
            on_surface(b, cat, [counters[i] for i in order])
            order = order[1:] + order[:1]
    if _p(b, "GarbageCan"):
        _floor_item(b, "GarbageCan", 0.42, variant="large", near=f.point(fridge_a + 0.4, 0.4))
    if _p(b, "Chair"):
        _table_set(b, n_chairs=int(b.rng.integers(1, 3)), items=("Plate", "Bowl"))


def _floor_item(b: RoomBuilder, cat: str, size: float, variant: str = "", near: np.ndarray | None = None) -> int | None:
    """Put a floor-standing ``cat`` against a wall (nearest to ``near`` among a few free slots)."""
    slots = [s for s in (b.wall_slot(size, size, front_clear=0.3) for _ in range(6)) if s is not None]
    if not slots:
        return None
    if near is not None:
        slots.sort(key=lambda s: float(np.hypot(*(s[0].point(s[1] + size / 2, size / 2) - near))))
    f, a0 = slots[0]
    o = put(b, cat, f.point(a0 + size / 2, size / 2), 0.0, f.n, variant=variant)
    b.claim(f.rect(a0, a0 + size, 0.0, size), f.wall, (a0, a0 + size))
    return o


def _table(b: RoomBuilder, r: np.ndarray, h: float, mat: str, label: str) -> Surface:
    """A table top ``r`` at height ``h`` on four legs (sight passes under it, the agent does not)."""
    prims = [b.box(r, h - 0.04, h, mat)]
    for x in (r[0], r[2] - 0.05):
        for z in (r[1], r[3] - 0.05):
            prims.append(b.box(np.array([x, z, x + 0.05, z + 0.05]), 0.0, h - 0.04, mat))
    b.add_furniture(label, prims)
    b.claim(r)
    return Surface(r + np.array([0.03, 0.03, -0.03, -0.03]), h, "table")


def _table_set(b: RoomBuilder, n_chairs: int, items: tuple[str, ...] = ()) -> None:
    """A free-standing table with chairs along its long sides, facing it."""
    w, d = (1.2, 0.8) if b.rng.random() < 0.5 else (0.8, 1.2)
    r = b.free_spot(w, d, margin=0.75)
    if r is None:
        return
    top = _table(b, r, 0.76, "table_wood", "Table")
    cx, cz = (r[0] + r[2]) / 2, (r[1] + r[3]) / 2
    sides = [(np.array([0.0, -1.0]), np.array([cx, r[3] + 0.3])), (np.array([0.0, 1.0]), np.array([cx, r[1] - 0.3]))]
    if w < d:
        sides = [(np.array([-1.0, 0.0]), np.array([r[2] + 0.3, cz])), (np.array([1.0, 0.0]), np.array([r[0] - 0.3, cz]))]
    for n, c in sides[:n_chairs]:
        put(b, "Chair", c, 0.0, n)
        b.claim(np.array([c[0] - 0.25, c[1] - 0.25, c[0] + 0.25, c[1] + 0.25]))
    for cat in items:
        if b.rng.random() < 0.5:
            on_surface(b, cat, [top])


# ---------------------------------------------------------------- living room
def living_room(b: RoomBuilder) -> None:
    rng = b.rng
    slot = b.wall_slot(2.0, 0.9, walls=_walls_by_length(b)[:4], front_clear=1.3)
    if slot is None:
        raise ValueError("no wall for the sofa")
    f, a0 = slot
    mat = "sofa" if rng.random() < 0.6 else "sofa_red"
    prims = [b.box(f.rect(a0, a0 + 2.0, 0.0, 0.9), 0.0, 0.42, mat, front=f.front),
             b.box(f.rect(a0, a0 + 2.0, 0.0, 0.22), 0.42, 0.88, mat)]
    for s0, s1 in ((0.0, 0.18), (1.82, 2.0)):
        prims.append(b.box(f.rect(a0 + s0, a0 + s1, 0.22, 0.9), 0.42, 0.62, mat))
    for s0 in (0.35, 1.2):
        prims.append(b.box(f.rect(a0 + s0, a0 + s0 + 0.45, 0.22, 0.34), 0.42, 0.8, "cushion"))
    b.add_furniture("Sofa", prims)
    b.claim(f.rect(a0, a0 + 2.0, 0.0, 0.9), f.wall, (a0, a0 + 2.0))
    seat = Surface(f.rect(a0 + 0.25, a0 + 1.75, 0.4, 0.85), 0.42, "seat", facing=f.n.copy())
    rug = b.box(f.rect(a0 - 0.1, a0 + 2.1, 1.05, 2.55), 0.0, 0.01, "rug", blocks=False)
    b.add_furniture("Rug", [rug])
    ct = _table(b, f.rect(a0 + 0.45, a0 + 1.55, 1.35, 1.9), 0.42, "light_wood", "CoffeeTable")
    _tv_facing(b, f, a0 + 1.0)
    if _p(b, "RemoteControl"):
        on_surface(b, "RemoteControl", [ct, seat] if rng.random() < 0.65 else [seat, ct], n=f.n)
    if _p(b, "Laptop"):
        on_surface(b, "Laptop", [ct], n=-f.n) or _desk_set(b, chair=False)
    if _p(b, "CellPhone"):
        on_surface(b, "CellPhone", [seat, ct], n=f.n)
    if _p(b, "FloorLamp"):
        for a in (a0 - 0.35, a0 + 2.35):
            c = f.point(a, 0.35)
            r = np.array([c[0] - 0.22, c[1] - 0.22, c[0] + 0.22, c[1] + 0.22])
            if b.fits(r, 0.02):
                put(b, "FloorLamp", c, 0.0, f.n)
                b.claim(r)
                break
    if _p(b, "Chair"):
        for a, n in ((a0 - 0.65, f.t), (a0 + 2.65, -f.t))[: int(rng.integers(1, 3))]:
            c = f.point(a, 1.62)
            r = np.array([c[0] - 0.42, c[1] - 0.42, c[0] + 0.42, c[1] + 0.42])
            if b.fits(r, 0.05):
                put(b, "Chair", c, 0.0, n, variant="arm")
                b.claim(r)
        if "Chair" not in b.objects:
            _wall_armchair(b)
    if _p(b, "DeskLamp"):
        _side_table(b, f, a0, "DeskLamp")
    if rng.random() < 0.5:
        _bookshelf(b)
    if _p(b, "GarbageCan"):
        _floor_item(b, "GarbageCan", 0.34)
    if rng.random() < 0.35:
        _table_set(b, n_chairs=2)
    if rng.random() < 0.5:
        _plant(b)


def _tv_facing(b: RoomBuilder, sofa: Frame, a_mid: float) -> None:
    """TV stand and Television on the wall opposite the sofa, facing it (else any wall)."""
    mid = sofa.point(a_mid, 0.45)
    opposite = [w for w in range(len(b.walls)) if np.allclose(b.normals[w], -sofa.n)]
    opposite.sort(key=lambda w: _dist_to_wall(b, w, mid))
    for w in opposite + [w for w in range(len(b.walls)) if w not in opposite]:
        f, length = b.wall_frame(w), b.wall_length(w)
        if length < 1.5:
            continue
        proj = float(np.dot(mid - f.o, f.t))
        for a0 in (np.clip(proj - 0.7, 0.0, length - 1.4), 0.0, length - 1.4):
            r = f.rect(a0, a0 + 1.4, 0.0, 0.45)
            if b.fits(r, 0.02) and b._wall_free(w, a0, a0 + 1.4):
                stand = b.box(r, 0.0, 0.5, "drawers", front=f.front)
                b.add_furniture("TVStand", [stand])
                b.claim(r, w, (a0, a0 + 1.4))
                put(b, "Television", f.point(a0 + 0.7, 0.2), 0.5, f.n)
                return


def _dist_to_wall(b: RoomBuilder, w: int, p: np.ndarray) -> float:
    x0, z0, x1, z1 = b.walls[w]
    q = np.clip(p, [x0, z0], [x1, z1])
    return float(np.hypot(*(p - q)))


def _side_table(b: RoomBuilder, f: Frame, a0: float, cat: str) -> None:
    for a in (a0 - 0.55, a0 + 2.05):
        r = f.rect(a, a + 0.5, 0.0, 0.5)
        if b.fits(r, 0.02):
            s = _table(b, r, 0.55, "dark_wood", "SideTable")
            s.facing = f.n.copy()
            on_surface(b, cat, [s])
            return


def _bookshelf(b: RoomBuilder) -> None:
    slot = b.wall_slot(1.0, 0.35)
    if slot:
        f, a0 = slot
        shelf = b.box(f.rect(a0, a0 + 1.0, 0.0, 0.35), 0.0, 1.8, "bookshelf", front=f.front)
        b.add_furniture("Bookshelf", [shelf])
        b.claim(f.rect(a0, a0 + 1.0, 0.0, 0.35), f.wall, (a0, a0 + 1.0))


def _plant(b: RoomBuilder) -> None:
    slot = b.wall_slot(0.4, 0.4, at="end", front_clear=0.2)
    if slot:
        f, a0 = slot
        c = f.point(a0 + 0.2, 0.2)
        p = [b.cyl(c[0], c[1], 0.16, 0.0, 0.35, "plant_pot"), b.cyl(c[0], c[1], 0.2, 0.35, 1.0, "plant")]
        b.add_furniture("Plant", p)
        b.claim(f.rect(a0, a0 + 0.4, 0.0, 0.4), f.wall, (a0, a0 + 0.4))


def _desk_set(b: RoomBuilder, chair: bool = True) -> Surface | None:
    """A desk against a wall, optionally with a chair in front of it facing it."""
    slot = b.wall_slot(1.1, 0.6, front_clear=0.75)
    if slot is None:
        return None
    f, a0 = slot
    top = _table(b, f.rect(a0, a0 + 1.1, 0.0, 0.6), 0.75, "light_wood", "Desk")
    top.facing = f.n.copy()
    b.wall_used.setdefault(f.wall, []).append((a0, a0 + 1.1))
    if chair:
        c = f.point(a0 + 0.55, 0.78)
        put(b, "Chair", c, 0.0, -f.n)
        b.claim(np.array([c[0] - 0.25, c[1] - 0.25, c[0] + 0.25, c[1] + 0.25]))
    return top


# ---------------------------------------------------------------- bedroom
def bedroom(b: RoomBuilder) -> None:
    rng = b.rng
    for n_stands in (2, 1, 0):
        slot = b.wall_slot(1.5 + 0.5 * n_stands, 2.05, walls=_walls_by_length(b)[:4], front_clear=0.5)
        if slot is not None:
            break
    if slot is None:
        raise ValueError("no wall for the bed")
    f, a0 = slot
    left = 0.5 if n_stands else 0.0
    ba = a0 + left
    prims = [b.box(f.rect(ba, ba + 1.5, 0.0, 2.0), 0.0, 0.3, "bed_frame"),
             b.box(f.rect(ba + 0.03, ba + 1.47, 0.05, 1.97), 0.3, 0.55, "blanket"),
             b.box(f.rect(ba, ba + 1.5, 0.0, 0.08), 0.0, 1.05, "bed_frame")]
    for p0 in (0.1, 0.8):
        prims.append(b.box(f.rect(ba + p0, ba + p0 + 0.6, 0.1, 0.45), 0.55, 0.66, "pillow"))
    b.add_furniture("Bed", prims)
    b.claim(f.rect(a0, a0 + 1.5 + 0.5 * n_stands, 0.0, 2.0), f.wall, (a0, a0 + 1.5 + 0.5 * n_stands))
    bed = Surface(f.rect(ba + 0.15, ba + 1.35, 0.6, 1.8), 0.55, "bed", facing=-f.n)
    stands = []
    for k, sa in enumerate((a0, ba + 1.55)[:n_stands]):
        r = f.rect(sa, sa + 0.45, 0.0, 0.42)
        s = b.box(r, 0.0, 0.55, "drawers", front=f.front)
        b.add_furniture("Nightstand", [s])
        stands.append(Surface(r + np.array([0.03, 0.03, -0.03, -0.03]), 0.55, f"nightstand{k}", facing=f.n.copy()))
    rng.shuffle(stands)
    desk = _desk_set(b, chair=_p(b, "Chair")) if rng.random() < 0.75 else None
    tables = [s for s in (desk,) if s is not None]
    if _p(b, "AlarmClock"):
        on_surface(b, "AlarmClock", stands + tables)
    if _p(b, "DeskLamp"):
        on_surface(b, "DeskLamp", stands + tables)
    if _p(b, "Laptop"):
        on_surface(b, "Laptop", tables + [bed])
    if _p(b, "Book"):
        on_surface(b, "Book", [[bed] + stands, stands + tables][int(rng.integers(2))])
    if _p(b, "CellPhone"):
        on_surface(b, "CellPhone", [[bed] + stands, stands + [bed], tables + [bed]][int(rng.integers(3))])
    if _p(b, "GarbageCan"):
        near = None if desk is None else (desk.rect[:2] + desk.rect[2:]) / 2
        _floor_item(b, "GarbageCan", 0.34, near=near)
    if rng.random() < 0.6:
        slot = b.wall_slot(1.0, 0.5)
        if slot:
            f2, d0 = slot
            r = f2.rect(d0, d0 + 1.0, 0.0, 0.5)
            dr = b.box(r, 0.0, 0.9, "drawers", front=f2.front)
            b.add_furniture("Dresser", [dr])
            b.claim(r, f2.wall, (d0, d0 + 1.0))
    if "Chair" not in b.objects and rng.random() < 0.3:
        _wall_armchair(b)


def _wall_armchair(b: RoomBuilder) -> None:
    slot = b.wall_slot(0.85, 0.85, front_clear=0.4)
    if slot:
        f, c0 = slot
        put(b, "Chair", f.point(c0 + 0.42, 0.45), 0.0, f.n, variant="arm")
        b.claim(f.rect(c0, c0 + 0.85, 0.0, 0.85), f.wall, (c0, c0 + 0.85))


# ---------------------------------------------------------------- bathroom
def bathroom(b: RoomBuilder) -> None:
    rng = b.rng
    double = rng.random() < 0.3
    slot = b.wall_slot(1.5, 0.55, front_clear=0.5) if double else None
    if slot is None:
        double, slot = False, b.wall_slot(0.9, 0.55, front_clear=0.5)
    if slot is None:
        raise ValueError("no wall for the vanity")
    f, a0 = slot
    w = 1.5 if double else 0.9
    r = f.rect(a0, a0 + w, 0.0, 0.55)
    prims = [b.box(r, 0.0, 0.82, "vanity", front=f.front), b.box(f.rect(a0, a0 + w, 0.0, 0.57), 0.82, 0.86, "counter_top"),
             b.box(f.rect(a0 + 0.05, a0 + w - 0.05, 0.0, 0.02), 1.1, 1.9, "mirror", blocks=False)]
    b.add_furniture("Vanity", prims)
    b.claim(r, f.wall, (a0, a0 + w))
    for sa in ((0.37, 1.13) if double else (0.45,)):
        put(b, "Sink", f.point(a0 + sa, 0.3), 0.86, f.n, variant="small")
    top = Surface(f.rect(a0 + 0.02, a0 + 0.2, 0.08, 0.5) if not double else f.rect(a0 + 0.6, a0 + 0.9, 0.08, 0.5),
                  0.86, "vanity", facing=f.n.copy())
    slot = b.wall_slot(0.5, 0.72, front_clear=0.35)
    tank = None
    if slot:
        g, t0 = slot
        tp = [b.box(g.rect(t0 + 0.05, t0 + 0.45, 0.2, 0.72), 0.0, 0.42, "toilet"),
              b.box(g.rect(t0, t0 + 0.5, 0.0, 0.2), 0.0, 0.8, "toilet")]
        b.add_furniture("Toilet", tp)
        b.claim(g.rect(t0, t0 + 0.5, 0.0, 0.72), g.wall, (t0, t0 + 0.5))
        tank = Surface(g.rect(t0 + 0.05, t0 + 0.45, 0.02, 0.18), 0.8, "tank", facing=g.n.copy())
    if rng.random() < 0.6:
        slot = b.wall_slot(1.5, 0.75, at="end", front_clear=0.3)
        if slot:
            h, u0 = slot
            tub = [b.box(h.rect(u0, u0 + 1.5, 0.0, 0.75), 0.0, 0.55, "bathtub", front=h.front)]
            b.add_furniture("Bathtub", tub)
            b.claim(h.rect(u0, u0 + 1.5, 0.0, 0.75), h.wall, (u0, u0 + 1.5))
    if _p(b, "GarbageCan"):
        _floor_item(b, "GarbageCan", 0.32, near=f.point(a0 + w + 0.2, 0.2))
    extra = ["CellPhone", "Book"][int(rng.integers(2))]
    places = [top] if extra == "CellPhone" or tank is None else [tank, top]
    if on_surface(b, extra, places) is None:
        on_surface(b, "CellPhone" if extra == "Book" else "Book", [top] + ([tank] if tank else []))
    slot = b.wall_slot(0.6, 0.06, front_clear=0.3)
    if slot:
        k, q0 = slot
        towel = b.box(k.rect(q0, q0 + 0.6, 0.0, 0.06), 0.9, 1.5, "towel", blocks=False, front=k.front)
        b.add_furniture("Towel", [towel])
