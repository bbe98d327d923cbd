"""π0: the seeded random deterministic initial policy over a grid of the scaled box."""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import torch
from torch import Tensor

from torchdrcpi import _validate as v
from torchdrcpi._limits import check_memory
from torchdrcpi.domains import Domain
from torchdrcpi.policies import _format
from torchdrcpi.policies.base import Policy, check_states

if TYPE_CHECKING:
    from torchdrcpi.policies._numpy import NumpyActor

__all__ = ["RandomGridPolicy"]


class RandomGridPolicy(Policy):
    """A random action per cell of a ``resolution ** d`` grid over the scaled state box.

    Parameters
    ----------
    domain : Domain
        Gives the state box (for scaling), the number of actions, device and dtype.
    seed : int
        Seeds the table of actions (a :class:`torch.Generator` on the CPU).
    resolution : int, optional
        Cells per dimension; default 10 (100 cells in 2-D, 10^4 in 4-D).
    """

    def __init__(self, domain: Domain, seed: int, resolution: int = 10) -> None:
        v.instance(domain, "domain", Domain)
        seed = v.integer(seed, "seed", low=0, high=2**64 - 1)
        resolution = v.positive_int(resolution, "resolution")
        n_cells = resolution**domain.state_dim
        check_memory({"initial policy grid": n_cells * 8}, domain.device)
        self.domain = domain
        self.resolution = resolution
        g = torch.Generator().manual_seed(seed)
        self.table = torch.randint(domain.n_actions, (n_cells,), generator=g).to(domain.device)
        self._strides = (self.resolution ** torch.arange(domain.state_dim)).to(domain.device)

    def __call__(self, states: Tensor) -> Tensor:
        check_states(states, self.domain)
        return self._act(states)

    def _describe(self) -> dict[str, Any]:
        return {"resolution": self.resolution}

    def save(self, path: str | os.PathLike) -> None:
        """Write the policy to ``path`` (its table of actions, plain tensors and JSON).

        :func:`~torchdrcpi.policies.load_policy` reads it back; the loaded policy takes the
        same actions. The write is atomic and the file carries a checksum, as for
        :meth:`SVMPolicy.save`.

        Parameters
        ----------
        path : str or os.PathLike
            The file; its folder must exist.
        """
        _format.write(
            path,
            self.domain,
            {"kind": _format.RANDOM_GRID_KIND, "resolution": self.resolution},
            {"table": self.table.cpu()},
        )

    @classmethod
    def from_table(cls, domain: Domain, table: Tensor, resolution: int) -> RandomGridPolicy:
        """A policy with a given table of actions (as :meth:`save` writes it).

        Parameters
        ----------
        domain : Domain
            Gives the state box, the number of actions, device and dtype.
        table : Tensor
            ``[resolution ** d]`` integer actions, one per grid cell.
        resolution : int
            Cells per dimension.

        Returns
        -------
        RandomGridPolicy
        """
        resolution = int(resolution)
        table = torch.as_tensor(table)
        if (
            resolution < 1
            or table.ndim != 1
            or table.shape[0] != resolution**domain.state_dim
            or table.dtype.is_floating_point
            or (table.numel() and not 0 <= int(table.min()) <= int(table.max()) < domain.n_actions)
        ):
            raise ValueError(
                f"a table of {resolution}^{domain.state_dim} action indices in "
                f"[0, {domain.n_actions}) is needed, got shape {tuple(table.shape)}"
            )
        policy = cls.__new__(cls)
        policy.domain = domain
        policy.resolution = resolution
        policy.table = table.long().to(domain.device)
        policy._strides = (resolution ** torch.arange(domain.state_dim)).to(domain.device)
        return policy

    def _act(self, states: Tensor) -> Tensor:
        z = self.domain.scale(states)
        cells = ((z + 1.0) * (0.5 * self.resolution)).long().clamp_(0, self.resolution - 1)
        return self.table[(cells * self._strides).sum(dim=1)]

    def _numpy_actor(self) -> NumpyActor | None:
        """The NumPy actor (:func:`torchdrcpi.policies._numpy.grid_actor`); None for a
        subclass that acts otherwise (its own ``__call__`` or ``_act``)."""
        cls = type(self)
        if cls.__call__ is not RandomGridPolicy.__call__ or cls._act is not RandomGridPolicy._act:
            return None
        from torchdrcpi.policies._numpy import grid_actor

        return grid_actor(self)

    def _actor(self) -> Callable[[Tensor], Tensor]:
        def act(states: Tensor) -> Tensor:
            return self._act(states)

        # no shape-dependent branch: any batch is recordable
        act.recordable_rows = 1 << 62  # type: ignore[attr-defined]
        return act
