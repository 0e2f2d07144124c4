"""``shortest-path-gated``: the diagnostic row "Shortest path + Done gate" (ours, not a row of the
paper) — the ceiling of what a navigator can reach with the run's detector.

It knows the world: from its state it walks a shortest path to the nearest *success state* of
its target (a state from which an instance is visible, the success rule of the environment),
and there calls Done if the detector reports the target (``Obs.visible``, the same report every
Done gate reads). Where the detector does not report it, that state is crossed off and the walk
goes on to the nearest success state not yet crossed off; with none left it turns in place
until the step limit (a Done there, on a success state, would count as a success). With the
oracle detector it succeeds in every reachable episode by construction; with the learned
detector its SR is what perfect navigation gets from that detector. Together with "Random walk
+ Done gate" (the same gate, no navigation) it brackets the gated rows.
"""

from __future__ import annotations

import numpy as np
import torch

from ...constants import ACTIONS, DONE
from ..base import InputDims, NavigatorOptions, NavOutput, Obs, State, register_navigator
from .uniform import DONE_LOGIT, RandomNavigator

ROTATE_LEFT: int = ACTIONS.index("RotateLeft")

#: Success states one episode can cross off (more is never needed in an episode of <= 200 steps).
MAX_CROSSED: int = 64


def distance_to(transitions: np.ndarray, goals: np.ndarray, lo: int, hi: int) -> np.ndarray:
    """``(hi - lo,)`` fewest moving actions from each state of one scene (global states
    ``lo..hi-1``, ``transitions (G, 5)`` global) to any of ``goals`` (global), ``inf`` where none
    is reachable: value iteration ``d = min(d, 1 + min_a d[next(s, a)])`` to its fixed point."""
    nxt = transitions[lo:hi] - lo
    d = np.full(hi - lo, np.inf)
    d[np.asarray(goals, dtype=np.int64) - lo] = 0.0
    while True:
        new = np.minimum(d, d[nxt].min(1) + 1.0)
        if np.array_equal(new, d):
            return d
        d = new


@register_navigator
class ShortestPathGated(RandomNavigator):
    """Walks shortest paths through its target's success states, nearest first, and calls Done
    at the first one where the detector reports the target (module docstring).

    Reads ``Obs.state`` (global state), ``Obs.target`` and ``Obs.visible``, and the world the
    rows run in (:meth:`bind_world`, called by the episode loops). Logits ``(B, 6)``: +30 for the
    chosen action, -30 elsewhere, so the sampled and the argmax readings coincide. State:
    ``crossed (B, 64)`` the success states crossed off in the episode (-1 = free slot). Nothing
    is learnt (the zero anchor of :class:`RandomNavigator`)."""

    name = "shortest-path-gated"
    Options = NavigatorOptions

    def __init__(self, dims: InputDims, opts: NavigatorOptions, **_context):
        super().__init__(dims, opts)
        self.world = None
        self._cache: dict[tuple[int, int, tuple[int, ...]], np.ndarray] = {}

    def bind_world(self, world) -> None:
        if world is not self.world:
            self.world, self._cache = world, {}

    def initial_state(self, obs: Obs) -> State:
        return {"crossed": torch.full((obs.batch_size, MAX_CROSSED), -1, dtype=torch.int64)}

    def step(self, obs: Obs, state: State) -> NavOutput:
        if self.world is None or obs.state is None:
            raise ValueError("shortest-path-gated needs the world (bind_world) and Obs.state")
        crossed = state["crossed"].clone()
        g = obs.state.cpu().numpy()
        target = obs.target.cpu().numpy()
        reported = obs.visible.gather(1, obs.target.view(-1, 1))[:, 0].cpu().numpy()
        actions = np.empty(len(g), dtype=np.int64)
        for i in range(len(g)):
            actions[i] = self._decide(int(g[i]), int(target[i]), bool(reported[i]), crossed[i])
        logits = torch.full((len(g), self.n_actions), -DONE_LOGIT)
        logits[torch.arange(len(g)), torch.from_numpy(actions)] = DONE_LOGIT
        out = super().step(obs, state)
        return NavOutput(logits + out.logits, out.value, {"crossed": crossed})

    def _decide(self, g: int, target: int, reported: bool, crossed: torch.Tensor) -> int:
        """One row's action; crosses ``g`` off (in place) at an unreported success state."""
        w = self.world
        if w.category_visible[g, target]:
            if reported:
                return DONE
            free = (crossed < 0).nonzero()
            if len(free) and not bool((crossed == g).any()):
                crossed[int(free[0])] = g
        scene = int(w.scene_of_state[g])
        lo, hi = int(w.offsets[scene]), int(w.offsets[scene + 1])
        d = self._distances(scene, target, tuple(sorted(int(c) for c in crossed if c >= 0)), lo, hi)
        ahead = d[w.transitions[g] - lo]
        if not np.isfinite(ahead.min()):
            return ROTATE_LEFT  # every success state crossed off: turn until the step limit (a Done here would count)
        return int(ahead.argmin())

    def _distances(self, scene: int, target: int, crossed: tuple[int, ...], lo: int, hi: int) -> np.ndarray:
        key = (scene, target, crossed)
        if key not in self._cache:
            goals = lo + np.flatnonzero(self.world.category_visible[lo:hi, target])
            goals = goals[~np.isin(goals, crossed)]
            self._cache[key] = distance_to(self.world.transitions, goals, lo, hi) if len(goals) else np.full(hi - lo, np.inf)
        return self._cache[key]

