"""The episode engine's live batch and its block tracker.

:class:`LiveBatch` holds the running episodes, indexed by batch row (``ids`` maps rows to
episodes), and removes ended ones, writing their results out. :class:`Blocks` follows the
blocks of a :class:`~torchdrcpi.policies.PolicySet` batch: their live counts and return
sums, the stop rule ``on_blocks``, and which rows stay when blocks leave.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from torch import Tensor

# Remove ended episodes once this many (and this fraction) of the batch have ended: below
# that, masking them costs less than compacting every tensor of the batch.
COMPACT_MIN_ENDED = 256
COMPACT_FRACTION = 0.125

#: ``on_blocks(step, return_sums or None, alive_counts) -> blocks to stop``.
OnBlocks = Callable[[int, list[float] | None, list[int]], Sequence[int]]
Actor = Callable[[Tensor], Tensor]


class LiveBatch:
    """The running episodes, row by row, and the results of those that left.

    Parameters
    ----------
    states : Tensor
        ``[N, d]`` start states.
    rows : Tensor or None
        ``[N]`` the episodes' noise rows (None: the stepper draws its own noise).
    forced : Tensor or None
        ``[N]`` int64 actions held at the first steps.
    compact_at : (float, float)
        Remove the ended episodes once at least this many, and this fraction of the
        batch, have ended (default: when it pays; ``(1, 0)``: at once; ``(inf, 1)``:
        never, batch row = episode throughout).
    """

    def __init__(
        self,
        states: Tensor,
        rows: Tensor | None,
        forced: Tensor | None,
        compact_at: tuple[float, float] = (COMPACT_MIN_ENDED, COMPACT_FRACTION),
        keep_states: bool = False,
    ) -> None:
        n, dtype, device = states.shape[0], states.dtype, states.device
        self.device = device
        self.out_returns = torch.zeros(n, dtype=dtype, device=device)
        self.out_lengths = torch.zeros(n, dtype=torch.long, device=device)
        self.out_alive = torch.zeros(n, dtype=torch.bool, device=device)
        self.out_stopped = torch.zeros(n, dtype=torch.bool, device=device)
        self.ids = torch.arange(n, device=device)
        self.s, self.rows, self.forced = states, rows, forced
        self.returns = torch.zeros(n, dtype=dtype, device=device)
        self.lengths = torch.zeros(n, dtype=torch.long, device=device)
        self.alive = torch.ones(n, dtype=torch.bool, device=device)
        self.compact_at = compact_at
        # the states of the episodes still running at the end (NaN for the others)
        self.out_states = torch.full_like(states, float("nan")) if keep_states else None

    def worth_compacting(self, n_alive: int) -> Tensor | None:
        """The rows to keep if enough episodes have ended to make removing them pay.

        Parameters
        ----------
        n_alive : int
            Running episodes of the batch.

        Returns
        -------
        Tensor or None
            The live rows, or None (keep the layout).
        """
        n_ended = self.s.shape[0] - n_alive
        least, fraction = self.compact_at
        if n_ended < least or n_ended < fraction * self.s.shape[0]:
            return None
        return self.alive.nonzero().squeeze(1)

    def compact(self, keep: Tensor, forced_next: bool) -> None:
        """Keep the rows ``keep``; write the others' results out.

        Parameters
        ----------
        keep : Tensor
            int64 rows that stay, in order.
        forced_next : bool
            Whether the next step still holds the forced actions (their rows stay too).
        """
        gone = torch.ones(self.s.shape[0], dtype=torch.bool, device=self.device)
        gone[keep] = False
        self.out_returns[self.ids[gone]] = self.returns[gone]
        self.out_lengths[self.ids[gone]] = self.lengths[gone]
        self.out_alive[self.ids[gone]] = self.alive[gone]
        self.ids, self.s = self.ids[keep], self.s[keep]
        if self.rows is not None:
            self.rows = self.rows[keep]
        if self.forced is not None and forced_next:
            self.forced = self.forced[keep]
        self.returns, self.lengths, self.alive = (
            self.returns[keep],
            self.lengths[keep],
            self.alive[keep],
        )

    def finish(self) -> None:
        """Write the results of the rows still in the batch out."""
        if self.ids.numel():
            self.out_returns[self.ids] = self.returns
            self.out_lengths[self.ids] = self.lengths
            self.out_alive[self.ids] = self.alive
            if self.out_states is not None:
                running = self.ids[self.alive]
                self.out_states[running] = self.s[self.alive]


class Blocks:
    """The blocks of a policy-set batch: one per policy, ``block`` rows each, in order.

    Parameters
    ----------
    members : list of callable
        The set's policies.
    block : int
        Episodes per block.
    on_blocks : callable or None
        The stop rule (see :func:`torchdrcpi.episodes.simulate`).
    sums_every : int
        Steps between two return sums given to ``on_blocks``.
    device : torch.device
        The batch's device.
    """

    def __init__(
        self,
        members: list[Actor],
        block: int,
        on_blocks: OnBlocks | None,
        sums_every: int,
        device: torch.device,
    ) -> None:
        self.members = members  # the live blocks' policies
        self.live = list(range(len(members)))  # the live blocks' indices in the set
        self.sums = [0.0] * len(members)
        self.alive = [block] * len(members)
        self.block, self.on_blocks, self.sums_every = block, on_blocks, sums_every
        self.device = device
        self.counts: list[int] = []
        self.stop: set[int] = set()

    def actor(self) -> tuple[Actor, str]:
        """The live blocks' actor and how a message names a policy of them.

        Returns
        -------
        tuple
            ``(actor, who)``.
        """
        # here, not at the top: the policies package imports the engine (the planner)
        from torchdrcpi.policies.batch import PolicySet

        return PolicySet(self.members).actor(self.block, self.device), "a policy of the set"

    def observe(self, t: int, alive: Tensor, returns: Tensor) -> tuple[int, list[bool]]:
        """After step ``t``: the live counts, the stop rule, and the blocks that end.

        Parameters
        ----------
        t : int
            The step just taken (from 0).
        alive, returns : Tensor
            The batch's alive flags and returns.

        Returns
        -------
        n_alive : int
            Running episodes.
        finished : list of bool
            Per live block: all its episodes ended, or it was stopped.
        """
        # one host transfer per step: the live count of each block (and return sums)
        shape = (len(self.members), self.block)
        counts: list[int] = alive.view(shape).sum(1).tolist()
        self.counts, self.stop = counts, set()
        if self.on_blocks is not None:
            self.stop = self._ask(t, counts, returns, shape)
        finished = [c == 0 or j in self.stop for c, j in zip(counts, self.live, strict=True)]
        return sum(counts), finished

    def _ask(self, t: int, counts: list[int], returns: Tensor, shape: tuple[int, int]) -> set[int]:
        """Update the blocks' sums and counts, and ask ``on_blocks`` which to stop."""
        assert self.on_blocks is not None
        check = (t + 1) % self.sums_every == 0
        if check or 0 in counts:  # a block that leaves keeps its final sum
            sums = returns.view(shape).sum(1).tolist()
            for j, c, r in zip(self.live, counts, sums, strict=True):
                if check or c == 0:
                    self.sums[j] = r
        for j, c in zip(self.live, counts, strict=True):
            self.alive[j] = c
        given = list(self.sums) if check else None
        return {int(j) for j in self.on_blocks(t, given, list(self.alive))}

    def leave(self, finished: list[bool], batch: LiveBatch) -> Tensor:
        """Drop the finished blocks; flag the stopped ones' episodes in ``batch``.

        Parameters
        ----------
        finished : list of bool
            From :meth:`observe`.
        batch : LiveBatch
            The batch (its ``out_stopped`` is set for the stopped blocks).

        Returns
        -------
        Tensor
            The rows that stay (the other blocks keep their layout).
        """
        block, ids = self.block, batch.ids
        keep_blocks = [j for j, f in enumerate(finished) if not f]
        for j, f in enumerate(finished):
            # a block whose episodes all ended at this step is complete, not stopped
            if f and self.counts[j] > 0 and self.live[j] in self.stop:
                batch.out_stopped[ids[j * block : (j + 1) * block]] = True
        keep = torch.cat(
            [torch.arange(j * block, (j + 1) * block, device=self.device) for j in keep_blocks]
            or [ids[:0]]
        )
        self.members = [self.members[j] for j in keep_blocks]
        self.live = [self.live[j] for j in keep_blocks]
        return keep


