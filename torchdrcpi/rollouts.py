"""Batched Monte-Carlo estimation of Q̂π(s, a) (SPEC §1).

All n × |A| × K trajectories advance as one batch: the first action is forced, then the
policy acts on every live trajectory in a single call per step. Terminated trajectories
leave the live set, so neither the simulator nor the policy spends time on them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor

from torchdrcpi.domains import Domain

Policy = Callable[[Tensor], Tensor]


@dataclass(frozen=True)
class QEstimate:
    """Q̂ table and its bookkeeping.

    Attributes
    ----------
    q : Tensor
        ``[n, n_actions]`` mean discounted return of the K rollouts of each (s, a).
    std : Tensor
        ``[n, n_actions]`` sample standard deviation of those K returns (0 when K = 1).
    rollouts : int
        n · |A| · K.
    simulation_steps : int
        Transitions actually simulated (terminated trajectories stop counting).
    """

    q: Tensor
    std: Tensor
    rollouts: int
    simulation_steps: int


def estimate_q(
    domain: Domain,
    policy: Policy,
    states: Tensor,
    n_rollouts: int,
    horizon: int,
    generator: torch.Generator | None = None,
) -> QEstimate:
    """Estimate Q̂π(s, a) for every probed state and action from K rollouts of length H.

    Parameters
    ----------
    domain : Domain
        The simulator (its ``gamma`` discounts the rewards).
    policy : callable
        Raw states ``[N, d]`` → action indices ``[N]``; followed after the first action.
    states : Tensor
        ``[n, d]`` probe states on the domain's device and dtype.
    n_rollouts : int
        K ≥ 1 rollouts per (s, a).
    horizon : int
        H ≥ 1 transitions per rollout at most (the forced first one included).
    generator : torch.Generator, optional
        Source of the simulator noise.

    Returns
    -------
    QEstimate
    """
    if int(n_rollouts) < 1 or int(horizon) < 1:
        raise ValueError(f"n_rollouts and horizon must be >= 1, got {n_rollouts}, {horizon}")
    if states.ndim != 2 or states.shape[1] != domain.state_dim:
        raise ValueError(
            f"states must have shape [n, {domain.state_dim}], got {tuple(states.shape)}"
        )
    n, n_actions, k = states.shape[0], domain.n_actions, int(n_rollouts)
    total = n * n_actions * k
    # Trajectory index = (state * |A| + action) * K + trial.
    s = states.repeat_interleave(n_actions * k, dim=0)
    actions = torch.arange(n_actions, device=states.device).repeat_interleave(k).repeat(n)
    returns = torch.zeros(total, dtype=states.dtype, device=states.device)
    live = torch.arange(total, device=states.device)
    discount = 1.0
    steps = 0
    for t in range(int(horizon)):
        # Inputs are validated on the first step; later ones are ours and known good.
        s, rewards, terminated = domain.step(s, actions, generator, validate=t == 0)
        steps += live.numel()
        returns.index_add_(0, live, rewards * discount)
        discount *= domain.gamma
        if t == horizon - 1:
            break
        if bool(terminated.any()):
            keep = ~terminated
            live, s = live[keep], s[keep]
            if live.numel() == 0:
                break
        actions = policy(s)
    returns = returns.view(n, n_actions, k)
    std = returns.std(dim=2) if k > 1 else torch.zeros_like(returns[..., 0])
    return QEstimate(returns.mean(dim=2), std, total, steps)
