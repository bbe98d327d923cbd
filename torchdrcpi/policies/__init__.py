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
expansion), ``lookahead``, and the private ``_format`` (file format, checksum, field
checks) and ``_load`` (the loader, which builds the policies a file describes).
"""

from __future__ import annotations

from torchdrcpi.policies._format import (
    POLICY_FORMAT,
    POLICY_FORMAT_VERSION,
    READABLE_VERSIONS,
)
from torchdrcpi.policies._format import RANDOM_GRID_KIND as RANDOM_GRID_KIND
from torchdrcpi.policies._format import _checksum as _checksum  # (tests forge files with it)
from torchdrcpi.policies._load import load_policy
from torchdrcpi.policies.base import Policy, as_actor
from torchdrcpi.policies.batch import KernelActor as KernelActor
from torchdrcpi.policies.batch import PolicySet
from torchdrcpi.policies.grid import RandomGridPolicy
from torchdrcpi.policies.lookahead import LookaheadPolicy
from torchdrcpi.policies.svm import SVMPolicy

__all__ = [
    "POLICY_FORMAT",
    "POLICY_FORMAT_VERSION",
    "READABLE_VERSIONS",
    "LookaheadPolicy",
    "Policy",
    "PolicySet",
    "RandomGridPolicy",
    "SVMPolicy",
    "as_actor",
    "load_policy",
]
