"""``akgvp pretrain detector`` and ``RunConfig.detector: learned``: the navigators' detector.

Where the papers ran Faster R-CNN / DETR, the learned detector is a small CNN with a multi-label
output, separate from the encoders under test: torchvision's ``ResNet`` with ``Bottleneck`` blocks
``[1, 1, 1, 1]`` and width 16 (the tiny encoders' classes, its own weights), two outputs of 22
logits: "category visible" in the contract's sense (within 1.5 m, what success and the Done gate
mean; the reported confidence) and "category in view at any distance" (an auxiliary target). Not
torchvision's detection models: a Faster R-CNN at 64-224 px costs seconds per batch on 2 CPU cores
and no navigator here reads a box (boxes stay in the corpus).

What the network looks like is a :class:`DetectorSpec`, stored in the weights file:

* ``head: fpn`` (the demo's): torchvision's ``FeaturePyramidNetwork`` over the trunk's stages, a
  1x1 classifier on every cell of every level and the maximum over cells and levels, so a small
  object needs one cell that sees it instead of a share of the global average; ``head: pool`` is
  torchvision's ResNet head (global average pool + fc).
* ``stem: patch`` (an 8x8 stride-4 convolution) lets a frame of twice the side cost what the
  ResNet stem's 7x7 stride-2 costs at half of it.
* ``input_size``: the side of the frames it reads, rendered at that side (the synthetic renderer
  is deterministic, :func:`~.corpus.detector_frames`), independent of the encoders' input.
* ``sampling: repeat-factor`` draws the frames of rare categories more often (LVIS);
  ``init: imagenet`` starts the stem and stages from the in-world ImageNet encoder (the same
  ResNet at the tiny scale, trained on the same corpus), as the papers' detectors start from
  ImageNet.

Per category the operating threshold maximises the F-measure (``threshold_beta``: 1 = F1) on the
corpus's held-out scenes (never the navigation scenes). ``Obs.visible`` = confidence >= threshold;
the confidences of every state of a world are computed once and cached (``<data>/<world>/<profile>/detections/<det-tag>/``, the
``detections`` stage: :mod:`.detections`).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field
from torch import Tensor, nn

from ..constants import CATEGORIES, VIEWS_PER_POSITION
from ..errors import InputError

MEAN = (0.485, 0.456, 0.406)
STD = (0.229, 0.224, 0.225)
TRUNK = "torchvision ResNet(Bottleneck, [1, 1, 1, 1], width_per_group=16)"
C = len(CATEGORIES)
#: Output channels of the trunk's stages ``layer1..layer4`` (Bottleneck expansion 4 of 64..512).
STAGE_CHANNELS = {1: 256, 2: 512, 3: 1024, 4: 2048}
#: Bias of the per-cell classifier at initialisation: sigmoid(-4) ~ 0.02, so the maximum over a
#: few hundred cells starts below 0.5 instead of saturating at the first step.
CELL_PRIOR_BIAS = -4.0


class DetectorSpec(BaseModel):
    """The detector's network, loss and frame sampling (stored in its weights file)."""

    model_config = ConfigDict(extra="forbid")

    input_size: int = Field(64, ge=32, le=448, description="Side in px of the frames the detector reads.")
    init: Literal["random", "imagenet"] = Field("random", description="random: seeded initialisation; imagenet: the trunk starts from the in-world ImageNet encoder's weights (the same ResNet class at the tiny scale), as the papers' detectors start from ImageNet.")
    frames: Literal["rendered", "stored"] = Field("rendered", description="rendered: at input_size, from a synthetic scene's geometry (scene_frames); stored: the scene's stored frames, resized (detector files written before the detector had a side of its own).")
    stem: Literal["resnet", "patch"] = Field("resnet", description="resnet: torchvision's 7x7 stride-2 conv + max-pool; patch: an 8x8 stride-4 conv + max-pool.")
    head: Literal["pool", "fpn"] = Field("pool", description="pool: global average pool + fc; fpn: torchvision FeaturePyramidNetwork, 1x1 classifier per cell, max over cells and levels.")
    levels: tuple[int, ...] = Field((2, 3, 4), description="Trunk stages (1-4) the FPN reads (head fpn only).")
    fpn_channels: int = Field(64, ge=8, le=512, description="Channels of every FPN level (head fpn only).")
    loss: Literal["bce", "focal"] = Field("bce", description="bce: BCEWithLogits; focal: torchvision's sigmoid_focal_loss (alpha 0.25, gamma 2).")
    sampling: Literal["uniform", "repeat-factor"] = Field("uniform", description="uniform frames, or LVIS repeat-factor sampling on the near labels (rare categories drawn more often).")
    repeat_threshold: float = Field(0.1, gt=0, le=1, description="t of repeat-factor sampling: categories near in fewer than t of the frames are oversampled by sqrt(t / f).")
    threshold_beta: float = Field(1.0, gt=0, le=4, description="beta of the F-measure each category's operating threshold maximises on the corpus's held-out scenes: 1 = F1; < 1 weighs precision more (a false report ends a navigation episode by a blind Done; a missed one only delays it).")

    def describe(self) -> str:
        head = "global pool + fc" if self.head == "pool" else f"FPN({self.fpn_channels}) over layer{list(self.levels)}, max over cells"
        return (f"{TRUNK}, {self.stem} stem, {head}, {self.input_size} px, {self.init} init, {self.loss} loss, {self.sampling} sampling; "
                "outputs near (22) + in_view (22)")


