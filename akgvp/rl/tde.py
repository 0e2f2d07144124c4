"""The per-step TDE scale ``s`` of a causal-inference navigator at evaluation (AKGVP-CI,
L-sTDE, the released AKGVP code): its summary metrics and its histogram.

``s = clamp(kappa - tau, -0.001, 0.8)`` (:func:`akgvp.policy.common.tde_scale`): ``s > 0`` is
a step where the counterfactual acts; ``s = -0.001`` everywhere means the navigator is its
base model (plus the training-time input dropout). The evaluator records ``s`` of every active
row at every step so a run shows which it was.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from ..io import atomic_write_bytes, atomic_write_json

#: Histogram edges: the clamp's range [-0.001, 0.8] in 0.05 bins, the first bin holding s <= 0.
EDGES: tuple[float, ...] = (-0.001, 1e-9, *np.round(np.arange(0.05, 0.8001, 0.05), 3).tolist())
JSON_FILE, PNG_FILE = "tde_scale.json", "tde_scale.png"


def summarize_tde(s: np.ndarray) -> dict[str, float]:
    """Metrics of the per-step scales ``s (n,)``: ``tde_scale_mean``, ``tde_scale_positive``
    (share of steps with ``s > 0``), ``tde_scale_max``, ``tde_steps``."""
    s = np.asarray(s, dtype=np.float64)
    return {"tde_scale_mean": float(s.mean()), "tde_scale_positive": float((s > 0).mean()),
            "tde_scale_max": float(s.max()), "tde_steps": float(len(s))}


def histogram(s: np.ndarray) -> tuple[list[float], list[int]]:
    """``(edges, counts)`` of ``s`` over :data:`EDGES` (values outside are clipped in)."""
    clipped = np.clip(np.asarray(s, dtype=np.float64), EDGES[0], EDGES[-1])
    counts, _ = np.histogram(clipped, bins=np.asarray(EDGES))
    return list(EDGES), counts.astype(int).tolist()


def describe(s: np.ndarray) -> str:
    """One printable paragraph: mean, share > 0, quantiles and the non-empty histogram bins."""
    m = summarize_tde(s)
    q = np.quantile(np.asarray(s, dtype=np.float64), [0.5, 0.9, 0.99])
    edges, counts = histogram(s)
    bins = "  ".join(f"[{edges[i]:.3g},{edges[i + 1]:.3g}):{c}" for i, c in enumerate(counts) if c)
    return (f"TDE scale over {int(m['tde_steps'])} steps: mean {m['tde_scale_mean']:.4f}, "
            f"s > 0 at {100 * m['tde_scale_positive']:.2f} % of steps, max {m['tde_scale_max']:.3f}, "
            f"median {q[0]:.3f}, p90 {q[1]:.3f}, p99 {q[2]:.3f}\n  histogram: {bins}")


def write_tde(out_dir: Path, s: np.ndarray, title: str = "") -> list[Path]:
    """Write ``tde_scale.json`` (summary + histogram) and ``tde_scale.png`` under ``out_dir``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    edges, counts = histogram(s)
    atomic_write_json(out_dir / JSON_FILE, {**summarize_tde(s), "edges": edges, "counts": counts})
    fig, ax = plt.subplots(figsize=(5, 3))
    ax.bar(range(len(counts)), counts, width=0.9)
    ax.set_xticks(range(len(counts)), [f"{e:.2f}" if e > 0 else ("<=0" if i == 0 else "0") for i, e in enumerate(edges[:-1])],
                  rotation=60, fontsize=7)
    ax.set_yscale("log")
    ax.set_xlabel("TDE scale s (bin start)")
    ax.set_ylabel("steps")
    ax.set_title(title or "per-step TDE scale at evaluation", fontsize=8)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
    plt.close(fig)
    atomic_write_bytes(out_dir / PNG_FILE, buf.getvalue())
    return [out_dir / JSON_FILE, out_dir / PNG_FILE]
