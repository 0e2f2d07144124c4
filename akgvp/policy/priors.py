"""L-sTDE's object co-occurrence prior (Zhang et al. 2023, "Layout-based Causal Inference for
Object Navigation", CVPR), the per-room-type Dirichlet that the ``lstde`` and ``akgvp-released``
navigators use to weight object features, its online update and the kappa of its causal inference.

What it follows (public code ``sx-zhang/Layout-based-sTDE``: ``models/object_distribution.py``,
and its prior file ``prior_distribution/dis_param_AI2THOR_v2.mat``):

- **Prior.** For each room type a ``(22, 22)`` matrix alpha; row ``i`` holds the Dirichlet
  parameters of "which other category j is seen together with i". The released file is a
  22 x 21 table of raw co-occurrence counts plus one (its minimum is exactly 1), padded with a zero
  diagonal. Here it is computed the same way from the training scenes' ground-truth visibility:
  ``alpha[i, j] = 1 + #{training states whose view sees both i and j}`` for ``i != j``, 0 on the
  diagonal (:func:`cooccurrence_alpha`, :func:`build_priors`).
- **Online update** (:func:`prior_step`). When the current view is *new* (its 22-d presence vector
  differs, by mean squared difference > 1e-4, from every vector in a memory of the last
  ``memory`` updates) and shows at least two goal categories: ``alpha_post = alpha + 5 * obs``,
  ``obs`` broadcast over rows as the released code does (it adds ``update_scale * observed`` to
  every row; the co-observation matrix it builds next to it is unused). Then
  ``kappa = tanh(|sum_i KL(Dir(alpha_post_i + e_i) || Dir(alpha_i + e_i))|)`` and the posterior
  becomes the next prior. Without an update ``kappa <- 0.8 * kappa``.
- **Attention weights** (:func:`attention_weights`): ``P = alpha / alpha.sum(-1) + I`` and the
  weight of category ``i`` for target ``g`` is ``P[i, g]``.

What differs: the released memory ``torch.cat((current, memory[1:]))`` always overwrites slot 0,
so in effect it remembers only the last update; here the memory is a real FIFO of ``memory``
slots (``memory=1`` reproduces the released behaviour). Counts are per state (view) of this
world's training scenes, not the authors' detector output over AI2-THOR.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import Tensor
from torch.distributions import Dirichlet, kl_divergence

from ..constants import CATEGORIES, CATEGORY_INDEX, ROOM_TYPES
from ..errors import InputError
from ..io import atomic_dir, atomic_write_json, expect_path

#: Released-code constants (``object_distribution.py``): update coefficient, novelty threshold,
#: memory length, decay of kappa when nothing new is seen.
UPDATE_SCALE: float = 5.0
NOVELTY_THRESHOLD: float = 1e-4
MEMORY: int = 20
KAPPA_DECAY: float = 0.8
PRIOR_FILE = "cooccurrence_alpha.npy"
MANIFEST_FILE = "manifest.json"


def cooccurrence_alpha(masks: list[np.ndarray]) -> np.ndarray:
    """Dirichlet prior of one room type from the visibility of its training scenes.

    ``masks``: one ``(N_s, C)`` bool array per scene (category visible from each state).
    Returns ``(C, C)`` float32 ``alpha[i, j] = 1 + #states seeing both i and j`` (i != j), 0 on the
    diagonal, as the released ``dis_param_AI2THOR_v2.mat`` (counts + 1, zero-padded diagonal).
    """
    if not masks:
        raise ValueError("cooccurrence_alpha needs at least one scene")
    c = masks[0].shape[1]
    counts = np.zeros((c, c), dtype=np.float64)
    for m in masks:
        if len(m) >= 1 << 24:
            raise ValueError(f"cooccurrence_alpha: {len(m)} states in one scene, more than float32 counts exactly")
        m = np.asarray(m, dtype=np.float32)  # 0/1 products: float32 sums are exact below 2**24 (and BLAS's float32 path is ~100x faster here)
        counts += m.T @ m
    alpha = counts + 1.0
    np.fill_diagonal(alpha, 0.0)
    return alpha.astype(np.float32)


@dataclass
class CooccurrencePriors:
    """Per-room-type priors: ``alpha (R, C, C)`` float32 (R = 4 room types in ROOM_TYPES order)."""

    alpha: np.ndarray
    manifest: dict

    def tensor(self) -> Tensor:
        """``(R, C, C)`` float32 tensor."""
        return torch.as_tensor(np.asarray(self.alpha, dtype=np.float32))


def build_priors(world, scene_names: list[str] | None = None, hidden: tuple[str, ...] = ()) -> CooccurrencePriors:
    """Priors of every room type from ``world``'s scenes (default: all; pass the training split).

    A room type with no scene gets the uninformative ``alpha = 1`` off the diagonal. ``hidden``
    categories (zero-shot training) are counted as never seen: their rows and columns stay 1.
    """
    names = scene_names if scene_names is not None else world.names
    unknown = sorted(set(names) - set(world.names))
    if unknown:
        raise InputError(None, "scenes", f"scenes of the world {world.names}", unknown)
    by_type: dict[str, list[np.ndarray]] = {rt: [] for rt in ROOM_TYPES}
    for scene in world.scenes:
        if scene.name in names:
            seen = np.array(scene.category_visible, dtype=bool, copy=True)
            seen[:, [CATEGORY_INDEX[c] for c in hidden]] = False
            by_type[scene.room_type].append(seen)
    empty = np.ones((len(CATEGORIES), len(CATEGORIES)), dtype=np.float32)
    np.fill_diagonal(empty, 0.0)
    alpha = np.stack([cooccurrence_alpha(m) if m else empty for m in by_type.values()])
    manifest = {"kind": "lstde-cooccurrence-prior", "room_types": list(ROOM_TYPES),
                "categories": list(CATEGORIES), "scenes": sorted(names),
                "count": "states seeing both categories, +1; zero diagonal", "hidden": list(hidden)}
    return CooccurrencePriors(alpha, manifest)


def save_priors(path: str | Path, priors: CooccurrencePriors) -> None:
    """Write ``priors`` as a folder (``cooccurrence_alpha.npy`` + ``manifest.json``) atomically."""
    with atomic_dir(path) as tmp:
        np.save(tmp / PRIOR_FILE, np.asarray(priors.alpha, dtype=np.float32))
        atomic_write_json(tmp / MANIFEST_FILE, priors.manifest)


def load_priors(path: str | Path) -> CooccurrencePriors:
    """Read a folder written by :func:`save_priors` (``np.load(allow_pickle=False)``)."""
    path = Path(path)
    file = path / PRIOR_FILE
    expect_path(file, PRIOR_FILE, "file", "a co-occurrence prior array")
    alpha = np.load(file, allow_pickle=False)
    c = len(CATEGORIES)
    if alpha.shape != (len(ROOM_TYPES), c, c) or alpha.dtype != np.float32:
        raise InputError(file, "alpha", f"float32 of shape {(len(ROOM_TYPES), c, c)}", f"{alpha.dtype} {alpha.shape}")
    manifest = json.loads((path / MANIFEST_FILE).read_text()) if (path / MANIFEST_FILE).is_file() else {}
    return CooccurrencePriors(alpha, manifest)


def dirichlet_kl(alpha_post: Tensor, alpha_prior: Tensor) -> Tensor:
    """``sum_i KL(Dir(alpha_post_i + e_i) || Dir(alpha_prior_i + e_i))`` per batch row.

    ``alpha_* (B, C, C)`` -> ``(B,)``. The ``+ e_i`` (identity) keeps the zero diagonal positive,
    as the released ``compute_kl``.
    """
    eye = torch.eye(alpha_post.shape[-1], dtype=alpha_post.dtype, device=alpha_post.device)
    return kl_divergence(Dirichlet(alpha_post + eye), Dirichlet(alpha_prior + eye)).sum(-1)


def novel_view(obs: Tensor, memory: Tensor, threshold: float = NOVELTY_THRESHOLD) -> Tensor:
    """Whether each view is new: ``obs (B, C)`` float presence, ``memory (B, L, C)`` -> ``(B,)`` bool.

    New = at least two goal categories in view and mean squared difference > ``threshold`` to
    every remembered vector (the released ``observation_memory_update`` condition).
    """
    diff = (memory - obs[:, None, :]).square().mean(-1).amin(-1)
    return (diff > threshold) & (obs.sum(-1) > 1)


def prior_step(alpha: Tensor, memory: Tensor, kappa: Tensor, visible: Tensor,
               update_scale: float = UPDATE_SCALE) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """One online update of the co-occurrence prior for a batch of episodes.

    ``alpha (B, C, C)``, ``memory (B, L, C)`` (newest first), ``kappa (B,)``, ``visible (B, C)``
    bool. Returns ``(alpha, memory, kappa, updated (B,) bool)``: where the view is new,
    ``alpha <- alpha + update_scale * obs`` (added to every row), ``kappa = tanh(|KL|)`` of that
    step and the view is pushed into the memory; elsewhere ``kappa <- 0.8 * kappa``.
    """
    obs = visible.to(alpha.dtype)
    new = novel_view(obs, memory)
    post = alpha + update_scale * obs[:, None, :]
    kappa_new = torch.tanh(dirichlet_kl(post, alpha).abs())
    pushed = torch.cat([obs[:, None, :], memory[:, :-1]], dim=1)
    alpha = torch.where(new[:, None, None], post, alpha)
    memory = torch.where(new[:, None, None], pushed, memory)
    kappa = torch.where(new, kappa_new, KAPPA_DECAY * kappa)
    return alpha, memory, kappa, new


def attention_weights(alpha: Tensor, target: Tensor) -> Tensor:
    """Prior weight of every category for each episode's target.

    ``alpha (B, C, C)``, ``target (B,)`` int64 -> ``(B, C)``: ``P[i, g]`` with
    ``P = alpha / alpha.sum(-1, keepdim=True) + I`` (released ``pro_matrix_update`` and
    ``prob_matrix @ target_one_hot``).
    """
    p = alpha / alpha.sum(-1, keepdim=True).clamp_min(1e-12)
    p = p + torch.eye(alpha.shape[-1], dtype=alpha.dtype, device=alpha.device)
    index = target.view(-1, 1, 1).expand(-1, alpha.shape[1], 1)
    return p.gather(2, index).squeeze(-1)


def initial_prior_state(priors: Tensor, room_type: Tensor, memory: int = MEMORY) -> dict[str, Tensor]:
    """Fresh per-episode state: ``alpha (B, C, C)`` of each row's room type, an all-zero
    ``memory (B, L, C)`` (as the released code's initial stack) and ``kappa (B,) = 0``.

    ``priors (R, C, C)``, ``room_type (B,)`` int64.
    """
    alpha = priors[room_type]
    b, c = alpha.shape[0], alpha.shape[-1]
    return {
        "prior_alpha": alpha.clone(),
        "prior_memory": alpha.new_zeros(b, memory, c),
        "prior_kappa": alpha.new_zeros(b),
    }


def resolve_priors(priors=None, world=None, train_scenes=None) -> tuple[Tensor, str]:
    """The ``(4, 22, 22)`` prior tensor and where it came from.

    ``priors=`` a :class:`CooccurrencePriors`, array or tensor (the trainer's context passes the
    training world's, :mod:`akgvp.rl.context`); else built from ``world`` (the navigator's
    ``train_world=`` or ``world=``, restricted to ``train_scenes=`` if given); else the
    uninformative ``alpha = 1`` off the diagonal (a checkpoint loaded afterwards replaces it:
    the prior is a persistent buffer).
    """
    if priors is not None:
        alpha = priors.alpha if isinstance(priors, CooccurrencePriors) else priors
        return torch.as_tensor(np.asarray(alpha, dtype=np.float32)), "given"
    if world is not None:
        return build_priors(world, list(train_scenes) if train_scenes is not None else None).tensor(), "world"
    c = len(CATEGORIES)
    alpha = torch.ones(len(ROOM_TYPES), c, c) - torch.eye(c)
    return alpha, "uninformative"
