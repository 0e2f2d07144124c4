"""The high-level controller (paper III-C): current zone, eq.-4 adaptation, target zone,
max-product sub-goal, GCN graph feature f_gra. Fully vectorised over the batch.

Per room type r (index into ROOM_TYPES) it holds, as buffers: the initial nodes ``nodes0 (R, M, D)``,
the eq.-3 edges ``edges (R, M, M)``, their normalised adjacency ``adj_hat (R, M, M)`` and the
next-hop table ``next_hop (R, M, M)`` (edges are fixed during an episode, so planning is a lookup).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import torch
from torch import Tensor, nn

from ..constants import ROOM_TYPES
from ..errors import InputError
from ..replay import Recorded
from .adapt import GraphAdaptation
from .artifact import KnowledgeGraph
from .gcn import GCN, normalized_adjacency
from .planner import next_hop_table

State = dict[str, Tensor]


def stack_graphs(graphs: Mapping[str, KnowledgeGraph]) -> tuple[np.ndarray, np.ndarray]:
    """``(R, M, D)`` nodes and ``(R, M, M)`` edges in ROOM_TYPES order (all four required)."""
    missing = [rt for rt in ROOM_TYPES if rt not in graphs]
    if missing:
        raise InputError(None, "graphs", f"a knowledge graph for every room type {ROOM_TYPES}", f"missing {missing}")
    shapes = {(graphs[rt].nodes.shape, graphs[rt].edges.shape) for rt in ROOM_TYPES}
    if len(shapes) != 1:
        raise InputError(None, "graphs", "the same M and D in every room type", sorted(shapes))
    nodes = np.stack([np.asarray(graphs[rt].nodes, dtype=np.float32) for rt in ROOM_TYPES])
    edges = np.stack([np.asarray(graphs[rt].edges, dtype=np.float32) for rt in ROOM_TYPES])
    return nodes, edges


class HighLevelController(Recorded, nn.Module):
    """AKGVP's high-level controller over continuous zone graphs.

    - ``Z_T``: the node of the *initial* graph with the highest cosine similarity to f_obj(g)
      (so an unseen category still finds the zone whose features resemble it).
    - ``Z_C``: the node of the current (adapted, before this step's update) graph nearest in
      Euclidean distance to the observed view feature f_(x_t,z_t) -- K-means zones are the
      Euclidean Voronoi cells of their centres. When the view sees no goal object (zero
      feature) Z_C keeps its previous value and the graph is not updated. Before the first
      informative view Z_C = Z_T.
    - eq. 4 moves node Z_C by lambda (trainable, ``lambda_init``, HOZ: 0.005).
    - ``Z_S = next_hop[Z_C, Z_T]`` on the max-product path (Z_S = Z_T when Z_C = Z_T).
    - ``f_gra`` = GCN(adapted nodes, fixed edges) at Z_S.

    (AKGVP-CI's kappa is L-sTDE's Dirichlet surprise, :class:`akgvp.policy.akgvp.AKGVPCI`; the
    controller does not compute one.)

    The ``nodes`` state keeps its autograd history so lambda is trained through the steps of a
    rollout; detach the state between rollouts like any recurrent state. While acting
    (:mod:`akgvp.replay`) each step is recorded, so the learner's recompute gets f_gra of the whole
    rollout from :meth:`sequence` in one pass.
    """

    kind = "continuous"
    #: HOZ min-max normalises -log(edge) before Dijkstra; AKGVP maximises the product exactly.
    normalise_costs = False

    def __init__(self, graphs: Mapping[str, KnowledgeGraph], *, lambda_init: float = 0.005,
                 gcn_layers: int = 1):
        super().__init__()
        nodes, edges = stack_graphs(graphs)
        hops = np.stack([next_hop_table(e, self.normalise_costs) for e in edges])
        edges_t = torch.from_numpy(edges)
        self.register_buffer("nodes0", torch.from_numpy(nodes))
        self.register_buffer("edges", edges_t)
        self.register_buffer("adj_hat", normalized_adjacency(edges_t))
        self.register_buffer("next_hop", torch.from_numpy(hops))
        self.adapt = GraphAdaptation(lambda_init)
        self.gcn = GCN(nodes.shape[-1], gcn_layers)

    @property
    def n_zones(self) -> int:
        return int(self.nodes0.shape[1])

    @property
    def dim(self) -> int:
        return int(self.nodes0.shape[2])

    def target_zone(self, nodes0: Tensor, target_feature: Tensor) -> Tensor:
        """``(B, M, D), (B, D) -> (B,)``: node most similar (cosine) to the target's feature."""
        with torch.no_grad():
            sim = nn.functional.cosine_similarity(nodes0, target_feature.to(nodes0.dtype).unsqueeze(1), dim=-1)
            return sim.argmax(1)

    @staticmethod
    def nearest_zone(nodes: Tensor, observed: Tensor) -> Tensor:
        """``(B, M, D), (B, D) -> (B,)``: node nearest (Euclidean) to the observed feature."""
        with torch.no_grad():  # an argmin: nothing to differentiate, so nothing for autograd to record
            d = nodes - observed.to(nodes.dtype).unsqueeze(1)
            return (d * d).sum(-1).argmin(1)  # d * d: what pow(2) computes, in one cheaper pass

    def initial_state(self, room_type: Tensor, target_feature: Tensor) -> State:
        """Fresh episode state: ``nodes (B, M, D)`` = the initial graph of each row's room type,
        ``room_type``, ``target_zone``, ``current_zone`` ``(B,)`` long."""
        rt = room_type.long().to(self.nodes0.device)
        nodes0 = self.nodes0[rt]
        zt = self.target_zone(nodes0, target_feature.to(nodes0.device))
        return {"nodes": nodes0.clone(), "room_type": rt, "target_zone": zt, "current_zone": zt.clone()}

    def forward(self, state: State, observed: Tensor, has_object: Tensor) -> tuple[Tensor, State, dict[str, Tensor]]:
        """One step: ``observed (B, D)`` f_(x_t,z_t), ``has_object (B,)`` bool ->
        ``f_gra (B, D)``, the new state, info ``current_zone, subgoal_zone, target_zone (B,)``
        long."""
        if self.replaying:  # a step-by-step recompute: computed here again
            self.take(observed.shape[0])
        nodes_in, rt, zt = state["nodes"], state["room_type"], state["target_zone"]
        has = has_object.bool()
        zc = torch.where(has, self.nearest_zone(nodes_in, observed), state["current_zone"])
        observed = observed.to(nodes_in.dtype)
        nodes = self.adapt(nodes_in, zc, observed, has)
        zs = self.next_hop[rt, zc, zt]
        if self.acting:
            self.record(zc, has, observed, nodes_in, nodes, rt, zs)
        f_gra = self.gcn.node_output(nodes, self.adj_hat[rt].to(nodes.dtype), zs)
        new_state = {"nodes": nodes, "room_type": rt, "target_zone": zt, "current_zone": zc}
        info = {"current_zone": zc, "subgoal_zone": zs, "target_zone": zt}
        return f_gra, new_state, info

    def sequence(self, keep: Tensor) -> Tensor:
        """f_gra ``(T*B, D)`` at every step of the rollout being replayed (time-major rows), with
        gradients for lambda (through eq. 4 over the steps) and the GCN; ``keep (T, B)`` bool is
        False where a step started an episode (its graph was reset)."""
        if not self.replaying:
            raise RuntimeError("HighLevelController.sequence replays an acting pass: call it inside Recording.replaying")
        items = self.take(keep.numel())
        zc, has, observed, rt, zs = (torch.stack([it[k] for it in items]) for k in (0, 1, 2, 5, 6))
        b = keep.shape[1]
        rows = torch.arange(b, device=zc.device)
        moved_from = torch.stack([it[3][rows, it[0]] for it in items])
        nodes = self.adapt.sequence([it[4] for it in items], moved_from, zc, observed, has, keep)
        rt, zs = rt.view(-1), zs.view(-1)
        return self.gcn.node_output(nodes.view(-1, *nodes.shape[2:]), self.adj_hat[rt].to(nodes.dtype), zs)
