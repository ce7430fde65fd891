"""Eq. (8) by hand, its errata, scalar and batched, numpy and torch."""
import itertools

import numpy as np
import pytest
import torch

from igrl_edu.envs.rewards import OPTIMAL_ACTION, REWARD_RANGE, paper_reward, paper_reward_as_printed, paper_reward_terms


def test_optimum_scores_one():
    assert paper_reward(OPTIMAL_ACTION) == 1.0


def test_section_5_2_action_scores_0_844():
    # 1/2 [(1 - 0.28) + (1 - 0.003) - (0.25 - 0.42)^2] = 1/2 [0.72 + 0.997 - 0.0289] = 0.84405
    assert paper_reward([0.28, 0.003, 0.42]) == pytest.approx(0.84405)
    assert paper_reward([-0.003, 0.28, 0.42]) == pytest.approx(0.84405)  # erratum 3: either order


def test_a_hand_computed_point():
    # 1/2 [(1 - 0.5) + (1 - 0.2) - (0.25 - 1.0)^2] = 1/2 [0.5 + 0.8 - 0.5625] = 0.36875
    assert paper_reward([-0.5, 0.2, 1.0]) == pytest.approx(0.36875)


def test_true_range_over_the_box_is_minus_9_32_to_1():
    grid = np.array(list(itertools.product(np.linspace(-1, 1, 41), np.linspace(0, 1, 21), np.linspace(0, 1, 41))))
    r = paper_reward(grid)
    assert r.max() == pytest.approx(REWARD_RANGE[1]) and r.min() == pytest.approx(REWARD_RANGE[0]) == -9 / 32
    assert r.min() > -9 / 16  # erratum 2: the printed bound forgot the factor 1/2


def test_printed_formula_prefers_full_left_steer():
    # erratum 1: with the literal (1 - a[0]) the best action steers hard left and scores 1.5
    assert paper_reward_as_printed([-1.0, 0.0, 0.25]) == pytest.approx(1.5)
    assert paper_reward_as_printed([-1.0, 0.0, 0.25]) > paper_reward_as_printed(OPTIMAL_ACTION)


def test_batched_numpy_and_torch_agree():
    a = np.random.default_rng(0).uniform([-1, 0, 0], [1, 1, 1], size=(5, 4, 3))
    r_np = paper_reward(a)
    r_t = paper_reward(torch.as_tensor(a))
    assert r_np.shape == (5, 4) and torch.allclose(r_t, torch.as_tensor(r_np))
    terms = paper_reward_terms(a)
    assert np.allclose(0.5 * (terms["steer"] + terms["brake"] + terms["throttle"]), r_np)


def test_torch_reward_is_differentiable():
    a = torch.tensor([0.1, 0.2, 0.3], requires_grad=True)
    paper_reward(a).backward()
    # d/da0 = -1/2 sign(a0); d/da1 = -1/2; d/da2 = (0.25 - a2) = -0.05
    assert torch.allclose(a.grad, torch.tensor([-0.5, -0.5, -0.05]))


def test_wrong_shape_is_a_clear_error():
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        paper_reward([0.0, 0.0])
