"""The learner that acts without autograd and recomputes its rollout batched (akgvp.replay,
Navigator.sequence) gives the loss and gradients of back-propagating through the acting pass
itself (``Learner(taped=True)``), for every navigator; the random draws are replayed."""

from __future__ import annotations

import copy
import subprocess
import sys

import pytest
import torch
import torch.nn.functional as F
from test_baselines import ToyStore, toy_world
from test_rl_toys import ArrayStore, toy_graphs
from test_rl_toys import toy_world as frames_world
from torch import nn

from akgvp.graph.observe import view_features
from akgvp.policy import create_navigator, navigator_names
from akgvp.policy.base import Navigator, navigator_class
from akgvp.policy.priors import build_priors
from akgvp.policy.unfrozen import EncoderInTheLoop
from akgvp.replay import Dropout, Recording, dropout
from akgvp.rl.a3c import Learner, SharedAdam
from akgvp.rl.config import RunConfig, TrainConfig
from akgvp.rl.sensors import ObservationBuilder

torch.set_num_threads(1)

#: Small, but two LSTM layers (the layer loop of the recurrence's backward) and dropout on.
SMALL = {"hidden": 16, "lstm_layers": 2}
OPTIONS = {"hoz": {"zones": 2}}
#: 6-step rollouts of 4-step episodes: episodes start in the middle of every rollout.
CFG = RunConfig(train=TrainConfig(envs_per_worker=4, rollout=6, max_episode_steps=4), seed=3)


def _navigator(name: str, extra: dict | None = None) -> tuple:
    world = toy_world()
    store = ToyStore(world)
    builder = ObservationBuilder(world, store, view_features(world, store.object_features))
    torch.manual_seed(0)
    fields = navigator_class(name).Options.model_fields
    opts = {**{k: v for k, v in SMALL.items() if k in fields}, **OPTIONS.get(name, {}), **(extra or {})}
    nav = create_navigator(name, builder.dims, opts, graphs=toy_graphs(12, 3), train_world=world, priors=build_priors(world))
    return world, builder, nav


class _Trunk(nn.Module):
    """uint8 frames ``(B, 8, 8, 3)`` -> ``(B, 8, 2, 2)``: a stand-in image trunk to fine-tune."""

    def __init__(self):
        super().__init__()
        self.conv = nn.Conv2d(3, 8, 4, stride=4)

    def forward(self, frames):
        return torch.relu(self.conv(frames.permute(0, 3, 1, 2).float() / 255))


def _unfrozen() -> tuple:
    world = frames_world()
    store = ArrayStore(world, channels=8, side=2, dim=24)
    builder = ObservationBuilder(world, store, view_features(world, store.object_features), frames=True)
    torch.manual_seed(0)
    nav = create_navigator("akgvp-base", builder.dims, {"hidden": 16}, graphs=toy_graphs(24, 3))
    return world, builder, EncoderInTheLoop(nav, _Trunk())


def _rollout_gradients(world, builder, nav, taped: bool, updates: int = 3, cfg: RunConfig = CFG) -> list[tuple[float, dict]]:
    """Loss and gradients of ``updates`` consecutive rollouts (same weights; the state carries over)."""
    nav = copy.deepcopy(nav).train()
    learner = Learner(cfg, world, builder, nav, nav, None, taped=taped)
    learner.start_chunk(0)
    out = []
    for _ in range(updates):
        loss = learner.gradients()
        out.append((float(loss["total"].detach()), {n: p.grad.clone() for n, p in nav.named_parameters() if p.grad is not None}))
    return out


def _assert_same(ref: list, new: list, rtol: float = 1e-5, loss_rtol: float = 1e-6, scalars: bool = True) -> None:
    """Same losses; each gradient tensor within ``rtol`` of its largest entry (10x that for a
    scalar such as lambda, whose gradient is a sum of many cancelling terms; ``scalars=False``
    leaves those out)."""
    for (loss_a, ga), (loss_b, gb) in zip(ref, new, strict=True):
        assert loss_b == pytest.approx(loss_a, rel=loss_rtol)
        assert ga.keys() == gb.keys()
        for k in (k for k in ga if scalars or ga[k].dim()):
            scale = (float(ga[k].abs().max()) + 1e-12) * (10 if ga[k].dim() == 0 else 1)
            assert float((ga[k] - gb[k]).abs().max()) <= rtol * scale, k


CASES = [*sorted(set(navigator_names()) - {"random"}), "unfrozen"]


def _setup(name: str):
    return _unfrozen() if name == "unfrozen" else _navigator(name)


@pytest.mark.parametrize("name", CASES)
def test_recomputed_rollout_gives_the_taped_loss_and_gradients(name):
    world, builder, nav = _setup(name)
    ref = _rollout_gradients(world, builder, nav, taped=True)
    _assert_same(ref, _rollout_gradients(world, builder, nav, taped=False))
    grads = ref[-1][1]
    if len(grads) > 1:  # not a diagnostic row that learns nothing (a zero anchor)
        assert sum(float(g.abs().sum()) > 0 for g in grads.values()) > len(grads) // 2
    for k in ("controller.adapt.lam", "navigator.controller.adapt.lam"):
        if k in grads:  # eq. 4's lambda is trained through the recurrence of the graph
            assert float(grads[k].abs()) > 0


GATED = sorted(n for n in navigator_names() if "hard_done_mask" in navigator_class(n).Options.model_fields)


