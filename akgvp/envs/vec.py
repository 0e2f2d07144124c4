"""The batched ObjectNav environment: B episodes stepped at once with array lookups.

One step of all B episodes is a few numpy gathers on the world's concatenated tables
(:class:`~akgvp.scenes.world.World`): next state, target visibility, reward, done. Episodes that
end are reset in place (auto-reset), so a rollout never waits for stragglers.

Training episodes (no ``episodes`` list): a random scene of the world, a random target among the
categories present (``train_targets="seen"`` drops the 6 zero-shot categories), a random start at
horizon 0 from which the target is reachable and not yet visible. Evaluation (an ``episodes``
list): each listed episode runs exactly once, in order over the B slots; slots with nothing left
become inactive.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..constants import CATEGORIES, CATEGORY_INDEX, DONE, MOVE_AHEAD, ROOM_TYPES, ZERO_SHOT_SEEN
from ..scenes.world import World
from ..seeding import rng
from .config import RewardConfig
from .episodes import Episode, allowed_targets, start_candidates


@dataclass
class EnvObs:
    """What the environment tells the agent (B rows, numpy). ``state`` is a GLOBAL state index."""

    scene: np.ndarray
    state: np.ndarray
    target: np.ndarray
    room_type: np.ndarray
    prev_action: np.ndarray
    episode_start: np.ndarray
    active: np.ndarray
    t: np.ndarray

    def copy(self) -> EnvObs:
        return replace(self, **{k: v.copy() for k, v in self.__dict__.items()})


def step_states(world: World, state: np.ndarray, action: np.ndarray, target: np.ndarray):
    """Pure transition: ``(next_state, moved, done_called, success)`` for global states.

    Done (index 5) keeps the state; success = Done while the target is visible.
    """
    done_called = action == DONE
    nxt = np.where(done_called, state, world.transitions[state, np.minimum(action, DONE - 1)])
    succ = done_called & world.category_visible[nxt, target]
    return nxt, nxt != state, done_called, succ


def rewards(cfg: RewardConfig, world: World, prev: np.ndarray, nxt: np.ndarray, target: np.ndarray,
            action: np.ndarray, succ: np.ndarray, first: np.ndarray | bool = False) -> np.ndarray:
    """Rewards of one step for global states ``prev -> nxt`` (:class:`RewardConfig`): ``success``
    where Done succeeds, else ``step`` + ``move_bonus`` for a MoveAhead + ``progress`` *
    max(d_prev - d_now, 0) with d the xz distance to the nearest target instance (0 where
    ``first``, an episode's first action, as the released ``judge()``). ``(B,)`` float32."""
    r = np.full(len(prev), cfg.step, np.float32)
    if cfg.move_bonus:
        r += np.where(action == MOVE_AHEAD, np.float32(cfg.move_bonus), np.float32(0))
    if cfg.progress:
        d = world.nearest_instance_distance
        gain = np.maximum(d[prev, target] - d[nxt, target], 0.0)
        r += np.where(first, 0.0, np.float32(cfg.progress) * gain).astype(np.float32)
    return np.where(succ, np.float32(cfg.success), r).astype(np.float32)


class _EpisodeTable:
    """Episodes as flat arrays (scene index, GLOBAL start state, target, L* moves)."""

    def __init__(self, world: World, episodes: list[Episode]):
        index = {n: i for i, n in enumerate(world.names)}
        self.scene = np.array([index[e.scene] for e in episodes], dtype=np.int64)
        self.state = world.offsets[self.scene] + np.array([e.start for e in episodes], dtype=np.int64)
        self.target = np.array([CATEGORY_INDEX[e.target] for e in episodes], dtype=np.int64)
        self.shortest = np.array([e.shortest for e in episodes], dtype=np.int64)


class _TrainSampler:
    """Uniform scene, then uniform target among its allowed ones, then uniform start — drawn for
    many slots at once from flat tables (no Python loop per reset)."""

    def __init__(self, world: World, categories: tuple[str, ...]):
        pair_scene, pair_target, starts, shortest = [], [], [], []
        for si, scene in enumerate(world.scenes):
            for c in allowed_targets(scene, categories):
                st = start_candidates(scene, c)
                pair_scene.append(si)
                pair_target.append(c)
                starts.append(st + world.offsets[si])
                shortest.append(np.asarray(scene.distances[st, c], dtype=np.int64))
        if not pair_scene:
            raise ValueError("no scene of this world has a reachable target")
        self.pair_scene, self.pair_target = np.array(pair_scene), np.array(pair_target)
        self.n_starts = np.array([len(x) for x in starts])
        self.start_off = np.concatenate([[0], np.cumsum(self.n_starts)[:-1]])
        self.starts, self.shortest = np.concatenate(starts), np.concatenate(shortest)
        self.scenes, first, self.n_pairs = np.unique(self.pair_scene, return_index=True, return_counts=True)
        self.first_pair = first

    def draw(self, g: np.random.Generator, k: int) -> tuple[np.ndarray, ...]:
        """``(scene, global start, target, L* moves)`` for ``k`` new episodes."""
        i = g.integers(len(self.scenes), size=k)
        pair = self.first_pair[i] + (g.random(k) * self.n_pairs[i]).astype(np.int64)
        j = self.start_off[pair] + (g.random(k) * self.n_starts[pair]).astype(np.int64)
        return self.pair_scene[pair], self.starts[j], self.pair_target[pair], self.shortest[j]


class VecObjectNav:
    """B ObjectNav episodes over one world. See the module docstring for how episodes start."""

    def __init__(self, world: World, n_envs: int, *, episodes: list[Episode] | None = None,
                 train_targets: str = "all", max_steps: int | dict[str, int] = 30,
                 rewards: RewardConfig | None = None, seed: int = 0):
        self.world, self.n = world, n_envs
        self.reward_cfg = rewards or RewardConfig()
        self.rng = rng(seed, "vec-env")
        limits = max_steps if isinstance(max_steps, dict) else dict.fromkeys(ROOM_TYPES, max_steps)
        self.limit_of_scene = np.array([limits.get(s.room_type, max(limits.values())) for s in world.scenes])
        self.table = _EpisodeTable(world, episodes) if episodes is not None else None
        self.next_episode = 0
        if self.table is None:
            cats = CATEGORIES if train_targets == "all" else ZERO_SHOT_SEEN
            self.sampler = _TrainSampler(world, cats)
        z = np.zeros(n_envs, dtype=np.int64)
        self.obs = EnvObs(z.copy(), z.copy(), z.copy(), z.copy(), z - 1, np.ones(n_envs, bool), np.ones(n_envs, bool), z.copy())
        self.shortest = z.copy()
        self.episode_id = z - 1
        self.limit = z.copy()

    @property
    def finished(self) -> bool:
        """All fixed episodes have run (always False while training)."""
        return not bool(self.obs.active.any())

    def reset(self) -> EnvObs:
        """Start an episode in every slot and return the first observations."""
        self._start(np.arange(self.n))
        return self.obs.copy()

    def _start(self, slots: np.ndarray) -> None:
        """Start new episodes in ``slots`` (the next listed ones, or freshly sampled)."""
        o = self.obs
        if self.table is None:
            scene, state, target, shortest = self.sampler.draw(self.rng, len(slots))
        else:
            ids = np.arange(self.next_episode, min(self.next_episode + len(slots), len(self.table.scene)))
            self.next_episode += len(ids)
            idle = slots[len(ids):]
            o.active[idle], o.episode_start[idle] = False, False
            slots = slots[: len(ids)]
            self.episode_id[slots] = ids
            t = self.table
            scene, state, target, shortest = t.scene[ids], t.state[ids], t.target[ids], t.shortest[ids]
        o.scene[slots], o.state[slots], o.target[slots] = scene, state, target
        o.room_type[slots] = self.world.room_type_index[scene]
        o.prev_action[slots], o.episode_start[slots], o.active[slots], o.t[slots] = -1, True, True, 0
        self.shortest[slots], self.limit[slots] = shortest, self.limit_of_scene[scene]

    def step(self, actions: np.ndarray):
        """Apply one action per slot. Returns ``(obs, reward, done, info)``; see the module doc.

        ``info`` arrays (B,) are valid where ``done``: success, length (actions incl. Done),
        shortest (L* moves at the start), final_distance (m), dts, episode (index in the list or -1).
        """
        o, w = self.obs, self.world
        a = np.asarray(actions, dtype=np.int64)
        act = o.active.copy()
        nxt, _, done_called, succ = step_states(w, o.state, a, o.target)
        nxt = np.where(act, nxt, o.state)
        reward = np.where(act, rewards(self.reward_cfg, w, o.state, nxt, o.target, a, succ, first=o.t == 0), 0.0).astype(np.float32)
        t = o.t + act
        done = act & (done_called | (t >= self.limit))
        dist = w.nearest_instance_distance[nxt, o.target]
        info = {"success": succ & act, "length": t.copy(), "shortest": self.shortest.copy(),
                "final_distance": dist, "dts": np.maximum(dist - 1.0, 0.0), "episode": self.episode_id.copy()}
        o.state, o.t = nxt, t
        o.prev_action = np.where(act, a, o.prev_action)
        o.episode_start[:] = False
        if done.any():
            self._start(np.flatnonzero(done))
        return o.copy(), reward, done, info
