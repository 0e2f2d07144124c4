"""Evaluation step limits come from the profile, scaled to its grid."""

from __future__ import annotations

from pathlib import Path

import pytest

from akgvp.profiles import PROFILES
from akgvp.spec import check, expand, with_overrides

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("spec_file", ["experiments/main.yaml", "experiments/zeroshot.yaml", "ablations/components.yaml"])
def test_every_run_evaluates_with_its_profiles_limits(spec_file):
    spec, _ = check(ROOT / spec_file)
    for name in ("demo", "paper-size"):
        jobs = expand(with_overrides(spec, profile=name), ROOT / spec_file)
        limits = {(j.cfg.eval.max_steps, j.cfg.eval.max_steps_living_room) for j in jobs}
        assert limits == {PROFILES[name].eval_steps}, (name, limits)


def test_limits_cover_the_same_distance_as_the_papers():
    """100 / 200 steps on the public data's 0.25 m grid, which the demo uses too."""
    paper = PROFILES["paper-size"]
    assert paper.eval_steps == (100, 200) and paper.grid_size == 0.25
    for p in (PROFILES["demo"], PROFILES["paper-size"]):
        assert tuple(s * p.grid_size for s in p.eval_steps) == (25.0, 50.0), p.name
