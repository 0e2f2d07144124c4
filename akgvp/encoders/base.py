"""The aligned-encoder interface (paper III-A) and what every encoder shares.

An :class:`Encoder` turns RGB frames into the spatial image feature f_img ``(B, C, h, w)``
(``(B, 2048, 7, 7)`` for RN50 at 224x224) and goal-category names into object features f_obj
``(n, D)``. Its :attr:`Encoder.trunk` is a plain ``nn.Module`` from uint8 frames to f_img whose
preprocessing is written in torch ops, so the same module serves the frozen feature store and the
unfrozen ablation (Table III, "frozen: no") where gradients flow through it.
"""

from __future__ import annotations

import abc
import contextlib
from collections.abc import Iterator
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ..errors import InputError
from ..io import expect_path, file_sha256

RANDOM_INIT = "random-init"
#: The in-world pre-trained weights of the world and profile at hand (``akgvp pretrain clip|imagenet``
#: writes them to :func:`pretrained_file`); their store / graph folders are ``<encoder>@inworld``,
#: a name that does not change when the file is retrained (the manifests record its stamp and sha).
INWORLD = "inworld"
#: Seed of random initialisation: "random-init" always means these same weights.
INIT_SEED = 0
SCALES = ("full", "tiny")
#: Input side of each scale: RN50 at CLIP's 224; the tiny nets at the tiny profile's native 64.
INPUT_SIZE = {"full": 224, "tiny": 64}


@dataclass(frozen=True)
class WeightsSource:
    """Where an encoder's weights come from.

    ``kind``: "random-init" | "tag" | "file"; ``stamp``: what every artifact records
    (``random-init``, the tag, ``inworld:<corpus>:s<steps>:<sha12>`` or ``file:<sha12>``);
    ``location``: the tag or the file to load; ``folder``: the stamp that names store and graph
    folders (``inworld`` for the alias, else ``stamp``).
    """

    kind: str
    stamp: str
    location: str
    folder: str


def pretrained_file(pretrained_dir: str | Path, name: str, scale: str) -> Path:
    """``<pretrained_dir>/clip-rn50-tiny.pt``: the file ``akgvp pretrain`` writes for encoder ``name``."""
    suffix = "" if scale == "full" else f"-{scale}"
    return Path(pretrained_dir) / f"{name}{suffix}.pt"


def resolve_weights(weights: str, tags: tuple[str, ...], how_to: str, inworld_file: Path | None = None) -> WeightsSource:
    """Classify ``weights``: ``"random-init"``, a known tag, ``"inworld"`` (the file
    ``inworld_file``, which must carry the stamp sidecar ``akgvp pretrain`` writes) or a file
    (stamped ``inworld:...`` from its sidecar, else ``file:<sha12>``). Anything else is an
    :class:`InputError` that says ``how_to``.
    """
    if weights == RANDOM_INIT:
        return WeightsSource("random-init", RANDOM_INIT, RANDOM_INIT, RANDOM_INIT)
    if weights in tags:
        return WeightsSource("tag", weights, weights, weights)
    if weights == INWORLD:
        return _inworld_source(inworld_file)
    path = Path(weights).expanduser()
    if path.is_file():
        sha = file_sha256(path)
        stamp = _inworld_stamp(path, sha) or f"file:{sha[:12]}"
        return WeightsSource("file", stamp, str(path), stamp)
    raise InputError(path, "weights", f"'{RANDOM_INIT}', '{INWORLD}', one of {list(tags)} or an existing weights file ({how_to})", "missing")


def _inworld_source(file: Path | None) -> WeightsSource:
    if file is None:
        raise InputError(None, "weights", f"'{INWORLD}' only where the world's data folder is known (features, graph, run)", INWORLD)
    how = "run `akgvp pretrain clip|imagenet` for this world and profile (dvc stage pretrain@clip|imagenet)"
    expect_path(file, "weights", "file", f"the in-world pre-trained weights ({how})")
    stamp = _inworld_stamp(file, file_sha256(file))
    if stamp is None:
        raise InputError(Path(str(file) + ".stamp.json"), "sha256", f"the stamp sidecar of {file.name} naming its sha256 ({how})",
                         "missing or another file's")
    return WeightsSource("file", stamp, str(file), INWORLD)


