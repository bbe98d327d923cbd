"""The steps of one improvement attempt: the probes S, Q̂ by rollouts, the training sets by
dominance and the candidate π' (everything but its evaluation), and the attempt's record.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import torch
from torch import Tensor

from torchdrcpi._streams import Streams
from torchdrcpi.acceptance import Judge
from torchdrcpi.boundary import BoundaryProjections, project_support_vectors, sample_directed
from torchdrcpi.config import Config
from torchdrcpi.critic import Truncation, fit_value, visited_targets
from torchdrcpi.domains import Domain
from torchdrcpi.dominance import dominance_masks, preserve_policy, sets_from_masks, training_summary
from torchdrcpi.episodes import simulate, visited_states
from torchdrcpi.evaluation import Evaluation, Stopped
from torchdrcpi.policies import Policy, SVMPolicy
from torchdrcpi.records import AttemptRecord
from torchdrcpi.rollouts import QEstimate, estimate_q_adaptive_many, estimate_q_many
from torchdrcpi.svm import OneVsRestSVC

__all__ = [
    "Attempt",
    "RunContext",
    "attempt",
    "boundary",
    "critic",
    "improve",
    "probes",
    "record",
    "rollouts",
]

Report = Callable[[AttemptRecord], None]


@dataclass(frozen=True)
class RunContext:
    """One run's fixed context: the domain, the parameters, the random streams and perf.

    Attributes
    ----------
    domain : Domain
    config : Config
    streams : Streams
    judge : Judge
        perf(π) and the acceptance test on this run's episodes.
    """

    domain: Domain
    config: Config
    streams: Streams
    judge: Judge

    @classmethod
    def of(cls, domain: Domain, config: Config, seed: int) -> RunContext:
        """The context of the run of ``seed``.

        Parameters
        ----------
        domain : Domain
        config : Config
        seed : int

        Returns
        -------
        RunContext
        """
        streams = Streams(seed, domain.device)
        return cls(domain, config, streams, Judge(domain, config, streams))


@dataclass
class Attempt:
    """One attempt's probes and, once run, what it produced (before acceptance)."""

    number: int
    kind: str
    states: Tensor
    estimate: QEstimate | None = None
    sizes: list[tuple[int, int]] = field(default_factory=list)
    candidate: SVMPolicy | None = None
    probe_steps: int = 0  # transitions spent finding the probes (visited states)

    @property
    def q(self) -> QEstimate:
        """QEstimate: the attempt's Q̂ (once :func:`rollouts` ran)."""
        assert self.estimate is not None, "rollouts() runs before this"
        return self.estimate


def boundary(ctx: RunContext, policy: Policy) -> BoundaryProjections | None:
    """DRCPI after π0: projections of π_k's support vectors (once per iteration), else None.

    Parameters
    ----------
    ctx : RunContext
    policy : Policy

    Returns
    -------
    BoundaryProjections or None
    """
    if ctx.config.algorithm == "drcpi" and isinstance(policy, SVMPolicy):
        return project_support_vectors(policy.classifier)
    return None


def critic(ctx: RunContext, policy: Policy, iteration: int) -> tuple[Truncation | None, int]:
    """With ``config.critic``: V̂ of π_k fitted on the returns of ``critic_starts`` episodes
    of π_k (each ``critic_horizon`` steps at most, under the domain's noise), as the
    truncation of this iteration's rollouts. With ``critic_targets="box"`` the episodes
    start uniform in the box and each gives its start's return; with ``"visited"`` they
    start from D and give the states they visit every ``critic_steps`` steps
    (:func:`~torchdrcpi.critic.visited_targets`); ``"both"`` runs both sets (twice the
    episodes) and fits one V̂ to all their targets.

    Parameters
    ----------
    ctx : RunContext
    policy : Policy
        π_k.
    iteration : int

    Returns
    -------
    truncation : Truncation or None
        None without a critic.
    transitions : int
        What its episodes simulated.
    """
    c, dom = ctx.config.critic_settings, ctx.domain
    if not c.critic:
        return None, 0
    gen = ctx.streams.generator("critic", iteration)
    horizon = c.critic_horizon or ctx.config.evaluation_steps
    states: list[Tensor] = []
    returns: list[Tensor] = []
    transitions = 0
    if c.critic_targets in ("box", "both"):
        starts = dom.sample_uniform(c.critic_starts, gen)
        episodes = simulate(dom, policy, starts, max_steps=horizon, generator=gen)
        states.append(starts)
        returns.append(episodes.returns)
        transitions += episodes.transitions
    if c.critic_targets in ("visited", "both"):
        starts = dom.sample_initial(c.critic_starts, gen)
        found = visited_targets(
            dom, policy, starts, max_steps=horizon, every=c.critic_steps, generator=gen
        )
        states.append(found.states)
        returns.append(found.returns)
        transitions += found.transitions
    value = fit_value(
        dom.scale(torch.cat(states)),
        torch.cat(returns),
        landmarks=c.critic_landmarks,
        gamma=c.critic_gamma,
        ridge=c.critic_ridge,
        generator=gen,
    )
    return Truncation(value, c.critic_steps), transitions


