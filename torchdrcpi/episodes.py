"""The one batched episode engine: every rollout and every evaluation runs through
:func:`simulate`; the visited states (:func:`visited_states`) and the plotted trajectories
(:func:`torchdrcpi.plotting.simulate_trajectories`) through :func:`follow`, the same loop
stepped by the domain's own :meth:`~torchdrcpi.domains.Domain.step` (its noise drawn per
running episode, as a loop of ``Domain.step`` calls draws it).

All episodes of a call advance together, one policy call and one domain transition per
step for the whole batch. Ended episodes stay in the batch (masked, their state frozen)
until enough of them have ended to make removing them pay; the returns, lengths and the
count of simulated transitions are those of the live episodes only.

Control noise is indexed by *(noise row, step)*: at every step each noise stream draws one
standard normal per row it owns, whatever has ended, and episode ``i`` reads row
``noise_rows[i]``. Episodes that share a noise row therefore see the same noise sequence
(common random numbers, e.g. every candidate policy evaluated from the same initial
states), and an episode's noise does not depend on when the other episodes end.

Per-step cost: on a CPU, small batches (evaluation episodes) are bound by the overhead of
each tensor operation, not by arithmetic. When the domain declares its transition
branch-free (:attr:`~torchdrcpi.domains.Domain.traceable`, true for the built-in domains),
one step (policy, controls, transition, bookkeeping) is recorded with ``torch.jit.trace``
and replayed, which cuts that overhead; the recording is checked against the eager step on
the same inputs before it is used. A recording costs about what a few hundred replayed
steps save, so a call records its step only once it has run ``_RECORD_AFTER`` steps
(:mod:`torchdrcpi._engine_step`) in one batch layout: short calls (most rollouts) stay
eager and never pay for it.

Non-finite values: a transition that overflows (a huge time step or force, a custom domain
returning NaN) gives NaN states, and as every comparison with NaN is false such an episode
would never terminate, or never "fall". Every few steps and at the end the engine checks
that the live states and the returns are finite and raises ``ValueError`` naming the
domain, its parameters and the state variables otherwise; finite runs are unaffected.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch
from torch import Tensor

from torchdrcpi import _validate as v
from torchdrcpi._engine_batch import Blocks, LiveBatch, OnBlocks, Powers
from torchdrcpi._engine_step import Stepper, StepsBatch, check_actions, check_outputs
from torchdrcpi._profile import labelled
from torchdrcpi.domains import Domain

if TYPE_CHECKING:
    from torchdrcpi.policies.base import Policy
    from torchdrcpi.policies.batch import PolicySet

__all__ = ["Episodes", "NoiseStreams", "Visited", "simulate", "visited_states"]

# Check that the live states and returns are finite every this many steps and at the end:
# one reduction and one host transfer per check, next to the per-step one that exists.
_FINITE_EVERY = 64


@dataclass(frozen=True)
class NoiseStreams:
    """Where the control noise of a batch of episodes comes from.

    Parameters
    ----------
    generators : sequence of torch.Generator or None
        One generator per stream, on the domain's device (None: the global RNG).
    sizes : sequence of int
        Rows of each stream: stream ``j`` draws ``sizes[j]`` normals per step.
    rows : Tensor
        ``[N]`` int64, the noise row of every episode, indexing the concatenation of the
        streams' rows (stream 0's rows first).
    zero_row : bool
        One more row after the streams' rows, always 0: episodes whose row is
        ``sum(sizes)`` run without noise (paired noisy / noise-free evaluations).
    """

    generators: Sequence[torch.Generator | None]
    sizes: Sequence[int]
    rows: Tensor
    zero_row: bool = False

    @classmethod
    def single(
        cls, generator: torch.Generator | None, n: int, device: torch.device | str
    ) -> NoiseStreams:
        """One stream, one row per episode (independent noise for every episode).

        Parameters
        ----------
        generator : torch.Generator or None
            The stream (the global RNG if None).
        n : int
            Episodes.
        device : torch.device or str
            Where the rows index lives.

        Returns
        -------
        NoiseStreams
        """
        return cls([generator], [int(n)], torch.arange(int(n), device=device))

    def draw(self, dtype: torch.dtype, device: torch.device) -> Tensor:
        """One step of noise: ``[sum(sizes)]`` standard normals in ``dtype``.

        Parameters
        ----------
        dtype : torch.dtype
            The domain's dtype (normals are drawn in float32 and cast).
        device : torch.device
            Where to draw them.

        Returns
        -------
        Tensor
            ``[sum(sizes)]``.
        """
        # float32 normals cast to the domain's dtype, exactly as Domain.controls draws them
        parts = [
            torch.randn(n, generator=g, dtype=torch.float32, device=device)
            for g, n in zip(self.generators, self.sizes, strict=True)
        ]
        if self.zero_row:
            parts.append(torch.zeros(1, dtype=torch.float32, device=device))
        noise = parts[0] if len(parts) == 1 else torch.cat(parts)
        return noise.to(dtype)


@dataclass(frozen=True)
class Episodes:
    """What :func:`simulate` returns, one entry per episode (in input order).

    Attributes
    ----------
    returns : Tensor
        ``[N]`` discounted returns ``Σ_t γ^t r_t`` in the domain's dtype.
    lengths : Tensor
        ``[N]`` int64 transitions taken (the terminating one included).
    terminated : Tensor
        ``[N]`` bool, True where the episode ended by termination before ``max_steps``
        ran out (False: cut by ``max_steps``, or stopped).
    transitions : int
        Transitions simulated, ``lengths.sum()``.
    stopped : Tensor
        ``[N]`` bool, True for the episodes of a block that ``on_blocks`` stopped early
        (their returns and lengths are partial).
    final_states : Tensor or None
        With ``simulate(..., final_states=True)``: ``[N, d]`` the state each episode cut by
        ``max_steps`` is in at the end (what a critic values); NaN rows for the episodes
        that terminated or were stopped. None otherwise.
    """

    returns: Tensor
    lengths: Tensor
    terminated: Tensor
    transitions: int
    stopped: Tensor
    final_states: Tensor | None = None


@labelled("simulate")
def simulate(
    domain: Domain,
    policy: Policy | PolicySet,
    states: Tensor,
    *,
    first_actions: Tensor | None = None,
    first_action_steps: int = 1,
    max_steps: int,
    generator: torch.Generator | None = None,
    noise: NoiseStreams | None = None,
    trace: bool | None = None,
    on_blocks: OnBlocks | None = None,
    sums_every: int = 1,
    final_states: bool = False,
) -> Episodes:
    """Run one episode from every row of ``states``, all in one batch.

    Parameters
    ----------
    domain : Domain
        The simulator; its ``gamma`` discounts the rewards.
    policy : Policy or PolicySet
        Maps raw states ``[n, d]`` to action indices ``[n]``. With a
        :class:`~torchdrcpi.policies.PolicySet` of ``P`` policies the ``N`` episodes form
        ``P`` equal blocks, block ``j`` following policy ``j``.
    states : Tensor
        ``[N, d]`` start states in the domain's dtype and on its device.
    first_actions : Tensor, optional
        ``[N]`` actions forced at the first step (Q-value rollouts); the policy acts from
        the second step on.
    first_action_steps : int
        With ``first_actions``: the forced action is taken for this many transitions
        (episodes that end earlier stop there), and the policy acts from the next one.
        1 (default) forces the first step only.
    max_steps : int
        Transitions per episode at most (the forced first one included).
    generator : torch.Generator, optional
        The noise source when ``noise`` is not given (one independent row per episode).
    noise : NoiseStreams, optional
        Several noise streams, or rows shared between episodes (common random numbers).
    trace : bool, optional
        Record the step with ``torch.jit.trace`` once it has run 256 steps in one batch
        layout (shorter calls stay eager); default: when the domain is
        :attr:`~torchdrcpi.domains.Domain.traceable`. Results are identical either way.
    on_blocks : callable, optional
        With a ``PolicySet``: called after every step ``t`` (from 0) as
        ``on_blocks(t, return_sums, alive_counts)``, with the sum of the discounted
        returns so far and the number of running episodes of every block (all blocks, in
        set order); it returns the blocks to stop now (e.g. candidates whose evaluation can
        no longer change a decision). Stopped episodes are flagged in
        :attr:`Episodes.stopped`.
    sums_every : int
        With ``on_blocks``: the return sums are computed (one more reduction and host
        transfer) only after every ``sums_every``-th step, and for the blocks that end
        (so that a block that has left the batch reports its final sum); after the other
        steps ``on_blocks`` gets None for them, and the live counts as always.
    final_states : bool
        Also return the states the episodes cut by ``max_steps`` end in
        (:attr:`Episodes.final_states`).

    Returns
    -------
    Episodes
    """
    forced, noise, members = _checked(
        domain,
        policy,
        states,
        first_actions,
        first_action_steps,
        max_steps,
        generator,
        noise,
        on_blocks,
        sums_every,
    )
    if trace is None:
        trace = bool(getattr(domain, "traceable", False))
    batch = LiveBatch(
        states, noise.rows, forced, keep_states=v.boolean(final_states, "final_states")
    )
    blocks = None
    if members is not None:
        block = states.shape[0] // len(members)
        blocks = Blocks(members, block, on_blocks, sums_every, domain.device)
        act, who = blocks.actor()
    else:
        # here, not at the top (see _checked)
        from torchdrcpi.policies.base import as_actor

        act, who = as_actor(policy), "the policy"  # type: ignore[arg-type]  # not a set
    stepper = Stepper(domain, trace, act, who)
    with torch.no_grad():
        _run(domain, batch, blocks, stepper, noise, max_steps, first_action_steps)
        batch.finish()
    # Removed rows were checked while live; their returns once more here, in one reduction.
    _check_finite(domain, None, batch.out_returns, None)
    # An episode that ran all max_steps without terminating was cut, not terminated; a
    # stopped one neither.
    terminated = ~batch.out_alive & ~batch.out_stopped
    lengths = batch.out_lengths
    return Episodes(
        batch.out_returns,
        lengths,
        terminated,
        int(lengths.sum()),
        batch.out_stopped,
        batch.out_states,
    )


def _checked(
    domain: Domain,
    policy: Policy | PolicySet,
    states: Tensor,
    first_actions: Tensor | None,
    first_action_steps: int,
    max_steps: int,
    generator: torch.Generator | None,
    noise: NoiseStreams | None,
    on_blocks: OnBlocks | None,
    sums_every: int,
) -> tuple[Tensor | None, NoiseStreams, list[Callable[[Tensor], Tensor]] | None]:
    """:func:`simulate`'s arguments checked: the forced actions (int64), the noise streams
    and the set's policies (None for a single policy)."""
    domain.check_states(states)
    n = states.shape[0]
    max_steps = v.positive_int(max_steps, "max_steps", high=None)
    if first_actions is not None:
        domain.check_actions(first_actions, n)
    v.integer(first_action_steps, "first_action_steps", low=1, high=max_steps)
    v.positive_int(sums_every, "sums_every", high=None)
    if first_action_steps > 1 and first_actions is None:
        raise ValueError("first_action_steps > 1 needs first_actions (the action to hold)")
    forced = None
    if first_actions is not None:
        forced = first_actions if first_actions.dtype == torch.int64 else first_actions.long()
    if noise is None:
        noise = NoiseStreams.single(generator, n, domain.device)
    elif noise.rows.shape != (n,):
        raise ValueError(f"noise.rows must have shape [{n}], got {list(noise.rows.shape)}")
    for g in noise.generators:
        domain.check_generator(g)
    # here, not at the top: importing any module of the policies package loads every
    # policy (the SVM's too), and the engine's module-level imports reach none of them
    # (tests/policies/test_policies.py checks it)
    from torchdrcpi.policies.batch import PolicySet

    members = policy.policies if isinstance(policy, PolicySet) else None
    if on_blocks is not None and members is None:
        raise ValueError("on_blocks needs a PolicySet")
    if members is not None and n % len(members):
        raise ValueError(
            f"{n} episodes cannot form {len(members)} equal blocks, one per policy of the set"
        )
    return forced, noise, members


