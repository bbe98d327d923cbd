"""SMO for the NumPy backend: pair selection (WSS2), the pair update, shrinking, libsvm's bias.

All problems of a batch share one Python loop; each iteration selects one pair per
problem with a handful of vectorised NumPy calls. At these sizes (n ≈ 10²–10³) an
iteration is dominated by per-call dispatch, ~1 µs in NumPy against ~10 µs in eager
torch, which is why the CPU default stays here (see ``docs/svm_solver.md``).

``vy = −y ⊙ ∇`` is kept instead of the gradient ∇ = Qα − 1: the selection works on it
directly and its update ``vy −= y_i Δα_i K_i + y_j Δα_j K_j`` needs no signs.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

TAU = 1e-12  # libsvm's floor for the curvature of a pair
SHRINK_EVERY = 200  # iterations between shrinking passes (libsvm: min(n, 1000))


def in_up(y: np.ndarray, a: np.ndarray, C: float) -> np.ndarray:
    """libsvm's I_up: variables that may move up along ``y``."""
    return ((y > 0) & (a < C)) | ((y < 0) & (a > 0))


def in_low(y: np.ndarray, a: np.ndarray, C: float) -> np.ndarray:
    """libsvm's I_low: variables that may move down along ``y``."""
    return ((y > 0) & (a > 0)) | ((y < 0) & (a < C))


def pair_update(yi, yj, ai, aj, Gi, Gj, quad, C):
    """libsvm's analytic update of one pair (Solver::Solve), on Python floats."""
    if quad <= 0.0:
        quad = TAU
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


@dataclass
class _Block:
    """Working copies of the active variables of the unfinished problems."""

    prob: np.ndarray  # [nb] problem indices
    act: np.ndarray  # [nb, m] active variable indices
    cols: np.ndarray | None  # column gather for rows (None: whole rows)
    pad: np.ndarray  # [nb, m] padding of the working arrays
    counts: np.ndarray  # [nb] active sizes
    ay: np.ndarray
    aa: np.ndarray
    avy: np.ndarray
    aKd: np.ndarray


def _gather(prob, active, valid, y, alpha, vy, Kd) -> _Block:
    n = y.shape[1]
    nb = len(prob)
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
    return _Block(
        prob=prob,
        act=act,
        cols=cols,
        pad=pad,
        counts=counts,
        ay=np.where(pad, 0.0, y[pidx, act]),
        aa=np.where(pad, 0.0, alpha[pidx, act]),
        avy=vy[pidx, act],
        aKd=Kd[pidx, act],
    )


def _select_j(blk: _Block, Ki, i, Gmax, sl, unit_diag: bool):
    """WSS2: the j maximising ``(G_max − vy_j)² / quad_ij`` over I_low; also ``quad``."""
    r = np.arange(len(blk.prob))
    bb = np.array(Gmax)[:, None] - sl
    np.maximum(bb, 0.0, out=bb)
    bb *= bb
    if unit_diag:
        quad = 1.0 - Ki  # half the curvature: same argmax
        np.maximum(quad, 0.5 * TAU, out=quad)
    else:
        quad = blk.aKd - 2.0 * Ki
        quad += blk.aKd[r, i][:, None]
        np.maximum(quad, TAU, out=quad)
    bb /= quad
    return bb.argmax(1).tolist(), quad


def _update_pairs(blk: _Block, il, jl, quad, up_pen, low_pen, C, unit_diag):
    """Update each problem's pair in place; returns the gradient coefficients ``y Δα``."""
    ay, aa, avy = blk.ay, blk.aa, blk.avy
    nb = len(blk.prob)
    inf = np.inf
    ci = [0.0] * nb
    cj = [0.0] * nb
    for k in range(nb):
        ik, jk = il[k], jl[k]
        yi, yj = ay.item(k, ik), ay.item(k, jk)
        ai, aj = aa.item(k, ik), aa.item(k, jk)
        q = quad.item(k, jk)
        gi, gj = -yi * avy.item(k, ik), -yj * avy.item(k, jk)
        ni, nj = pair_update(yi, yj, ai, aj, gi, gj, 2.0 * q if unit_diag else q, C)
        ci[k] = yi * (ni - ai)
        cj[k] = yj * (nj - aj)
        aa[k, ik] = ni
        aa[k, jk] = nj
        for t, yt, at in ((ik, yi, ni), (jk, yj, nj)):
            up_pen[k, t] = 0.0 if (at < C if yt > 0 else at > 0) else -inf
            low_pen[k, t] = 0.0 if (at > 0 if yt > 0 else at < C) else inf
    return ci, cj


def _run_block(blk: _Block, rows, C: float, thr: list, limit: int):
    """SMO iterations on the block until ``limit`` or some problem's gap ``≤ thr``.

    Working-set membership is kept as additive penalties (0 / ∓inf) updated at the two
    changed indices, so selection is ``argmax(vy + pen)`` without boolean masking.
    Scalars travel as Python floats (``.item``): a NumPy fancy-index gather costs
    ~3 µs, an ``.item`` ~0.1 µs, and the loop is dispatch-bound.
    Returns ``steps, Gmax, gaps`` (per problem of the block).
    """
    ay, aa, avy = blk.ay, blk.aa, blk.avy
    r = np.arange(len(blk.prob))
    ks = range(len(blk.prob))
    up_pen = np.where(in_up(ay, aa, C), 0.0, -np.inf)
    low_pen = np.where(in_low(ay, aa, C), 0.0, np.inf)
    unit_diag = bool((blk.aKd[~blk.pad] == 1.0).all())  # RBF: quad = 2 (1 − K_it)
    steps = 0
    while True:
        su = avy + up_pen
        i = su.argmax(1)
        sl = avy + low_pen
        il, ml = i.tolist(), sl.argmin(1).tolist()
        Gmax = [su.item(k, il[k]) for k in ks]
        g = [Gmax[k] - sl.item(k, ml[k]) for k in ks]
        if steps >= limit or any(g[k] <= thr[k] for k in ks):
            return steps, np.array(Gmax), np.array(g)
        Ki = rows.rows(blk.prob, blk.act[r, i], blk.cols)
        jl, quad = _select_j(blk, Ki, i, Gmax, sl, unit_diag)
        Kj = rows.rows(blk.prob, blk.act[r, jl], blk.cols)
        ci, cj = _update_pairs(blk, il, jl, quad, up_pen, low_pen, C, unit_diag)
        if len(ci) == 1:
            Ki *= ci[0]
            Kj *= cj[0]
        else:
            Ki *= np.array(ci)[:, None]
            Kj *= np.array(cj)[:, None]
        avy -= Ki
        avy -= Kj
        steps += 1


