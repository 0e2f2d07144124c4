"""Knowledge graph and high-level controller: hand-computed answers for eq. 1-4,
alignment, planning, gradients, batch independence."""

from __future__ import annotations

import itertools
import os

import networkx as nx
import numpy as np
import pytest
import torch
from test_graph_toys import grid_scene, scene_from_visibility

from akgvp.constants import CATEGORY_INDEX, ROOM_TYPES
from akgvp.errors import InputError
from akgvp.graph.adapt import GraphAdaptation
from akgvp.graph.align import match, merge, permute
from akgvp.graph.artifact import KnowledgeGraph, load_graphs, save_graphs
from akgvp.graph.build import build_graphs, continuous_room
from akgvp.graph.controller import HighLevelController
from akgvp.graph.discrete import DiscreteHighLevelController, discrete_room
from akgvp.graph.gcn import normalized_adjacency
from akgvp.graph.observe import masked_detector, position_features, view_features
from akgvp.graph.planner import next_hop_table, path_product, plan
from akgvp.graph.zones import zone_counts, zone_edges
from akgvp.scenes.contract import SceneObject
from akgvp.scenes.world import World

os.environ.setdefault("HF_HUB_OFFLINE", "1")
torch.set_num_threads(1)

F, S = CATEGORY_INDEX["Fridge"], CATEGORY_INDEX["Sink"]


def onehot_features(d: int = 22) -> np.ndarray:
    return np.eye(22, d, dtype=np.float32)


def random_unit(n: int, d: int, seed: int) -> np.ndarray:
    x = np.random.default_rng(seed).normal(size=(n, d)).astype(np.float32)
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def two_position_scene():
    """Position 0: view 0 sees Fridge + Sink, view 1 sees Sink. Position 1: views 4, 5, 6 see the Fridge."""
    objects = [SceneObject("Fridge|1|0|0", "Fridge", (1.0, 0.9, 0.0), (0.6, 1.8, 0.6)),
               SceneObject("Sink|-1|0|0", "Sink", (-1.0, 0.9, 0.0), (0.5, 0.3, 0.4))]
    vis = [[] for _ in range(32)]
    vis[0], vis[1] = [0, 1], [1]
    vis[16 + 4], vis[16 + 5], vis[16 + 6] = [0], [0], [0]
    return scene_from_visibility([[0.0, 0.0], [0.5, 0.0]], vis, objects)


def test_eq1_position_features_two_positions():
    scene = two_position_scene()
    obj = random_unit(22, 5, 0)
    feats, has = position_features(scene, obj)
    np.testing.assert_allclose(feats[0], (obj[F] + 2 * obj[S]) / 3, rtol=1e-6)
    np.testing.assert_allclose(feats[1], obj[F], rtol=1e-6)
    assert has.tolist() == [True, True]
    # one-hot features: the share of (view, category) pairs
    f1, _ = position_features(scene, onehot_features())
    assert f1[0, F] == pytest.approx(1 / 3) and f1[0, S] == pytest.approx(2 / 3) and f1[0].sum() == pytest.approx(1)


def test_eq1_position_without_objects_and_detector_seam():
    scene = two_position_scene()
    feats, has = position_features(scene, onehot_features(), detector=masked_detector(["Fridge"]))
    assert has.tolist() == [True, False]
    np.testing.assert_allclose(feats[0], np.eye(22)[S])
    assert not feats[1].any()


def test_view_features_current_view_only():
    scene = two_position_scene()
    obj = random_unit(22, 5, 1)
    vf, has = view_features(World([scene]), obj)
    assert vf.shape == (32, 5) and vf.dtype == np.float32
    np.testing.assert_allclose(vf[0], (obj[F] + obj[S]) / 2, rtol=1e-6)
    np.testing.assert_allclose(vf[1], obj[S], rtol=1e-6)
    assert has[[0, 1, 20, 21, 22]].all() and not has[2] and not vf[2].any() and has.sum() == 5


