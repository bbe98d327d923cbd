"""Performance of a policy from the initial distribution D.

Episodes run as one batch of the episode engine (:func:`torchdrcpi.episodes.simulate`)
until every one has terminated or ``max_steps`` have passed; :func:`evaluate_many` runs
several policies in the same batch.
Success follows the domain: for goal domains (``termination_is_success``) an episode
succeeds when it terminates in fewer than ``max_steps`` steps; for the pendulum, when it
does *not* terminate (fall) during ``max_steps`` steps (3000 steps = 5 minutes).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import torch
from torch import Tensor

from torchdrcpi import _validate as v
from torchdrcpi._engine_batch import OnBlocks, Powers
from torchdrcpi._limits import check_rows
from torchdrcpi._profile import labelled
from torchdrcpi.domains import Domain
from torchdrcpi.episodes import Episodes, NoiseStreams, simulate
from torchdrcpi.policies import Policy, PolicySet

__all__ = [
    "Bounds",
    "Evaluation",
    "Stopped",
    "evaluate",
    "evaluate_many",
]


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
    noise_free : Evaluation or None
        The same policy from the same initial states on the domain without control noise,
        when the evaluation ran both (``acceptance="robust"``); None otherwise.
    """

    mean_return: float
    std_return: float
    success_rate: float
    mean_steps: float
    episodes: int
    steps: int
    noise_free: Evaluation | None = None

    @property
    def total_steps(self) -> int:
        """int: the transitions behind this evaluation, its noise-free twin's included."""
        return self.steps + (self.noise_free.steps if self.noise_free is not None else 0)

    @property
    def worse_success_rate(self) -> float:
        """float: the success rate, the worse of noisy and noise-free where both ran."""
        quiet = self.noise_free or self
        return min(self.success_rate, quiet.success_rate)


@dataclass(frozen=True)
class Stopped:
    """A policy's evaluation that a stop rule ended early (the episode engine's blocks).

    Attributes
    ----------
    step : int
        Steps the evaluation ran before it was stopped.
    steps : int
        Transitions it simulated, its noise-free twin's included (paired evaluations).
    """

    step: int
    steps: int


def evaluate(
    domain: Domain,
    policy: Policy,
    episodes: int = 100,
    max_steps: int = 3000,
    generator: torch.Generator | None = None,
    *,
    seed: int | None = None,
    success_steps: int | None = None,
) -> Evaluation:
    """Run ``episodes`` episodes from D under ``policy``, batched.

    Parameters
    ----------
    domain : Domain
    policy : Policy
        Raw states ``[N, d]`` → action indices ``[N]``.
    episodes : int
        Number of episodes (≥ 1).
    max_steps : int
        Episode length limit (≥ 1), also the success criterion.
    generator : torch.Generator, optional
        The advanced form of ``seed``: draws the initial states, then the control noise
        (and is advanced by them).
    seed : int, optional
        Seed of a fresh generator on the domain's device (the same as
        ``generator=torch.Generator(device).manual_seed(seed)``); give ``seed`` or
        ``generator``, not both. Neither: torch's global generator.
    success_steps : int, optional
        A stricter success criterion than ``max_steps`` (at most ``max_steps``): a goal
        domain's episode succeeds if it terminates within ``success_steps`` steps, the last
        one included (as gymnasium's time limit counts it); the others' if it does not
        terminate during them. Default: the ``max_steps`` rule above.

    Returns
    -------
    Evaluation

    Raises
    ------
    ValueError
        Both ``seed`` and ``generator``, or a seed that is not a non-negative integer.
    """
    if seed is not None:
        if generator is not None:
            raise ValueError("give seed or generator, not both")
        seed = v.seed(seed)
        generator = torch.Generator(device=domain.device).manual_seed(seed)
    out = evaluate_many(
        domain, [policy], episodes, max_steps, [generator], success_steps=success_steps
    )[0]
    assert out is not None  # no stop rule: nothing is stopped
    return out