def _be_shrunk(yb, ab, vb, C, gmax, gmin) -> np.ndarray:
    """libsvm's be_shrunk: bound variables that cannot enter a violating pair."""
    up, low = in_up(yb, ab, C), in_low(yb, ab, C)
    return (up & ~low & (vb < gmin)) | (low & ~up & (vb > gmax))


def smo(
    rows,
    Kd: np.ndarray,
    y: np.ndarray,
    C: float,
    tol: float,
    max_iter: int | np.ndarray,
    alpha: np.ndarray | None = None,
    shrinking: bool = True,
    shrink_every: int = SHRINK_EVERY,
    fail: Callable[[str], Exception] | None = None,
):
    """Batched SMO (WSS2 + shrinking). Returns ``alpha, vy, n_iter, converged, gap``.

    Shrinking follows libsvm (``be_shrunk``, unshrink once at ``10 tol``, full check at
    the end) but runs every ``shrink_every`` iterations rather than ``min(n, 1000)``:
    dispatch cost per call grows with the active size, so shrinking early pays.
    ``fail(what)`` builds the error raised when a gap is not finite (kernel overflow).
    """
    B = y.shape[0]
    max_iter = np.broadcast_to(np.asarray(max_iter, dtype=np.int64), (B,))  # per problem
    valid = y != 0
    nvalid = valid.sum(1)
    alpha, vy = _start(rows, y, valid, alpha)
    active = valid.copy()
    n_iter = np.zeros(B, dtype=np.int64)
    done = nvalid == 0
    converged = done.copy()
    unshrunk = np.zeros(B, dtype=bool) | (not shrinking)
    gap = np.full(B, -np.inf)

    def reconstruct(b):
        vy[b] = np.where(valid[b], y[b] - rows.matvec(b, y[b] * alpha[b]), 0.0)
        active[b] = valid[b]

    while not done.all():
        prob = np.flatnonzero(~done)
        blk = _gather(prob, active, valid, y, alpha, vy, Kd)
        thr = np.where(unshrunk[prob], tol, 10 * tol).tolist()
        limit = min(shrink_every, int((max_iter[prob] - n_iter[prob]).min()))
        steps, Gmax, g = _run_block(blk, rows, C, thr, limit)
        # Write the working state back, then handle each problem's event.
        n_iter[prob] += steps
        _write_back(blk, prob, alpha, vy)
        for k, b in enumerate(prob):
            if not (g[k] < math.inf) and fail is not None:  # NaN or +inf: overflow
                raise fail(f"the SMO gap of problem {b} is {g[k]}")
            gap[b] = g[k]
            full = blk.counts[k] == nvalid[b]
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
                shrink = _be_shrunk(yb, ab, vb, C, Gmax[k], Gmax[k] - g[k])
                if shrink.any():
                    active[b, np.flatnonzero(sel)[shrink]] = False
    _final_gaps(y, alpha, vy, valid, C, gap)
    return alpha, vy, n_iter, converged, gap


def _start(rows, y: np.ndarray, valid: np.ndarray, alpha: np.ndarray | None):
    """The starting ``alpha, vy``: zero (``∇ = −1``) or the given α with its gradient."""
    B, n = y.shape
    if alpha is None:
        return np.zeros((B, n)), y.copy()  # ∇ = −1 at α = 0
    alpha = np.where(valid, alpha, 0.0)
    vy = np.zeros((B, n))
    for b in range(B):
        vy[b] = np.where(valid[b], y[b] - rows.matvec(b, y[b] * alpha[b]), 0.0)
    return alpha, vy


def _write_back(blk, prob: np.ndarray, alpha: np.ndarray, vy: np.ndarray) -> None:
    """Copy a block's working α and ``vy`` back into the full ``[B, n]`` arrays."""
    for k, b in enumerate(prob):
        if blk.cols is not None:
            c = blk.act[k, : blk.counts[k]]
            alpha[b, c] = blk.aa[k, : blk.counts[k]]
            vy[b, c] = blk.avy[k, : blk.counts[k]]
        else:
            alpha[b] = np.where(blk.pad[k], 0, blk.aa[k])
            vy[b] = blk.avy[k]


def _final_gaps(y, alpha, vy, valid, C: float, gap: np.ndarray) -> None:
    """Set ``gap`` to each problem's gap on the full set (after reconstruction)."""
    for b in range(y.shape[0]):
        if valid[b].any():
            hi = vy[b][in_up(y[b], alpha[b], C) & valid[b]].max(initial=-np.inf)
            lo = vy[b][in_low(y[b], alpha[b], C) & valid[b]].min(initial=np.inf)
            gap[b] = hi - lo


def rho(y: np.ndarray, alpha: np.ndarray, vy: np.ndarray, C: float) -> np.ndarray:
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
