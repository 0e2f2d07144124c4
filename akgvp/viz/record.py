"""Write evaluated episodes (:class:`~akgvp.envs.trace.EpisodeTrace`) to a Rerun 0.41 ``.rrd``.

Entity paths, under one root per episode and navigator ``ep0003/akgvp-base``
(see ``docs/viz.md``); timeline ``step`` (0..T, step t = the state the t-th action was chosen in):

================================ ============ ==========================================================
path                             when         what
================================ ============ ==========================================================
``<root>/episode``               static       TextDocument: scene, target, outcome, actions taken, failures
``<root>/map/image``             static       top-down map (PNG)
``<root>/map/zones``             static       RGBA PNG over the map: each cell in its zone's colour
``<root>/map/graph/edges``       static       LineStrips2D between zone nodes, width ~ eq.-3 weight
``<root>/map/graph/nodes``       static       Points2D, zone nodes (labels: ``map/labels/zones``)
``<root>/map/graph/target``      static       Points2D, the target zone Z_T
``<root>/map/objects``           static       Boxes2D, every object
``<root>/map/target``            static       Boxes2D, the target's instances (red, thick)
``<root>/map/start``             static       Points2D, the start (blue circle)
``<root>/map/labels/<group>``    static or    every text of the map, placed so that no two overlap at any
                                 from a step  step (:mod:`akgvp.viz.maplabels`): target, start, zones,
                                              objects; failures and end from their step
``<root>/map/graph/current``     per step     Points2D, black ring on the current zone Z_C
``<root>/map/graph/subgoal``     per step     Points2D, magenta ring on the sub-goal Z_S (top-left corner,
                                              noted in ``map/labels/zone_note_*``, when its zone has no
                                              cell in the scene; always shown)
``<root>/map/trajectory``        per step     LineStrips2D, the path so far
``<root>/map/agent``             per step     Arrows2D, position and heading
``<root>/map/failures``          on detection Points2D, spinning / stuck / premature-stop / timeout
``<root>/map/end``               step T       Points2D, green = success, red = failure
``<root>/camera/rgb``            per step     EncodedImage (JPEG), first-person frame
``<root>/policy/histogram/...``  steps 0..T-1 the episode's action histogram so far (paper Fig. 3): bars of
                                              the mean probability of each action, a tick at this step's
                                              probability, values and action names
``<root>/policy/probs``          steps 0..T-1 Scalars, the 6 action probabilities as named series
``<root>/policy/action``         steps 0..T-1 TextLog: action taken, its probability, Z_C / Z_S
``<root>/scalars/value``         steps 0..T-1 Scalars, critic value
``<root>/scalars/reward``        steps 0..T-1 Scalars, reward received after the action
================================ ============ ==========================================================
"""

from __future__ import annotations

import io
import os
import re
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from PIL import Image

from ..constants import ACTIONS, CATEGORY_INDEX, N_ACTIONS, ROTATIONS
from ..envs.trace import EpisodeTrace
from ..scenes.contract import Scene
from ..scenes.grid import split_state
from .failures import Failure, FailureRules, detect_failures, marks
from .maplabels import (
    LABEL_CHAR_W,
    LABEL_H,
    RANK_MARK,
    RANK_TARGET,
    RANK_ZONE,
    Label,
    above,
    display_scale,
    layout,
)
from .scenemap import SceneMap, scene_map
from .zones import ZoneLayout, zone_color, zone_overlay

START_COLOR = (30, 90, 255)
SUCCESS_COLOR = (20, 170, 60)
FAILURE_COLOR = (220, 30, 30)
TRAJ_COLOR = (255, 140, 0)


@dataclass(frozen=True)
class EpisodeContext:
    """What a trace is drawn on: its scene, the scene's map and (optionally) its zones."""

    scene: Scene
    smap: SceneMap
    zones: ZoneLayout | None = None

    @classmethod
    def of(cls, scene: Scene, zones: ZoneLayout | None = None) -> EpisodeContext:
        return cls(scene, scene_map(scene), zones)