def evaluate_many(
    domain: Domain,
    policies: Sequence[Policy],
    episodes: int,
    max_steps: int,
    generators: Sequence[torch.Generator | None],
    *,
    stop_when: Callable[[list[Bounds]], Sequence[int]] | None = None,
    success_steps: int | None = None,
) -> list[Evaluation | None]:
    """Evaluate several policies in one batch.

    Policies given the *same generator object* are evaluated on the same episodes: the
    same initial states and the same noise sequence per episode (common random numbers).
    Each policy gets exactly the :class:`Evaluation` that :func:`evaluate` would give it
    with a fresh generator in the same state.

    Parameters
    ----------
    domain : Domain
    policies : sequence of Policy
    episodes, max_steps : int
        As for :func:`evaluate`, the same for every policy.
    generators : sequence of torch.Generator or None
        ``generators[j]`` is the source of policy ``j``'s initial states and noise.
    stop_when : callable, optional
        Called after every step with one :class:`Bounds` per policy: the range that its
        final mean return and success rate can still reach; returns the policies whose
        evaluation is no longer needed, which are stopped and get ``None`` (a single
        policy too). The return
        bounds need the domain's :attr:`~torchdrcpi.domains.Domain.reward_range` (infinite
        without it).
    success_steps : int, optional
        As for :func:`evaluate`.

    Returns
    -------
    list of Evaluation or None
        One per policy, in order; None for a stopped one.
    """
    out = _evaluate_blocks(
        domain, policies, episodes, max_steps, generators, stop_when, success_steps=success_steps
    )[0]
    return [None if isinstance(e, Stopped) else e for e in out]


@labelled("evaluation")
def _evaluate_blocks(
    domain: Domain,
    policies: Sequence[Policy],
    episodes: int,
    max_steps: int,
    generators: Sequence[torch.Generator | None],
    stop_when: Callable[[list[Bounds]], Sequence[int]] | None = None,
    paired: bool = False,
    success_steps: int | None = None,
    stop_every: int = 1,
) -> tuple[list[Evaluation | Stopped], int]:
    """:func:`evaluate_many`, plus the transitions simulated in all (stopped ones too); a
    stopped policy gets a :class:`Stopped` (where it stopped, what it cost) instead of None.

    With ``paired`` every policy also runs its episodes without noise, from the same
    initial states, in the same batch: blocks ``P + j`` are the noise-free twins of blocks
    ``j`` (``stop_when`` sees ``2P`` bounds and may stop any of them), and each evaluation
    gets its twin as ``noise_free`` (a :class:`Stopped` of both where either was stopped).
    With ``stop_when`` a single policy runs as a set of one, so that it can be stopped too.
    ``stop_every`` > 1 asks ``stop_when`` only after every ``stop_every``-th step: the
    bounds and the rule cost about what a step of a small batch does.
    """
    success_steps = _check_arguments(
        domain, policies, episodes, max_steps, generators, success_steps
    )
    E, P = int(episodes), len(policies)
    paired = paired and domain.noise_std > 0
    _check_size(domain, E * P * (2 if paired else 1))
    states, noise = _start(domain, generators, E, paired)
    if paired:  # the twins: the same states, the zero noise row
        policies = list(policies) * 2
    on_blocks = None
    if stop_when is not None:
        on_blocks = _stop_rule(domain, stop_when, E, max_steps, success_steps)
    batch = policies[0] if len(policies) == 1 and on_blocks is None else PolicySet(policies)
    ep = simulate(
        domain,
        batch,
        states,
        max_steps=max_steps,
        noise=noise,
        on_blocks=on_blocks,
        sums_every=stop_every,
    )

    def block(j: int) -> Evaluation | Stopped:
        if bool(ep.stopped[j * E]):
            lengths = ep.lengths[j * E : (j + 1) * E]
            return Stopped(step=int(lengths.max()), steps=int(lengths.sum()))
        return _summary(ep, j * E, E, max_steps, domain, success_steps)

    out = [block(j) for j in range(len(policies))]
    if paired:
        out = [_pair(e, q) for e, q in zip(out[:P], out[P:], strict=True)]
    return out, ep.transitions


