"""Boundary geometry of the SVM policy and directed probe states.

Everything here lives in the scaled space [−1, 1]^d where the classifiers were trained.

For every non-constant binary classifier f and every support vector x_i:

1. the projection u_i of x_i on the boundary f = 0 solves the Lagrange conditions of
   min ‖u − x_i‖² s.t. f(u) = 0 — n + 1 equations λ ∇f(u) + u − x_i = 0, f(u) = 0 — by
   Powell's hybrid method (``scipy.optimize.root(method="hybr")``) from (x_i, 0), with the
   residual's Jacobian from torch autograd;
2. projections that did not converge or lie outside [−1, 1]^d are discarded (and counted);
3. the unit normal g_i = ∇f(u_i)/‖∇f(u_i)‖ and spread σ_i = ‖x_i − u_i‖;
4. the probe budget M is split m_i ∝ σ_i (largest remainder), and
5. z_ij = u_i + d_ij g_i, d_ij ~ N(0, σ_i), j = 1..m_i.

The boundary solves run in float64 whatever the classifier's dtype.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.optimize
import torch
from torch import Tensor

from torchdrcpi import _validate as v
from torchdrcpi._choices import OUT_OF_BOX_RULES
from torchdrcpi._profile import labelled
from torchdrcpi.svm.kernels import KernelSpec

if TYPE_CHECKING:
    from torchdrcpi.svm import OneVsRestSVC

__all__ = [
    "DERIVATIVES",
    "BoundaryProjections",
    "normals",
    "project_support_vectors",
    "sample_directed",
    "split_budget",
]

DERIVATIVES = ("closed_form", "autograd")


@dataclass(frozen=True)
class BoundaryProjections:
    """Valid projections of support vectors on their classifier's boundary.

    Attributes
    ----------
    actions : Tensor
        ``[m]`` index of the classifier (action) each row belongs to.
    support_vectors, projections, normals : Tensor
        ``[m, d]`` x_i, u_i and the unit normals g_i (scaled space, float64).
    spreads : Tensor
        ``[m]`` σ_i = ‖x_i − u_i‖.
    n_attempted : int
        Support vectors of non-constant classifiers (one solve each).
    n_not_converged, n_outside : int
        Solves discarded because hybr failed or the projection left [−1, 1]^d.
    """

    actions: Tensor
    support_vectors: Tensor
    projections: Tensor
    normals: Tensor
    spreads: Tensor
    n_attempted: int
    n_not_converged: int
    n_outside: int

    def __len__(self) -> int:
        return int(self.spreads.shape[0])


class _Expansion:
    """f(u) = Σ_j c_j k(x_j, u) + b of one binary classifier, in float64, at one point u.

    The Lagrange residual and its Jacobian are evaluated either by autograd through the
    kernel (any kernel) or by the kernels' closed-form derivatives written in torch (RBF,
    POLY): the same numbers with ~10× fewer small-tensor dispatches, which is what a hybr
    solve of a few dozen evaluations per support vector spends its time on.
    """

    def __init__(self, classifier: OneVsRestSVC, estimator, derivatives: str) -> None:
        self.sv = torch.as_tensor(estimator.support_vectors_).detach().cpu().double()
        self.coef = torch.as_tensor(estimator.dual_coef_).detach().cpu().double().reshape(-1)
        self.b = float(estimator.intercept_)
        self.spec = KernelSpec(
            classifier.kernel, classifier.gamma, classifier.degree, classifier.coef0
        )
        self.eye = torch.eye(self.sv.shape[1], dtype=torch.float64)
        v.one_of(derivatives, "derivatives", DERIVATIVES)
        if derivatives == "closed_form":
            self.value_grad_hess = self._closed_form
        else:
            self.value_grad_hess = self._autograd

    def f(self, u: Tensor) -> Tensor:
        """f at ``u`` of shape ``[d]`` (a scalar) or ``[n, d]`` (``[n]``)."""
        points = u if u.ndim == 2 else u[None]
        f = self.spec.matrix(points, self.sv) @ self.coef + self.b
        return f if u.ndim == 2 else f[0]

    def _autograd(self, u: Tensor, hessian: bool) -> tuple[Tensor, Tensor, Tensor | None]:
        u = u.detach().clone().requires_grad_(True)
        f = self.f(u)
        (g,) = torch.autograd.grad(f, u, create_graph=hessian)
        h = None
        if hessian:
            rows = [torch.autograd.grad(gi, u, retain_graph=True)[0] for gi in g]
            h = torch.stack(rows)
        return f.detach(), g.detach(), h

    def _closed_form(self, u: Tensor, hessian: bool) -> tuple[Tensor, Tensor, Tensor | None]:
        return self.spec.value_grad_hess(u, self.sv, self.coef, self.b, self.eye, hessian)


def normals(classifier: OneVsRestSVC, action: int, points: Tensor) -> Tensor:
    """∇f_a at ``points`` ``[n, d]`` (scaled space) by autograd, in the points' dtype.

    Parameters
    ----------
    classifier : OneVsRestSVC
        Fitted on scaled states.
    action : int
        Whose binary classifier f_a.
    points : Tensor
        ``[n, d]`` points in the scaled space.

    Returns
    -------
    Tensor
        ``[n, d]`` gradients (not normalised).
    """
    x = points.detach().clone().requires_grad_(True)
    f = classifier.estimators_[action].decision_function(x)
    (g,) = torch.autograd.grad(f.sum(), x)
    return g


def _project_one(expansion: _Expansion, x: Tensor, xtol: float) -> tuple[np.ndarray, bool]:
    """hybr on F(u, λ) = (λ ∇f(u) + u − x, f(u)) from (x, 0)."""
    d = x.shape[0]

    def fun(w: np.ndarray) -> np.ndarray:
        wt = torch.from_numpy(w)
        f, g, _ = expansion.value_grad_hess(wt[:d], hessian=False)
        return torch.cat([wt[d] * g + wt[:d] - x, f[None]]).numpy()

    def jac(w: np.ndarray) -> np.ndarray:
        # [[I + λH, g], [gᵀ, 0]]
        wt = torch.from_numpy(w)
        _, g, h = expansion.value_grad_hess(wt[:d], hessian=True)
        assert h is not None  # asked for
        j = torch.zeros(d + 1, d + 1, dtype=torch.float64)
        j[:d, :d] = expansion.eye + wt[d] * h
        j[:d, d] = g
        j[d, :d] = g
        return j.numpy()

    w0 = np.concatenate([x.numpy(), [0.0]])
    sol = scipy.optimize.root(fun, w0, jac=jac, method="hybr", options={"xtol": xtol})
    u = sol.x[:d].copy()
    ok = bool(sol.success) and bool(np.all(np.isfinite(sol.x)))
    if ok:  # hybr can report success on a stalled residual; check f(u) = 0 itself
        ok = abs(float(expansion.f(torch.from_numpy(u)))) < 1e-6
    return u, ok


@labelled("boundary")
def project_support_vectors(
    classifier: OneVsRestSVC,
    *,
    xtol: float = 1e-10,
    box_tol: float = 1e-9,
    derivatives: str = "closed_form",
) -> BoundaryProjections:
    """Project every support vector of every non-constant classifier on its boundary.

    Parameters
    ----------
    classifier : OneVsRestSVC
        Fitted on scaled states.
    xtol : float
        hybr's relative tolerance on the solution.
    box_tol : float
        Slack on the [−1, 1] box test.
    derivatives : {"closed_form", "autograd"}
        How the residual and its Jacobian get ∇f and the Hessian inside the solves (see
        ``_Expansion``); the normals of the result always come from autograd.

    Returns
    -------
    BoundaryProjections
        The valid projections, with the counts of discarded solves.
    """
    xtol = v.real(xtol, "xtol", low=0.0, low_open=True)
    box_tol = v.real(box_tol, "box_tol", low=0.0)
    v.one_of(derivatives, "derivatives", DERIVATIVES)
    rows_a, rows_x, rows_u, rows_g = [], [], [], []
    attempted = not_converged = outside = 0
    d = 0
    for a, estimator in enumerate(classifier.estimators_):
        if estimator.is_constant_ or len(estimator.support_vectors_) == 0:
            continue
        expansion = _Expansion(classifier, estimator, derivatives)
        d = expansion.sv.shape[1]
        valid_x, valid_u = [], []
        for x in expansion.sv:
            attempted += 1
            u, ok = _project_one(expansion, x, xtol)
            if not ok:
                not_converged += 1
            elif np.any(np.abs(u) > 1.0 + box_tol):
                outside += 1
            else:
                valid_x.append(x)
                valid_u.append(torch.from_numpy(u))
        if not valid_u:
            continue
        # Normals by autograd, one call for all of this classifier's projections.
        u_all = torch.stack(valid_u).requires_grad_(True)
        (g,) = torch.autograd.grad(expansion.f(u_all).sum(), u_all)
        norm = g.norm(dim=1, keepdim=True)
        keep = (norm[:, 0] > 0).tolist()
        not_converged += keep.count(False)  # a critical point of f is no boundary point
        for i, k in enumerate(keep):
            if k:
                rows_a.append(a)
                rows_x.append(valid_x[i])
                rows_u.append(valid_u[i])
                rows_g.append(g[i] / norm[i])

    def stack(rows: list[Tensor]) -> Tensor:
        return torch.stack(rows) if rows else torch.zeros(0, d, dtype=torch.float64)

    x_all, u_all = stack(rows_x), stack(rows_u)
    return BoundaryProjections(
        actions=torch.tensor(rows_a, dtype=torch.long),
        support_vectors=x_all,
        projections=u_all,
        normals=stack(rows_g),
        spreads=(x_all - u_all).norm(dim=1),
        n_attempted=attempted,
        n_not_converged=not_converged,
        n_outside=outside,
    )


def split_budget(weights: Tensor, budget: int) -> Tensor:
    """Integer split of ``budget`` proportional to ``weights`` (largest remainder).

    Parameters
    ----------
    weights : Tensor
        ``[m]`` finite weights (negative ones count as 0).
    budget : int
        The total to split.

    Returns
    -------
    Tensor
        ``[m]`` long tensor summing to ``budget``; zero weights everywhere split evenly.
    """
    budget = v.non_negative_int(budget, "budget")
    w = weights.detach().double().cpu()
    if w.numel() == 0:
        raise ValueError("cannot split a budget over zero items")
    if not bool(torch.isfinite(w).all()):
        raise ValueError(f"weights must be finite, got {w.tolist()}")
    w = w.clamp_min(0)
    if not float(w.sum()) > 0:
        w = torch.ones_like(w)
    quota = budget * w / w.sum()
    counts = quota.floor().long()
    rest = budget - int(counts.sum())
    if rest > 0:
        # Stable order so equal remainders go to the earlier items, deterministically.
        order = torch.argsort(quota - counts, descending=True, stable=True)
        counts[order[:rest]] += 1
    return counts


def sample_directed(
    projections: BoundaryProjections,
    budget: int,
    generator: torch.Generator | None = None,
    *,
    out_of_box: str = "clip",
    max_redraws: int = 20,
) -> Tensor:
    """Draw ``budget`` probe states (scaled space, float64, CPU) along the normals.

    Parameters
    ----------
    projections : BoundaryProjections
        At least one valid projection.
    budget : int
        M, the number of probe states.
    generator : torch.Generator, optional
        A CPU generator for the offsets d_ij ~ N(0, σ_i).
    out_of_box : {"clip", "redraw"}
        Samples outside [−1, 1]^d are clipped onto the box, or redrawn (up to
        ``max_redraws`` times, then clipped) **[choice]**.
    max_redraws : int
        Redraw rounds at most with ``out_of_box="redraw"``.

    Returns
    -------
    Tensor
        ``[budget, d]`` probe states u_i + d_ij g_i, split over the projections in
        proportion to their spreads σ_i (:func:`split_budget`).
    """
    v.one_of(out_of_box, "out_of_box", OUT_OF_BOX_RULES)
    budget = v.non_negative_int(budget, "budget")
    max_redraws = v.non_negative_int(max_redraws, "max_redraws")
    if len(projections) == 0:
        raise ValueError("no valid projections to sample around")
    counts = split_budget(projections.spreads, budget)
    idx = torch.repeat_interleave(torch.arange(len(projections)), counts)
    u, g, sigma = projections.projections[idx], projections.normals[idx], projections.spreads[idx]

    def draw(n_rows: Tensor) -> Tensor:
        offsets = torch.randn(n_rows.numel(), generator=generator, dtype=torch.float64)
        return u[n_rows] + (offsets * sigma[n_rows])[:, None] * g[n_rows]

    rows = torch.arange(idx.numel())
    z = draw(rows)
    if out_of_box == "redraw":
        for _ in range(max_redraws):
            bad = (z.abs() > 1.0).any(dim=1).nonzero().flatten()
            if bad.numel() == 0:
                break
            z[bad] = draw(bad)
    return z.clamp(-1.0, 1.0)
