"""The kernels and the one kernel expansion every part of the library evaluates.

All kernels map ``X [..., n, d]`` and ``Y [..., m, d]`` to ``K [..., n, m]`` and are
plain torch expressions, so gradients with respect to either argument come from
autograd (the boundary code differentiates decision functions with respect to ``X``).

This module is the only place the kernel formulas are written:

* :class:`KernelSpec` — one kernel with its parameters: Gram matrices (torch, and NumPy in
  place for the solver), the diagonal, the exact polynomial feature map, the closed-form
  value, gradient and Hessian of an expansion (the boundary's solves), and
  :meth:`KernelSpec.expand`, the chunked decision values of a classifier (through the
  feature map when that is cheaper, :meth:`KernelSpec.uses_features`);
* :class:`StackedExpansion` — several classifiers' expansions stacked with zero-coefficient
  padding, evaluated in one batched product: the hot path of every simulated step.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import combinations_with_replacement

import numpy as np
import torch
from torch import Tensor

from torchdrcpi import _validate as v
from torchdrcpi._choices import KERNELS

__all__ = [
    "KERNELS",
    "KernelSpec",
    "StackedExpansion",
    "kernel",
    "polynomial_features",
    "polynomial_kernel",
    "rbf_kernel",
    "squared_distances",
]


# Data whose first point lies beyond this (in max norm) is centred on that point before
# ‖x‖² + ‖y‖² − 2x·y: far from the origin the three terms cancel catastrophically (data at
# 1e8 loses every digit). Within it, as the library's inputs scaled to [−1, 1]^d always
# are, the shift is exactly zero and the numbers are those of the plain expansion.
CENTRE_BEYOND = 2.0


def _centre(X: Tensor, Y: Tensor) -> tuple[Tensor, Tensor]:
    """``X − c, Y − c`` with ``c`` the first point of ``Y`` where it is far out, else 0.

    No branch on tensor values (no host synchronisation): the shift is selected per batch
    element, and subtracting an exact 0 changes no bit.
    """
    if Y.shape[-2] == 0:
        return X, Y
    c = Y[..., :1, :]
    c = torch.where(c.abs().amax(-1, keepdim=True) > CENTRE_BEYOND, c, torch.zeros_like(c))
    return X - c, Y - c


def squared_distances(X: Tensor, Y: Tensor) -> Tensor:
    """Pairwise squared Euclidean distances ``‖x − y‖²``, ``[..., n, m]``.

    Computed as ``‖x‖² + ‖y‖² − 2 x·y`` (one matmul instead of an ``[n, m, d]``
    intermediate) and clamped at 0, because rounding makes the expansion slightly
    negative for (near-)identical points. Data far from the origin is first centred on a
    point of ``Y`` (the distances do not change; their rounding does not grow with the
    offset).

    Parameters
    ----------
    X : Tensor of shape (..., n, d)
    Y : Tensor of shape (..., m, d)

    Returns
    -------
    Tensor of shape (..., n, m)
    """
    X, Y = _centre(X, Y)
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


def _matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # through torch, which obeys torch.set_num_threads (NumPy's OpenBLAS spins its own)
    return torch.matmul(
        torch.from_numpy(np.ascontiguousarray(a)), torch.from_numpy(np.ascontiguousarray(b))
    ).numpy()


def gram_numpy(X: np.ndarray, spec: KernelSpec) -> np.ndarray:
    """Batched Gram matrices ``[B, n, n]`` of ``X [B, n, d]`` in NumPy, in place.

    NumPy here, not torch: on one CPU thread ``np.exp`` is ~8× faster than
    ``torch.exp``, and in-place passes avoid allocating ``B n²`` temporaries. RBF data far
    from the origin is centred first, as in :func:`squared_distances`.

    Parameters
    ----------
    X : numpy.ndarray of shape (B, n, d)
    spec : KernelSpec

    Returns
    -------
    numpy.ndarray of shape (B, n, n)
    """
    if spec.name == "rbf" and X.shape[1]:
        c = X[:, :1, :]
        far = np.abs(c).max(-1, keepdims=True) > CENTRE_BEYOND
        if far.any():
            X = X - np.where(far, c, 0.0)
    K = _matmul(X, X.transpose(0, 2, 1))
    if spec.name == "rbf":
        xx = (X * X).sum(-1)
        K *= -2.0
        K += xx[:, :, None]
        K += xx[:, None, :]
        np.maximum(K, 0.0, out=K)
        K *= -spec.gamma
        np.exp(K, out=K)
        return K
    K *= spec.gamma
    K += spec.coef0
    p = spec.degree
    if p > 1:  # square-and-multiply: far cheaper than np.power
        base, power = K, None
        while p:
            if p & 1:
                power = base.copy() if power is None else np.multiply(power, base, out=power)
            p >>= 1
            if p:
                np.multiply(base, base, out=base)
        assert power is not None  # p > 1 has a set bit
        K = power
    return K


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
        # Canonical Python scalars, so equal specs compare and hash equal.
        for field in ("gamma", "coef0"):
            object.__setattr__(self, field, v.real(getattr(self, field), field))
        if self.name == "poly":
            deg = self.degree
            if isinstance(deg, float) and deg.is_integer():
                deg = int(deg)  # a whole float (2.0, as a JSON file may hold it) is its integer
            object.__setattr__(self, "degree", v.positive_int(deg, "degree", high=None))

    def matrix(self, X: Tensor, Y: Tensor) -> Tensor:
        """Kernel matrix ``k(X, Y)``, ``[..., n, m]`` (differentiable, on ``X``'s device).

        Parameters
        ----------
        X : Tensor of shape (..., n, d)
            The points of the rows.
        Y : Tensor of shape (..., m, d)
            The points of the columns.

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
            The points; leading dimensions are batch dimensions.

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
            The points to map.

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

    def uses_features(self, n_sv: int, d: int) -> bool:
        """Whether an expansion over ``n_sv`` support vectors is cheaper through the feature map.

        ``f(x) = φ(x)ᵀ (Σ_j c_j φ(x_j)) + b`` costs ``rank·(degree + 1)`` per point instead of
        ``n_sv·(d + 2)``. The two forms differ by rounding, so a classifier decides once,
        from its own support vectors, and is evaluated the same way alone and batched.

        Parameters
        ----------
        n_sv : int
            Support vectors of the expansion.
        d : int
            Input dimension.

        Returns
        -------
        bool
        """
        rank = self.feature_rank(d)
        return n_sv > 0 and rank is not None and rank * (self.degree + 1) < n_sv

    def expand(
        self,
        X: Tensor,
        sv: Tensor,
        coef: Tensor,
        intercept: Tensor,
        primal: Tensor | None = None,
        chunk_elements: int = 1 << 22,
    ) -> Tensor:
        """Decision values ``k(X, sv) @ coef + intercept`` in row chunks (differentiable in X).

        Parameters
        ----------
        X : Tensor of shape (n, d)
        sv : Tensor of shape (S, d)
            Support vectors.
        coef : Tensor of shape (S,) or (S, A)
            Their coefficients (one column per classifier).
        intercept : Tensor of shape () or (A,)
        primal : Tensor of shape (rank, A), optional
            ``φ(sv)ᵀ coef`` (:meth:`primal_coef`): evaluate through the feature map instead.
        chunk_elements : int
            Kernel (or feature) entries per chunk: bounds the memory of a block.

        Returns
        -------
        Tensor of shape (n,) or (n, A)
        """
        if primal is not None:
            step = max(1, chunk_elements // (primal.shape[0] * (self.degree + 1)))
            if X.shape[0] <= step:
                return self.features(X) @ primal + intercept
            parts = [self.features(X[i : i + step]) @ primal for i in range(0, len(X), step)]
            return torch.cat(parts) + intercept
        if sv.shape[0] == 0:
            out_shape = (X.shape[0], *coef.shape[1:])
            # 0 · X keeps the result attached to X's graph (a zero gradient, not an error).
            zero = (X.sum(-1) * 0.0).reshape((X.shape[0],) + (1,) * (coef.ndim - 1))
            return intercept.expand(out_shape) + zero
        step = max(1, chunk_elements // sv.shape[0])
        if X.shape[0] <= step:
            return self.matrix(X, sv) @ coef + intercept
        parts = [self.matrix(X[s : s + step], sv) @ coef for s in range(0, X.shape[0], step)]
        return torch.cat(parts) + intercept

    def primal_coef(self, sv: Tensor, coef: Tensor) -> Tensor:
        """``φ(sv)ᵀ coef``: the expansion's weights in feature space, ``[rank, A]``.

        Parameters
        ----------
        sv : Tensor of shape (S, d)
        coef : Tensor of shape (S, A)

        Returns
        -------
        Tensor of shape (rank, A)
        """
        return self.features(sv).T @ coef

    def value_grad_hess(
        self, u: Tensor, sv: Tensor, coef: Tensor, b: float, eye: Tensor, hessian: bool
    ) -> tuple[Tensor, Tensor, Tensor | None]:
        """``f(u) = Σ_j c_j k(x_j, u) + b``, ``∇f(u)`` and (optionally) the Hessian, closed form.

        One point ``u``: the boundary's root solves call this a few dozen times per support
        vector, so it is written with as few small-tensor operations as possible.

        Parameters
        ----------
        u : Tensor of shape (d,)
        sv : Tensor of shape (S, d)
        coef : Tensor of shape (S,)
        b : float
            The intercept.
        eye : Tensor of shape (d, d)
            The identity (passed in so repeated calls do not rebuild it).
        hessian : bool
            Whether to compute the Hessian.

        Returns
        -------
        tuple of Tensor
            ``f`` (0-d), ``g`` ``[d]`` and ``H`` ``[d, d]`` (None unless ``hessian``).
        """
        gamma, c = self.gamma, coef
        if self.name == "rbf":
            # g = 2γ Σ c_j k_j (x_j − u);  H = 4γ² Σ c_j k_j (x_j − u)(x_j − u)ᵀ − 2γ Σ c_j k_j I
            diff = sv - u
            ck = c * torch.exp(-gamma * (diff * diff).sum(dim=1))
            f = ck.sum() + b
            g = (2.0 * gamma) * (ck @ diff)
            h = None
            if hessian:
                h = (4.0 * gamma**2) * (diff.T * ck) @ diff - (2.0 * gamma) * ck.sum() * eye
            return f, g, h
        # POLY, s_j = γ x_j·u + r:  g = pγ Σ c_j s_j^(p−1) x_j;
        #                           H = p(p−1)γ² Σ c_j s_j^(p−2) x_j x_jᵀ
        p = self.degree
        s = gamma * (sv @ u) + self.coef0
        f = c @ s**p + b
        g = (p * gamma) * ((c * s ** (p - 1)) @ sv)
        h = None
        if hessian:
            w = c * s ** (p - 2) if p >= 2 else torch.zeros_like(s)
            h = (p * (p - 1) * gamma**2) * (sv.T * w) @ sv
        return f, g, h

    def describe(self) -> str:
        """The kernel and the parameters that matter for it, for error messages."""
        if self.name == "rbf":
            return f"kernel 'rbf' (gamma={self.gamma:g})"
        return f"kernel 'poly' (gamma={self.gamma:g}, degree={self.degree}, coef0={self.coef0:g})"


class StackedExpansion:
    """The decision values of ``P`` classifiers at once, each on its own block of points.

    The hot path of every rollout and evaluation step. The classifiers' support vectors
    are padded to a common count with zero coefficients, so that one batched matrix
    product serves every block with no work spent on another classifier's support
    vectors; the RBF exponent is assembled by multiply-adds into one preallocated block
    and exponentiated in place. Values equal :meth:`KernelSpec.expand` up to rounding.

    Parameters
    ----------
    spec : KernelSpec
        The kernel all members share.
    support_vectors : sequence of Tensor
        ``[S_j, d]`` per member.
    coefs : sequence of Tensor
        ``[S_j, A]`` per member (one column per class).
    intercepts : sequence of Tensor
        ``[A]`` per member.
    features : bool
        Evaluate through the explicit feature map (POLY with many support vectors,
        :meth:`KernelSpec.uses_features`).
    """

    def __init__(
        self,
        spec: KernelSpec,
        support_vectors: Sequence[Tensor],
        coefs: Sequence[Tensor],
        intercepts: Sequence[Tensor],
        features: bool,
    ) -> None:
        self.spec = spec
        self.gamma, self.degree, self.coef0 = spec.gamma, int(spec.degree), spec.coef0
        dtype, device = intercepts[0].dtype, intercepts[0].device
        self.n_policies = P = len(support_vectors)
        d = support_vectors[0].shape[1]
        self.n_classes = A = intercepts[0].shape[0]
        # A Python int: the hot path may be recorded by torch.jit.trace, which must not
        # see tensor-valued branches.
        self.n_sv = S = max(int(sv.shape[0]) for sv in support_vectors)
        sv = torch.zeros(P, S, d, dtype=dtype, device=device)
        W = torch.zeros(P, S, A, dtype=dtype, device=device)
        for j, (vectors, m) in enumerate(zip(support_vectors, coefs, strict=True)):
            sv[j, : m.shape[0]] = vectors
            W[j, : m.shape[0]] = m
        self.intercept = torch.stack(list(intercepts))[:, None, :]
        self.sv_t = sv.transpose(1, 2).contiguous()  # [P, d, S]
        # −γ‖z − sv‖² = [z, ‖z‖², 1] · [2γ sv; −γ; −γ‖sv‖²]: the exponent in one product
        self.exponent = torch.cat(
            (
                (2.0 * self.gamma) * self.sv_t,
                torch.full((P, 1, S), -self.gamma, dtype=dtype, device=device),
                -self.gamma * (sv * sv).sum(2)[:, None, :],
            ),
            dim=1,
        )  # [P, d + 2, S]
        self.ones = torch.ones(1, d, 1, dtype=dtype, device=device)
        self.W = W
        self.primal = None
        if features:
            # f = φ(z)ᵀ (Σ_j c_j φ(sv_j)) + b: rank·(degree + 1) per state, not S·(d + 2)
            feats = polynomial_features(sv, self.gamma, self.coef0, self.degree)  # [P, S, F]
            self.primal = feats.transpose(1, 2) @ W  # [P, F, A]

    def __call__(self, z: Tensor) -> Tensor:
        """``[P, n, A]`` decision values of ``z [P, n, d]``, block ``j`` under member ``j``.

        Parameters
        ----------
        z : Tensor of shape (P, n, d)
            The points (for a policy: scaled states), in the members' dtype.

        Returns
        -------
        Tensor of shape (P, n, A)
        """
        if self.n_sv == 0:
            return self.intercept.expand(self.n_policies, z.shape[1], self.n_classes)
        if self.primal is not None:
            feats = polynomial_features(z, self.gamma, self.coef0, self.degree)
            return torch.baddbmm(self.intercept, feats, self.primal)
        if self.spec.name == "rbf":
            # The [n, S] block costs one product and one exponential per element (a pass
            # subtracting ‖z‖² and one clamping at 0 took 1.7x the time); rounding may
            # leave an exponent of about +1e-15, harmless in exp. ‖z‖² as a product with
            # ones: a reduction over 2–4 columns is ~6× slower.
            zz = torch.bmm(z * z, self.ones.expand(z.shape[0], -1, -1))
            G = torch.bmm(torch.cat((z, zz, torch.ones_like(zz)), dim=2), self.exponent)
            G.exp_()
        else:
            G = torch.bmm(z, self.sv_t).mul_(self.gamma).add_(self.coef0).pow_(self.degree)
        return torch.baddbmm(self.intercept, G, self.W)
