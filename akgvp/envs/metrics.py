"""Evaluation metrics as pure functions (paper IV-A "Evaluations"; SAVN/HOZ public code).

Path lengths are counted in actions, consistently on both sides of SPL:

- ``L*`` = the fewest moving actions from the start to a state where a target instance is
  visible (``Scene.distances``), **plus one for Done**: the shortest successful episode.
- ``L``  = every action the agent took, Done included (a timed-out episode has ``L`` = limit).

The "L* >= 5" subset of the tables uses the move count ``shortest >= 5`` (SAVN's
``best_path_length`` convention, which does not count Done).
"""

from __future__ import annotations

import numpy as np


def success(done_called: np.ndarray, target_visible: np.ndarray) -> np.ndarray:
    """Success = Done was chosen while an instance of the target category is visible (1.5 m)."""
    return np.asarray(done_called, dtype=bool) & np.asarray(target_visible, dtype=bool)


def spl(succeeded: np.ndarray, shortest_moves: np.ndarray, length: np.ndarray) -> np.ndarray:
    """Success weighted by path length (Anderson et al. 2018): ``S * L* / max(L, L*)``.

    ``shortest_moves`` excludes Done (it is added here: ``L* = shortest_moves + 1``); ``length``
    counts every action taken including Done.
    """
    l_star = np.asarray(shortest_moves, dtype=np.float64) + 1.0
    length = np.asarray(length, dtype=np.float64)
    return np.asarray(succeeded, dtype=np.float64) * l_star / np.maximum(length, l_star)


def dts(final_distance: np.ndarray) -> np.ndarray:
    """Distance to success: ``max(d - 1.0, 0)`` with ``d`` the xz distance (m) from the final
    position to the nearest instance of the target (HOZ/L-sTDE public code)."""
    return np.maximum(np.asarray(final_distance, dtype=np.float64) - 1.0, 0.0)


def summarize(succeeded: np.ndarray, shortest_moves: np.ndarray, length: np.ndarray,
              final_distance: np.ndarray) -> dict[str, float]:
    """SR, SPL, DTS (all episodes) and SR_L5, SPL_L5 (episodes with ``shortest_moves >= 5``).

    SR and SPL are fractions in [0, 1]; tables print them as percentages like the paper.
    """
    s = np.asarray(succeeded, dtype=bool)
    sp = spl(s, shortest_moves, length)
    d = dts(final_distance)
    long = np.asarray(shortest_moves) >= 5
    out = {"SR": float(s.mean()), "SPL": float(sp.mean()), "DTS": float(d.mean()), "episodes": float(len(s))}
    out["SR_L5"] = float(s[long].mean()) if long.any() else float("nan")
    out["SPL_L5"] = float(sp[long].mean()) if long.any() else float("nan")
    return out
