"""SPL / DTS / success on hand-made cases."""

import math

import numpy as np
import pytest

from akgvp.envs.metrics import dts, long_paths, proximity_summary, spl, success, summarize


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
    # L* >= 5 as the released code: len(path) >= 5, i.e. moves >= 4 -> episodes 0, 1, 2
    assert m["SR_L5"] == pytest.approx(2 / 3) and m["SPL_L5"] == pytest.approx((1.0 + 0 + 0.5) / 3)
    assert math.isnan(summarize(np.array([1]), np.array([3]), np.array([4]), np.array([0.0]))["SR_L5"])


def test_l5_bucket_is_the_released_len_path_at_least_5():
    """released get_bucketed_metrics: best_path_length = len(networkx path) = moves + 1 >= 5."""
    assert long_paths(np.array([3, 4, 5])).tolist() == [False, True, True]
    m = summarize(np.array([0, 1]), np.array([3, 4]), np.array([4, 5]), np.array([0.0, 0.0]))
    assert m["SR_L5"] == 1.0  # the 4-move episode is in the bucket, the 3-move one is not


def test_proximity_reading_counts_the_final_distance_only():
    # ends 1.0 m (Done while not visible), 1.5 m (timed out), 2.0 m away
    p = proximity_summary(np.array([4, 6, 2]), np.array([10, 100, 3]), np.array([1.0, 1.5, 2.0]))
    assert p["SR_prox"] == pytest.approx(2 / 3)
    assert p["SPL_prox"] == pytest.approx((5 / 10 + 7 / 100 + 0) / 3)
    assert p["SR_L5_prox"] == 1.0 and p["SPL_L5_prox"] == pytest.approx((0.5 + 0.07) / 2)


def test_behaviour_splits_near_and_far_and_says_how_episodes_ended():
    from akgvp.envs.metrics import behaviour

    succeeded = np.array([True, False, False, True])
    moves = np.array([2, 3, 4, 7])
    actions = [np.array([0, 0, 5]), np.array([1, 5]), np.array([1, 2, 1, 2]), np.array([0, 0, 0, 0, 0, 0, 0, 5])]
    b = behaviour(succeeded, moves, actions)
    assert b["SR_near"] == 0.5 and b["SR_far"] == 0.5
    assert b["mean_length"] == pytest.approx(17 / 4)
    assert b["done_without_target"] == 0.25 and b["step_limit"] == 0.25
    assert b["action_0"] == pytest.approx(9 / 17) and b["action_5"] == pytest.approx(3 / 17)
    assert sum(b[f"action_{i}"] for i in range(6)) == pytest.approx(1.0)
