"""Batched Monte-Carlo estimation of Q̂π(s, a).

All n × ``|A|`` × K trajectories advance as one batch of the episode engine
(:func:`torchdrcpi.episodes.simulate`): the first action is forced, then the policy acts
on every live trajectory in a single call per step. :func:`estimate_q_many` runs the
probe sets of several improvement attempts in the same batch, each with its own noise
stream, so every attempt gets exactly the numbers it would get alone.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from torchdrcpi.domains import Domain
from torchdrcpi.episodes import NoiseStreams, simulate
from torchdrcpi.policies import Policy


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
        n · ``|A|`` · K.
    simulation_steps : int
        Transitions actually simulated (terminated trajectories stop counting).
    """

    q: Tensor
    std: Tensor
    rollouts: int
    simulation_steps: int


def _check_counts(n_rollouts: int, horizon: int) -> None:
    for name, v in (("n_rollouts", n_rollouts), ("horizon", horizon)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {v!r}")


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
    policy : Policy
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
    return estimate_q_many(domain, policy, [states], n_rollouts, horizon, [generator])[0]


def estimate_q_many(
    domain: Domain,
    policy: Policy,
    states: Sequence[Tensor],
    n_rollouts: int,
    horizon: int,
    generators: Sequence[torch.Generator | None],
) -> list[QEstimate]:
    """:func:`estimate_q` for several probe sets at once, one noise stream each.

    Parameters
    ----------
    domain, policy, n_rollouts, horizon :
        As for :func:`estimate_q`.
    states : sequence of Tensor
        One ``[n_j, d]`` probe set per attempt.
    generators : sequence of torch.Generator or None
        One noise source per probe set; set ``j`` gets the same numbers as
        ``estimate_q(..., states[j], ..., generators[j])`` would.

    Returns
    -------
    list of QEstimate
        One per probe set, in order.
    """
    _check_counts(n_rollouts, horizon)
    if len(states) == 0 or len(states) != len(generators):
        raise ValueError("need one generator per probe set, and at least one probe set")
    for s in states:
        if not isinstance(s, Tensor) or s.ndim != 2 or s.shape[1] != domain.state_dim:
            got = tuple(s.shape) if isinstance(s, Tensor) else type(s).__name__
            raise ValueError(f"states must have shape [n, {domain.state_dim}], got {got}")
    A, K = domain.n_actions, int(n_rollouts)
    device = domain.device
    sizes = [int(s.shape[0]) * A * K for s in states]
    # Trajectory index within a probe set = (state * |A| + action) * K + trial.
    start = torch.cat([s.repeat_interleave(A * K, dim=0) for s in states])
    first = torch.cat(
        [torch.arange(A, device=device).repeat_interleave(K).repeat(s.shape[0]) for s in states]
    )
    noise = NoiseStreams(list(generators), sizes, torch.arange(sum(sizes), device=device))
    ep = simulate(domain, policy, start, first_actions=first, max_steps=int(horizon), noise=noise)
    out, offset = [], 0
    for s, size in zip(states, sizes, strict=True):
        returns = ep.returns[offset : offset + size].view(s.shape[0], A, K)
        steps = int(ep.lengths[offset : offset + size].sum())
        std = returns.std(dim=2) if K > 1 else torch.zeros_like(returns[..., 0])
        out.append(QEstimate(returns.mean(dim=2), std, size, steps))
        offset += size
    return out
