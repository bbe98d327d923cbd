"""Dominance: from a table of Q̂ estimates to one training set per action.

A probed state produces training data only where the rollouts separate the actions:
dominating actions become positive examples of their own classifier, dominated actions
negative examples of theirs, and every other action learns nothing from that state.

Two rules decide "dominated":

``"relative"`` (the paper's)
    ΔQ(s, a) = (Q* − Q̂(s, a)) / ``|Q*|`` with Q* = max_a Q̂(s, a). The state gives data only
    when max_a ΔQ(s, a) > ε and Q* ≠ 0; then actions with ΔQ(s, a) > ε are dominated.
    Dividing by ``|Q*|`` (the paper writes Q*) keeps the sign right for negative rewards.
``"statistical"``
    An action is dominated when its mean return is more than ``z`` standard errors of the
    difference below the best action's, using the spread of the K rollouts behind each
    estimate. This is what rollout-classification implementations commonly use; it gives
    data on the acrobot, where every Q̂ ≈ −43 and the relative gap never exceeds ε.

In both rules the dominating actions are those with Q̂(s, a) = Q* exactly.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

DOMINANCE_RULES = ("relative", "statistical")


@dataclass(frozen=True)
class TrainingSet:
    """The examples of one action's binary classifier.

    Attributes
    ----------
    states : Tensor
        ``[n, d]`` raw (unscaled) states.
    labels : Tensor
        ``[n]`` labels in {−1, +1} (same dtype as ``states``).
    """

    states: Tensor
    labels: Tensor

    @property
    def n_positive(self) -> int:
        """Number of positive examples (labels +1)."""
        return int((self.labels > 0).sum())

    @property
    def n_negative(self) -> int:
        """Number of negative examples (labels −1)."""
        return int((self.labels < 0).sum())

    def __len__(self) -> int:
        return int(self.labels.shape[0])


def dominance_masks(
    q: Tensor,
    *,
    rule: str = "relative",
    epsilon: float = 0.2,
    q_std: Tensor | None = None,
    n_rollouts: int | None = None,
    z: float = 2.0,
) -> tuple[Tensor, Tensor]:
    """Which (state, action) pairs are positive and which negative examples.

    Parameters
    ----------
    q : Tensor
        ``[n, n_actions]`` Q̂ estimates.
    rule : {"relative", "statistical"}
        See the module docstring.
    epsilon : float
        Threshold of the relative rule (≥ 0).
    q_std, n_rollouts, z :
        Standard deviation of the K rollout returns behind each estimate, K, and the
        number of standard errors; used by the statistical rule only.

    Returns
    -------
    positive, negative : Tensor
        Boolean ``[n, n_actions]`` masks; a row of a state without data is all False.
    """
    if q.ndim != 2 or q.shape[1] < 2:
        raise ValueError(f"q must have shape [n, n_actions >= 2], got {tuple(q.shape)}")
    if not torch.isfinite(q).all():
        raise ValueError("q contains NaN or inf")
    q_best = q.max(dim=1, keepdim=True).values
    dominating = q == q_best
    if rule == "relative":
        if epsilon < 0:
            raise ValueError(f"epsilon must be >= 0, got {epsilon}")
        scale = q_best.abs()
        # Q* = 0 gives no data (e.g. mountain car far from the goal: every rollout 0).
        delta = torch.where(scale > 0, (q_best - q) / scale.clamp_min(1e-300), 0.0)
        dominated = delta > epsilon
    elif rule == "statistical":
        if q_std is None or n_rollouts is None:
            raise ValueError("the statistical rule needs q_std and n_rollouts")
        if q_std.shape != q.shape:
            raise ValueError(f"q_std shape {tuple(q_std.shape)} != q shape {tuple(q.shape)}")
        if n_rollouts < 2:
            raise ValueError("the statistical rule needs n_rollouts >= 2")
        if z < 0:
            raise ValueError(f"z must be >= 0, got {z}")
        best_idx = q.argmax(dim=1, keepdim=True)
        var = q_std.square() / n_rollouts
        se = (var + var.gather(1, best_idx)).sqrt()
        gap = q_best - q
        dominated = (gap > z * se) & (gap > 0)
    else:
        raise ValueError(f"unknown dominance rule {rule!r}; allowed: {DOMINANCE_RULES}")
    has_data = dominated.any(dim=1, keepdim=True)
    return dominating & has_data, dominated & has_data


def training_sets(
    states: Tensor,
    q: Tensor,
    *,
    rule: str = "relative",
    epsilon: float = 0.2,
    q_std: Tensor | None = None,
    n_rollouts: int | None = None,
    z: float = 2.0,
) -> list[TrainingSet]:
    """One :class:`TrainingSet` per action from probed ``states`` and their Q̂ table.

    A state may be positive for one action, negative for another and absent from a third.

    Parameters
    ----------
    states : Tensor
        ``[n, d]`` probed raw states.
    q : Tensor
        ``[n, n_actions]`` Q̂ estimates (mean rollout returns).
    rule : {"relative", "statistical"}
        The dominance rule (see the module docstring).
    epsilon : float
        ε of the relative rule.
    q_std : Tensor, optional
        ``[n, n_actions]`` standard deviations of the rollout returns (statistical rule).
    n_rollouts : int, optional
        K, rollouts per (state, action) (statistical rule).
    z : float
        Standard errors of the statistical rule.

    Returns
    -------
    list of TrainingSet
        One per action, in action order.
    """
    if states.ndim != 2 or states.shape[0] != q.shape[0]:
        raise ValueError(
            f"states {tuple(states.shape)} and q {tuple(q.shape)} must be [n, d] and [n, A]"
        )
    positive, negative = dominance_masks(
        q, rule=rule, epsilon=epsilon, q_std=q_std, n_rollouts=n_rollouts, z=z
    )
    sets = []
    for a in range(q.shape[1]):
        pos, neg = positive[:, a], negative[:, a]
        keep = pos | neg
        labels = torch.where(pos[keep], 1.0, -1.0).to(states.dtype)
        sets.append(TrainingSet(states[keep], labels))
    return sets


def training_summary(sets: Sequence[TrainingSet]) -> list[tuple[int, int]]:
    """``(n_positive, n_negative)`` per action, for the history records.

    Parameters
    ----------
    sets : sequence of TrainingSet
        One per action.

    Returns
    -------
    list of (int, int)
    """
    return [(s.n_positive, s.n_negative) for s in sets]
