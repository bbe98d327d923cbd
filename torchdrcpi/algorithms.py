"""RCPI and DRCPI: one policy-iteration loop, two ways of choosing probe states.

::

    k = 0, π_0 = random deterministic policy
    repeat
        for attempt l = 1..L:
            S = probe states: U uniform (RCPI; DRCPI at k = 0) or M directed (DRCPI, k > 0)
                (after π0, visited_fraction of the U from the states π_k visits from D)
            Q̂ from K rollouts of length H per (s, a) under π_k
            training sets by dominance, one-vs-rest SVM → π'
            if perf(π') > perf(π_k): π_{k+1} = π', break
        if no attempt improved: return π_k
        k = k + 1

perf is measured by :func:`torchdrcpi.evaluation.evaluate` from D. Every candidate is
evaluated on the *same* episodes (common random numbers: the same initial states and noise),
so an attempt is accepted for being better, not luckier.

The attempts of one iteration depend only on π_k, so by default they run as one batch
(:attr:`Config.batch_attempts`): probes, rollouts and candidates of all L attempts, then
one evaluation loop for all candidates, then the first improving attempt in attempt order
is accepted, exactly as the sequential loop would. Each attempt draws from its own random
streams (derived from the seed, the iteration and the attempt), so the outcome does not
depend on the batching.
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import Tensor

from torchdrcpi._progress import format_record, record_printer  # noqa: F401 (re-exported)
from torchdrcpi.boundary import (
    BoundaryProjections,
    project_support_vectors,
    sample_directed,
)
from torchdrcpi.config import (  # noqa: F401  (re-exported: the loop's vocabulary)
    ACCEPTANCE_RULES,
    ALGORITHMS,
    KERNELS,
    ROLLOUT_RULES,
    Config,
    config_fields,
    noise_free_trials,
    score,
)
from torchdrcpi.domains import Domain
from torchdrcpi.dominance import (
    dominance_masks,
    preserve_policy,
    sets_from_masks,
    training_summary,
)
from torchdrcpi.episodes import visited_states
from torchdrcpi.evaluation import Bounds, Evaluation, Stopped, _evaluate_blocks
from torchdrcpi.policies import Policy, RandomGridPolicy, SVMPolicy
from torchdrcpi.records import AttemptRecord, RunOutcome, SpeculativeWork
from torchdrcpi.rollouts import QEstimate, estimate_q_adaptive_many, estimate_q_many
from torchdrcpi.svm import OneVsRestSVC  # noqa: F401  (re-exported; benchmarks patch it here)


class _Streams:
    """Independent random streams derived from the run's seed by ``numpy.SeedSequence``.

    A stream is named by its purpose and, for per-attempt streams, by the iteration and
    the attempt, so changing one (e.g. K, or batching) leaves every other stream alone.
    """

    PURPOSES = (
        "initial_policy",
        "simulation",
        "directed",
        "evaluation",
        "final",
        "probes",
        "visited",
        "runs",
        "selection",
    )

    def __init__(self, seed: int, device: torch.device) -> None:
        self.seed, self.device = int(seed), device

    def seed_of(self, purpose: str, *key: int) -> int:
        ss = np.random.SeedSequence(self.seed, spawn_key=(self.PURPOSES.index(purpose), *key))
        # 63 bits: manual_seed takes any uint64, other consumers want a non-negative int64
        return int(ss.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))

    def generator(self, purpose: str, *key: int, cpu: bool = False) -> torch.Generator:
        device = torch.device("cpu") if cpu else self.device
        return torch.Generator(device=device).manual_seed(self.seed_of(purpose, *key))


def _reporter(progress, goal: bool = True, prefix: str = "") -> Callable[[AttemptRecord], None]:
    """Where records go: ``True`` prints them (through :mod:`torchdrcpi._progress`; the loop
    itself never prints; ``prefix`` names the run of several), a callable receives them,
    ``False``/``None`` drops them."""
    if progress is True:
        return record_printer(lambda r: prefix + format_record(r, goal))
    if progress is False or progress is None:
        return lambda r: None
    if callable(progress):
        return progress
    raise TypeError(
        "progress must be True, False, None or a callable taking an AttemptRecord, "
        f"got {progress!r}"
    )


@dataclass
class _Attempt:
    """One attempt's probes and, once run, what it produced (before acceptance)."""

    number: int
    kind: str
    states: Tensor
    estimate: QEstimate | None = None
    sizes: list[tuple[int, int]] = field(default_factory=list)
    candidate: SVMPolicy | None = None
    probe_steps: int = 0  # transitions spent finding the probes (visited states)


