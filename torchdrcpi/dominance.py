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

:func:`sequential_decision` is the stopping rule of adaptive rollout allocation
(:func:`torchdrcpi.rollouts.estimate_q_adaptive_many`): from the returns collected so far it
decides, per state, whether more rollouts can still change the state's training labels.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import torch
from scipy import stats
from torch import Tensor

from torchdrcpi import _validate as v
from torchdrcpi._choices import DEFAULT_EPSILON, DEFAULT_Z, DOMINANCE_RULES

__all__ = [
    "Decision",
    "TrainingSet",
    "confidence_quantile",
    "dominance_masks",
    "preserve_policy",
    "sequential_decision",
    "sets_from_masks",
    "training_sets",
    "training_summary",
]

# Status of a state under the sequential rule.
UNDECIDED, DOMINANT, TIED, BUDGET = 0, 1, 2, 3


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
    epsilon: float = DEFAULT_EPSILON,
    q_std: Tensor | None = None,
    n_rollouts: int | None = None,
    z: float = DEFAULT_Z,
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
        if not epsilon >= 0 or math.isinf(epsilon):  # NaN fails the comparison too
            raise ValueError(f"epsilon must be a finite number >= 0, got {epsilon}")
        scale = q_best.abs()
        # Q* = 0 gives no data (e.g. mountain car far from the goal: every rollout 0).
        delta = torch.where(scale > 0, (q_best - q) / scale.clamp_min(1e-300), 0.0)
        dominated = delta > epsilon
    elif rule == "statistical":
        if q_std is None or n_rollouts is None:
            raise ValueError("the statistical rule needs q_std and n_rollouts")
        if q_std.shape != q.shape:
            raise ValueError(f"q_std shape {tuple(q_std.shape)} != q shape {tuple(q.shape)}")
        n_rollouts = v.integer(n_rollouts, "n_rollouts", high=None)
        if n_rollouts < 2:
            raise ValueError("the statistical rule needs n_rollouts >= 2")
        if not z >= 0 or math.isinf(z):
            raise ValueError(f"z must be a finite number >= 0, got {z}")
        if not bool(torch.isfinite(q_std).all()) or bool((q_std < 0).any()):
            raise ValueError("q_std must hold finite standard deviations >= 0")
        best_idx = q.argmax(dim=1, keepdim=True)
        var = q_std.square() / n_rollouts
        se = (var + var.gather(1, best_idx)).sqrt()
        gap = q_best - q
        dominated = (gap > z * se) & (gap > 0)
    else:
        raise ValueError(f"unknown dominance rule {rule!r}; allowed: {DOMINANCE_RULES}")
    has_data = dominated.any(dim=1, keepdim=True)
    return dominating & has_data, dominated & has_data


@dataclass(frozen=True)
class Decision:
    """What :func:`sequential_decision` concluded about each state.

    Attributes
    ----------
    status : Tensor
        ``[n]`` int64: ``UNDECIDED`` (0, sample more), ``DOMINANT`` (1, labels decided),
        ``TIED`` (2, no action is worse than the best by more than the margin: no data) or
        ``BUDGET`` (3, undecided with the budget spent: no data).
    positive, negative : Tensor
        Boolean ``[n, n_actions]`` label masks, empty for ``TIED`` and ``UNDECIDED`` states.
    """

    status: Tensor
    positive: Tensor
    negative: Tensor

    @property
    def live(self) -> Tensor:
        """``[n]`` bool, the states that need more rollouts."""
        return self.status == UNDECIDED


def confidence_quantile(k: int, delta: float, n_tests: int) -> float:
    """One-sided Student-t quantile for a union bound over ``n_tests`` tests at level δ.

    Parameters
    ----------
    k : int
        Rollouts behind each mean (the t distribution has k − 1 degrees of freedom).
    delta : float
        Total error probability of one state's decision, in (0, 1).
    n_tests : int
        Tests the union bound covers (rounds × compared actions).

    Returns
    -------
    float
    """
    if k < 2:
        return math.inf
    return float(stats.t.ppf(1.0 - delta / max(int(n_tests), 1), df=k - 1))


