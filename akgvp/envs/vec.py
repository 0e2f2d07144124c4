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

from ..constants import CATEGORIES, CATEGORY_INDEX, DONE, ROOM_TYPES, ZERO_SHOT_HELD_OUT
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
            action: np.ndarray, succ: np.ndarray) -> np.ndarray:
    """Paper rewards (+success / step penalty), plus the released code's shaping if enabled."""
    r = np.where(succ, cfg.success, cfg.step).astype(np.float32)
    if cfg.shaping:
        d_prev = world.distances[prev, target].astype(np.float32)
        d_now = world.distances[nxt, target].astype(np.float32)
        r += np.where(~succ & (action == 0) & (nxt != prev), cfg.move_bonus, 0.0)
        r += np.where(~succ, cfg.progress * np.maximum(d_prev - d_now, 0.0), 0.0).astype(np.float32)
    return r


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
        self.queue = list(episodes) if episodes is not None else None
        self.next_episode = 0
        self._scene_index = {n: i for i, n in enumerate(world.names)}
        if self.queue is None:
            cats = CATEGORIES if train_targets == "all" else tuple(c for c in CATEGORIES if c not in ZERO_SHOT_HELD_OUT)
            self._targets = [allowed_targets(s, cats) for s in world.scenes]
            self._trainable = [i for i, t in enumerate(self._targets) if t]
            if not self._trainable:
                raise ValueError("no scene of this world has a reachable target")
            self._starts: dict[tuple[int, int], np.ndarray] = {}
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
        for i in range(self.n):
            self._start(i)
        return self.obs.copy()

    def _start(self, i: int) -> None:
        o = self.obs
        if self.queue is None:
            ep = self._sample()
        elif self.next_episode < len(self.queue):
            ep = self.queue[self.next_episode]
            self.episode_id[i] = self.next_episode
            self.next_episode += 1
        else:
            o.active[i], o.episode_start[i] = False, False
            return
        si = self._scene_index[ep.scene]
        o.scene[i], o.state[i] = si, self.world.offsets[si] + ep.start
        o.target[i], o.room_type[i] = CATEGORY_INDEX[ep.target], self.world.room_type_index[si]
        o.prev_action[i], o.episode_start[i], o.active[i], o.t[i] = -1, True, True, 0
        self.shortest[i], self.limit[i] = ep.shortest, self.limit_of_scene[si]

    def _sample(self) -> Episode:
        si = self._trainable[self.rng.integers(len(self._trainable))]
        targets = self._targets[si]
        c = targets[self.rng.integers(len(targets))]
        key = (si, c)
        if key not in self._starts:
            self._starts[key] = start_candidates(self.world.scenes[si], c)
        starts = self._starts[key]
        s = int(starts[self.rng.integers(len(starts))])
        return Episode(self.world.names[si], CATEGORIES[c], s, int(self.world.scenes[si].distances[s, c]))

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
        reward = np.where(act, rewards(self.reward_cfg, w, o.state, nxt, o.target, a, succ), 0.0).astype(np.float32)
        t = o.t + act
        done = act & (done_called | (t >= self.limit))
        dist = w.nearest_instance_distance[nxt, o.target]
        info = {"success": succ & act, "length": t.copy(), "shortest": self.shortest.copy(),
                "final_distance": dist, "dts": np.maximum(dist - 1.0, 0.0), "episode": self.episode_id.copy()}
        o.state, o.t = nxt, t
        o.prev_action = np.where(act, a, o.prev_action)
        o.episode_start[:] = False
        for i in np.flatnonzero(done):
            self._start(int(i))
        return o.copy(), reward, done, info
