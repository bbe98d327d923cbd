"""Batched torch simulators of the paper's three domains and gymnasium's cart-pole,
pendulum swing-up and continuous mountain car, and a registry of domain names.

>>> from torchdrcpi import domains
>>> env = domains.make("acrobot", noise_std=0.0)
>>> s = env.sample_initial(4, torch.Generator().manual_seed(0))  # doctest: +SKIP
>>> s2, r, done = env.step(s, torch.zeros(4, dtype=torch.long))  # doctest: +SKIP

See :class:`Domain` for writing your own, and :func:`register` to use it by name.
"""

from __future__ import annotations

from typing import Any

import torch

from torchdrcpi._names import unknown_domain_message
from torchdrcpi.domains.acrobot import Acrobot, AcrobotParams
from torchdrcpi.domains.base import Domain
from torchdrcpi.domains.cartpole import CartPole, CartPoleParams
from torchdrcpi.domains.continuous import ContinuousDomain
from torchdrcpi.domains.mountain_car import MountainCar, MountainCarParams
from torchdrcpi.domains.mountain_car_continuous import (
    MountainCarContinuous,
    MountainCarContinuousParams,
)
from torchdrcpi.domains.pendulum import Pendulum, PendulumParams
from torchdrcpi.domains.pendulum_swingup import PendulumSwingUp, PendulumSwingUpParams

__all__ = [
    "Acrobot",
    "AcrobotParams",
    "CartPole",
    "CartPoleParams",
    "ContinuousDomain",
    "Domain",
    "MountainCar",
    "MountainCarContinuous",
    "MountainCarContinuousParams",
    "MountainCarParams",
    "Pendulum",
    "PendulumParams",
    "PendulumSwingUp",
    "PendulumSwingUpParams",
    "available",
    "domain_class",
    "make",
    "register",
]

_REGISTRY: dict[str, type[Domain]] = {
    "pendulum": Pendulum,
    "mountain_car": MountainCar,
    "acrobot": Acrobot,
    "cartpole": CartPole,
    "pendulum_swingup": PendulumSwingUp,
    "mountain_car_continuous": MountainCarContinuous,
}


_BUILTIN = frozenset(_REGISTRY)


def available() -> list[str]:
    """Names accepted by :func:`make`: the built-in domains, then the registered ones.

    Returns
    -------
    list of str
    """
    return list(_REGISTRY)


def register(name: str, cls: type[Domain], *, overwrite: bool = False) -> None:
    """Make a domain class available by name.

    After ``register("walk", Walk)`` the name works wherever a built-in one does:
    :func:`make`, :func:`torchdrcpi.fit`, :func:`torchdrcpi.load_policy` (a saved policy
    stores its domain's name and parameters) and the command line of a script that
    registers the class before calling :func:`torchdrcpi.cli.main`.

    Parameters
    ----------
    name : str
        The name; it should equal ``cls.name``, which is what saved policies record.
    cls : type
        A subclass of :class:`Domain` whose constructor accepts the keyword arguments
        ``device``, ``dtype`` and the fields of its ``params_class``.
    overwrite : bool
        Replace a class already registered under ``name`` (never a built-in domain).

    Raises
    ------
    ValueError
        If ``name`` is not a non-empty string, differs from ``cls.name``, is a built-in
        domain, or is already registered and ``overwrite`` is false.
    TypeError
        If ``cls`` is not a subclass of :class:`Domain`.
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"a domain name must be a non-empty string, got {name!r}")
    if not (isinstance(cls, type) and issubclass(cls, Domain)):
        raise TypeError(f"cls must be a subclass of torchdrcpi.domains.Domain, got {cls!r}")
    if getattr(cls, "name", None) != name:
        raise ValueError(
            f"register the class under its own name: {cls.__name__}.name is "
            f"{getattr(cls, 'name', None)!r}, not {name!r}"
        )
    if name in _BUILTIN:
        raise ValueError(f"{name!r} is a built-in domain and cannot be replaced")
    if name in _REGISTRY and not overwrite and _REGISTRY[name] is not cls:
        raise ValueError(f"domain {name!r} is already registered; pass overwrite=True")
    _REGISTRY[name] = cls


def registered_by_user() -> dict[str, type[Domain]]:
    """The domains :func:`register` added, by name (what a sweep's worker processes need:
    they start from a fresh interpreter, where only the built-in domains exist).

    Returns
    -------
    dict of str to type
    """
    return {name: cls for name, cls in _REGISTRY.items() if name not in _BUILTIN}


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

    Returns
    -------
    Domain
    """
    return domain_class(name)(device=device, dtype=dtype, **params)


def domain_class(name: str) -> type[Domain]:
    """The class registered under ``name``.

    Parameters
    ----------
    name : str
        One of :func:`available`.

    Returns
    -------
    type
        A :class:`Domain` subclass.

    Raises
    ------
    ValueError
        Unknown name; the message lists the available ones.
    """
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        raise ValueError(unknown_domain_message(name, _REGISTRY)) from None
