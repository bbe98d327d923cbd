"""Batched torch simulators of the paper's three domains (SPEC §6).

>>> from torchdrcpi import domains
>>> env = domains.make("acrobot", noise_std=0.0)
>>> s = env.sample_initial(4, torch.Generator().manual_seed(0))  # doctest: +SKIP
>>> s2, r, done = env.step(s, torch.zeros(4, dtype=torch.long))  # doctest: +SKIP

See :class:`Domain` for writing your own.
"""

from __future__ import annotations

from typing import Any

import torch

from torchdrcpi.domains.acrobot import Acrobot, AcrobotParams
from torchdrcpi.domains.base import ContinuousDomain, Domain
from torchdrcpi.domains.mountain_car import MountainCar, MountainCarParams
from torchdrcpi.domains.pendulum import Pendulum, PendulumParams

__all__ = [
    "Acrobot",
    "AcrobotParams",
    "ContinuousDomain",
    "Domain",
    "MountainCar",
    "MountainCarParams",
    "Pendulum",
    "PendulumParams",
    "available",
    "make",
]

_REGISTRY: dict[str, type[Domain]] = {
    "pendulum": Pendulum,
    "mountain_car": MountainCar,
    "acrobot": Acrobot,
}


def available() -> list[str]:
    """Names accepted by :func:`make`."""
    return list(_REGISTRY)


def make(
    name: str,
    *,
    device: torch.device | str | None = None,
    dtype: torch.dtype | None = None,
    **params: Any,
) -> Domain:
    """Build a domain by name.

    Parameters
    ----------
    name : str
        One of :func:`available`.
    device : torch.device or str, optional
        Default ``"cpu"``.
    dtype : torch.dtype, optional
        Default ``torch.float64``.
    **params
        Overrides of the fields of the domain's parameter dataclass (e.g.
        ``noise_std=0.0``, ``substeps=4``, ``variant="book"``).

    Raises
    ------
    ValueError
        Unknown name, unknown parameter or invalid parameter value; the message names
        what is allowed.
    """
    try:
        cls = _REGISTRY[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown domain {name!r}; available: {available()}") from None
    return cls(device=device, dtype=dtype, **params)