def _run(
    domain: Domain,
    batch: LiveBatch,
    blocks: Blocks | None,
    stepper: StepsBatch,
    noise: NoiseStreams | None,
    max_steps: int,
    first_action_steps: int,
    finite: bool = True,
) -> None:
    """The engine's loop: step ``batch`` until every episode has ended, was stopped, or
    ran ``max_steps``.

    ``noise`` None: the stepper draws its own noise. ``finite``: check the states and
    returns every :data:`_FINITE_EVERY` steps and at the end.
    """
    dtype, device = domain.dtype, domain.device
    noisy = noise is not None and domain.noise_std > 0
    zero_noise = torch.zeros(0, dtype=dtype, device=device)
    # γ^t tabulated a chunk at a time as the steps reach it (nothing sized by max_steps)
    powers, discounts, base, end = Powers(domain.gamma, max_steps), zero_noise, 0, 0
    for t in range(max_steps):
        if t == end:
            chunk = powers.chunk(t)
            base, end = t, t + len(chunk)
            discounts = torch.tensor(chunk, dtype=dtype, device=device)
        eps = zero_noise
        if noisy:
            assert noise is not None and batch.rows is not None
            eps = noise.draw(dtype, device).index_select(0, batch.rows)
        held = batch.forced if batch.forced is not None and t < first_action_steps else None
        batch.s, batch.alive, batch.returns, batch.lengths = stepper(
            held, batch.s, eps, batch.alive, batch.returns, batch.lengths, discounts[t - base]
        )
        finished = None
        if blocks is None:
            n_alive = int(batch.alive.sum())
        else:
            n_alive, finished = blocks.observe(t, batch.alive, batch.returns)
        last = n_alive == 0 or t + 1 == max_steps
        if finite and (last or (t + 1) % _FINITE_EVERY == 0):
            _check_finite(domain, batch.s, batch.returns, t)
        held_next = t + 1 < first_action_steps
        if last or not _settle(batch, blocks, stepper, finished, n_alive, held_next):
            return


