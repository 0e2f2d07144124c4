"""Evaluation: fixed lists run once each, deterministic, independent of the batch size."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from test_rl_toys import toy_setup

from akgvp.envs.episodes import sample_episodes
from akgvp.policy import create_navigator
from akgvp.rl.config import EvalConfig
from akgvp.rl.evaluate import metrics_of, run_episodes

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def setup():
    world, builder, graphs = toy_setup()
    episodes = sample_episodes(world.scenes, 10, 0, "test")
    torch.manual_seed(0)
    nav = create_navigator("akgvp-base", builder.dims, {}, graphs=graphs)
    return world, builder, episodes, nav


def _run(setup, seed=0, **ec):
    world, builder, episodes, nav = setup
    return run_episodes(nav, world, builder, episodes, EvalConfig(max_steps=15, **ec), seed=seed, record=[1])


def test_every_episode_once_in_list_order(setup):
    rows, traces = _run(setup, batch=4)
    episodes = setup[2]
    assert [r["episode"] for r in rows] == list(range(len(episodes)))
    assert all(r["scene"] == e.scene and r["target"] == e.target and r["start"] == e.start for r, e in zip(rows, episodes, strict=True))
    assert all(1 <= r["L"] <= 15 and r["L"] == len(r["actions"].split()) for r in rows)
    assert all(not r["success"] or r["actions"].endswith("5") for r in rows)
    assert len(traces) == 1 and traces[0].extra["episode"] == 1 and len(traces[0].actions) == rows[1]["L"]


def test_same_seed_same_numbers_any_batch(setup):
    a, _ = _run(setup, batch=4)
    b, _ = _run(setup, batch=4)
    c, _ = _run(setup, batch=7)
    assert a == b
    assert [r["actions"] for r in a] == [r["actions"] for r in c]  # per-episode noise: batch-free
    d, _ = _run(setup, seed=1, batch=4)
    assert [r["actions"] for r in a] != [r["actions"] for r in d]


def test_ci_with_random_counterfactual_is_deterministic(setup):
    world, builder, episodes, _ = setup
    torch.manual_seed(0)
    ci = create_navigator("akgvp-ci", builder.dims, {"counterfactual": "random", "tau": -0.5}, graphs=toy_setup()[2])
    runs = [run_episodes(ci, world, builder, episodes, EvalConfig(max_steps=15, batch=4), seed=3)[0] for _ in range(2)]
    assert runs[0] == runs[1]


def test_greedy_is_argmax(setup):
    world, builder, episodes, nav = setup
    rows, traces = run_episodes(nav, world, builder, episodes[:2], EvalConfig(max_steps=6, greedy=True), record=[0])
    tr = traces[0]
    assert list(tr.probs.argmax(1)) == tr.actions


def test_metrics_of_rows(setup):
    rows, _ = _run(setup, batch=4)
    m = metrics_of(rows)
    assert m["SR"] == pytest.approx(np.mean([r["success"] for r in rows]))
    spl = [r["success"] * r["L*"] / max(r["L"], r["L*"]) for r in rows]
    assert m["SPL"] == pytest.approx(np.mean(spl))
