"""The comparison navigators: shapes, the L-sTDE prior and TDE, Random, learning."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.special import digamma, gammaln
from scipy.stats import chisquare
from toys import toy_scene

from akgvp.constants import CATEGORY_INDEX, DONE
from akgvp.policy import InputDims, Obs, create_navigator, navigator_names
from akgvp.policy.priors import (
    attention_weights,
    build_priors,
    cooccurrence_alpha,
    dirichlet_kl,
    initial_prior_state,
    load_priors,
    prior_step,
    save_priors,
)
from akgvp.rl.a3c import Learner, SharedAdam
from akgvp.rl.config import RunConfig, TrainConfig
from akgvp.rl.sensors import ObservationBuilder
from akgvp.scenes.contract import Scene, SceneObject
from akgvp.scenes.grid import build_transitions, shortest_distances, split_state
from akgvp.scenes.world import World
from akgvp.seeding import rng, seed_everything

torch.set_num_threads(1)

DIMS = InputDims(img_channels=8, obj_dim=12)
TINY_DIMS = InputDims(img_channels=8, img_size=2, obj_dim=12)  # the tiny encoders' 2x2 maps
SMALL = {"hidden": 32, "lstm_layers": 1}
TRAINABLE = {
    "baseline": SMALL,
    "embclip": {"hidden": 32},
    "lstde": SMALL,
    "akgvp-released": SMALL,
    "hoz": SMALL,
}


def make_obs(b: int = 3, seed: int = 0, dims: InputDims = DIMS, start: bool = True) -> Obs:
    g = torch.Generator().manual_seed(seed)
    visible = torch.rand(b, 22, generator=g) < 0.3
    target = torch.randint(0, 22, (b,), generator=g)
    vf = visible.float() / visible.float().sum(1, keepdim=True).clamp_min(1)
    return Obs(
        f_img=torch.randn(b, dims.img_channels, dims.img_size, dims.img_size, generator=g),
        f_obj=torch.randn(b, dims.obj_dim, generator=g),
        target=target,
        prev_action=torch.randint(-1, 6, (b,), generator=g),
        room_type=torch.arange(b) % 4,
        visible=visible,
        view_feature=torch.cat([vf, torch.zeros(b, dims.obj_dim - 22)], 1) if dims.obj_dim > 22 else vf[:, : dims.obj_dim],
        view_has_object=visible.any(1),
        episode_start=torch.full((b,), start),
    )


def test_registry_lists_every_comparison_navigator():
    assert {"random", "baseline", "embclip", "hoz", "lstde", "akgvp-released"} <= set(navigator_names())


# ----------------------------------------------------------------------------- priors


def test_cooccurrence_alpha_counts_states_seeing_both():
    m1 = np.array([[1, 1, 0], [1, 1, 1], [0, 0, 1]], bool)
    m2 = np.array([[0, 1, 1]], bool)
    alpha = cooccurrence_alpha([m1, m2])
    # pairs (0,1): states 0,1 of m1 -> 2; (0,2): state 1 -> 1; (1,2): m1 state 1 + m2 -> 2; +1 each.
    want = np.array([[0, 3, 2], [3, 0, 3], [2, 3, 0]], np.float32)
    np.testing.assert_array_equal(alpha, want)


def _kl_dirichlet(a: np.ndarray, b: np.ndarray) -> float:
    """KL(Dir(a) || Dir(b)) by the closed form."""
    return float(gammaln(a.sum()) - gammaln(a).sum() - gammaln(b.sum()) + gammaln(b).sum()
                 + ((a - b) * (digamma(a) - digamma(a.sum()))).sum())


def test_prior_step_matches_hand_computed_dirichlet_update():
    alpha0 = np.array([[0, 2, 1], [3, 0, 1], [1, 1, 0]], np.float64)
    obs = np.array([1, 1, 0], bool)
    alpha = torch.tensor(alpha0)[None]
    memory = torch.zeros(1, 4, 3, dtype=torch.float64)
    kappa = torch.tensor([0.3], dtype=torch.float64)
    a1, m1, k1, new = prior_step(alpha, memory, kappa, torch.tensor(obs)[None], update_scale=5.0)
    post = alpha0 + 5.0 * obs.astype(float)[None, :]  # released: + 5 * obs added to every row
    eye = np.eye(3)
    kl = sum(_kl_dirichlet(post[i] + eye[i], alpha0[i] + eye[i]) for i in range(3))
    assert bool(new[0])
    np.testing.assert_allclose(a1[0].numpy(), post)
    assert math.isclose(float(k1[0]), math.tanh(abs(kl)), rel_tol=1e-9)
    np.testing.assert_array_equal(m1[0, 0].numpy(), obs.astype(float))
    # the same view again is not new: alpha unchanged, kappa decays by 0.8
    a2, m2, k2, new2 = prior_step(a1, m1, k1, torch.tensor(obs)[None], update_scale=5.0)
    assert not bool(new2[0])
    np.testing.assert_allclose(a2.numpy(), a1.numpy())
    assert math.isclose(float(k2[0]), 0.8 * float(k1[0]), rel_tol=1e-12)
    # a single visible category is never an update (released: object_t.sum() > 1)
    one = torch.tensor([[False, False, True]])
    _, _, k3, new3 = prior_step(a2, m2, k2, one)
    assert not bool(new3[0]) and math.isclose(float(k3[0]), 0.8 * float(k2[0]), rel_tol=1e-12)


def test_dirichlet_kl_against_closed_form():
    g = np.random.default_rng(1)
    a, b = g.uniform(0.5, 4, (2, 5, 5)), g.uniform(0.5, 4, (2, 5, 5))
    np.fill_diagonal(a[0], 0), np.fill_diagonal(b[0], 0)
    got = dirichlet_kl(torch.tensor(a), torch.tensor(b)).numpy()
    eye = np.eye(5)
    want = [sum(_kl_dirichlet(a[k, i] + eye[i], b[k, i] + eye[i]) for i in range(5)) for k in range(2)]
    np.testing.assert_allclose(got, want, rtol=1e-9)


def test_attention_weights_are_the_target_column_plus_identity():
    alpha = torch.tensor([[[0.0, 2, 2], [1, 0, 3], [4, 4, 0]]])
    w = attention_weights(alpha, torch.tensor([2]))
    np.testing.assert_allclose(w[0].numpy(), [2 / 4, 3 / 4, 0 / 8 + 1])


def test_memory_fifo_remembers_older_views():
    alpha = torch.ones(1, 3, 3) - torch.eye(3)
    state = initial_prior_state(alpha, torch.tensor([0]), memory=2)
    a, m, k = state["prior_alpha"], state["prior_memory"], state["prior_kappa"]
    views = [[1, 1, 0], [0, 1, 1], [1, 1, 0], [1, 0, 1], [1, 1, 0]]
    news = []
    for v in views:
        a, m, k, new = prior_step(a, m, k, torch.tensor([v], dtype=torch.bool))
        news.append(bool(new[0]))
    # view 3 repeats view 1 (still in a 2-slot memory); view 5 repeats view 1 after it was pushed out
    assert news == [True, True, False, True, True]


def test_build_priors_from_world_and_roundtrip(tmp_path):
    world = World([toy_scene("FloorPlan1"), toy_scene("FloorPlan201")])
    pri = build_priors(world, ["FloorPlan1"])
    assert pri.alpha.shape == (4, 22, 22) and pri.alpha.dtype == np.float32
    f, s = CATEGORY_INDEX["Fridge"], CATEGORY_INDEX["Sink"]
    assert pri.alpha[0, f, s] == 1.0  # the toy never shows both at once: counts 0, +1
    assert (np.diag(pri.alpha[0]) == 0).all()
    save_priors(tmp_path / "p", pri)
    back = load_priors(tmp_path / "p")
    np.testing.assert_array_equal(back.alpha, pri.alpha)
    assert back.manifest["scenes"] == ["FloorPlan1"]


# ----------------------------------------------------------------------------- navigators


def _graphs(kind: str, d: int, m: int = 3):
    from akgvp.constants import ROOM_TYPES
    from akgvp.graph.artifact import KnowledgeGraph

    g = rng(0, "test-graphs", kind)
    out = {}
    for rt in ROOM_TYPES:
        nodes = g.random((m, d)).astype(np.float32)
        edges = g.uniform(0.05, 1, (m, m)).astype(np.float32)
        edges = ((edges + edges.T) / 2).astype(np.float32)
        out[rt] = KnowledgeGraph(rt, nodes, edges, {"kind": kind})
    return out


def make_nav(name: str, dims: InputDims = DIMS, **options):
    opts = {**TRAINABLE.get(name, {}), **options}
    ctx = {"discrete_graphs": _graphs("discrete", dims.n_categories)} if name == "hoz" else {}
    return create_navigator(name, dims, opts, **ctx)


@pytest.mark.parametrize("dims", [DIMS, TINY_DIMS], ids=["7x7", "2x2"])
@pytest.mark.parametrize("name", ["random", "baseline", "embclip", "hoz", "lstde", "akgvp-released"])
def test_forward_shapes_over_two_steps(name, dims):
    torch.manual_seed(0)
    nav = make_nav(name, dims)
    obs = make_obs(5, dims=dims)
    out = nav(obs, None)
    assert out.logits.shape == (5, 6) and out.value.shape == (5,)
    assert torch.isfinite(out.logits).all() and torch.isfinite(out.value).all()
    nxt = make_obs(5, seed=1, dims=dims, start=False)
    nxt.episode_start[2] = True
    out2 = nav(nxt, out.state)
    assert out2.logits.shape == (5, 6)
    assert set(out2.state) == set(out.state)
    for k, v in out2.state.items():
        assert v.shape[0] == 5, k
    nav.eval()
    with torch.no_grad():
        assert nav(obs, None).logits.shape == (5, 6)


def test_expected_state_shapes():
    obs = make_obs(4)
    assert make_nav("embclip")(obs, None).state["h"].shape == (4, 1, 32)
    st = make_nav("lstde")(obs, None).state
    assert st["h"].shape == (4, 1, 32) and st["prior_alpha"].shape == (4, 22, 22)
    assert st["prior_memory"].shape == (4, 20, 22) and st["prior_kappa"].shape == (4,)
    assert make_nav("baseline", lstm_layers=2)(obs, None).state["c"].shape == (4, 2, 32)


def test_random_is_uniform_and_stays_uniform():
    nav = make_nav("random")
    obs = make_obs(4000)
    out = nav(obs, None)
    probs = torch.softmax(out.logits, 1)
    torch.testing.assert_close(probs, torch.full_like(probs, 1 / 6))
    actions = torch.multinomial(probs, 1, generator=torch.Generator().manual_seed(0)).squeeze(1)
    counts = np.bincount(actions.numpy(), minlength=6)
    assert chisquare(counts).pvalue > 1e-3
    loss = -(torch.log_softmax(out.logits, 1)[:, 0]).sum() + out.value.sum()
    loss.backward()
    assert float(nav.anchor.grad) == 0.0


def _same_weights(a, b):
    b.load_state_dict(a.state_dict())
    a.eval(), b.eval()


@pytest.mark.parametrize("name", ["lstde", "akgvp-released"])
def test_tde_with_zero_scale_equals_factual(name):
    torch.manual_seed(0)
    fact = make_nav(name, tde=False, counterfactual="random")
    zero = make_nav(name, fixed_scale=0.0, counterfactual="random")
    half = make_nav(name, fixed_scale=0.5, counterfactual="ones")
    _same_weights(fact, zero), _same_weights(fact, half)
    obs = make_obs(6)
    with torch.no_grad():
        f, z, h = fact(obs, None), zero(obs, None), half(obs, None)
    torch.testing.assert_close(z.logits, f.logits)
    assert float((h.logits - f.logits).abs().max()) > 1e-6  # s != 0 really changes the logits
    assert torch.equal(z.info["tde_scale"], torch.zeros(6))


def test_lstde_scale_follows_kappa_and_tau():
    nav = make_nav("lstde", tau=0.0)
    nav.eval()
    obs = make_obs(4)
    obs.visible[:] = False
    obs.visible[:, :3] = True  # three categories in view: a new view for every row
    with torch.no_grad():
        out = nav(obs, None)
    kappa = out.info["kappa"]
    assert (kappa > 0).all()
    torch.testing.assert_close(out.info["tde_scale"], kappa.clamp(-0.001, 0.8))


def test_done_gate_zeroes_done_unless_target_visible():
    nav = make_nav("lstde", tde=False)
    nav.eval()
    obs = make_obs(4)
    obs.visible[:] = False
    obs.visible[0, obs.target[0]] = True
    with torch.no_grad():
        logits = nav(obs, None).logits
    assert (logits[1:, DONE] == 0).all() and logits[0, DONE] != 0
    hard = make_nav("lstde", tde=False, hard_done_mask=True)  # the named departure: Done masked, not 0
    hard.load_state_dict(nav.state_dict())
    hard.eval()
    with torch.no_grad():
        masked = hard(obs, None).logits
    assert (masked[1:, DONE] == -30).all() and masked[0, DONE] == logits[0, DONE]
    assert torch.equal(masked[:, :DONE], logits[:, :DONE])


def test_lstde_prior_weights_change_the_decision():
    nav = make_nav("lstde", tde=False)
    nav.eval()
    obs = make_obs(2)
    with torch.no_grad():
        a = nav(obs, None).logits
        nav.priors.mul_(0).add_(torch.rand(4, 22, 22) * 50)
        b = nav(obs, None).logits
    assert float((a - b).abs().max()) > 1e-7


def test_released_rows_carry_the_text_embedding():
    nav = make_nav("akgvp-released", tde=False)
    nav.eval()
    obs = make_obs(3)
    with torch.no_grad():
        a = nav(obs, None).logits
        obs.f_obj = obs.f_obj + 1.0
        b = nav(obs, None).logits
        c = make_nav("lstde", tde=False).eval()(obs, None).logits
    assert float((a - b).abs().max()) > 1e-7  # f_obj reaches the released variant
    assert c.shape == a.shape


def test_embclip_ignores_the_text_embedding():
    nav = make_nav("embclip").eval()
    obs = make_obs(3)
    with torch.no_grad():
        a = nav(obs, None).logits
        obs.f_obj = torch.randn_like(obs.f_obj)
        b = nav(obs, None).logits
        obs.target = (obs.target + 1) % 22
        c = nav(obs, None).logits
    torch.testing.assert_close(a, b)
    assert float((a - c).abs().max()) > 1e-7


def test_lstde_builds_its_prior_from_the_world_context():
    world = World([toy_scene("FloorPlan1")])
    nav = create_navigator("lstde", DIMS, SMALL, world=world)
    assert nav.prior_source == "world"
    np.testing.assert_array_equal(nav.priors.numpy(), build_priors(world).alpha)


# ----------------------------------------------------------------------------- learning


def heading_scene(name: str, room_type: str, width: int = 2, depth: int = 2, grid: float = 0.5) -> Scene:
    """A small empty room where the Fridge is seen from every heading but 0 deg and the Sink from
    every heading but 180 deg. Episodes start facing away from the target: turning once and then
    calling Done always succeeds; a random policy succeeds in about 40% of the episodes."""
    xs, zs = np.meshgrid(np.arange(width) * grid, np.arange(depth) * grid, indexing="ij")
    positions = np.stack([xs.ravel(), zs.ravel()], 1).astype(np.float32)
    transitions = build_transitions(positions, grid)
    n = len(transitions)
    objects = [SceneObject("Fridge|9|0|0", "Fridge", (width * grid, 0.9, 0.0), (0.6, 1.8, 0.6)),
               SceneObject("Sink|-1|0.9|0", "Sink", (-grid, 0.9, 0.0), (0.5, 0.3, 0.4))]
    _, r, _ = split_state(np.arange(n))
    vis = [[o for o, seen in ((0, x != 0), (1, x != 4)) if seen] for x in r]
    indptr = np.concatenate([[0], np.cumsum([len(v) for v in vis])]).astype(np.int64)
    mask = np.zeros((n, 22), dtype=bool)
    for s, v in enumerate(vis):
        mask[s, [CATEGORY_INDEX[objects[o].category] for o in v]] = True
    return Scene(name=name, room_type=room_type, grid_size=grid, source="toy", objects=objects,
                 positions=positions, transitions=transitions, visible_indptr=indptr,
                 visible_objects=np.array([o for v in vis for o in v], dtype=np.int32),
                 distances=shortest_distances(transitions, mask), frames=np.zeros((n, 4, 4, 3), np.uint8))


class ToyStore:
    """A feature store of the toy world whose image maps show what is in view (a random
    projection of the visible categories plus per-state noise), constant over the 7x7 grid."""

    def __init__(self, world: World, c: int = 8, d: int = 12, seed: int = 0):
        g = rng(seed, "toy-store")
        f = world.category_visible.astype(np.float64) @ g.standard_normal((22, c))
        f += 0.3 * g.standard_normal((world.n_states, c))
        self.features = np.repeat(np.repeat(f[:, :, None, None], 7, 2), 7, 3).astype(np.float16)
        self.object_features = g.standard_normal((22, d)).astype(np.float32)
        self.image_shape = (c, 7, 7)

    def gather(self, states: np.ndarray) -> np.ndarray:
        return self.features[states]


def toy_world() -> World:
    return World([heading_scene(f"FloorPlan{o + 1}", rt) for o, rt in
                  zip((0, 200, 300, 400), ("kitchen", "living_room", "bedroom", "bathroom"), strict=True)])


#: Toy-run options: HOZ clusters the toy rooms' 3 distinct views into 2 zones; the Baseline's
#: dropout is off, which halves the spread of its 30-update curves across seeds.
LEARN_OPTIONS = {"hoz": {"zones": 2}, "baseline": {"dropout": 0.0}}


def train_curve(name: str, chunks: int, seed: int = 0) -> list[float]:
    """Mean episode reward of each chunk of 800 env steps (5 A3C updates of 16 envs x 10 steps)
    with the rl engineer's worker loop (akgvp.rl.a3c.Learner), on the toy world."""
    world = toy_world()
    builder = ObservationBuilder(world, ToyStore(world))
    cfg = RunConfig(train=TrainConfig(envs_per_worker=16, rollout=10, max_episode_steps=10, lr=1e-2), seed=seed)
    seed_everything(seed)
    opts = {**TRAINABLE[name], **LEARN_OPTIONS.get(name, {})}
    nav = create_navigator(name, builder.dims, opts, train_world=world, priors=build_priors(world))
    learner = Learner(cfg, world, builder, nav, nav, SharedAdam(nav.parameters(), lr=cfg.train.lr))
    curve, steps = [], 0
    for chunk in range(chunks):
        stats = learner.run_chunk(chunk, steps, steps + 800)
        steps = stats["steps"]
        curve.append(stats["reward"] / max(stats["episodes"], 1))
    return curve