def sequential_decision(
    returns: Tensor,
    *,
    rule: str = "relative",
    epsilon: float = DEFAULT_EPSILON,
    delta: float = 0.05,
    resolution: float = 0.01,
    n_rounds: int = 1,
    budget_spent: bool = False,
    paired: bool = False,
    budget_labels: bool = True,
    z: float = DEFAULT_Z,
) -> Decision:
    """Decide each state's training labels from its rollout returns, or ask for more.

    For the best action b (largest mean) and every other action a, the gap
    g_a = Q̂(s, b) − Q̂(s, a) gets a confidence interval g_a ± c·se_a, c the Student-t
    quantile of :func:`confidence_quantile` with a union bound over ``n_rounds`` rounds and
    the ``|A| − 1`` compared actions. With the margin τ (``ε·|Q*|`` for the relative rule, 0 for
    the statistical one), an action is *dominated* when g_a − c·se_a > τ and *close* when
    g_a + c·se_a ≤ max(τ, resolution·``|Q*|``). A state is decided once every other action is
    one or the other: ``DOMINANT`` (b positive, the dominated actions negative) if any is
    dominated, else ``TIED``; with the relative rule a state whose Q* is 0 is ``TIED`` (no
    data, as with a fixed K). Otherwise it stays ``UNDECIDED``, or becomes ``BUDGET`` when
    ``budget_spent``: then (``budget_labels``) the point estimates decide its labels by
    :func:`dominance_masks`, as they would with a fixed K (the statistical rule gives no
    labels from a single rollout, which has no spread).

    Parameters
    ----------
    returns : Tensor
        ``[n, n_actions, k]`` discounted returns of k rollouts per (state, action).
    rule : {"relative", "statistical"}
        Which margin τ (see the module docstring for the rules themselves).
    epsilon : float
        ε of the relative rule.
    delta : float
        Error probability per state, in (0, 1).
    resolution : float
        Gaps below ``resolution·|Q*|`` count as ties (≥ 0).
    n_rounds : int
        Rounds the union bound covers (the most rounds a state can take).
    budget_spent : bool
        No more rollouts will come: undecided states become ``BUDGET``.
    paired : bool
        Rollout k of every action shares its noise (common random numbers): the gaps'
        standard errors come from the per-trial differences, which is valid only then.
    budget_labels : bool
        Label ``BUDGET`` states from their point estimates (True) or give them no data.
    z : float
        The statistical rule's z for ``BUDGET`` states.

    Returns
    -------
    Decision
    """
    if returns.ndim != 3 or returns.shape[1] < 2 or returns.shape[2] < 1:
        raise ValueError(
            f"returns must have shape [n, n_actions >= 2, k >= 1], got {tuple(returns.shape)}"
        )
    if not 0.0 < delta < 1.0:
        raise ValueError(f"delta must be in (0, 1), got {delta}")
    if resolution < 0:
        raise ValueError(f"resolution must be >= 0, got {resolution}")
    if rule not in DOMINANCE_RULES:
        raise ValueError(f"unknown dominance rule {rule!r}; allowed: {DOMINANCE_RULES}")
    n, n_actions, k = returns.shape
    q = returns.mean(dim=2)
    q_best, best = q.max(dim=1, keepdim=True)
    gap = q_best - q  # [n, A], 0 at the best action
    if k < 2:
        se = torch.full_like(q, math.inf)
    elif paired:
        diff = returns.gather(1, best[:, :, None].expand(n, 1, k)) - returns
        se = diff.std(dim=2) / math.sqrt(k)
    else:
        var = returns.var(dim=2) / k
        se = (var + var.gather(1, best)).sqrt()
    c = confidence_quantile(k, delta, n_rounds * (n_actions - 1))
    # inf · 0 would be NaN: a zero standard error gives a zero half-width whatever c is
    half = torch.where(se > 0, c * se, torch.zeros_like(se))
    scale = q_best.abs()
    tau = epsilon * scale if rule == "relative" else torch.zeros_like(scale)
    tie = torch.maximum(tau, resolution * scale)
    others = torch.ones_like(q, dtype=torch.bool).scatter(1, best, False)
    dominated = others & (gap - half > tau)
    close = others & (gap + half <= tie) & ~dominated
    resolved = (dominated | close | ~others).all(dim=1)
    any_dominated = dominated.any(dim=1)
    status = torch.full((n,), UNDECIDED, dtype=torch.long, device=returns.device)
    status[resolved & any_dominated] = DOMINANT
    status[resolved & ~any_dominated] = TIED
    if rule == "relative":  # Q* = 0 gives no data, as with a fixed K (dominance_masks)
        status[scale[:, 0] == 0] = TIED
    decided = (status == DOMINANT)[:, None]
    positive = decided & ~others
    negative = decided & dominated
    if budget_spent:
        # Out of budget: the point estimates decide, exactly as with a fixed K
        spent = status == UNDECIDED
        status[spent] = BUDGET
        # one rollout has no spread: the statistical rule cannot label it (as with K = 1)
        if budget_labels and bool(spent.any()) and (k > 1 or rule == "relative"):
            std = returns.std(dim=2) if k > 1 else torch.zeros_like(q)
            pos, neg = dominance_masks(
                q[spent], rule=rule, epsilon=epsilon, q_std=std[spent], n_rollouts=max(k, 2), z=z
            )
            positive[spent], negative[spent] = pos, neg
    return Decision(status, positive, negative)


