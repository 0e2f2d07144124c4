"""Environment observations -> navigator observations.

The environment speaks in global state indices (:class:`~akgvp.envs.vec.EnvObs`); navigators
read features (:class:`~akgvp.policy.base.Obs`). The builder gathers, per row: the image map of
the state from the feature store, the target's object feature, the detected goal categories
(ground-truth visibility, the learned detector, or none: ``RunConfig.detector``) and the current view's graph feature (eq. 1 on the current view,
:func:`akgvp.graph.observe.view_features`).
"""

from __future__ import annotations

import numpy as np
import torch

from ..constants import CATEGORY_INDEX, N_ACTIONS
from ..envs.vec import EnvObs
from ..policy.base import InputDims, Obs
from ..scenes.world import World
from .config import DETECTORS


class ObservationBuilder:
    """Turns :class:`EnvObs` (B rows) into :class:`Obs` tensors.

    ``store`` has ``gather(global_states) -> (B, C, 7, 7) float16`` and ``object_features
    (22, D)``; ``view_features = (view_feature (G, D) float32, has_object (G,) bool)`` over the
    world's global states.
    """

    def __init__(self, world: World, store, view_features: tuple[np.ndarray, np.ndarray] | None = None,
                 detector: str = "oracle", frames: bool = False, hidden: tuple[str, ...] = (),
                 detections: np.ndarray | None = None):
        if detector not in DETECTORS:
            raise ValueError(f"detector must be one of {DETECTORS}, got {detector!r}")
        self.world, self.store = world, store
        self.object_features = torch.from_numpy(np.ascontiguousarray(store.object_features, dtype=np.float32))
        d = self.object_features.shape[1]
        if view_features is None:
            view_features = (np.zeros((world.n_states, d), np.float32), np.zeros(world.n_states, bool))
        vf, has = view_features
        if detector == "none":  # eq. 1 of the current view is built from detections too
            vf, has = np.zeros_like(vf), np.zeros_like(has)
        if vf.shape != (world.n_states, d) or has.shape != (world.n_states,):
            raise ValueError(f"view features must be ({world.n_states}, {d}) and ({world.n_states},), got {vf.shape} and {has.shape}")
        #: With ``frames``: RGB frames go into ``Obs.frames`` and the store's f_img is not read
        #: (an unfrozen encoder computes it, :class:`akgvp.policy.unfrozen.EncoderInTheLoop`).
        self.frames = frames
        self.view_feature = torch.from_numpy(np.ascontiguousarray(vf, dtype=np.float32))
        self.view_has_object = torch.from_numpy(np.asarray(has, dtype=bool))
        visible = np.array(world.category_visible, dtype=bool, copy=True)  # masked below; the env reads the world's
        if detector == "learned":
            if detections is None or np.shape(detections) != visible.shape:
                raise ValueError(f"detector 'learned' needs detections of shape {visible.shape}, got "
                                 f"{None if detections is None else np.shape(detections)}")
            visible = np.array(detections, dtype=bool, copy=True)
        elif detector == "none":
            visible = np.zeros_like(visible)
        #: ``(G, 22)`` what the detector reports per global state: ground truth, the learned
        #: detector's decisions (``detections``, precomputed once per world), or nothing.
        self.visible = torch.from_numpy(visible)
        #: ``hidden``: categories the detector never reports (zero-shot training; the caller
        #: builds ``view_features`` with the same categories masked).
        self.visible[:, [CATEGORY_INDEX[c] for c in hidden]] = False

    @property
    def dims(self) -> InputDims:
        """Input shapes for :func:`~akgvp.policy.base.create_navigator`."""
        c, h, _ = (int(x) for x in self.store.image_shape)
        return InputDims(img_channels=c, img_size=h, obj_dim=int(self.object_features.shape[1]))

    def __call__(self, env_obs: EnvObs, prev_probs: torch.Tensor | None = None) -> Obs:
        """``prev_probs (B, 6)``: each row's action probabilities of its previous step (detached),
        as the acting loop last computed them; rows whose episode starts get zeros."""
        g = np.asarray(env_obs.state, dtype=np.int64)
        gt = torch.from_numpy(g)
        target = torch.from_numpy(np.asarray(env_obs.target, dtype=np.int64))
        f_img = torch.empty(len(g), 0) if self.frames else torch.from_numpy(np.asarray(self.store.gather(g))).float()
        return Obs(
            f_img=f_img,
            f_obj=self.object_features[target],
            target=target,
            prev_action=torch.from_numpy(np.asarray(env_obs.prev_action, dtype=np.int64)),
            room_type=torch.from_numpy(np.asarray(env_obs.room_type, dtype=np.int64)),
            visible=self.visible[gt],
            view_feature=self.view_feature[gt],
            view_has_object=self.view_has_object[gt],
            episode_start=torch.from_numpy(np.asarray(env_obs.episode_start, dtype=bool)),
            frames=self.gather_frames(g) if self.frames else None,
            prev_probs=_fed_back(prev_probs, env_obs.episode_start, len(g)),
            state=gt,
        )

    def gather_frames(self, g: np.ndarray) -> torch.Tensor:
        """``(B, H, W, 3)`` uint8 RGB frames of global states ``g`` (from the memory-mapped scenes)."""
        w = self.world
        scene = w.scene_of_state[g]
        local = g - w.offsets[scene]
        return torch.from_numpy(np.stack([w.scenes[i].frames[s] for i, s in zip(scene, local, strict=True)]))


def _fed_back(prev_probs: torch.Tensor | None, episode_start: np.ndarray, n: int) -> torch.Tensor:
    """``(B, 6)`` float32 previous-step probabilities, zero where an episode starts (or none fed)."""
    if prev_probs is None:
        return torch.zeros(n, N_ACTIONS)
    start = torch.from_numpy(np.asarray(episode_start, dtype=bool))
    return prev_probs.detach().float().cpu().masked_fill(start[:, None], 0.0)
