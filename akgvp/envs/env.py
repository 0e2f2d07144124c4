"""A single-scene ObjectNav environment with the gymnasium API (same rules as the batched one)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..constants import CATEGORIES, CATEGORY_INDEX, N_ACTIONS
from ..scenes.contract import Scene
from ..scenes.world import World
from .config import RewardConfig
from .episodes import Episode, allowed_targets, start_candidates
from .vec import rewards, step_states


class ObjectNavEnv(gym.Env):
    """ObjectNav in one scene. Observation: ``{"state": local state, "target": category index,
    "frame": RGB (H, W, 3)}``; actions: :data:`~akgvp.constants.ACTIONS` (Done = 5).

    ``reset(options={"episode": Episode})`` starts a fixed episode; otherwise a random target and
    start are drawn from the seeded ``np_random``.
    """

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, scene: Scene, max_steps: int = 30, rewards: RewardConfig | None = None):
        self.scene, self.world = scene, World([scene])
        self.max_steps, self.reward_cfg = max_steps, rewards or RewardConfig()
        h, w = scene.frames.shape[1:3]
        self.observation_space = spaces.Dict({
            "state": spaces.Discrete(scene.n_states),
            "target": spaces.Discrete(len(CATEGORIES)),
            "frame": spaces.Box(0, 255, (h, w, 3), dtype=np.uint8),
        })
        self.action_space = spaces.Discrete(N_ACTIONS)
        self.render_mode = "rgb_array"

    def _obs(self) -> dict:
        return {"state": self.state, "target": self.target, "frame": np.array(self.scene.frames[self.state])}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        ep = (options or {}).get("episode") or self._sample()
        self.state, self.target, self.t = ep.start, CATEGORY_INDEX[ep.target], 0
        self.shortest = ep.shortest
        return self._obs(), {"shortest": ep.shortest}

    def _sample(self) -> Episode:
        targets = allowed_targets(self.scene)
        c = int(targets[self.np_random.integers(len(targets))])
        starts = start_candidates(self.scene, c)
        s = int(starts[self.np_random.integers(len(starts))])
        return Episode(self.scene.name, CATEGORIES[c], s, int(self.scene.distances[s, c]))

    def step(self, action: int):
        s, a, c = np.array([self.state]), np.array([int(action)]), np.array([self.target])
        nxt, moved, done_called, succ = step_states(self.world, s, a, c)
        r = float(rewards(self.reward_cfg, self.world, s, nxt, c, a, succ, first=self.t == 0)[0])
        self.state, self.t = int(nxt[0]), self.t + 1
        terminated = bool(done_called[0])
        truncated = not terminated and self.t >= self.max_steps
        info = {"success": bool(succ[0]), "move_failed": bool(a[0] < 5 and not moved[0]), "length": self.t,
                "shortest": self.shortest}
        return self._obs(), r, terminated, truncated, info

    def render(self):
        return np.asarray(self.scene.frames[self.state])