# The stop rule runs after every this many evaluation steps: a stop comes up to 7 steps
# later than it could, for an eighth of the rule's Python cost per step.
_STOP_EVERY = 8


class _Run:
    """One run's fixed context: the domain, the parameters and the random streams."""

    def __init__(self, domain: Domain, config: Config, seed: int) -> None:
        self.domain, self.config = domain, config
        self.streams = _Streams(seed, domain.device)
        self.restarts_left = config.restarts

    def poor(self, evaluation: Evaluation) -> bool:
        """Whether π_k's success (the worse of noisy and noise-free) is below the bar."""
        return evaluation.worse_success_rate < self.config.restart_below

    # -- perf(π): every candidate on the same episodes; the final policy on fresh ones
    def acceptance_generator(self) -> torch.Generator:
        return self.streams.generator("evaluation")

    def final_generator(self) -> torch.Generator:
        return self.streams.generator("final")

    def evaluate(self, policies, generators) -> list[Evaluation]:
        return self.evaluate_blocks(policies, generators, None)[0]

    def evaluate_noise_free(self, policy: Policy, generator: torch.Generator) -> Evaluation:
        """perf(π) on the same initial states as with ``generator``, without control noise."""
        c = self.config
        quiet = self.domain.without_noise()
        args = (c.evaluation_episodes, c.evaluation_steps, [generator])
        return _evaluate_blocks(quiet, [policy], *args, success_steps=c.success_steps)[0][0]

    @property
    def paired(self) -> bool:
        """Whether perf(π) runs each episode with the noise and without it."""
        return self.config.acceptance == "robust" and self.domain.noise_std > 0

    def evaluate_blocks(self, policies, generators, stop_when):
        c = self.config
        return _evaluate_blocks(
            self.domain,
            policies,
            c.evaluation_episodes,
            c.evaluation_steps,
            generators,
            stop_when,
            paired=self.paired,
            success_steps=c.success_steps,
            stop_every=_STOP_EVERY,
        )

    def score(self, evaluation: Evaluation) -> tuple:
        return score(evaluation, self.config.acceptance, self.domain.termination_is_success)

    def improves(self, candidate: Evaluation | Stopped | None, current: Evaluation) -> bool:
        """The acceptance rule: perf(π') > perf(π_k) (a candidate without data, or one
        whose evaluation was stopped as sure to lose, never is)."""
        return isinstance(candidate, Evaluation) and self.score(candidate) > self.score(current)

    # -- the steps of an attempt
    def probes(
        self, policy: Policy, iteration: int, attempt: int, boundary: BoundaryProjections | None
    ) -> _Attempt:
        """S: uniform (RCPI; DRCPI's first iteration) or directed around π_k's boundaries."""
        c = self.config
        if attempt > c.attempts:  # a restart: the iteration's L attempts failed
            return self.uniform(policy, iteration, attempt, "uniform-restart")
        if boundary is not None and attempt > c.attempts - c.recovery_attempts:
            # recovery: a directed iteration's last attempts probe uniformly (only reached
            # when the directed attempts before them failed)
            return self.uniform(policy, iteration, attempt, "uniform-recovery")
        if boundary is not None and len(boundary) > 0:
            gen = self.streams.generator("directed", iteration, attempt, cpu=True)
            z = sample_directed(boundary, c.n_directed, gen, out_of_box=c.out_of_box)
            states = self.domain.unscale(z.to(device=self.domain.device, dtype=self.domain.dtype))
            return _Attempt(attempt, "directed", states)
        kind = "uniform" if boundary is None else "uniform-fallback"
        return self.uniform(policy, iteration, attempt, kind)

    def uniform(self, policy: Policy, iteration: int, attempt: int, kind: str) -> _Attempt:
        """U probes, uniform over the box; after π0, ``visited_fraction`` of them from the
        states π_k visits from D (each part from its own stream)."""
        c, dom = self.config, self.domain
        n_visited = round(c.visited_fraction * c.n_uniform) if isinstance(policy, SVMPolicy) else 0
        gen = self.streams.generator("probes", iteration, attempt)
        states = dom.sample_uniform(c.n_uniform - n_visited, gen)
        if n_visited == 0:
            return _Attempt(attempt, kind, states)
        visited = visited_states(
            dom,
            policy,
            n_visited,
            episodes=c.evaluation_episodes,
            max_steps=c.evaluation_steps,
            generator=self.streams.generator("visited", iteration, attempt),
        )
        both = torch.cat([visited.states, states])
        return _Attempt(attempt, kind, both, probe_steps=visited.transitions)

    def rollouts(self, policy: Policy, attempts: list[_Attempt], iteration: int) -> None:
        """Q̂ for the probes of ``attempts``, in one batch, each on its own noise stream."""
        r, labels = self.config.rollout, self.config.labels

        def stream(j: int, *round_: int) -> torch.Generator:
            return self.streams.generator("simulation", iteration, attempts[j].number, *round_)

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
            estimate, gens, extra = estimate_q_many, [stream(j) for j in range(len(attempts))], {}
        states = [a.states for a in attempts]
        args = (self.domain, policy, states, r.n_rollouts, r.horizon, gens)
        estimates = estimate(
            *args,
            crn=r.crn,
            noise_free_trials=r.noise_free_trials,
            first_action_steps=r.first_action_steps,
            **extra,
        )
        for a, est in zip(attempts, estimates, strict=True):
            a.estimate = est

    def improve(self, attempt: _Attempt, policy: Policy) -> None:
        """Training sets by dominance, then the one-vs-rest SVM candidate π'."""
        labels, dom, est = self.config.labels, self.domain, attempt.estimate
        if est.decision is not None:  # adaptive allocation decided the labels
            positive, negative = est.decision.positive, est.decision.negative
        else:
            positive, negative = dominance_masks(
                est.q, q_std=est.std, n_rollouts=self.config.n_rollouts, **labels.rule
            )
        if labels.preserve_policy and isinstance(policy, SVMPolicy):  # not π0's random grid
            positive, negative = preserve_policy(positive, negative, policy(attempt.states))
        sets = sets_from_masks(attempt.states, positive, negative)
        attempt.sizes = training_summary(sets)
        if any(len(s) for s in sets):
            clf = self.config.svm.classifier(dom.device, dom.dtype)
            clf.fit([(dom.scale(s.states), s.labels) for s in sets])
            attempt.candidate = SVMPolicy(dom, clf)

    def record(
        self,
        attempt: _Attempt,
        iteration: int,
        evaluation: Evaluation | Stopped | None,
        accepted: bool,
        seconds: float,
        boundary: BoundaryProjections | None,
    ) -> AttemptRecord:
        cand = attempt.candidate
        rejected = evaluation if isinstance(evaluation, Stopped) else None
        evaluation = None if rejected else evaluation
        return AttemptRecord(
            iteration=iteration,
            attempt=attempt.number,
            probe_kind=attempt.kind,
            probe_states=attempt.states,
            training_sizes=attempt.sizes,
            support_vectors=cand.n_support_vectors if cand else [],
            evaluation=evaluation,
            accepted=accepted,
            rollouts=attempt.estimate.rollouts,
            simulation_steps=attempt.estimate.simulation_steps + attempt.probe_steps,
            evaluation_steps=(
                rejected.steps if rejected else evaluation.total_steps if evaluation else 0
            ),
            seconds=seconds,
            boundary=boundary if attempt.kind == "directed" else None,
            candidate=cand,
            rejected_at=rejected.step if rejected else None,
        )


