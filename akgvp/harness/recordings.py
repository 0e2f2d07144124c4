"""Rerun recordings every evaluated run logs by default (the MLflow UI shows them per run), and
the rule that picks Figure 3's episodes — one rule for both, so the recordings in MLflow are the
episodes of the figure.

The rule (:func:`figure3_episodes`): for each room type of :data:`FIGURE3_ROOM_TYPES` (kitchen,
living room, bedroom, in that order: three rooms, as the paper's Figure 3), the **first** episode
of that room type in the run's evaluation list (``test`` for Table I, ``zeroshot-test`` for Table
II); a room type the list lacks is skipped. Not chosen by hand and not by outcome: the lists are
fixed (``akgvp episodes build``), so every row and seed records the same starts and targets.
The evaluation itself records them (``evaluate(..., record=)``), so a recorded episode is exactly
the one counted in the metrics; the ``.rrd`` goes to ``<run>/eval/rerun/<list>-ep<i>-<j>-<k>.rrd``
and from there, with the run's other artifacts, to MLflow (``rerun/``).
"""

from __future__ import annotations

from pathlib import Path

from ..constants import room_type_of
from ..rl.config import RunConfig

#: Room types of Figure 3's rows, in order (three rooms, as the paper's figure).
FIGURE3_ROOM_TYPES: tuple[str, ...] = ("kitchen", "living_room", "bedroom")
#: The rule in words (the figure's caption and the docs quote it).
FIGURE3_RULE = ("episodes: the first of each room type (kitchen, living room, bedroom) in the evaluation list; "
                "seed: the spec's first")


def figure3_episodes(scenes: list[str]) -> tuple[int, ...]:
    """Indices into an evaluation list (given as its episodes' scene names, in list order) of the
    first episode of each room type of :data:`FIGURE3_ROOM_TYPES`."""
    rooms = [room_type_of(s) for s in scenes]
    return tuple(rooms.index(rt) for rt in FIGURE3_ROOM_TYPES if rt in rooms)


def record_episodes(cfg: RunConfig) -> tuple[int, ...]:
    """:func:`figure3_episodes` of ``cfg``'s evaluation list (empty when the list is absent or not
    a list of episodes: the evaluation, which opens the same file, then reports it itself)."""
    from ..envs.episodes import SPLIT_FILES, load_episodes
    from ..errors import InputError
    from ..rl.context import run_paths

    file = Path(run_paths(cfg).episodes) / SPLIT_FILES[cfg.eval.episodes]
    try:
        return figure3_episodes([e.scene for e in load_episodes(file)]) if file.is_file() else ()
    except InputError:
        return ()


def recording_path(cfg: RunConfig, eval_dir: Path, episodes: tuple[int, ...]) -> Path:
    return Path(eval_dir) / "rerun" / f"{cfg.eval.episodes}-ep{'-'.join(map(str, episodes))}.rrd"


def evaluate_recorded(evaluate, checkpoint: Path, cfg: RunConfig, eval_dir: Path):
    """``evaluate(checkpoint, cfg, eval_dir, record=<Figure 3's episodes>)``, then write the traces
    it kept to :func:`recording_path` (nothing when the backend kept none), drawn on the world and
    feature store the evaluation stepped (reopened only when a backend hands back neither)."""
    from ..viz.runs import record_traces

    episodes = record_episodes(cfg)
    ev = evaluate(checkpoint, cfg, eval_dir, record=list(episodes))
    traces = getattr(ev, "traces", None) or []
    if traces:
        record_traces(cfg, traces, recording_path(cfg, eval_dir, episodes),
                      world=getattr(ev, "world", None), store=getattr(ev, "store", None))
    return ev
