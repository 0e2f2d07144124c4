"""What one evaluated episode leaves behind: enough to replay it in Rerun or a figure."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class EpisodeTrace:
    """One episode, step by step. T = number of actions taken (Done included).

    ``states`` has T+1 entries (the start state, then the state after each action), all local
    to ``scene``. Per-step arrays have T rows.
    """

    scene: str
    target: str
    states: list[int]
    actions: list[int]
    #: ``(T, 6)`` action probabilities the navigator gave at each step.
    probs: np.ndarray
    #: ``(T,)`` critic value at each step.
    values: np.ndarray
    #: ``(T,)`` reward received after each action.
    rewards: np.ndarray
    success: bool
    navigator: str = ""
    #: Optional ``(T,)`` current zone Z_C and sub-goal zone Z_S (graph navigators only).
    current_zone: np.ndarray | None = None
    subgoal_zone: np.ndarray | None = None
    target_zone: int | None = None
    extra: dict = field(default_factory=dict)
