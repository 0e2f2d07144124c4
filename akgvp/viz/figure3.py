"""The paper's Figure 3 as a static PNG: for a few test episodes, the top-down trajectories of
several navigators from the same start, each with its final first-person frame and its action
histogram; failures (spinning, stuck, premature stop, timeout) marked with a red star."""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle

from ..envs.trace import EpisodeTrace
from ..io import atomic_write_bytes
from .compare import EpisodeGroup
from .failures import FailureRules, detect_failures, marks
from .record import EpisodeContext, trace_xz

SHORT_ACTIONS = ("Ahead", "Left", "Right", "Down", "Up", "Done")


def _draw_objects(ax, ctx: EpisodeContext, target: str) -> None:
    """Object footprints; labels of the target always, of others only where they do not collide."""
    objs = ctx.scene.objects
    mins, wh = ctx.smap.box(np.array([[o.position[0], o.position[2]] for o in objs]),
                            np.maximum(np.array([[o.size[0], o.size[2]] for o in objs]), 0.15))
    order = sorted(range(len(objs)), key=lambda i: objs[i].category != target)
    placed: list[np.ndarray] = []
    gap = np.array([0.22, 0.045]) * max(ctx.smap.image.shape[:2])  # about a label's width, height
    for i in order:
        (u, v), (w, h), hit = mins[i], wh[i], objs[i].category == target
        ax.add_patch(Rectangle((u, v), w, h, fill=False, lw=1.6 if hit else 0.6, ec="red" if hit else "0.35"))
        at = np.array([u + w / 2, v - 2])
        if hit or all((np.abs(at - p) > gap).any() for p in placed):
            placed.append(at)
            ax.text(*at, objs[i].category, fontsize=5 if hit else 4.5, ha="center", va="bottom",
                    color="red" if hit else "0.25", weight="bold" if hit else "normal", zorder=5 if hit else 4,
                    bbox=dict(boxstyle="square,pad=0.1", fc="white", ec="none", alpha=0.75))


