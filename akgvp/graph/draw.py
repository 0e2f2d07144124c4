"""Pictures of the zone graphs: zones on the top-down maps of training rooms, and each merged
graph (nodes labelled with their dominant categories, edge width by probability)."""

from __future__ import annotations

import io
from pathlib import Path

import networkx as nx
import numpy as np
from matplotlib.figure import Figure

from ..io import atomic_write_bytes
from ..scenes.contract import Scene
from .artifact import KnowledgeGraph
from .zones import RoomZones


def _save(fig: Figure, path: Path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    atomic_write_bytes(path, buf.getvalue())
    return path


def _colors(m: int) -> np.ndarray:
    from matplotlib import colormaps

    return colormaps["tab10" if m <= 10 else "tab20"](np.arange(m) % 20)


def _background(ax, scene: Scene):
    """Draw the scene's top-down map (:mod:`akgvp.viz.scenemap`) and return its metric -> pixel
    function; if that map is unavailable, plain metric axes and the identity."""
    try:
        from ..viz.scenemap import scene_map

        smap = scene_map(scene)
        to_px = smap.to_pixel
        to_px(np.asarray(scene.positions[:1]))
        image = np.asarray(smap.image)
    except Exception:  # noqa: BLE001 - the map is decoration; fall back to metric axes
        ax.set_aspect("equal")
        return lambda xz: np.asarray(xz, dtype=np.float64)
    ax.imshow(image)
    return to_px


def draw_zones(scenes: list[Scene], rooms: list[RoomZones], perms: list[np.ndarray], path: Path,
               title: str = "") -> Path:
    """Zones of a few rooms, coloured by their *merged* zone index (same colour = aligned zone)."""
    m = len(rooms[0].nodes)
    colors = _colors(m)
    fig = Figure(figsize=(4.2 * len(scenes), 4.4))
    for i, (scene, room, perm) in enumerate(zip(scenes, rooms, perms, strict=True)):
        ax = fig.add_subplot(1, len(scenes), i + 1)
        to_px = _background(ax, scene)
        merged = np.argsort(perm)[room.position_zones()]  # local zone -> merged zone
        px = to_px(np.asarray(scene.positions))
        ax.scatter(px[:, 0], px[:, 1], c=colors[merged], s=28, edgecolors="k", linewidths=0.3)
        for obj in scene.objects:
            u, v = to_px(np.array([obj.position[0], obj.position[2]]))
            ax.annotate(obj.category, (u, v), fontsize=6, ha="center", color="black",
                        bbox={"boxstyle": "round,pad=0.1", "fc": "white", "alpha": 0.6, "lw": 0})
        ax.set_title(scene.name, fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def draw_graph(kg: KnowledgeGraph, labels: list[str], path: Path, title: str = "") -> Path:
    """The merged graph of one room type: node m labelled ``labels[m]``, edge width ~ e(v_m, v_n)."""
    m = kg.n_zones
    g = nx.Graph()
    g.add_nodes_from(range(m))
    e = np.asarray(kg.edges, dtype=np.float64)
    top = max(float(e[~np.eye(m, dtype=bool)].max(initial=0.0)), 1e-12)
    for a in range(m):
        for b in range(a + 1, m):
            if e[a, b] > 0:
                g.add_edge(a, b, weight=e[a, b] / top)
    pos = nx.spring_layout(g, seed=0, weight="weight")
    fig = Figure(figsize=(6.5, 6))
    ax = fig.add_subplot(1, 1, 1)
    widths = [0.5 + 5 * d["weight"] for _, _, d in g.edges(data=True)]
    nx.draw_networkx_edges(g, pos, ax=ax, width=widths, alpha=0.6)
    nx.draw_networkx_nodes(g, pos, ax=ax, node_color=_colors(m), node_size=600, edgecolors="k")
    nx.draw_networkx_labels(g, pos, ax=ax, labels={i: str(i) for i in range(m)}, font_size=9)
    nx.draw_networkx_edge_labels(g, pos, ax=ax, font_size=6,
                                 edge_labels={(a, b): f"{e[a, b]:.3f}" for a, b in g.edges})
    for i, (x, y) in pos.items():
        ax.annotate(labels[i], (x, y), xytext=(0, -22), textcoords="offset points", ha="center", fontsize=7)
    ax.set_title(title or kg.room_type, fontsize=10)
    ax.axis("off")
    return _save(fig, path)