def sets_from_masks(states: Tensor, positive: Tensor, negative: Tensor) -> list[TrainingSet]:
    """One :class:`TrainingSet` per action from boolean ``[n, n_actions]`` label masks.

    Parameters
    ----------
    states : Tensor
        ``[n, d]`` raw states.
    positive, negative : Tensor
        Which (state, action) pairs are positive and negative examples.

    Returns
    -------
    list of TrainingSet
    """
    sets = []
    for a in range(positive.shape[1]):
        pos, neg = positive[:, a], negative[:, a]
        keep = pos | neg
        labels = torch.where(pos[keep], 1.0, -1.0).to(states.dtype)
        sets.append(TrainingSet(states[keep], labels))
    return sets


def preserve_policy(positive: Tensor, negative: Tensor, actions: Tensor) -> tuple[Tensor, Tensor]:
    """Policy-preserving labels: states without a dominating action keep π_k's action.

    Where the rollouts show no action dominating (no positive example), the state becomes
    a positive example of π_k's own action ``actions[s]`` and a negative one of every other
    action, so a candidate only departs from π_k where the rollouts showed a better action.

    Parameters
    ----------
    positive, negative : Tensor
        ``[n, n_actions]`` label masks from the dominance rule.
    actions : Tensor
        ``[n]`` π_k's action at each state.

    Returns
    -------
    tuple of Tensor
        The new ``(positive, negative)`` masks.
    """
    silent = ~positive.any(dim=1)
    own = torch.nn.functional.one_hot(actions.long(), positive.shape[1]).bool()
    positive = positive | (own & silent[:, None])
    negative = torch.where(silent[:, None], ~own, negative)
    return positive, negative


def training_sets(states: Tensor, q: Tensor, **rule: Any) -> list[TrainingSet]:
    """One :class:`TrainingSet` per action from probed ``states`` and their Q̂ table.

    :func:`dominance_masks` decides the labels, :func:`sets_from_masks` gathers them. A
    state may be positive for one action, negative for another and absent from a third.

    Parameters
    ----------
    states : Tensor
        ``[n, d]`` probed raw states.
    q : Tensor
        ``[n, n_actions]`` Q̂ estimates (mean rollout returns).
    **rule
        The keywords of :func:`dominance_masks`: ``rule`` (default ``"relative"``),
        ``epsilon``, ``q_std``, ``n_rollouts`` and ``z``.

    Returns
    -------
    list of TrainingSet
        One per action, in action order.
    """
    if states.ndim != 2 or states.shape[0] != q.shape[0]:
        raise ValueError(
            f"states {tuple(states.shape)} and q {tuple(q.shape)} must be [n, d] and [n, A]"
        )
    positive, negative = dominance_masks(q, **rule)
    return sets_from_masks(states, positive, negative)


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