def test_eq3_edges_on_line_and_square():
    line = np.array([[0, 0], [0.5, 0], [1.0, 0], [1.5, 0]])
    e = zone_edges(line, zone_counts(np.arange(4), np.array([0, 0, 1, 1]), 4, 2), 0.5)
    np.testing.assert_allclose(e, [[1.0, 0.25], [0.25, 1.0]])
    square = np.array([[0, 0], [0.5, 0], [0, 0.5], [0.5, 0.5]])
    e = zone_edges(square, zone_counts(np.arange(4), np.array([0, 1, 1, 2]), 4, 3), 0.5)
    np.testing.assert_allclose(e, [[1, 1, 0], [1, 0.5, 1], [0, 1, 1]])


def test_eq3_counts_equal_brute_force_over_points():
    rng = np.random.default_rng(3)
    xz = rng.integers(0, 5, (7, 2)) * 0.25
    point_position = rng.integers(0, 7, 40)
    labels = rng.integers(0, 3, 40)
    e = zone_edges(xz, zone_counts(point_position, labels, 7, 3), 0.5)
    pts = xz[point_position]
    for m, n in itertools.product(range(3), repeat=2):
        a, b = pts[labels == m], pts[labels == n]
        d = (np.abs(a[:, None] - b[None]).sum(-1) <= 0.5).mean()
        assert e[m, n] == pytest.approx(d, abs=1e-6)


def test_eq4_three_node_graph_known_lambda():
    adapt = GraphAdaptation(lambda_init=0.1)
    nodes = torch.tensor([[[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]]])
    out = adapt(nodes, torch.tensor([0]), torch.tensor([[0.9, 0.1]]), torch.tensor([True]))
    np.testing.assert_allclose(out[0].detach().numpy(), [[0.99, 0.01], [0, 1], [1, 1]], atol=1e-6)
    same = adapt(nodes, torch.tensor([0]), torch.tensor([[0.9, 0.1]]), torch.tensor([False]))
    assert torch.equal(same, nodes)


def three_node_graphs(d: int = 2) -> dict[str, KnowledgeGraph]:
    nodes = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]], dtype=np.float32)[:, :d]
    edges = np.array([[1.0, 0.5, 0.0], [0.5, 1.0, 0.4], [0.0, 0.4, 1.0]], dtype=np.float32)
    return {rt: KnowledgeGraph(rt, nodes * (i + 1), edges) for i, rt in enumerate(ROOM_TYPES)}


def test_controller_step_by_hand():
    ctl = HighLevelController(three_node_graphs(), lambda_init=0.1)
    state = ctl.initial_state(torch.tensor([0]), torch.tensor([[0.0, 1.0]]))  # target ~ node 1
    assert state["target_zone"].item() == 1 and state["nodes"].shape == (1, 3, 2)
    f_gra, state, info = ctl(state, torch.tensor([[0.9, 0.1]]), torch.tensor([True]))
    assert info["current_zone"].item() == 0 and info["subgoal_zone"].item() == 1
    np.testing.assert_allclose(state["nodes"][0].detach().numpy(), [[0.99, 0.01], [0, 1], [1, 1]], atol=1e-6)
    adj = normalized_adjacency(ctl.edges[0])
    expected = torch.relu(adj @ state["nodes"][0] @ ctl.gcn.layers[0].weight.T)[1]
    torch.testing.assert_close(f_gra[0], expected)
    _, state2, info2 = ctl(state, torch.zeros(1, 2), torch.tensor([False]))  # nothing seen
    assert info2["current_zone"].item() == 0 and torch.equal(state2["nodes"], state["nodes"])


def test_target_zone_is_initial_graph_cosine_and_unseen_category():
    """An unseen category finds the zone whose feature resembles it (zero-shot, Table II)."""
    obj = random_unit(22, 16, 5)
    bowl, plate = CATEGORY_INDEX["Bowl"], CATEGORY_INDEX["Plate"]
    obj[bowl] = obj[plate] + 0.3 * obj[bowl]
    nodes = np.stack([obj[CATEGORY_INDEX[c]] for c in ("Sink", "Plate", "Television", "Chair")])
    edges = np.full((4, 4), 0.3, dtype=np.float32)
    graphs = {rt: KnowledgeGraph(rt, nodes.astype(np.float32), edges) for rt in ROOM_TYPES}
    ctl = HighLevelController(graphs)
    st = ctl.initial_state(torch.zeros(1, dtype=torch.long), torch.from_numpy(obj[[bowl]]))
    assert st["target_zone"].item() == 1


