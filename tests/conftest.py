"""Shared fixtures. Append only: several parts add their own."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")


@pytest.fixture(scope="session")
def tiny_world_root(tmp_path_factory):
    """Data root holding the tiny synthetic world (all 16 scenes), built once per session."""
    from akgvp.scenes.synthetic.build import build_world

    root = tmp_path_factory.mktemp("data")
    build_world("tiny", root, seed=0, progress=False)
    return root


@pytest.fixture(scope="session")
def tiny_data(tiny_world_root):
    """Episodes, CLIP features and graphs (M = 4: tiny rooms are small) of the tiny world, by the
    CLIs, built once per session (tests that change them work on a copy)."""
    from akgvp.cli import main

    root = str(tiny_world_root)
    assert main(["episodes", "build", "--profile", "tiny", "--data-root", root]) == 0
    assert main(["features", "build", "--profile", "tiny", "--data-root", root, "--encoder", "clip-rn50", "--weights", "random-init"]) == 0
    assert main(["graph", "build", "--profile", "tiny", "--data-root", root, "--encoder", "clip-rn50",
                 "--weights", "random-init", "--zones", "4", "--no-figures"]) == 0
    return root


@pytest.fixture(scope="session")
def tiny_pipeline_data(tiny_world_root, tmp_path_factory):
    """The tiny world as the pipeline's own defaults make it (``params.yaml``: encoders and the
    detector pre-trained in-world, the learned detector's graphs beside the oracle's), by the
    CLIs, for Table I's CLIP rows; returns ``(data root, params)``."""
    import shutil
    from pathlib import Path

    import yaml

    from akgvp.cli import main

    params = yaml.safe_load((Path(__file__).resolve().parents[1] / "params.yaml").read_text())
    root = tmp_path_factory.mktemp("pipeline-data")
    shutil.copytree(Path(tiny_world_root) / "synthetic" / "tiny" / "scenes", root / "synthetic" / "tiny" / "scenes")
    base = ["--profile", "tiny", "--data-root", str(root)]
    scale = ["--scale", params["encoder_scale"]]
    assert main(["episodes", "build", *base]) == 0
    assert main(["corpus", "build", *base, *scale]) == 0
    for kind in ("clip", "imagenet", "detector"):  # the detector's trunk starts from the ImageNet encoder
        assert main(["pretrain", kind, *base, *scale]) == 0
    enc = ["--encoder", "clip-rn50", "--weights", params["weights"], *scale]
    assert main(["features", "build", *base, *enc]) == 0
    for detector in ([], ["--detector", "learned"]):
        assert main(["graph", "build", *base, *enc, "--zones", str(params["zones"]), "--no-figures", *detector]) == 0
    return root, params