class DetectorNet(nn.Module):
    """uint8 frames ``(B, H, W, 3)`` -> logits ``(B, 44)``: near-visibility (22) then in-view (22)."""

    def __init__(self, spec: DetectorSpec | int):
        super().__init__()
        from torchvision.models.resnet import Bottleneck, ResNet

        from ..encoders.base import ImageTrunk, seeded_init

        spec = DetectorSpec(input_size=spec) if isinstance(spec, int) else spec
        with seeded_init():
            trunk = ResNet(Bottleneck, [1, 1, 1, 1], width_per_group=16, num_classes=2 * C)
            if spec.stem == "patch":
                trunk.conv1 = nn.Conv2d(3, 64, kernel_size=8, stride=4, padding=2, bias=False)
            if spec.head == "pool":
                self.net = trunk
            else:
                from torchvision.models._utils import IntermediateLayerGetter
                from torchvision.ops import FeaturePyramidNetwork

                self.body = IntermediateLayerGetter(trunk, {f"layer{i}": str(i) for i in spec.levels})
                self.fpn = FeaturePyramidNetwork([STAGE_CHANNELS[i] for i in spec.levels], spec.fpn_channels)
                self.cls = nn.Conv2d(spec.fpn_channels, 2 * C, 1)
                nn.init.constant_(self.cls.bias, CELL_PRIOR_BIAS)
        self.to(memory_format=torch.channels_last)  # ~1.4x faster convolutions on the CPU (oneDNN)
        self.prep = ImageTrunk(nn.Identity(), spec.input_size, MEAN, STD)
        self.spec = spec
        self.input_size = spec.input_size

    def logits(self, x: Tensor) -> Tensor:
        """Normalised ``(B, 3, S, S)`` -> ``(B, 44)``."""
        if self.spec.head == "pool":
            return self.net(x)
        levels = self.fpn(self.body(x)).values()
        return torch.stack([self.cls(f).amax((2, 3)) for f in levels]).amax(0)

    def forward(self, frames: Tensor, flip: Tensor | None = None) -> Tensor:
        x = self.prep.preprocess(frames)
        if flip is not None and bool(flip.any()):
            x[flip] = x[flip].flip(-1)
        return self.logits(x.contiguous(memory_format=torch.channels_last))

    @torch.inference_mode()
    def confidences(self, frames: np.ndarray, batch: int = 256) -> np.ndarray:
        """``(N, 22)`` float32 in [0, 1]: sigmoid of the near-visibility output."""
        self.eval()
        out = [torch.sigmoid(self(torch.from_numpy(np.array(frames[i:i + batch])))[:, :C]).numpy()
               for i in range(0, len(frames), batch)]
        return np.concatenate(out) if out else np.zeros((0, C), np.float32)