def _settle(
    batch: LiveBatch,
    blocks: Blocks | None,
    stepper: StepsBatch,
    finished: list[bool] | None,
    n_alive: int,
    held_next: bool,
) -> bool:
    """Remove ended rows where it pays, or the blocks that finished; False once none is
    left (every remaining block was stopped)."""
    if blocks is None or finished is None:
        keep = batch.worth_compacting(n_alive)
        if keep is not None:
            batch.compact(keep, held_next)
        return keep is None or batch.ids.numel() > 0
    if not any(finished):
        return True
    # Drop the blocks whose episodes have all ended (or that were stopped); the rest keep
    # their layout.
    keep = blocks.leave(finished, batch)
    actor = blocks.actor() if blocks.members else None  # (none left: all ended or stopped)
    batch.compact(keep, held_next)
    if actor is None or batch.ids.numel() == 0:
        return False
    # the new layout (fewer blocks) needs its own step, recorded in its turn
    assert isinstance(stepper, Stepper)  # policy sets run on the engine's own stepper
    stepper.relayout(*actor)
    return True


@dataclass(frozen=True)
class Visited:
    """What :func:`visited_states` returns.

    Attributes
    ----------
    states : Tensor
        ``[n, d]`` states drawn from those the policy visited.
    pool : int
        How many (episode, step) states the episodes visited, the draw's population.
    transitions : int
        Transitions simulated.
    """

    states: Tensor
    pool: int
    transitions: int