@pytest.mark.parametrize("name", GATED)
def test_the_departures_options_are_recomputed_as_they_acted(name):
    """The hard Done mask and the other reading of the previous action (one-hot <-> the previous
    step's probabilities) change the logits the recompute must reproduce."""
    flipped = {"one-hot": "probs", "probs": "one-hot"}[navigator_class(name).Options.model_fields["prev_action"].default]
    world, builder, nav = _navigator(name, {"hard_done_mask": True, "prev_action": flipped})
    _assert_same(_rollout_gradients(world, builder, nav, taped=True, updates=2),
                 _rollout_gradients(world, builder, nav, taped=False, updates=2))


def test_under_bf16_autocast_the_recompute_gives_the_taped_gradients_to_bf16_precision():
    """(Lambda's gradient, a difference of sums, is left out: bf16's rounding is most of it.)"""
    world, builder, nav = _navigator("akgvp-base")
    cfg = CFG.model_copy(update={"train": CFG.train.model_copy(update={"bf16": True})})
    ref = _rollout_gradients(world, builder, nav, taped=True, updates=2, cfg=cfg)
    _assert_same(ref, _rollout_gradients(world, builder, nav, taped=False, updates=2, cfg=cfg), rtol=3e-2, loss_rtol=1e-5, scalars=False)


@pytest.mark.parametrize("name", ["akgvp-base", "akgvp-ci", "hoz", "lstde", "baseline"])
def test_step_by_step_default_sequence_under_replay_gives_the_same(name, monkeypatch):
    """The default ``Navigator.sequence`` (what a navigator without a batched one gets) replays
    the same draws and products step by step."""
    world, builder, nav = _navigator(name)
    ref = _rollout_gradients(world, builder, nav, taped=True, updates=2)
    monkeypatch.setattr(type(nav), "sequence", Navigator.sequence)
    _assert_same(ref, _rollout_gradients(world, builder, nav, taped=False, updates=2))


@pytest.mark.parametrize(("name", "module"), [("akgvp-base", "dropout"), ("akgvp-ci", "keep")])
def test_without_the_replayed_draws_the_gradient_is_another(name, module, monkeypatch):
    """If the recompute drew new dropout masks (or new CI zeroing) instead of replaying the
    acting pass's, its gradient would belong to other actions' probabilities: the equality
    above would fail."""
    from akgvp.replay import RandomKeep

    world, builder, nav = _navigator(name)
    ref = _rollout_gradients(world, builder, nav, taped=True, updates=1)
    cls = Dropout if module == "dropout" else RandomKeep
    plain = cls.forward

    def fresh_draws(self, *args):
        if self.replaying:
            self.take(args[0] if module == "keep" else args[0].shape[0])  # consume, but draw anew
            rec, self.recording = self.recording, None
            try:
                return plain(self, *args)
            finally:
                self.recording = rec
        return plain(self, *args)

    monkeypatch.setattr(cls, "forward", fresh_draws)
    new = _rollout_gradients(world, builder, nav, taped=False, updates=1)
    with pytest.raises(AssertionError):
        _assert_same(ref, new, rtol=1e-3)


def test_dropout_records_the_mask_f_dropout_draws():
    """The acting pass's dropout is F.dropout bit for bit (same draws, same result), also on the
    channels-last views the small-map convs return."""
    x = torch.randn(5, 7, 2, 2)
    for inp in (x, x.permute(0, 2, 3, 1).contiguous().permute(0, 3, 1, 2)):
        torch.manual_seed(4)
        ref = F.dropout(inp, 0.25, True)
        after_ref = torch.rand(3)
        torch.manual_seed(4)
        out, noise = dropout(inp, 0.25)
        assert torch.equal(out, ref) and torch.equal(inp * noise, ref)
        assert torch.equal(torch.rand(3), after_ref)  # the generator moved on as F.dropout moves it


def test_a_recompute_that_leaves_recorded_draws_fails():
    layer = Dropout(0.5).train()
    rec = Recording()
    with torch.no_grad(), rec.acting(layer):
        layer(torch.ones(3, 4))
        layer(torch.ones(3, 4))
    with pytest.raises(RuntimeError, match="untaken"), rec.replaying(layer):
        layer(torch.ones(3, 4))  # only one of the two steps replayed
    with pytest.raises(RuntimeError, match="asks for 4 rows"), Recording().replaying(layer):
        layer(torch.ones(4, 4))


def test_shared_adam_is_torch_fused_adam_and_does_not_import_dynamo():
    torch.manual_seed(0)
    a, b = nn.Linear(5, 3), nn.Linear(5, 3)
    b.load_state_dict(a.state_dict())
    ours, ref = SharedAdam(a.parameters(), lr=1e-2), torch.optim.Adam(b.parameters(), lr=1e-2, eps=1e-3, amsgrad=True, fused=True)
    for _ in range(4):
        x = torch.randn(2, 5)
        for m, opt in ((a, ours), (b, ref)):
            opt.zero_grad()
            m(x).square().sum().backward()
            opt.step()
    assert all(torch.equal(p, q) for p, q in zip(a.parameters(), b.parameters(), strict=True))
    mine, theirs = ours.state_dict(), ref.state_dict()
    assert mine["param_groups"] == theirs["param_groups"]
    assert all(torch.equal(mine["state"][i][k], v) for i, st in theirs["state"].items() for k, v in st.items())
    fresh = SharedAdam(nn.Linear(5, 3).parameters())
    fresh.load_state_dict(theirs)  # a checkpoint written by torch.optim.Adam (or the old SharedAdam) loads
    assert all(torch.equal(fresh.state_dict()["state"][i][k], v) for i, st in theirs["state"].items() for k, v in st.items())
    code = ("import sys, torch\nfrom akgvp.rl.a3c import SharedAdam\nm = torch.nn.Linear(2, 2)\no = SharedAdam(m.parameters())\n"
            "m(torch.ones(1, 2)).sum().backward()\no.step()\no.state_dict()\nsys.exit('torch._dynamo' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