def fold_batchnorm(net: nn.Module) -> nn.Module:
    """``net`` (in eval mode) with each BatchNorm folded into the convolution before it, in place:
    ``conv_k`` / ``bn_k`` pairs of one module (torchvision's ResNet stem and bottlenecks) and a
    Conv2d followed by a BatchNorm2d in a Sequential (their downsample). For inference only: the
    folded conv computes ``W * s x + (b - mean) * s + beta``, the same map to float rounding, and
    saves the BatchNorm pass (a quarter of the detector's inference time at 64 px)."""
    from torch.nn.utils.fusion import fuse_conv_bn_eval

    def fold(owner: nn.Module, conv_name: str, bn_name: str) -> None:
        conv, bn = getattr(owner, conv_name), getattr(owner, bn_name)
        if isinstance(conv, nn.Conv2d) and isinstance(bn, nn.BatchNorm2d):
            setattr(owner, conv_name, fuse_conv_bn_eval(conv, bn))
            setattr(owner, bn_name, nn.Identity())

    for m in list(net.modules()):
        if isinstance(m, nn.Sequential):
            names = list(m._modules)
            for a, b in zip(names, names[1:], strict=False):
                fold(m, a, b)
        for name in list(m._modules):
            if name.startswith("bn") and f"conv{name[2:]}" in m._modules:
                fold(m, f"conv{name[2:]}", name)
    return net


def fbeta_thresholds(conf: np.ndarray, labels: np.ndarray, beta: float = 1.0, default: float = 0.5) -> np.ndarray:
    """``(22,)`` per-category threshold t on the grid 0.05, 0.10, ..., 0.95 maximising
    ``F_beta = (1 + beta^2) P R / (beta^2 P + R)`` of ``conf (N, 22) >= t`` against ``labels (N, 22)``
    (the lowest such t on ties; ``default`` for a category without positives)."""
    grid = np.linspace(0.05, 0.95, 19)
    out = np.full(conf.shape[1], default, np.float32)
    b2 = beta * beta
    for k in range(conf.shape[1]):
        y = labels[:, k].astype(bool)
        if y.sum() == 0:
            continue
        pred = conf[:, k][:, None] >= grid[None]
        tp = (pred & y[:, None]).sum(0)
        f = (1 + b2) * tp / np.maximum(b2 * y.sum() + pred.sum(0), 1)  # = (1+b2) P R / (b2 P + R)
        out[k] = grid[int(f.argmax())]
    return out


def repeat_factors(labels: np.ndarray, threshold: float) -> np.ndarray:
    """``(N,)`` LVIS repeat factor of each frame of ``labels (N, 22)``: the largest
    ``max(1, sqrt(threshold / f_c))`` over its positive categories (1 without any), f_c the share
    of frames where category c is positive."""
    freq = labels.mean(0)
    r_cat = np.maximum(1.0, np.sqrt(threshold / np.maximum(freq, 1e-12)))
    return np.where(labels, r_cat[None], 1.0).max(1)


def make_loss(spec: DetectorSpec):
    """``loss(logits, target) -> scalar`` of the spec."""
    if spec.loss == "focal":
        from torchvision.ops import sigmoid_focal_loss

        return lambda logits, target: sigmoid_focal_loss(logits, target, alpha=0.25, gamma=2.0, reduction="mean")
    return nn.BCEWithLogitsLoss()


def load_trunk(model: DetectorNet, weights: str | Path) -> str:
    """Start ``model``'s trunk (its stem and stages) from an ImageNet encoder file (``akgvp pretrain
    imagenet`` at the tiny scale: the same ResNet); the file's sha256."""
    from ..encoders.base import file_sha256
    from .checkpoint import load_weights

    state, _meta = load_weights(weights)
    trunk = model.net if model.spec.head == "pool" else model.body
    own = trunk.state_dict()
    picked = {k: v for k, v in state.items() if k in own and not k.startswith("fc.")}
    if len(picked) < len([k for k in own if not k.startswith("fc.")]) or any(own[k].shape != v.shape for k, v in picked.items()):
        raise InputError(weights, "state_dict", "the tiny ImageNet encoder's ResNet (the detector's trunk)", f"{len(picked)} matching tensors")
    trunk.load_state_dict(picked, strict=False)
    return file_sha256(Path(weights))


