"""Where a recording's map labels go, so that no two overlap at any step of the episode.

Every text on a map — the target's instances, the start, the end (success / the failure's
reason), each failure mark, the zone nodes and Z_T, the objects' categories, and the Z_C / Z_S
note of a zone with no cell in the scene — is a :class:`Label`. :func:`layout` places all of a
trace's labels in one pass, up front: a label that shows only from some step on (the end, a
failure mark) is placed with the static ones, so the room it takes is free whenever it shows.
Markers (circles, boxes, bursts) carry no text of their own; the viewer draws a marker's own
label on the marker, which is how the start, a failure and the end once covered each other on
an agent that never left its start cell.

A label's box is :data:`LABEL_CHAR_W` screen pixels per character by :data:`LABEL_H`. The viewer
draws text at its screen size whatever the zoom, while the map shrinks to fit its view, so the
boxes are placed in map pixels divided by the scale the map is shown at: :func:`display_scale`
assumes a view of :data:`VIEW_PX` pixels (a navigator's map panel in the web viewer at 1800 x 1100
is about 280 pixels high); a larger view only adds room between the labels.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: Size of a map label in pixels as the viewer draws it at 1:1 (a little generous).
LABEL_CHAR_W, LABEL_H = 7.0, 14.0
#: Placement order, first placed first: the target, then the start / end / failure marks, then
#: the zones, then every other object's category.
RANK_TARGET, RANK_MARK, RANK_ZONE, RANK_OBJECT = 3, 2, 1, 0
#: Side in screen pixels of the smallest map view the layout is made for (a map row of a
#: navigator's column in the web viewer at 1800 x 1100 is about 280 pixels high).
VIEW_PX = 240.0


def display_scale(map_shape: Sequence[int]) -> float:
    """Screen pixels per map pixel when a map of ``map_shape`` (H, W, ...) fills a :data:`VIEW_PX` view."""
    return min(1.0, VIEW_PX / max(float(map_shape[0]), float(map_shape[1]), 1.0))


@dataclass(frozen=True)
class Label:
    """One text on the map: where it would like its centre (``anchor``, map pixels), which entity
    group it is logged under (``map/labels/<group>``), from which ``step`` on it shows (None:
    always), its placement ``rank`` (higher first) and a ``key`` that names what it labels within
    its group (a failure mark's position)."""

    text: str
    anchor: tuple[float, float]
    group: str
    step: int | None = None
    rank: int = RANK_OBJECT
    key: int | None = None


def above(point: Sequence[float], radius: float, scale: float = 1.0) -> tuple[float, float]:
    """The anchor of a marker's label: just above a marker of ``radius`` map pixels at ``point``."""
    return float(point[0]), float(point[1]) - radius - LABEL_H / scale / 2 - 1.0


def label_box(text: str, centre: Sequence[float], scale: float = 1.0) -> tuple[float, float, float, float]:
    """``(u0, v0, u1, v1)`` in map pixels of ``text`` centred at ``centre``, shown at ``scale``."""
    w, h = LABEL_CHAR_W * len(text) / scale, LABEL_H / scale
    return centre[0] - w / 2, centre[1] - h / 2, centre[0] + w / 2, centre[1] + h / 2


def overlap(a: tuple[float, ...], b: tuple[float, ...]) -> bool:
    return not (a[2] <= b[0] or b[2] <= a[0] or a[3] <= b[1] or b[3] <= a[1])


def place_labels(anchors: np.ndarray, texts: Sequence[str], priority: Sequence[float] | None = None,
                 max_shift: int = 4, scale: float = 1.0) -> np.ndarray:
    """Positions ``(N, 2)`` for labels so that no two label boxes (:func:`label_box` at ``scale``)
    overlap: each label, highest ``priority`` first (ties in order), tries its anchor, then shifts
    of one label height up / down (up to ``max_shift``); one with no free slot is dropped (a NaN row)."""
    n = len(texts)
    out = np.full((n, 2), np.nan, dtype=np.float32)
    placed: list[tuple[float, float, float, float]] = []
    prio = [0.0] * n if priority is None else [float(p) for p in priority]
    shifts = [0] + [s * d for s in range(1, max_shift + 1) for d in (-1, 1)]
    step = LABEL_H / scale
    for i in sorted(range(n), key=lambda i: (-prio[i], i)):
        u, v = float(anchors[i][0]), float(anchors[i][1])
        for k in shifts:
            box = label_box(texts[i], (u, v + k * step), scale)
            if not any(overlap(box, b) for b in placed):
                placed.append(box)
                out[i] = (u, v + k * step)
                break
    return out


def layout(labels: Sequence[Label], scale: float = 1.0) -> list[tuple[Label, np.ndarray]]:
    """The labels that found a place (at ``scale``, :func:`display_scale`), each with its centre
    ``(2,)``, in the given order."""
    at = place_labels(np.array([lab.anchor for lab in labels], dtype=np.float32).reshape(-1, 2),
                      [lab.text for lab in labels], [lab.rank for lab in labels], scale=scale)
    return [(lab, at[i]) for i, lab in enumerate(labels) if not np.isnan(at[i, 0])]
