"""AKGVP-Base / AKGVP-CI: component switches, total direct effect, the shared building blocks."""

from __future__ import annotations

import dataclasses

import pytest
import torch
from test_rl_toys import toy_setup
from torch.distributions import Dirichlet, kl_divergence

from akgvp.constants import CATEGORIES, CATEGORY_INDEX, DONE, ROOM_TYPES
from akgvp.envs.vec import VecObjectNav
from akgvp.policy import create_navigator, navigator_names
from akgvp.policy.akgvp import MissingArtifact
from akgvp.policy.common import (
    LSTMStack,
    counterfactual,
    done_gate,
    one_hot_action,
    tde_logits,
    tde_scale,
)

torch.set_num_threads(1)

# what to perturb for each component: field of Obs -> new value
PERTURB = {
    "img": lambda o: {"f_img": o.f_img + torch.rand_like(o.f_img)},
    "obj": lambda o: {"f_obj": o.f_obj + torch.randn_like(o.f_obj)},
    "gra": lambda o: {"view_feature": torch.randn_like(o.view_feature), "view_has_object": torch.ones_like(o.view_has_object)},
    "act": lambda o: {"prev_action": (o.prev_action + 2) % 6},
}


@pytest.fixture(scope="module")
def setup():
    world, builder, graphs = toy_setup()
    env = VecObjectNav(world, 6, seed=1)
    env.reset()
    eo, *_ = env.step(torch.randint(0, 5, (6,)).numpy())
    obs = builder(eo)
    return builder, graphs, obs


def _nav(name, builder, graphs, **opts):
    torch.manual_seed(0)
    nav = create_navigator(name, builder.dims, {"dropout": 0.0, **opts}, graphs=graphs)
    return nav.eval()


def _out(nav, obs, state):
    with torch.no_grad():
        return nav(obs, state).logits


def test_both_registered():
    assert {"akgvp-base", "akgvp-ci"} <= set(navigator_names())


@pytest.mark.parametrize("component", ["img", "obj", "gra", "act"])
def test_switching_a_component_off_removes_its_input(setup, component):
    builder, graphs, obs = setup
    changed = dataclasses.replace(obs, **PERTURB[component](obs))
    for on in (True, False):
        nav = _nav("akgvp-base", builder, graphs, **{f"use_{component}": on})
        state = nav.initial_state(obs)  # the controller's target zone is fixed per episode
        a, b = _out(nav, obs, state), _out(nav, changed, state)
        assert torch.equal(a, b) != on, f"{component} on={on}"


def test_switching_off_drops_only_that_embedding(setup):
    builder, graphs, _ = setup
    full = _nav("akgvp-base", builder, graphs)
    no_obj = _nav("akgvp-base", builder, graphs, use_obj=False)
    names_full = {n for n, _ in full.named_parameters()}
    names_cut = {n for n, _ in no_obj.named_parameters()}
    assert names_full - names_cut == {"obj.linear.weight", "obj.linear.bias"}
    assert full.fusion.conv.in_channels - no_obj.fusion.conv.in_channels == 32


def test_f_gra_needs_graphs(setup):
    builder, _, _ = setup
    with pytest.raises(MissingArtifact):
        create_navigator("akgvp-base", builder.dims, {})
    create_navigator("akgvp-base", builder.dims, {"use_gra": False})


def test_ci_with_zero_scale_equals_base(setup):
    builder, graphs, obs = setup
    base = _nav("akgvp-base", builder, graphs)
    ci = _nav("akgvp-ci", builder, graphs, fixed_scale=0.0)
    ci.load_state_dict(base.state_dict(), strict=False)  # CI has the prior buffer on top
    assert torch.equal(_out(base, obs, None), _out(ci, obs, None))
    ci_s = _nav("akgvp-ci", builder, graphs, fixed_scale=0.5)
    ci_s.load_state_dict(base.state_dict(), strict=False)
    assert not torch.allclose(_out(base, obs, None), _out(ci_s, obs, None))


