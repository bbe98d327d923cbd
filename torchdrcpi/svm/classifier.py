"""Binary and one-vs-rest kernel C-SVM classifiers, scikit-learn style.

Decision functions are torch expressions of their input, so ``∇ₓ f`` comes from
autograd. Support vectors, dual coefficients and intercepts are plain tensors.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor

from torchdrcpi import _validate as v
from torchdrcpi._profile import labelled
from torchdrcpi._validate import FLOAT_DTYPES
from torchdrcpi.svm.kernels import KERNELS, KernelSpec
from torchdrcpi.svm.solver import BACKENDS, DEFAULT_MEMORY_BUDGET, solve_dual

__all__ = ["KernelSVC", "OneVsRestSVC"]

_CHUNK = 1 << 22  # kernel entries per decision-function chunk (32 MiB in float64)


def _check_dense(t: Tensor, name: str) -> None:
    """Refuse a tensor without values to compute on: the meta device holds none, and the
    solver and kernels are dense code (torch's own errors there name neither)."""
    if t.is_meta or t.layout != torch.strided:
        where = "on the meta device" if t.is_meta else f"of layout {t.layout}"
        raise ValueError(f"{name} must be a dense tensor with values, got one {where}")


def _as_tensor(a: Any, name: str, dtype: torch.dtype, device: torch.device | None) -> Tensor:
    if isinstance(a, Tensor):
        _check_dense(a, name)
        t = a.detach()
    else:
        try:
            t = torch.as_tensor(np.asarray(a))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{name} must be array-like of numbers") from exc
    if t.dtype == torch.bool or t.is_complex():
        raise ValueError(f"{name} must hold real numbers, got dtype {t.dtype}")
    return t.to(device=device if device is not None else t.device, dtype=dtype)


def _check_xy(X: Any, y: Any, dtype, device, name: str = "") -> tuple[Tensor, Tensor]:
    sfx = f" (dataset {name})" if name else ""
    X = _as_tensor(X, "X" + sfx, dtype, device)
    y = _as_tensor(y, "y" + sfx, dtype, X.device)
    if X.ndim != 2:
        raise ValueError(f"X{sfx} must be 2-D [n, d], got shape {tuple(X.shape)}")
    if X.shape[0] and X.shape[1] == 0:  # (an empty set's width is only a placeholder)
        raise ValueError(
            f"X{sfx} must have at least one feature (column), got shape {tuple(X.shape)}"
        )
    if y.ndim != 1 or y.shape[0] != X.shape[0]:
        raise ValueError(f"y{sfx} must be 1-D with {X.shape[0]} labels, got shape {tuple(y.shape)}")
    if not torch.isfinite(X).all():
        raise ValueError(f"X{sfx} contains NaN or infinite values")
    if y.numel() and not ((y == 1) | (y == -1)).all():
        bad = torch.unique(y[(y != 1) & (y != -1)])[:5].tolist()
        raise ValueError(f"labels y{sfx} must be -1 or +1, got {bad}")
    return X, y


class _Params:
    """Hyper-parameters shared by both classifiers, validated at fit."""

    # Set by each subclass's fit (declared here for the shared _input).
    intercept_: Tensor
    n_features_in_: int

    def _check_fitted(self) -> None:
        raise NotImplementedError

    def __init__(
        self,
        kernel: str = "rbf",
        C: float = 10.0,
        gamma: float = 1.0,
        degree: int = 3,
        coef0: float = 1.0,
        tol: float = 1e-3,
        max_iter: int | None = None,
        device: str | torch.device | None = None,
        dtype: torch.dtype | None = None,
        backend: str = "auto",
    ):
        self.kernel = kernel
        self.C = C
        self.gamma = gamma
        self.degree = degree
        self.coef0 = coef0
        self.tol = tol
        self.max_iter = max_iter
        self.device = device
        self.dtype = dtype
        self.backend = backend

    _PARAM_NAMES = ("kernel", "C", "gamma", "degree", "coef0", "tol", "max_iter", "backend")

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """Constructor parameters (scikit-learn convention)."""
        names = (*self._PARAM_NAMES, "device", "dtype")
        return {k: getattr(self, k) for k in names}

    def set_params(self, **params: Any):
        """Set constructor parameters (scikit-learn convention)."""
        for k, value in params.items():
            if k not in self.get_params():
                raise ValueError(f"invalid parameter {k!r}")
            setattr(self, k, value)
        return self

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={getattr(self, k)!r}" for k in self._PARAM_NAMES)
        return f"{type(self).__name__}({args})"

    def _validate(self) -> None:
        v.one_of(self.kernel, "kernel", KERNELS)
        for name in ("C", "gamma", "tol"):
            v.real(getattr(self, name), name, low=0.0, low_open=True)
        if self.kernel == "poly":
            v.positive_int(self.degree, "degree")
            v.real(self.coef0, "coef0")
        if self.max_iter is not None:
            v.positive_int(self.max_iter, "max_iter")
        v.one_of(self.backend, "backend", BACKENDS)
        if self.dtype not in (None, *FLOAT_DTYPES.values()):
            raise ValueError(f"dtype must be torch.float32 or torch.float64, got {self.dtype!r}")
        v.check_device(self.device, "device")

    @property
    def _dtype(self) -> torch.dtype:
        return self.dtype if self.dtype is not None else torch.float64

    @property
    def _device(self) -> torch.device | None:
        return torch.device(self.device) if self.device is not None else None

    def _kernel_params(self) -> KernelSpec:
        """The kernel as a :class:`KernelSpec` (one description for solver and decision)."""
        degree = int(self.degree) if self.kernel == "poly" else self.degree
        return KernelSpec(self.kernel, float(self.gamma), degree, float(self.coef0))

    def _input(self, X: Any) -> Tensor:
        """``X`` as a ``[n, n_features_in_]`` tensor on the fitted device and dtype."""
        self._check_fitted()
        if not isinstance(X, Tensor):  # a tensor keeps its graph: f is differentiable in X
            X = _as_tensor(X, "X", self.intercept_.dtype, self.intercept_.device)
        else:
            _check_dense(X, "X")
            if X.dtype == torch.bool or X.is_complex():
                raise ValueError(f"X must hold real numbers, got dtype {X.dtype}")
        X = X.to(device=self.intercept_.device, dtype=self.intercept_.dtype)
        if X.ndim != 2 or X.shape[1] != self.n_features_in_:
            raise ValueError(f"X must be [n, {self.n_features_in_}], got shape {tuple(X.shape)}")
        if not bool(torch.isfinite(X).all()):
            raise ValueError("X contains NaN or infinite values")
        return X

    def _solve(self, Xs: list[Tensor], ys: list[Tensor]):
        """One batched dual solve of the binary problems ``(Xs[b], ys[b])``."""
        B = len(Xs)
        n = max(x.shape[0] for x in Xs)
        d = Xs[0].shape[1]
        device = Xs[0].device
        Xp = torch.zeros(B, n, d, dtype=torch.float64, device=device)
        yp = torch.zeros(B, n, dtype=torch.float64, device=device)
        for b, (x, yy) in enumerate(zip(Xs, ys, strict=True)):
            Xp[b, : x.shape[0]] = x
            yp[b, : x.shape[0]] = yy
        return solve_dual(
            Xp,
            yp,
            C=float(self.C),
            kernel=self._kernel_params(),
            tol=float(self.tol),
            max_iter=self.max_iter,
            memory_budget=DEFAULT_MEMORY_BUDGET,
            backend=self.backend,
        )


class KernelSVC(_Params):
    """Binary kernel C-SVM trained by our batched dual solver (libsvm's optimum).

    Parameters
    ----------
    kernel : {"rbf", "poly"}
        ``exp(−γ‖x − x'‖²)`` or ``(γ x·x' + coef0)^degree``.
    C : float
        Box constraint of the dual, ``> 0``.
    gamma, degree, coef0
        Kernel parameters.
    tol : float
        Stopping tolerance on the maximal violating pair gap (libsvm's ``eps``).
    max_iter : int, optional
        Iteration limit of the solver; hitting it warns (``ConvergenceWarning``).
    device, dtype
        Where and in which precision the fitted tensors live (default: the input's
        device, float64). The dual is always solved in float64.
    backend : {"auto", "numpy", "torch"}
        Where the solver iterates (:func:`~torchdrcpi.svm.solve_dual`): ``"auto"`` is
        NumPy on the CPU and torch (on the data's device) elsewhere.

    Attributes
    ----------
    support_ : Tensor of shape (n_SV,)
        Indices of the support vectors in the training set.
    support_vectors_ : Tensor of shape (n_SV, d)
    dual_coef_ : Tensor of shape (n_SV,)
        ``y_i α_i``, as scikit-learn's ``dual_coef_[0]``.
    intercept_ : Tensor, 0-d
        ``b`` in ``f(x) = Σ_i y_i α_i k(x_i, x) + b`` (libsvm's ``−ρ``).
    n_iter_ : int
        Solver iterations.
    objective_ : float
        Dual objective ``½ αᵀQα − Σα`` at the solution (libsvm's ``obj``).
    is_constant_ : bool
        True when the training set had a single class: then ``f ≡ +1`` (all
        positive) or ``f ≡ −1`` (all negative), with no support vectors.
    n_features_in_ : int

    Notes
    -----
    Unlike scikit-learn, a single-class training set is not an error: the
    classifier becomes the constant of that class (RL training sets are often
    one-sided). An empty training set is an error.
    """

    def fit(self, X: Any, y: Any) -> KernelSVC:
        """Fit on ``X [n, d]`` with labels ``y [n]`` in ``{−1, +1}``."""
        self._validate()
        X, y = _check_xy(X, y, self._dtype, self._device)
        if X.shape[0] == 0:
            raise ValueError("cannot fit on an empty training set")
        if (y == y[0]).all():
            return self._set_constant(float(y[0]), X.shape[1], X.device)
        sol = self._solve([X], [y])
        return self._set_solution(sol, 0, X, y)

    # Internal constructors, shared with OneVsRestSVC.
    def _set_constant(self, sign: float, d: int, device) -> KernelSVC:
        dt = self._dtype
        self.is_constant_ = True
        self.support_ = torch.zeros(0, dtype=torch.long, device=device)
        self.support_vectors_ = torch.zeros(0, d, dtype=dt, device=device)
        self.dual_coef_ = torch.zeros(0, dtype=dt, device=device)
        self.intercept_ = torch.tensor(sign, dtype=dt, device=device)
        self.n_iter_ = 0
        self.objective_ = 0.0
        self.n_features_in_ = d
        return self

    def _set_solution(self, sol, b: int, X: Tensor, y: Tensor) -> KernelSVC:
        n = X.shape[0]
        alpha = sol.alpha[b, :n].to(X.device)
        sv = torch.nonzero(alpha > 0).flatten()
        self.is_constant_ = False
        self.support_ = sv
        self.support_vectors_ = X[sv].to(self._dtype)
        self.dual_coef_ = (y[sv].to(torch.float64) * alpha[sv]).to(self._dtype)
        self.intercept_ = torch.tensor(-float(sol.rho[b]), dtype=self._dtype, device=X.device)
        self.n_iter_ = int(sol.n_iter[b])
        self.objective_ = float(sol.objective[b])
        self.n_features_in_ = X.shape[1]
        return self

    def _check_fitted(self) -> None:
        if not hasattr(self, "intercept_"):
            raise RuntimeError(f"this {type(self).__name__} is not fitted yet; call fit first")

    def decision_function(self, X: Any) -> Tensor:
        """``f(X) = Σ_i y_i α_i k(x_i, X) + b``, shape ``[n]``; differentiable in ``X``."""
        X = self._input(X)
        return self._kernel_params().expand(
            X, self.support_vectors_, self.dual_coef_, self.intercept_, chunk_elements=_CHUNK
        )

    def predict(self, X: Any) -> Tensor:
        """Labels ``+1`` where ``f > 0``, else ``−1`` (scikit-learn's tie rule)."""
        f = self.decision_function(X).detach()
        return torch.where(f > 0, 1, -1).to(torch.long)


class OneVsRestSVC(_Params):
    """One binary C-SVM per action, all fitted in one batched dual solve.

    Each action has its own training set (a state can be positive for one
    action, negative for another and absent for a third), so :meth:`fit` takes one
    ``(X_a, y_a)`` pair per action. The policy is ``argmax_a f_a(x)``.

    An action whose training set is empty or has a single class gets a constant
    decision function: ``+1`` if all its labels are positive, ``−1`` if all are
    negative or it has no data.

    Parameters
    ----------
    Same as :class:`KernelSVC`.

    Attributes
    ----------
    n_classes_ : int
        Number of actions.
    estimators_ : list of KernelSVC
        The fitted per-action classifiers.
    support_vectors_ : Tensor of shape (n_unique_SV, d)
        The union of all actions' support vectors (duplicates merged).
    coef_matrix_ : Tensor of shape (n_unique_SV, n_classes)
        Block coefficients: ``decision_function(X) = k(X, support_vectors_) @
        coef_matrix_ + intercept_``.
    intercept_ : Tensor of shape (n_classes,)
    n_iter_ : Tensor of shape (n_classes,)
    n_features_in_ : int
    """

    @labelled("svm.fit")
    def fit(self, datasets: Sequence[tuple[Any, Any]]) -> OneVsRestSVC:
        """Fit one classifier per action on ``datasets[a] = (X_a [n_a, d], y_a [n_a])``."""
        self._validate()
        if isinstance(datasets, (str, bytes)) or not isinstance(datasets, Sequence):
            raise ValueError("datasets must be a sequence of (X, y) pairs, one per action")
        if len(datasets) == 0:
            raise ValueError("datasets must hold at least one (X, y) pair")
        Xs: list[Tensor] = []
        ys: list[Tensor] = []
        for a, pair in enumerate(datasets):
            if not isinstance(pair, (tuple, list)) or len(pair) != 2:
                raise ValueError(f"datasets[{a}] must be an (X, y) pair")
            X, y = pair
            if isinstance(X, (list, tuple)) and len(X) == 0:
                X = np.zeros((0, Xs[0].shape[1] if Xs else 0))
            X, y = _check_xy(X, y, self._dtype, self._device, name=str(a))
            Xs.append(X)
            ys.append(y)
        dims = {x.shape[1] for x in Xs if x.shape[0] > 0}
        if len(dims) > 1:
            raise ValueError(f"all datasets must have the same number of features, got {dims}")
        if not dims:
            dims = {max(x.shape[1] for x in Xs)}
        d = dims.pop()
        device = next((x.device for x in Xs if x.shape[0] > 0), Xs[0].device)
        self.n_classes_ = len(Xs)
        self.n_features_in_ = d
        est = [KernelSVC(**self.get_params()) for _ in Xs]
        todo = []
        for a, (x, yy) in enumerate(zip(Xs, ys, strict=True)):
            if x.shape[0] == 0:
                est[a]._set_constant(-1.0, d, device)
            elif (yy == yy[0]).all():
                est[a]._set_constant(float(yy[0]), d, device)
            else:
                todo.append(a)
        if todo:
            sol = self._solve([Xs[a].to(device) for a in todo], [ys[a].to(device) for a in todo])
            for b, a in enumerate(todo):
                est[a]._set_solution(sol, b, Xs[a].to(device), ys[a].to(device))
        self.estimators_ = est
        self._stack()
        return self

    def _stack(self) -> None:
        """Build the stacked support vectors and block coefficient matrix of the hot path."""
        est = self.estimators_
        dt = est[0].intercept_.dtype
        device = est[0].intercept_.device
        A = len(est)
        svs = torch.cat([e.support_vectors_ for e in est])
        cols = torch.cat(
            [torch.full((e.dual_coef_.shape[0],), a, device=device) for a, e in enumerate(est)]
        ).long()
        coef = torch.cat([e.dual_coef_ for e in est])
        if svs.shape[0]:
            # Actions share training states, hence support vectors: evaluate each once.
            uniq, inv = torch.unique(svs, dim=0, return_inverse=True)
        else:
            uniq, inv = svs, torch.zeros(0, dtype=torch.long, device=device)
        W = torch.zeros(uniq.shape[0], A, dtype=dt, device=device)
        W.index_put_((inv, cols), coef, accumulate=True)
        self.support_vectors_ = uniq
        self.coef_matrix_ = W
        self.intercept_ = torch.stack([e.intercept_ for e in est])
        self.n_iter_ = torch.tensor([e.n_iter_ for e in est])
        # POLY with many support vectors: f(x) = φ(x)ᵀ (Σ_j c_j φ(x_j)) + b through the
        # explicit feature map costs rank·(degree + 1) per point instead of n_SV·(d + 2).
        spec = self._kernel_params()
        self.primal_coef_ = None
        if spec.uses_features(uniq.shape[0], uniq.shape[1] if uniq.ndim == 2 else 0):
            self.primal_coef_ = spec.primal_coef(uniq, W)

    def _check_fitted(self) -> None:
        if not hasattr(self, "estimators_"):
            raise RuntimeError("this OneVsRestSVC is not fitted yet; call fit first")

    def decision_function(self, X: Any) -> Tensor:
        """Decision values ``[n, n_classes]``: one kernel block against all support vectors."""
        X = self._input(X)
        return self._kernel_params().expand(
            X,
            self.support_vectors_,
            self.coef_matrix_,
            self.intercept_,
            primal=self.primal_coef_,
            chunk_elements=_CHUNK,
        )

    def predict(self, X: Any) -> Tensor:
        """The action ``argmax_a f_a(x)`` for each row of ``X`` (lowest index on ties)."""
        return self.decision_function(X).detach().argmax(-1)

    # ------------------------------------------------------------------ serialisation
    def to_dict(self) -> dict[str, Any]:
        """Plain tensors and JSON-able config; safe with ``torch.load(weights_only=True)``."""
        self._check_fitted()
        config = {k: getattr(self, k) for k in self._PARAM_NAMES}
        config["dtype"] = None if self.dtype is None else str(self.dtype).removeprefix("torch.")
        config["tensor_dtype"] = str(self.intercept_.dtype).removeprefix("torch.")
        config["n_features_in"] = int(self.n_features_in_)
        return {
            "config": config,
            "estimators": [
                {
                    "support": e.support_.cpu(),
                    "support_vectors": e.support_vectors_.cpu(),
                    "dual_coef": e.dual_coef_.cpu(),
                    "intercept": e.intercept_.cpu(),
                    "is_constant": bool(e.is_constant_),
                    "n_iter": int(e.n_iter_),
                    "objective": float(e.objective_),
                }
                for e in self.estimators_
            ],
        }

    @classmethod
    def from_dict(
        cls,
        data: dict[str, Any],
        device: str | torch.device | None = None,
        dtype: torch.dtype | None = None,
    ):
        """Restore a classifier saved by :meth:`to_dict` (on ``device``, default CPU; in
        ``dtype``, default the saved one)."""
        config = dict(data["config"])
        param_dtype = config.pop("dtype")
        saved = getattr(torch, config.pop("tensor_dtype"))
        d = int(config.pop("n_features_in"))
        self = cls(**config, device=device)
        self.dtype = None if param_dtype is None else getattr(torch, param_dtype)
        if dtype is not None and dtype != saved:  # converted: it computes in the new dtype
            self.dtype = dtype
        dtype = saved if dtype is None else dtype
        dev = torch.device(device) if device is not None else torch.device("cpu")
        est = []
        for e in data["estimators"]:
            m = KernelSVC(**self.get_params())
            m.is_constant_ = bool(e["is_constant"])
            m.support_ = e["support"].to(dev)
            m.support_vectors_ = e["support_vectors"].to(dev, dtype)
            m.dual_coef_ = e["dual_coef"].to(dev, dtype)
            m.intercept_ = e["intercept"].to(dev, dtype)
            m.n_iter_ = int(e["n_iter"])
            m.objective_ = float(e["objective"])
            m.n_features_in_ = d
            est.append(m)
        self.estimators_ = est
        self.n_classes_ = len(est)
        self.n_features_in_ = d
        self._stack()
        return self
