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
