"""torchdrcpi: classification-based rollout policy iteration with directed exploration.

>>> import torchdrcpi
>>> result = torchdrcpi.fit(domain="mountain_car")  # prints its summary  # doctest: +SKIP
>>> result.policy.save("mountain_car.pt")  # doctest: +SKIP
"""

from torchdrcpi import domains
from torchdrcpi._version import __version__
from torchdrcpi.api import fit
from torchdrcpi.config import Config
from torchdrcpi.evaluation import Evaluation, evaluate
from torchdrcpi.policies import LookaheadPolicy, RandomGridPolicy, SVMPolicy, load_policy
from torchdrcpi.records import AttemptRecord
from torchdrcpi.result import FitResult, PoorPolicyWarning, load_result

__all__ = [
    "AttemptRecord",
    "Config",
    "Evaluation",
    "FitResult",
    "LookaheadPolicy",
    "PoorPolicyWarning",
    "RandomGridPolicy",
    "SVMPolicy",
    "__version__",
    "domains",
    "evaluate",
    "fit",
    "load_policy",
    "load_result",
]