def _boundary(run: _Run, policy: Policy) -> BoundaryProjections | None:
    """DRCPI after π0: projections of π_k's support vectors (once per iteration)."""
    if run.config.algorithm == "drcpi" and isinstance(policy, SVMPolicy):
        return project_support_vectors(policy.classifier)
    return None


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
    return [AttemptGroup(numbers[:n_directed], batched=True, with_final=last)] + singles[
        n_directed:
    ]


@dataclass
class IterationOutcome:
    """What one iteration did.

    Attributes
    ----------
    records : list of AttemptRecord
        Its attempts, as the one-by-one definition runs them (up to the accepted one).
    current : Evaluation or None
        perf(π_k) on the acceptance episodes (π0's is measured in the first iteration).
    accepted : AttemptRecord or None
        The first improving attempt; None when none improved (the run stops at π_k).
    final : Evaluation or None
        π_k on fresh episodes, when no attempt improved and it was evaluated alongside the
        candidates (None: the caller evaluates it).
    speculative : SpeculativeWork
        Work of batched groups beyond the one-by-one definition's.
    """

    records: list[AttemptRecord] = field(default_factory=list)
    current: Evaluation | None = None
    accepted: AttemptRecord | None = None
    final: Evaluation | None = None
    speculative: SpeculativeWork = field(default_factory=SpeculativeWork)


