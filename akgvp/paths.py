"""Where each stage writes. One root (``--data-root``, else ``$AKGVP_DATA``, else ``./data``).

Layout: ``<root>/<world>/<profile>/{scenes,features,graphs,episodes}/...``; runs under ``runs/``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path


def data_root(explicit: str | Path | None = None) -> Path:
    """The data root: ``explicit`` if given, else ``$AKGVP_DATA``, else ``./data``; a file there
    is an :class:`~akgvp.errors.InputError` (a folder is read and written under it)."""
    from .io import expect_path

    root = Path(explicit or os.environ.get("AKGVP_DATA") or "data")
    return expect_path(root, "--data-root" if explicit else "$AKGVP_DATA" if os.environ.get("AKGVP_DATA") else "data root",
                       "out-dir", "a data root folder")


@dataclass(frozen=True)
class WorldPaths:
    """Folders of one world (``synthetic`` / ``thor`` / ``savn``) at one profile."""

    root: Path
    world: str
    profile: str

    @property
    def base(self) -> Path:
        return self.root / self.world / self.profile

    @property
    def scenes(self) -> Path:
        return self.base / "scenes"

    def scene(self, name: str) -> Path:
        return self.scenes / name

    def features(self, encoder_tag: str) -> Path:
        """Feature store of one encoder, e.g. ``features/clip-rn50@random-init``."""
        return self.base / "features" / encoder_tag

    def graphs(self, encoder_tag: str) -> Path:
        return self.base / "graphs" / encoder_tag

    @property
    def pretrained(self) -> Path:
        """In-world pre-trained weights (``akgvp pretrain``): ``clip-rn50-tiny.pt``, ``detector.pt``, ..."""
        return self.base / "pretrained"

    @property
    def episodes(self) -> Path:
        return self.base / "episodes"


def world_paths(world: str = "synthetic", profile: str = "demo", root: str | Path | None = None) -> WorldPaths:
    return WorldPaths(data_root(root), world, profile)