def fit_detector(corpus, spec: DetectorSpec, cfg, out, desc: str, progress: bool = True,
                 train_idx: np.ndarray | None = None, init_weights: str | Path | None = None) -> tuple[DetectorNet, dict]:
    """Train a :class:`DetectorNet` of ``spec`` on the corpus's training scenes (or the frames
    ``train_idx`` among them), its trunk from ``init_weights`` when ``spec.init`` is imagenet;
    ``(net, info)`` with its F-beta thresholds (``spec.threshold_beta``) on the held-out scenes and
    the loop's losses and seconds."""
    from . import loop

    if int(corpus.manifest["size"]) != spec.input_size:
        raise InputError(corpus.path / "manifest.json", "size", f"a corpus of {spec.input_size}-px frames (the detector's input)",
                         corpus.manifest["size"])
    model = DetectorNet(spec)
    init_sha = None
    if spec.init == "imagenet":
        if init_weights is None:
            raise InputError(None, "init", "the in-world ImageNet encoder file to start the trunk from", None)
        init_sha = load_trunk(model, init_weights)
    all_train, val_idx = corpus.split()
    train_idx = all_train if train_idx is None else np.intersect1d(train_idx, all_train)
    target = torch.from_numpy(np.concatenate([corpus.near, corpus.in_view], 1).astype(np.float32))
    loss_fn = make_loss(spec)

    def batch_loss(idx: np.ndarray, flip: np.ndarray | None) -> Tensor:
        frames = torch.from_numpy(np.ascontiguousarray(corpus.frames[idx]))
        return loss_fn(model(frames, None if flip is None else torch.from_numpy(flip)), target[idx])

    weights = repeat_factors(corpus.near[train_idx], spec.repeat_threshold) if spec.sampling == "repeat-factor" else None
    before = loop.held_out_loss(batch_loss, model, train_idx, val_idx, cfg)
    step_loss = loop.flipped_batch_loss(batch_loss, train_idx, cfg, stream=2, weights=weights)
    res = loop.run(out, model, cfg, step_loss, desc=desc, progress=progress)
    after = loop.held_out_loss(batch_loss, model, train_idx, val_idx, cfg)
    pool = val_idx if len(val_idx) else train_idx
    thresholds = fbeta_thresholds(model.confidences(corpus.frames[pool]), corpus.near[pool], spec.threshold_beta)
    return model, {"thresholds": thresholds, "init_sha256": init_sha, "eval_loss_before": before, "eval_loss_after": after, "result": res}


def train_detector(corpus, out, scale: str, cfg, spec: DetectorSpec | None = None, progress: bool = True,
                   init_weights: str | Path | None = None) -> dict:
    """Train on ``corpus`` (the trunk from ``init_weights`` when ``spec.init`` is imagenet);
    thresholds from its held-out scenes; write ``out`` (weights + stamp)."""
    from . import loop
    from .checkpoint import save_weights

    spec = spec or DetectorSpec(input_size=int(corpus.manifest["size"]))
    model, info = fit_detector(corpus, spec, cfg, out, f"pretrain detector ({corpus.name})", progress, init_weights=init_weights)
    res = info["result"]
    meta = {"kind": "detector", "arch": spec.describe(), "spec": spec.model_dump(mode="json"), "input_size": model.input_size,
            "corpus": corpus.name, "init_sha256": info["init_sha256"], "steps": cfg.steps, "batch": cfg.batch, "lr": cfg.lr, "seed": cfg.seed,
            "loss": f"{spec.loss} (near + in_view)", "thresholds": [float(t) for t in info["thresholds"]],
            "threshold_rule": f"max F{spec.threshold_beta:g} on the corpus's held-out scenes",
            "eval_loss_before": info["eval_loss_before"], "eval_loss_after": info["eval_loss_after"], "seconds": res.seconds,
            "resumed_at": res.resumed_at, "threads": res.threads, "train_loss_first": res.losses[0] if res.losses else None,
            "train_loss_last": res.losses[-1] if res.losses else None}
    meta["stamp"] = save_weights(out, model.state_dict(), meta)
    loop.clear_resume(out)
    return meta


def default_detector_weights(base: str | Path) -> Path:
    """``<data>/<world>/<profile>/pretrained/detector.pt`` (``akgvp pretrain detector``'s default)."""
    return Path(base) / "pretrained" / "detector.pt"


