"""Batched Monte-Carlo estimation of Q̂π(s, a).

All n × ``|A|`` × K trajectories advance as one batch of the episode engine
(:func:`torchdrcpi.episodes.simulate`): the first action is forced, then the policy acts
on every live trajectory in a single call per step. :func:`estimate_q_many` runs the
probe sets of several improvement attempts in the same batch, each with its own noise
stream, so every attempt gets exactly the numbers it would get alone.

Two additions beyond the paper's fixed K:

*Common random numbers across actions* (``crn=True``): rollout k of every action from one
state reads the same noise row, so the gaps between actions, which dominance compares, are
estimated from paired samples. Different states and different trials keep independent
noise.

*Adaptive allocation* (:func:`estimate_q_adaptive_many`): rollouts run in rounds over all
still undecided states of all attempts in one batch; after each round
:func:`torchdrcpi.dominance.sequential_decision` retires the states whose labels are
decided (one action confidently better, or every action tied) and the rest get another
round, up to K rollouts. A round draws its noise from a stream of its own (per attempt and
round) indexed by (state, action, trial) — or (state, trial) with CRN — whichever states
are still live, so a trajectory's noise never depends on the batching.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from torchdrcpi import _validate as v
from torchdrcpi._profile import labelled
from torchdrcpi.critic import Truncation
from torchdrcpi.domains import Domain
from torchdrcpi.dominance import (
    DEFAULT_EPSILON,
    DEFAULT_Z,
    UNDECIDED,
    Decision,
    sequential_decision,
)
from torchdrcpi.episodes import NoiseStreams, simulate
from torchdrcpi.policies import Policy

__all__ = [
    "QEstimate",
    "estimate_q",
    "estimate_q_adaptive_many",
    "estimate_q_many",
]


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
    counts : Tensor or None
        ``[n]`` rollouts per action of each state (adaptive allocation; None: all K).
    decision : Decision or None
        The labels adaptive allocation decided (None with fixed K: the dominance rule of
        the run decides from ``q``).
    """

    q: Tensor
    std: Tensor
    rollouts: int
    simulation_steps: int
    counts: Tensor | None = None
    decision: Decision | None = None


def _check_counts(
    n_rollouts: int, horizon: int, rollouts_name: str = "n_rollouts"
) -> tuple[int, int]:
    """``(n_rollouts, horizon)`` as Python ints, each ``>= 1``."""
    return v.positive_int(n_rollouts, rollouts_name), v.positive_int(horizon, "horizon")


