"""Batched attempts: the L attempts of an iteration rolled out and evaluated as one batch.

The attempts of one iteration depend only on π_k, so they can run together: the probes,
rollouts and candidates of all of them, then one evaluation loop for all candidates, then
the first improving attempt *in attempt order* is accepted, exactly as the sequential
reference (:func:`torchdrcpi.algorithms.attempts_one_by_one`) would. Each attempt draws
from its own random streams, so the outcome does not depend on the batching; what the
batch did beyond the sequential definition (the attempts after the accepted one) is
counted apart. :func:`schedule` decides which attempts run together
(``Config.batch_attempts``), and :func:`estimate_memory` sizes a run from the same rule.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import torch

from torchdrcpi import _attempt as step
from torchdrcpi._attempt import Attempt, Report, RunContext
from torchdrcpi.acceptance import StopRule
from torchdrcpi.boundary import BoundaryProjections
from torchdrcpi.config import Config
from torchdrcpi.critic import Truncation
from torchdrcpi.domains import Domain
from torchdrcpi.evaluation import Evaluation, Stopped
from torchdrcpi.policies import Policy
from torchdrcpi.records import AttemptRecord, WorkCount

__all__ = [
    "AttemptGroup",
    "GroupOutcome",
    "auto_directed_batch",
    "estimate_memory",
    "run_batched",
    "schedule",
]


@dataclass(frozen=True)
class AttemptGroup:
    """Attempts of an iteration that run together.

    Attributes
    ----------
    numbers : tuple of int
        Their attempt numbers, in order (1..L; restarts continue after L).
    batched : bool
        One batch (probes, rollouts, then all candidates in one evaluation loop), or one by
        one, stopping at the first improving attempt.
    with_final : bool
        A batched group that is the iteration's last also evaluates π_k on fresh episodes
        (its final evaluation, in case no attempt improves).
    """

    numbers: tuple[int, ...]
    batched: bool = False
    with_final: bool = False


@dataclass(frozen=True)
class GroupOutcome:
    """What a group of attempts did.

    Attributes
    ----------
    records : list of AttemptRecord
        Its attempts as the sequential definition runs them (up to the accepted one).
    accepted : AttemptRecord or None
        The first improving attempt; None when none improved.
    final : Evaluation or None
        π_k on fresh episodes, when it was evaluated alongside the candidates and no
        attempt improved.
    extra : WorkCount
        Work beyond the sequential definition's (batched groups only).
    """

    records: list[AttemptRecord]
    accepted: AttemptRecord | None
    final: Evaluation | None = None
    extra: WorkCount = field(default_factory=WorkCount)


def auto_directed_batch(config: Config) -> int:
    """How many of an iteration's directed attempts ``batch_attempts="auto"`` rolls out
    together: all L − recovery_attempts when their probe sets are together no larger than
    one uniform set (L·M ≤ U), else 1.

    Parameters
    ----------
    config : Config

    Returns
    -------
    int
    """
    n_directed = config.attempts - config.recovery_attempts
    return n_directed if n_directed * config.n_directed <= config.n_uniform else 1


def schedule(config: Config, boundary: BoundaryProjections | None) -> list[AttemptGroup]:
    """The L attempts of an iteration as groups, in attempt order.

    See ``Config.batch_attempts``: ``True`` batches all L attempts, ``False`` none. ``"auto"``
    batches the directed attempts of an iteration when their probe sets together are no
    larger than one uniform set (L·M ≤ U) — speculating on the later attempts is then cheap
    and saves an evaluation loop per attempt — and runs uniform and recovery attempts (U
    states each) one by one.

    Parameters
    ----------
    config : Config
    boundary : BoundaryProjections or None
        π_k's boundary projections (DRCPI after π0), or None.

    Returns
    -------
    list of AttemptGroup
    """
    numbers = tuple(range(1, config.attempts + 1))
    if config.batch_attempts is True:
        return [AttemptGroup(numbers, batched=True, with_final=True)]
    singles = [AttemptGroup((n,)) for n in numbers]
    directed = boundary is not None and len(boundary) > 0
    n_directed = auto_directed_batch(config)
    if config.batch_attempts is False or not directed or n_directed < 2:
        return singles
    last = n_directed == len(numbers)
    batch = AttemptGroup(numbers[:n_directed], batched=True, with_final=last)
    return [batch, *singles[n_directed:]]


def estimate_memory(domain: Domain, config: Config) -> dict[str, int]:
    """Bytes of the largest allocations a run of ``config`` on ``domain`` makes.

    An estimate from the sizes alone (the batched rollouts, the evaluation batch, the SVM
    Gram matrices, the grid of π0), used to refuse work that cannot fit before it starts.

    Parameters
    ----------
    domain : Domain
    config : Config

    Returns
    -------
    dict of str to int
        Bytes by what they are for; the items are not all alive at once.
    """
    item = torch.empty((), dtype=domain.dtype).element_size()
    d, A = domain.state_dim, domain.n_actions
    # A trajectory row: its state, the RK4 stages and temporaries, return, length, flags,
    # noise and indices.
    row = item * (10 * d + 4) + 40
    drcpi = config.algorithm == "drcpi"
    n_probes = max(config.n_uniform, config.n_directed) if drcpi else config.n_uniform
    # batched attempts (see schedule): True rolls out all L probe sets at once; "auto"
    # only the directed ones, and only while together they are no larger than U
    batch = config.attempts if config.batch_attempts is True else 1
    together = batch
    if config.batch_attempts == "auto" and drcpi:
        together = max(auto_directed_batch(config), 1)
    pairs = 2 if config.acceptance == "robust" else 1  # with and without the noise
    return {
        "rollouts": n_probes * A * config.n_rollouts * batch * row,
        "evaluation": config.evaluation_episodes * (together + 1) * pairs * row,
        "SVM Gram matrices": A * n_probes * n_probes * max(item, 8),
        "initial policy grid": config.initial_resolution**d * 8,
        "discount table": 32 * max(config.horizon, config.evaluation_steps),  # list + tensor
    }


def run_batched(
    ctx: RunContext,
    policy: Policy,
    iteration: int,
    boundary: BoundaryProjections | None,
    group: AttemptGroup,
    current: Evaluation,
    report: Report,
    truncation: Truncation | None = None,
) -> GroupOutcome:
    """The attempts of ``group`` as one batch; the first improving one in attempt order is
    accepted, as one by one. With ``group.with_final``, π_k's final evaluation rides in the
    same evaluation loop as the candidates.

    Parameters
    ----------
    ctx : RunContext
    policy : Policy
        π_k.
    iteration : int
    boundary : BoundaryProjections or None
    group : AttemptGroup
    current : Evaluation
        perf(π_k).
    report : callable
        Receives each record, in attempt order.
    truncation : Truncation, optional
        The iteration's critic.

    Returns
    -------
    GroupOutcome
    """
    t0 = time.perf_counter()
    attempts = [step.probes(ctx, policy, iteration, n, boundary) for n in group.numbers]
    step.rollouts(ctx, policy, attempts, iteration, truncation)
    for a in attempts:
        step.improve(ctx, a, policy)
    judged = _evaluate_candidates(ctx, policy, attempts, group, current)
    accepted_at = None
    for i, e in enumerate(judged.evaluations):  # in attempt order; later ones may be stopped
        if isinstance(e, Stopped) and i not in judged.losers:
            raise RuntimeError("internal error: an attempt needed for acceptance was stopped")
        if ctx.judge.improves(e, current):
            accepted_at = i
            break
    ran = len(attempts) if accepted_at is None else accepted_at + 1
    seconds = (time.perf_counter() - t0) / ran  # the batch's time, over the attempts it counts
    records = [
        step.record(a, iteration, e, i == accepted_at, seconds, boundary)
        for i, (a, e) in enumerate(zip(attempts[:ran], judged.evaluations, strict=False))
    ]
    for rec in records:
        report(rec)
    accepted = records[-1] if accepted_at is not None else None
    final = judged.final if accepted is None else None
    extra = _extra_work(attempts[ran:], records, final, judged.transitions)
    return GroupOutcome(records, accepted, final, extra)


def _extra_work(
    unrecorded: list[Attempt],
    records: list[AttemptRecord],
    final: Evaluation | None,
    transitions: int,
) -> WorkCount:
    """The work the sequential definition would not have done: the attempts after the
    accepted one, and every evaluation transition it would not have spent."""
    extra = WorkCount()
    for a in unrecorded:
        extra.attempts += 1
        extra.rollouts += a.q.rollouts
        extra.simulation_steps += a.q.simulation_steps + a.probe_steps
    needed = sum(r.evaluation_steps for r in records)
    if final is not None:
        needed += final.total_steps
    extra.evaluation_steps = transitions - needed
    return extra


@dataclass(frozen=True)
class _Judged:
    """The candidates of a batch, evaluated in one loop."""

    evaluations: list[Evaluation | Stopped | None]  # by attempt (None: no candidate)
    transitions: int
    losers: set[int]  # indices of the attempts stopped as sure to lose
    final: Evaluation | None  # π_k's final evaluation, if it ran to the end


def _evaluate_candidates(
    ctx: RunContext,
    policy: Policy,
    attempts: list[Attempt],
    group: AttemptGroup,
    current: Evaluation,
) -> _Judged:
    """perf of every candidate of ``attempts`` in one loop, with π_k's final evaluation
    (``group.with_final``); those stopped as sure to lose are the ``losers`` (the others
    stopped came after a sure winner)."""
    judge = ctx.judge
    shared = judge.acceptance_episodes()  # one generator object = the same episodes for all
    members: list[Policy] = [a.candidate for a in attempts if a.candidate]
    gens = [shared] * len(members)
    n_candidates = len(members)
    if group.with_final:
        members, gens = [*members, policy], [*gens, judge.final_episodes()]
    rule = None
    evaluations: list[Evaluation | Stopped] = []
    transitions = 0
    if members:
        rule = StopRule(judge, current, n_candidates, group.with_final)
        evaluations, transitions = judge.evaluate(members, gens, rule)
    # else no attempt gave training data: nothing to evaluate
    last = evaluations.pop() if group.with_final else None
    final = last if isinstance(last, Evaluation) else None  # stopped: a sure winner exists
    by_attempt = iter(evaluations)
    per_attempt = [next(by_attempt) if a.candidate else None for a in attempts]
    # member c is the c-th candidate; map the rule's losers to attempts
    with_candidate = [i for i, a in enumerate(attempts) if a.candidate]
    losers = {with_candidate[m] for m in rule.losers} if rule is not None else set()
    return _Judged(per_attempt, transitions, losers, final)