# Discounts are tabulated this many steps at a time, as the steps reach them: nothing is
# sized by max_steps (which may be huge when every episode ends at once).
POWERS_CHUNK = 4096


class Powers:
    """``γ^t`` for ``t = 0, 1, ...``, by repeated products in double precision, one chunk
    of :data:`POWERS_CHUNK` values at a time.

    Every value is the one a whole table ``d = 1; d *= γ`` gives, whatever the chunking:
    the product runs on from one chunk to the next.

    Parameters
    ----------
    gamma : float
        The discount factor.
    limit : int
        Steps at most (no chunk goes past it).
    """

    def __init__(self, gamma: float, limit: int) -> None:
        self.gamma, self.limit = gamma, limit
        self.start = 0  # the first step of the current chunk
        self.values: list[float] = []
        self._next = 1.0  # γ^t of the first step after the chunk

    def chunk(self, t: int) -> list[float]:
        """The chunk holding step ``t`` (the steps are asked for in increasing order).

        Parameters
        ----------
        t : int
            A step in ``[start, limit)``.

        Returns
        -------
        list of float
            ``values[t - start]`` is ``γ^t``.
        """
        while t >= self.start + len(self.values) and self.start + len(self.values) < self.limit:
            self.start += len(self.values)
            d, gamma, values = self._next, self.gamma, []
            for _ in range(min(POWERS_CHUNK, self.limit - self.start)):
                values.append(d)
                d *= gamma
            self.values, self._next = values, d
        return self.values

    def __getitem__(self, t: int) -> float:
        return self.chunk(t)[t - self.start]
