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
