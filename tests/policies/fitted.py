"""An SVM policy fitted on a fixed rule, without running policy iteration."""

from __future__ import annotations

import torch

from torchdrcpi.policies import SVMPolicy
from torchdrcpi.svm import OneVsRestSVC


def band_policy(domain, seed=0, n=300):
    """``domain``'s SVM policy for three bands of the first scaled state variable."""
    gen = torch.Generator().manual_seed(seed)
    z = domain.scale(domain.sample_uniform(n, gen))
    rule = torch.where(z[:, 0] > 0.2, 2, torch.where(z[:, 0] < -0.2, 0, 1))
    sets = [(z, torch.where(rule == a, 1.0, -1.0).to(z.dtype)) for a in range(domain.n_actions)]
    return SVMPolicy(domain, OneVsRestSVC(kernel="rbf", C=10.0, gamma=1.0).fit(sets))
