"""``akgvp pretrain imagenet``: the torchvision ResNet of ``imagenet-rn50`` trained supervised on the
corpus, multi-label classification of the categories in view (the ImageNet analogue, Table III).

The network is exactly the encoder's (:func:`akgvp.encoders.imagenet._architecture`, seeded as
``random-init``); a separate ``Linear(2048, 22)`` head on the average-pooled map is trained with it
and kept in the file beside (``head_state_dict``), so the ``state_dict`` (the classifier ``fc``
untouched) loads strictly through ``--weights FILE``. Frames flipped left-right at random.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor, nn

from ..constants import CATEGORIES


def train_imagenet(corpus, out, scale: str, cfg, progress: bool = True) -> dict:
    """Train on ``corpus`` (:class:`~.corpus.Corpus`), write ``out`` (weights + stamp)."""
    from ..encoders.base import RANDOM_INIT, ImageTrunk, resolve_weights
    from ..encoders.imagenet import MEAN, STD, _load
    from . import loop
    from .checkpoint import save_weights

    net = _load(scale, resolve_weights(RANDOM_INIT, (), ""))
    head = nn.Linear(net.fc.in_features, len(CATEGORIES))
    body = nn.Sequential(*[getattr(net, n) for n in ("conv1", "bn1", "relu", "maxpool", "layer1", "layer2", "layer3", "layer4")])
    model = nn.ModuleDict({"body": body, "head": head})
    from ..encoders.base import INPUT_SIZE

    prep = ImageTrunk(nn.Identity(), INPUT_SIZE[scale], MEAN, STD)
    target = torch.from_numpy(corpus.in_view.astype(np.float32))
    bce = nn.BCEWithLogitsLoss()
    train_idx, val_idx = corpus.split()

    def batch_loss(idx: np.ndarray, flip: np.ndarray | None) -> Tensor:
        x = prep.preprocess(torch.from_numpy(np.ascontiguousarray(corpus.frames[idx])))
        if flip is not None and flip.any():
            f = torch.from_numpy(flip)
            x[f] = x[f].flip(-1)
        return bce(head(body(x).mean((2, 3))), target[idx])

    def eval_loss() -> float:
        return loop.held_out_loss(batch_loss, model, train_idx, val_idx, cfg)

    before = eval_loss()
    step_loss = loop.flipped_batch_loss(batch_loss, train_idx, cfg, stream=3)
    res = loop.run(out, model, cfg, step_loss, desc=f"pretrain imagenet ({corpus.name})", progress=progress)
    after = eval_loss()
    meta = {"kind": "imagenet", "scale": scale, "corpus": corpus.name, "steps": cfg.steps, "batch": cfg.batch,
            "lr": cfg.lr, "seed": cfg.seed, "loss": "BCEWithLogits, multi-label in_view (22)",
            "eval_loss_before": before, "eval_loss_after": after, "seconds": res.seconds, "resumed_at": res.resumed_at, "threads": res.threads,
            "train_loss_first": res.losses[0] if res.losses else None, "train_loss_last": res.losses[-1] if res.losses else None}
    meta["stamp"] = save_weights(out, net.state_dict(), meta, extra={"head_state_dict": head.state_dict()})
    loop.clear_resume(out)
    return meta
