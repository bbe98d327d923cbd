"""A critic for the rollouts: V̂^π by kernel ridge regression on landmarks.

A rollout of H steps carries nothing beyond H: where the goal is further away every
action's Q̂ ties, and where it is near a rollout's return is one noisy sample of a long
sum. DPI-Critic (Gabillon, Lazaric, Ghavamzadeh & Scherrer, *Classification-based Policy
Iteration with a Critic*, ICML 2011) truncates each rollout at m steps and adds the
critic's value of the state it reached::

    Q̂(s, a) = (1/K) Σ_k [ Σ_{t<m} γ^t r_t^k + γ^m V̂^π(s_m^k) ]      (0 at a terminal)

trading the rollouts' variance for the critic's bias. :func:`fit_value` fits V̂ by ridge
regression on the features ``φ(s) = k(s, landmarks)`` of the package's RBF kernel, with
landmarks drawn from the training states: the cost is linear in the number of targets
(``n · m`` kernel values and an ``m × m`` solve), so 10⁴–10⁶ targets fit in a second, and
everything stays on the data's device and dtype.

Its targets (``critic_targets``) are the returns of episodes from states uniform in the
box (``"box"``); or, by :func:`visited_targets`, the states π visits along its episodes
from D every m steps with their returns to go (``"visited"``); or both (``"both"``). V̂
is asked about the states m-step rollouts from visited probes end in, and a fit on box
states can miss them (on Acrobot-v1 box states reach the goal in a few steps, the
visited ones do not).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch
from torch import Tensor

from torchdrcpi import _validate as v
from torchdrcpi.svm.kernels import rbf_kernel

if TYPE_CHECKING:
    from torchdrcpi.domains import Domain
    from torchdrcpi.episodes import Episodes

__all__ = ["Targets", "Truncation", "ValueFunction", "fit_value", "visited_targets"]


@dataclass(frozen=True)
class ValueFunction:
    """V̂(z) = bias + Σ_j w_j exp(−γ ‖z − c_j‖²), on scaled states z ∈ [−1, 1]^d.

    Attributes
    ----------
    landmarks : Tensor
        ``[m, d]`` the landmarks c_j (scaled states).
    weights : Tensor
        ``[m]`` w.
    bias : Tensor
        ``[]`` the targets' mean.
    gamma : float
        The RBF width γ.
    """

    landmarks: Tensor
    weights: Tensor
    bias: Tensor
    gamma: float

    def __call__(self, z: Tensor) -> Tensor:
        """V̂ of scaled states.

        Parameters
        ----------
        z : Tensor
            ``[n, d]`` scaled states.

        Returns
        -------
        Tensor
            ``[n]`` values, in the landmarks' dtype.
        """
        if z.shape[0] == 0:
            return z.new_zeros(0)
        return self.bias + rbf_kernel(z, self.landmarks, self.gamma) @ self.weights


def fit_value(
    z: Tensor,
    targets: Tensor,
    *,
    landmarks: int = 500,
    gamma: float = 1.0,
    ridge: float = 1e-3,
    generator: torch.Generator | None = None,
) -> ValueFunction:
    """Fit V̂ to ``targets`` at the scaled states ``z`` by ridge regression on kernel
    features at landmarks.

    Minimises ``(1/n) Σ_i (V̂(z_i) − y_i)² + ridge · ‖w‖²`` over the weights w, the bias
    being the targets' mean: ``w = (ΦᵀΦ/n + ridge·I)⁻¹ Φᵀ(y − ȳ)/n`` with
    ``Φ_ij = exp(−γ‖z_i − c_j‖²)``.

    Parameters
    ----------
    z : Tensor
        ``[n, d]`` scaled training states.
    targets : Tensor
        ``[n]`` their returns.
    landmarks : int
        m ≥ 1: the landmarks are m of the training states drawn without replacement (all
        of them when there are fewer).
    gamma : float
        The RBF width, > 0.
    ridge : float
        The regularisation, > 0.
    generator : torch.Generator, optional
        Draws the landmarks (on the CPU or the data's device).

    Returns
    -------
    ValueFunction
    """
    m = v.positive_int(landmarks, "landmarks")
    gamma = v.real(gamma, "gamma", low=0.0, low_open=True)
    ridge = v.real(ridge, "ridge", low=0.0, low_open=True)
    if z.ndim != 2 or targets.shape != (z.shape[0],) or z.shape[0] == 0:
        raise ValueError(
            f"z must be [n, d] with n >= 1 and targets [n], got {tuple(z.shape)} and "
            f"{tuple(targets.shape)}"
        )
    targets = targets.to(z.dtype)
    n = z.shape[0]
    if n <= m:
        centres = z
    else:
        device = generator.device if generator is not None else z.device
        pick = torch.randperm(n, generator=generator, device=device)[:m].to(z.device)
        centres = z[pick]
    phi = rbf_kernel(z, centres, gamma)  # [n, m]
    bias = targets.mean()
    gram = phi.T @ phi / n
    gram.diagonal().add_(ridge)
    rhs = phi.T @ (targets - bias) / n
    weights = torch.linalg.solve(gram, rhs)
    return ValueFunction(centres, weights, bias, gamma)


@dataclass(frozen=True)
class Targets:
    """What :func:`visited_targets` returns.

    Attributes
    ----------
    states : Tensor
        ``[n, d]`` raw states.
    returns : Tensor
        ``[n]`` their discounted returns to the end of their episodes.
    transitions : int
        Transitions simulated.
    """

    states: Tensor
    returns: Tensor
    transitions: int


def visited_targets(
    domain: Domain,
    policy: Callable[[Tensor], Tensor],
    starts: Tensor,
    *,
    max_steps: int,
    every: int,
    generator: torch.Generator | None = None,
) -> Targets:
    """The states episodes of ``policy`` are in every ``every`` steps, with their returns
    to go: the critic's targets where it is queried.

    One episode from every row of ``starts`` runs at most ``max_steps`` transitions under
    the domain's noise; the state at every step t ∈ {0, every, 2·every, ...} with
    t ≤ ``max_steps`` // 2 that has not terminated is a target, and its return is
    ``Σ_{u ≥ t} γ^(u−t) r_u`` to the episode's end (at least ``max_steps`` // 2 steps on, so
    a cut episode's target misses at most γ^(max_steps/2) of its value).

    Parameters
    ----------
    domain : Domain
        The simulator; its ``gamma`` discounts.
    policy : callable
        Raw states ``[n, d]`` -> action indices ``[n]``.
    starts : Tensor
        ``[N, d]`` start states (e.g. from D).
    max_steps : int
        ≥ 1.
    every : int
        ≥ 1: the steps between two targets of an episode (the critic's m).
    generator : torch.Generator, optional
        The noise source.

    Returns
    -------
    Targets
    """
    max_steps = v.positive_int(max_steps, "max_steps", high=None)
    every = v.positive_int(every, "every", high=None)
    domain.check_states(starts)
    domain.check_generator(generator)
    n = starts.shape[0]
    if n == 0:
        raise ValueError("visited_targets needs at least one start state")
    s, alive = starts.clone(), torch.ones(n, dtype=torch.bool, device=starts.device)
    rewards: list[Tensor] = []
    seen: dict[int, tuple[Tensor, Tensor]] = {}  # step -> (states, running)
    transitions = 0
    with torch.no_grad():
        for t in range(max_steps):
            if t % every == 0 and t <= max_steps // 2:
                seen[t] = (s, alive)
            rows = alive.nonzero().squeeze(1)
            if rows.numel() == 0:
                break
            transitions += rows.numel()
            now = s[rows]
            nxt, r, term = domain.step(now, policy(now).long(), generator, validate=False)
            rewards.append(torch.zeros(n, dtype=r.dtype, device=r.device).index_copy_(0, rows, r))
            s = s.index_copy(0, rows, nxt)
            alive = alive.index_copy(0, rows, ~term)
        # returns to go, backwards: G_t = r_t + γ G_{t+1}
        to_go = torch.zeros(n, dtype=starts.dtype, device=starts.device)
        states, returns = [], []
        for t in range(len(rewards) - 1, -1, -1):
            to_go = rewards[t] + domain.gamma * to_go
            if t in seen:
                at, running = seen[t]
                states.append(at[running])
                returns.append(to_go[running])
    return Targets(torch.cat(states), torch.cat(returns), transitions)


@dataclass(frozen=True)
class Truncation:
    """Rollouts cut at ``steps`` transitions and valued beyond by a critic.

    Attributes
    ----------
    value : callable
        V̂ of scaled states ``[n, d]`` -> ``[n]`` (a :class:`ValueFunction`).
    steps : int
        m: the rollouts' length.
    """

    value: Callable[[Tensor], Tensor]
    steps: int

    def returns(self, domain: Domain, episodes: Episodes) -> Tensor:
        """The rollouts' returns with γ^m V̂(s_m) added where an episode was cut at m
        (nothing where it terminated earlier).

        Parameters
        ----------
        domain : Domain
            Its ``gamma`` and its scaling.
        episodes : Episodes
            From ``simulate(..., max_steps=steps, final_states=True)``.

        Returns
        -------
        Tensor
            ``[N]`` in the domain's dtype.
        """
        if episodes.final_states is None:
            raise ValueError("the rollouts must keep their final states (final_states=True)")
        cut = ~episodes.terminated
        tail = torch.zeros_like(episodes.returns)
        if bool(cut.any()):
            z = domain.scale(episodes.final_states[cut])
            tail[cut] = self.value(z).to(tail.dtype)
        return episodes.returns + domain.gamma**self.steps * tail
