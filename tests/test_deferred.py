"""Rollout-batched weight gradients (akgvp.deferred) give the gradients autograd gives."""

from __future__ import annotations

import torch
from test_rl_toys import toy_setup

from akgvp.deferred import DeferredLinear, deferred_weight_grads
from akgvp.envs.vec import VecObjectNav
from akgvp.policy import create_navigator

torch.set_num_threads(1)


def _grads(nav, deferred: bool, bf16: bool = False) -> dict[str, torch.Tensor]:
    world, builder, _ = toy_setup(channels=16, dim=24)
    env = VecObjectNav(world, 5, seed=3)
    eo, state, loss = env.reset(), None, 0.0
    torch.manual_seed(0)
    nav.zero_grad(set_to_none=True)
    ctx = deferred_weight_grads(nav) if deferred else torch.enable_grad()
    with ctx, torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
        for t in range(6):
            out = nav(builder(eo), state)
            state = out.state
            loss = loss + out.logits.pow(2).sum() * (t + 1) + out.value.sum()
            eo, *_ = env.step(out.logits.argmax(1).numpy())
        loss.backward()
    return {k: p.grad.clone() for k, p in nav.named_parameters() if p.grad is not None}


def test_deferred_weight_grads_equal_autograd():
    _, builder, graphs = toy_setup(channels=16, dim=24)
    torch.manual_seed(1)
    nav = create_navigator("akgvp-base", builder.dims, {"hidden": 32, "dropout": 0.0}, graphs=graphs)
    assert sum(isinstance(m, DeferredLinear) for m in nav.modules()) == 3  # 2 LSTM cells + GCN
    plain, deferred = _grads(nav, False), _grads(nav, True)
    assert plain.keys() == deferred.keys()
    for k in plain:
        torch.testing.assert_close(deferred[k], plain[k], rtol=1e-5, atol=1e-6, msg=k)
    assert deferred["core.lstm.cells.0.weight"].abs().sum() > 0
    assert all(m.tape is None for m in nav.modules() if isinstance(m, DeferredLinear))


def test_deferred_input_grads_flow_through_a_two_layer_gcn_and_lstm_layer_0_as_autograd_does():
    from akgvp.graph.controller import HighLevelController

    _, builder, graphs = toy_setup(channels=16, dim=24)
    torch.manual_seed(2)
    nav = create_navigator("akgvp-base", builder.dims, {"hidden": 32, "dropout": 0.0},
                           controller=HighLevelController(graphs, gcn_layers=2, lambda_init=0.3))
    assert [m.defer_input for m in nav.modules() if isinstance(m, DeferredLinear)] == [True, True, True, False]
    plain, deferred = _grads(nav, False), _grads(nav, True)
    assert plain.keys() == deferred.keys() and "controller.adapt.lam" in plain  # lambda: reached in the last round
    for k in plain:
        torch.testing.assert_close(deferred[k], plain[k], rtol=1e-5, atol=1e-6, msg=k)
    assert deferred["controller.adapt.lam"].abs() > 0 and deferred["controller.gcn.layers.0.weight"].abs().sum() > 0


def test_deferred_weight_grads_under_bf16_autocast_match_autograd_to_bf16_precision():
    _, builder, graphs = toy_setup(channels=16, dim=24)
    torch.manual_seed(1)
    nav = create_navigator("akgvp-base", builder.dims, {"hidden": 32, "dropout": 0.0}, graphs=graphs)
    plain, deferred = _grads(nav, False, bf16=True), _grads(nav, True, bf16=True)
    for k in ("core.lstm.cells.0.weight", "core.lstm.cells.1.weight", "controller.gcn.layers.0.weight"):
        rel = (deferred[k] - plain[k]).norm() / plain[k].norm()
        assert deferred[k].dtype == torch.float32 and rel < 0.05, (k, float(rel))
