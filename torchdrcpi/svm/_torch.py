"""Torch backend: the same SMO, IPM, snap, finish and bias with the state in tensors.

Everything lives on the input's device. All problems of a batch advance together in
fixed-shape tensor ops; a problem that has met its threshold (or its budget) keeps
taking zero steps until the next check, so a block of ``CHECK_EVERY`` iterations
needs no host synchronisation (no ``.item()``, no ``bool(tensor)``). The checks, the
shrinking pass and the events (unshrink, convergence) run between blocks.

The pair update works on ``t = y ⊙ α``: with ``λ ≥ 0`` the step along the violating
pair, ``t_i += λ`` and ``t_j −= λ``, and the box ``0 ≤ α ≤ C`` becomes
``lo ≤ t ≤ hi`` with ``(lo, hi) = (0, C)`` for ``y = +1`` and ``(−C, 0)`` for ``y = −1``
(``(0, 0)`` on padding). Membership of libsvm's I_up / I_low is then ``t < hi`` /
``t > lo``, and shrinking sets a variable's ``(hi, lo)`` to ``(−inf, +inf)``. The
gradient is updated on all variables (full rows), so unshrinking needs no
reconstruction; shrinking only restricts the selection.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor

from torchdrcpi.svm import _ipm as _np_ipm
from torchdrcpi.svm._smo import SHRINK_EVERY, TAU
from torchdrcpi.svm.kernels import KernelSpec

CHECK_EVERY = 32  # SMO iterations between host syncs (docs/svm_solver.md: measured)
_ROW_CHUNK = 1 << 22  # kernel entries per chunk of an on-demand matrix-vector product


class Rows:
    """Kernel rows on the device: a precomputed Gram matrix or rows computed on demand.

    Parameters
    ----------
    X : Tensor of shape (B, n, d)
    spec : KernelSpec
    dense : bool
        Precompute ``K [B, n, n]`` (otherwise each row costs ``O(n d)``).
    lowrank : Tensor of shape (B, n, r), optional
        Features with ``K = Φ Φᵀ`` for matrix-vector products without ``K``.
    """

    def __init__(self, X: Tensor, spec: KernelSpec, dense: bool, lowrank: Tensor | None = None):
        self.X, self.spec, self.lowrank = X, spec, lowrank
        self.K = spec.matrix(X, X) if dense else None
        self.ar = torch.arange(X.shape[0], device=X.device)

    def rows(self, i: Tensor) -> Tensor:
        """Row ``i[b]`` of problem ``b``'s Gram matrix, ``[B, n]``."""
        if self.K is not None:
            return self.K[self.ar, i]
        return self.spec.matrix(self.X[self.ar, i][:, None, :], self.X)[:, 0]

    def matvec(self, v: Tensor) -> Tensor:
        """``K_b v_b`` for each problem, ``[B, n]``."""
        if self.K is not None:
            return (self.K @ v[..., None])[..., 0]
        if self.lowrank is not None:
            F = self.lowrank
            return (F @ (F.transpose(1, 2) @ v[..., None]))[..., 0]
        n = self.X.shape[1]
        step = max(1, _ROW_CHUNK // max(n * self.X.shape[0], 1))
        parts = [
            (self.spec.matrix(self.X[:, s : s + step], self.X) @ v[..., None])[..., 0]
            for s in range(0, n, step)
        ]
        return torch.cat(parts, 1)

    def block(self, b: int, r: Tensor, c: Tensor) -> Tensor:
        """``K_b[r][:, c]``."""
        if self.K is not None:
            return self.K[b][r][:, c]
        return self.spec.matrix(self.X[b, r], self.X[b, c])


class _SMOState:
    """The SMO state of a batch: ``t = yα``, ``vy = −y ⊙ ∇``, bounds and per-problem flags."""

    def __init__(self, rows: Rows, Kd, y, mask, C, tol, budget, alpha, shrinking):
        B = y.shape[0]
        self.rows, self.Kd, self.C, self.tol, self.budget = rows, Kd, C, tol, budget
        box = torch.full_like(y, C)  # not torch.where(.., C, 0.0): that is float32
        self.hi = torch.where(y > 0, box, 0.0) * mask
        self.lo = torch.where(y < 0, -box, 0.0) * mask
        self.hi_e, self.lo_e = self.hi.clone(), self.lo.clone()  # ∓inf where shrunk
        if alpha is None:
            self.t = torch.zeros_like(y)
            self.vy = y.clone()  # ∇ = −1 at α = 0
        else:
            self.t = (y * alpha).clamp(self.lo, self.hi)
            self.vy = (y - rows.matvec(self.t)) * mask
        self.n_iter = torch.zeros(B, dtype=torch.long, device=y.device)
        self.done = mask.sum(1) == 0
        self.converged = self.done.clone()
        self.unshrunk = torch.full_like(self.done, not shrinking)
        self.shrunk = torch.zeros_like(self.done)
        self.thr = torch.where(self.unshrunk, tol, 10 * tol).to(y.dtype)
        self.ninf = torch.tensor(-torch.inf, dtype=y.dtype, device=y.device)
        self.pinf = torch.tensor(torch.inf, dtype=y.dtype, device=y.device)

    def extremes(self):
        """``G_max`` over I_up with its index, ``G_min`` over I_low, and ``sl``."""
        Gmax, i = torch.where(self.t < self.hi_e, self.vy, self.ninf).max(1)
        sl = torch.where(self.t > self.lo_e, self.vy, self.pinf)
        return Gmax, i, sl.amin(1), sl

    def step(self) -> None:
        """One WSS2 pair per problem; problems not running take a zero step."""
        Gmax, i, Gmin, sl = self.extremes()
        run = (Gmax - Gmin > self.thr) & ~self.done & (self.n_iter < self.budget)
        Ki = self.rows.rows(i)
        i1 = i[:, None]
        quad = (self.Kd.gather(1, i1) + self.Kd - 2.0 * Ki).clamp_min_(TAU)
        j1 = ((Gmax[:, None] - sl).clamp_min_(0.0).square_() / quad).argmax(1, keepdim=True)
        Kj = self.rows.rows(j1[:, 0])
        ti, tj = self.t.gather(1, i1), self.t.gather(1, j1)
        hi_i, lo_j = self.hi.gather(1, i1), self.lo.gather(1, j1)
        lam = (Gmax[:, None] - self.vy.gather(1, j1)) / quad.gather(1, j1)
        lim_i, lim_j = hi_i - ti, tj - lo_j
        lam = torch.where(run[:, None], lam.minimum(lim_i).minimum(lim_j), 0.0)
        # A variable reaching its bound lands on it exactly (the membership tests are exact).
        # The min/max guard the other variable against a rounding step past its bound.
        ti_new = torch.where(lam >= lim_i, hi_i, (ti + lam).minimum(hi_i))
        tj_new = torch.where(lam >= lim_j, lo_j, (tj - lam).maximum(lo_j))
        self.t.scatter_(1, i1, ti_new)
        self.t.scatter_(1, j1, tj_new)
        self.vy.addcmul_(Ki, ti_new - ti, value=-1.0)
        self.vy.addcmul_(Kj, tj_new - tj, value=-1.0)
        self.n_iter += run

    def check(self, shrink: bool) -> tuple[bool, bool]:
        """Events between blocks (libsvm's rules); returns ``(all done, gap not finite)``."""
        tol = self.tol
        Gmax, _, Gmin, _ = self.extremes()
        gap = Gmax - Gmin
        live = ~self.done
        bad = live & (torch.isnan(gap) | (gap == torch.inf))
        hit = live & (gap <= tol)
        newly = hit & ~self.shrunk  # optimal on the full set
        self.done |= newly
        self.converged |= newly
        live = ~self.done
        near = live & (gap <= 10 * tol)
        unshrink = (hit & self.shrunk) | (near & ~self.unshrunk)
        self.unshrunk |= near
        u = unshrink[:, None]
        self.hi_e = torch.where(u, self.hi, self.hi_e)
        self.lo_e = torch.where(u, self.lo, self.lo_e)
        self.shrunk &= ~unshrink
        self.done |= live & (self.n_iter >= self.budget)
        self.thr = torch.where(self.unshrunk, tol, 10 * tol).to(gap.dtype)
        if shrink:
            up, low = self.t < self.hi_e, self.t > self.lo_e
            cand = (~self.done & ~unshrink)[:, None]
            s = cand & (
                (up & ~low & (self.vy < Gmin[:, None])) | (low & ~up & (self.vy > Gmax[:, None]))
            )
            self.hi_e = torch.where(s, self.ninf, self.hi_e)
            self.lo_e = torch.where(s, self.pinf, self.lo_e)
            self.shrunk |= s.any(1)
        done, nonfinite = torch.stack([self.done.all(), bad.any()]).tolist()
        return done, nonfinite

    def final_gap(self) -> Tensor:
        self.hi_e, self.lo_e = self.hi, self.lo
        Gmax, _, Gmin, _ = self.extremes()
        return Gmax - Gmin


def smo(
    rows: Rows,
    Kd: Tensor,
    y: Tensor,
    mask: Tensor,
    C: float,
    tol: float,
    budget: Tensor,
    alpha: Tensor | None = None,
    shrinking: bool = True,
    check_every: int = CHECK_EVERY,
    fail: Callable[[str], Exception] | None = None,
):
    """Batched SMO on the device. Returns ``alpha, vy, n_iter, converged, gap``."""
    st = _SMOState(rows, Kd, y, mask, C, tol, budget, alpha, shrinking)
    since_shrink = 0
    while True:
        shrink = shrinking and since_shrink >= SHRINK_EVERY
        since_shrink = 0 if shrink else since_shrink
        done, nonfinite = st.check(shrink)
        if nonfinite and fail is not None:
            raise fail("the SMO gap is not finite")
        if done:
            break
        for _ in range(check_every):
            st.step()
        since_shrink += check_every
    gap = st.final_gap()
    return st.t * y, st.vy, st.n_iter, st.converged, gap


def rho(y: Tensor, mask: Tensor, alpha: Tensor, vy: Tensor, C: float) -> Tensor:
    """libsvm's Solver::calculate_rho for each problem, vectorised."""
    yG = -vy
    upper, lower = alpha >= C, alpha <= 0
    free = mask & ~upper & ~lower
    nfree = free.sum(1)
    mean_free = (yG * free).sum(1) / nfree.clamp_min(1)
    ub_set = mask & ((upper & (y < 0)) | (lower & (y > 0)))
    lb_set = mask & ((upper & (y > 0)) | (lower & (y < 0)))
    ub = torch.where(ub_set, yG, torch.inf).amin(1)
    lb = torch.where(lb_set, yG, -torch.inf).amax(1)
    fu, fl = torch.isfinite(ub), torch.isfinite(lb)
    r = torch.where(fu & fl, 0.5 * (ub + lb), torch.where(fu, ub, torch.where(fl, lb, 0.0)))
    r = torch.where(nfree > 0, mean_free, r)
    return torch.where(mask.any(1), r, 0.0)


# ----------------------------------------------------------------------------- IPM


def _spd_solve(S: Tensor, x: Tensor) -> Tensor:
    """Batched SPD solve; a problem whose ``S`` is not SPD gets NaN (see the NumPy twin)."""
    bad = ~torch.isfinite(S).flatten(1).all(1)
    eye = torch.eye(S.shape[-1], dtype=S.dtype, device=S.device)
    S = torch.where(bad[:, None, None], eye, S)
    L, info = torch.linalg.cholesky_ex(S)
    bad = bad | (info != 0)
    L = torch.where(bad[:, None, None], eye, L)
    t = torch.cholesky_solve(x[..., None], L)[..., 0]
    return torch.where(bad[:, None], torch.nan, t)


def _frac_to_boundary(x: Tensor, dx: Tensor) -> Tensor:
    return torch.where(dx < 0, -x / dx, torch.inf).amin(1)


def ipm(V: Tensor, y: Tensor, mask: Tensor, C: float, max_steps: int = _np_ipm.IPM_MAX_STEPS):
    """Mehrotra predictor-corrector IPM with ``Q = V Vᵀ`` (the NumPy method, in torch).

    One host sync per Newton step (whether any problem is still active).
    Returns ``alpha, z, w, steps``.
    """
    B, n, rank = V.shape
    dt, dev = V.dtype, V.device
    a = torch.full((B, n), 0.5 * C, dtype=dt, device=dev)
    z = torch.ones(B, n, dtype=dt, device=dev)
    w = torch.ones(B, n, dtype=dt, device=dev)
    bias = torch.zeros(B, dtype=dt, device=dev)
    steps = torch.zeros(B, dtype=torch.long, device=dev)
    active = torch.ones(B, dtype=torch.bool, device=dev)
    e = mask.to(dt)
    nv = mask.sum(1).clamp_min(1).to(dt)
    Vt = V.transpose(1, 2)
    eye = torch.eye(rank, dtype=dt, device=dev)
    scale = 1.0 + V.abs().sum(2).amax(1) ** 2  # bound on |Q_ij|
    for _ in range(max_steps):
        s = C - a
        rd = ((V @ (Vt @ a[..., None]))[..., 0] - e + y * bias[:, None] - z + w) * e
        rp = (y * a).sum(1)
        mu = ((a * z + s * w) * e).sum(1) / (2 * nv)
        converged = (
            (mu <= _np_ipm.IPM_MU_TOL * scale)
            & (rd.abs().amax(1) <= _np_ipm.IPM_DUAL_TOL * scale)
            & (rp.abs() <= _np_ipm.IPM_PRIMAL_TOL * C * nv)
        )
        Dinv = 1.0 / (z / a + w / s)
        VD = V * Dinv[..., None]
        S = eye + Vt @ VD
        VDt = VD.transpose(1, 2)

        def minv(x, Dinv=Dinv, VD=VD, VDt=VDt, S=S):
            tt = _spd_solve(S, (VDt @ x[..., None])[..., 0])
            return Dinv * x - (VD @ tt[..., None])[..., 0]

        v = minv(y)
        yv = torch.where(mask.any(1), (y * v).sum(1), 1.0)

        def direction(ca, cs, a=a, s=s, z=z, w=w, rd=rd, rp=rp, v=v, yv=yv, minv=minv):
            u = minv(-rd + ca / a - cs / s)
            db = ((y * u).sum(1) + rp) / yv
            da = u - v * db[:, None]
            return da, db, (ca - z * da) / a, (cs + w * da) / s

        def max_step(da, dz, dw, a=a, s=s, z=z, w=w):
            return torch.stack(
                [
                    _frac_to_boundary(a, da),
                    _frac_to_boundary(s, -da),
                    _frac_to_boundary(z, dz),
                    _frac_to_boundary(w, dw),
                ]
            ).amin(0)

        da, db, dz, dw = direction(-a * z, -s * w)
        tt = max_step(da, dz, dw).clamp_max(1.0)[:, None]
        mu_aff = (((a + tt * da) * (z + tt * dz) + (s - tt * da) * (w + tt * dw)) * e).sum(1)
        mu_aff = mu_aff / (2 * nv)
        sigma = (mu_aff / mu.clamp_min(1e-300)).clamp(0.0, 1.0) ** 3
        smu = (sigma * mu)[:, None]
        da, db, dz, dw = direction(smu - a * z - da * dz, smu - s * w + da * dw)
        tt = (_np_ipm.IPM_STEP_BACK * max_step(da, dz, dw)).clamp_max(1.0)
        na = (a + tt[:, None] * da).clamp(1e-300, C * (1 - 1e-16))
        nz, nw, nb = z + tt[:, None] * dz, w + tt[:, None] * dw, bias + tt * db
        finite = torch.isfinite(nb) & torch.isfinite(torch.stack([na, nz, nw])).all(2).all(0)
        active = active & ~converged & finite
        if not bool(active.any()):
            break
        m = active[:, None]
        a, z, w = torch.where(m, na, a), torch.where(m, nz, z), torch.where(m, nw, w)
        bias = torch.where(active, nb, bias)
        steps += active
    return a, z, w, steps


def snap(alpha: Tensor, z: Tensor, w: Tensor, y: Tensor, mask: Tensor, C: float) -> Tensor:
    """Snap to the bounds by complementarity, spread ``yᵀα`` over the free variables."""
    s = C - alpha
    lower = alpha < z
    upper = (s < w) & ~lower
    a = torch.where(lower, 0.0, torch.where(upper, C, alpha)) * mask
    free = mask & ~lower & ~upper
    res = (y * a).sum(1, keepdim=True)
    nfree = free.sum(1, keepdim=True)
    fix = free & (nfree > 0) & (res != 0)
    return torch.where(fix, (a - res * y / nfree.clamp_min(1)).clamp(0.0, C), a)


# ----------------------------------------------------------------------------- finish


def active_set(rows: Rows, b: int, y, mask, alpha, vy, C: float, tol: float) -> int:
    """Primal active-set finish of problem ``b`` in place (see :func:`._ipm.active_set`).

    Data-dependent shapes (the free set), so it syncs each step; it runs once, after
    SMO has reached gap 0.1, and takes a few steps.
    """
    valid = torch.nonzero(mask[b]).flatten()
    yv, a, vyv = y[b, valid], alpha[b, valid], vy[b, valid]
    F = torch.nonzero((a > 0) & (a < C)).flatten()
    steps = 0
    if len(F) == 0:
        return 0
    eye_cache: dict[int, Tensor] = {}
    while steps < _np_ipm.FINISH_MAX_STEPS:
        steps += 1
        Kall = rows.block(b, valid[F], valid)  # [|F|, nv]
        yF = yv[F]
        QFF = Kall[:, F] * yF[:, None] * yF[None, :]
        GF = -yF * vyv[F]
        eye = eye_cache.setdefault(len(F), torch.eye(len(F), dtype=a.dtype, device=a.device))
        for ridge in _np_ipm.FINISH_RIDGES:
            L, info = torch.linalg.cholesky_ex(QFF + ridge * eye)
            if int(info) == 0:
                break
        else:
            break
        uv = torch.cholesky_solve(torch.stack([-GF, yF], 1), L)
        u, v = uv[:, 0], uv[:, 1]
        yv_ = float(yF @ v)
        lam = float(yF @ u) / yv_ if yv_ != 0 else 0.0
        pF = u - v * lam
        aF = a[F]
        ratio = torch.where(pF > 0, (C - aF) / pF, torch.where(pF < 0, -aF / pF, torch.inf))
        t = min(1.0, float(ratio.min()))
        if t * float(GF @ pF) + 0.5 * t * t * float(pF @ (QFF @ pF)) > 0:
            break  # not a descent step (rounding on a near-singular Q_FF)
        newF = aF + t * pF
        hit = ratio <= t if t < 1.0 else torch.zeros_like(pF, dtype=torch.bool)
        newF = torch.where(hit, (pF > 0).to(pF.dtype) * C, newF).clamp(0.0, C)
        a[F] = newF
        vyv -= (yF * (newF - aF)) @ Kall
        if t < 1.0:
            F = F[~hit]
            if len(F) == 0:
                break
            continue
        mu = yv * (vyv[F].mean() - vyv)  # ≥ 0 needed at α = 0, ≤ 0 at α = C
        fixed = torch.ones_like(a, dtype=torch.bool)
        fixed[F] = False
        viol = torch.where(fixed & (a <= 0), -mu, torch.where(fixed & (a >= C), mu, -torch.inf))
        cand = torch.nonzero(viol > _np_ipm.FINISH_FREE_TOL * tol).flatten()
        if len(cand) == 0:
            break
        top = cand[torch.argsort(-viol[cand])[: _np_ipm.FINISH_FREE_MAX]]
        F = torch.unique(torch.cat([F, top]))
    alpha[b, valid] = a
    vy[b, valid] = vyv
    return steps


# ----------------------------------------------------------------------------- entry


def solve(X, y, mask, Kd, C, spec, tol, max_iter, method, memory_budget, shrinking, finish, fail):
    """The torch backend of :func:`~torchdrcpi.svm.solve_dual` (tensors in, tensors out)."""
    B, n, _ = X.shape
    dev = X.device
    steps = torch.zeros(B, dtype=torch.long, device=dev)
    alpha0 = lowrank = None
    if method == "ipm":
        F = spec.features(X) * mask[..., None]
        if not bool(torch.isfinite(F).all()):
            raise fail("the polynomial feature map is not finite")
        a, z, w, steps = ipm(F * y[..., None], y, mask, C)
        alpha0 = snap(a, z, w, y, mask, C)
        feasible = (y * alpha0).sum(1).abs() <= _np_ipm.SNAP_FEASIBLE * C * max(n, 1)
        feasible &= torch.isfinite(alpha0).all(1)
        alpha0 = torch.where(feasible[:, None], alpha0, 0.0)
        lowrank = F
    rows = Rows(X, spec, dense=B * n * n * 8 <= memory_budget, lowrank=lowrank)
    budget = torch.full((B,), max_iter, dtype=torch.long, device=dev)
    n_iter = torch.zeros(B, dtype=torch.long, device=dev)
    if method == "smo" and finish and tol < _np_ipm.FINISH_GAP:
        alpha0, vy0, n_iter, conv1, _ = smo(
            rows, Kd, y, mask, C, _np_ipm.FINISH_GAP, budget, shrinking=shrinking, fail=fail
        )
        for b in torch.nonzero(conv1).flatten().tolist():
            steps[b] += active_set(rows, b, y, mask, alpha0, vy0, C, tol)
    alpha, vy, n2, converged, gap = smo(
        rows,
        Kd,
        y,
        mask,
        C,
        tol,
        (budget - n_iter).clamp_min(0),
        alpha=alpha0,
        shrinking=shrinking,
        fail=fail,
    )
    objective = 0.5 * (alpha * (-y * vy - 1.0) * mask).sum(1)
    if not bool(torch.isfinite(objective).all()):
        raise fail("the dual objective is not finite")
    return alpha, rho(y, mask, alpha, vy, C), objective, gap, n_iter + n2 + steps, converged
