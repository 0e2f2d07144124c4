"""The diagnostic rows of ours: "Random walk + Done gate" (random-walk-gated)."""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
from test_rl_toys import toy_setup

from akgvp.constants import DONE
from akgvp.envs.episodes import sample_episodes
from akgvp.envs.vec import VecObjectNav
from akgvp.policy import create_navigator
from akgvp.rl.config import EvalConfig
from akgvp.rl.evaluate import run_episodes


def test_walker_moves_uniformly_and_calls_done_exactly_when_the_detector_reports_the_target():
    world, builder, _ = toy_setup()
    obs = builder(VecObjectNav(world, 6, seed=0).reset())
    visible = torch.zeros_like(obs.visible)
    visible[::2, obs.target[::2]] = True
    rows = visible.gather(1, obs.target.view(-1, 1))[:, 0]
    obs = dataclasses.replace(obs, visible=visible)
    p = torch.softmax(create_navigator("random-walk-gated", builder.dims, {})(obs, None).logits, 1)
    assert (p[rows, DONE] > 0.999).all() and (p[~rows, DONE] < 1e-6).all()
    torch.testing.assert_close(p[~rows, :DONE], torch.full((int((~rows).sum()), DONE), 0.2))
    off = create_navigator("random-walk-gated", builder.dims, {"done_gate": False})(obs, None).logits
    assert torch.equal(off, torch.zeros_like(off))  # = Random


def test_every_done_of_the_walker_succeeds_with_the_oracle_detector():
    world, builder, _ = toy_setup()
    nav = create_navigator("random-walk-gated", builder.dims, {})
    episodes = sample_episodes(world.scenes, 40, 0, "test")
    rows, _ = run_episodes(nav, world, builder, episodes, EvalConfig(max_steps=40, batch=16), seed=0)
    done = np.array([r["actions"].split()[-1] == str(DONE) for r in rows])
    ok = np.array([r["success"] for r in rows])
    assert done.any() and (ok == done).all()  # it stops only where the target is seen, and always does
