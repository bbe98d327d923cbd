"""gymnasium's units for a fit by gymnasium id: the undiscounted episode reward.

The paper's yardstick is the discounted return of the domain's own reward; gymnasium's
(and SB3's ``evaluate_policy``'s) is the episode reward, the plain sum of the
environment's rewards up to its time limit, in the environment without control noise
(gymnasium's are deterministic). :func:`episode_rewards` gives it for a policy from the
initial states of the fit's final evaluation (the ``"final"`` stream of the run, so the
same episodes as ``FitResult.evaluation_noise_free``), simulated by the domain the fit
ran on with the noise off, each cut at the id's ``max_episode_steps``, and scored with the
id's rewards (:class:`~torchdrcpi.domains.gym_ids.GymTask`'s ``step_reward`` and
``terminal_reward``).
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Sequence

import torch

from torchdrcpi._streams import Streams
from torchdrcpi.config import Config
from torchdrcpi.domains import Domain
from torchdrcpi.domains.gym_ids import GymTask
from torchdrcpi.episodes import simulate
from torchdrcpi.evaluation import Evaluation
from torchdrcpi.policies import Policy

__all__ = ["episode_rewards", "format_episode_reward", "mean_reward", "mean_std"]


def episode_rewards(
    task: GymTask, domain: Domain, policy: Policy, config: Config, seed: int
) -> tuple[float, ...]:
    """gymnasium's episode reward of ``policy`` on the final evaluation's episodes.

    Parameters
    ----------
    task : GymTask
        The id the fit ran.
    domain : Domain
        The fit's domain (its noise is turned off here).
    policy : Policy
    config : Config
        The fit's settings: ``evaluation_episodes`` episodes.
    seed : int
        The run's seed (its ``"final"`` stream draws the initial states).

    Returns
    -------
    tuple of float
        One reward per episode, in order.
    """
    quiet = domain.without_noise() if domain.noise_std > 0 else domain
    generator = Streams(seed, domain.device).generator("final")
    states = quiet.sample_initial(config.evaluation_episodes, generator)
    limit = task.max_episode_steps
    if task.step_reward is None or task.terminal_reward is None:
        # the reward depends on the state and the action: sum the domain's own, undiscounted
        undiscounted = copy.copy(quiet)
        undiscounted.params = dataclasses.replace(quiet.params, gamma=1.0)
        with torch.no_grad():
            ep = simulate(undiscounted, policy, states, max_steps=limit)
        return tuple(float(r) for r in ep.returns.cpu())
    with torch.no_grad():
        ep = simulate(quiet, policy, states, max_steps=limit)
    lengths = ep.lengths.to(torch.float64)
    ended = ep.terminated & (ep.lengths <= limit)
    rewards = torch.where(
        ended,
        task.step_reward * (lengths - 1) + task.terminal_reward,
        torch.full_like(lengths, task.step_reward * limit),
    )
    return tuple(float(r) for r in rewards.cpu())


def mean_std(rewards: Sequence[float]) -> tuple[float, float]:
    """Mean and (population) standard deviation, as SB3's ``evaluate_policy`` gives them.

    Parameters
    ----------
    rewards : sequence of float

    Returns
    -------
    mean, std : float
        NaN for no episode.
    """
    if not rewards:
        return math.nan, math.nan
    t = torch.tensor(list(rewards), dtype=torch.float64)
    return float(t.mean()), float(t.std(correction=0))


def format_episode_reward(task: GymTask, rewards: Sequence[float]) -> str:
    """``"episode reward 500.0 ± 0.0 over 100 episodes (CartPole-v1, reward threshold
    475: solved)"``.

    Parameters
    ----------
    task : GymTask
    rewards : sequence of float

    Returns
    -------
    str
    """
    mean, std = mean_std(rewards)
    verdict = "solved" if mean >= task.reward_threshold else "not solved"
    return (
        f"episode reward {mean:.1f} ± {std:.1f} over {len(rewards)} episodes "
        f"({task.gym_id}, reward threshold {task.reward_threshold:g}: {verdict})"
    )


def mean_reward(task: GymTask, evaluation: Evaluation, config: Config, goal: bool) -> float | None:
    """gymnasium's mean episode reward from an evaluation's own numbers, where they fix
    it: its noise-free part (or itself on a noise-free domain), episodes as long as the
    id's limit, success meaning termination (goal domains) or none (the others).

    An episode's reward is ``step_reward * n + (terminal_reward - step_reward)`` if it
    terminates at step ``n``, else ``step_reward * max_episode_steps``: its mean is
    ``step_reward * mean_steps + (terminal_reward - step_reward) * P(terminated)``. This
    costs nothing (no episode is run again), which is why the progress lines use it.

    Parameters
    ----------
    task : GymTask
    evaluation : Evaluation
        E.g. an accepted candidate's (its ``noise_free`` part with robust acceptance).
    config : Config
        The fit's: ``evaluation_steps`` must be the id's limit, ``success_steps`` None or
        that limit.
    goal : bool
        The domain's ``termination_is_success``.

    Returns
    -------
    float or None
        None where the numbers do not fix it (episodes of another length, a success
        criterion of another length, or rewards that depend on the state and action).
    """
    limit = task.max_episode_steps
    if task.step_reward is None or task.terminal_reward is None:
        return None  # the reward is not a function of the length: only a rerun gives it
    if config.evaluation_steps != limit or config.success_steps not in (None, limit):
        return None
    terminated = evaluation.success_rate if goal else 1.0 - evaluation.success_rate
    step, end = task.step_reward, task.terminal_reward
    return step * evaluation.mean_steps + (end - step) * terminated
