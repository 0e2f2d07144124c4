"""SPL / DTS / success on hand-made cases."""

import math

import numpy as np
import pytest

from akgvp.envs.metrics import dts, spl, success, summarize


def test_success_needs_done_and_visibility():
    assert success(np.array([1, 1, 0]), np.array([1, 0, 1])).tolist() == [True, False, False]


def test_spl_counts_done_on_both_sides():
    # shortest 4 moves => L* = 5 actions with Done
    assert spl(np.array([1]), np.array([4]), np.array([5]))[0] == 1.0
    assert spl(np.array([1]), np.array([4]), np.array([10]))[0] == 0.5
    assert spl(np.array([0]), np.array([4]), np.array([5]))[0] == 0.0
    # a path shorter than L* cannot happen, but SPL never exceeds 1
    assert spl(np.array([1]), np.array([4]), np.array([2]))[0] == 1.0


def test_dts_is_distance_minus_one_clipped():
    assert dts(np.array([0.5, 1.0, 2.25])).tolist() == [0.0, 0.0, 1.25]


def test_summarize_overall_and_long_paths():
    m = summarize(np.array([1, 0, 1, 0]), np.array([4, 6, 9, 2]), np.array([5, 100, 20, 3]),
                  np.array([0.5, 3.0, 1.0, 1.5]))
    assert m["SR"] == 0.5
    assert m["SPL"] == pytest.approx((1.0 + 0 + 10 / 20 + 0) / 4)
    assert m["DTS"] == pytest.approx((0 + 2.0 + 0 + 0.5) / 4)
    assert m["SR_L5"] == 0.5 and m["SPL_L5"] == pytest.approx(0.25)
    assert math.isnan(summarize(np.array([1]), np.array([1]), np.array([2]), np.array([0.0]))["SR_L5"])
