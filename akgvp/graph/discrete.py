"""The discrete zone graph of HOZ (and the ImageNet / one-hot ablation rows).

Points are states (not positions): each state's 22-d one-hot presence vector of the goal
categories it sees. K-means per scene into M zones, node = per-zone vote count normalised
(mean presence vector = how often each category is seen from the zone's states), the same
eq.-3 edges (states at the same position are at distance 0), the same Kuhn-Munkres merge.
States that see nothing are handled as positions are in the continuous graph (left out of
K-means, zone of the nearest clustered state).

The controller follows HOZ's rules (DESIGN.md): the current zone's node moves as
``z <- lambda obs + (1 - lambda) z`` (eq. 4 again, only when something is seen), target zone =
the node with the largest entry of the target category in the initial graph, sub-goal = first
hop of Dijkstra on min-max normalised -log(edge), f_gra = GCN output at the sub-goal.
"""

from __future__ import annotations

import numpy as np
from torch import Tensor

from ..constants import CATEGORIES
from ..scenes.contract import Scene
from .controller import HighLevelController, State
from .observe import Detector, ground_truth_detector
from .zones import RoomZones, cluster_room


def presence_vectors(scene: Scene, detector: Detector | None = None) -> np.ndarray:
    """``(N, 22)`` float32 one-hot presence of each goal category in each state's view."""
    return np.asarray((detector or ground_truth_detector)(scene), dtype=np.float32)


def discrete_room(scene: Scene, m: int, epsilon: float, seed: int, detector: Detector | None = None) -> RoomZones:
    """HOZ zones of one scene over its states."""
    pres = presence_vectors(scene, detector)
    point_position = np.arange(scene.n_states) // (scene.n_states // scene.n_positions)
    return cluster_room(scene.name, scene.room_type, np.asarray(scene.positions), point_position,
                        pres, pres.sum(1) > 0, m, epsilon, seed)


class DiscreteHighLevelController(HighLevelController):
    """HOZ's controller on discrete graphs (D = 22). ``target_feature`` is the target's one-hot
    (B, 22) (any non-negative weighting works: the target zone is ``argmax_m nodes0[m] . t``);
    ``observed`` is the (B, 22) presence vector of the current view."""

    kind = "discrete"
    normalise_costs = True

    def target_zone(self, nodes0: Tensor, target_feature: Tensor) -> Tensor:
        """``(B, M, 22), (B, 22) -> (B,)``: the node with the largest entry of the target."""
        return (nodes0 * target_feature.to(nodes0.dtype).unsqueeze(1)).sum(-1).argmax(1)

    def forward_visible(self, state: State, visible: Tensor) -> tuple[Tensor, State, dict[str, Tensor]]:
        """:meth:`forward` from the (B, 22) bool visible vector alone."""
        if visible.shape[-1] != len(CATEGORIES):
            raise ValueError(f"visible must be (B, {len(CATEGORIES)}), got {tuple(visible.shape)}")
        obs = visible.to(self.nodes0.dtype)
        return self.forward(state, obs, obs.sum(-1) > 0)
