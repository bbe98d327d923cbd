"""The choices a run is told, and the defaults shared by more than one module.

A leaf: the modules that act on a choice (``boundary``, ``dominance``, ``svm.kernels``)
and :class:`~torchdrcpi.config.Config`, which checks it, import it from here.
"""

from __future__ import annotations

__all__ = [
    "ACCEPTANCE_RULES",
    "ALGORITHMS",
    "CRITIC_TARGETS",
    "DEFAULT_EPSILON",
    "DEFAULT_Z",
    "DOMINANCE_RULES",
    "KERNELS",
    "OUT_OF_BOX_RULES",
    "ROLLOUT_RULES",
]

ALGORITHMS = ("rcpi", "drcpi")
KERNELS = ("rbf", "poly")
ACCEPTANCE_RULES = ("return", "success", "robust")
ROLLOUT_RULES = ("fixed", "adaptive")
DOMINANCE_RULES = ("relative", "statistical")
#: What happens to directed samples outside the state box.
OUT_OF_BOX_RULES = ("clip", "redraw")
#: Where the critic's targets come from: episodes from uniform box states, the states π_k
#: visits from D every m steps, or both (:mod:`torchdrcpi.critic`).
CRITIC_TARGETS = ("box", "visited", "both")
#: The paper's ε of the relative rule, and the statistical rule's standard errors.
DEFAULT_EPSILON, DEFAULT_Z = 0.2, 2.0
