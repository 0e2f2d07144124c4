"""Write evaluated episodes (:class:`~akgvp.envs.trace.EpisodeTrace`) to a Rerun 0.41 ``.rrd``.

Entity paths, under one root per episode and navigator ``ep0003/akgvp-base``
(see ``docs/viz.md``); timeline ``step`` (0..T, step t = the state the t-th action was chosen in):

=========================== ============ ===============================================
path                        when         what
=========================== ============ ===============================================
``<root>/episode``          static       TextDocument: scene, target, outcome, failures
``<root>/map/image``        static       top-down map (PNG)
``<root>/map/zones``        static       RGBA PNG over the map: each cell in its zone's colour
``<root>/map/graph/edges``  static       LineStrips2D between zone nodes, width ~ eq.-3 weight
``<root>/map/graph/nodes``  static       Points2D, zone nodes labelled Z0..Z(M-1)
``<root>/map/graph/target`` static       Points2D, the target zone Z_T
``<root>/map/objects``      static       Boxes2D, every object
``<root>/map/object_labels`` static      Points2D labels by category, placed not to overlap
``<root>/map/target``       static       Boxes2D, the target's instances (red, thick)
``<root>/map/start``        static       Points2D, the start (blue circle)
``<root>/map/graph/current`` per step    Points2D, the current zone Z_C
``<root>/map/graph/subgoal`` per step    Points2D, the sub-goal zone Z_S (top-left corner when
                                         its zone has no cell in the scene; always shown)
``<root>/map/trajectory``   per step     LineStrips2D, the path so far
``<root>/map/agent``        per step     Arrows2D, position and heading
``<root>/map/failures``     on detection Points2D, spinning / stuck / premature-stop / timeout
``<root>/map/end``          step T       Points2D, green = success, red = failure
``<root>/camera/rgb``       per step     EncodedImage (JPEG), first-person frame
``<root>/policy/probs``     steps 0..T-1 BarChart of the 6 action probabilities (ACTIONS order)
``<root>/policy/action``    steps 0..T-1 TextLog: action taken and its probability
``<root>/scalars/value``    steps 0..T-1 Scalars, critic value
``<root>/scalars/reward``   steps 0..T-1 Scalars, reward received after the action
=========================== ============ ===============================================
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


#: Size of a map label in pixels as the viewer draws it at 1:1 (a little generous).
LABEL_CHAR_W, LABEL_H = 7.0, 14.0


def place_labels(anchors: np.ndarray, texts: Sequence[str], priority: Sequence[bool] | None = None,
                 max_shift: int = 4) -> np.ndarray:
    """Positions ``(N, 2)`` for labels so that no two label boxes (``LABEL_CHAR_W`` px per character
    x ``LABEL_H``) overlap: each label, high ``priority`` first, tries its anchor then shifts of one
    label height up/down (up to ``max_shift``); one with no free slot is dropped (a NaN row)."""
    n = len(texts)
    out = np.full((n, 2), np.nan, dtype=np.float32)
    placed: list[tuple[float, float, float, float]] = []
    order = sorted(range(n), key=lambda i: (not (priority or [False] * n)[i], i))
    shifts = [0] + [s * d for s in range(1, max_shift + 1) for d in (-1, 1)]
    for i in order:
        w, (u, v) = LABEL_CHAR_W * len(texts[i]), anchors[i]
        for k in shifts:
            box = (u - w / 2, v + k * LABEL_H - LABEL_H / 2, u + w / 2, v + k * LABEL_H + LABEL_H / 2)
            if all(box[2] <= b[0] or b[2] <= box[0] or box[3] <= b[1] or b[3] <= box[1] for b in placed):
                placed.append(box)
                out[i] = (u, v + k * LABEL_H)
                break
    return out


def _log_objects(rec: rr.RecordingStream, root: str, ctx: EpisodeContext, target: str) -> None:
    objs = ctx.scene.objects
    centers = np.array([[o.position[0], o.position[2]] for o in objs])
    sizes = np.array([[o.size[0], o.size[2]] for o in objs])
    mins, wh = ctx.smap.box(centers, np.maximum(sizes, 0.15))
    rec.log(f"{root}/map/objects", rr.Boxes2D(mins=mins, sizes=wh, colors=(70, 70, 70), draw_order=20.0), static=True)
    texts, anchors = [o.category for o in objs], mins + wh / 2
    at = place_labels(anchors, texts, priority=[o.category == target for o in objs])
    keep = np.flatnonzero(~np.isnan(at[:, 0]))
    if keep.size:  # labels as points placed apart (Boxes2D draws each label at its box: they overlap)
        rec.log(f"{root}/map/object_labels", rr.Points2D(at[keep], radii=0.5, colors=(70, 70, 70),
                                                         labels=[texts[i] for i in keep], show_labels=True,
                                                         draw_order=22.0), static=True)
    hit = [i for i, o in enumerate(objs) if o.category == target]
    if hit:
        rec.log(f"{root}/map/target", rr.Boxes2D(mins=mins[hit], sizes=wh[hit], colors=FAILURE_COLOR, radii=3.0,
                                                 labels=[f"target: {target}"] * len(hit), show_labels=True,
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
    rec.log(f"{root}/map/graph/nodes", rr.Points2D(zl.centers[idx], radii=7.0, colors=[zone_color(m) for m in idx],
                                                  labels=[f"Z{m}" for m in idx], show_labels=True, draw_order=31.0), static=True)
    if target_zone is not None and ok[target_zone]:
        rec.log(f"{root}/map/graph/target", rr.Points2D(zl.centers[[target_zone]], radii=12.0, colors=FAILURE_COLOR,
                                                       labels=[f"Z_T=Z{target_zone}"], show_labels=True, draw_order=32.0), static=True)


def _summary(item: RecordItem, failures: list[Failure]) -> str:
    tr = item.trace
    lines = [f"# {item.label}, episode {item.episode}", "", f"- scene: {tr.scene} ({item.context.scene.room_type})",
             f"- target: {tr.target}", f"- outcome: {'success' if tr.success else 'failure'} after {len(tr.actions)} actions",
             f"- return: {float(np.sum(tr.rewards)):.3f}", f"- action order of policy/probs: {', '.join(ACTIONS)}"]
    lines += [f"- failure at step {f.step}: {f.kind}" for f in failures]
    return "\n".join(lines)


def _log_static(rec: rr.RecordingStream, item: RecordItem, failures: list[Failure]) -> None:
    root, ctx, tr = item.root, item.context, item.trace
    rec.log(f"{root}/episode", rr.TextDocument(_summary(item, failures), media_type=rr.MediaType.MARKDOWN), static=True)
    rec.log(f"{root}/map/image", rr.EncodedImage(contents=encode_png(ctx.smap.image), media_type="image/png", draw_order=0.0), static=True)
    if ctx.zones is not None:
        _log_zones(rec, root, ctx, tr.target_zone)
    _log_objects(rec, root, ctx, tr.target)
    rec.log(f"{root}/scalars/value", rr.SeriesLines(colors=(40, 90, 200), names="value"), static=True)
    rec.log(f"{root}/scalars/reward", rr.SeriesLines(colors=(230, 120, 0), names="reward"), static=True)
    start = ctx.smap.to_pixel(trace_xz(ctx.scene, tr)[0][:1])
    rec.log(f"{root}/map/start", rr.Points2D(start, radii=9.0, colors=START_COLOR, labels=["start"], draw_order=40.0), static=True)


def _log_zone_marks(rec: rr.RecordingStream, root: str, ctx: EpisodeContext, tr: EpisodeTrace, t: int) -> None:
    for name, zones, label in (("current", tr.current_zone, "Z_C"), ("subgoal", tr.subgoal_zone, "Z_S")):
        if zones is None or ctx.zones is None or t >= len(zones):
            continue
        m = int(zones[t])
        c, text = zone_mark(ctx, m, name)
        ring = (0, 0, 0) if name == "current" else (255, 0, 200)
        rec.log(f"{root}/map/graph/{name}", rr.Points2D([c], radii=10.0, colors=ring, labels=[f"{label}=Z{m}{text}"],
                                                      show_labels=True, draw_order=33.0))


def zone_mark(ctx: EpisodeContext, m: int, name: str) -> tuple[np.ndarray, str]:
    """Where the Z_C / Z_S marker of zone ``m`` goes: its node, or, for a zone with no cell in this
    scene (its graph node has no position here), a fixed spot in the map's top-left corner with
    ``" (no cell here)"`` — the marker is always shown, never silently dropped."""
    c = ctx.zones.centers[m]
    if not np.isnan(c[0]):
        return c, ""
    slot = 0 if name == "current" else 1
    return np.array([14.0, 14.0 + 24.0 * slot], dtype=np.float32), " (no cell here)"


def _log_step(rec: rr.RecordingStream, item: RecordItem, t: int, px: np.ndarray, heading: np.ndarray, jpeg_quality: int) -> int:
    root, ctx, tr = item.root, item.context, item.trace
    jpeg = encode_jpeg(np.asarray(ctx.scene.frames[tr.states[t]]), jpeg_quality)
    rec.log(f"{root}/camera/rgb", rr.EncodedImage(contents=jpeg, media_type="image/jpeg"))
    rec.log(f"{root}/map/trajectory", rr.LineStrips2D([px[: t + 1]], radii=2.5, colors=TRAJ_COLOR, draw_order=35.0))
    rad = np.deg2rad(heading[t])
    arrow = np.array([np.sin(rad), -np.cos(rad)]) * ctx.smap.px_per_m * ctx.scene.grid_size * 0.6
    rec.log(f"{root}/map/agent", rr.Arrows2D(origins=px[t : t + 1], vectors=[arrow], radii=3.0, colors=(0, 0, 0), draw_order=41.0))
    _log_zone_marks(rec, root, ctx, tr, t)
    if t < len(tr.actions):
        a = int(tr.actions[t])
        rec.log(f"{root}/policy/probs", rr.BarChart(np.asarray(tr.probs[t], dtype=np.float32)))
        rec.log(f"{root}/policy/action", rr.TextLog(f"step {t}: {ACTIONS[a]} (p={float(tr.probs[t][a]):.2f})"))
        rec.log(f"{root}/scalars/value", rr.Scalars(float(tr.values[t])))
        rec.log(f"{root}/scalars/reward", rr.Scalars(float(tr.rewards[t])))
    return len(jpeg)


def _log_end(rec: rr.RecordingStream, item: RecordItem, px: np.ndarray, failures: list[Failure]) -> None:
    tr = item.trace
    color = SUCCESS_COLOR if tr.success else FAILURE_COLOR
    label = "success" if tr.success else "failure: " + (failures[-1].kind if failures else "?")
    rec.log(f"{item.root}/map/end", rr.Points2D(px[-1:], radii=10.0, colors=color, labels=[label], show_labels=True, draw_order=42.0))


def _log_failure_marks(rec: rr.RecordingStream, item: RecordItem, seen: list[Failure]) -> None:
    found = marks(seen)
    xz = np.asarray(item.context.scene.positions)[[split_state(s)[0] for s, _ in found]]
    rec.log(f"{item.root}/map/failures", rr.Points2D(item.context.smap.to_pixel(xz), radii=8.0, colors=FAILURE_COLOR,
                                                     labels=[label for _, label in found], show_labels=True, draw_order=43.0))


def log_item(rec: rr.RecordingStream, item: RecordItem, jpeg_quality: int = 75, rules: FailureRules | None = None) -> tuple[int, int]:
    """Log one trace under ``item.root``; returns ``(steps logged = T+1, JPEG bytes)``."""
    check_trace(item.trace, item.context.scene)
    failures = detect_failures(item.trace, rules)
    _log_static(rec, item, failures)
    xz, heading = trace_xz(item.context.scene, item.trace)
    px = item.context.smap.to_pixel(xz)
    n_steps, frame_bytes = len(item.trace.actions) + 1, 0
    for t in range(n_steps):
        rec.set_time("step", sequence=t)
        frame_bytes += _log_step(rec, item, t, px, heading, jpeg_quality)
        now = [f for f in failures if f.step == t - 1]
        if now:
            _log_failure_marks(rec, item, [f for f in failures if f.step < t])
    _log_end(rec, item, px, failures)
    return n_steps, frame_bytes


def _column(root: str, title: str) -> rrb.Container:
    """One navigator's views: map above, frame and action bars, then value/reward."""
    return rrb.Vertical(
        rrb.Spatial2DView(origin=f"{root}/map", name=f"{title}: map"),
        rrb.Horizontal(rrb.Spatial2DView(origin=f"{root}/camera", name="first person"),
                       rrb.BarChartView(origin=f"{root}/policy/probs", name="action probs")),
        rrb.TimeSeriesView(origin=f"{root}/scalars", name="value / reward"),
        row_shares=[3, 2, 1.2], name=title,
    )


def blueprint(items: Sequence[RecordItem]) -> rrb.Blueprint:
    """One tab per episode; inside, one column per label (side by side when comparing)."""
    tabs = []
    for ep in dict.fromkeys(i.episode for i in items):
        cols = [_column(i.root, i.label) for i in items if i.episode == ep]
        tabs.append(rrb.Horizontal(*cols, name=f"episode {ep}"))
    return rrb.Blueprint(rrb.Tabs(*tabs), collapse_panels=False)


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
