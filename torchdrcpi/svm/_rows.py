"""Kernel access for the NumPy backend: Gram matrix and row caches, small dense algebra.

Dense linear algebra goes through torch on zero-copy views: it obeys
``torch.set_num_threads``, whereas NumPy's OpenBLAS spins its own threads, which made
an 800×800 matvec 50× slower on a loaded 2-core machine.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from torchdrcpi.svm.kernels import KernelSpec, gram_numpy


def mm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ b`` through torch (see the module note)."""
    return torch.matmul(
        torch.from_numpy(np.ascontiguousarray(a)), torch.from_numpy(np.ascontiguousarray(b))
    ).numpy()


def bmv(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Batched matrix-vector product ``[B, n, r] × [B, r] → [B, n]``."""
    return mm(A, x[..., None])[..., 0]


def spd_solve(S: np.ndarray, x: np.ndarray) -> np.ndarray:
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


class DenseRows:
    """Kernel rows from a ``[B, n, n]`` Gram matrix, computed on first use.

    ``lowrank`` (``[B, n, r]`` features with ``K = Φ Φᵀ``) serves matrix-vector
    products without forming ``K``: after the IPM, SMO often needs no row at all.
    ``check`` is called once on the Gram matrix (the overflow test).
    """

    def __init__(self, X: Tensor, spec: KernelSpec, lowrank=None, check=None):
        self.X, self.spec, self.lowrank, self.check = X, spec, lowrank, check
        self.K: np.ndarray | None = None

    def gram(self) -> np.ndarray:
        if self.K is None:
            if self.X.device.type == "cpu":
                self.K = gram_numpy(self.X.numpy(), self.spec)
            else:
                self.K = self.spec.matrix(self.X, self.X).cpu().numpy()
            if self.check is not None:
                self.check(self.K)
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
            return mm(F, mm(F.T, v))
        return mm(self.gram()[b], v)


class OnDemandRows:
    """Kernel rows computed on demand (in torch, on the data's device), LRU-cached."""

    def __init__(self, X: Tensor, spec: KernelSpec, cache_rows: int, check=None):
        self.X, self.spec, self.check = X, spec, check
        self.cache: dict[tuple[int, int], np.ndarray] = {}
        self.cache_rows = max(cache_rows, 16)

    def _row(self, b: int, i: int) -> np.ndarray:
        key = (b, i)
        row = self.cache.pop(key, None)
        if row is None:
            Xb = self.X[b]
            row = self.spec.matrix(Xb[i : i + 1], Xb)[0].cpu().numpy()
            if self.check is not None:
                self.check(row)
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
            out[s : s + step] = self.spec.matrix(Xb[s : s + step], Xb[nz]) @ vt[nz]
        res = out.cpu().numpy()
        if self.check is not None:
            self.check(res)
        return res