@labelled("visited_states")
def visited_states(
    domain: Domain,
    policy: Policy,
    n: int,
    *,
    episodes: int,
    max_steps: int,
    generator: torch.Generator,
) -> Visited:
    """``n`` states drawn uniformly from those ``policy`` visits in episodes from D.

    ``episodes`` episodes start from :meth:`~torchdrcpi.domains.Domain.sample_initial`
    and follow ``policy`` under the domain's control noise for at most ``max_steps``
    transitions; every state an episode is in before one of its transitions (its start
    included, the state it terminates in excluded: no decision is taken there) joins the
    pool, and ``n`` states are drawn from the pool without replacement (with replacement
    when the pool is smaller than ``n``).

    Parameters
    ----------
    domain : Domain
        The simulator, with its noise.
    policy : Policy
        Maps raw states ``[m, d]`` to action indices ``[m]``.
    n : int
        States to draw (>= 0).
    episodes : int
        Episodes from D (>= 1).
    max_steps : int
        Transitions per episode at most (>= 1).
    generator : torch.Generator
        On the domain's device: the initial states, the noise and the draw.

    Returns
    -------
    Visited
    """
    n = v.non_negative_int(n, "n", high=None)
    episodes = v.positive_int(episodes, "episodes", high=None)
    max_steps = v.positive_int(max_steps, "max_steps", high=None)
    domain.check_generator(generator)
    s = domain.sample_initial(episodes, generator)
    pool: list[Tensor] = []
    # every state before a transition; ended episodes leave the batch at once
    batch = follow(
        domain,
        policy,
        s,
        generator,
        max_steps,
        observe=lambda before, after, alive: pool.append(before),
        check=True,
        compact_at=(1, 0.0),
        finite=True,
    )
    states = torch.cat(pool)
    m = states.shape[0]
    if n <= m:
        pick = torch.randperm(m, generator=generator, device=states.device)[:n]
    else:
        pick = torch.randint(m, (n,), generator=generator, device=states.device)
    return Visited(states[pick], m, int(batch.out_lengths.sum()))