def _iteration(run, policy, current, iteration, boundary, report) -> IterationOutcome:
    """One iteration: the attempts of :func:`schedule`, until one improves on π_k; then, if
    none did while π_k is poor (or, with ``keep_improving``, at all), restart attempts from
    the run's budget."""
    out = IterationOutcome(current=current)
    for group in schedule(run.config, boundary):
        run_group = _run_batched if group.batched else _run_one_by_one
        run_group(run, policy, iteration, boundary, group, out, report)
        if out.accepted is not None:
            return out
    if run.restarts_left > 0 and (run.config.keep_improving or run.poor(out.current)):
        first = run.config.attempts + 1
        group = AttemptGroup(tuple(range(first, first + run.restarts_left)))
        before = len(out.records)
        _run_one_by_one(run, policy, iteration, boundary, group, out, report)
        run.restarts_left -= len(out.records) - before
        if out.accepted is not None and out.final is not None:
            out.speculative.evaluation_steps += out.final.total_steps  # evaluated for nothing
            out.final = None
    return out


def _attempt(run: _Run, policy: Policy, iteration: int, number: int, boundary) -> _Attempt:
    """Probes, rollouts and the candidate of one attempt (no evaluation)."""
    attempt = run.probes(policy, iteration, number, boundary)
    run.rollouts(policy, [attempt], iteration)
    run.improve(attempt, policy)
    return attempt


def _run_one_by_one(run, policy, iteration, boundary, group, out, report) -> None:
    """The attempts of ``group`` one at a time, stopping at the first improving one."""
    if out.current is None:  # π0's perf, before the first attempt
        out.current = run.evaluate([policy], [run.acceptance_generator()])[0]
    for number in group.numbers:
        t0 = time.perf_counter()
        attempt = _attempt(run, policy, iteration, number, boundary)
        evaluation = None
        if attempt.candidate is not None:  # stopped early once it cannot beat π_k
            rule = _StopRule(run, out.current, 1, with_final=False)
            gens = [run.acceptance_generator()]
            evaluation = run.evaluate_blocks([attempt.candidate], gens, rule)[0][0]
        accepted = run.improves(evaluation, out.current)
        rec = run.record(
            attempt, iteration, evaluation, accepted, time.perf_counter() - t0, boundary
        )
        out.records.append(rec)
        report(rec)
        if accepted:
            out.accepted = rec
            return


