"""The sequential dominance test where a fixed K gives no data, and dominance and budget inputs
that are not numbers."""

import math

import pytest
import torch


def test_the_sequential_test_gives_no_data_where_a_fixed_k_gives_none():
    from torchdrcpi.dominance import TIED, dominance_masks, sequential_decision

    # Q* = 0 under the relative rule (e.g. the acrobot one step from its goal): no data
    gen = torch.Generator().manual_seed(0)
    returns = torch.stack(
        [torch.zeros(10, dtype=torch.float64), -5 + 0.2 * torch.randn(10, generator=gen)]
    )[None].double()
    d = sequential_decision(returns, rule="relative")
    _pos, neg = dominance_masks(returns.mean(2), rule="relative")
    assert d.status.tolist() == [TIED] and not d.negative.any() and not neg.any()
    # one rollout has no spread: the statistical rule labels nothing from it
    one = torch.tensor([[[1.0], [0.0]]], dtype=torch.float64)
    d = sequential_decision(one, rule="statistical", budget_spent=True)
    assert not d.positive.any() and not d.negative.any()
    d = sequential_decision(one, rule="relative", budget_spent=True)  # the relative one does
    assert d.negative.tolist() == [[False, True]]


def test_dominance_and_budget_inputs_that_are_not_numbers_are_refused():
    from torchdrcpi.boundary import split_budget
    from torchdrcpi.dominance import dominance_masks

    q = torch.tensor([[1.0, 0.0]], dtype=torch.float64)
    std = torch.ones_like(q)
    with pytest.raises(ValueError, match="epsilon must be a finite number >= 0"):
        dominance_masks(q, rule="relative", epsilon=math.nan)
    with pytest.raises(ValueError, match="z must be a finite number >= 0"):
        dominance_masks(q, rule="statistical", q_std=std, n_rollouts=5, z=math.nan)
    with pytest.raises(ValueError, match="q_std must hold finite standard deviations >= 0"):
        dominance_masks(q, rule="statistical", q_std=-std, n_rollouts=5)
    with pytest.raises(ValueError, match=r"n_rollouts must be an integer, got 2.5"):
        dominance_masks(q, rule="statistical", q_std=std, n_rollouts=2.5)
    for bad in (math.inf, math.nan):
        with pytest.raises(ValueError, match="weights must be finite"):
            split_budget(torch.tensor([bad, 1.0]), 10)
    assert split_budget(torch.tensor([3.0, 1.0]), 8).tolist() == [6, 2]