def test_alignment_recovers_known_permutation():
    rng = np.random.default_rng(7)
    nodes = random_unit(8, 32, 7)
    edges = rng.uniform(0, 1, (8, 8)).astype(np.float32)
    edges = (edges + edges.T) / 2
    perm = rng.permutation(8)
    shuffled = (nodes[perm] + 0.01 * rng.normal(size=nodes.shape)).astype(np.float32), edges[np.ix_(perm, perm)]
    found = match(nodes, shuffled[0])
    np.testing.assert_array_equal(perm[found], np.arange(8))
    back_nodes, back_edges = permute(*shuffled, found)
    np.testing.assert_allclose(back_edges, edges)
    merged_nodes, merged_edges, perms = merge([(nodes, edges), shuffled])
    np.testing.assert_allclose(merged_edges, edges, atol=1e-6)
    np.testing.assert_allclose(merged_nodes, nodes, atol=0.02)
    np.testing.assert_array_equal(perms[1], found)


@pytest.mark.parametrize("seed", range(6))
def test_planner_matches_brute_force_simple_paths(seed):
    rng = np.random.default_rng(seed)
    m = 7
    e = rng.uniform(0.01, 1, (m, m)) * (rng.uniform(size=(m, m)) < 0.5)
    e = np.triu(e, 1)
    e = e + e.T + np.diag(rng.uniform(size=m))
    hop = next_hop_table(e)
    g = nx.Graph([(a, b) for a in range(m) for b in range(a + 1, m) if e[a, b] > 0])
    g.add_nodes_from(range(m))
    for c, t in itertools.product(range(m), repeat=2):
        path = plan(hop, c, t)
        if c == t:
            assert path == [c] and hop[c, t] == t
            continue
        paths = list(nx.all_simple_paths(g, c, t))
        if not paths:
            assert path == [c, t]
            continue
        best = max(paths, key=lambda p: path_product(e, p))
        assert path == best, (c, t, path, best)
        assert path_product(e, path) == pytest.approx(path_product(e, best))


def test_gradients_reach_lambda_and_gcn():
    ctl = HighLevelController(three_node_graphs(), lambda_init=0.1, gcn_layers=2)
    with torch.no_grad():  # positive weights on non-negative nodes: every ReLU is active
        for layer in ctl.gcn.layers:
            layer.weight.copy_(torch.tensor([[1.0, 0.2], [0.3, 1.0]]))
    state = ctl.initial_state(torch.tensor([0, 2]), torch.tensor([[0.0, 1.0], [0.0, 1.0]]))
    obs = torch.tensor([[0.9, 0.1], [0.0, 0.8]])
    for _ in range(2):
        f_gra, state, _ = ctl(state, obs, torch.tensor([True, True]))
    f_gra.sum().backward()
    assert ctl.adapt.lam.grad is not None and ctl.adapt.lam.grad.abs() > 0
    for layer in ctl.gcn.layers:
        assert layer.weight.grad is not None and layer.weight.grad.abs().sum() > 0


def test_batch_rows_are_independent():
    torch.manual_seed(0)
    graphs = {rt: KnowledgeGraph(rt, random_unit(5, 8, i), np.full((5, 5), 0.2, np.float32) + np.eye(5, dtype=np.float32) * 0.5)
              for i, rt in enumerate(ROOM_TYPES)}
    ctl = HighLevelController(graphs, lambda_init=0.3)
    rt = torch.tensor([0, 1, 3, 0])
    tgt = torch.from_numpy(random_unit(4, 8, 9))
    obs = [torch.from_numpy(random_unit(4, 8, 10 + t)) for t in range(3)]
    has = [torch.tensor([True, False, True, True]), torch.tensor([True, True, False, True]), torch.ones(4, dtype=torch.bool)]
    state = ctl.initial_state(rt, tgt)
    for o, h in zip(obs, has, strict=True):
        full, state, info = ctl(state, o, h)
    for b in range(4):
        st = ctl.initial_state(rt[[b]], tgt[[b]])
        for o, h in zip(obs, has, strict=True):
            one, st, info1 = ctl(st, o[[b]], h[[b]])
        torch.testing.assert_close(one[0], full[b])
        torch.testing.assert_close(st["nodes"][0], state["nodes"][b])
        assert info1["subgoal_zone"].item() == info["subgoal_zone"][b].item()