@dataclass(frozen=True)
class RecordItem:
    """One trace to record: fixed-list episode index, a label (navigator / run) and its context."""

    episode: int
    label: str
    trace: EpisodeTrace
    context: EpisodeContext

    @property
    def root(self) -> str:
        return entity_root(self.episode, self.label)


@dataclass(frozen=True)
class RecordingStats:
    """Size of a written recording: ``bytes`` in all, ``steps`` logged (sum of T+1), ``frame_bytes`` of JPEGs."""

    path: Path
    bytes: int
    steps: int
    frame_bytes: int

    @property
    def bytes_per_step(self) -> float:
        return self.bytes / max(self.steps, 1)


def entity_root(episode: int, label: str) -> str:
    """``"ep0003/akgvp-base"``: the label reduced to ``[A-Za-z0-9_-]``."""
    slug = re.sub(r"[^A-Za-z0-9_-]+", "_", label).strip("_") or "run"
    return f"ep{episode:04d}/{slug}"


def encode_jpeg(frame: np.ndarray, quality: int) -> bytes:
    """JPEG bytes of an ``(H, W, 3)`` uint8 frame."""
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(frame)).save(buf, format="JPEG", quality=quality)
    return buf.getvalue()


def encode_png(image: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image)).save(buf, format="PNG", optimize=True)
    return buf.getvalue()


def trace_xz(scene: Scene, trace: EpisodeTrace) -> tuple[np.ndarray, np.ndarray]:
    """Metric positions ``(T+1, 2)`` and headings in degrees ``(T+1,)`` of the trace's states."""
    p, r, _ = split_state(np.asarray(trace.states, dtype=np.int64))
    return np.asarray(scene.positions)[p].astype(np.float64), np.asarray(ROTATIONS)[r]


def check_trace(trace: EpisodeTrace, scene: Scene) -> None:
    """Shapes and ranges of a trace against its scene; ``ValueError`` naming the bad field."""
    t = len(trace.actions)
    want = {"states": (len(trace.states), t + 1), "probs": (np.shape(trace.probs), (t, N_ACTIONS)),
            "values": (np.shape(trace.values), (t,)), "rewards": (np.shape(trace.rewards), (t,))}
    for name, (got, exp) in want.items():
        if got != exp:
            raise ValueError(f"trace.{name}: expected {exp}, got {got}")
    if trace.scene != scene.name:
        raise ValueError(f"trace.scene {trace.scene!r} is not the scene {scene.name!r}")
    if t and (min(trace.states) < 0 or max(trace.states) >= scene.n_states):
        raise ValueError(f"trace.states: expected local states in [0, {scene.n_states})")
    if trace.target not in CATEGORY_INDEX:
        raise ValueError(f"trace.target: expected one of the 22 categories, got {trace.target!r}")


START_RADIUS, END_RADIUS, FAILURE_RADIUS, NODE_RADIUS = 9.0, 10.0, 8.0, 7.0
#: The histogram panel (paper Fig. 3): one slot per action, bar height = probability x HIST_H.
HIST_SLOT, HIST_BAR, HIST_H = 120.0, 84.0, 180.0
ACTION_COLORS = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (148, 103, 189), (140, 86, 75), (214, 39, 40))
LABEL_COLORS = {"target": FAILURE_COLOR, "start": START_COLOR, "end": (40, 40, 40), "failures": FAILURE_COLOR,
                "zones": (20, 20, 20), "objects": (70, 70, 70), "zone_note": (20, 20, 20)}


def _object_boxes(ctx: EpisodeContext) -> tuple[np.ndarray, np.ndarray]:
    """Pixel ``(mins (K, 2), sizes (K, 2))`` of the scene's objects (at least 0.15 m a side)."""
    objs = ctx.scene.objects
    centers = np.array([[o.position[0], o.position[2]] for o in objs]).reshape(-1, 2)
    sizes = np.array([[o.size[0], o.size[2]] for o in objs]).reshape(-1, 2)
    return ctx.smap.box(centers, np.maximum(sizes, 0.15))