def _run_batched(run, policy, iteration, boundary, group, out, report) -> None:
    """The attempts of ``group`` as one batch; the first improving one in attempt order is
    accepted, as one by one. With ``group.with_final``, π_k's final evaluation rides in the
    same evaluation loop as the candidates."""
    if out.current is None:  # π0's perf, before the candidates (as one by one)
        out.current = run.evaluate([policy], [run.acceptance_generator()])[0]
    t0 = time.perf_counter()
    attempts = [run.probes(policy, iteration, number, boundary) for number in group.numbers]
    run.rollouts(policy, attempts, iteration)
    for a in attempts:
        run.improve(a, policy)
    evaluated, transitions, rejected = _evaluate_candidates(run, policy, attempts, group, out)
    accepted_at = None
    for i, (_, e) in enumerate(evaluated):  # in attempt order; those after it may be stopped
        if isinstance(e, Stopped) and i not in rejected:
            raise RuntimeError("internal error: an attempt needed for acceptance was stopped")
        if run.improves(e, out.current):
            accepted_at = i
            break
    ran = len(evaluated) if accepted_at is None else accepted_at + 1
    seconds = (time.perf_counter() - t0) / ran  # the batch's time, over the attempts it counts
    records = [
        run.record(a, iteration, e, i == accepted_at, seconds, boundary)
        for i, (a, e) in enumerate(evaluated[:ran])
    ]
    for rec in records:
        out.records.append(rec)
        report(rec)
    # the work the one-by-one definition would not have done: the attempts after the
    # accepted one, and every evaluation transition it would not have spent
    extra = SpeculativeWork()
    for a, _ in evaluated[ran:]:
        extra.attempts += 1
        extra.rollouts += a.estimate.rollouts
        extra.simulation_steps += a.estimate.simulation_steps + a.probe_steps
    needed = sum(r.evaluation_steps for r in records)
    if accepted_at is not None:
        out.accepted, out.final = records[-1], None
    elif out.final is not None:
        needed += out.final.total_steps
    extra.evaluation_steps = transitions - needed
    out.speculative.add(extra)


def _evaluate_candidates(run, policy, attempts, group, out):
    """perf of every candidate of ``attempts`` in one loop, with π_k's final evaluation
    (``group.with_final``), which goes to ``out.final``. Returns ``([(attempt, Evaluation,
    Stopped or None)], transitions, rejected)``: ``rejected`` holds the indices into
    ``attempts`` of the candidates stopped as sure to lose (the others stopped came after a
    sure winner)."""
    shared = run.acceptance_generator()  # one generator object = the same episodes for all
    members = [a.candidate for a in attempts if a.candidate]
    gens = [shared] * len(members)
    n_candidates = len(members)
    if group.with_final:
        members, gens = members + [policy], gens + [run.final_generator()]
    rule = None
    if members:
        rule = _StopRule(run, out.current, n_candidates, group.with_final)
        evaluations, transitions = run.evaluate_blocks(members, gens, rule)
    else:  # no attempt gave training data: nothing to evaluate
        evaluations, transitions = [], 0
    final = evaluations.pop() if group.with_final else None
    out.final = final if isinstance(final, Evaluation) else None  # stopped: a sure winner
    by_attempt = iter(evaluations)
    pairs = [(a, next(by_attempt) if a.candidate else None) for a in attempts]
    # member c is the c-th candidate; map the rule's losers to attempts
    with_candidate = [i for i, a in enumerate(attempts) if a.candidate]
    losers = rule.rejected if rule is not None else set()
    return pairs, transitions, {with_candidate[m] for m in losers}