@pytest.mark.slow
@pytest.mark.parametrize("name", ["baseline", "embclip", "hoz", "lstde", "akgvp-released"])
def test_navigator_learns_on_a_toy_world(name):
    curve = train_curve(name, 6)
    first, last = np.mean(curve[:2]), np.mean(curve[-2:])
    assert last > first + 0.5, f"{name}: reward per episode {np.round(curve, 2).tolist()}"


def test_checkpoint_restores_the_training_prior():
    trained = create_navigator("lstde", DIMS, SMALL, priors=np.full((4, 22, 22), 7.0, np.float32))
    fresh = create_navigator("lstde", DIMS, SMALL)  # e.g. an evaluator without the prior
    assert fresh.prior_source == "uninformative"
    fresh.load_state_dict(trained.state_dict())
    assert torch.equal(fresh.priors, trained.priors)


def test_hoz_reads_graphs_dir_and_falls_back_to_the_training_world(tmp_path):
    from akgvp.graph.artifact import save_graphs

    graphs = _graphs("discrete", 22, m=3)
    save_graphs(tmp_path, graphs, "discrete")
    nav = create_navigator("hoz", DIMS, SMALL, graphs_dir=tmp_path)
    np.testing.assert_allclose(nav.controller.nodes0[1].numpy(), graphs["living_room"].nodes)
    built = create_navigator("hoz", DIMS, {**SMALL, "zones": 2}, graphs_dir=tmp_path / "none", train_world=toy_world())
    assert built.controller.n_zones == 2 and built.controller.dim == 22
    with pytest.raises(ValueError, match="discrete zone graphs"):
        create_navigator("hoz", DIMS, SMALL)