def _log_objects(rec: rr.RecordingStream, root: str, ctx: EpisodeContext, target: str) -> None:
    mins, wh = _object_boxes(ctx)
    rec.log(f"{root}/map/objects", rr.Boxes2D(mins=mins, sizes=wh, colors=(70, 70, 70), draw_order=20.0), static=True)
    hit = [i for i, o in enumerate(ctx.scene.objects) if o.category == target]
    if hit:
        rec.log(f"{root}/map/target", rr.Boxes2D(mins=mins[hit], sizes=wh[hit], colors=FAILURE_COLOR, radii=3.0,
                                                 draw_order=21.0), static=True)


def _log_zones(rec: rr.RecordingStream, root: str, ctx: EpisodeContext, target_zone: int | None) -> None:
    zl, scene = ctx.zones, ctx.scene
    overlay = encode_png(zone_overlay(scene, ctx.smap, zl))
    rec.log(f"{root}/map/zones", rr.EncodedImage(contents=overlay, media_type="image/png", draw_order=1.0), static=True)
    ok = ~np.isnan(zl.centers[:, 0])
    pairs = [(i, j) for i in range(zl.n_zones) for j in range(i + 1, zl.n_zones) if ok[i] and ok[j] and zl.edges[i, j] > 0]
    if pairs:
        w = np.array([zl.edges[i, j] for i, j in pairs]) / max(zl.edges.max(), 1e-9)
        rec.log(f"{root}/map/graph/edges", rr.LineStrips2D([zl.centers[[i, j]] for i, j in pairs], radii=0.5 + 3.5 * w,
                                                          colors=(60, 60, 60), draw_order=30.0), static=True)
    idx = np.flatnonzero(ok)
    rec.log(f"{root}/map/graph/nodes", rr.Points2D(zl.centers[idx], radii=NODE_RADIUS, colors=[zone_color(m) for m in idx],
                                                  draw_order=31.0), static=True)
    if target_zone is not None and ok[target_zone]:
        rec.log(f"{root}/map/graph/target", rr.Points2D(zl.centers[[target_zone]], radii=12.0, colors=FAILURE_COLOR,
                                                       draw_order=32.0), static=True)


def _zone_labels(ctx: EpisodeContext, tr: EpisodeTrace, scale: float) -> list[Label]:
    """Z0.. above their nodes, Z_T, and the corner notes of Z_C / Z_S zones with no cell here."""
    zl = ctx.zones
    if zl is None:
        return []
    ok = ~np.isnan(zl.centers[:, 0])
    out = [Label(f"Z{m}", above(zl.centers[m], NODE_RADIUS, scale), "zones", rank=RANK_ZONE) for m in np.flatnonzero(ok)]
    if tr.target_zone is not None and ok[tr.target_zone]:
        out.append(Label(f"Z_T=Z{tr.target_zone}", above(zl.centers[tr.target_zone], 12.0, scale), "zones", rank=RANK_TARGET))
    for name, zones in (("current", tr.current_zone), ("subgoal", tr.subgoal_zone)):
        missing = sorted({int(m) for m in (zones if zones is not None else []) if not ok[int(m)]})
        if missing:
            text = _zone_note(name, max(missing, key=lambda m: len(str(m))))
            corner = zone_mark(ctx, missing[0], name)[0]
            out.append(Label(text, (corner[0] + 14.0 + LABEL_CHAR_W * len(text) / scale / 2, corner[1]), f"zone_note_{name}",
                             rank=RANK_TARGET))
    return out


def _zone_note(name: str, m: int) -> str:
    return f"{'Z_C' if name == 'current' else 'Z_S'}=Z{m} (no cell here)"


