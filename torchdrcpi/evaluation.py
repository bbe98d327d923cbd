"""Performance of a policy from the initial distribution D (SPEC §5–6).

Episodes run as one batch until every one has terminated or ``max_steps`` have passed.
Success follows the domain: for goal domains (``termination_is_success``) an episode
succeeds when it terminates in fewer than ``max_steps`` steps; for the pendulum, when it
does *not* terminate (fall) during ``max_steps`` steps (3000 steps = 5 minutes).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor

from torchdrcpi.domains import Domain


@dataclass(frozen=True)
class Evaluation:
    """Summary of a batch of episodes.

    Attributes
    ----------
    mean_return, std_return : float
        Discounted return from D (mean and standard deviation over episodes).
    success_rate : float
        Fraction of successful episodes, in [0, 1].
    mean_steps : float
        Mean episode length (steps until termination, or ``max_steps``).
    episodes : int
    steps : int
        Transitions simulated.
    """

    mean_return: float
    std_return: float
    success_rate: float
    mean_steps: float
    episodes: int
    steps: int


def evaluate(
    domain: Domain,
    policy: Callable[[Tensor], Tensor],
    episodes: int = 100,
    max_steps: int = 3000,
    generator: torch.Generator | None = None,
) -> Evaluation:
    """Run ``episodes`` episodes from D under ``policy``, batched.

    Parameters
    ----------
    domain : Domain
    policy : callable
        Raw states ``[N, d]`` → action indices ``[N]``.
    episodes : int
        Number of episodes (≥ 1).
    max_steps : int
        Episode length limit (≥ 1), also the success criterion (SPEC §6).
    generator : torch.Generator, optional
        Draws the initial states and the control noise.
    """
    if int(episodes) < 1 or int(max_steps) < 1:
        raise ValueError(f"episodes and max_steps must be >= 1, got {episodes}, {max_steps}")
    states = domain.sample_initial(int(episodes), generator)
    returns = torch.zeros(episodes, dtype=domain.dtype, device=domain.device)
    lengths = torch.full((episodes,), int(max_steps), device=domain.device)
    ended = torch.zeros(episodes, dtype=torch.bool, device=domain.device)
    live = torch.arange(episodes, device=domain.device)
    discount = 1.0
    steps = 0
    for t in range(int(max_steps)):
        actions = policy(states)
        states, rewards, terminated = domain.step(states, actions, generator, validate=t == 0)
        steps += live.numel()
        returns.index_add_(0, live, rewards * discount)
        discount *= domain.gamma
        if bool(terminated.any()):
            done = live[terminated]
            lengths[done] = t + 1
            ended[done] = True
            keep = ~terminated
            live, states = live[keep], states[keep]
            if live.numel() == 0:
                break
    # SPEC §6: goal domains succeed in fewer than max_steps steps ("exit in < 3000 steps");
    # the pendulum succeeds by not falling during all max_steps steps.
    success = (ended & (lengths < max_steps)) if domain.termination_is_success else ~ended
    return Evaluation(
        mean_return=float(returns.mean()),
        std_return=float(returns.std()) if episodes > 1 else 0.0,
        success_rate=float(success.double().mean()),
        mean_steps=float(lengths.double().mean()),
        episodes=int(episodes),
        steps=steps,
    )
