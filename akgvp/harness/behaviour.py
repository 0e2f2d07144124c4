"""How each row's test episodes went: the behaviour summary beside each table.

``table<N>-<family>-behaviour.{md,csv}``: per row, mean ± std over seeds (primary reading, actions
sampled) of SR on near episodes (shortest path <= 3 moves) and far ones (>= 4 moves, the released
"L* >= 5" bucket), the mean episode length, the share of episodes ended by a Done without the
target, the share ended by the step limit, and the share of each action among all actions taken.
Every number is a run's logged evaluation metric (:func:`akgvp.envs.metrics.behaviour`), read back
through the table (:func:`akgvp.harness.tables.build`), so the summary and the table are of the
same runs.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from ..constants import ACTIONS
from ..io import atomic_write_bytes
from .tables import Table, cell, row_label

#: Printed column -> metric of :data:`akgvp.harness.tables.BEHAVIOUR`.
COLUMNS: dict[str, str] = {
    "SR, L* <= 3 moves": "SR_near", "SR, L* >= 4 moves": "SR_far", "mean length": "mean_length",
    "Done without target": "done_without_target", "step limit": "step_limit",
    **{a: f"action_{i}" for i, a in enumerate(ACTIONS)},
}


def frame(t: Table) -> pd.DataFrame:
    """One row per table row: seeds and the :data:`COLUMNS` cells (% but the length, in actions)."""
    out = []
    for v, (_, s) in zip(t.spec.variants, t.stats.iterrows(), strict=True):
        row = {"Navigator": row_label(v), "Seeds": str(s["n"])}
        for name, m in COLUMNS.items():
            row[name] = cell(s[f"{m}_mean"], s[f"{m}_std"], m, s["n"])
        out.append(row)
    return pd.DataFrame(out)


def _header(t: Table) -> list[str]:
    keep = ("world", "profile", "weights", "detector", "budget", "departures", "seeds", "commit", "runs")
    return [f"Table {t.spec.table} ({t.spec.family}): how the test episodes went, actions sampled (the primary reading)",
            *(f"{k}: {t.provenance[k]}" for k in keep if k in t.provenance),
            "units: every column in % of episodes (SR, Done without target, step limit) or of actions taken "
            "(the action columns), but 'mean length' in actions per episode; mean ± sample std over seeds"]


def write(t: Table, out_dir: str | Path) -> list[Path]:
    """Write ``table<N>-<family>-behaviour.md`` and ``.csv`` under ``out_dir``."""
    df, head = frame(t), _header(t)
    stem = Path(out_dir) / f"table{t.spec.table}-{t.spec.family}-behaviour"
    cols = list(df.columns)
    md = [f"# {head[0]}", "", *(f"- {h}" for h in head[1:]), "",
          "| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|",
          *("| " + " | ".join(str(x) for x in r) + " |" for r in df.itertuples(index=False))]
    files = {stem.with_suffix(".md"): "\n".join(md) + "\n",
             stem.with_suffix(".csv"): "".join(f"# {h}\n" for h in head) + df.to_csv(index=False)}
    for p, text in files.items():
        atomic_write_bytes(p, text.encode())
    return list(files)
