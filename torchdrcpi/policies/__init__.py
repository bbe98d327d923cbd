"""Policies: callables from raw states ``[N, d]`` to action indices ``[N]``.

* :class:`Policy` — the type of every library policy: ``policy(states)``,
  ``policy.act(state)``, ``policy.save(path)`` and a short ``repr``.
* :class:`RandomGridPolicy` — the seeded random deterministic initial policy π0: a random
  action per cell of a regular grid over the scaled box [−1, 1]^d **[choice]**.
* :class:`SVMPolicy` — the classifier policy: states are scaled to [−1, 1]^d by the domain,
  then the one-vs-rest SVM picks argmax_a f_a(s) **[choice: ties and "no positive" resolved
  by the largest decision value]**.
* :class:`LookaheadPolicy` — a planner, not a fitted policy: at every state one
  noise-free rollout per action of another policy, and the best action (one step of policy
  iteration done online, with the simulator at every decision).
* :class:`PolicySet` — several policies simulated in one batch of equal blocks.

Both policies work for any ``N`` on the domain's device and dtype. :meth:`SVMPolicy.save`
and :meth:`RandomGridPolicy.save` write plain tensors and JSON-able values only;
:func:`load_policy` reads either back with ``torch.load(weights_only=True)``, so loading a
file never runs code.

The package is split by job: ``base`` (the :class:`Policy` type, which the episode engine
depends on alone), ``grid``, ``svm``, ``batch`` (the batched actor over the kernel
expansion) and the private ``_format`` (file format, checksum, loader). The names below
are loaded on first use, so importing the base does not load the SVM code.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from torchdrcpi.policies.base import Policy, as_actor

if TYPE_CHECKING:
    from torchdrcpi.policies._format import (
        POLICY_FORMAT,
        POLICY_FORMAT_VERSION,
        READABLE_VERSIONS,
        load_policy,
    )
    from torchdrcpi.policies.batch import PolicySet
    from torchdrcpi.policies.grid import RandomGridPolicy
    from torchdrcpi.policies.lookahead import LookaheadPolicy
    from torchdrcpi.policies.svm import SVMPolicy

__all__ = [
    "POLICY_FORMAT",
    "POLICY_FORMAT_VERSION",
    "LookaheadPolicy",
    "READABLE_VERSIONS",
    "Policy",
    "PolicySet",
    "RandomGridPolicy",
    "SVMPolicy",
    "as_actor",
    "load_policy",
]

_LAZY = {
    "POLICY_FORMAT": "_format",
    "POLICY_FORMAT_VERSION": "_format",
    "READABLE_VERSIONS": "_format",
    "RANDOM_GRID_KIND": "_format",
    "_checksum": "_format",
    "load_policy": "_format",
    "KernelActor": "batch",
    "LookaheadPolicy": "lookahead",
    "PolicySet": "batch",
    "RandomGridPolicy": "grid",
    "SVMPolicy": "svm",
}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
