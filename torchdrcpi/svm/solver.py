"""Batched solver of the C-SVM dual (SPEC §3).

For each problem ``b`` of a batch,

    min_α  ½ αᵀ Q α − Σ α      s.t.  0 ≤ α ≤ C,  yᵀ α = 0,      Q_ij = y_i y_j k(x_i, x_j).

Problems of different sizes are padded to a common length; padding has ``y = 0`` and
never enters a working set.

Two methods, both ending on libsvm's optimality test (maximal violating pair gap
``≤ tol``) and libsvm's bias, so they return libsvm's optimum:

``"smo"``
    SMO with libsvm's second-order working-set selection (WSS2, Fan, Chen & Lin 2005),
    shrinking and gradient reconstruction, the kernel matrix precomputed when it fits
    ``memory_budget`` (otherwise rows on demand with a row cache). All problems share
    one Python loop: each iteration selects one pair per problem with a handful of
    vectorised NumPy calls. The loop runs in NumPy on the CPU whatever the device:
    at these sizes (n ≈ 10²–10³) an iteration is dominated by per-call dispatch,
    which is ~1 µs in NumPy against ~10 µs in eager torch.
``"ipm"``
    For polynomial kernels, whose Gram matrix has the exact low-rank factor
    ``Q = V Vᵀ`` through the explicit feature map (rank ``C(d + degree, degree)``):
    a Mehrotra predictor-corrector interior-point method whose Newton systems cost
    ``O(n r²)`` via Sherman–Morrison–Woodbury. SMO needs 10⁵–10⁶ iterations on these
    ill-conditioned problems; the IPM needs a few tens of Newton steps. Its interior
    solution is snapped to the bounds by complementarity and then polished by SMO
    (usually zero or a handful of iterations) so the result meets the same test.

``"auto"`` picks ``"ipm"`` for polynomial kernels with a feature map of rank at most
``min(n, 400)``, ``"smo"`` otherwise.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from torchdrcpi.svm.kernels import KERNELS, polynomial_features
from torchdrcpi.svm.kernels import kernel as _kernel

__all__ = ["ConvergenceWarning", "DualSolution", "poly_feature_map", "solve_dual"]

_TAU = 1e-12  # libsvm's floor for the curvature of a pair
_MAX_IPM_RANK = 400
_FINISH_GAP = 0.1  # SMO gap at which the active-set finish takes over
DEFAULT_MEMORY_BUDGET = 1 << 30  # bytes for a precomputed float64 kernel matrix


class ConvergenceWarning(UserWarning):
    """The solver stopped at ``max_iter`` before meeting its optimality test."""


@dataclass
class DualSolution:
    """Result of :func:`solve_dual` (NumPy, float64, padded like the input).

    Attributes
    ----------
    alpha : ndarray of shape (B, n)
        Dual variables, exactly 0 or ``C`` at the bounds; 0 on padding.
    rho : ndarray of shape (B,)
        libsvm's ρ: the decision function is ``Σ_i y_i α_i k(x_i, x) − ρ``.
    objective : ndarray of shape (B,)
        Dual objective ``½ αᵀQα − Σ α``.
    gap : ndarray of shape (B,)
        Final maximal violating pair gap (``≤ tol`` when converged).
    n_iter : ndarray of shape (B,)
        SMO iterations (plus Newton steps for ``"ipm"``).
    converged : ndarray of shape (B,)
    method : str
        The method used, ``"smo"`` or ``"ipm"``.
    """

    alpha: np.ndarray
    rho: np.ndarray
    objective: np.ndarray
    gap: np.ndarray
    n_iter: np.ndarray
    converged: np.ndarray
    method: str


# ----------------------------------------------------------------------------- kernel access
# Dense linear algebra goes through torch (zero-copy views): it obeys
# torch.set_num_threads, whereas NumPy's OpenBLAS spins its own threads, which made
# an 800×800 matvec 50× slower on a loaded 2-core machine.


def _mm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return torch.matmul(
        torch.from_numpy(np.ascontiguousarray(a)), torch.from_numpy(np.ascontiguousarray(b))
    ).numpy()


def _bmv(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Batched matrix-vector product ``[B, n, r] × [B, r] → [B, n]``."""
    return _mm(A, x[..., None])[..., 0]