def scene_frames(scene, size: int, positions: int = 32, render: bool = True) -> Iterator[np.ndarray]:
    """The frames the detector reads from ``scene``, in state order, ``positions`` positions
    (x 16 views) at a time: rendered at ``size`` from the geometry a synthetic scene stores
    (:func:`~.corpus.detector_frames`, as the corpus's), unless its stored frames were rendered at
    that very side; the stored frames of any other world, or without ``render`` (the network
    resizes them)."""
    frames = scene.frames
    params = (scene.extra or {}).get("params") or {}
    geometry = (scene.extra or {}).get("geometry") if render else None
    native = frames.shape[1] == size and params.get("image_size", size) == size
    step = positions * VIEWS_PER_POSITION
    if geometry is None or native:
        for i in range(0, scene.n_states, step):
            yield np.asarray(frames[i:i + step])
        return
    from ..scenes.synthetic.geometry import Geometry
    from .corpus import detector_frames

    geom = Geometry.from_json(geometry)
    xz = np.asarray(scene.positions)
    for p in range(0, len(xz), positions):
        yield np.concatenate([detector_frames(geom, x, size) for x in xz[p:p + positions]])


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
        try:
            self.spec = DetectorSpec.model_validate(meta.get("spec") or {"input_size": int(meta["input_size"]), "frames": "stored"})
        except (ValueError, KeyError) as e:
            raise InputError(self.path, "akgvp_pretrain.spec", "a DetectorSpec", str(e)[:200]) from None
        self.meta = meta
        self.sha = file_sha256(self.path)
        self.thresholds = np.asarray(meta["thresholds"], np.float32)
        self.input_size = self.spec.input_size
        self._state, self._net = state, None
        self.cache_root = None if cache_root is None else Path(cache_root) / self.tag
        #: Seconds spent rendering frames and running the network (uncached scenes only).
        self.seconds = {"render": 0.0, "network": 0.0}

    @property
    def net(self) -> DetectorNet:
        """The network, built on first use: a run whose confidences are all cached never needs it
        (building it imports torchvision's ResNet, a noticeable part of a training process's start)."""
        if self._net is None:
            net = DetectorNet(self.spec)
            try:
                net.load_state_dict(self._state)
            except RuntimeError as e:
                raise InputError(self.path, "state_dict", "the detector's weights", str(e)[:200]) from None
            # it only infers: BatchNorm folded (1.5x the images/s at 64 px, one AMD EPYC thread), then
            # channels-last again, as DetectorNet is built (the folded weights are new tensors)
            self._net, self._state = fold_batchnorm(net.eval()).to(memory_format=torch.channels_last), None
        return self._net

    @property
    def tag(self) -> str:
        """``det-<sha256[:12]>``: names the detections cache of this very file."""
        return f"det-{self.sha[:12]}"

    @property
    def stamp(self) -> str:
        return f"learned detector {self.meta['corpus']}, {self.meta['steps']} steps, sha {self.sha[:12]}"

    def cache_file(self, scene) -> Path | None:
        """``<cache>/<scene>-<digest12>.npy`` of ``scene`` (None without a cache)."""
        key = f"{scene.name}-{scene.digest[:12]}" if scene.digest else scene.name
        return None if self.cache_root is None else self.cache_root / f"{key}.npy"

    def cached(self, scene) -> np.ndarray | None:
        """The cached ``(N, 22)`` float32 confidences of ``scene``, or None."""
        file = self.cache_file(scene)
        if file is not None and file.is_file():
            try:
                conf = np.load(file, allow_pickle=False)
                if conf.shape == (scene.n_states, C):
                    return conf.astype(np.float32)
            except (OSError, ValueError):
                pass
        return None

    def compute(self, scene) -> np.ndarray:
        """``(N, 22)`` float32 confidences of ``scene`` from its frames (:func:`scene_frames`), no cache."""
        import time

        out = []
        t = time.perf_counter()
        for frames in scene_frames(scene, self.input_size, render=self.spec.frames == "rendered"):
            t1 = time.perf_counter()
            out.append(self.net.confidences(frames))
            t2 = time.perf_counter()
            self.seconds["render"] += t1 - t
            self.seconds["network"] += t2 - t1
            t = t2
        return np.concatenate(out) if out else np.zeros((0, C), np.float32)

    def confidences(self, scene) -> np.ndarray:
        """``(N, 22)`` float32 confidences of every state of ``scene`` (computed once, cached)."""
        conf = self.cached(scene)
        if conf is not None:
            return conf
        conf = self.compute(scene).astype(np.float16)
        file = self.cache_file(scene)
        if file is not None:
            import io

            from ..io import atomic_write_bytes

            buf = io.BytesIO()
            np.save(buf, conf)
            atomic_write_bytes(file, buf.getvalue())
        return conf.astype(np.float32)

    def __call__(self, scene) -> np.ndarray:
        return self.confidences(scene) >= self.thresholds[None]
