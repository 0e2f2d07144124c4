"""Evaluation metrics as pure functions (paper IV-A "Evaluations"; SAVN/HOZ public code).

Path lengths are counted in actions, consistently on both sides of SPL:

- ``L*`` = the fewest moving actions from the start to a state where a target instance is
  visible (``Scene.distances``), **plus one for Done**: the shortest successful episode.
- ``L``  = every action the agent took, Done included (a timed-out episode has ``L`` = limit).

The "L* >= 5" subset of the tables is counted as the released code counts it
(``runners/train_util.py`` ``get_bucketed_metrics``: ``best_path_length >= 5``, where
``best_path_length = len(path)`` of networkx's shortest state path, both end states included,
i.e. moves + 1): ``shortest_moves + 1 >= 5``, i.e. **moves >= 4** (= our ``L*`` >= 5).

A second success reading (paper IV-B: "successful without discrimination if it is within a
distance of 1.5m from the goal object") is :func:`proximity_summary`, reported beside the main
one when ``eval.proximity_success`` is on (off by default).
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
    """SR, SPL, DTS (all episodes) and SR_L5, SPL_L5 (episodes with ``L* = shortest_moves + 1 >= 5``,
    the released ``best_path_length >= 5``).

    SR and SPL are fractions in [0, 1]; tables print them as percentages like the paper.
    """
    s = np.asarray(succeeded, dtype=bool)
    sp = spl(s, shortest_moves, length)
    d = dts(final_distance)
    long = long_paths(shortest_moves)
    out = {"SR": float(s.mean()), "SPL": float(sp.mean()), "DTS": float(d.mean()), "episodes": float(len(s))}
    out["SR_L5"] = float(s[long].mean()) if long.any() else float("nan")
    out["SPL_L5"] = float(sp[long].mean()) if long.any() else float("nan")
    return out


#: The released ``get_bucketed_metrics`` bucket: ``best_path_length`` (= moves + 1) >= 5.
L5_MIN_PATH: int = 5
#: Radius (m) of the second success reading (paper IV-B).
PROXIMITY_RADIUS: float = 1.5


def long_paths(shortest_moves: np.ndarray) -> np.ndarray:
    """Episodes of the "L* >= 5" subset: ``shortest_moves + 1 >= 5`` (moves >= 4), as the released
    code's ``len(path) >= 5``."""
    return np.asarray(shortest_moves) + 1 >= L5_MIN_PATH


def proximity_summary(shortest_moves: np.ndarray, length: np.ndarray, final_distance: np.ndarray,
                      radius: float = PROXIMITY_RADIUS) -> dict[str, float]:
    """The second success reading: an episode counts as successful "without discrimination" if
    it ends (Done or the step limit) with the agent within ``radius`` m (xz) of a target
    instance, whatever it sees or decides. ``SR_prox``, ``SPL_prox`` (same L* and L as SPL) and
    their L* >= 5 forms."""
    s = np.asarray(final_distance, dtype=np.float64) <= radius
    sp = spl(s, shortest_moves, length)
    long = long_paths(shortest_moves)
    out = {"SR_prox": float(s.mean()), "SPL_prox": float(sp.mean())}
    out["SR_L5_prox"] = float(s[long].mean()) if long.any() else float("nan")
    out["SPL_L5_prox"] = float(sp[long].mean()) if long.any() else float("nan")
    return out


#: The "near" bucket of :func:`behaviour`: shortest paths of at most this many moves.
NEAR_MAX_MOVES: int = 3


def behaviour(succeeded: np.ndarray, shortest_moves: np.ndarray, actions: list[np.ndarray],
              done_action: int = 5) -> dict[str, float]:
    """How the episodes ended and what was done, as fractions (a row's behaviour summary):

    - ``SR_near`` / ``SR_far``: SR on episodes whose shortest path is <= 3 moves / >= 4 moves
      (``SR_far`` is the released "L* >= 5" bucket, :func:`long_paths`);
    - ``mean_length``: actions per episode, Done included;
    - ``done_without_target``: share of episodes that end by a Done that does not succeed;
    - ``step_limit``: share that end at the step limit (their last action is not Done);
    - ``action_<i>``: share of all actions taken that are action ``i`` (0..5, ACTIONS order).

    ``actions``: per episode the ``(L,)`` actions taken."""
    s = np.asarray(succeeded, dtype=bool)
    moves = np.asarray(shortest_moves)
    near = moves <= NEAR_MAX_MOVES
    last = np.array([int(a[-1]) if len(a) else -1 for a in actions])
    taken = np.concatenate([np.asarray(a, dtype=np.int64) for a in actions]) if actions else np.zeros(0, np.int64)
    counts = np.bincount(taken, minlength=done_action + 1)[: done_action + 1]
    out = {"SR_near": float(s[near].mean()) if near.any() else float("nan"),
           "SR_far": float(s[~near].mean()) if (~near).any() else float("nan"),
           "mean_length": float(np.mean([len(a) for a in actions])) if actions else float("nan"),
           "done_without_target": float(np.mean((last == done_action) & ~s)) if len(s) else float("nan"),
           "step_limit": float(np.mean(last != done_action)) if len(s) else float("nan")}
    out.update({f"action_{i}": float(c / max(len(taken), 1)) for i, c in enumerate(counts)})
    return out