def test_ci_logits_are_the_total_direct_effect(setup):
    builder, graphs, obs = setup
    ci = _nav("akgvp-ci", builder, graphs, fixed_scale=0.3, counterfactual="zeros")
    state = ci.initial_state(obs)
    f_gra, _, _ = ci._high_level(obs, state)
    maps = ci._maps(obs, f_gra)
    fact = ci._decide(maps, state)[0]
    # the counterfactual removes the observation (f_img) and keeps the experience (f_gra, h, c)
    cf = ci._decide({k: (torch.zeros_like(v) if k == "img" else v) for k, v in maps.items()}, state)[0]
    torch.testing.assert_close(_out(ci, obs, state), done_gate(1.3 * fact - 0.3 * cf, obs))


def test_done_gate_follows_the_detector(setup):
    """Released action_at_scale: Done's logit is 0 unless the target is detected, then x0.58."""
    builder, graphs, obs = setup
    visible = torch.zeros_like(obs.visible)
    visible[::2] = True  # the target is detected in every other row
    obs = dataclasses.replace(obs, visible=visible)
    gated, raw = (_nav("akgvp-base", builder, graphs, done_gate=g) for g in (True, False))
    state = raw.initial_state(obs)
    a, b = _out(gated, obs, state), _out(raw, obs, state)
    seen = obs.visible.gather(1, obs.target.view(-1, 1))[:, 0]
    torch.testing.assert_close(a[:, DONE], torch.where(seen, 0.58 * b[:, DONE], torch.zeros_like(b[:, DONE])))
    torch.testing.assert_close(a[:, :DONE], b[:, :DONE])


def _two_goal_view(obs, rows):
    """``obs`` with ``rows`` seeing Fridge and Sink (a new view: L-sTDE updates its prior) and
    the other rows seeing nothing."""
    visible = torch.zeros_like(obs.visible)
    visible[rows, CATEGORY_INDEX["Fridge"]] = visible[rows, CATEGORY_INDEX["Sink"]] = True
    return dataclasses.replace(obs, visible=visible)


def _priors():
    c = len(CATEGORIES)
    return torch.ones(len(ROOM_TYPES), c, c) - torch.eye(c)  # small counts: a view surprises


def test_ci_kappa_is_lstde_dirichlet_surprise_with_tau(setup):
    builder, graphs, obs = setup
    tau, update = 0.2, 0.15  # a small update keeps kappa off tanh's saturation (the default 5 saturates it)
    ci = _nav("akgvp-ci", builder, graphs, tau=tau, update_scale=update)
    ci.priors.copy_(_priors())
    view = _two_goal_view(obs, [0, 2])
    with torch.no_grad():
        out = ci(view, None)
        again = ci(dataclasses.replace(view, episode_start=torch.zeros_like(view.episode_start)), out.state)
    alpha = _priors()[obs.room_type]
    seen = view.visible.float()
    eye = torch.eye(22)
    kl = kl_divergence(Dirichlet(alpha + update * seen[:, None, :] + eye), Dirichlet(alpha + eye)).sum(-1)
    kappa = torch.where(seen.sum(1) > 1, torch.tanh(kl.abs()), torch.zeros(len(seen)))
    assert 0.3 < kappa.max() < 0.9
    torch.testing.assert_close(out.info["kappa"], kappa)
    torch.testing.assert_close(out.info["tde_scale"], (kappa - tau).clamp(-0.001, 0.8))
    assert (out.info["tde_scale"][[0, 2]] > 0).all() and (out.info["tde_scale"][[1, 3, 4, 5]] == -0.001).all()
    # the same view again is not new: kappa decays by 0.8 (released observation_memory_update)
    torch.testing.assert_close(again.info["kappa"], 0.8 * kappa)
    torch.testing.assert_close(again.info["tde_scale"], (0.8 * kappa - tau).clamp(-0.001, 0.8))


def test_ci_logits_differ_from_base_where_s_positive(setup):
    builder, graphs, obs = setup
    base = _nav("akgvp-base", builder, graphs)
    ci = _nav("akgvp-ci", builder, graphs, tau=0.2, counterfactual="ones")
    ci.load_state_dict(base.state_dict(), strict=False)
    ci.priors.copy_(_priors())
    view = _two_goal_view(obs, [0, 2])
    with torch.no_grad():
        b, c = base(view, None), ci(view, None)
    s = c.info["tde_scale"]
    pos = s > 0
    assert pos.any() and not pos.all()
    diff = (b.logits - c.logits).abs().amax(1)
    # where s = -0.001 CI is Base up to 0.1 % of (fact - counterfact); where s > 0 it is not
    assert (diff[pos] > 10 * diff[~pos].max()).all()


