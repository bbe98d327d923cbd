"""Batched solver of the C-SVM dual: validation, dispatch to a backend, tensors out.

For each problem ``b`` of a batch,

    min_α  ½ αᵀ Q α − Σ α      s.t.  0 ≤ α ≤ C,  yᵀ α = 0,      Q_ij = y_i y_j k(x_i, x_j).

Problems of different sizes are padded to a common length; padding is marked by
``y = 0`` (an explicit mask, anywhere in the row) and never enters a working set.

Two methods, both ending on libsvm's optimality test (maximal violating pair gap
``≤ tol``) and libsvm's bias, so they return libsvm's optimum:

``"smo"``
    SMO with libsvm's second-order working-set selection (WSS2, Fan, Chen & Lin 2005),
    shrinking, and (by default) a primal active-set finish once the gap is below 0.1.
``"ipm"``
    For polynomial kernels, whose Gram matrix has the exact low-rank factor
    ``Q = V Vᵀ`` through the explicit feature map (rank ``C(d + degree, degree)``):
    a Mehrotra predictor-corrector interior-point method whose Newton systems cost
    ``O(n r²)``. Its interior solution is snapped to the bounds by complementarity
    and then polished by SMO so the result meets the same test.

``"auto"`` picks ``"ipm"`` for polynomial kernels with a feature map of rank at most
``min(n, 400)``, ``"smo"`` otherwise.

Two backends implement both methods:

``"numpy"`` (:mod:`._smo`, :mod:`._ipm`, :mod:`._rows`)
    One Python loop over NumPy float64 arrays on the CPU (input on another device is
    copied to the CPU). Fastest on the CPU: the loop is dispatch-bound.
``"torch"`` (:mod:`._torch`)
    The whole state in tensors on the input's device, a batch of problems advanced
    together, convergence checked every ``CHECK_EVERY`` iterations (one host sync per
    block). The way to solve on a GPU.

``"auto"`` picks NumPy on the CPU and torch elsewhere (see ``docs/svm_solver.md``).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from torchdrcpi import _validate as v
from torchdrcpi.svm import _ipm, _smo
from torchdrcpi.svm._rows import DenseRows, OnDemandRows
from torchdrcpi.svm.kernels import KERNELS, KernelSpec, polynomial_features

__all__ = [
    "BACKENDS",
    "ConvergenceWarning",
    "DualSolution",
    "KernelOverflowError",
    "poly_feature_map",
    "solve_dual",
]

BACKENDS = ("auto", "numpy", "torch")
MAX_IPM_RANK = 400
#: The smallest gap the solver aims for: a gap is a difference of gradient entries of order
#: one, which float64 resolves to a few ulps; below this no iteration can make progress.
TOL_FLOOR = 100 * float(np.finfo(np.float64).eps)
METHODS = ("auto", "smo", "ipm")
DEFAULT_MEMORY_BUDGET = 1 << 30  # bytes for a precomputed float64 kernel matrix
_LOG_MAX = math.log(np.finfo(np.float64).max)

# One feature map for the solver and the classifiers' decision functions.
poly_feature_map = polynomial_features


class ConvergenceWarning(UserWarning):
    """The solver stopped at ``max_iter`` before meeting its optimality test."""


class KernelOverflowError(ValueError):
    """The kernel overflows float64 on this data (a ``ValueError``)."""


@dataclass
class DualSolution:
    """Result of :func:`solve_dual`: float64 tensors on the input's device, padded like it.

    Attributes
    ----------
    alpha : Tensor of shape (B, n)
        Dual variables, exactly 0 or ``C`` at the bounds; 0 on padding.
    rho : Tensor of shape (B,)
        libsvm's ρ: the decision function is ``Σ_i y_i α_i k(x_i, x) − ρ``.
    objective : Tensor of shape (B,)
        Dual objective ``½ αᵀQα − Σ α``.
    gap : Tensor of shape (B,)
        Final maximal violating pair gap (``≤ tol`` when converged).
    n_iter : Tensor of shape (B,), int64
        SMO iterations (plus Newton and finish steps).
    converged : Tensor of shape (B,), bool
    method : str
        The method used, ``"smo"`` or ``"ipm"``.
    backend : str
        The backend used, ``"numpy"`` or ``"torch"``.
    """

    alpha: Tensor
    rho: Tensor
    objective: Tensor
    gap: Tensor
    n_iter: Tensor
    converged: Tensor
    method: str
    backend: str = "numpy"


def overflow_error(spec: KernelSpec, X: Tensor, mask: Tensor, what: str) -> KernelOverflowError:
    """The error for a kernel that is not finite: names the parameters and the data scale."""
    with torch.no_grad():
        scale = float(X.abs().amax(-1).masked_fill(~mask, 0).max()) if X.numel() else 0.0
    return KernelOverflowError(
        f"{spec.describe()} overflows float64 on this data (max |x| = {scale:.3g}): "
        f"{what}. Reduce the kernel parameters (gamma, coef0, degree) or rescale the data."
    )


def _check_finite_kernel(spec: KernelSpec, X: Tensor, mask: Tensor, C: float) -> Tensor:
    """Refuse data and kernels that overflow, before any iteration; returns ``k(x_i, x_i)``.

    The bound ``|k(x, x')| ≤ (|γ| max‖x‖² + |coef0|)^degree`` (POLY, Cauchy–Schwarz) or
    ``exp(max(−γ, 0) · 4 max‖x‖²)`` (RBF) being finite makes every Gram entry finite,
    and the square of the gradient bound ``1 + C n max|K|`` being finite keeps the
    solver's arithmetic finite; the SMO gap check is the backstop at the edge.
    """
    if not bool(torch.isfinite(X[mask]).all()):
        raise ValueError("X contains NaN or infinite values")
    xx = float((X * X).sum(-1).masked_fill(~mask, 0).amax()) if X.numel() else 0.0
    if not math.isfinite(xx):
        raise overflow_error(spec, X, mask, "the squared norms ‖x‖² overflow")
    if spec.name == "poly":
        base = abs(spec.gamma) * xx + abs(spec.coef0)
        log_bound = spec.degree * math.log(base) if base > 0 else -math.inf
    else:
        log_bound = max(-spec.gamma, 0.0) * 4.0 * xx
    if not log_bound < _LOG_MAX:
        raise overflow_error(
            spec, X, mask, f"the Gram matrix reaches about 1e{log_bound / math.log(10):.0f}"
        )
    # |∇_i| ≤ 1 + C n max|K|; the pair selection squares gradient differences and the
    # IPM squares Q entries, so the square of that bound must be finite too.
    n = max(int(mask.sum(-1).max()), 1) if mask.numel() else 1
    log_grad = math.log(C) + math.log(n) + max(log_bound, 0.0) + math.log(2.0)
    if not 2.0 * log_grad < _LOG_MAX:
        raise overflow_error(
            spec,
            X,
            mask,
            f"the dual gradient can reach about 1e{log_grad / math.log(10):.0f} (C = {C:g}, "
            f"n = {n}), whose square, used by the pair selection, overflows",
        )
    Kd = spec.diagonal(X).masked_fill(~mask, 0)
    if not bool(torch.isfinite(Kd).all()):
        raise overflow_error(spec, X, mask, "the Gram diagonal is not finite")
    return Kd


def default_max_iter(n: int) -> int:
    """SMO's default iteration budget for ``n`` points: ``max(10⁵, 1000 n)``.

    libsvm allows ``max(10⁷, 100 n)``; a well-posed problem here takes a few times ``n``
    iterations, and ill-conditioned ones (data scaled by 1e6 in one feature and 1e-6 in
    another) would spin for minutes before warning. The budget scales with ``n`` instead.

    Parameters
    ----------
    n : int
        Points per problem.

    Returns
    -------
    int
    """
    return max(100_000, 1000 * int(n))


def check_finite_expansion(
    spec: KernelSpec, support_vectors: Tensor, coef: Tensor, C: float
) -> None:
    """The overflow test of a fit, on a stored expansion ``Σ_j c_j k(x_j, ·) + b``.

    Runs the test :func:`solve_dual` runs on its training set on the support vectors, with
    the box bound ``max(C, max|c_j|)``: a classifier read from a file with finite but
    extreme fields (``coef0 = 1e300``, ``degree = 10**6``, coefficients ``±1e308``) is
    refused as a fit on such data would be.

    Parameters
    ----------
    spec : KernelSpec
    support_vectors : Tensor of shape (S, d)
    coef : Tensor of shape (S,)
    C : float

    Raises
    ------
    KernelOverflowError
        Naming the kernel parameters and the data scale.
    """
    if support_vectors.shape[0] == 0:
        return
    X = support_vectors.detach().to(torch.float64)[None]
    bound = max(float(C), float(coef.detach().abs().max()) if coef.numel() else 0.0)
    with torch.no_grad():
        _check_finite_kernel(spec, X, torch.ones(X.shape[:2], dtype=torch.bool), bound)


def _validate(X, y, C, spec: KernelSpec, tol, method, backend, max_iter) -> float:
    """Check the arguments of :func:`solve_dual`; returns ``C`` as a float."""
    for name, t in (("X", X), ("y", y)):
        v.instance(t, name, Tensor)
        if t.dtype == torch.bool or t.is_complex():
            raise ValueError(f"{name} must hold real numbers, got dtype {t.dtype}")
    if X.ndim != 3 or y.shape != X.shape[:2]:
        raise ValueError(
            f"expected X [B, n, d] and y [B, n], got {tuple(X.shape)}, {tuple(y.shape)}"
        )
    C = v.real(C, "C", low=0.0, low_open=True)
    v.real(tol, "tol", low=0.0, low_open=True)
    v.one_of(method, "method", METHODS)
    if method == "ipm" and not spec.has_features:
        raise ValueError("method='ipm' needs a polynomial kernel with gamma > 0, coef0 >= 0")
    v.one_of(backend, "backend", BACKENDS)
    if max_iter is not None:
        v.non_negative_int(max_iter, "max_iter")
    return C


def resolve_backend(backend: str, device: torch.device) -> str:
    """``"auto"`` → ``"numpy"`` on the CPU (faster there), ``"torch"`` on any other device."""
    if backend == "auto":
        return "numpy" if device.type == "cpu" else "torch"
    return backend


def solve_dual(
    X: Tensor,
    y: Tensor,
    *,
    C: float,
    kernel: str | KernelSpec = "rbf",
    gamma: float = 1.0,
    degree: int = 3,
    coef0: float = 1.0,
    tol: float = 1e-3,
    max_iter: int | None = None,
    method: str = "auto",
    memory_budget: int = DEFAULT_MEMORY_BUDGET,
    shrinking: bool = True,
    finish: bool = True,
    backend: str = "auto",
) -> DualSolution:
    """Solve a batch of C-SVM duals.

    Parameters
    ----------
    X : Tensor of shape (B, n, d)
        Training points, padded to a common ``n``.
    y : Tensor of shape (B, n)
        Labels in ``{−1, +1}``; 0 marks padding (anywhere).
    C : float
        Box constraint, ``> 0``.
    kernel : {"rbf", "poly"} or KernelSpec
        The kernel; a :class:`KernelSpec` overrides ``gamma``, ``degree``, ``coef0``.
    gamma, degree, coef0
        Kernel parameters (see :mod:`torchdrcpi.svm.kernels`).
    tol : float
        Stop when the maximal violating pair gap is ``≤ tol`` (libsvm's ``eps``); a
        ``tol`` below :data:`TOL_FLOOR` (what float64 gaps resolve) is raised to it, with a
        :class:`ConvergenceWarning`.
    max_iter : int, optional
        SMO iteration limit per problem (default :func:`default_max_iter`: ``max(10⁵,
        1000 n)``); reaching it warns with :class:`ConvergenceWarning`, giving the gap
        reached.
    method : {"auto", "smo", "ipm"}
    memory_budget : int
        Bytes allowed for the precomputed float64 kernel matrix; beyond it, rows are
        computed on demand.
    shrinking : bool
        libsvm's shrinking heuristic for SMO.
    finish : bool
        For ``"smo"``: stop SMO at gap ``0.1``, run the active-set finish, then SMO
        again to ``tol``.
    backend : {"auto", "numpy", "torch"}
        Where the iterations run (see the module docstring); ``"auto"`` is NumPy on
        the CPU and torch on other devices.

    Returns
    -------
    DualSolution
        Tensors on ``X``'s device.

    Raises
    ------
    ValueError
        On bad arguments, and (as :class:`KernelOverflowError`) when the kernel is not
        finite on the data: the message names the kernel parameters and the data scale.
    """
    spec = (
        kernel
        if isinstance(kernel, KernelSpec)
        else KernelSpec(kernel if kernel in KERNELS else str(kernel), gamma, degree, coef0)
    )
    C = _validate(X, y, C, spec, tol, method, backend, max_iter)
    tol = float(tol)
    if tol < TOL_FLOOR:
        warnings.warn(
            f"tol={tol:g} is below what float64 gaps can resolve; using {TOL_FLOOR:g}",
            ConvergenceWarning,
            stacklevel=2,
        )
        tol = TOL_FLOOR
    device = X.device
    X = X.detach().to(torch.float64)
    y = y.detach().to(device=device, dtype=torch.float64)
    if not bool(((y == 1) | (y == -1) | (y == 0)).all()):
        raise ValueError("y must hold -1 or +1 (0 for padding)")
    mask = y != 0
    X = X.masked_fill(~mask[..., None], 0.0)  # padding is never read, whatever it holds
    _, n, d = X.shape
    if max_iter is None:
        max_iter = default_max_iter(n)
    if method == "auto":
        rank = spec.feature_rank(d)
        method = "ipm" if rank is not None and rank <= min(n, MAX_IPM_RANK) else "smo"
    with torch.no_grad():
        Kd = _check_finite_kernel(spec, X, mask, C)
        backend = resolve_backend(backend, device)
        settings = (C, spec, tol, int(max_iter), method, memory_budget, shrinking, finish)

        def fail(what: str) -> KernelOverflowError:
            return overflow_error(spec, X, mask, what)

        if backend == "torch":
            from torchdrcpi.svm import _torch

            res = _torch.solve(X, y, mask, Kd, *settings, fail=fail)
        else:
            res = _solve_numpy(X, y, Kd, *settings, fail=fail)
    alpha, rho, objective, gap, n_iter, converged = res
    if not bool(converged.all()):
        bad = torch.nonzero(~converged).flatten().tolist()
        warnings.warn(
            f"SMO reached max_iter={max_iter} before the gap fell to tol={tol} "
            f"(problems {bad}, gaps {gap[~converged].tolist()})",
            ConvergenceWarning,
            stacklevel=2,
        )
    return DualSolution(alpha, rho, objective, gap, n_iter, converged, method, backend)


def _solve_numpy(X, y, Kd, C, spec, tol, max_iter, method, memory_budget, shrinking, finish, fail):
    """The NumPy backend; returns ``alpha, rho, objective, gap, n_iter, converged`` tensors."""
    device = X.device
    yn = y.cpu().numpy()
    B, n, _ = X.shape
    steps = np.zeros(B, dtype=np.int64)
    alpha0 = lowrank = None
    if method == "ipm":
        F = spec.features(X).cpu().numpy()
        F *= (yn != 0)[:, :, None]
        if not np.isfinite(F).all():
            raise fail("the polynomial feature map is not finite")
        a, z, w, steps = _ipm.ipm(F * yn[:, :, None], yn, C)
        alpha0 = _ipm.snap(a, z, w, yn, C)
        alpha0[~_ipm.snap_feasible(alpha0, yn, C)] = 0.0
        lowrank = F
    if B * n * n * 8 <= memory_budget:
        rows = DenseRows(X, spec, lowrank)
    else:
        rows = OnDemandRows(X, spec, memory_budget // max(8 * n, 1))
    Kdn = Kd.cpu().numpy()

    n_iter = np.zeros(B, dtype=np.int64)
    if method == "smo" and finish and tol < _ipm.FINISH_GAP:
        # SMO until the bound sets settle, then the active-set finish (see _ipm.active_set).
        alpha0, vy0, n_iter, conv1, _ = _smo.smo(
            rows, Kdn, yn, C, _ipm.FINISH_GAP, max_iter, shrinking=shrinking, fail=fail
        )
        for b in np.flatnonzero(conv1):
            steps[b] += _ipm.active_set(rows, b, yn[b], alpha0[b], vy0[b], C, tol)
    # max_iter bounds the SMO iterations of both phases together.
    alpha, vy, n_iter2, converged, gap = _smo.smo(
        rows,
        Kdn,
        yn,
        C,
        tol,
        np.maximum(max_iter - n_iter, 0),  # each problem's own remaining budget
        alpha=alpha0,
        shrinking=shrinking,
        fail=fail,
    )
    n_iter = n_iter + n_iter2
    valid = yn != 0
    G = -yn * vy
    objective = 0.5 * (alpha * (G - 1.0) * valid).sum(1)
    if not np.isfinite(objective).all():
        raise fail("the dual objective is not finite")
    out = (alpha, _smo.rho(yn, alpha, vy, C), objective, gap, n_iter + steps, converged)
    return tuple(torch.from_numpy(np.ascontiguousarray(v)).to(device) for v in out)