def map_labels(item: RecordItem, failures: list[Failure]) -> list[tuple[Label, np.ndarray]]:
    """Every text of ``item``'s map, placed (:mod:`.maplabels`): the target's instances, the start,
    the failure marks (from the step after each is detected, with their final text), the end (at
    step T), the zones and the other objects' categories."""
    ctx, tr = item.context, item.trace
    scale = display_scale(ctx.smap.image.shape)
    mins, wh = _object_boxes(ctx)
    objs = ctx.scene.objects
    out = [Label(f"target: {tr.target}", tuple(mins[i] + wh[i] / 2), "target", rank=RANK_TARGET)
           for i, o in enumerate(objs) if o.category == tr.target]
    px = ctx.smap.to_pixel(trace_xz(ctx.scene, tr)[0])
    out.append(Label("start", above(px[0], START_RADIUS, scale), "start", rank=RANK_MARK))
    pos = np.asarray(ctx.scene.positions)
    for state, text in marks(failures):  # the final text, the longest: the room of every earlier one
        p = int(split_state(state)[0])
        first = min(f.step for f in failures if split_state(f.state)[0] == p)
        anchor = above(ctx.smap.to_pixel(pos[[p]])[0], FAILURE_RADIUS, scale)
        out.append(Label(text, anchor, "failures", step=first + 1, rank=RANK_MARK, key=p))
    out.append(Label(_end_text(tr, failures), above(px[-1], END_RADIUS, scale), "end", step=len(tr.actions), rank=RANK_MARK))
    out += _zone_labels(ctx, tr, scale)
    out += [Label(o.category, tuple(mins[i] + wh[i] / 2), "objects") for i, o in enumerate(objs) if o.category != tr.target]
    return layout(out, scale)


def _end_text(tr: EpisodeTrace, failures: list[Failure]) -> str:
    return "success" if tr.success else "failure: " + (failures[-1].kind if failures else "?")


def _log_labels(rec: rr.RecordingStream, root: str, placed: list[tuple[Label, np.ndarray]], group: str,
                static: bool = False, texts: dict[int, str] | None = None) -> None:
    """Log the placed labels of ``group`` as one Points2D of tiny points with their texts shown
    (``texts``: index into ``placed`` -> the text to show now, for labels whose text grows)."""
    rows = [(i, c) for i, (lab, c) in enumerate(placed) if lab.group == group and (texts is None or i in texts)]
    if not rows:
        return
    shown = [texts[i] if texts is not None else placed[i][0].text for i, _ in rows]
    rec.log(f"{root}/map/labels/{group}", rr.Points2D([c for _, c in rows], radii=0.5, colors=LABEL_COLORS.get(group, (40, 40, 40)),
                                                      labels=shown, show_labels=True, draw_order=50.0), static=static)


def _summary(item: RecordItem, failures: list[Failure]) -> str:
    tr = item.trace
    lines = [f"# {item.label}, episode {item.episode}", "", f"- scene: {tr.scene} ({item.context.scene.room_type})",
             f"- target: {tr.target}", f"- outcome: {'success' if tr.success else 'failure'} after {len(tr.actions)} actions",
             f"- return: {float(np.sum(tr.rewards)):.3f}", f"- actions taken: {_counts(tr)}",
             "- map: blue circle = start, black ring = current zone Z_C, magenta ring = sub-goal Z_S, red = target"]
    lines += [f"- failure at step {f.step}: {f.kind}" for f in failures]
    return "\n".join(lines)


def _counts(tr: EpisodeTrace) -> str:
    n = np.bincount(np.asarray(tr.actions, dtype=np.int64), minlength=N_ACTIONS)
    return ", ".join(f"{a} {int(k)}" for a, k in zip(ACTIONS, n, strict=True))