class _StopRule:
    """When to stop evaluating candidates early, without changing any decision.

    - A candidate sure to lose to perf(π_k), its highest reachable score below π_k's, is
      rejected there (:class:`~torchdrcpi.evaluation.Stopped`; its index joins
      :attr:`rejected`). It depends on its own episodes and perf(π_k) only, so a candidate
      stops at the same step batched or alone.
    - Once some candidate is sure to beat perf(π_k), the first accepted attempt is at or
      before it: the candidates after it and π_k's final evaluation cannot matter any
      more. Sure means: with return acceptance, its lowest reachable mean return is above
      π_k's highest; with success acceptance on a goal domain, its lowest reachable success
      rate is above π_k's highest.

    Members are ``candidates + [π_k final (when with_final)]``; with paired evaluations
    blocks ``members + j`` are their noise-free twins, judged (and stopped) with them.
    """

    def __init__(self, run: _Run, best: Evaluation, n_candidates: int, with_final: bool) -> None:
        self.run, self.best = run, best
        self.final = n_candidates
        self.members = self.final + (1 if with_final else 0)
        self.with_final = with_final
        self.rejected: set[int] = set()
        # the bounds are sums in the domain's dtype: stay far above their rounding
        self.tolerance = max(1e-9, 1e3 * torch.finfo(run.domain.dtype).eps)
        # success rates are multiples of 1/E: half of that separates two of them
        self.half = 0.5 / run.config.evaluation_episodes
        acceptance, dom = run.config.acceptance, run.domain
        self.robust = acceptance == "robust"
        self.acceptance = "success" if self.robust else acceptance
        # winners: with return acceptance the bounds need reward_range; success is only
        # known at the last step for survival domains
        self.winners = not (
            (self.acceptance == "return" and dom.reward_range is None)
            or (self.acceptance == "success" and not dom.termination_is_success)
        )
        # π_k's score, once: its success (the worse of the pair, or its only one) and the
        # return that breaks a tie in success (None: steps rank first, not bounded)
        self.best_success = best.worse_success_rate
        quiet = best.noise_free or best
        if self.robust:
            self.tie_return = 0.5 * (best.mean_return + quiet.mean_return)
        elif not dom.termination_is_success:
            self.tie_return = best.mean_return
        else:
            self.tie_return = None

    def _pairs(self, bounds: list[Bounds]) -> list[Bounds]:
        """One bound per member: a paired member's worse success and mean return of the
        two (robust acceptance's score)."""
        if not self.run.paired:
            return bounds
        m = self.members
        return [
            Bounds(
                0.5 * (b.return_low + q.return_low),
                0.5 * (b.return_high + q.return_high),
                min(b.success_low, q.success_low),
                min(b.success_high, q.success_high),
            )
            for b, q in zip(bounds[:m], bounds[m:], strict=True)
        ]

    def _margin(self, value: float) -> float:
        return self.tolerance * (1.0 + abs(value))  # far above the rounding of a mean

    def _loses(self, b: Bounds) -> bool:
        """Whether no outcome within ``b`` can beat perf(π_k)."""
        if self.acceptance == "return":
            best = self.best.mean_return
            return b.return_high < best - self._margin(best)
        if b.success_high < self.best_success - self.half:
            return True
        if b.success_high > self.best_success + self.half or self.tie_return is None:
            return False
        # at most π_k's success: the return breaks the tie
        return b.return_high < self.tie_return - self._margin(self.tie_return)

    def __call__(self, bounds: list[Bounds]) -> list[int]:
        pairs = self._pairs(bounds)
        final, stop = self.final, []
        for m in range(final):
            if m not in self.rejected and self._loses(pairs[m]):
                self.rejected.add(m)
                stop.append(m)
        if self.winners:
            if self.acceptance == "return":
                best_high, lows = self.best.mean_return, [b.return_low for b in pairs]
            else:
                best_high, lows = self.best_success, [b.success_low for b in pairs]
            margin = self._margin(best_high)
            for m in range(final):
                if m not in self.rejected and lows[m] > best_high + margin:
                    stop += [*range(m + 1, final)] + ([final] if self.with_final else [])
                    break
        if self.run.paired:
            stop += [self.members + j for j in stop]
        return stop


