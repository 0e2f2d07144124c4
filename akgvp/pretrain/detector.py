"""``akgvp pretrain detector`` and ``RunConfig.detector: learned``: the navigators' detector.

Where the papers ran Faster R-CNN / DETR, the learned detector is a small CNN with a multi-label
head, separate from the encoders under test: torchvision's ``ResNet`` with ``Bottleneck`` blocks
``[1, 1, 1, 1]`` and width 16 (the tiny encoders' classes, its own weights) at the corpus frame
size, two heads of 22 logits: "category visible" in the contract's sense (within 1.5 m, what
success and the Done gate mean; the reported confidence) and "category in view at any distance"
(an auxiliary target). Not torchvision's detection models: a Faster R-CNN at 64-224 px costs
seconds per batch on 2 CPU cores and no navigator here reads a box (boxes stay in the corpus).

Per category the operating threshold maximises F1 on the corpus's held-out scenes (never the
navigation scenes). ``Obs.visible`` = confidence >= threshold; the confidences of every state of
a world are computed once and cached (``<data>/<world>/<profile>/detections/<det-tag>/``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import Tensor, nn

from ..constants import CATEGORIES
from ..errors import InputError

MEAN = (0.485, 0.456, 0.406)
STD = (0.229, 0.224, 0.225)
ARCH = "torchvision ResNet(Bottleneck, [1, 1, 1, 1], width_per_group=16), heads: near (22) + in_view (22)"
C = len(CATEGORIES)


class DetectorNet(nn.Module):
    """uint8 frames ``(B, H, W, 3)`` -> logits ``(B, 44)``: near-visibility (22) then in-view (22)."""

    def __init__(self, input_size: int):
        super().__init__()
        from torchvision.models.resnet import Bottleneck, ResNet

        from ..encoders.base import ImageTrunk, seeded_init

        with seeded_init():
            self.net = ResNet(Bottleneck, [1, 1, 1, 1], width_per_group=16, num_classes=2 * C)
        self.net.to(memory_format=torch.channels_last)  # ~1.4x faster convolutions on the CPU (oneDNN)
        self.prep = ImageTrunk(nn.Identity(), input_size, MEAN, STD)
        self.input_size = int(input_size)

    def forward(self, frames: Tensor, flip: Tensor | None = None) -> Tensor:
        x = self.prep.preprocess(frames)
        if flip is not None and bool(flip.any()):
            x[flip] = x[flip].flip(-1)
        return self.net(x.contiguous(memory_format=torch.channels_last))

    @torch.inference_mode()
    def confidences(self, frames: np.ndarray, batch: int = 256) -> np.ndarray:
        """``(N, 22)`` float32 in [0, 1]: sigmoid of the near-visibility head."""
        self.eval()
        out = [torch.sigmoid(self(torch.from_numpy(np.array(frames[i:i + batch])))[:, :C]).numpy()
               for i in range(0, len(frames), batch)]
        return np.concatenate(out) if out else np.zeros((0, C), np.float32)


def f1_thresholds(conf: np.ndarray, labels: np.ndarray, default: float = 0.5) -> np.ndarray:
    """``(22,)`` per-category threshold maximising F1 of ``conf >= t`` (``default`` without positives)."""
    grid = np.linspace(0.05, 0.95, 19)
    out = np.full(conf.shape[1], default, np.float32)
    for k in range(conf.shape[1]):
        y = labels[:, k].astype(bool)
        if y.sum() == 0:
            continue
        pred = conf[:, k][:, None] >= grid[None]
        tp = (pred & y[:, None]).sum(0)
        f1 = 2 * tp / np.maximum(pred.sum(0) + y.sum(), 1)
        out[k] = grid[int(f1.argmax())]
    return out


def train_detector(corpus, out, scale: str, cfg, progress: bool = True) -> dict:
    """Train on ``corpus``; thresholds from its held-out scenes; write ``out`` (weights + stamp)."""
    from . import loop
    from .checkpoint import save_weights

    model = DetectorNet(int(corpus.manifest["size"]))
    train_idx, val_idx = corpus.split()
    target = torch.from_numpy(np.concatenate([corpus.near, corpus.in_view], 1).astype(np.float32))
    bce = nn.BCEWithLogitsLoss()

    def batch_loss(idx: np.ndarray, flip: np.ndarray | None) -> Tensor:
        frames = torch.from_numpy(np.ascontiguousarray(corpus.frames[idx]))
        return bce(model(frames, None if flip is None else torch.from_numpy(flip)), target[idx])

    def eval_loss() -> float:
        return loop.held_out_loss(batch_loss, model, train_idx, val_idx, cfg)

    before = eval_loss()
    step_loss = loop.flipped_batch_loss(batch_loss, train_idx, cfg, stream=2)
    res = loop.run(out, model, cfg, step_loss, desc=f"pretrain detector ({corpus.name})", progress=progress)
    after = eval_loss()
    pool = val_idx if len(val_idx) else train_idx
    thresholds = f1_thresholds(model.confidences(corpus.frames[pool]), corpus.near[pool])
    meta = {"kind": "detector", "arch": ARCH, "input_size": model.input_size, "corpus": corpus.name,
            "steps": cfg.steps, "batch": cfg.batch, "lr": cfg.lr, "seed": cfg.seed, "loss": "BCEWithLogits (near + in_view)",
            "thresholds": [float(t) for t in thresholds], "threshold_rule": "max F1 on the corpus's held-out scenes",
            "eval_loss_before": before, "eval_loss_after": after, "seconds": res.seconds, "resumed_at": res.resumed_at,
            "train_loss_first": res.losses[0] if res.losses else None, "train_loss_last": res.losses[-1] if res.losses else None}
    meta["stamp"] = save_weights(out, model.state_dict(), meta)
    loop.clear_resume(out)
    return meta


def default_detector_weights(base: str | Path) -> Path:
    """``<data>/<world>/<profile>/pretrained/detector.pt`` (``akgvp pretrain detector``'s default)."""
    return Path(base) / "pretrained" / "detector.pt"


class LearnedDetector:
    """A trained detector file: ``confidences(scene) (N, 22)`` (cached per world) and, as a
    :data:`akgvp.graph.observe.Detector`, ``detector(scene) -> (N, 22) bool`` at its thresholds."""

    def __init__(self, weights: str | Path, cache_root: str | Path | None = None):
        from ..encoders.base import file_sha256
        from .checkpoint import load_weights

        self.path = Path(weights).expanduser()
        state, meta = load_weights(self.path)
        if meta.get("kind") != "detector" or len(meta.get("thresholds", [])) != C:
            raise InputError(self.path, "akgvp_pretrain", "a detector file written by `akgvp pretrain detector`", meta.get("kind"))
        self.meta = meta
        self.sha = file_sha256(self.path)
        self.thresholds = np.asarray(meta["thresholds"], np.float32)
        self.input_size = int(meta["input_size"])
        self._state, self._net = state, None
        self.cache_root = None if cache_root is None else Path(cache_root) / self.tag

    @property
    def net(self) -> DetectorNet:
        """The network, built on first use: a run whose confidences are all cached never needs it
        (building it imports torchvision's ResNet, a noticeable part of a training process's start)."""
        if self._net is None:
            net = DetectorNet(self.input_size)
            try:
                net.load_state_dict(self._state)
            except RuntimeError as e:
                raise InputError(self.path, "state_dict", "the detector's weights", str(e)[:200]) from None
            self._net, self._state = net.eval(), None
        return self._net

    @property
    def tag(self) -> str:
        """``det-<sha256[:12]>``: names the detections cache of this very file."""
        return f"det-{self.sha[:12]}"

    @property
    def stamp(self) -> str:
        return f"learned detector {self.meta['corpus']}, {self.meta['steps']} steps, sha {self.sha[:12]}"

    def confidences(self, scene) -> np.ndarray:
        """``(N, 22)`` float32 confidences of every state of ``scene`` (computed once, cached)."""
        from ..io import atomic_write_bytes

        key = f"{scene.name}-{scene.digest[:12]}" if scene.digest else scene.name
        file = None if self.cache_root is None else self.cache_root / f"{key}.npy"
        if file is not None and file.is_file():
            try:
                conf = np.load(file, allow_pickle=False)
                if conf.shape == (scene.n_states, C):
                    return conf.astype(np.float32)
            except (OSError, ValueError):
                pass
        conf = self.net.confidences(np.asarray(scene.frames))
        if file is not None:
            import io

            buf = io.BytesIO()
            np.save(buf, conf.astype(np.float16))
            atomic_write_bytes(file, buf.getvalue())
        return conf.astype(np.float16).astype(np.float32)

    def __call__(self, scene) -> np.ndarray:
        return self.confidences(scene) >= self.thresholds[None]
