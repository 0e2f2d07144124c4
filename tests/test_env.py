"""The ObjectNav environments against hand-worked episodes on a toy scene."""

from __future__ import annotations

import json

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from toys import toy_scene

from akgvp.constants import CATEGORY_INDEX, ZERO_SHOT_HELD_OUT
from akgvp.envs.config import RewardConfig
from akgvp.envs.env import ObjectNavEnv
from akgvp.envs.episodes import Episode, load_episodes, sample_episodes, write_episodes
from akgvp.envs.vec import VecObjectNav
from akgvp.errors import InputError
from akgvp.scenes.contract import SceneObject
from akgvp.scenes.world import World

MOVE, LEFT, RIGHT, DOWN, UP, DONE = range(6)
FRIDGE = CATEGORY_INDEX["Fridge"]


@pytest.fixture(scope="module")
def world():
    return World([toy_scene()])


def fridge_episode(start=0):
    # state 0 = (0, 0) heading 0 horizon 0; Fridge seen from x = 1.0 facing +x (heading 90).
    return Episode("FloorPlan1", "Fridge", start, 4)


def test_shortest_episode_succeeds_with_spl_one(world):
    env = VecObjectNav(world, 1, episodes=[fridge_episode()], max_steps=100)
    env.reset()
    total = 0.0
    for a in (RIGHT, RIGHT, MOVE, MOVE, DONE):
        _, r, done, info = env.step(np.array([a]))
        total += float(r[0])
    assert done[0] and info["success"][0] and info["length"][0] == 5 and info["shortest"][0] == 4
    assert total == pytest.approx(5.0 - 4 * 0.01)
    assert env.finished


def test_blocked_move_leaves_state_and_done_without_target_fails(world):
    env = VecObjectNav(world, 1, episodes=[fridge_episode()], max_steps=100)
    obs = env.reset()
    s0 = obs.state[0]
    obs, _, _, _ = env.step(np.array([RIGHT]))
    obs, _, _, _ = env.step(np.array([RIGHT]))  # heading 90 (+x)
    obs, _, _, _ = env.step(np.array([LEFT]))
    obs, _, _, _ = env.step(np.array([LEFT]))
    obs, _, _, _ = env.step(np.array([LEFT]))
    obs, _, _, _ = env.step(np.array([LEFT]))  # heading 270 (-x): the wall
    before = obs.state[0]
    obs, r, done, _ = env.step(np.array([MOVE]))
    assert obs.state[0] == before != s0 and not done[0] and r[0] == pytest.approx(-0.01)
    obs, r, done, info = env.step(np.array([DONE]))
    assert done[0] and not info["success"][0] and r[0] == pytest.approx(-0.01)
    assert info["dts"][0] == pytest.approx(max(1.5 - 1.0, 0))


def test_timeout_ends_episode_and_autoreset(world):
    env = VecObjectNav(world, 2, max_steps=3, seed=1)
    obs = env.reset()
    assert obs.episode_start.all()
    for _ in range(2):
        obs, _, done, _ = env.step(np.array([LEFT, LEFT]))
        assert not done.any() and not obs.episode_start.any()
    obs, _, done, info = env.step(np.array([LEFT, LEFT]))
    assert done.all() and (info["length"] == 3).all() and obs.episode_start.all() and (obs.t == 0).all()
    assert (obs.prev_action == -1).all()


def test_episode_list_runs_each_once(world):
    eps = [fridge_episode(), fridge_episode(16), fridge_episode(32)]
    eps = [Episode(e.scene, e.target, e.start, int(world.scenes[0].distances[e.start, FRIDGE])) for e in eps]
    env = VecObjectNav(world, 2, episodes=eps, max_steps=2)
    env.reset()
    seen = []
    while not env.finished:
        _, _, done, info = env.step(np.array([LEFT, LEFT]))
        seen += info["episode"][done].tolist()
    assert sorted(seen) == [0, 1, 2]