def probes(
    ctx: RunContext,
    policy: Policy,
    iteration: int,
    number: int,
    projections: BoundaryProjections | None,
) -> Attempt:
    """S: uniform (RCPI; DRCPI's first iteration) or directed around π_k's boundaries.

    Parameters
    ----------
    ctx : RunContext
    policy : Policy
        π_k.
    iteration, number : int
        The iteration and the attempt (1..L; restarts continue after L).
    projections : BoundaryProjections or None
        π_k's boundary (DRCPI after π0).

    Returns
    -------
    Attempt
    """
    c = ctx.config
    if number > c.attempts:  # a restart: the iteration's L attempts failed
        return _uniform(ctx, policy, iteration, number, "uniform-restart")
    if projections is not None and number > c.attempts - c.recovery_attempts:
        # recovery: a directed iteration's last attempts probe uniformly (only reached
        # when the directed attempts before them failed)
        return _uniform(ctx, policy, iteration, number, "uniform-recovery")
    if projections is not None and len(projections) > 0:
        gen = ctx.streams.generator("directed", iteration, number, cpu=True)
        z = sample_directed(projections, c.n_directed, gen, out_of_box=c.out_of_box)
        states = ctx.domain.unscale(z.to(device=ctx.domain.device, dtype=ctx.domain.dtype))
        return Attempt(number, "directed", states)
    kind = "uniform" if projections is None else "uniform-fallback"
    return _uniform(ctx, policy, iteration, number, kind)


def _uniform(ctx: RunContext, policy: Policy, iteration: int, number: int, kind: str) -> Attempt:
    """U probes, uniform over the box; after π0, ``visited_fraction`` of them from the
    states π_k visits from D (each part from its own stream)."""
    c, dom = ctx.config, ctx.domain
    n_visited = round(c.visited_fraction * c.n_uniform) if isinstance(policy, SVMPolicy) else 0
    gen = ctx.streams.generator("probes", iteration, number)
    states = dom.sample_uniform(c.n_uniform - n_visited, gen)
    if n_visited == 0:
        return Attempt(number, kind, states)
    visited = visited_states(
        dom,
        policy,
        n_visited,
        episodes=c.evaluation_episodes,
        max_steps=c.evaluation_steps,
        generator=ctx.streams.generator("visited", iteration, number),
    )
    both = torch.cat([visited.states, states])
    return Attempt(number, kind, both, probe_steps=visited.transitions)


def rollouts(
    ctx: RunContext,
    policy: Policy,
    attempts: list[Attempt],
    iteration: int,
    truncation: Truncation | None = None,
) -> None:
    """Q̂ for the probes of ``attempts``, in one batch, each on its own noise stream.

    Parameters
    ----------
    ctx : RunContext
    policy : Policy
        π_k, followed after each rollout's first action(s).
    attempts : list of Attempt
        Their ``estimate`` is set.
    iteration : int
    truncation : Truncation, optional
        The iteration's critic (see :func:`critic`).
    """
    r, labels = ctx.config.rollout, ctx.config.labels

    def stream(j: int, *round_: int) -> torch.Generator:
        return ctx.streams.generator("simulation", iteration, attempts[j].number, *round_)

    estimate: Callable[..., list[QEstimate]]
    gens: Any
    extra: dict[str, Any] = {}
    if r.rollouts == "adaptive":
        # a stream per attempt and round, keyed apart from fixed-K streams by the round
        estimate, gens = estimate_q_adaptive_many, lambda j, k: stream(j, k + 1)
        extra = dict(
            labels.rule,
            round_size=r.round_size,
            delta=r.confidence_delta,
            resolution=r.tie_resolution,
        )
    else:
        estimate, gens = estimate_q_many, [stream(j) for j in range(len(attempts))]
    states = [a.states for a in attempts]
    estimates = estimate(
        ctx.domain,
        policy,
        states,
        r.n_rollouts,
        r.horizon,
        gens,
        crn=r.crn,
        noise_free_trials=r.noise_free_trials,
        first_action_steps=r.first_action_steps,
        truncation=truncation,
        **extra,
    )
    for a, est in zip(attempts, estimates, strict=True):
        a.estimate = est