def _log_static(rec: rr.RecordingStream, item: RecordItem, failures: list[Failure], placed: list) -> None:
    root, ctx, tr = item.root, item.context, item.trace
    rec.log(f"{root}/episode", rr.TextDocument(_summary(item, failures), media_type=rr.MediaType.MARKDOWN), static=True)
    rec.log(f"{root}/map/image", rr.EncodedImage(contents=encode_png(ctx.smap.image), media_type="image/png", draw_order=0.0), static=True)
    if ctx.zones is not None:
        _log_zones(rec, root, ctx, tr.target_zone)
    _log_objects(rec, root, ctx, tr.target)
    for group in ("target", "start", "zones", "objects"):
        _log_labels(rec, root, placed, group, static=True)
    rec.log(f"{root}/scalars/value", rr.SeriesLines(colors=(40, 90, 200), names="value"), static=True)
    rec.log(f"{root}/scalars/reward", rr.SeriesLines(colors=(230, 120, 0), names="reward"), static=True)
    rec.log(f"{root}/policy/probs", rr.SeriesLines(colors=ACTION_COLORS, names=list(ACTIONS)), static=True)
    _log_histogram_axes(rec, root)
    start = ctx.smap.to_pixel(trace_xz(ctx.scene, tr)[0][:1])
    rec.log(f"{root}/map/start", rr.Points2D(start, radii=START_RADIUS, colors=START_COLOR, draw_order=40.0), static=True)


def _log_histogram_axes(rec: rr.RecordingStream, root: str) -> None:
    """The histogram panel's frame: base line, the p = 1 line, action names and a caption."""
    w = HIST_SLOT * N_ACTIONS
    rec.log(f"{root}/policy/histogram/axis", rr.LineStrips2D([[[0, HIST_H], [w, HIST_H]], [[0, 0], [w, 0]]], radii=[1.0, 0.4],
                                                            colors=[(60, 60, 60), (190, 190, 190)]), static=True)
    names = [(HIST_SLOT * (i + 0.5), HIST_H + LABEL_H) for i in range(N_ACTIONS)]
    rec.log(f"{root}/policy/histogram/actions", rr.Points2D(names, radii=0.5, colors=ACTION_COLORS, labels=list(ACTIONS),
                                                           show_labels=True), static=True)
    rec.log(f"{root}/policy/histogram/caption", rr.Points2D([(w / 2, -LABEL_H * 1.5)], radii=0.5, colors=(60, 60, 60),
                                                           labels=["bars: mean p over the episode so far; tick: p at this step; top line: p = 1"],
                                                           show_labels=True), static=True)


def histogram_image(probs: np.ndarray, t: int) -> np.ndarray:
    """``(HIST_H, HIST_SLOT * 6, 4)`` uint8 RGBA of the episode's action histogram up to step ``t``
    (paper Fig. 3): one bar per action, its height the mean probability over steps 0..t, and a
    black tick at step t's probability, on a light panel."""
    h, slot, bar = int(HIST_H), int(HIST_SLOT), int(HIST_BAR)
    img = np.full((h, slot * N_ACTIONS, 4), 250, dtype=np.uint8)  # a light panel: the ticks show on any theme
    mean, now = probs[: t + 1].mean(0), probs[t]
    for i in range(N_ACTIONS):
        x0 = i * slot + (slot - bar) // 2
        img[h - round(h * float(mean[i])):, x0 : x0 + bar] = (*ACTION_COLORS[i], 255)
        y = min(h - 1, max(0, h - round(h * float(now[i]))))
        img[max(0, y - 2) : y + 2, x0 : x0 + bar] = (0, 0, 0, 255)
    return img


def _log_histogram(rec: rr.RecordingStream, root: str, probs: np.ndarray, t: int) -> None:
    """:func:`histogram_image` of step ``t`` and the bars' values above them."""
    rec.log(f"{root}/policy/histogram/bars", rr.EncodedImage(contents=encode_png(histogram_image(probs, t)), media_type="image/png",
                                                            draw_order=1.0))
    mean = probs[: t + 1].mean(0)
    at = np.stack([HIST_SLOT * (np.arange(N_ACTIONS) + 0.5), HIST_H * (1 - mean) - LABEL_H / 2 - 4], 1)
    rec.log(f"{root}/policy/histogram/values", rr.Points2D(at, radii=0.5, colors=(30, 30, 30), labels=[f"{m:.2f}" for m in mean],
                                                          show_labels=True, draw_order=2.0))


