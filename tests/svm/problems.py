"""Small seeded classification problems: the same points on every run."""

from __future__ import annotations

import numpy as np
import torch


def problem_np(n: int, d: int = 2, seed: int = 0, noise: float = 0.3):
    """``n`` points uniform in [−1, 1]^d (NumPy's generator), labels by a curved rule + noise."""
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1, 1, (n, d))
    f = np.sin(3 * X[:, 0]) + X[:, 1] ** 2 - 0.3
    y = np.where(f + noise * rng.normal(size=n) > 0, 1.0, -1.0)
    return torch.as_tensor(X), torch.as_tensor(y)


def problem_torch(n: int, d: int = 2, seed: int = 0, rule: str = "curved"):
    """``n`` points uniform in [−1, 1]^d (a torch generator), labels by a rule + 0.3 noise.

    ``rule="curved"``: sin(3 x_0) + x_{d−1}² − 0.3 > 0; ``rule="linear"``: x_0 > 0.
    """
    g = torch.Generator().manual_seed(seed)
    X = torch.rand(n, d, generator=g, dtype=torch.float64) * 2 - 1
    f = torch.sin(3 * X[:, 0]) + X[:, -1] ** 2 - 0.3 if rule == "curved" else X[:, 0]
    noisy = f + 0.3 * torch.randn(n, generator=g, dtype=torch.float64)
    return X, torch.where(noisy > 0, 1.0, -1.0).double()