def test_zones_of_a_room_follow_the_objects():
    scene = grid_scene("FloorPlan1", "kitchen", 6, 3, [("Sink", -0.5, 0.5), ("Fridge", 3.0, 0.5)])
    room = continuous_room(scene, onehot_features(), 2, 0.5, seed=0)
    pz = room.position_zones()
    sink_zone = int(np.argmax(room.nodes[:, S]))
    fridge_zone = int(np.argmax(room.nodes[:, F]))
    assert sink_zone != fridge_zone
    west = np.asarray(scene.positions)[:, 0] < 0.75
    assert (pz[west] == sink_zone).all() and (pz[np.asarray(scene.positions)[:, 0] > 1.75] == fridge_zone).all()
    assert room.sizes.sum() == scene.n_positions and room.clustered.sum() < scene.n_positions


def test_small_rooms_cluster_every_point_and_too_small_is_input_error():
    room = continuous_room(two_position_scene(), onehot_features(), 2, 0.5, seed=0)  # 2 points, 1 sees
    assert room.clustered.all() and sorted(room.labels.tolist()) == [0, 1]
    with pytest.raises(InputError, match="to cluster into M zones"):
        continuous_room(two_position_scene(), onehot_features(), 3, 0.5, seed=0)


def test_discrete_graph_and_hoz_controller():
    scenes = [grid_scene(f"FloorPlan{400 + i}", "bathroom", 6, 3, [("Sink", -0.5, 0.5), ("GarbageCan", 3.0, 0.5 * i)])
              for i in (1, 2)]
    room = discrete_room(scenes[0], 2, 0.5, seed=0)
    assert len(room.labels) == scenes[0].n_states and room.nodes.shape == (2, 22)
    assert room.nodes.max() <= 1 and room.nodes.min() >= 0  # vote-count shares
    res = build_graphs(scenes, None, kind="discrete", zones=2)
    kg = res.graphs["bathroom"]
    assert kg.manifest["kind"] == "discrete" and kg.manifest["scenes"] == ["FloorPlan401", "FloorPlan402"]
    graphs = {rt: kg for rt in ROOM_TYPES}
    ctl = DiscreteHighLevelController(graphs)
    tgt = torch.zeros(1, 22)
    tgt[0, CATEGORY_INDEX["GarbageCan"]] = 1
    st = ctl.initial_state(torch.tensor([3]), tgt)
    assert st["target_zone"].item() == int(np.argmax(kg.nodes[:, CATEGORY_INDEX["GarbageCan"]]))
    vis = torch.zeros(1, 22, dtype=torch.bool)
    vis[0, S] = True
    f_gra, st, info = ctl.forward_visible(st, vis)
    assert f_gra.shape == (1, 22) and info["current_zone"].item() == int(np.argmax(kg.nodes[:, S]))
    assert info["subgoal_zone"].item() == info["target_zone"].item()  # two zones: first hop is the target


def test_artifact_roundtrip_and_bad_files(tmp_path):
    graphs = three_node_graphs()
    for kg in graphs.values():
        kg.manifest = {"scenes": ["FloorPlan1"]}
    save_graphs(tmp_path, graphs, "continuous", {"encoder": "x@y", "weights_stamp": "s", "epsilon": 0.5})
    back = load_graphs(tmp_path)
    assert list(back) == list(ROOM_TYPES)
    np.testing.assert_array_equal(back["bedroom"].nodes, graphs["bedroom"].nodes)
    assert back["kitchen"].manifest["encoder"] == "x@y" and back["kitchen"].manifest["scenes"] == ["FloorPlan1"]
    with pytest.raises(InputError, match="manifest.json"):
        load_graphs(tmp_path, kind="discrete")
    (tmp_path / "continuous" / "kitchen.npz").write_bytes(b"not an npz")
    with pytest.raises(InputError, match="kitchen.npz"):
        load_graphs(tmp_path)
    with pytest.raises(InputError, match="every room type"):
        HighLevelController({"kitchen": graphs["kitchen"]})