def policy_iteration(
    domain: Domain,
    config: Config,
    *,
    seed: int = 0,
    progress: bool | Callable[[AttemptRecord], None] = False,
) -> RunOutcome:
    """Run RCPI or DRCPI (``config.algorithm``) on ``domain`` from a seeded π0.

    With ``config.best_of > 1``, that many independent runs, and the one whose final policy
    scores best on shared episodes (see :class:`~torchdrcpi.config.Config`).

    Parameters
    ----------
    domain : Domain
    config : Config
    seed : int
        Seeds π0, the simulator noise, the probes and the evaluations (one independent
        stream each, per iteration and attempt where it applies).
    progress : bool or callable
        True prints one line per attempt to stderr; a callable receives each record.

    Returns
    -------
    RunOutcome
    """
    goal = domain.termination_is_success
    if config.best_of == 1:
        return _one_run(domain, config, seed, _reporter(progress, goal))
    streams = _Streams(seed, domain.device)
    outcomes = []
    for r in range(config.best_of):
        report = _reporter(progress, goal, f"run {r + 1}/{config.best_of} ")
        run_seed = seed if r == 0 else streams.seed_of("runs", r)
        outcomes.append(_one_run(domain, config, run_seed, report))
    return _keep_best(domain, config, seed, outcomes)


def _keep_best(domain: Domain, config: Config, seed: int, outcomes: list[RunOutcome]):
    """The run whose final policy scores best on one shared set of episodes (the first of
    equals), with every run's score and the other runs' work."""
    run = _Run(domain, config, seed)
    shared = run.streams.generator("selection")  # one generator object: the same episodes
    policies = [o.policy for o in outcomes]
    scores, transitions = run.evaluate_blocks(policies, [shared] * len(policies), None)
    kept = max(range(len(outcomes)), key=lambda i: run.score(scores[i]))
    others = SpeculativeWork(evaluation_steps=transitions)
    for i, o in enumerate(outcomes):
        if i != kept:
            others.add(o.work())
            others.add(o.speculative)
    best = outcomes[kept]
    return dataclasses.replace(best, kept_run=kept, selection=tuple(scores), other_runs=others)


def _one_run(domain: Domain, config: Config, seed: int, report) -> RunOutcome:
    """One run of the loop from the π0 of ``seed``."""
    run = _Run(domain, config, seed)
    policy: Policy = RandomGridPolicy(
        domain, run.streams.seed_of("initial_policy"), config.initial_resolution
    )
    history: list[AttemptRecord] = []
    speculative = SpeculativeWork()
    current: Evaluation | None = None  # perf(π_k), measured in the first iteration
    initial: Evaluation | None = None
    final: Evaluation | None = None
    iteration, stopped_by = 0, "no improvement"
    while True:
        if iteration >= config.max_iterations:
            stopped_by = "max_iterations"
            warnings.warn(
                f"stopped after max_iterations={config.max_iterations} improvements",
                stacklevel=3,  # the caller of policy_iteration
            )
            break
        boundary = _boundary(run, policy)
        out = _iteration(run, policy, current, iteration + 1, boundary, report)
        initial = out.current if initial is None else initial
        history += out.records
        speculative.add(out.speculative)
        if out.accepted is None:  # no attempt improved: π_k is the result
            final = out.final
            break
        policy, current = out.accepted.candidate, out.accepted.evaluation
        iteration += 1
    if final is None:
        final = run.evaluate([policy], [run.final_generator()])[0]
    quiet = final if final.noise_free is None else final.noise_free
    if domain.noise_std > 0 and final.noise_free is None:
        quiet = run.evaluate_noise_free(policy, run.final_generator())
    return RunOutcome(policy, initial, final, quiet, history, iteration, stopped_by, speculative)
