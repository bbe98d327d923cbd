"""The policy type: raw states ``[N, d]`` → action indices ``[N]``, plus ``act``, ``save``.

Everything the episode engine needs of a policy lives here and nothing else: it imports no
classifier, so simulating a policy does not load the SVM code.
"""

from __future__ import annotations

import abc
import os
from collections.abc import Callable, Hashable, Sequence
from typing import TYPE_CHECKING, Any

import torch
from torch import Tensor

from torchdrcpi.domains import Domain

if TYPE_CHECKING:
    from torchdrcpi.policies._numpy import NumpyActor

__all__ = ["Policy", "as_actor"]


class Policy(abc.ABC):
    """A policy of a domain: a callable from raw states ``[N, d]`` to actions ``[N]``.

    The library's policies (:class:`~torchdrcpi.policies.RandomGridPolicy`,
    :class:`~torchdrcpi.policies.SVMPolicy`) derive from it. The episode engine accepts
    any callable with the same signature (it checks the first output: integer indices in
    ``[0, n_actions)``, one per state); the library's own policies also give it a fast path
    through ``_actor()``, a function of the same signature that skips the per-call input
    checks.

    Attributes
    ----------
    domain : Domain
        The domain whose states the policy maps (scaling, action count, device, dtype).
    """

    domain: Domain

    @abc.abstractmethod
    def __call__(self, states: Tensor) -> Tensor:
        """Action indices ``[N]`` (long) in raw ``states`` ``[N, d]``.

        Parameters
        ----------
        states : Tensor
            ``[N, d]`` finite floating-point states on the domain's device.

        Returns
        -------
        Tensor
            ``[N]`` indices into ``domain.actions``.
        """

    @abc.abstractmethod
    def save(self, path: str | os.PathLike) -> None:
        """Write the policy to ``path`` (atomic, checksummed; ``load_policy`` reads it).

        Parameters
        ----------
        path : str or os.PathLike
            The file; its folder must exist.
        """

    def act(self, observation: Any) -> int:
        """The action index in one state.

        Parameters
        ----------
        observation : sequence of float or numpy.ndarray
            One state of the domain, ``[d]``, in the domain's order (:attr:`Domain.state_names`).

        Returns
        -------
        int
            An index into ``domain.actions``.
        """
        domain = self.domain
        try:
            if isinstance(observation, str | bytes):
                raise TypeError("a string is not numbers")
            state = torch.as_tensor(observation, dtype=domain.dtype, device=domain.device)
        except (TypeError, ValueError, RuntimeError) as exc:  # torch's message names no argument
            raise TypeError(
                f"observation must be {domain.state_dim} numbers ({', '.join(domain.state_names)})"
                f", got {observation!r} ({exc})"
            ) from None
        if state.ndim != 1 or state.shape[0] != domain.state_dim:
            raise ValueError(
                f"a state of domain {domain.name!r} has {domain.state_dim} values "
                f"({', '.join(domain.state_names)}), got shape {tuple(state.shape)}"
            )
        if not bool(torch.isfinite(state).all()):
            raise ValueError(f"the state contains NaN or infinite values: {observation!r}")
        with torch.no_grad():
            return int(self(state[None, :])[0])

    def _describe(self) -> dict[str, Any]:
        """What ``repr`` shows after the domain (a few scalars, never a tensor)."""
        return {}

    def __repr__(self) -> str:
        fields = {"domain": self.domain.name, **self._describe()}
        return f"{type(self).__name__}({', '.join(f'{k}={v!r}' for k, v in fields.items())})"

    def _actor(self) -> Callable[[Tensor], Tensor]:
        """The fast path: actions without the per-call checks (default: the policy itself)."""
        return self

    def _numpy_actor(self) -> NumpyActor | None:
        """The single-observation path: NumPy states ``[n, d]`` → actions ``[n]`` without
        torch (:mod:`torchdrcpi.policies._numpy`), or None where the policy has none."""
        return None

    def _batch_key(self) -> Hashable | None:
        """Policies with the same non-None key can act through one :meth:`_batched_actor`."""
        return None

    @classmethod
    def _batched_actor(cls, policies: Sequence[Policy]) -> Callable[[Tensor], Tensor]:
        """One actor for ``policies`` (equal :meth:`_batch_key`), block ``j`` under ``j``."""
        raise NotImplementedError


def check_states(states: Tensor, domain: Domain) -> None:
    """Raise unless ``states`` is a finite floating ``[N, d]`` tensor on the domain's device.

    The public entry points only: the episode engine calls the unchecked ``_actor()`` path,
    where a finiteness check would cost a host sync per step.
    """
    if not isinstance(states, Tensor):
        raise ValueError(
            f"states must be a tensor of shape [N, {domain.state_dim}], got {type(states).__name__}"
        )
    if states.ndim != 2 or states.shape[1] != domain.state_dim:
        raise ValueError(
            f"states must be a tensor of shape [N, {domain.state_dim}] "
            f"({', '.join(domain.state_names)}), got {tuple(states.shape)}"
        )
    if not states.dtype.is_floating_point:
        raise TypeError(f"states must be floating point, got dtype {states.dtype}")
    if states.device != domain.device:
        raise ValueError(f"states are on {states.device}, the policy's domain on {domain.device}")
    if not bool(torch.isfinite(states).all()):
        raise ValueError("states contain NaN or infinite values; a policy acts on finite states")


def as_actor(policy: Callable[[Tensor], Tensor]) -> Callable[[Tensor], Tensor]:
    """The fastest function states → actions for ``policy`` (its own ``_actor`` if any).

    Parameters
    ----------
    policy : Policy or callable

    Returns
    -------
    callable
        ``states [N, d] -> actions [N]``, without the per-call input checks.
    """
    fast = getattr(policy, "_actor", None)
    return fast() if callable(fast) else policy
