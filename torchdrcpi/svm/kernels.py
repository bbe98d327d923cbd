"""Differentiable kernel functions over batches of points.

All kernels map ``X [..., n, d]`` and ``Y [..., m, d]`` to ``K [..., n, m]`` and are
plain torch expressions, so gradients with respect to either argument come from
autograd (the boundary code differentiates decision functions with respect to ``X``).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from itertools import combinations_with_replacement

import numpy as np
import torch
from torch import Tensor

__all__ = [
    "KERNELS",
    "KernelSpec",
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


@dataclass(frozen=True)
class KernelSpec:
    """One kernel with its parameters: the single description the solver and classifiers share.

    Parameters
    ----------
    name : {"rbf", "poly"}
    gamma : float
        ``γ`` of ``exp(−γ‖x − y‖²)`` or ``(γ x·y + coef0)^degree``; finite.
    degree : int
        Polynomial degree, an integer ``≥ 1`` (ignored by ``"rbf"``).
    coef0 : float
        Polynomial offset; finite (ignored by ``"rbf"``).

    Raises
    ------
    ValueError
        For an unknown name, a non-finite ``gamma``/``coef0`` or a bad polynomial degree.
    """

    name: str = "rbf"
    gamma: float = 1.0
    degree: int = 3
    coef0: float = 1.0

    def __post_init__(self):
        if self.name not in KERNELS:
            raise ValueError(f"unknown kernel {self.name!r}; expected one of {KERNELS}")
        for field in ("gamma", "coef0"):
            v = getattr(self, field)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ValueError(f"{field} must be a finite number, got {v!r}")
        deg = self.degree
        if self.name == "poly" and (
            isinstance(deg, bool)
            or not isinstance(deg, int | float | np.integer)
            or int(deg) != deg
            or deg < 1
        ):
            raise ValueError(f"degree must be an integer >= 1, got {deg!r}")
        # Canonical Python scalars, so equal specs compare and hash equal.
        object.__setattr__(self, "gamma", float(self.gamma))
        object.__setattr__(self, "coef0", float(self.coef0))
        if self.name == "poly":
            object.__setattr__(self, "degree", int(deg))

    def matrix(self, X: Tensor, Y: Tensor) -> Tensor:
        """Kernel matrix ``k(X, Y)``, ``[..., n, m]`` (differentiable, on ``X``'s device).

        Parameters
        ----------
        X : Tensor of shape (..., n, d)
        Y : Tensor of shape (..., m, d)

        Returns
        -------
        Tensor of shape (..., n, m)
        """
        if self.name == "rbf":
            return rbf_kernel(X, Y, self.gamma)
        return polynomial_kernel(X, Y, self.gamma, self.coef0, self.degree)

    def diagonal(self, X: Tensor) -> Tensor:
        """``k(x_i, x_i)`` for each row, ``[..., n]``, without forming the matrix.

        Parameters
        ----------
        X : Tensor of shape (..., n, d)

        Returns
        -------
        Tensor of shape (..., n)
        """
        if self.name == "rbf":
            return torch.ones(X.shape[:-1], dtype=X.dtype, device=X.device)
        return (self.gamma * (X * X).sum(-1) + self.coef0) ** self.degree

    @property
    def has_features(self) -> bool:
        """True when an exact finite feature map exists (POLY with ``γ > 0``, ``coef0 ≥ 0``)."""
        return self.name == "poly" and self.gamma > 0 and self.coef0 >= 0

    def feature_rank(self, d: int) -> int | None:
        """Rank ``C(d + degree, degree)`` of the exact feature map in ``d`` dimensions.

        Parameters
        ----------
        d : int
            Input dimension.

        Returns
        -------
        int or None
            ``None`` when the kernel has no finite feature map (RBF, or POLY with
            ``γ ≤ 0`` or ``coef0 < 0``).
        """
        return math.comb(d + self.degree, self.degree) if self.has_features else None

    def features(self, X: Tensor) -> Tensor:
        """Explicit features ``φ(X)`` with ``φ(x)·φ(y) = k(x, y)`` (:func:`polynomial_features`).

        Parameters
        ----------
        X : Tensor of shape (..., n, d)

        Returns
        -------
        Tensor of shape (..., n, feature_rank(d))

        Raises
        ------
        ValueError
            When the kernel has no finite feature map.
        """
        if not self.has_features:
            raise ValueError(f"{self} has no finite feature map (poly, gamma > 0, coef0 >= 0)")
        return polynomial_features(X, self.gamma, self.coef0, self.degree)

    def describe(self) -> str:
        """The kernel and the parameters that matter for it, for error messages."""
        if self.name == "rbf":
            return f"kernel 'rbf' (gamma={self.gamma:g})"
        return f"kernel 'poly' (gamma={self.gamma:g}, degree={self.degree}, coef0={self.coef0:g})"