def load_error(e: Exception) -> str:
    """A weights-loading exception in one line, without torch's advice to set weights_only=False
    (foreign files are never unpickled here): a file holding pickled code says so
    (:func:`akgvp.io.torch_load_problem`)."""
    from ..io import REFUSED_PICKLE

    text = f"{type(e).__name__}: {e}"
    if "Weights only load failed" in text:
        return REFUSED_PICKLE
    return text.strip().splitlines()[0][:300]


def _inworld_stamp(path: Path, sha: str) -> str | None:
    """The stamp of an in-world pre-trained file (``akgvp pretrain``: ``inworld:<corpus>:s<steps>:<sha12>``)
    from its sidecar ``<file>.stamp.json``, if the sidecar names this very file's sha256."""
    import json

    side = Path(str(path) + ".stamp.json")
    try:
        meta = json.loads(side.read_text())
    except (OSError, ValueError):
        return None
    stamp = meta.get("stamp") if isinstance(meta, dict) and meta.get("sha256") == sha else None
    return stamp if isinstance(stamp, str) and stamp.startswith("inworld:") else None


class FrozenBatchNormMixin(nn.Module):
    """``train()`` leaves every BatchNorm in eval mode: fine-tuning keeps the pretrained statistics
    (batches of 16 correlated frames would corrupt them)."""

    def train(self, mode: bool = True):
        super().train(mode)
        for m in self.modules():
            if isinstance(m, nn.modules.batchnorm._BatchNorm):
                m.eval()
        return self


class ImageTrunk(FrozenBatchNormMixin):
    """uint8 frames ``(B, H, W, 3)`` -> f_img ``(B, C, h, w)``: torch preprocessing + conv body.

    Preprocessing (differentiable, no PIL): scale to [0, 1], resize the shorter side to
    ``input_size`` (bicubic, antialiased, clamped like PIL; skipped when frames already have that
    size, as the demo's 224x224 frames do), centre crop, normalise with ``mean``/``std``.
    """

    def __init__(self, body: nn.Module, input_size: int, mean: tuple[float, ...], std: tuple[float, ...]):
        super().__init__()
        self.body = body
        self.input_size = int(input_size)
        self.register_buffer("mean", torch.tensor(mean, dtype=torch.float32).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(std, dtype=torch.float32).view(1, 3, 1, 1), persistent=False)

    def preprocess(self, frames: Tensor) -> Tensor:
        """uint8 ``(B, H, W, 3)`` -> normalised float32 ``(B, 3, S, S)``, S = ``input_size``."""
        if frames.dim() != 4 or frames.shape[-1] != 3:
            raise InputError(None, "frames", "a (B, H, W, 3) RGB batch", tuple(frames.shape))
        x = frames.permute(0, 3, 1, 2).float() / 255.0
        s = self.input_size
        h, w = x.shape[-2:]
        if (h, w) != (s, s):
            scale = s / min(h, w)
            size = (max(s, round(h * scale)), max(s, round(w * scale)))
            x = F.interpolate(x, size=size, mode="bicubic", antialias=True, align_corners=False).clamp(0, 1)
            top, left = (size[0] - s) // 2, (size[1] - s) // 2
            x = x[:, :, top : top + s, left : left + s]
        return (x - self.mean) / self.std

    def forward(self, frames: Tensor) -> Tensor:
        """uint8 ``(B, H, W, 3)`` -> ``(B, C, h, w)`` float (``(B, 2048, 7, 7)`` for RN50)."""
        x = self.preprocess(frames)
        if next(self.body.parameters()).is_contiguous(memory_format=torch.channels_last):
            x = x.contiguous(memory_format=torch.channels_last)
        return self.body(x)


def format_tag(name: str, scale: str, stamp: str) -> str:
    """The one spelling of a store/graph folder name: ``clip-rn50@random-init``,
    ``clip-rn50-tiny@random-init``, ``imagenet-rn50@file-3f2a9c0d1e4b``."""
    suffix = "" if scale == "full" else f"-{scale}"
    return f"{name}{suffix}@{stamp.replace(':', '-')}"


