import pytest
import torch

from torchdrcpi.dominance import dominance_masks, training_sets


def _t(rows):
    return torch.tensor(rows, dtype=torch.float64)


def test_relative_rule_positive_rewards_by_hand():
    q = _t(
        [
            [10.0, 5.0, 9.0],  # ΔQ = (0, .5, .1): a0 +, a1 −, a2 nothing
            [1.0, 1.0, 0.5],  # tie at the top: a0 +, a1 +, a2 − (ΔQ .5)
            [10.0, 9.0, 8.5],  # max ΔQ .15 <= .2: no data
            [0.0, 0.0, 0.0],  # Q* = 0: no data
        ]
    )
    pos, neg = dominance_masks(q, rule="relative", epsilon=0.2)
    assert pos.tolist() == [
        [True, False, False],
        [True, True, False],
        [False, False, False],
        [False, False, False],
    ]
    assert neg.tolist() == [
        [False, True, False],
        [False, False, True],
        [False, False, False],
        [False, False, False],
    ]


def test_relative_rule_negative_rewards_uses_abs_q_star():
    # Acrobot-like: Q* = −10; ΔQ = (0, 5/10, 1/10). With Q* (not |Q*|) in the denominator
    # the signs would flip and nothing would be dominated.
    q = _t([[-10.0, -15.0, -11.0]])
    pos, neg = dominance_masks(q, rule="relative", epsilon=0.2)
    assert pos.tolist() == [[True, False, False]]
    assert neg.tolist() == [[False, True, False]]


def test_q_star_zero_with_negative_others_gives_no_data():
    q = _t([[0.0, -5.0, -1.0]])
    pos, neg = dominance_masks(q, rule="relative", epsilon=0.2)
    assert not pos.any() and not neg.any()


def test_statistical_rule_by_hand():
    # K = 4 rollouts; gap 2 with std 1 for both: se = sqrt(1/4 + 1/4) = 0.7071; 2 se = 1.414.
    q = _t([[-40.0, -42.0, -41.0]])
    std = _t([[1.0, 1.0, 1.0]])
    pos, neg = dominance_masks(q, rule="statistical", q_std=std, n_rollouts=4, z=2.0)
    assert pos.tolist() == [[True, False, False]]
    assert neg.tolist() == [[False, True, False]]  # gap 1 < 1.414: a2 not dominated
    # A larger z keeps the state out entirely.
    pos, neg = dominance_masks(q, rule="statistical", q_std=std, n_rollouts=4, z=3.0)
    assert not pos.any() and not neg.any()


def test_training_sets_per_action():
    states = _t([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]])
    q = _t([[10.0, 5.0, 9.0], [1.0, 1.0, 0.5], [10.0, 9.9, 9.8]])
    sets = training_sets(states, q, rule="relative", epsilon=0.2)
    assert len(sets) == 3
    assert sets[0].states.tolist() == [[0.0, 0.0], [1.0, 1.0]]
    assert sets[0].labels.tolist() == [1.0, 1.0]
    assert sets[1].states.tolist() == [[0.0, 0.0], [1.0, 1.0]]
    assert sets[1].labels.tolist() == [-1.0, 1.0]
    assert sets[2].states.tolist() == [[1.0, 1.0]]
    assert sets[2].labels.tolist() == [-1.0]
    assert (sets[0].n_positive, sets[0].n_negative) == (2, 0)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"rule": "nope"}, "unknown dominance rule"),
        ({"rule": "relative", "epsilon": -1.0}, "epsilon"),
        ({"rule": "statistical"}, "q_std"),
    ],
)
def test_bad_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        dominance_masks(_t([[1.0, 2.0]]), **kwargs)


def test_bad_q():
    with pytest.raises(ValueError, match="NaN"):
        dominance_masks(_t([[1.0, float("nan")]]))
    with pytest.raises(ValueError, match="shape"):
        dominance_masks(_t([1.0, 2.0]))