def _solve(S: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Batched SPD solve ``S t = x`` (``S ⪰ I`` here, so Cholesky needs no jitter).

    A problem whose ``S`` is not SPD (non-finite after a numerical breakdown) gets NaN,
    so the caller can drop that one problem instead of the whole batch failing.
    """
    St = torch.from_numpy(S)
    bad = ~torch.isfinite(St).flatten(1).all(1)
    if bad.any():
        St = St.clone()
        St[bad] = torch.eye(St.shape[-1], dtype=St.dtype)
    L, info = torch.linalg.cholesky_ex(St)
    bad |= info != 0
    if bad.any():
        L[bad] = torch.eye(L.shape[-1], dtype=L.dtype)
    t = torch.cholesky_solve(torch.from_numpy(x)[..., None], L)[..., 0]
    t[bad] = float("nan")
    return t.numpy()


def _gram(X: np.ndarray, kw: dict) -> np.ndarray:
    """Batched Gram matrices ``[B, n, n]`` in NumPy, in place.

    NumPy here, not torch: on one CPU thread ``np.exp`` is ~8× faster than
    ``torch.exp``, and in-place passes avoid allocating ``B n²`` temporaries.
    """
    K = _mm(X, X.transpose(0, 2, 1))
    if kw["name"] == "rbf":
        xx = (X * X).sum(-1)
        K *= -2.0
        K += xx[:, :, None]
        K += xx[:, None, :]
        np.maximum(K, 0.0, out=K)
        K *= -kw["gamma"]
        np.exp(K, out=K)
    else:
        K *= kw["gamma"]
        K += kw["coef0"]
        p = int(kw["degree"])
        if p != kw["degree"]:
            np.power(K, kw["degree"], out=K)
        elif p > 1:  # square-and-multiply: far cheaper than np.power
            base, K = K, None
            while p:
                if p & 1:
                    K = base.copy() if K is None else np.multiply(K, base, out=K)
                p >>= 1
                if p:
                    np.multiply(base, base, out=base)
    return K


class _DenseRows:
    """Kernel rows from a ``[B, n, n]`` Gram matrix, computed on first use.

    ``lowrank`` (``[B, n, r]`` features with ``K = Φ Φᵀ``) serves matrix-vector
    products without forming ``K``: after the IPM, SMO often needs no row at all.
    """

    def __init__(self, X: Tensor, kw: dict, lowrank: np.ndarray | None = None):
        self.X, self.kw, self.lowrank = X, kw, lowrank
        self.K: np.ndarray | None = None

    def gram(self) -> np.ndarray:
        if self.K is None:
            if self.X.device.type == "cpu":
                self.K = _gram(self.X.numpy(), self.kw)
            else:
                self.K = _kernel(X=self.X, Y=self.X, **self.kw).cpu().numpy()
        return self.K

    def rows(self, prob: np.ndarray, idx: np.ndarray, cols: np.ndarray | None) -> np.ndarray:
        K = self.gram()
        B, n, _ = K.shape
        flat = (prob * n + idx) * n
        if cols is None:
            return K.reshape(B * n, n)[prob * n + idx]
        return np.take(K, flat[:, None] + cols)

    def matvec(self, b: int, v: np.ndarray) -> np.ndarray:
        if self.K is None and self.lowrank is not None:
            F = self.lowrank[b]
            return _mm(F, _mm(F.T, v))
        return _mm(self.gram()[b], v)


class _OnDemandRows:
    """Kernel rows computed on demand (in torch, on the data's device), LRU-cached."""

    def __init__(self, X: Tensor, kw: dict, cache_rows: int):
        self.X, self.kw = X, kw
        self.cache: dict[tuple[int, int], np.ndarray] = {}
        self.cache_rows = max(cache_rows, 16)

    def _row(self, b: int, i: int) -> np.ndarray:
        key = (b, i)
        row = self.cache.pop(key, None)
        if row is None:
            Xb = self.X[b]
            row = _kernel(X=Xb[i : i + 1], Y=Xb, **self.kw)[0].cpu().numpy()
            if len(self.cache) >= self.cache_rows:
                self.cache.pop(next(iter(self.cache)))
        self.cache[key] = row  # re-insert: most recently used last
        return row

    def rows(self, prob: np.ndarray, idx: np.ndarray, cols: np.ndarray | None) -> np.ndarray:
        full = [self._row(int(b), int(i)) for b, i in zip(prob, idx, strict=True)]
        if cols is None:
            return np.stack(full)
        return np.stack([row[c] for row, c in zip(full, cols, strict=True)])

    def matvec(self, b: int, v: np.ndarray) -> np.ndarray:
        Xb = self.X[b]
        vt = torch.as_tensor(v, dtype=Xb.dtype, device=Xb.device)
        out = torch.empty(Xb.shape[0], dtype=Xb.dtype, device=Xb.device)
        nz = torch.nonzero(vt).flatten()
        step = 1024
        for s in range(0, Xb.shape[0], step):
            out[s : s + step] = _kernel(X=Xb[s : s + step], Y=Xb[nz], **self.kw) @ vt[nz]
        return out.cpu().numpy()


# ----------------------------------------------------------------------------- SMO


def _in_up(y: np.ndarray, a: np.ndarray, C: float) -> np.ndarray:
    return ((y > 0) & (a < C)) | ((y < 0) & (a > 0))


def _in_low(y: np.ndarray, a: np.ndarray, C: float) -> np.ndarray:
    return ((y > 0) & (a > 0)) | ((y < 0) & (a < C))


def _pair_update(yi, yj, ai, aj, Gi, Gj, quad, C):
    """libsvm's analytic update of one pair (Solver::Solve), on Python floats."""
    if quad <= 0.0:
        quad = _TAU
    if yi != yj:
        delta = (-Gi - Gj) / quad
        diff = ai - aj
        ai += delta
        aj += delta
        if diff > 0:
            if aj < 0:
                aj, ai = 0.0, diff
        elif ai < 0:
            ai, aj = 0.0, -diff
        if diff > 0:  # C_i - C_j == 0
            if ai > C:
                ai, aj = C, C - diff
        elif aj > C:
            aj, ai = C, C + diff
    else:
        delta = (Gi - Gj) / quad
        s = ai + aj
        ai -= delta
        aj += delta
        if s > C:
            if ai > C:
                ai, aj = C, s - C
        elif aj < 0:
            aj, ai = 0.0, s
        if s > C:
            if aj > C:
                aj, ai = C, s - C
        elif ai < 0:
            ai, aj = 0.0, s
    return ai, aj


def _smo(
    rows,
    Kd: np.ndarray,
    y: np.ndarray,
    C: float,
    tol: float,
    max_iter: int | np.ndarray,
    alpha: np.ndarray | None = None,
    shrinking: bool = True,
    shrink_every: int = 200,
):
    """Batched SMO (WSS2 + shrinking). Returns ``alpha, vy, n_iter, converged, gap``.

    ``vy = −y ⊙ ∇`` is kept instead of the gradient ∇ = Qα − 1: the selection works on
    it directly and its update ``vy −= y_i Δα_i K_i + y_j Δα_j K_j`` needs no signs.
    Working-set membership is kept as additive penalties (0 / ∓inf) updated at the two
    changed indices, so selection is ``argmax(vy + pen)`` without boolean masking.
    Shrinking follows libsvm (``be_shrunk``, unshrink once at ``10 tol``, full check at
    the end) but runs every ``shrink_every`` iterations rather than ``min(n, 1000)``:
    dispatch cost per call grows with the active size, so shrinking early pays.
    """
    B, n = y.shape
    max_iter = np.broadcast_to(np.asarray(max_iter, dtype=np.int64), (B,))  # per problem
    valid = y != 0
    nvalid = valid.sum(1)
    if alpha is None:
        alpha = np.zeros((B, n))
        vy = y.copy()  # ∇ = −1 at α = 0
    else:
        alpha = np.where(valid, alpha, 0.0)
        vy = np.zeros((B, n))
        for b in range(B):
            vy[b] = np.where(valid[b], y[b] - rows.matvec(b, y[b] * alpha[b]), 0.0)
    active = valid.copy()
    n_iter = np.zeros(B, dtype=np.int64)
    done = nvalid == 0
    converged = done.copy()
    unshrunk = np.zeros(B, dtype=bool) | (not shrinking)
    gap = np.full(B, -np.inf)
    inf = np.inf

    def reconstruct(b):
        vy[b] = np.where(valid[b], y[b] - rows.matvec(b, y[b] * alpha[b]), 0.0)
        active[b] = valid[b]

    while not done.all():
        prob = np.flatnonzero(~done)
        nb = len(prob)
        r = np.arange(nb)
        counts = active[prob].sum(1)
        m = int(counts.max())
        if m == n:  # no shrinking yet: whole rows, no column gather
            act = np.broadcast_to(np.arange(n), (nb, n))
            pad = ~valid[prob]
            cols = None
        else:
            act = np.zeros((nb, m), dtype=np.int64)
            for k, b in enumerate(prob):
                act[k, : counts[k]] = np.flatnonzero(active[b])
            pad = np.arange(m)[None, :] >= counts[:, None]
            cols = act
        pidx = prob[:, None]
        ay = np.where(pad, 0.0, y[pidx, act])
        aa = np.where(pad, 0.0, alpha[pidx, act])
        avy = vy[pidx, act]
        aKd = Kd[pidx, act]
        up_pen = np.where(_in_up(ay, aa, C), 0.0, -inf)
        low_pen = np.where(_in_low(ay, aa, C), 0.0, inf)
        thr = np.where(unshrunk[prob], tol, 10 * tol).tolist()
        limit = min(shrink_every, int((max_iter[prob] - n_iter[prob]).min()))
        unit_diag = bool((aKd[~pad] == 1.0).all())  # RBF: quad = 2 (1 − K_it)
        steps = 0
        ks = range(nb)
        while True:
            # Scalars travel as Python floats (.item): a NumPy fancy-index gather
            # costs ~3 µs, an .item ~0.1 µs, and the loop is dispatch-bound.
            su = avy + up_pen
            i = su.argmax(1)
            sl = avy + low_pen
            il, ml = i.tolist(), sl.argmin(1).tolist()
            Gmax = [su.item(k, il[k]) for k in ks]
            g = [Gmax[k] - sl.item(k, ml[k]) for k in ks]
            if steps >= limit or any(g[k] <= thr[k] for k in ks):
                break
            Ki = rows.rows(prob, act[r, i], cols)
            bb = np.array(Gmax)[:, None] - sl
            np.maximum(bb, 0.0, out=bb)
            bb *= bb
            if unit_diag:
                quad = 1.0 - Ki  # half the curvature: same argmax
                np.maximum(quad, 0.5 * _TAU, out=quad)
            else:
                quad = aKd - 2.0 * Ki
                quad += aKd[r, i][:, None]
                np.maximum(quad, _TAU, out=quad)
            bb /= quad
            jl = bb.argmax(1).tolist()
            Kj = rows.rows(prob, act[r, jl], cols)
            ci = [0.0] * nb
            cj = [0.0] * nb
            for k in ks:
                ik, jk = il[k], jl[k]
                yi, yj = ay.item(k, ik), ay.item(k, jk)
                ai, aj = aa.item(k, ik), aa.item(k, jk)
                q = quad.item(k, jk)
                ni, nj = _pair_update(
                    yi,
                    yj,
                    ai,
                    aj,
                    -yi * avy.item(k, ik),
                    -yj * avy.item(k, jk),
                    2.0 * q if unit_diag else q,
                    C,
                )
                ci[k] = yi * (ni - ai)
                cj[k] = yj * (nj - aj)
                aa[k, ik] = ni
                aa[k, jk] = nj
                for t, yt, at in ((ik, yi, ni), (jk, yj, nj)):
                    up_pen[k, t] = 0.0 if (at < C if yt > 0 else at > 0) else -inf
                    low_pen[k, t] = 0.0 if (at > 0 if yt > 0 else at < C) else inf
            if nb == 1:
                Ki *= ci[0]
                Kj *= cj[0]
            else:
                Ki *= np.array(ci)[:, None]
                Kj *= np.array(cj)[:, None]
            avy -= Ki
            avy -= Kj
            steps += 1
        Gmax = np.array(Gmax)
        Gmin = Gmax - np.array(g)

        # Write the working state back, then handle each problem's event.
        n_iter[prob] += steps
        for k, b in enumerate(prob):
            c = act[k, : counts[k]] if cols is not None else slice(None)
            alpha[b, c] = aa[k, : counts[k]] if cols is not None else np.where(pad[k], 0, aa[k])
            vy[b, c] = avy[k, : counts[k]] if cols is not None else avy[k]
        for k, b in enumerate(prob):
            gap[b] = g[k]
            full = counts[k] == nvalid[b]
            if g[k] <= tol:
                if full:
                    done[b] = converged[b] = True
                else:  # optimal on the active set: check all variables
                    reconstruct(b)
            elif not unshrunk[b] and g[k] <= 10 * tol:
                unshrunk[b] = True  # libsvm: unshrink once when close
                reconstruct(b)
            elif n_iter[b] >= max_iter[b]:
                if not full:
                    reconstruct(b)
                done[b] = True
            elif shrinking and steps >= shrink_every:
                sel = active[b]
                yb, ab, vb = y[b, sel], alpha[b, sel], vy[b, sel]
                up, low = _in_up(yb, ab, C), _in_low(yb, ab, C)
                gm, gn = Gmax[k], Gmin[k]
                shrink = (up & ~low & (vb < gn)) | (low & ~up & (vb > gm))
                if shrink.any():
                    idx = np.flatnonzero(sel)
                    active[b, idx[shrink]] = False
    for b in range(B):  # final gap on the full set (after reconstruction)
        if nvalid[b]:
            up = _in_up(y[b], alpha[b], C) & valid[b]
            low = _in_low(y[b], alpha[b], C) & valid[b]
            hi = vy[b][up].max(initial=-np.inf)
            lo = vy[b][low].min(initial=np.inf)
            gap[b] = hi - lo
    return alpha, vy, n_iter, converged, gap


def _active_set(
    rows,
    b: int,
    y: np.ndarray,
    alpha: np.ndarray,
    vy: np.ndarray,
    C: float,
    tol: float,
    max_steps: int = 200,
) -> int:
    """Primal active-set finish of one problem, in place on ``alpha`` and ``vy``.

    SMO identifies which variables sit at the bounds long before it converges (on
    the benchmark problems the support-vector sets at gap 0.1 are final up to a few
    variables, yet 70 % of the iterations come after). Here the free variables move
    together: each step solves the equality-constrained Newton system on the free set
    ``F`` (Schur complement of the ``yᵀα = 0`` row, Cholesky of ``Q_FF``), takes the
    longest feasible step along it (a blocking variable joins its bound), and after a
    full step frees the bound variables whose multipliers have the wrong sign.
    Steps cost ``O(|F|³ + n |F|)`` and |F| is small (the free support vectors).
    Every step is a descent step; SMO polishes afterwards, so stopping early is safe.
    Returns the number of steps.
    """
    nv = int((y != 0).sum())  # padding is always at the end: slices, not gathers
    valid = slice(0, nv)
    yv = y[valid].copy()
    a = alpha[valid].copy()
    vyv = vy[valid].copy()
    F = np.flatnonzero((a > 0) & (a < C))
    steps = 0
    if len(F) == 0:
        return 0
    eye_scale = 1e-12
    prob = np.full(nv, b)
    while steps < max_steps:
        steps += 1
        Kall = rows.rows(prob[: len(F)], F, None)[:, valid]  # [|F|, nv]
        yF = yv[F]
        QFF = Kall[:, F] * yF[:, None] * yF[None, :]
        GF = -yF * vyv[F]
        M = torch.from_numpy(QFF)
        rhs = torch.from_numpy(np.stack([-GF, yF], 1))
        for ridge in (eye_scale, 1e-9, 1e-6):
            L, info = torch.linalg.cholesky_ex(M + ridge * torch.eye(len(F), dtype=M.dtype))
            if int(info) == 0:
                break
        else:
            break
        uv = torch.cholesky_solve(rhs, L).numpy()
        u, v = uv[:, 0], uv[:, 1]
        yv_ = float(yF @ v)
        lam = float(yF @ u) / yv_ if yv_ != 0 else 0.0
        pF = u - v * lam
        aF = a[F]
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(pF > 0, (C - aF) / pF, np.where(pF < 0, -aF / pF, np.inf))
        k = int(ratio.argmin()) if len(ratio) else 0
        t = min(1.0, float(ratio[k])) if len(ratio) else 1.0
        # Descent check (rounding on a near-singular Q_FF can spoil the direction).
        dq = float(pF @ (QFF @ pF))
        if t * float(GF @ pF) + 0.5 * t * t * dq > 0:
            break
        newF = aF + t * pF
        hit = ratio <= t if t < 1.0 else np.zeros(len(F), dtype=bool)
        newF[hit] = np.where(pF[hit] > 0, C, 0.0)  # blocking variables land exactly
        newF = np.clip(newF, 0.0, C)
        step = newF - aF
        a[F] = newF
        vyv -= _mm(yF * step, Kall)
        if t < 1.0:
            # Only the blocking variables leave F: a just-freed variable still at its
            # bound stays, or it would be dropped before it could move.
            F = F[~hit]
            if len(F) == 0:
                break
            continue
        # Full Newton step: multipliers of the bound variables, λ = common vy on F.
        lam_vy = float(np.mean(vyv[F]))
        mu = yv * (lam_vy - vyv)  # ≥ 0 needed at α = 0, ≤ 0 at α = C
        fixed = np.ones(len(a), dtype=bool)
        fixed[F] = False
        viol = np.where(fixed & (a <= 0), -mu, np.where(fixed & (a >= C), mu, -np.inf))
        cand = np.flatnonzero(viol > 0.25 * tol)
        if len(cand) == 0:
            break
        top = cand[np.argsort(-viol[cand])[:16]]
        F = np.union1d(F, top)
    alpha[valid] = a
    vy[valid] = vyv
    return steps


def _rho(y: np.ndarray, alpha: np.ndarray, vy: np.ndarray, C: float) -> np.ndarray:
    """libsvm's Solver::calculate_rho, with ``y ⊙ ∇ = −vy``."""
    B = y.shape[0]
    out = np.zeros(B)
    for b in range(B):
        v = y[b] != 0
        yb, ab, yG = y[b][v], alpha[b][v], -vy[b][v]
        if len(yb) == 0:
            continue
        upper, lower = ab >= C, ab <= 0
        free = ~upper & ~lower
        if free.any():
            out[b] = yG[free].mean()
            continue
        ub_set = (upper & (yb < 0)) | (lower & (yb > 0))
        lb_set = (upper & (yb > 0)) | (lower & (yb < 0))
        ub = yG[ub_set].min(initial=np.inf)
        lb = yG[lb_set].max(initial=-np.inf)
        if np.isfinite(ub) and np.isfinite(lb):
            out[b] = 0.5 * (ub + lb)
        else:
            out[b] = ub if np.isfinite(ub) else (lb if np.isfinite(lb) else 0.0)
    return out


# ----------------------------------------------------------------------------- IPM


# One feature map for the solver and the classifiers' decision functions.
poly_feature_map = polynomial_features


def _ipm(V: np.ndarray, y: np.ndarray, C: float, max_steps: int = 100):
    """Mehrotra predictor-corrector IPM on the dual with ``Q = V Vᵀ`` (batched).

    Returns ``alpha, z, w, steps``: the interior solution and the multipliers of
    ``α ≥ 0`` and ``α ≤ C`` (used to snap α to the bounds).
    """
    B, n, rank = V.shape
    valid = y != 0
    state = {
        "a": np.full((B, n), 0.5 * C),
        "z": np.ones((B, n)),
        "w": np.ones((B, n)),
        "bias": np.zeros(B),
    }
    steps = np.zeros(B, dtype=np.int64)
    active = np.ones(B, dtype=bool)
    ctx = {
        "V": V,
        "Vt": V.transpose(0, 2, 1),
        "y": y,
        "valid": valid,
        "e": valid.astype(float),
        "nv": np.maximum(valid.sum(1), 1),
        "C": C,
        "eye": np.eye(rank),
        "scale": 1.0 + np.abs(V).sum(2).max(1) ** 2,  # bound on |Q_ij|
    }
    for _ in range(max_steps):
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            new, converged = _ipm_step(ctx, **state)
        active &= ~converged
        # A problem that broke down numerically (a multiplier over/underflowing as α
        # nears a bound) keeps its last finite iterate and stops; the snap and the SMO
        # polish that follow take it to the optimum.
        finite = np.isfinite(new["bias"])
        for k in ("a", "z", "w"):
            finite &= np.isfinite(new[k]).all(1)
        active &= finite
        if not active.any():
            break
        for k, v in new.items():
            state[k][active] = v[active]
        steps += active
    return state["a"], state["z"], state["w"], steps


def _frac_to_boundary(x: np.ndarray, dx: np.ndarray) -> np.ndarray:
    return np.where(dx < 0, -x / dx, np.inf).min(1)


def _ipm_step(ctx: dict, a, z, w, bias) -> tuple[dict, np.ndarray]:
    """One predictor-corrector step; returns the new iterate and the converged mask."""
    V, Vt, y, valid, e, nv, C = (ctx[k] for k in ("V", "Vt", "y", "valid", "e", "nv", "C"))
    scale = ctx["scale"]
    s = C - a
    Qa = _bmv(V, _bmv(Vt, a))
    rd = (Qa - e + y * bias[:, None] - z + w) * valid
    rp = (y * a).sum(1)
    mu = ((a * z + s * w) * valid).sum(1) / (2 * nv)
    converged = (
        (mu <= 1e-13 * scale)
        & (np.abs(rd).max(1) <= 1e-10 * scale)
        & (np.abs(rp) <= 1e-12 * C * nv)
    )
    Dinv = 1.0 / (z / a + w / s)
    VD = V * Dinv[:, :, None]
    S = ctx["eye"] + _mm(Vt, VD)

    def minv(x):
        t = _solve(S, _bmv(VD.transpose(0, 2, 1), x))
        return Dinv * x - _bmv(VD, t)

    v = minv(y)
    yv = np.where(valid.any(1), (y * v).sum(1), 1.0)

    def direction(comp_a, comp_s):
        # comp_a, comp_s: targets minus current products for α·z and s·w
        u = minv(-rd + comp_a / a - comp_s / s)
        db = ((y * u).sum(1) + rp) / yv
        da = u - v * db[:, None]
        return da, db, (comp_a - z * da) / a, (comp_s + w * da) / s

    def max_step(da, dz, dw):
        return np.minimum.reduce(
            [
                _frac_to_boundary(a, da),
                _frac_to_boundary(s, -da),
                _frac_to_boundary(z, dz),
                _frac_to_boundary(w, dw),
            ]
        )

    da, db, dz, dw = direction(-a * z, -s * w)
    t = np.minimum(1.0, max_step(da, dz, dw))[:, None]
    mu_aff = (((a + t * da) * (z + t * dz) + (s - t * da) * (w + t * dw)) * valid).sum(1)
    mu_aff = mu_aff / (2 * nv)
    sigma = np.clip(mu_aff / np.maximum(mu, 1e-300), 0.0, 1.0) ** 3
    smu = (sigma * mu)[:, None]
    da, db, dz, dw = direction(smu - a * z - da * dz, smu - s * w + da * dw)
    t = np.minimum(1.0, 0.995 * max_step(da, dz, dw))
    new = {
        # Keep strictly interior despite rounding.
        "a": np.clip(a + t[:, None] * da, 1e-300, C * (1 - 1e-16)),
        "z": z + t[:, None] * dz,
        "w": w + t[:, None] * dw,
        "bias": bias + t * db,
    }
    return new, converged


def _snap(alpha, z, w, y, C):
    """Snap an interior solution to the bounds by complementarity, keep ``yᵀα = 0``."""
    valid = y != 0
    s = C - alpha
    lower = alpha < z
    upper = (s < w) & ~lower
    a = np.where(lower, 0.0, np.where(upper, C, alpha))
    a = np.where(valid, a, 0.0)
    free = valid & ~lower & ~upper
    for b in range(a.shape[0]):
        res = float((y[b] * a[b]).sum())
        fb = np.flatnonzero(free[b])
        if len(fb) and res != 0.0:
            a[b, fb] = np.clip(a[b, fb] - res * y[b, fb] / len(fb), 0.0, C)
    return a


# ----------------------------------------------------------------------------- entry point


def _poly_rank(d: int, degree: int) -> int:
    return math.comb(d + degree, degree)


def solve_dual(
    X: Tensor,
    y: Tensor,
    *,
    C: float,
    kernel: str = "rbf",
    gamma: float = 1.0,
    degree: int = 3,
    coef0: float = 1.0,
    tol: float = 1e-3,
    max_iter: int | None = None,
    method: str = "auto",
    memory_budget: int = DEFAULT_MEMORY_BUDGET,
    shrinking: bool = True,
    finish: bool = True,
) -> DualSolution:
    """Solve a batch of C-SVM duals.

    Parameters
    ----------
    X : Tensor of shape (B, n, d)
        Training points, padded to a common ``n``.
    y : Tensor of shape (B, n)
        Labels in ``{−1, +1}``; 0 marks padding.
    C : float
        Box constraint, ``> 0``.
    kernel, gamma, degree, coef0
        Kernel (see :mod:`torchdrcpi.svm.kernels`).
    tol : float
        Stop when the maximal violating pair gap is ``≤ tol`` (libsvm's ``eps``).
    max_iter : int, optional
        SMO iteration limit per problem (default ``max(10⁷, 100 n)`` as libsvm);
        reaching it warns with :class:`ConvergenceWarning`.
    method : {"auto", "smo", "ipm"}
    memory_budget : int
        Bytes allowed for the precomputed float64 kernel matrix; beyond it, rows are
        computed on demand.
    shrinking : bool
        libsvm's shrinking heuristic for SMO.
    finish : bool
        For ``"smo"``: stop SMO at gap ``0.1``, run the active-set finish
        (:func:`_active_set`), then SMO again to ``tol``.

    Returns
    -------
    DualSolution
    """
    if X.ndim != 3 or y.shape != X.shape[:2]:
        raise ValueError(
            f"expected X [B, n, d] and y [B, n], got {tuple(X.shape)}, {tuple(y.shape)}"
        )
    if kernel not in KERNELS:
        raise ValueError(f"unknown kernel {kernel!r}; expected one of {KERNELS}")
    if not (isinstance(C, int | float) and math.isfinite(C) and C > 0):
        raise ValueError(f"C must be a finite number > 0, got {C!r}")
    if not (isinstance(tol, int | float) and tol > 0):
        raise ValueError(f"tol must be > 0, got {tol!r}")
    if kernel == "poly" and (isinstance(degree, bool) or int(degree) != degree or degree < 1):
        raise ValueError(f"degree must be an integer >= 1, got {degree!r}")
    X = X.to(torch.float64)
    B, n, d = X.shape
    yn = y.detach().to(torch.float64).cpu().numpy()
    if not np.isin(yn, (-1.0, 0.0, 1.0)).all():
        raise ValueError("y must hold -1 or +1 (0 for padding)")
    if max_iter is None:
        max_iter = max(10_000_000, 100 * n)
    kw = dict(name=kernel, gamma=gamma, degree=degree, coef0=coef0)
    if method == "auto":
        usable = kernel == "poly" and int(degree) == degree and degree >= 1
        usable = usable and gamma > 0 and coef0 >= 0
        usable = usable and _poly_rank(d, int(degree)) <= min(n, _MAX_IPM_RANK)
        method = "ipm" if usable else "smo"
    if method not in ("smo", "ipm"):
        raise ValueError(f"unknown method {method!r}")
    if method == "ipm" and (kernel != "poly" or gamma <= 0 or coef0 < 0 or degree < 1):
        raise ValueError("method='ipm' needs a polynomial kernel with gamma > 0, coef0 >= 0")

    with torch.no_grad():
        steps = np.zeros(B, dtype=np.int64)
        alpha0 = lowrank = None
        if method == "ipm":
            F = poly_feature_map(X, gamma, coef0, int(degree)).cpu().numpy()
            F *= (yn != 0)[:, :, None]
            a, z, w, steps = _ipm(F * yn[:, :, None], yn, C)
            alpha0 = _snap(a, z, w, yn, C)
            # The snap must leave a feasible point (0 ≤ α ≤ C, yᵀα = 0) for the SMO polish,
            # which keeps yᵀα as it is; where it does not (e.g. tiny C, an interior point
            # stopped far from the bounds), SMO starts from the feasible α = 0 instead.
            feasible = np.abs((yn * alpha0).sum(1)) <= 1e-10 * C * np.maximum(n, 1)
            feasible &= np.isfinite(alpha0).all(1)
            alpha0[~feasible] = 0.0
            lowrank = F
        if B * n * n * 8 <= memory_budget:
            rows = _DenseRows(X, kw, lowrank)
        else:
            rows = _OnDemandRows(X, kw, memory_budget // max(8 * n, 1))
        if kernel == "rbf":
            Kd = np.ones((B, n))
        else:
            Kd = ((gamma * (X * X).sum(-1) + coef0) ** degree).cpu().numpy()

    n_iter = np.zeros(B, dtype=np.int64)
    if method == "smo" and finish and tol < _FINISH_GAP:
        # SMO until the bound sets settle, then the active-set finish (see _active_set).
        alpha0, vy0, n_iter, conv1, _ = _smo(
            rows, Kd, yn, C, _FINISH_GAP, max_iter, shrinking=shrinking
        )
        for b in np.flatnonzero(conv1):
            steps[b] += _active_set(rows, b, yn[b], alpha0[b], vy0[b], C, tol)
    # max_iter bounds the SMO iterations of both phases together.
    alpha, vy, n_iter2, converged, gap = _smo(
        rows,
        Kd,
        yn,
        C,
        tol,
        np.maximum(max_iter - n_iter, 0),  # each problem's own remaining budget
        alpha=alpha0,
        shrinking=shrinking,
    )
    n_iter = n_iter + n_iter2
    if not converged.all():
        warnings.warn(
            f"SMO reached max_iter={max_iter} before the gap fell to tol={tol} "
            f"(problems {np.flatnonzero(~converged).tolist()}, gaps {gap[~converged]})",
            ConvergenceWarning,
            stacklevel=2,
        )
    valid = yn != 0
    G = -yn * vy
    objective = 0.5 * (alpha * (G - 1.0) * valid).sum(1)
    return DualSolution(
        alpha=alpha,
        rho=_rho(yn, alpha, vy, C),
        objective=objective,
        gap=gap,
        n_iter=n_iter + steps,
        converged=converged,
        method=method,
    )