def _log_zone_marks(rec: rr.RecordingStream, item: RecordItem, placed: list, t: int) -> None:
    root, ctx, tr = item.root, item.context, item.trace
    for name, zones in (("current", tr.current_zone), ("subgoal", tr.subgoal_zone)):
        if zones is None or ctx.zones is None or t >= len(zones):
            continue
        m = int(zones[t])
        c, note = zone_mark(ctx, m, name)
        ring = (0, 0, 0) if name == "current" else (255, 0, 200)
        rec.log(f"{root}/map/graph/{name}", rr.Points2D([c], radii=10.0, colors=ring, draw_order=33.0))
        index = next((i for i, (lab, _) in enumerate(placed) if lab.group == f"zone_note_{name}"), None)
        if index is not None:
            if note:
                _log_labels(rec, root, placed, f"zone_note_{name}", texts={index: _zone_note(name, m)})
            else:
                rec.log(f"{root}/map/labels/zone_note_{name}", rr.Clear(recursive=False))


def zone_mark(ctx: EpisodeContext, m: int, name: str) -> tuple[np.ndarray, str]:
    """Where the Z_C / Z_S marker of zone ``m`` goes: its node, or, for a zone with no cell in this
    scene (its graph node has no position here), a fixed spot in the map's top-left corner with
    ``" (no cell here)"`` — the marker is always shown, never silently dropped."""
    c = ctx.zones.centers[m]
    if not np.isnan(c[0]):
        return c, ""
    slot = 0 if name == "current" else 1
    return np.array([14.0, 14.0 + 24.0 * slot], dtype=np.float32), " (no cell here)"


def _log_step(rec: rr.RecordingStream, item: RecordItem, t: int, px: np.ndarray, heading: np.ndarray, jpeg_quality: int,
              placed: list) -> int:
    root, ctx, tr = item.root, item.context, item.trace
    jpeg = encode_jpeg(np.asarray(ctx.scene.frames[tr.states[t]]), jpeg_quality)
    rec.log(f"{root}/camera/rgb", rr.EncodedImage(contents=jpeg, media_type="image/jpeg"))
    rec.log(f"{root}/map/trajectory", rr.LineStrips2D([px[: t + 1]], radii=2.5, colors=TRAJ_COLOR, draw_order=35.0))
    rad = np.deg2rad(heading[t])
    arrow = np.array([np.sin(rad), -np.cos(rad)]) * ctx.smap.px_per_m * ctx.scene.grid_size * 0.6
    rec.log(f"{root}/map/agent", rr.Arrows2D(origins=px[t : t + 1], vectors=[arrow], radii=3.0, colors=(0, 0, 0), draw_order=41.0))
    _log_zone_marks(rec, item, placed, t)
    if t < len(tr.actions):
        a = int(tr.actions[t])
        probs = np.asarray(tr.probs, dtype=np.float32)
        rec.log(f"{root}/policy/probs", rr.Scalars(probs[t]))
        _log_histogram(rec, root, probs, t)
        zones = "".join(f", {k}=Z{int(z[t])}" for k, z in (("Z_C", tr.current_zone), ("Z_S", tr.subgoal_zone)) if z is not None and t < len(z))
        rec.log(f"{root}/policy/action", rr.TextLog(f"step {t}: {ACTIONS[a]} (p={float(probs[t][a]):.2f}{zones})"))
        rec.log(f"{root}/scalars/value", rr.Scalars(float(tr.values[t])))
        rec.log(f"{root}/scalars/reward", rr.Scalars(float(tr.rewards[t])))
    return len(jpeg)


def _log_end(rec: rr.RecordingStream, item: RecordItem, px: np.ndarray, placed: list) -> None:
    color = SUCCESS_COLOR if item.trace.success else FAILURE_COLOR
    rec.log(f"{item.root}/map/end", rr.Points2D(px[-1:], radii=END_RADIUS, colors=color, draw_order=42.0))
    _log_labels(rec, item.root, placed, "end")