def test_ci_recurrent_state_follows_the_factual_pass(setup):
    builder, graphs, obs = setup
    base = _nav("akgvp-base", builder, graphs)
    ci = _nav("akgvp-ci", builder, graphs, fixed_scale=0.5, counterfactual="ones")
    ci.load_state_dict(base.state_dict(), strict=False)
    with torch.no_grad():
        b, c = base(obs, None), ci(obs, None)
        b2, c2 = base(obs, b.state), ci(obs, c.state)
    assert not torch.equal(b.logits, c.logits)  # the counterfactual acted
    for k in ("h", "c"):
        assert torch.equal(b.state[k], c.state[k]) and torch.equal(b2.state[k], c2.state[k])
    torch.testing.assert_close(b2.value, c2.value)


def test_ci_training_zeroes_the_observation_inputs(setup):
    builder, graphs, obs = setup
    ci = _nav("akgvp-ci", builder, graphs, train_zero_p=1.0).train()
    state = ci.initial_state(obs)
    changed = dataclasses.replace(obs, **PERTURB["img"](obs))
    assert torch.equal(ci(obs, state).logits, ci(changed, state).logits)
    ci_keep = _nav("akgvp-ci", builder, graphs, train_zero_p=0.0).train()
    assert not torch.equal(ci_keep(obs, state).logits, ci_keep(changed, state).logits)
    # the experience (f_gra) is never zeroed
    gra = dataclasses.replace(obs, **PERTURB["gra"](obs))
    assert not torch.equal(ci(obs, state).logits, ci(gra, state).logits)


def test_tiny_maps(setup):
    world, builder, graphs = toy_setup(channels=8, side=2)
    nav = _nav("akgvp-ci", builder, graphs)
    eo = VecObjectNav(world, 3, seed=0).reset()
    out = nav(builder(eo), None)
    assert out.logits.shape == (3, 6) and out.value.shape == (3,)
    assert nav.core.lstm.cells[0].in_features == 64 * 4 + 512


def test_tde_helpers():
    fact, cf = torch.tensor([[1.0, 2.0]]), torch.tensor([[0.5, 4.0]])
    torch.testing.assert_close(tde_logits(fact, cf, torch.tensor([0.5])), torch.tensor([[1.25, 1.0]]))
    torch.testing.assert_close(tde_scale(torch.tensor([0.0, 0.6, 2.0]), 0.5), torch.tensor([-0.001, 0.1, 0.8]))
    x = torch.randn(2, 3)
    assert torch.equal(counterfactual(x, "zeros"), torch.zeros(2, 3))
    assert torch.equal(counterfactual(x, "ones"), torch.ones(2, 3))
    r = counterfactual(x, "random")
    assert r.shape == x.shape and (r >= 0).all() and (r < 1).all()
    assert torch.equal(one_hot_action(torch.tensor([-1, 5])), torch.tensor([[0.0] * 6, [0.0] * 5 + [1.0]]))


def test_lstm_stack_is_nn_lstm():
    torch.manual_seed(0)
    ref, ours = torch.nn.LSTM(7, 5, 2), LSTMStack(7, 5, 2)
    for i, cell in enumerate(ours.cells):
        w_ih, w_hh = getattr(ref, f"weight_ih_l{i}"), getattr(ref, f"weight_hh_l{i}")
        cell.weight.data = torch.cat([w_ih, w_hh], 1).detach().clone()
        cell.bias.data = (getattr(ref, f"bias_ih_l{i}") + getattr(ref, f"bias_hh_l{i}")).detach().clone()
    x, h, c = torch.randn(3, 7), torch.randn(3, 2, 5), torch.randn(3, 2, 5)
    y, h2, c2 = ours(x, h, c)
    ry, (rh, rc) = ref(x[None], (h.transpose(0, 1).contiguous(), c.transpose(0, 1).contiguous()))
    torch.testing.assert_close(y, ry[0])
    torch.testing.assert_close(h2, rh.transpose(0, 1))
    torch.testing.assert_close(c2, rc.transpose(0, 1))