class _DomainStepper:
    """A stepper through :meth:`Domain.step <torchdrcpi.domains.Domain.step>` itself: its
    noise drawn from ``generator`` for the rows in the batch at every step, exactly as a
    loop of ``Domain.step`` calls draws it; the rewards are not summed."""

    def __init__(
        self,
        domain: Domain,
        policy: Callable[[Tensor], Tensor],
        generator: torch.Generator | None,
        observe: Callable[[Tensor, Tensor, Tensor], object],
        check: bool,
    ) -> None:
        self.domain, self.policy, self.generator = domain, policy, generator
        self.observe, self.check = observe, check
        self.first = True  # the first transition checks the domain's outputs

    def __call__(
        self,
        held: Tensor | None,
        s: Tensor,
        eps: Tensor,
        alive: Tensor,
        returns: Tensor,
        lengths: Tensor,
        disc: Tensor,
    ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        a = self.policy(s)
        if self.check:
            check_actions(a, s.shape[0], self.domain, "the policy")
        s_next, r, term = self.domain.step(s, a.long(), self.generator, validate=False)
        if self.first:
            self.first = False
            check_outputs(self.domain, s.shape[0], s_next, r, term)
        self.observe(s, s_next, alive)
        lengths = lengths + alive.long()
        alive = alive & ~term
        return torch.where(alive[:, None], s_next, s), alive, returns, lengths


def follow(
    domain: Domain,
    policy: Callable[[Tensor], Tensor],
    states: Tensor,
    generator: torch.Generator | None,
    max_steps: int,
    *,
    observe: Callable[[Tensor, Tensor, Tensor], object],
    check: bool,
    compact_at: tuple[float, float],
    finite: bool,
) -> LiveBatch:
    """Episodes from ``states`` under ``policy`` through the engine, stepped by the
    domain's own :meth:`~torchdrcpi.domains.Domain.step` (its noise from ``generator``).

    Parameters
    ----------
    domain : Domain
        The simulator (noise-free: nothing is drawn).
    policy : callable
        Raw states ``[n, d]`` -> action indices ``[n]``, called as it is.
    states : Tensor
        ``[N, d]`` start states (already checked).
    generator : torch.Generator or None
        The noise source.
    max_steps : int
        Transitions per episode at most (0: none).
    observe : callable
        Called at every step as ``observe(states, next_states, alive)`` with the batch
        rows before the step, where they went, and which were running.
    check : bool
        Check the policy's actions at every step.
    compact_at : (float, float)
        When ended episodes leave the batch (:class:`~torchdrcpi._engine_batch.LiveBatch`).
    finite : bool
        Raise ``ValueError`` for NaN or infinite states (see :func:`simulate`).

    Returns
    -------
    LiveBatch
        The batch after the run, its results written out (``out_lengths``...).
    """
    batch = LiveBatch(states, None, None, compact_at)
    stepper = _DomainStepper(domain, policy, generator, observe, check)
    with torch.no_grad():
        _run(domain, batch, None, stepper, None, max_steps, 0, finite)
        batch.finish()
    return batch


def _check_finite(domain: Domain, s: Tensor | None, returns: Tensor, t: int | None) -> None:
    """Raise ``ValueError`` if a state of ``s`` or a return is NaN or infinite."""
    ok = torch.isfinite(returns).all()
    if s is not None:
        ok = ok & torch.isfinite(s).all()
    if bool(ok):
        return
    where = "" if t is None else f" by step {t + 1}"
    example = ""
    if s is not None:
        bad = ~torch.isfinite(s).all(dim=1)
        if bool(bad.any()):
            example = f"; e.g. a state became {s[int(bad.nonzero()[0, 0])].tolist()}"
    names = ", ".join(domain.state_names) or f"{domain.state_dim} variables"
    raise ValueError(
        f"domain {domain.name!r} produced NaN or infinite states or rewards{where} (state: "
        f"{names}){example}; its physics overflowed with the parameters {domain.params!r} "
        "(e.g. a huge time step, force or gravity, or a tiny length); results would be "
        "meaningless, so the run stops"
    )