def improve(ctx: RunContext, attempt: Attempt, policy: Policy) -> None:
    """Training sets by dominance, then the one-vs-rest SVM candidate π' (``attempt``'s
    ``sizes`` and ``candidate``; no candidate when the probes gave no training data).

    Parameters
    ----------
    ctx : RunContext
    attempt : Attempt
        With its Q̂.
    policy : Policy
        π_k.
    """
    labels, dom, est = ctx.config.labels, ctx.domain, attempt.q
    if est.decision is not None:  # adaptive allocation decided the labels
        positive, negative = est.decision.positive, est.decision.negative
    else:
        positive, negative = dominance_masks(
            est.q, q_std=est.std, n_rollouts=ctx.config.n_rollouts, **labels.rule
        )
    if labels.preserve_policy and isinstance(policy, SVMPolicy):  # not π0's random grid
        positive, negative = preserve_policy(positive, negative, policy(attempt.states))
    sets = sets_from_masks(attempt.states, positive, negative)
    attempt.sizes = training_summary(sets)
    if any(len(s) for s in sets):
        clf = OneVsRestSVC(**ctx.config.svm.params, device=dom.device, dtype=dom.dtype)
        clf.fit([(dom.scale(s.states), s.labels) for s in sets])
        attempt.candidate = SVMPolicy(dom, clf)


def attempt(
    ctx: RunContext,
    policy: Policy,
    iteration: int,
    number: int,
    projections: BoundaryProjections | None,
    truncation: Truncation | None = None,
) -> Attempt:
    """Probes, rollouts and the candidate of one attempt (no evaluation).

    Parameters
    ----------
    ctx : RunContext
    policy : Policy
    iteration, number : int
    projections : BoundaryProjections or None
    truncation : Truncation, optional
        The iteration's critic.

    Returns
    -------
    Attempt
    """
    one = probes(ctx, policy, iteration, number, projections)
    rollouts(ctx, policy, [one], iteration, truncation)
    improve(ctx, one, policy)
    return one


def record(
    attempt: Attempt,
    iteration: int,
    evaluation: Evaluation | Stopped | None,
    accepted: bool,
    seconds: float,
    projections: BoundaryProjections | None,
) -> AttemptRecord:
    """What ``attempt`` did, as the history keeps it.

    Parameters
    ----------
    attempt : Attempt
    iteration : int
    evaluation : Evaluation, Stopped or None
        Its candidate's perf (Stopped: rejected early; None: no candidate).
    accepted : bool
    seconds : float
    projections : BoundaryProjections or None
        π_k's boundary, kept with directed attempts.

    Returns
    -------
    AttemptRecord
    """
    cand, est = attempt.candidate, attempt.q
    stopped = evaluation if isinstance(evaluation, Stopped) else None
    finished = evaluation if isinstance(evaluation, Evaluation) else None
    if stopped is not None:
        evaluation_steps = stopped.steps
    else:
        evaluation_steps = finished.total_steps if finished is not None else 0
    return AttemptRecord(
        iteration=iteration,
        attempt=attempt.number,
        probe_kind=attempt.kind,
        probe_states=attempt.states,
        training_sizes=attempt.sizes,
        support_vectors=cand.n_support_vectors if cand else [],
        evaluation=finished,
        accepted=accepted,
        rollouts=est.rollouts,
        simulation_steps=est.simulation_steps + attempt.probe_steps,
        evaluation_steps=evaluation_steps,
        seconds=seconds,
        boundary=projections if attempt.kind == "directed" else None,
        candidate=cand,
        rejected_at=stopped.step if stopped else None,
    )
