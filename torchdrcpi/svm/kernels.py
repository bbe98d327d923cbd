"""Differentiable kernel functions over batches of points.

All kernels map ``X [..., n, d]`` and ``Y [..., m, d]`` to ``K [..., n, m]`` and are
plain torch expressions, so gradients with respect to either argument come from
autograd (the boundary code differentiates decision functions with respect to ``X``).
"""

from __future__ import annotations

import functools
import math
from itertools import combinations_with_replacement

import numpy as np
import torch
from torch import Tensor

__all__ = [
    "KERNELS",
    "kernel",
    "polynomial_features",
    "polynomial_kernel",
    "rbf_kernel",
    "squared_distances",
]

KERNELS = ("rbf", "poly")


def squared_distances(X: Tensor, Y: Tensor) -> Tensor:
    """Pairwise squared Euclidean distances ``‖x − y‖²``, ``[..., n, m]``.

    Computed as ``‖x‖² + ‖y‖² − 2 x·y`` (one matmul instead of an ``[n, m, d]``
    intermediate) and clamped at 0, because rounding makes the expansion slightly
    negative for (near-)identical points.
    """
    xx = (X * X).sum(-1, keepdim=True)
    yy = (Y * Y).sum(-1, keepdim=True).transpose(-1, -2)
    return (xx + yy - 2.0 * (X @ Y.transpose(-1, -2))).clamp_min(0.0)


def rbf_kernel(X: Tensor, Y: Tensor, gamma: float = 1.0) -> Tensor:
    """Gaussian RBF kernel ``exp(−γ ‖x − y‖²)`` (the paper's β is ``gamma``).

    Parameters
    ----------
    X : Tensor of shape (..., n, d)
    Y : Tensor of shape (..., m, d)
    gamma : float
        Width parameter, ``> 0``.

    Returns
    -------
    Tensor of shape (..., n, m)
    """
    return torch.exp(-gamma * squared_distances(X, Y))


def polynomial_kernel(
    X: Tensor, Y: Tensor, gamma: float = 1.0, coef0: float = 1.0, degree: int = 3
) -> Tensor:
    """Polynomial kernel ``(γ x·y + coef0)^degree`` (the paper: γ = 1, coef0 = r = 1).

    Parameters
    ----------
    X : Tensor of shape (..., n, d)
    Y : Tensor of shape (..., m, d)
    gamma, coef0 : float
    degree : int

    Returns
    -------
    Tensor of shape (..., n, m)
    """
    return (gamma * (X @ Y.transpose(-1, -2)) + coef0) ** degree


def kernel(
    name: str,
    X: Tensor,
    Y: Tensor,
    *,
    gamma: float = 1.0,
    degree: int = 3,
    coef0: float = 1.0,
) -> Tensor:
    """Evaluate the kernel called ``name`` (``"rbf"`` or ``"poly"``) between ``X`` and ``Y``.

    Parameters not used by the chosen kernel are ignored.
    """
    if name == "rbf":
        return rbf_kernel(X, Y, gamma)
    if name == "poly":
        return polynomial_kernel(X, Y, gamma, coef0, degree)
    raise ValueError(f"unknown kernel {name!r}; expected one of {KERNELS}")


@functools.lru_cache(maxsize=64)
def _monomials(d: int, degree: int) -> tuple[np.ndarray, np.ndarray]:
    """Column indices ``[rank, degree]`` into ``(1, x_1..x_d)`` and multinomial weights."""
    combos = list(combinations_with_replacement(range(d + 1), degree))
    weights = []
    for combo in combos:
        counts = np.bincount(combo, minlength=d + 1)
        weights.append(math.factorial(degree) / math.prod(math.factorial(int(c)) for c in counts))
    return np.array(combos, dtype=np.int64), np.sqrt(np.array(weights))


def polynomial_features(X: Tensor, gamma: float, coef0: float, degree: int) -> Tensor:
    """Explicit features ``φ`` with ``φ(x)·φ(x') = (γ x·x' + coef0)^degree``.

    One column per monomial of total degree ≤ ``degree`` (multinomial expansion,
    ``C(d + degree, degree)`` columns) of ``z = (√coef0, √γ x)``; needs ``gamma > 0``,
    ``coef0 ≥ 0``. A gather and a product: three dispatches whatever the rank.
    Differentiable in ``X``.
    """
    idx, w = _monomials(X.shape[-1], int(degree))
    Z = torch.cat([torch.full_like(X[..., :1], math.sqrt(coef0)), math.sqrt(gamma) * X], -1)
    index = torch.as_tensor(idx, device=X.device)
    weights = torch.as_tensor(w, dtype=X.dtype, device=X.device)
    return weights * Z[..., index].prod(-1)
