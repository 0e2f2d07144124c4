"""Failure modes of an episode read from its trace (paper Fig. 3: "spinning in circles, getting
stuck by obstacles, or repetitive small-scale rotations", and L-sTDE's "premature stops")."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from ..constants import ACTIONS, DONE
from ..envs.trace import EpisodeTrace
from ..fields import Int
from ..scenes.grid import split_state

MOVE_AHEAD = ACTIONS.index("MoveAhead")
ROTATE = (ACTIONS.index("RotateLeft"), ACTIONS.index("RotateRight"))


class FailureRules(BaseModel):
    """Thresholds of the failure detectors (the paper gives none; these are this project's)."""

    model_config = ConfigDict(extra="forbid")

    spin_rotations: Int = Field(8, ge=2, description="Consecutive rotations in place that count as spinning (8 x 45 deg = one full turn).")
    stuck_failed_moves: Int = Field(3, ge=1, description="Failed MoveAhead actions (state unchanged) in a row, ignoring look actions, that count as stuck.")


@dataclass(frozen=True)
class Failure:
    """One detected failure: ``kind`` in spinning | stuck | premature-stop | timeout, the step
    index ``step`` (0..T-1) where it was detected, and the local ``state`` the agent was in."""

    kind: str
    step: int
    state: int


def _runs(flags: np.ndarray, min_len: int) -> list[int]:
    """Step index at which each run of ``True`` in ``flags (T,)`` reaches ``min_len``."""
    out, length = [], 0
    for t, f in enumerate(flags):
        length = length + 1 if f else 0
        if length == min_len:
            out.append(t)
    return out


def _stuck_steps(actions: np.ndarray, states: np.ndarray, need: int) -> list[int]:
    """Steps where the ``need``-th failed MoveAhead in a row happens (look actions do not reset)."""
    out, count = [], 0
    for t, a in enumerate(actions):
        if a == MOVE_AHEAD:
            count = count + 1 if states[t + 1] == states[t] else 0
            if count == need:
                out.append(t)
        elif a != ACTIONS.index("LookUp") and a != ACTIONS.index("LookDown"):
            count = 0
    return out


def detect_failures(trace: EpisodeTrace, rules: FailureRules | None = None) -> list[Failure]:
    """All failures of ``trace`` in step order. A successful episode can still spin or get stuck
    on the way; premature-stop (Done without success) and timeout (no Done) end failed ones."""
    rules = rules or FailureRules()
    actions = np.asarray(trace.actions, dtype=np.int64)
    states = np.asarray(trace.states, dtype=np.int64)
    if len(states) != len(actions) + 1:
        raise ValueError(f"trace has {len(states)} states for {len(actions)} actions (expected T+1)")
    pos = split_state(states)[0]
    in_place = np.isin(actions, ROTATE) & (pos[1:] == pos[:-1])
    found = [Failure("spinning", t, int(states[t + 1])) for t in _runs(in_place, rules.spin_rotations)]
    found += [Failure("stuck", t, int(states[t + 1])) for t in _stuck_steps(actions, states, rules.stuck_failed_moves)]
    if not trace.success and len(actions):
        last = len(actions) - 1
        kind = "premature-stop" if actions[-1] == DONE else "timeout"
        found.append(Failure(kind, last, int(states[-1])))
    return sorted(found, key=lambda f: (f.step, f.kind))


def marks(failures: list[Failure]) -> list[tuple[int, str]]:
    """One mark per position: ``(a local state there, "stuck x2, premature-stop")`` in first-seen
    order, so failures at the same spot share one marker and one label."""
    by_pos: dict[int, dict[str, int]] = {}
    state_of: dict[int, int] = {}
    for f in failures:
        p = int(split_state(f.state)[0])
        state_of.setdefault(p, f.state)
        kinds = by_pos.setdefault(p, {})
        kinds[f.kind] = kinds.get(f.kind, 0) + 1
    return [(state_of[p], ", ".join(k if n == 1 else f"{k} x{n}" for k, n in kinds.items())) for p, kinds in by_pos.items()]
