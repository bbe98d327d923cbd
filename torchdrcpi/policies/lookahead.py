"""The lookahead (rollout) policy of a policy: one step of policy iteration, done online.

At every state it asks the domain's noise-free simulator, for each action ``a``, what "take
``a``, then follow π" returns over a fixed number of steps, and takes the best action (π's
own on ties). On a deterministic environment, with rollouts long enough to reach the end of
the episode, the returns are exact and the policy improvement theorem makes it never worse
than π; this is the *rollout algorithm* of approximate dynamic programming. It is a planner:
it needs the simulator at every decision, for ``n_actions`` rollouts per state.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

import torch
from torch import Tensor

from torchdrcpi import _validate as v
from torchdrcpi._limits import check_rows
from torchdrcpi.episodes import simulate
from torchdrcpi.policies.base import Policy, as_actor, check_states

__all__ = ["LookaheadPolicy"]


class LookaheadPolicy(Policy):
    """Act by one noise-free rollout per action of ``policy`` from the current state.

    For states ``s`` and every action ``a``, it simulates "``a``, then ``policy``" for
    ``horizon`` transitions in the domain with the noise off (all ``N · n_actions`` rollouts
    in one batch) and takes the action of the largest discounted return. It keeps
    ``policy``'s own action unless the best return beats its own by more than round-off;
    then it takes the action of the best return (the first in action order among equal
    bests).

    On a deterministic domain (gymnasium's classic-control tasks) and with ``horizon`` at
    least the episodes' remaining length, these returns are the exact values ``Q^π(s, a)``,
    and the policy is never worse than ``policy`` (the policy improvement theorem). With
    control noise it improves on the noise-free model only. Each decision costs
    ``n_actions`` episodes of up to ``horizon`` steps of ``policy``: it is a planner for
    evaluation and deployment next to a simulator, not a policy to fit on.

    Parameters
    ----------
    policy : Policy
        The policy to improve, e.g. ``torchdrcpi.fit(...).policy``; its domain is this
        policy's domain.
    horizon : int
        Transitions per rollout (≥ 1), the tested action included: gymnasium's episode
        limit (500 for ``Acrobot-v1``, 200 for ``MountainCar-v0``) makes the returns exact
        for the whole episode.

    Attributes
    ----------
    base : Policy
        ``policy``.
    horizon : int
    domain : Domain
        ``policy.domain``.
    transitions : int
        Transitions simulated so far by all calls (the planning cost; reset it to 0 to
        count a stretch of calls).

    Examples
    --------
    >>> import torchdrcpi
    >>> from torchdrcpi.policies import LookaheadPolicy
    >>> result = torchdrcpi.fit("Acrobot-v1", seed=0)  # doctest: +SKIP
    >>> planner = LookaheadPolicy(result.policy, horizon=500)  # doctest: +SKIP
    """

    def __init__(self, policy: Policy, horizon: int) -> None:
        v.instance(policy, "policy", Policy)
        self.horizon = v.positive_int(horizon, "horizon")
        self.base = policy
        self.domain = policy.domain
        self._quiet = policy.domain.without_noise()
        self.transitions = 0

    def __call__(self, states: Tensor) -> Tensor:
        check_states(states, self.domain)
        return self._choose(states.to(self.domain.dtype))

    def action_values(self, states: Tensor) -> Tensor:
        """The noise-free return of every action followed by :attr:`base`, per state.

        Parameters
        ----------
        states : Tensor
            ``[N, d]`` finite states on the domain's device (any floating dtype; computed
            in the domain's).

        Returns
        -------
        Tensor
            ``[N, n_actions]`` discounted returns over :attr:`horizon` transitions (fewer
            where the episode ends), in the domain's dtype.
        """
        check_states(states, self.domain)
        return self._values(states.to(self.domain.dtype))

    def _values(self, states: Tensor) -> Tensor:
        n, n_actions = states.shape[0], self.domain.n_actions
        # one rollout per (state, action), all in one batch: refuse a batch that cannot fit
        row_bytes = (8 * self.domain.state_dim + 8) * states.element_size() + 64
        sizes = f"the states: each makes {n_actions} rollouts"
        check_rows(n * n_actions, row_bytes, "the planner's rollouts", states.device, sizes)
        first = torch.arange(n_actions, device=states.device).repeat(n)
        with torch.no_grad():
            episodes = simulate(
                self._quiet,
                self.base,
                states.repeat_interleave(n_actions, 0),
                first_actions=first,
                max_steps=self.horizon,
            )
        self.transitions += episodes.transitions
        return episodes.returns.view(n, n_actions)

    def _choose(self, states: Tensor) -> Tensor:
        q = self._values(states)
        with torch.no_grad():
            own = as_actor(self.base)(states).long()
        q_own = q.gather(1, own[:, None])[:, 0]
        best = q.max(1)
        # equal rewards over equal steps sum to bit-equal returns; the margin is for ties
        # that round-off alone breaks
        tol = 4 * torch.finfo(q.dtype).eps * (1.0 + q_own.abs())
        return torch.where(best.values > q_own + tol, best.indices, own)

    def _actor(self) -> Callable[[Tensor], Tensor]:
        return self._choose

    def _describe(self) -> dict[str, Any]:
        return {"base": type(self.base).__name__, "horizon": self.horizon}

    def save(self, path: str | os.PathLike) -> None:
        """Not saved on its own: save :attr:`base` and wrap the loaded policy again.

        A lookahead policy is its base policy and one number, so there is no file format
        for it.

        Parameters
        ----------
        path : str or os.PathLike
            The file that was asked for (named in the message).

        Raises
        ------
        TypeError
            Always, naming what to do instead.
        """
        raise TypeError(
            "a LookaheadPolicy has no file of its own: save its base policy "
            f"(planner.base.save({os.fspath(path)!r})) and build "
            f"LookaheadPolicy(load_policy(path), horizon={self.horizon}) after loading it"
        )