def toy_table(seeds=(0, 1, 2), chunks: int = 10) -> str:
    """SR / SPL / DTS (mean ± std over ``seeds``) of every comparison navigator trained
    ``chunks`` x 800 env steps on the toy world, evaluated on 200 fixed toy episodes (max 10
    steps) with the evaluator's episode runner. ``python tests/test_baselines.py`` prints it."""
    from akgvp.envs.episodes import sample_episodes
    from akgvp.rl.config import EvalConfig
    from akgvp.rl.evaluate import metrics_of, run_episodes

    world = toy_world()
    builder = ObservationBuilder(world, ToyStore(world))
    episodes = sample_episodes(world.scenes, 50, seed=123, split="test")
    ec = EvalConfig(max_steps=10, max_steps_living_room=10, batch=64)
    lines = ["| navigator | SR (%) | SPL (%) | DTS (m) |", "|---|---|---|---|"]
    for name in ["random", *TRAINABLE]:
        ms = []
        for seed in seeds:
            cfg = RunConfig(train=TrainConfig(envs_per_worker=16, rollout=10, max_episode_steps=10, lr=1e-2), seed=seed)
            seed_everything(seed)
            opts = {**TRAINABLE.get(name, {}), **LEARN_OPTIONS.get(name, {})}
            nav = create_navigator(name, builder.dims, opts, train_world=world, priors=build_priors(world))
            learner = Learner(cfg, world, builder, nav, nav, SharedAdam(nav.parameters(), lr=cfg.train.lr))
            steps = 0
            for chunk in range(chunks):
                steps = learner.run_chunk(chunk, steps, steps + 800)["steps"]
            ms.append(metrics_of(run_episodes(nav, world, builder, episodes, ec, seed=seed)[0]))
        col = {k: np.array([m[k] for m in ms]) for k in ("SR", "SPL", "DTS")}
        lines.append(f"| {name} | {100 * col['SR'].mean():.1f} ± {100 * col['SR'].std(ddof=1):.1f} | "
                     f"{100 * col['SPL'].mean():.1f} ± {100 * col['SPL'].std(ddof=1):.1f} | "
                     f"{col['DTS'].mean():.2f} ± {col['DTS'].std(ddof=1):.2f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(toy_table())


@pytest.mark.parametrize("name", ["baseline", "embclip", "hoz", "lstde", "akgvp-released", "akgvp-base"])
def test_recurrent_state_is_reset_exactly_where_an_episode_starts(name):
    """Row 2 starts a new episode at the second step: its output must equal a fresh first step
    on the same observation (the old memory is gone); the other rows must still use theirs
    (else the check above would be vacuous)."""
    from test_rl_toys import toy_graphs

    torch.manual_seed(0)
    if name == "akgvp-base":  # the graph controller's zone state is reset too
        nav = create_navigator(name, DIMS, SMALL, graphs=toy_graphs(DIMS.obj_dim)).eval()
    else:
        nav = make_nav(name).eval()
    with torch.no_grad():
        first = nav(make_obs(5), None)
        nxt = make_obs(5, seed=1, start=False)
        nxt.episode_start[2] = True
        out = nav(nxt, first.state)
        fresh = nav(nxt.index(torch.tensor([2])), None)
        nxt_started = make_obs(5, seed=1, start=True)
        all_fresh = nav(nxt_started, None)
    torch.testing.assert_close(out.logits[2], fresh.logits[0])
    torch.testing.assert_close(out.value[2], fresh.value[0])
    for k, v in out.state.items():
        torch.testing.assert_close(v[2], fresh.state[k][0], msg=f"state {k}")
    kept = [0, 1, 3, 4]
    assert not torch.allclose(out.logits[kept], all_fresh.logits[kept]), "the other rows ignore their memory"
