"""The one batched episode engine: every rollout and every evaluation runs through
:func:`simulate`.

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
steps save, so a call records its step only once it has run ``_RECORD_AFTER`` steps in one
batch layout: short calls (most rollouts) stay eager and never pay for it.

Non-finite values: a transition that overflows (a huge time step or force, a custom domain
returning NaN) gives NaN states, and as every comparison with NaN is false such an episode
would never terminate, or never "fall". Every few steps and at the end the engine checks
that the live states and the returns are finite and raises ``ValueError`` naming the
domain, its parameters and the state variables otherwise; finite runs are unaffected.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch
from torch import Tensor

from torchdrcpi import _validate as v
from torchdrcpi.domains import Domain

if TYPE_CHECKING:
    from torchdrcpi.policies.base import Policy
    from torchdrcpi.policies.batch import PolicySet

__all__ = ["Episodes", "NoiseStreams", "Visited", "simulate", "visited_states"]

# Remove ended episodes once this many (and this fraction) of the batch have ended: below
# that, masking them costs less than compacting every tensor of the batch.
_COMPACT_MIN_ENDED = 256
_COMPACT_FRACTION = 0.125
# Check that the live states and returns are finite every this many steps and at the end:
# one reduction and one host transfer per check, next to the per-step one that exists.
_FINITE_EVERY = 64
# Record the step (with trace) once it has run this many steps eagerly in one layout: a
# recording costs 10-30 ms on a CPU, about what 250 replayed steps save (~50-100 µs each).
_RECORD_AFTER = 256


@dataclass(frozen=True)
class NoiseStreams:
    """Where the control noise of a batch of episodes comes from.

    Parameters
    ----------
    generators : sequence of torch.Generator
        One generator per stream, on the domain's device.
    sizes : sequence of int
        Rows of each stream: stream ``j`` draws ``sizes[j]`` normals per step.
    rows : Tensor
        ``[N]`` int64, the noise row of every episode, indexing the concatenation of the
        streams' rows (stream 0's rows first).
    zero_row : bool
        One more row after the streams' rows, always 0: episodes whose row is
        ``sum(sizes)`` run without noise (paired noisy / noise-free evaluations).
    """

    generators: Sequence[torch.Generator]
    sizes: Sequence[int]
    rows: Tensor
    zero_row: bool = False

    @classmethod
    def single(cls, generator: torch.Generator | None, n: int, device) -> NoiseStreams:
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
    """

    returns: Tensor
    lengths: Tensor
    terminated: Tensor
    transitions: int
    stopped: Tensor


def _check_actions(actions, n: int, domain: Domain, who: str) -> None:
    """Once per simulation: a policy's output must be valid action indices."""
    try:
        domain.check_actions(actions, n)
    except (TypeError, ValueError) as exc:
        raise type(exc)(
            f"{who} returned invalid actions: {exc}; allowed: [0, {domain.n_actions}) "
            f"{domain.action_names}, integer indices, one per state"
        ) from None


def _advance(domain: Domain, noise_std: float):
    """The domain part of a step, shared by the eager and the recorded paths."""
    values = domain.actions

    def advance(s, a, noise, alive, returns, lengths, discount):
        u = values.index_select(0, a)
        if noise_std > 0.0:
            u = u + noise * noise_std
        s_next, r, term = domain.transition(s, u, validate=False)  # start states checked
        returns = returns + torch.where(alive, r, 0.0) * discount
        lengths = lengths + alive.long()
        alive = alive & ~term
        # Ended episodes keep their last state, so the policy never sees what lies past a
        # termination (which may be outside the domain's valid region).
        s = torch.where(alive[:, None], s_next, s)
        return s, alive, returns, lengths

    return advance


def _same(x: Tensor, y: Tensor) -> bool:
    """Equal values; NaN equal to NaN (overflowed states are reported by _check_finite)."""
    if torch.equal(x, y):
        return True
    return x.is_floating_point() and torch.allclose(x, y, rtol=0.0, atol=0.0, equal_nan=True)