def estimate_q(
    domain: Domain,
    policy: Policy,
    states: Tensor,
    n_rollouts: int,
    horizon: int,
    generator: torch.Generator | None = None,
    *,
    first_action_steps: int = 1,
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
    first_action_steps : int
        Transitions of every rollout that take the action under test before ``policy``
        acts, in [1, H]: 1 (the paper's) tests one action; more test holding it.

    Returns
    -------
    QEstimate
    """
    return estimate_q_many(
        domain,
        policy,
        [states],
        n_rollouts,
        horizon,
        [generator],
        first_action_steps=first_action_steps,
    )[0]


@labelled("rollouts")
def estimate_q_many(
    domain: Domain,
    policy: Policy,
    states: Sequence[Tensor],
    n_rollouts: int,
    horizon: int,
    generators: Sequence[torch.Generator | None],
    *,
    crn: bool = False,
    noise_free_trials: int = 0,
    first_action_steps: int = 1,
    truncation: Truncation | None = None,
) -> list[QEstimate]:
    """:func:`estimate_q` for several probe sets at once, one noise stream each.

    Parameters
    ----------
    domain, policy, n_rollouts, horizon, first_action_steps :
        As for :func:`estimate_q`.
    states : sequence of Tensor
        One ``[n_j, d]`` probe set per attempt.
    generators : sequence of torch.Generator or None
        One noise source per probe set; set ``j`` gets the same numbers as
        ``estimate_q(..., states[j], ..., generators[j])`` would.
    crn : bool
        Common random numbers across actions: trajectory (state, action, trial) reads
        noise row (state, trial) of its set's stream.
    noise_free_trials : int
        The first ``noise_free_trials`` of the K trials of every (state, action) run without
        control noise, so Q̂ also sees the dynamics where nothing shakes the system (the
        other trials read the same rows as without them).
    truncation : Truncation, optional
        A critic: every rollout runs ``truncation.steps`` transitions (at most H, at least
        ``first_action_steps``) and adds γ^m V̂(s_m) where it did not terminate.

    Returns
    -------
    list of QEstimate
        One per probe set, in order.
    """
    n_rollouts, horizon = _check_counts(n_rollouts, horizon)
    first_action_steps = _check_hold(first_action_steps, horizon)
    length = _length(truncation, horizon, first_action_steps)
    noise_free_trials = _check_quiet(noise_free_trials, n_rollouts)
    _check_sets(domain, states, generators)
    A, K = domain.n_actions, int(n_rollouts)
    device = domain.device
    sizes = [int(s.shape[0]) * A * K for s in states]
    # Trajectory index within a probe set = (state * |A| + action) * K + trial.
    start = torch.cat([s.repeat_interleave(A * K, dim=0) for s in states])
    first = torch.cat(
        [torch.arange(A, device=device).repeat_interleave(K).repeat(s.shape[0]) for s in states]
    )
    if crn:
        rows, row_sizes, offset = [], [], 0
        for s in states:
            n = int(s.shape[0])
            idx = torch.arange(n * A * K, device=device)
            rows.append(offset + (idx // (A * K)) * K + idx % K)  # (state, trial)
            row_sizes.append(n * K)
            offset += n * K
        noise = NoiseStreams(list(generators), row_sizes, torch.cat(rows))
    else:
        noise = NoiseStreams(list(generators), sizes, torch.arange(sum(sizes), device=device))
    if noise_free_trials:
        trial = torch.cat([torch.arange(n * A * K, device=device) % K for n in _sizes_of(states)])
        noise = _quiet(noise, trial < noise_free_trials)
    ep = simulate(
        domain,
        policy,
        start,
        first_actions=first,
        first_action_steps=first_action_steps,
        max_steps=length,
        noise=noise,
        final_states=truncation is not None,
    )
    all_returns = ep.returns if truncation is None else truncation.returns(domain, ep)
    out, offset = [], 0
    for s, size in zip(states, sizes, strict=True):
        returns = all_returns[offset : offset + size].view(s.shape[0], A, K)
        steps = int(ep.lengths[offset : offset + size].sum())
        std = returns.std(dim=2) if K > 1 else torch.zeros_like(returns[..., 0])
        out.append(QEstimate(returns.mean(dim=2), std, size, steps))
        offset += size
    return out


def _length(truncation: Truncation | None, horizon: int, hold: int) -> int:
    """The rollouts' length: H, or the critic's m in [``hold``, H]."""
    if truncation is None:
        return horizon
    return v.integer(truncation.steps, "critic_steps", low=hold, high=horizon)


def _sizes_of(states: Sequence[Tensor]) -> list[int]:
    """Rows of each probe set."""
    return [int(s.shape[0]) for s in states]


def _check_hold(m: int, horizon: int) -> int:
    """``first_action_steps`` as a Python int in ``[1, horizon]``."""
    return v.integer(m, "first_action_steps", low=1, high=horizon)


def _check_quiet(n: int, k: int) -> int:
    """``noise_free_trials`` as a Python int in ``[0, k)`` (k: the trials of a batch)."""
    return v.integer(n, "noise_free_trials", low=0, high=k - 1)


def _quiet(noise: NoiseStreams, mask: Tensor) -> NoiseStreams:
    """The same streams, with the episodes of ``mask`` reading the zero row."""
    zero = torch.full_like(noise.rows, sum(noise.sizes))
    return NoiseStreams(noise.generators, noise.sizes, torch.where(mask, zero, noise.rows), True)


def _check_sets(domain: Domain, states: Sequence[Tensor], generators: Sequence) -> None:
    if len(states) == 0 or len(states) != len(generators):
        raise ValueError("need one generator per probe set, and at least one probe set")
    for s in states:
        if not isinstance(s, Tensor) or s.ndim != 2 or s.shape[1] != domain.state_dim:
            got = tuple(s.shape) if isinstance(s, Tensor) else type(s).__name__
            raise ValueError(f"states must have shape [n, {domain.state_dim}], got {got}")


@labelled("rollouts")
def estimate_q_adaptive_many(
    domain: Domain,
    policy: Policy,
    states: Sequence[Tensor],
    max_rollouts: int,
    horizon: int,
    generators: Callable[[int, int], torch.Generator | None],
    *,
    round_size: int = 10,
    crn: bool = False,
    rule: str = "relative",
    epsilon: float = DEFAULT_EPSILON,
    delta: float = 0.05,
    resolution: float = 0.01,
    z: float = DEFAULT_Z,
    noise_free_trials: int = 0,
    first_action_steps: int = 1,
    truncation: Truncation | None = None,
) -> list[QEstimate]:
    """Q̂ with adaptive allocation: rollouts in rounds until each state's labels are decided.

    Round r simulates ``round_size`` more rollouts of every action from every live state of
    every probe set, all in one batch; then :func:`~torchdrcpi.dominance.sequential_decision`
    retires the decided states. A state gets at most ``max_rollouts`` rollouts per action
    (rounded up to whole rounds).

    Parameters
    ----------
    domain, policy, horizon, first_action_steps :
        As for :func:`estimate_q`.
    states : sequence of Tensor
        One ``[n_j, d]`` probe set per attempt.
    max_rollouts : int
        K_max, the per-(state, action) budget.
    generators : callable
        ``generators(j, r)`` is the noise source of probe set ``j`` in round ``r`` (from 0);
        it is called once per set and round that has live states.
    round_size : int
        Rollouts per (state, action) and round.
    crn : bool
        Common random numbers across actions (and paired confidence bounds).
    rule, epsilon, delta, resolution, z :
        The decision rule's parameters (:func:`~torchdrcpi.dominance.sequential_decision`;
        ``z`` is the statistical rule's number of standard errors for out-of-budget states).
    noise_free_trials : int
        The first ``noise_free_trials`` trials of every round run without control noise
        (see :func:`estimate_q_many`).
    truncation : Truncation, optional
        A critic (see :func:`estimate_q_many`).

    Returns
    -------
    list of QEstimate
        One per probe set; ``q``/``std`` from each state's own rollouts, ``counts`` and
        ``decision`` filled in.
    """
    max_rollouts, horizon = _check_counts(max_rollouts, horizon)
    round_size, _ = _check_counts(round_size, horizon, "round_size")
    first_action_steps = _check_hold(first_action_steps, horizon)
    length = _length(truncation, horizon, first_action_steps)
    noise_free_trials = _check_quiet(noise_free_trials, round_size)
    _check_sets(domain, states, list(range(len(states))))
    A, R = domain.n_actions, int(round_size)
    n_rounds = -(-int(max_rollouts) // R)
    device, dtype = domain.device, domain.dtype
    sizes = [int(s.shape[0]) for s in states]
    tables = [torch.zeros(n, A, n_rounds * R, dtype=dtype, device=device) for n in sizes]
    counts = [torch.zeros(n, dtype=torch.long, device=device) for n in sizes]
    live = [torch.ones(n, dtype=torch.bool, device=device) for n in sizes]
    empty = torch.zeros(0, dtype=torch.long, device=device)
    decisions = [_merge(None, empty, None, n, A, device) for n in sizes]
    steps = [0] * len(states)
    for r in range(n_rounds):
        sets = [j for j in range(len(states)) if bool(live[j].any())]
        if not sets:
            break
        gens, row_sizes, rows, start, first, owners = [], [], [], [], [], []
        offset = 0
        for j in sets:
            idx = live[j].nonzero().squeeze(1)  # live states of set j
            m = int(idx.shape[0])
            # (state, action, trial) in the round, as for fixed K; noise rows by original state
            st = idx.repeat_interleave(A * R)
            act = torch.arange(A, device=device).repeat_interleave(R).repeat(m)
            tr = torch.arange(R, device=device).repeat(A * m)
            if crn:
                rows.append(offset + st * R + tr)
                row_sizes.append(sizes[j] * R)
            else:
                rows.append(offset + (st * A + act) * R + tr)
                row_sizes.append(sizes[j] * A * R)
            offset += row_sizes[-1]
            gens.append(generators(j, r))
            start.append(states[j].index_select(0, st))
            first.append(act)
            owners.append((j, idx, m))
        noise = NoiseStreams(gens, row_sizes, torch.cat(rows))
        if noise_free_trials:
            trials = torch.arange(R, device=device).repeat(A * sum(m for _, _, m in owners))
            noise = _quiet(noise, trials < noise_free_trials)
        ep = simulate(
            domain,
            policy,
            torch.cat(start),
            first_actions=torch.cat(first),
            first_action_steps=first_action_steps,
            max_steps=length,
            noise=noise,
            final_states=truncation is not None,
        )
        round_returns = ep.returns if truncation is None else truncation.returns(domain, ep)
        pos = 0
        for j, idx, m in owners:
            size = m * A * R
            ret = round_returns[pos : pos + size].view(m, A, R)
            steps[j] += int(ep.lengths[pos : pos + size].sum())
            pos += size
            tables[j][idx, :, r * R : (r + 1) * R] = ret
            counts[j][idx] += R
            k = (r + 1) * R
            d = sequential_decision(
                tables[j][idx, :, :k],
                rule=rule,
                epsilon=epsilon,
                delta=delta,
                resolution=resolution,
                n_rounds=n_rounds,
                budget_spent=r + 1 == n_rounds,
                paired=crn,
                z=z,
            )
            decisions[j] = _merge(decisions[j], idx, d, sizes[j], A, device)
            live[j][idx] = d.live
    out = []
    for j in range(len(sizes)):
        count = counts[j]
        mask = torch.arange(n_rounds * R, device=device)[None, :] < count[:, None]  # [n, K]
        tab = tables[j]
        kk = count.clamp_min(1).to(dtype)[:, None]
        q = (tab * mask[:, None, :]).sum(2) / kk
        var = ((tab - q[..., None]).square() * mask[:, None, :]).sum(2) / (kk - 1).clamp_min(1)
        rollouts = int(count.sum()) * A
        out.append(
            QEstimate(q, var.sqrt(), rollouts, steps[j], counts=count, decision=decisions[j])
        )
    return out


def _merge(previous: Decision | None, idx: Tensor, d: Decision | None, n: int, A: int, device):
    """Write one round's decisions for the states ``idx`` into the set's running decision."""
    if previous is None:
        status = torch.full((n,), UNDECIDED, dtype=torch.long, device=device)
        positive = torch.zeros(n, A, dtype=torch.bool, device=device)
        negative = torch.zeros(n, A, dtype=torch.bool, device=device)
    else:
        status = previous.status.clone()
        positive, negative = previous.positive.clone(), previous.negative.clone()
    if d is not None:
        status[idx], positive[idx], negative[idx] = d.status, d.positive, d.negative
    return Decision(status, positive, negative)
