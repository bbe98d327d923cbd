"""NumPy backend: the POLY feature-map interior-point method, its snap, and the finish.

Named tolerances (shared with the torch backend in :mod:`._torch`):
"""

from __future__ import annotations

import numpy as np
import torch

from torchdrcpi.svm._rows import bmv, mm, spd_solve

IPM_MAX_STEPS = 100
IPM_MU_TOL = 1e-13  # complementarity, relative to the bound on |Q_ij|
IPM_DUAL_TOL = 1e-10  # dual residual, relative to the same bound
IPM_PRIMAL_TOL = 1e-12  # |yᵀα|, relative to C n
IPM_STEP_BACK = 0.995  # fraction to the boundary
SNAP_FEASIBLE = 1e-10  # |yᵀα| ≤ this · C n after the snap, else SMO restarts from α = 0
FINISH_GAP = 0.1  # SMO gap at which the active-set finish takes over
FINISH_MAX_STEPS = 200
FINISH_RIDGES = (1e-12, 1e-9, 1e-6)  # Cholesky ridges tried on a near-singular Q_FF
FINISH_FREE_TOL = 0.25  # free a bound variable whose multiplier is wrong by > this · tol
FINISH_FREE_MAX = 16  # at most this many freed per full step


def ipm(V: np.ndarray, y: np.ndarray, C: float, max_steps: int = IPM_MAX_STEPS):
    """Mehrotra predictor-corrector IPM on the dual with ``Q = V Vᵀ`` (batched).

    Newton systems cost ``O(n r²)`` via Sherman–Morrison–Woodbury.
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
    Qa = bmv(V, bmv(Vt, a))
    rd = (Qa - e + y * bias[:, None] - z + w) * valid
    rp = (y * a).sum(1)
    mu = ((a * z + s * w) * valid).sum(1) / (2 * nv)
    converged = (
        (mu <= IPM_MU_TOL * scale)
        & (np.abs(rd).max(1) <= IPM_DUAL_TOL * scale)
        & (np.abs(rp) <= IPM_PRIMAL_TOL * C * nv)
    )
    Dinv = 1.0 / (z / a + w / s)
    VD = V * Dinv[:, :, None]
    S = ctx["eye"] + mm(Vt, VD)

    def minv(x):
        t = spd_solve(S, bmv(VD.transpose(0, 2, 1), x))
        return Dinv * x - bmv(VD, t)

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
    t = np.minimum(1.0, IPM_STEP_BACK * max_step(da, dz, dw))
    new = {
        # Keep strictly interior despite rounding.
        "a": np.clip(a + t[:, None] * da, 1e-300, C * (1 - 1e-16)),
        "z": z + t[:, None] * dz,
        "w": w + t[:, None] * dw,
        "bias": bias + t * db,
    }
    return new, converged


def snap(alpha, z, w, y, C):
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


def snap_feasible(alpha0: np.ndarray, y: np.ndarray, C: float) -> np.ndarray:
    """Mask of problems whose snapped point is feasible (``0 ≤ α ≤ C``, ``yᵀα ≈ 0``).

    The SMO polish keeps ``yᵀα`` as it is; where the snap is not feasible (e.g. tiny C,
    an interior point stopped far from the bounds) SMO must start from α = 0 instead.
    """
    n = y.shape[1]
    feasible = np.abs((y * alpha0).sum(1)) <= SNAP_FEASIBLE * C * np.maximum(n, 1)
    return feasible & np.isfinite(alpha0).all(1)


def _newton_direction(QFF, GF, yF):
    """Equality-constrained Newton direction on the free set, or None when singular."""
    M = torch.from_numpy(QFF)
    rhs = torch.from_numpy(np.stack([-GF, yF], 1))
    for ridge in FINISH_RIDGES:
        L, info = torch.linalg.cholesky_ex(M + ridge * torch.eye(len(GF), dtype=M.dtype))
        if int(info) == 0:
            break
    else:
        return None
    uv = torch.cholesky_solve(rhs, L).numpy()
    u, v = uv[:, 0], uv[:, 1]
    yv_ = float(yF @ v)
    lam = float(yF @ u) / yv_ if yv_ != 0 else 0.0
    return u - v * lam


def _violators(a, F, yv, vyv, C, tol) -> np.ndarray:
    """Bound variables whose multipliers have the wrong sign (the worst first)."""
    lam_vy = float(np.mean(vyv[F]))  # λ = common vy on F after a full step
    mu = yv * (lam_vy - vyv)  # ≥ 0 needed at α = 0, ≤ 0 at α = C
    fixed = np.ones(len(a), dtype=bool)
    fixed[F] = False
    viol = np.where(fixed & (a <= 0), -mu, np.where(fixed & (a >= C), mu, -np.inf))
    cand = np.flatnonzero(viol > FINISH_FREE_TOL * tol)
    return cand[np.argsort(-viol[cand])[:FINISH_FREE_MAX]]


def active_set(
    rows,
    b: int,
    y: np.ndarray,
    alpha: np.ndarray,
    vy: np.ndarray,
    C: float,
    tol: float,
    max_steps: int = FINISH_MAX_STEPS,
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
    Padding (``y = 0``) may sit anywhere: the valid variables are gathered by mask.
    Returns the number of steps.
    """
    valid = np.flatnonzero(y != 0)
    yv = y[valid]
    a = alpha[valid]
    vyv = vy[valid]
    F = np.flatnonzero((a > 0) & (a < C))
    steps = 0
    if len(F) == 0:
        return 0
    prob = np.full(len(valid), b)
    while steps < max_steps:
        steps += 1
        Kall = rows.rows(prob[: len(F)], valid[F], None)[:, valid]  # [|F|, nv]
        yF = yv[F]
        QFF = Kall[:, F] * yF[:, None] * yF[None, :]
        GF = -yF * vyv[F]
        pF = _newton_direction(QFF, GF, yF)
        if pF is None:
            break
        aF = a[F]
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(pF > 0, (C - aF) / pF, np.where(pF < 0, -aF / pF, np.inf))
        t = min(1.0, float(ratio.min()))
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
        vyv -= mm(yF * step, Kall)
        if t < 1.0:
            # Only the blocking variables leave F: a just-freed variable still at its
            # bound stays, or it would be dropped before it could move.
            F = F[~hit]
            if len(F) == 0:
                break
            continue
        top = _violators(a, F, yv, vyv, C, tol)
        if len(top) == 0:
            break
        F = np.union1d(F, top)
    alpha[valid] = a
    vy[valid] = vyv
    return steps