def _record(fn, args, who: str):
    """``torch.jit.trace(fn)`` if it replays ``fn`` exactly on ``args``, else ``fn``."""
    try:
        with warnings.catch_warnings():
            # Only the tracer's own notes: torch deprecates jit.trace itself, and it flags
            # Python branches on sizes (the replay is checked against the eager step below).
            warnings.filterwarnings("ignore", "`torch.jit.trace` is deprecated", DeprecationWarning)
            warnings.simplefilter("ignore", torch.jit.TracerWarning)
            traced = torch.jit.trace(fn, args, check_trace=False)
        same = all(_same(x, y) for x, y in zip(fn(*args), traced(*args), strict=True))
    except Exception:  # tracing is an optimisation: any failure means eager
        return fn
    if not same:
        warnings.warn(
            f"{who}: the recorded step differs from the eager one (is the transition "
            "free of value-dependent branches?); running eagerly",
            RuntimeWarning,
            stacklevel=3,
        )
        return fn
    return traced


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
    on_blocks: Callable[[int, list[float] | None, list[int]], Sequence[int]] | None = None,
    sums_every: int = 1,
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

    Returns
    -------
    Episodes
    """
    domain.check_states(states)
    n = states.shape[0]
    if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1:
        raise ValueError(f"max_steps must be an integer >= 1, got {max_steps!r}")
    if first_actions is not None:
        domain.check_actions(first_actions, n)
    if (
        isinstance(first_action_steps, bool)
        or not isinstance(first_action_steps, int)
        or not 1 <= first_action_steps <= max_steps
    ):
        raise ValueError(
            f"first_action_steps must be an integer in [1, max_steps] = [1, {max_steps}], "
            f"got {first_action_steps!r}"
        )
    if isinstance(sums_every, bool) or not isinstance(sums_every, int) or sums_every < 1:
        raise ValueError(f"sums_every must be an integer >= 1, got {sums_every!r}")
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
    # (tests/test_policies.py checks it)
    from torchdrcpi.policies.base import as_actor
    from torchdrcpi.policies.batch import PolicySet

    members = policy.policies if isinstance(policy, PolicySet) else None
    if on_blocks is not None and members is None:
        raise ValueError("on_blocks needs a PolicySet")
    if members is not None and n % len(members):
        raise ValueError(
            f"{n} episodes cannot form {len(members)} equal blocks, one per policy of the set"
        )
    block = n // len(members) if members is not None else n
    if trace is None:
        trace = bool(getattr(domain, "traceable", False))

    device, dtype = domain.device, domain.dtype
    noise_std = domain.noise_std
    advance = _advance(domain, noise_std)
    out_returns = torch.zeros(n, dtype=dtype, device=device)
    out_lengths = torch.zeros(n, dtype=torch.long, device=device)
    out_alive = torch.zeros(n, dtype=torch.bool, device=device)
    out_stopped = torch.zeros(n, dtype=torch.bool, device=device)

    def actor_for(live_members):
        if live_members is None:
            return as_actor(policy), "the policy"
        return PolicySet(live_members).actor(block, device), "a policy of the set"

    # The live batch: everything below is indexed by batch row, `ids` maps rows to episodes.
    ids = torch.arange(n, device=device)
    s, rows = states, noise.rows
    returns = torch.zeros(n, dtype=dtype, device=device)
    lengths = torch.zeros(n, dtype=torch.long, device=device)
    alive = torch.ones(n, dtype=torch.bool, device=device)
    live_members = members
    live_blocks = list(range(len(members))) if members is not None else None
    block_sums = [0.0] * len(members) if members is not None else None
    block_alive = [block] * len(members) if members is not None else None
    act, who = actor_for(live_members)
    zero_noise = torch.zeros(0, dtype=dtype, device=device)
    discounts, d = [], 1.0
    for _ in range(max_steps):  # γ^t by repeated products, in double precision
        discounts.append(d)
        d *= domain.gamma
    discounts = torch.tensor(discounts, dtype=dtype, device=device)
    step = None  # the policy + domain step, eager until recorded (see _RECORD_AFTER)
    eager_steps = 0  # steps run eagerly in the current layout
    with torch.no_grad():
        for t in range(max_steps):
            eps = noise.draw(dtype, device).index_select(0, rows) if noise_std > 0 else zero_noise
            disc = discounts[t]
            if forced is not None and t < first_action_steps:
                s, alive, returns, lengths = advance(s, forced, eps, alive, returns, lengths, disc)
            elif step is None:
                a = act(s)
                _check_actions(a, s.shape[0], domain, who)
                a = a if a.dtype == torch.int64 else a.long()
                s, alive, returns, lengths = advance(s, a, eps, alive, returns, lengths, disc)
                step = _make_step(act, advance, False, None, domain)
            else:
                s, alive, returns, lengths = step(s, eps, alive, returns, lengths, disc)
            if step is not None:
                eager_steps += 1
                if trace and eager_steps == _RECORD_AFTER:  # long enough to pay for it
                    step = _make_step(
                        act, advance, True, (s, eps, alive, returns, lengths, disc), domain
                    )
            stop: set[int] = set()
            if live_members is None:
                n_alive = int(alive.sum())
                finished = None
            else:  # one host transfer per step: the live count of each block (and return sums)
                shape = (len(live_members), block)
                counts = alive.view(shape).sum(1).tolist()
                if on_blocks is not None:
                    check = (t + 1) % sums_every == 0
                    if check or 0 in counts:  # a block that leaves keeps its final sum
                        sums = returns.view(shape).sum(1).tolist()
                        for j, c, r in zip(live_blocks, counts, sums, strict=True):
                            if check or c == 0:
                                block_sums[j] = r
                    for j, c in zip(live_blocks, counts, strict=True):
                        block_alive[j] = c
                    given = list(block_sums) if check else None
                    stop = {int(j) for j in on_blocks(t, given, list(block_alive))}
                n_alive = sum(counts)
                finished = [c == 0 or j in stop for c, j in zip(counts, live_blocks, strict=True)]
            if n_alive == 0 or t + 1 == max_steps or (t + 1) % _FINITE_EVERY == 0:
                _check_finite(domain, s, returns, t)
            if n_alive == 0 or t + 1 == max_steps:
                break
            if finished is not None:
                if not any(finished):
                    continue
                # Drop the blocks whose episodes have all ended (or that were stopped); the
                # rest keep their layout.
                keep_blocks = [j for j, f in enumerate(finished) if not f]
                for j, f in enumerate(finished):
                    # a block whose episodes all ended at this step is complete, not stopped
                    if f and counts[j] > 0 and live_blocks[j] in stop:
                        out_stopped[ids[j * block : (j + 1) * block]] = True
                keep = torch.cat(
                    [torch.arange(j * block, (j + 1) * block, device=device) for j in keep_blocks]
                    or [ids[:0]]
                )
                live_members = [live_members[j] for j in keep_blocks]
                live_blocks = [live_blocks[j] for j in keep_blocks]
                if keep_blocks:  # (none left: every block ended or was stopped)
                    act, who = actor_for(live_members)
            else:
                n_ended = s.shape[0] - n_alive
                if n_ended < _COMPACT_MIN_ENDED or n_ended < _COMPACT_FRACTION * s.shape[0]:
                    continue
                keep = alive.nonzero().squeeze(1)
            gone = torch.ones(s.shape[0], dtype=torch.bool, device=device)
            gone[keep] = False
            out_returns[ids[gone]] = returns[gone]
            out_lengths[ids[gone]] = lengths[gone]
            out_alive[ids[gone]] = alive[gone]
            ids, s, rows = ids[keep], s[keep], rows[keep]
            if forced is not None and t + 1 < first_action_steps:  # still held: its rows too
                forced = forced[keep]
            returns, lengths, alive = returns[keep], lengths[keep], alive[keep]
            if ids.numel() == 0:  # every remaining block was stopped
                break
            if finished is not None:
                # the new layout (fewer blocks) needs its own step, recorded in its turn
                step, eager_steps = _make_step(act, advance, False, None, domain), 0
        if ids.numel():
            out_returns[ids] = returns
            out_lengths[ids] = lengths
            out_alive[ids] = alive
    # Removed rows were checked while live; their returns once more here, in one reduction.
    _check_finite(domain, None, out_returns, None)
    # An episode that ran all max_steps without terminating was cut, not terminated; a
    # stopped one neither.
    terminated = ~out_alive & ~out_stopped
    return Episodes(out_returns, out_lengths, terminated, int(out_lengths.sum()), out_stopped)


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
    transitions = 0
    with torch.no_grad():
        for t in range(max_steps):
            pool.append(s)
            a = policy(s)
            _check_actions(a, s.shape[0], domain, "the policy")
            s, _, terminated = domain.step(s, a.long(), generator, validate=False)
            transitions += s.shape[0]
            s = s[~terminated]
            if (t + 1) % _FINITE_EVERY == 0 or s.shape[0] == 0 or t + 1 == max_steps:
                _check_finite(domain, s, s.new_zeros(0), t)
            if s.shape[0] == 0:
                break
    states = torch.cat(pool)
    m = states.shape[0]
    if n <= m:
        pick = torch.randperm(m, generator=generator, device=states.device)[:n]
    else:
        pick = torch.randint(m, (n,), generator=generator, device=states.device)
    return Visited(states[pick], m, transitions)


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


def _make_step(act, advance, trace, args, domain):
    """The step from the second policy call on: policy + domain, recorded when allowed.

    The library's own policies are recorded with the domain in one graph; a user's policy
    (which may branch on values) stays eager and only the domain part is recorded.
    ``args`` are example inputs ``(states, noise, alive, returns, lengths, discount)``
    (only read when ``trace``).
    """

    def step(s, eps, alive, returns, lengths, disc):
        return advance(s, act(s), eps, alive, returns, lengths, disc)

    if not trace:
        return step
    who = f"domain {domain.name!r}"
    s = args[0]
    if getattr(act, "recordable_rows", 0) >= s.shape[0]:
        return _record(step, args, who)
    # example actions (every action, in turn), not a policy call: a policy may cost a lot
    # (a planner) or count its calls, and only the domain part is recorded here
    a = torch.arange(s.shape[0], device=s.device) % domain.n_actions
    recorded = _record(advance, (s, a, *args[1:]), who)
    if recorded is advance:
        return step

    def mixed(s, eps, alive, returns, lengths, disc):
        return recorded(s, act(s).long(), eps, alive, returns, lengths, disc)

    return mixed