def _check_arguments(
    domain: object,
    policies: object,
    episodes: int,
    max_steps: int,
    generators: object,
    success_steps: int | None,
) -> int | None:
    """Refuse bad arguments of :func:`_evaluate_blocks`; ``success_steps`` checked."""
    if not isinstance(domain, Domain):
        hint = (
            f" (build it: torchdrcpi.domains.make({domain!r}))" if isinstance(domain, str) else ""
        )
        raise TypeError(f"domain must be a Domain, got {type(domain).__name__}{hint}")
    if isinstance(policies, str | bytes) or not isinstance(policies, Sequence):
        raise TypeError(f"policies must be a sequence of policies, got {type(policies).__name__}")
    for j, p in enumerate(policies):
        who = "policy" if len(policies) == 1 else f"policies[{j}]"
        if not callable(p):
            raise TypeError(
                f"{who} must be a policy (a callable: states [N, d] -> action indices), "
                f"got {type(p).__name__}"
            )
        _check_policy_domain(p, who, domain)
    if isinstance(generators, str | bytes) or not isinstance(generators, Sequence):
        raise TypeError(
            f"generators must be a sequence of torch.Generator or None, "
            f"got {type(generators).__name__}"
        )
    v.positive_int(episodes, "episodes", high=None)
    max_steps = v.positive_int(max_steps, "max_steps", high=None)
    if len(policies) == 0 or len(policies) != len(generators):
        raise ValueError("need one generator per policy, and at least one policy")
    if success_steps is None:
        return None
    return v.integer(success_steps, "success_steps", low=1, high=max_steps)


def _check_policy_domain(policy: object, who: str, domain: Domain) -> None:
    """Refuse a policy that carries another domain than ``domain`` (its name, state or
    action count differ); the same domain with other parameters (no noise, other
    physics) is fine, and a plain callable carries none."""
    own = getattr(policy, "domain", None)
    if not isinstance(own, Domain) or own is domain:
        return
    diffs = [
        f"{what} {a!r} vs {b!r}"
        for what, a, b in (
            ("name", own.name, domain.name),
            ("state variables", own.state_dim, domain.state_dim),
            ("actions", own.n_actions, domain.n_actions),
        )
        if a != b
    ]
    if diffs:
        raise ValueError(
            f"{who} was built for domain {own.name!r}, not the given domain {domain.name!r} "
            f"({', '.join(diffs)}): evaluate it on its own domain (policy.domain, or "
            f"domains.make({own.name!r}, ...))"
        )


def _check_size(domain: Domain, rows: int) -> None:
    """Refuse a batch of ``rows`` episodes that cannot fit in memory, before any work."""
    # per episode, at once: a few copies of its state (start, next, kept), returns,
    # lengths, flags, noise rows and their outputs
    itemsize = torch.empty((), dtype=domain.dtype).element_size()
    row_bytes = (8 * domain.state_dim + 8) * itemsize + 64
    check_rows(rows, row_bytes, "the episodes' batch", domain.device, "episodes")


def _start(
    domain: Domain, generators: Sequence[torch.Generator | None], E: int, paired: bool
) -> tuple[Tensor, NoiseStreams]:
    """The batch's start states and noise: one stream per distinct generator object, whose
    ``E`` initial states and noise rows every policy given that generator shares; with
    ``paired``, the noise-free twins after them (the same states, the zero noise row)."""
    streams: list[torch.Generator | None] = []
    for g in generators:
        if not any(g is h for h in streams):
            streams.append(g)
    stream_of = [next(i for i, h in enumerate(streams) if h is g) for g in generators]
    starts = [domain.sample_initial(E, g) for g in streams]
    states = torch.cat([starts[i] for i in stream_of])
    local = torch.arange(E, device=domain.device)
    rows = torch.cat([local + i * E for i in stream_of])
    if paired:
        states = torch.cat([states, states])
        rows = torch.cat([rows, torch.full_like(rows, E * len(streams))])
    return states, NoiseStreams(streams, [E] * len(streams), rows, zero_row=paired)


def _tails(gamma: float, max_steps: int) -> Callable[[int], float]:
    """``tail(t) = Σ_{s=t+1}^{max_steps-1} γ^s``: the most discounting left after step
    ``t``, in closed form (γ^(max_steps) may underflow to 0, which is then truly
    negligible); the powers γ^(t+1) by repeated products, a chunk at a time as the steps
    reach them (nothing sized by ``max_steps``)."""
    if gamma == 1.0:
        return lambda t: float(max_steps - t - 1)
    g_end, powers = gamma**max_steps, Powers(gamma, max_steps + 1)
    return lambda t: max(0.0, (powers[t + 1] - g_end) / (1.0 - gamma))