def test_isometric_coordinates_keep_distances():
    from scipy.spatial.distance import pdist

    from akgvp.graph.zones import isometric_coordinates

    w = np.random.default_rng(2).dirichlet(np.ones(22) * 0.3, size=40)
    x = w @ random_unit(22, 300, 2)
    coords, basis = isometric_coordinates(x)
    assert coords.shape[1] <= 22
    np.testing.assert_allclose(coords @ basis, x, atol=1e-9)
    np.testing.assert_allclose(pdist(coords), pdist(x), atol=1e-9)


def test_gcn_node_output_equals_full_output_row():
    from akgvp.graph.gcn import GCN

    torch.manual_seed(1)
    gcn = GCN(6, n_layers=2)
    x = torch.randn(3, 4, 6)
    adj = normalized_adjacency(torch.rand(3, 4, 4))
    node = torch.tensor([2, 0, 3])
    torch.testing.assert_close(gcn.node_output(x, adj, node), gcn(x, adj)[torch.arange(3), node])


# ------------------------------------------------------------------------ oracles known by hand


def test_eq2_nodes_are_the_mean_of_their_seeing_points_by_hand():
    """Eq. 2 numerically, not by argmax. Positions x = 0, 0.5, 1.0, 1.5 (one-hot object features):
    p0 sees the Sink from one view -> f = S; p1 sees Fridge+Sink, then Sink -> f = (F + 2S)/3;
    p2 sees the Fridge -> f = F; p3 sees nothing (left out of K-means, joins p2's zone).
    K-means (M = 2) groups {p0, p1} and {p2}: nodes F/6 + 5S/6 and F (p3's zero is not averaged in)."""
    objects = [SceneObject("Fridge|2|0|0", "Fridge", (2.0, 0.9, 0.0), (0.6, 1.8, 0.6)),
               SceneObject("Sink|-1|0|0", "Sink", (-1.0, 0.9, 0.0), (0.5, 0.3, 0.4))]
    vis = [[] for _ in range(64)]
    vis[0] = [1]
    vis[16], vis[17] = [0, 1], [1]
    vis[32 + 4] = [0]
    scene = scene_from_visibility([[0.0, 0.0], [0.5, 0.0], [1.0, 0.0], [1.5, 0.0]], vis, objects)
    room = continuous_room(scene, onehot_features(), 2, 0.5, seed=0)
    a = int(room.labels[0])
    assert room.labels.tolist() == [a, a, 1 - a, 1 - a] and room.clustered.tolist() == [True, True, True, False]
    want_a, want_b = np.zeros(22), np.zeros(22)
    want_a[F], want_a[S] = 1 / 6, 5 / 6
    want_b[F] = 1.0
    np.testing.assert_allclose(room.nodes[a], want_a, atol=1e-6)
    np.testing.assert_allclose(room.nodes[1 - a], want_b, atol=1e-6)


def four_zone_graphs() -> dict[str, KnowledgeGraph]:
    """Zones 0..3 in 2-d; edges 0-1 0.9, 1-2 0.8, 0-2 0.3, 0-3 0.95, 3-2 0.2 (diagonal 1)."""
    e = np.eye(4, dtype=np.float32)
    for (a, b), w in {(0, 1): 0.9, (1, 2): 0.8, (0, 2): 0.3, (0, 3): 0.95, (3, 2): 0.2}.items():
        e[a, b] = e[b, a] = w
    nodes = np.array([[1.0, 0.0], [0.7, 0.7], [0.0, 1.0], [-1.0, 0.0]], dtype=np.float32)
    return {rt: KnowledgeGraph(rt, nodes, e) for rt in ROOM_TYPES}