def _draw_map(ax, ctx: EpisodeContext, tr: EpisodeTrace, rules: FailureRules | None) -> list:
    ax.imshow(ctx.smap.image, interpolation="nearest")
    _draw_objects(ax, ctx, tr.target)
    px = ctx.smap.to_pixel(trace_xz(ctx.scene, tr)[0])
    if len(px) > 1:  # colour runs from light (start) to dark (end), so revisits read in order
        seg = np.stack([px[:-1], px[1:]], 1)
        ax.add_collection(LineCollection(seg, colors=matplotlib.colormaps["YlOrBr"](np.linspace(0.35, 0.95, len(seg))),
                                         linewidths=1.8, zorder=3))
    ax.plot(*px[0], "o", ms=9, mfc="royalblue", mec="white", mew=1.2, zorder=5)
    end = dict(marker="*", ms=13, mfc="limegreen", mec="darkgreen") if tr.success else dict(marker="X", ms=10, mfc="red", mec="darkred")
    ax.plot(*px[-1], ls="none", zorder=8, **end)
    failures = detect_failures(tr, rules)
    pos = np.asarray(ctx.scene.positions)
    for state, label in marks(failures):
        u, v = ctx.smap.to_pixel(pos[state // 16])
        ax.plot(u, v, marker=(8, 1, 0), ms=15, color="red", mec="gold", mew=0.8, alpha=0.9, zorder=7)
        ax.annotate(label, (u, v), xytext=(6, 6), textcoords="offset points", fontsize=5.5, color="red", weight="bold",
                    zorder=9, bbox=dict(boxstyle="square,pad=0.1", fc="white", ec="none", alpha=0.6))
    ax.set_xticks([])
    ax.set_yticks([])
    return failures


def _draw_histogram(ax, tr: EpisodeTrace) -> None:
    probs = np.asarray(tr.probs, dtype=np.float64)
    mean = probs.mean(0) if len(probs) else np.zeros(len(SHORT_ACTIONS))
    x = np.arange(len(SHORT_ACTIONS))
    ax.bar(x, mean, color="steelblue", width=0.75)
    if len(probs):
        ax.plot(x, probs[-1], "k_", ms=9, mew=2)
    ax.set_xticks(x, SHORT_ACTIONS, rotation=60, fontsize=5.5)
    ax.set_ylim(0, 1)
    ax.tick_params(axis="y", labelsize=5.5)
    ax.set_title("action probabilities", fontsize=6)


def _draw_frame(ax, ctx: EpisodeContext, tr: EpisodeTrace) -> None:
    ax.imshow(np.asarray(ctx.scene.frames[tr.states[-1]]))
    ax.set_title("final view", fontsize=6)
    ax.set_xticks([])
    ax.set_yticks([])


def _cell(fig, spec, panel: EpisodeGroup, label: str, rules: FailureRules | None, first: bool) -> None:
    tr, ctx = panel.traces[label], panel.context
    sub = spec.subgridspec(2, 2, height_ratios=[2.4, 1], width_ratios=[1, 1.25], hspace=0.25, wspace=0.3)
    ax = fig.add_subplot(sub[0, :])
    failures = _draw_map(ax, ctx, tr, rules)
    outcome = "success" if tr.success else "failure" + (f" ({failures[-1].kind})" if failures else "")
    if first:
        ax.set_ylabel(f"episode {panel.episode}: {tr.scene}\ntarget {tr.target}", fontsize=8)
    ax.set_title(f"{label}: {outcome}, {len(tr.actions)} actions", fontsize=7, color="darkgreen" if tr.success else "darkred")
    _draw_frame(fig.add_subplot(sub[1, 0]), ctx, tr)
    _draw_histogram(fig.add_subplot(sub[1, 1]), tr)


def _legend(fig: Figure) -> None:
    """Marker key under the grid."""
    handles = [
        Line2D([], [], ls="none", marker="o", ms=8, mfc="royalblue", mec="white", label="start (same for all)"),
        Line2D([], [], ls="none", marker="*", ms=11, mfc="limegreen", mec="darkgreen", label="end: success"),
        Line2D([], [], ls="none", marker="X", ms=9, mfc="red", mec="darkred", label="end: failure"),
        Line2D([], [], ls="none", marker=(8, 1, 0), ms=12, color="red", mec="gold", label="spinning / stuck / premature stop / timeout"),
        Line2D([], [], color="darkorange", lw=2, label="trajectory (light = early, dark = late)"),
        Rectangle((0, 0), 1, 1, fill=False, ec="red", lw=1.6, label="target instances"),
        Rectangle((0, 0), 1, 1, color="steelblue", label="mean p over the episode"),
        Line2D([], [], ls="none", marker="_", ms=10, mew=2, color="k", label="p at the last step"),
    ]
    fig.legend(handles=handles, loc="lower center", ncol=4, fontsize=7, frameon=False, bbox_to_anchor=(0.5, -0.01))


def render_figure3(panels: Sequence[EpisodeGroup], labels: Sequence[str] | None = None, rules: FailureRules | None = None,
                   dpi: int = 150, provenance: str = "") -> bytes:
    """PNG bytes: one row per panel (episode), one column per navigator label (in ``labels`` order);
    ``provenance`` (world, encoder weights, budget, commit) is printed as the figure's header."""
    if not panels:
        raise ValueError("figure 3 needs at least one episode")
    labels = list(labels or panels[0].traces)
    for p in panels:
        p.check()
        missing = [lab for lab in labels if lab not in p.traces]
        if missing:
            raise ValueError(f"episode {p.episode}: no trace for {missing}")
    fig = Figure(figsize=(3.2 * len(labels), 4.0 * len(panels)))
    outer = fig.add_gridspec(len(panels), len(labels), hspace=0.3, wspace=0.12)
    for i, p in enumerate(panels):
        for j, lab in enumerate(labels):
            _cell(fig, outer[i, j], p, lab, rules, first=j == 0)
    _legend(fig)
    if provenance:
        fig.suptitle(provenance, fontsize=9, y=1.0)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    return buf.getvalue()


def write_figure3(path: str | Path, panels: Sequence[EpisodeGroup], labels: Sequence[str] | None = None,
                  rules: FailureRules | None = None, dpi: int = 150, provenance: str = "") -> Path:
    """Render and write the PNG atomically; returns ``path``."""
    atomic_write_bytes(path, render_figure3(panels, labels, rules, dpi, provenance))
    return Path(path)