def test_training_sampler_is_seeded_and_respects_zero_shot(world):
    def starts(seed, targets="all"):
        env = VecObjectNav(world, 8, seed=seed, train_targets=targets)
        o = env.reset()
        return o.state.tolist(), o.target.tolist()

    assert starts(3) == starts(3)
    assert starts(3) != starts(4)
    # toy has Fridge and Sink; neither is held out, so "seen" keeps both
    assert set(starts(3, "seen")[1]) <= {FRIDGE, CATEGORY_INDEX["Sink"]}
    assert not {CATEGORY_INDEX[c] for c in ZERO_SHOT_HELD_OUT} & set(starts(5, "seen")[1])


def test_released_terms_reward_moves_and_metres_not_turns(world):
    # the released judge(): +0.01 per MoveAhead, 0.1 x the decrease of the xz distance (m) to the
    # Fridge (x = 1.5): (0, 0) -> (0.5, 0) -> (1.0, 0) is 1.5 -> 1.0 -> 0.5 m
    cfg = RewardConfig(move_bonus=0.01, progress=0.1)
    env = VecObjectNav(world, 1, episodes=[fridge_episode()], max_steps=100, rewards=cfg)
    env.reset()
    got = [float(env.step(np.array([a]))[1][0]) for a in (RIGHT, RIGHT, MOVE, MOVE, DONE)]
    assert got == pytest.approx([-0.01, -0.01, -0.01 + 0.01 + 0.05, -0.01 + 0.01 + 0.05, 5.0])


def test_first_action_earns_no_distance_term_and_moving_away_earns_only_the_step(world):
    cfg = RewardConfig(move_bonus=0.0, progress=0.1)
    facing_fridge = 2 * 2  # (0, 0), heading 90 (+x), horizon 0
    env = VecObjectNav(world, 1, episodes=[Episode("FloorPlan1", "Fridge", facing_fridge, 2)], max_steps=100, rewards=cfg)
    env.reset()
    got = [float(env.step(np.array([a]))[1][0]) for a in (MOVE, MOVE, LEFT, LEFT, LEFT, LEFT, MOVE)]
    # 1.5 -> 1.0 m (first action: no term), 1.0 -> 0.5 m (+0.05), four turns, then 0.5 -> 1.0 m
    assert got == pytest.approx([-0.01, -0.01 + 0.05, -0.01, -0.01, -0.01, -0.01, -0.01])


@pytest.mark.parametrize("navigator", ["akgvp-base", "akgvp-ci", "akgvp-released", "lstde", "hoz", "baseline", "embclip"])
def test_a_rotation_loop_earns_exactly_the_step_penalty_under_every_rows_reward(world, navigator):
    from akgvp.rl.config import RunConfig

    cfg = RunConfig(navigator={"name": navigator}).train.rewards
    assert cfg.move_bonus is not None and cfg.progress is not None  # resolved from the released code
    env = VecObjectNav(world, 1, episodes=[fridge_episode()], max_steps=100, rewards=cfg)
    env.reset()
    loop = [LEFT, RIGHT, RIGHT, LEFT, UP, DOWN, DOWN, UP] * 3
    got = [float(env.step(np.array([a]))[1][0]) for a in loop]
    assert got == pytest.approx([cfg.step] * len(loop))


def test_released_rewards_follow_each_rows_code_and_explicit_values_win():
    from akgvp.rl.config import RunConfig

    def terms(name, **rewards):
        r = RunConfig(navigator={"name": name}, train={"rewards": rewards}).train.rewards
        return r.move_bonus, r.progress

    assert terms("akgvp-base") == terms("lstde") == terms("akgvp-released") == (0.01, 0.1)
    assert terms("hoz") == (0.01, 0.0)  # HOZ's judge() has no distance term
    assert terms("random") == (0.0, 0.0)
    assert terms("hoz", progress=0.1) == (0.01, 0.1)
    assert RewardConfig() == RewardConfig(move_bonus=None, progress=None)