def test_max_probability_path_by_hand():
    """From zone 0 to zone 2 the products are: direct 0.3, via 1 0.9 * 0.8 = 0.72, via 3
    0.95 * 0.2 = 0.19, via 3 and 1 ... <= 0.95 * 0.2: the best path is 0 -> 1 -> 2, so the
    sub-goal is zone 1, neither the target itself nor the strongest neighbour (zone 3)."""
    edges = four_zone_graphs()["kitchen"].edges
    hop = next_hop_table(edges)
    assert plan(hop, 0, 2) == [0, 1, 2] and path_product(edges, [0, 1, 2]) == pytest.approx(0.72)
    assert plan(hop, 3, 2) == [3, 0, 1, 2]  # 0.95 * 0.72 = 0.684 beats the direct 0.2
    ctl = HighLevelController(four_zone_graphs())
    st = ctl.initial_state(torch.tensor([0]), torch.tensor([[0.0, 1.0]]))  # target ~ zone 2
    _, _, info = ctl(st, torch.tensor([[0.9, 0.1]]), torch.tensor([True]))  # now in zone 0
    assert (info["current_zone"].item(), info["subgoal_zone"].item(), info["target_zone"].item()) == (0, 1, 2)


def test_controller_f_gra_from_a_hand_normalised_adjacency():
    """f_gra of the step in test_controller_step_by_hand, with D^-1/2 A D^-1/2 written out:
    kitchen edges [[1, .5, 0], [.5, 1, .4], [0, .4, 1]] have degrees 1.5, 1.9, 1.4, so row 1 of
    A_hat (the sub-goal zone) is [.5/sqrt(1.9*1.5), 1/1.9, .4/sqrt(1.9*1.4)]; the adapted nodes
    are [[.99, .01], [0, 1], [1, 1]]; W = [[1, -1], [.5, 1]], then relu."""
    ctl = HighLevelController(three_node_graphs(), lambda_init=0.1)
    with torch.no_grad():
        ctl.gcn.layers[0].weight.copy_(torch.tensor([[1.0, -1.0], [0.5, 1.0]]))
    state = ctl.initial_state(torch.tensor([0]), torch.tensor([[0.0, 1.0]]))
    f_gra, _, info = ctl(state, torch.tensor([[0.9, 0.1]]), torch.tensor([True]))
    assert info["subgoal_zone"].item() == 1
    row = np.array([0.5 / np.sqrt(1.9 * 1.5), 1 / 1.9, 0.4 / np.sqrt(1.9 * 1.4)])
    x = row @ np.array([[0.99, 0.01], [0.0, 1.0], [1.0, 1.0]])  # (0.538468, 0.774534)
    want = np.maximum(np.array([[1.0, -1.0], [0.5, 1.0]]) @ x, 0.0)  # (0, 1.043768)
    np.testing.assert_allclose(f_gra[0].detach().numpy(), want, rtol=1e-5, atol=1e-6)
    assert want[0] == 0.0 and want[1] == pytest.approx(1.043768, abs=1e-5)


def test_alignment_needs_kuhn_munkres_not_greedy_on_a_2x2_case():
    """Reference zones at 0 and 60 degrees, the new room's at 20 and -40 degrees (unit 2-d vectors).
    Cosines: r0-n0 cos20 = .940, r0-n1 cos40 = .766, r1-n0 cos40 = .766, r1-n1 cos100 = -.174.
    Greedy (r0 takes its best, n0) sums .766; the optimal one-to-one matching r0-n1, r1-n0 sums
    1.532, so perm = [1, 0]; row-wise argmax would even give [0, 0]."""
    def unit(deg):
        return [np.cos(np.deg2rad(deg)), np.sin(np.deg2rad(deg))]

    ref = np.array([unit(0), unit(60)], dtype=np.float32)
    new = np.array([unit(20), unit(-40)], dtype=np.float32)
    np.testing.assert_array_equal(match(ref, new), [1, 0])
    edges_new = np.array([[1.0, 0.2], [0.2, 0.6]], dtype=np.float32)
    nodes, edges, perms = merge([(ref, np.array([[0.8, 0.2], [0.2, 1.0]], np.float32)), (new, edges_new)])
    np.testing.assert_array_equal(perms[1], [1, 0])
    np.testing.assert_allclose(nodes, (ref + new[[1, 0]]) / 2, atol=1e-6)
    np.testing.assert_allclose(edges, [[0.7, 0.2], [0.2, 1.0]], atol=1e-6)  # ([.8,.2;.2,1] + [.6,.2;.2,1]) / 2
