"""The library's policies in NumPy: raw states ``[n, d]`` (a NumPy array) → actions ``[n]``.

One observation at a time (a gymnasium agent's step), torch's per-call cost (dispatch,
the tensor from the observation, the batched product's set-up: hundreds of microseconds)
dwarfs the arithmetic of a few hundred support vectors. These actors compute the same
decision values in NumPy from constants taken once from the policy's own batched actor
(:class:`~torchdrcpi.policies.batch.KernelActor`: the folded scaling, the stacked RBF
exponent, the coefficient matrix or the polynomial primal weights), in the classifier's
dtype, and take the first largest value as the torch path does. Decisions equal the torch
path's wherever the top two decision values differ by more than rounding.

Each actor has two entry points: ``actor(states [n, d])`` for a batch and
``actor.one(state [d])`` for one state, written with one-dimensional operations (a
``[1, d]`` batch costs twice as much in NumPy's per-call overhead). Every input check is
the caller's (once, when the actor is built); the calls do none.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["NumpyActor", "grid_actor", "kernel_actor"]


def _array(t: Any, dtype: np.dtype | None = None) -> np.ndarray:
    out = np.ascontiguousarray(t.detach().cpu().numpy())
    return out if dtype is None else out.astype(dtype)


def _np_dtype(dtype: Any) -> np.dtype:
    return np.dtype(str(dtype).removeprefix("torch."))


class NumpyActor:
    """A policy in NumPy: ``actor(states [n, d]) -> actions [n]`` and ``actor.one(state)``.

    Parameters
    ----------
    domain_dtype, dtype : numpy.dtype
        The domain's dtype (the torch path's states) and the one the policy computes in.
    """

    def __init__(self, domain_dtype: np.dtype, dtype: np.dtype) -> None:
        self.dtype = dtype
        # states as the torch path sees them: the domain's dtype, then the policy's
        self._cast = (domain_dtype, dtype) if domain_dtype != dtype or dtype != np.float64 else None

    def cast(self, states: np.ndarray) -> np.ndarray:
        """``states`` in the dtype the policy computes in."""
        if self._cast is None:
            return states
        return states.astype(self._cast[0]).astype(self._cast[1])

    def values(self, states: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        """Decision values ``[n, n_actions]`` of raw ``states [n, d]``."""
        raise NotImplementedError

    def value(self, state: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        """Decision values ``[n_actions]`` of one raw state ``[d]``."""
        raise NotImplementedError

    def __call__(self, states: np.ndarray) -> np.ndarray:
        """Action indices ``[n]`` (int64) of raw ``states [n, d]``: the first largest value."""
        return self.values(states).argmax(1)

    def one(self, state: np.ndarray) -> int:
        """The action index of one raw state ``[d]``."""
        return int(self.value(state).argmax())


class _Constant(NumpyActor):
    """No support vectors: the intercepts decide."""

    def __init__(self, domain_dtype: np.dtype, dtype: np.dtype, intercept: np.ndarray) -> None:
        super().__init__(domain_dtype, dtype)
        self.intercept = intercept

    def values(self, states: np.ndarray) -> np.ndarray:
        return np.broadcast_to(self.intercept, (states.shape[0], self.intercept.shape[0]))

    def value(self, state: np.ndarray) -> np.ndarray:
        return self.intercept


class _RBF(NumpyActor):
    """``exp([z, ‖z‖², 1] · exponent) @ W + b`` with ``z = a s + b``, as StackedExpansion."""

    def __init__(self, domain_dtype, dtype, a, b, exponent, W, intercept) -> None:
        super().__init__(domain_dtype, dtype)
        d = a.shape[0]
        self.a, self.b, self.W, self.intercept = a, b, W, intercept
        self.exponent = exponent  # [d + 2, S]
        self.linear = np.ascontiguousarray(exponent[:d])  # [d, S]: 2γ sv
        self.square = float(exponent[d, 0]) if exponent.shape[1] else 0.0  # −γ, every column
        self.constant = np.ascontiguousarray(exponent[d + 1])  # [S]: −γ‖sv‖²

    def values(self, states: np.ndarray) -> np.ndarray:
        z = self.cast(states) * self.a + self.b
        n = z.shape[0]
        G = np.concatenate((z, (z * z).sum(1, keepdims=True), np.ones((n, 1), self.dtype)), 1)
        G = G @ self.exponent
        np.exp(G, out=G)
        return G @ self.W + self.intercept

    def value(self, state: np.ndarray) -> np.ndarray:
        z = self.cast(state) * self.a + self.b
        g = z @ self.linear
        # ‖z‖² of a handful of numbers: Python's arithmetic beats a BLAS call's set-up
        g += self.constant + self.square * sum(x * x for x in z.tolist())
        np.exp(g, out=g)
        f = g @ self.W
        f += self.intercept
        return f


class _Poly(NumpyActor):
    """``((z · sv) γ + coef0)^degree @ W + b``, as StackedExpansion."""

    def __init__(self, domain_dtype, dtype, a, b, sv_t, W, intercept, spec) -> None:
        super().__init__(domain_dtype, dtype)
        self.a, self.b, self.sv_t, self.W, self.intercept = a, b, sv_t, W, intercept
        self.gamma, self.coef0, self.degree = spec

    def values(self, states: np.ndarray) -> np.ndarray:
        G = (self.cast(states) * self.a + self.b) @ self.sv_t
        G *= self.gamma
        G += self.coef0
        return G**self.degree @ self.W + self.intercept

    def value(self, state: np.ndarray) -> np.ndarray:
        return self.values(state[None])[0]


class _Features(NumpyActor):
    """``φ(z) @ primal + b``: :func:`~torchdrcpi.svm.kernels.polynomial_features` in NumPy."""

    def __init__(self, domain_dtype, dtype, a, b, primal, intercept, spec) -> None:
        from torchdrcpi.svm.kernels import _monomials

        super().__init__(domain_dtype, dtype)
        gamma, coef0, degree = spec
        self.a, self.b, self.primal, self.intercept = a, b, primal, intercept
        self.index, weights = _monomials(a.shape[0], degree)
        self.weights = weights.astype(dtype)
        self.root_gamma, self.root_coef0 = math.sqrt(gamma), math.sqrt(coef0)

    def values(self, states: np.ndarray) -> np.ndarray:
        z = self.cast(states) * self.a + self.b
        ones = np.full((z.shape[0], 1), self.root_coef0, dtype=self.dtype)
        Z = np.concatenate((ones, self.root_gamma * z), 1)
        return (self.weights * Z[:, self.index].prod(-1)) @ self.primal + self.intercept

    def value(self, state: np.ndarray) -> np.ndarray:
        return self.values(state[None])[0]


def kernel_actor(policy: Any) -> NumpyActor:
    """The NumPy actor of an :class:`~torchdrcpi.policies.SVMPolicy`, from the constants
    of its torch actor (:class:`~torchdrcpi.policies.batch.KernelActor`).

    Parameters
    ----------
    policy : SVMPolicy

    Returns
    -------
    NumpyActor
    """
    from torchdrcpi.policies.batch import KernelActor

    torch_actor = KernelActor([policy])
    ex = torch_actor.expansion
    dtype, domain_dtype = _np_dtype(torch_actor.dtype), _np_dtype(policy.domain.dtype)
    a, b = _array(torch_actor.a), _array(torch_actor.b)
    intercept = _array(ex.intercept[0, 0])  # [A]
    spec = (ex.gamma, ex.coef0, ex.degree)
    if ex.n_sv == 0:
        return _Constant(domain_dtype, dtype, intercept)
    if ex.primal is not None:
        return _Features(domain_dtype, dtype, a, b, _array(ex.primal[0]), intercept, spec)
    W = _array(ex.W[0])  # [S, A]
    if ex.spec.name == "rbf":
        return _RBF(domain_dtype, dtype, a, b, _array(ex.exponent[0]), W, intercept)
    return _Poly(domain_dtype, dtype, a, b, _array(ex.sv_t[0]), W, intercept, spec)


class _Grid(NumpyActor):
    """:class:`~torchdrcpi.policies.RandomGridPolicy`'s scaling, cell and table look-up,
    operation for operation (elementwise: the same numbers as its torch path)."""

    def __init__(self, policy: Any) -> None:
        domain = policy.domain
        dtype = _np_dtype(domain.dtype)
        super().__init__(dtype, dtype)
        self.low, high = _array(domain.state_low), _array(domain.state_high)
        self.span = high - self.low
        self.resolution = int(policy.resolution)
        self.half = 0.5 * self.resolution
        self.table, self.strides = _array(policy.table), _array(policy._strides)

    def __call__(self, states: np.ndarray) -> np.ndarray:
        z = 2.0 * (states.astype(self.dtype, copy=False) - self.low) / self.span - 1.0
        cells = ((z + 1.0) * self.half).astype(np.int64)  # truncation, as Tensor.long()
        np.clip(cells, 0, self.resolution - 1, out=cells)
        return self.table[(cells * self.strides).sum(-1)]

    def one(self, state: np.ndarray) -> int:
        return int(self(state))


def grid_actor(policy: Any) -> NumpyActor:
    """The NumPy actor of a :class:`~torchdrcpi.policies.RandomGridPolicy`.

    Parameters
    ----------
    policy : RandomGridPolicy

    Returns
    -------
    NumpyActor
    """
    return _Grid(policy)
