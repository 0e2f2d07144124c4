"""Rerun recordings every evaluated run logs by default (the MLflow UI shows them per run).

The fixed, stated set: episodes :data:`RECORD_EPISODES` = 0, 3 and 7 of the run's evaluation list
(the indices of the Figure 3 command in ``docs/viz.md``), those that exist in the list. They are
the same episodes for every row and seed, so two runs' recordings show one start and one target.
The evaluation itself records them (``evaluate(..., record=)``), so a recorded episode is exactly
the one counted in the metrics; the ``.rrd`` goes to ``<run>/eval/rerun/<list>-ep0-3-7.rrd`` and
from there, with the run's other artifacts, to MLflow (``rerun/``).
"""

from __future__ import annotations

from pathlib import Path

from ..rl.config import RunConfig

#: Indices into the evaluation list recorded for every run (Figure 3's documented episodes).
RECORD_EPISODES: tuple[int, ...] = (0, 3, 7)


def recording_path(cfg: RunConfig, eval_dir: Path, episodes: tuple[int, ...] = RECORD_EPISODES) -> Path:
    return Path(eval_dir) / "rerun" / f"{cfg.eval.episodes}-ep{'-'.join(map(str, episodes))}.rrd"


def evaluate_recorded(evaluate, checkpoint: Path, cfg: RunConfig, eval_dir: Path):
    """``evaluate(checkpoint, cfg, eval_dir, record=RECORD_EPISODES)``, then write the traces it
    kept to :func:`recording_path` (nothing when the backend kept none)."""
    from ..viz.runs import record_traces

    ev = evaluate(checkpoint, cfg, eval_dir, record=list(RECORD_EPISODES))
    traces = getattr(ev, "traces", None) or []
    if traces:
        record_traces(cfg, traces, recording_path(cfg, eval_dir))
    return ev