class Encoder(abc.ABC):
    """An aligned encoder: f_img from frames, f_obj from category names (paper III-A)."""

    #: Registry name used in specs (``clip-rn50``, ``imagenet-rn50``).
    name: ClassVar[str] = ""
    #: Weight tags of the full scale besides a file path and ``random-init`` (tiny has none).
    tags: ClassVar[tuple[str, ...]] = ()

    def __init__(self, trunk: ImageTrunk, scale: str, source: WeightsSource, object_dim: int):
        self.trunk = trunk.eval()
        for p in self.trunk.parameters():
            p.requires_grad_(False)
        self.scale = scale
        self.weights_stamp = source.stamp
        self.weights_folder = source.folder
        self.object_dim = object_dim
        self._image_shape: tuple[int, int, int] | None = None

    @property
    def tag(self) -> str:
        """Store folder name, e.g. ``clip-rn50@random-init``, ``clip-rn50-tiny@inworld``, ``clip-rn50@file-3f2a9c0d1e4b``."""
        return format_tag(self.name, self.scale, self.weights_folder)

    @property
    def is_random_init(self) -> bool:
        return self.weights_stamp == RANDOM_INIT

    @property
    def image_shape(self) -> tuple[int, int, int]:
        """``(C, h, w)`` of f_img: (2048, 7, 7) full; (512, 2, 2) tiny CLIP; (2048, 2, 2) tiny ImageNet."""
        if self._image_shape is None:
            s = self.trunk.input_size
            self._image_shape = tuple(self.encode_images(np.zeros((1, s, s, 3), np.uint8)).shape[1:])
        return self._image_shape

    def unfreeze(self) -> ImageTrunk:
        """Make the trunk trainable (BatchNorm statistics stay frozen) and return it."""
        for p in self.trunk.parameters():
            p.requires_grad_(True)
        return self.trunk.train()

    def set_channels_last(self, enabled: bool) -> None:
        fmt = torch.channels_last if enabled else torch.contiguous_format
        self.trunk.body.to(memory_format=fmt)

    @torch.inference_mode()
    def encode_images(self, frames: np.ndarray | Tensor, dtype: str = "fp32") -> Tensor:
        """uint8 frames ``(B, H, W, 3)`` -> float32 f_img ``(B, C, h, w)``, frozen (no grad).

        ``dtype="bf16"`` runs the trunk under CPU bf16 autocast (measure before using it: on CPUs
        without native bf16 it is several times slower than fp32).
        """
        if not isinstance(frames, Tensor):
            a = np.asarray(frames)
            frames = torch.from_numpy(a if a.flags.writeable else a.copy())  # memory maps are read-only
        x = frames
        if x.dtype != torch.uint8:
            raise InputError(None, "frames", "uint8 RGB frames", str(x.dtype))
        device = self.trunk.mean.device
        ctx = torch.autocast(device.type, dtype=torch.bfloat16) if dtype == "bf16" else nullcontext()
        with ctx:
            return self.trunk(x.to(device)).float()

    @abc.abstractmethod
    def encode_categories(self, names: list[str] | tuple[str, ...]) -> Tensor:
        """Object features f_obj ``(n, D)`` float32 of goal categories (CamelCase names)."""

    def description(self) -> dict:
        """What the manifest records about the encoder and its preprocessing."""
        return {
            "encoder": self.name,
            "scale": self.scale,
            "tag": self.tag,
            "weights_stamp": self.weights_stamp,
            "init_seed": INIT_SEED if self.is_random_init else None,
            "object_dim": self.object_dim,
            "preprocessing": {
                "input_size": self.trunk.input_size,
                "resize": "shorter side, bicubic antialias, centre crop (skipped at native size)",
                "mean": [round(float(v), 8) for v in self.trunk.mean.flatten()],
                "std": [round(float(v), 8) for v in self.trunk.std.flatten()],
            },
        }


@contextlib.contextmanager
def seeded_init() -> Iterator[None]:
    """Context: torch's RNG forked and seeded from :data:`INIT_SEED`, so random-init is reproducible."""
    from ..seeding import rng

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(rng(INIT_SEED, "encoder-init").integers(2**31)))
        yield