def test_gymnasium_env_passes_checker_and_matches_vec():
    env = ObjectNavEnv(toy_scene(), max_steps=10)
    check_env(env, skip_render_check=True)
    env.reset(options={"episode": fridge_episode()})
    rewards = [env.step(a)[1] for a in (RIGHT, RIGHT, MOVE, MOVE)]
    _, r, term, trunc, info = env.step(DONE)
    assert term and not trunc and info["success"] and r == 5.0 and rewards == pytest.approx([-0.01] * 4)


def test_episode_files_round_trip_and_reject_bad_input(tmp_path, world):
    scene = world.scenes[0]
    eps = sample_episodes([scene], 5, seed=0, split="test")
    assert eps == sample_episodes([scene], 5, seed=0, split="test")
    assert all(e.shortest > 0 and scene.pose(e.start)[3] == 0 for e in eps)
    f = tmp_path / "test.json"
    write_episodes(f, eps, {"seed": 0})
    assert load_episodes(f, {scene.name: scene}) == eps
    data = json.loads(f.read_text())
    data["episodes"][2]["target"] = "Unicorn"
    f.write_text(json.dumps(data))
    with pytest.raises(InputError, match=r"test.json: episodes\[2\].target"):
        load_episodes(f)
    data["episodes"][2] = {**eps[2].__dict__, "shortest": 99}
    f.write_text(json.dumps(data))
    with pytest.raises(InputError, match="shortest"):
        load_episodes(f, {scene.name: scene})


# -------------------------------------------------------------- zero-shot: a held-out category present

LAPTOP = CATEGORY_INDEX["Laptop"]


def heldout_toy(name: str = "FloorPlan1", room_type: str = "kitchen"):
    """The toy scene plus a held-out Laptop at x = -0.5 m, seen from the x = 0 column facing -x."""
    from test_graph_toys import scene_from_visibility

    base = toy_scene(name)
    ip, flat = np.asarray(base.visible_indptr), np.asarray(base.visible_objects)
    vis = [flat[ip[s]:ip[s + 1]].tolist() for s in range(base.n_states)]
    objects = [*base.objects, SceneObject("Laptop|-0.5|0.8|0.5", "Laptop", (-0.5, 0.8, 0.5), (0.3, 0.1, 0.3))]
    for s in range(base.n_states):
        if np.asarray(base.positions)[s // 16, 0] == 0.0 and (s // 2) % 8 == 6:
            vis[s].append(2)
    return scene_from_visibility(base.positions, vis, objects, name=name, room_type=room_type)


def test_zero_shot_training_never_targets_a_held_out_category_that_is_present():
    world = World([heldout_toy()])
    assert world.scenes[0].categories_present[LAPTOP]

    def targets(kind):
        env = VecObjectNav(world, 64, seed=0, train_targets=kind)
        env.reset()
        out = []
        for _ in range(3):  # new episodes start after Done
            o, _, _, _ = env.step(np.full(64, DONE))
            out += o.target.tolist()
        return set(out)

    assert LAPTOP in targets("all")  # the held-out category is a possible target at all...
    assert targets("seen") == {FRIDGE, CATEGORY_INDEX["Sink"]}  # ...but never in zero-shot training


def test_zeroshot_test_list_targets_only_held_out_categories(tmp_path, capsys):
    from akgvp.cli import main
    from akgvp.constants import room_type_of
    from akgvp.paths import world_paths
    from akgvp.profiles import get_profile
    from akgvp.scenes.contract import write_scene

    paths = world_paths("synthetic", "tiny", tmp_path)
    for name in get_profile("tiny").all_scenes():
        write_scene(paths.scene(name), heldout_toy(name, room_type_of(name)))
    assert main(["episodes", "build", "--profile", "tiny", "--data-root", str(tmp_path)]) == 0
    zs = load_episodes(paths.episodes / "zeroshot-test.json")
    test = load_episodes(paths.episodes / "test.json")
    assert len(zs) == 4 * 8 and {e.target for e in zs} == {"Laptop"}  # the only held-out one present
    assert {e.target for e in test} == {"Fridge", "Sink", "Laptop"}  # the full list draws from all three