def _stop_rule(
    domain: Domain,
    stop_when: Callable[[list[Bounds]], Sequence[int]],
    E: int,
    max_steps: int,
    success_steps: int | None,
) -> OnBlocks:
    """The engine's ``on_blocks`` for ``stop_when``: each block's :class:`Bounds` from its
    return sum and live count."""
    r_min, r_max = domain.reward_range or (-math.inf, math.inf)
    # an episode that terminates earns 0 from then on: the bounds must cover 0 too
    r_min, r_max = min(r_min, 0.0), max(r_max, 0.0)
    tail = _tails(domain.gamma, max_steps)
    goal = domain.termination_is_success
    frozen: list[float] = []  # with success_steps: who had ended by then, per block

    def success_range(j: int, a: int) -> tuple[float, float]:
        # an episode that ended before the last step ended by termination
        ended = (E - a) / E
        if frozen:  # past success_steps: every success is known
            low = high = frozen[j] if goal else 1.0 - frozen[j]
            return low, high
        if success_steps is not None and not goal:
            # a fall after success_steps still counts as a success
            return 0.0, 1.0 - ended
        return (ended, 1.0) if goal else (0.0, a / E)

    def on_blocks(t: int, sums: list[float] | None, alive: list[int]) -> Sequence[int]:
        if t + 1 >= max_steps:  # the last step decides nothing any more
            return []
        if success_steps is not None and t + 1 == success_steps:
            frozen[:] = [(E - a) / E for a in alive]
        if sums is None:  # a step between two checks (stop_every)
            return []
        bounds = []
        for j, (r, a) in enumerate(zip(sums, alive, strict=True)):
            low, high = success_range(j, a)
            bounds.append(
                Bounds(
                    (r + a * r_min * tail(t)) / E if a else r / E,
                    (r + a * r_max * tail(t)) / E if a else r / E,
                    low,
                    high,
                )
            )
        return stop_when(bounds)

    return on_blocks


def _pair(e: Evaluation | Stopped, q: Evaluation | Stopped) -> Evaluation | Stopped:
    """A paired evaluation from its two halves; stopped if either half was."""
    if isinstance(e, Evaluation) and isinstance(q, Evaluation):
        return dataclasses.replace(e, noise_free=q)
    step = max(x.step if isinstance(x, Stopped) else 0 for x in (e, q))
    return Stopped(step=step, steps=sum(x.steps for x in (e, q)))


class Bounds(NamedTuple):
    """What a policy's evaluation can still end at, while its episodes run.

    Attributes
    ----------
    return_low, return_high : float
        Range of the final mean return (from the domain's reward bounds and the
        discounting left; infinite without :attr:`~torchdrcpi.domains.Domain.reward_range`).
    success_low, success_high : float
        Range of the final success rate.
    """

    return_low: float
    return_high: float
    success_low: float
    success_high: float


def _summary(
    ep: Episodes, start: int, n: int, max_steps: int, domain: Domain, success_steps=None
) -> Evaluation:
    returns = ep.returns[start : start + n]
    lengths = ep.lengths[start : start + n]
    ended = ep.terminated[start : start + n]
    goal = domain.termination_is_success
    if success_steps is None:
        # Goal domains succeed in fewer than max_steps steps ("exit in < 3000 steps"); the
        # pendulum succeeds by not falling during all max_steps steps.
        success = (ended & (lengths < max_steps)) if goal else ~ended
    else:  # within success_steps, the last included (gymnasium's time limit)
        success = (
            (ended & (lengths <= success_steps)) if goal else ~ended | (lengths > success_steps)
        )
    return Evaluation(
        mean_return=float(returns.mean()),
        std_return=float(returns.std()) if n > 1 else 0.0,
        success_rate=float(success.double().mean()),
        mean_steps=float(lengths.double().mean()),
        episodes=n,
        steps=int(lengths.sum()),
    )
