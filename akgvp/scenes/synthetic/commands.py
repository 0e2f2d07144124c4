"""``akgvp scenes build | show | verify``: the synthetic world's sub-commands."""

from __future__ import annotations

import io
import os
import time
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from ...constants import CATEGORIES, ROTATIONS, VIEWS_PER_POSITION
from ...errors import InputError
from ...fields import Positive, Seed, arg
from ...io import atomic_write_bytes, expect_path
from ...paths import world_paths
from ...profiles import get_profile
from ..contract import Scene, load_scene
from ..topdown import font, render_topdown
from .build import build_world


def register(sub) -> None:
    p = sub.add_parser("build", help="build the embedded synthetic world (resumable)")
    p.add_argument("--profile", default="demo", help="tiny | demo | paper-size")
    p.add_argument("--data-root", default=None, help="data root (default $AKGVP_DATA or ./data)")
    p.add_argument("--seed", type=arg(Seed), default=0, help="world seed")
    p.add_argument("--scenes", nargs="+", default=None, metavar="NAME", help="only these scenes")
    p.add_argument("--workers", type=arg(Positive), default=None, help="processes (default 2 for demo/paper-size, 1 for tiny)")
    p.add_argument("--force", action="store_true", help="rebuild scenes that are already current")
    p.set_defaults(func=cmd_build)

    p = sub.add_parser("show", help="write a sheet of first-person views beside the top-down map")
    p.add_argument("name", help="scene name, e.g. FloorPlan1")
    p.add_argument("--profile", default="demo")
    p.add_argument("--data-root", default=None)
    p.add_argument("--world", default="synthetic", help="world folder (synthetic | thor | savn)")
    p.add_argument("--out", required=True, help="output PNG")
    p.set_defaults(func=cmd_show)

    p = sub.add_parser("verify", help="load every scene of a profile with full checksums")
    p.add_argument("--profile", default="demo")
    p.add_argument("--data-root", default=None)
    p.add_argument("--world", default="synthetic")
    p.add_argument("--scenes", nargs="+", default=None, help="only these scenes (default: the profile's), e.g. imported ones")
    p.set_defaults(func=cmd_verify)


def _check_names(names: list[str] | None, profile) -> None:
    allowed = set(profile.all_scenes())
    for n in names or []:
        if n not in allowed:
            raise InputError(None, "--scenes", f"scene names of profile {profile.name} ({sorted(allowed)[:3]}...)", n)


def cmd_build(args) -> int:
    profile = get_profile(args.profile)
    _check_names(args.scenes, profile)
    workers = args.workers or (1 if profile.name == "tiny" else min(2, os.cpu_count() or 1))
    t0 = time.perf_counter()
    res = build_world(profile.name, args.data_root, args.seed, args.scenes, workers=workers, force=args.force)
    built = sum(r[1] == "built" for r in res)
    states = sum(r[2] for r in res)
    where = world_paths("synthetic", profile.name, args.data_root).scenes
    print(f"{len(res)} scenes ({built} built, {len(res) - built} current) with {states} states "
          f"in {time.perf_counter() - t0:.1f} s -> {where}")
    return 0


def _load(args) -> Scene:
    path = world_paths(args.world, get_profile(args.profile).name, args.data_root).scene(args.name)
    expect_path(path, "scene", "dir", "a scene folder (run `akgvp scenes build`)")
    return load_scene(path)


def _pick_positions(scene: Scene) -> list[int]:
    """The position seeing the most categories at horizon 0, and the best one far from it."""
    vis = scene.category_visible.reshape(scene.n_positions, len(ROTATIONS), 2, len(CATEGORIES))[:, :, 0]
    seen = vis.any(1).sum(1)
    a = int(seen.argmax())
    d = np.hypot(*(np.asarray(scene.positions) - np.asarray(scene.positions)[a]).T)
    far = d >= 0.5 * d.max()
    if d.max() == 0:
        return [a]
    b = int(np.flatnonzero(far)[seen[far].argmax()])
    return [a, b]


def show_sheet(scene: Scene) -> Image.Image:
    """8 headings at horizon 0 from one or two positions (labelled) beside the top-down map."""
    picks = _pick_positions(scene)
    s = scene.frames.shape[1]
    tile = max(s, 160)
    lab = 30
    grid = Image.new("RGB", (4 * tile, len(picks) * 2 * (tile + lab)), (24, 24, 28))
    draw = ImageDraw.Draw(grid)
    f = font(12)
    for k, p in enumerate(picks):
        for r, rot in enumerate(ROTATIONS):
            st = p * VIEWS_PER_POSITION + r * 2
            img = Image.fromarray(np.asarray(scene.frames[st])).resize((tile, tile), Image.NEAREST)
            x, y = (r % 4) * tile, (k * 2 + r // 4) * (tile + lab)
            grid.paste(img, (x, y + lab))
            seen = sorted({scene.objects[o].category for o in scene.visible(st)})
            x_, z_, _, _ = scene.pose(st)
            draw.text((x + 4, y + 2), f"{'AB'[k]} ({x_:.2f}, {z_:.2f}) rot {rot}", fill=(255, 255, 255), font=f)
            draw.text((x + 4, y + 15), ", ".join(seen) or "-", fill=(255, 230, 120), font=font(11))
    m, tf = render_topdown(scene)
    mp = Image.fromarray(m)
    md = ImageDraw.Draw(mp)
    for k, p in enumerate(picks):
        c, r = tf.to_pixel(np.asarray(scene.positions)[p])[0]
        md.ellipse((c - 9, r - 9, c + 9, r + 9), fill=(220, 40, 40), outline=(255, 255, 255))
        md.text((c, r), "AB"[k], fill=(255, 255, 255), font=font(13), anchor="mm")
    scale = grid.height / mp.height
    mp = mp.resize((max(1, int(mp.width * scale)), grid.height), Image.BILINEAR)
    sheet = Image.new("RGB", (grid.width + mp.width + 8, grid.height + 28), (24, 24, 28))
    sheet.paste(grid, (0, 28))
    sheet.paste(mp, (grid.width + 8, 28))
    ImageDraw.Draw(sheet).text((6, 6), f"{scene.name} ({scene.room_type}, {scene.source}): {scene.n_positions} positions, "
                               f"{scene.n_states} states, {len(scene.objects)} objects", fill=(255, 255, 255), font=font(16))
    return sheet


def cmd_show(args) -> int:
    expect_path(args.out, "--out", "out-file", "a PNG file to write")
    scene = _load(args)
    buf = io.BytesIO()
    show_sheet(scene).save(buf, format="PNG", optimize=True)
    atomic_write_bytes(args.out, buf.getvalue())
    print(f"wrote {args.out}")
    return 0


def cmd_verify(args) -> int:
    profile = get_profile(args.profile)
    base = world_paths(args.world, profile.name, args.data_root).scenes
    names = list(args.scenes or profile.all_scenes())
    bad = 0
    for name in names:
        path = Path(base) / name
        try:
            sc = load_scene(path, verify=True)
        except InputError as e:
            bad += 1
            print(f"FAIL {name}: {e}")
            continue
        cats = int((np.asarray(sc.distances) >= 0).any(0).sum())
        print(f"ok   {name}: {sc.n_positions} positions, {sc.n_states} states, {len(sc.objects)} objects, {cats} reachable categories")
    print(f"{len(names) - bad}/{len(names)} scenes verified")
    return 2 if bad else 0