def _log_failure_marks(rec: rr.RecordingStream, item: RecordItem, seen: list[Failure], placed: list) -> None:
    """The marks of the failures detected so far, and their texts so far at their placed spots."""
    found = marks(seen)
    pos_of = [int(split_state(s)[0]) for s, _ in found]
    xz = np.asarray(item.context.scene.positions)[pos_of]
    rec.log(f"{item.root}/map/failures", rr.Points2D(item.context.smap.to_pixel(xz), radii=FAILURE_RADIUS, colors=FAILURE_COLOR,
                                                     draw_order=43.0))
    slot = {lab.key: i for i, (lab, _) in enumerate(placed) if lab.group == "failures"}
    texts = {slot[p]: text for (_, text), p in zip(found, pos_of, strict=True) if p in slot}
    _log_labels(rec, item.root, placed, "failures", texts=texts)


def log_item(rec: rr.RecordingStream, item: RecordItem, jpeg_quality: int = 75, rules: FailureRules | None = None) -> tuple[int, int]:
    """Log one trace under ``item.root``; returns ``(steps logged = T+1, JPEG bytes)``."""
    check_trace(item.trace, item.context.scene)
    failures = detect_failures(item.trace, rules)
    placed = map_labels(item, failures)
    _log_static(rec, item, failures, placed)
    xz, heading = trace_xz(item.context.scene, item.trace)
    px = item.context.smap.to_pixel(xz)
    n_steps, frame_bytes = len(item.trace.actions) + 1, 0
    for t in range(n_steps):
        rec.set_time("step", sequence=t)
        frame_bytes += _log_step(rec, item, t, px, heading, jpeg_quality, placed)
        if any(f.step == t - 1 for f in failures):
            _log_failure_marks(rec, item, [f for f in failures if f.step < t], placed)
    _log_end(rec, item, px, placed)
    return n_steps, frame_bytes


def _column(root: str, title: str) -> rrb.Container:
    """One navigator's views: map above; frame and action histogram; action probabilities and value / reward."""
    return rrb.Vertical(
        rrb.Spatial2DView(origin=f"{root}/map", name=f"{title}: map"),
        rrb.Horizontal(rrb.Spatial2DView(origin=f"{root}/camera", name="first person"),
                       rrb.Spatial2DView(origin=f"{root}/policy/histogram", name="action histogram")),
        rrb.Horizontal(rrb.TimeSeriesView(origin=f"{root}/policy/probs", name="action probabilities"),
                       rrb.TimeSeriesView(origin=f"{root}/scalars", name="value / reward")),
        row_shares=[3, 2, 1.2], name=title,
    )


def blueprint(items: Sequence[RecordItem]) -> rrb.Blueprint:
    """One tab per episode; inside, one column per label (side by side when comparing). The time
    panel opens on the ``step`` timeline at its end (following), so a recording opens on whole
    episodes: the full trajectory and each episode's action histogram (paper Fig. 3's panel)."""
    tabs = []
    for ep in dict.fromkeys(i.episode for i in items):
        cols = [_column(i.root, i.label) for i in items if i.episode == ep]
        tabs.append(rrb.Horizontal(*cols, name=f"episode {ep}"))
    return rrb.Blueprint(rrb.Tabs(*tabs), rrb.TimePanel(timeline="step", play_state="following"), collapse_panels=False)


def write_recording(path: str | Path, items: Sequence[RecordItem], *, jpeg_quality: int = 75,
                    rules: FailureRules | None = None, application_id: str = "akgvp", progress=None) -> RecordingStats:
    """Record ``items`` into ``path`` (.rrd) atomically: written to a temporary file, then renamed.

    ``progress(item)`` (optional) is called after each item.
    """
    if not items:
        raise ValueError("nothing to record: no traces")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        rec = rr.RecordingStream(application_id)
        rec.save(tmp, default_blueprint=blueprint(items))
        steps = frame_bytes = 0
        for item in items:
            n, b = log_item(rec, item, jpeg_quality, rules)
            steps, frame_bytes = steps + n, frame_bytes + b
            if progress is not None:
                progress(item)
        rec.flush()
        rec.disconnect()
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; a recording is meant to be shared
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return RecordingStats(path, path.stat().st_size, steps, frame_bytes)
