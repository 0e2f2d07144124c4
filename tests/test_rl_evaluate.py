"""Evaluation: fixed lists run once each, deterministic, independent of the batch size."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from test_rl_toys import toy_setup

from akgvp.constants import CATEGORY_INDEX
from akgvp.envs.episodes import sample_episodes
from akgvp.policy import create_navigator
from akgvp.policy.base import Navigator, NavOutput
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
    assert a == c  # per-episode noise: batch-free, every column (L, L*, final_distance, ...)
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
    rows, traces = run_episodes(nav, world, builder, episodes[:2], EvalConfig(max_steps=6), record=[0], greedy=True)
    tr = traces[0]
    assert list(tr.probs.argmax(1)) == tr.actions


def test_readings_are_validated_and_random_skips_argmax(setup):
    from pydantic import ValidationError

    from akgvp.rl.evaluate import active_readings

    assert EvalConfig().readings == ("sampled", "argmax")
    for bad in ((), ("sampled", "sampled"), ("greedy",)):
        with pytest.raises(ValidationError):
            EvalConfig(readings=bad)
    world, builder, episodes, nav = setup
    assert active_readings(("argmax", "sampled"), nav) == ("argmax", "sampled")
    walker = create_navigator("random-walk-gated", builder.dims)
    assert active_readings(("sampled", "argmax"), walker) == ("sampled",)
    assert active_readings(("argmax",), walker) == ("sampled",)


def test_metrics_of_rows(setup):
    rows, _ = _run(setup, batch=4)
    m = metrics_of(rows)
    assert m["SR"] == pytest.approx(np.mean([r["success"] for r in rows]))
    spl = [r["success"] * r["L*"] / max(r["L"], r["L*"]) for r in rows]
    assert m["SPL"] == pytest.approx(np.mean(spl))


# ------------------------------------------------------------ a scripted navigator on a toy world

MOVE, LEFT, RIGHT, DONE = 0, 1, 2, 5


class ScriptedNav(Navigator):
    """Plays a fixed action script (the last action repeats), whatever it sees: the evaluator's
    rows must then be exactly what the toy world says the script does."""

    name = "scripted-test"

    def __init__(self, script: list[int]):
        super().__init__()
        self.script = torch.tensor(script)
        self.dummy = torch.nn.Parameter(torch.zeros(()))

    def initial_state(self, obs):
        return {"t": torch.zeros(obs.batch_size, dtype=torch.long)}

    def step(self, obs, state):
        a = self.script[state["t"].clamp_max(len(self.script) - 1)]
        logits = torch.nn.functional.one_hot(a, 6).float() * 1e4  # beats any Gumbel noise
        return NavOutput(logits, torch.zeros(obs.batch_size), {"t": state["t"] + 1})


def test_scripted_navigator_rows_and_metrics_by_hand():
    """Toy kitchen (3 x 2 positions, 0.5 m grid): the Fridge (x = 1.5 m) is seen from x = 1.0 m facing
    +x. Start = state 4 = (0, 0) facing +x: L* = MoveAhead, MoveAhead, Done = 3 actions.
    - [M, M, Done]: success, L = 3, SPL = 1, final distance 0.5 m (DTS 0).
    - [M, M, M, M, Done]: the last two moves hit the wall: success, L = 5, SPL = 3/5.
    - [Left ...]: never Done: L = the step limit, 7 in the kitchen and 11 in the living room,
      final distance 1.5 m (DTS 0.5), SPL 0.
    Over the four: SR 1/2, SPL (1 + .6) / 4 = .4, DTS (0 + 0 + .5 + .5) / 4 = .25."""
    import dataclasses

    from test_rl_toys import ArrayStore
    from toys import toy_scene

    from akgvp.envs.episodes import Episode
    from akgvp.rl.sensors import ObservationBuilder
    from akgvp.scenes.world import World

    kitchen = toy_scene("FloorPlan1")
    living = dataclasses.replace(toy_scene("FloorPlan201"), room_type="living_room")
    world = World([kitchen, living])
    assert kitchen.distances[4, CATEGORY_INDEX["Fridge"]] == 2  # the world agrees with the hand count
    builder = ObservationBuilder(world, ArrayStore(world))
    ec = EvalConfig(max_steps=7, max_steps_living_room=11, batch=2)
    cases = [([MOVE, MOVE, DONE], "FloorPlan1", (True, 3, 0.5)),
             ([MOVE, MOVE, MOVE, MOVE, DONE], "FloorPlan1", (True, 5, 0.5)),
             ([LEFT], "FloorPlan1", (False, 7, 1.5)),
             ([LEFT], "FloorPlan201", (False, 11, 1.5))]
    rows = []
    for script, scene, (success, length, dist) in cases:
        eps = [Episode(scene, "Fridge", 4, 2), Episode(scene, "Fridge", 4, 2)]  # twice: slots agree
        got, _ = run_episodes(ScriptedNav(script), world, builder, eps, ec, seed=0)
        for r in got:
            assert (r["success"], r["L"], r["L*"], r["shortest_moves"]) == (success, length, 3, 2), (script, scene, r)
            assert r["final_distance"] == pytest.approx(dist)
            assert r["actions"].split() == [str(a) for a in (script + script[-1:] * length)[:length]]
        rows.append(got[0])
    m = metrics_of(rows)
    assert m["SR"] == pytest.approx(0.5) and m["SPL"] == pytest.approx(0.4) and m["DTS"] == pytest.approx(0.25)
    assert m["episodes"] == 4


def test_shortest_path_ceiling_is_perfect_with_the_oracle_and_crosses_off_unreported_views(setup):
    world, builder, episodes, _ = setup
    ceiling = create_navigator("shortest-path-gated", builder.dims)
    assert ceiling.sampled_only
    rows, _ = run_episodes(ceiling, world, builder, episodes, EvalConfig(max_steps=60, batch=4), seed=0)
    assert all(r["success"] for r in rows)
    assert [r["L"] for r in rows] == [r["L*"] for r in rows]  # shortest paths: SPL 1
    # a detector that never reports the target: it visits every success state, crossing each off,
    # then turns until the step limit, never calling Done
    blind = copy.copy(builder)
    blind.visible = torch.zeros_like(builder.visible)
    rows, _ = run_episodes(ceiling, world, blind, episodes, EvalConfig(max_steps=80, batch=4), seed=0)
    assert not any(r["success"] for r in rows) and all(r["L"] == 80 and "5" not in r["actions"].split() for r in rows)
    n_views = int(world.category_visible[:, CATEGORY_INDEX[episodes[0].target]].sum())
    assert n_views > 1 and all(r["actions"].split()[-10:] == ["1"] * 10 for r in rows)
