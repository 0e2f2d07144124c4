"""``akgvp pretrain clip``: open_clip's CLIP trained from scratch on the corpus (contrastive).

The model is open_clip's own (``RN50-akgvp-tiny`` at the tiny scale, ``RN50-quickgelu`` at full
scale; :data:`akgvp.encoders.clip.MODEL_NAMES`), initialised exactly as ``random-init`` is, and
trained with ``open_clip.loss.ClipLoss`` on (frame, caption) pairs. A caption names what the world
says is in the frame (categories in view at any distance, largest first, and the room type) with
one of :data:`TEMPLATES`, drawn afresh every step, so the text tower learns the category words
and the single-object template is the encoder's zero-shot prompt ``"a photo of a {}."``.
Frames are flipped left-right at random. The weights file loads through ``--weights FILE``.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from ..constants import CATEGORIES, ROOM_TYPES
from ..encoders.clip import PROMPT, category_phrase

ROOM_WORDS = {"kitchen": "kitchen", "living_room": "living room", "bedroom": "bedroom", "bathroom": "bathroom"}
#: Caption templates; ``{objs}`` lists up to 4 categories in view ("a sink, a kettle and a pan").
TEMPLATES = (
    PROMPT,  # "a photo of a {}." filled with one category in view (the zero-shot prompt)
    "a photo of {objs} in a {room}.",
    "a {room} with {objs}.",
    "{objs}.",
    "a view of a {room} showing {objs}.",
)
EMPTY = ("a photo of a {room}.", "a wall of a {room}.")
MAX_OBJECTS = 4


def _listing(names: list[str]) -> str:
    words = [f"a {category_phrase(n)}" for n in names]
    return words[0] if len(words) == 1 else ", ".join(words[:-1]) + " and " + words[-1]


def caption(area: np.ndarray, room: int, rng: np.random.Generator, min_area: float) -> str:
    """One caption of a frame from its per-category ``area (22,)`` and room type index."""
    room_word = ROOM_WORDS[ROOM_TYPES[room]]
    seen = [k for k in np.argsort(-area, kind="stable") if area[k] >= min_area][:MAX_OBJECTS]
    if not seen:
        return EMPTY[rng.integers(len(EMPTY))].format(room=room_word)
    t = int(rng.integers(len(TEMPLATES)))
    if t == 0:
        return PROMPT.format(category_phrase(CATEGORIES[seen[int(rng.integers(len(seen)))]]))
    names = [CATEGORIES[k] for k in seen]
    if t == 3 or t == 1:
        rng.shuffle(names)
    return TEMPLATES[t].format(objs=_listing(names), room=room_word)


class ClipPretraining:
    """The model, its preprocessing and the loss of one step; ``scale`` as the encoders'."""

    def __init__(self, scale: str):
        import open_clip

        from ..encoders.base import RANDOM_INIT, ImageTrunk, resolve_weights
        from ..encoders.clip import MODEL_NAMES, _create_model

        self.scale, self.model_name = scale, MODEL_NAMES[scale]
        self.model = _create_model(scale, resolve_weights(RANDOM_INIT, (), ""))
        size = self.model.visual.image_size[0]
        self.prep = ImageTrunk(torch.nn.Identity(), size, open_clip.OPENAI_DATASET_MEAN, open_clip.OPENAI_DATASET_STD)
        self.loss = open_clip.loss.ClipLoss()
        self.tokenize = open_clip.tokenize

    def step_loss(self, frames: np.ndarray, captions: list[str], flip: np.ndarray | None = None) -> Tensor:
        """ClipLoss of a batch: frames uint8 ``(B, S, S, 3)``, one caption per frame."""
        x = self.prep.preprocess(torch.from_numpy(np.ascontiguousarray(frames)))
        if flip is not None and flip.any():
            x[torch.from_numpy(flip)] = x[torch.from_numpy(flip)].flip(-1)
        img = self.model.encode_image(x, normalize=True)
        txt = self.model.encode_text(self.tokenize(captions), normalize=True)
        return self.loss(img, txt, self.model.logit_scale.exp())


def train_clip(corpus, out, scale: str, cfg, progress: bool = True) -> dict:
    """Pre-train on ``corpus`` (:class:`~.corpus.Corpus`), write ``out`` (weights + stamp)."""
    from . import loop
    from .checkpoint import save_weights

    job = ClipPretraining(scale)
    train_idx, val_idx = corpus.split()
    min_area = float(corpus.manifest["min_area"])

    def batch_loss(idx: np.ndarray, rng: np.random.Generator, flip: bool) -> Tensor:
        caps = [caption(corpus.area[i].astype(np.float32), int(corpus.room[i]), rng, min_area) for i in idx]
        return job.step_loss(corpus.frames[idx], caps, rng.random(len(idx)) < 0.5 if flip else None)

    def eval_loss() -> float:
        pool = val_idx if len(val_idx) >= 16 else train_idx
        idx = loop.batch_indices(pool, cfg, loop.EVAL_STEP)
        with torch.no_grad():
            return float(batch_loss(idx, np.random.default_rng(12345), flip=False))

    before = eval_loss()
    res = loop.run(out, job.model, cfg, lambda s: batch_loss(loop.batch_indices(train_idx, cfg, s),
                                                            np.random.default_rng([cfg.seed, s, 1]), True),
                   desc=f"pretrain clip ({corpus.name})", progress=progress)
    after = eval_loss()
    meta = {"kind": "clip", "model": job.model_name, "scale": scale, "corpus": corpus.name, "steps": cfg.steps,
            "batch": cfg.batch, "lr": cfg.lr, "seed": cfg.seed, "loss": "open_clip.loss.ClipLoss",
            "templates": list(TEMPLATES), "eval_loss_before": before, "eval_loss_after": after,
            "train_loss_first": res.losses[0] if res.losses else None, "train_loss_last": res.losses[-1] if res.losses else None,
            "seconds": res.seconds, "resumed_at": res.resumed_at, "threads": res.threads}
    meta["stamp"] = save_weights(out, job.model.state_dict(), meta)
    loop.clear_resume(out)
    return meta
