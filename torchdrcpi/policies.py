"""Policies: callables from raw states ``[N, d]`` to action indices ``[N]``.

* :class:`RandomGridPolicy` — the seeded random deterministic initial policy π0: a random
  action per cell of a regular grid over the scaled box [−1, 1]^d **[choice]**.
* :class:`SVMPolicy` — the classifier policy: states are scaled to [−1, 1]^d by the domain,
  then the one-vs-rest SVM picks argmax_a f_a(s) **[choice: ties and "no positive" resolved
  by the largest decision value]**.

Both work for any ``N`` on the domain's device and dtype, and ``policy.act(state)`` maps one
state to an action index. :meth:`SVMPolicy.save` and :meth:`RandomGridPolicy.save` write
plain tensors and JSON-able values only; :func:`load_policy` reads either back with
``torch.load(weights_only=True)``, so loading a file never runs code.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import math
import numbers
import os
from collections.abc import Callable, Sequence
from typing import Any, Protocol, runtime_checkable

import torch
from torch import Tensor

from torchdrcpi import domains as domains_module
from torchdrcpi._io import atomic_write, check_input_file, check_output_path
from torchdrcpi._limits import check_memory
from torchdrcpi.domains import Domain
from torchdrcpi.svm import OneVsRestSVC
from torchdrcpi.svm.kernels import polynomial_features

POLICY_FORMAT = "torchdrcpi.policy"
#: Version 2 adds a SHA-256 checksum of the content; version 1 files (no checksum) are
#: still read, with every field validated.
POLICY_FORMAT_VERSION = 2
READABLE_VERSIONS = (1, 2)

# Rows of states per decision-function call: bounds the [rows, n_SV] kernel block in memory.
_DECISION_CHUNK_ELEMENTS = 1 << 24


@runtime_checkable
class Policy(Protocol):
    """What the episode engine needs of a policy: raw states ``[N, d]`` → actions ``[N]``.

    Any callable with this signature works (the engine checks its first output: integer
    indices in ``[0, n_actions)``, one per state). The library's own policies also give the
    engine a fast path through ``_actor()``, a function of the same signature that skips the
    per-call input checks.
    """

    def __call__(self, states: Tensor) -> Tensor: ...


def _check_shape(states: Tensor, domain: Domain) -> None:
    # The public entry points only: the episode engine calls the unchecked _actor() path,
    # where a finiteness check would cost a host sync per step.
    if not isinstance(states, Tensor):
        raise ValueError(
            f"states must be a tensor of shape [N, {domain.state_dim}], got {type(states).__name__}"
        )
    if states.ndim != 2 or states.shape[1] != domain.state_dim:
        raise ValueError(
            f"states must be a tensor of shape [N, {domain.state_dim}] "
            f"({', '.join(domain.state_names)}), got {tuple(states.shape)}"
        )
    if not states.dtype.is_floating_point:
        raise TypeError(f"states must be floating point, got dtype {states.dtype}")
    if states.device != domain.device:
        raise ValueError(f"states are on {states.device}, the policy's domain on {domain.device}")
    if not bool(torch.isfinite(states).all()):
        raise ValueError("states contain NaN or infinite values; a policy acts on finite states")


def _act_one(policy: Callable[[Tensor], Tensor], domain: Domain, observation: Any) -> int:
    """The action index ``policy`` takes in one state given as a sequence or array."""
    try:
        if isinstance(observation, str | bytes):
            raise TypeError("a string is not numbers")
        state = torch.as_tensor(observation, dtype=domain.dtype, device=domain.device)
    except (TypeError, ValueError, RuntimeError) as exc:  # torch's message names no argument
        raise TypeError(
            f"observation must be {domain.state_dim} numbers ({', '.join(domain.state_names)})"
            f", got {observation!r} ({exc})"
        ) from None
    if state.ndim != 1 or state.shape[0] != domain.state_dim:
        raise ValueError(
            f"a state of domain {domain.name!r} has {domain.state_dim} values "
            f"({', '.join(domain.state_names)}), got shape {tuple(state.shape)}"
        )
    if not bool(torch.isfinite(state).all()):
        raise ValueError(f"the state contains NaN or infinite values: {observation!r}")
    with torch.no_grad():
        return int(policy(state[None, :])[0])


def _domain_json(domain: Domain) -> str:
    try:
        return json.dumps(dataclasses.asdict(domain.params))
    except TypeError as exc:
        raise ValueError(
            f"the parameters of domain {domain.name!r} must be JSON-serialisable "
            f"(numbers, strings, lists) to be saved: {exc}"
        ) from exc


RANDOM_GRID_KIND = "random_grid"


class RandomGridPolicy:
    """A random action per cell of a ``resolution ** d`` grid over the scaled state box.

    Parameters
    ----------
    domain : Domain
        Gives the state box (for scaling), the number of actions, device and dtype.
    seed : int
        Seeds the table of actions (a :class:`torch.Generator` on the CPU).
    resolution : int, optional
        Cells per dimension; default 10 (100 cells in 2-D, 10^4 in 4-D).
    """

    def __init__(self, domain: Domain, seed: int, resolution: int = 10) -> None:
        if not isinstance(domain, Domain):
            raise TypeError(f"domain must be a Domain, got {type(domain).__name__}")
        if isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
            raise TypeError(f"seed must be an integer, got {seed!r}")
        if not 0 <= seed < 2**64:
            raise ValueError(f"seed must be in [0, 2**64), got {seed!r}")
        if isinstance(resolution, bool) or not isinstance(resolution, numbers.Integral):
            raise TypeError(f"resolution must be an integer >= 1, got {resolution!r}")
        if resolution < 1:
            raise ValueError(f"resolution must be an integer >= 1, got {resolution!r}")
        n_cells = int(resolution) ** domain.state_dim
        check_memory({"initial policy grid": n_cells * 8}, domain.device)
        self.domain = domain
        self.resolution = int(resolution)
        g = torch.Generator().manual_seed(int(seed))
        self.table = torch.randint(domain.n_actions, (n_cells,), generator=g).to(domain.device)
        self._strides = (self.resolution ** torch.arange(domain.state_dim)).to(domain.device)

    def __call__(self, states: Tensor) -> Tensor:
        _check_shape(states, self.domain)
        return self._act(states)

    def act(self, observation: Any) -> int:
        """The action index in one state.

        Parameters
        ----------
        observation : sequence of float or numpy.ndarray
            One state of the domain, ``[d]``, in the domain's order (:attr:`Domain.state_names`).

        Returns
        -------
        int
            An index into ``domain.actions``.
        """
        return _act_one(self, self.domain, observation)

    def save(self, path: str | os.PathLike) -> None:
        """Write the policy to ``path`` (its table of actions, plain tensors and JSON).

        :func:`load_policy` reads it back; the loaded policy takes the same actions. The
        write is atomic and the file carries a checksum, as for :meth:`SVMPolicy.save`.

        Parameters
        ----------
        path : str or os.PathLike
            The file; its folder must exist.
        """
        check_output_path(path, "policy file")
        payload = {
            "format": POLICY_FORMAT,
            "version": POLICY_FORMAT_VERSION,
            "kind": RANDOM_GRID_KIND,
            "domain": self.domain.name,
            "domain_params": _domain_json(self.domain),
            "dtype": str(self.domain.dtype).removeprefix("torch."),
            "resolution": self.resolution,
            "table": self.table.cpu(),
        }
        payload["checksum"] = _checksum(payload)
        buffer = io.BytesIO()
        torch.save(payload, buffer)
        atomic_write(path, buffer.getvalue(), "policy file")

    @classmethod
    def from_table(cls, domain: Domain, table: Tensor, resolution: int) -> RandomGridPolicy:
        """A policy with a given table of actions (as :meth:`save` writes it).

        Parameters
        ----------
        domain : Domain
            Gives the state box, the number of actions, device and dtype.
        table : Tensor
            ``[resolution ** d]`` integer actions, one per grid cell.
        resolution : int
            Cells per dimension.

        Returns
        -------
        RandomGridPolicy
        """
        resolution = int(resolution)
        table = torch.as_tensor(table)
        if (
            resolution < 1
            or table.ndim != 1
            or table.shape[0] != resolution**domain.state_dim
            or table.dtype.is_floating_point
            or (table.numel() and not 0 <= int(table.min()) <= int(table.max()) < domain.n_actions)
        ):
            raise ValueError(
                f"a table of {resolution}^{domain.state_dim} action indices in "
                f"[0, {domain.n_actions}) is needed, got shape {tuple(table.shape)}"
            )
        policy = cls.__new__(cls)
        policy.domain = domain
        policy.resolution = resolution
        policy.table = table.long().to(domain.device)
        policy._strides = (resolution ** torch.arange(domain.state_dim)).to(domain.device)
        return policy

    def _act(self, states: Tensor) -> Tensor:
        z = self.domain.scale(states)
        cells = ((z + 1.0) * (0.5 * self.resolution)).long().clamp_(0, self.resolution - 1)
        return self.table[(cells * self._strides).sum(dim=1)]

    def _actor(self) -> Callable[[Tensor], Tensor]:
        def act(states: Tensor) -> Tensor:
            return self._act(states)

        act.recordable_rows = 1 << 62  # no shape-dependent branch: any batch is recordable
        return act


class SVMPolicy:
    """The one-vs-rest SVM policy: action = argmax_a f_a(scale(s)).

    Parameters
    ----------
    domain : Domain
        Scales raw states to [−1, 1]^d.
    classifier : OneVsRestSVC
        Fitted on scaled states, one binary problem per action.
    """

    def __init__(self, domain: Domain, classifier: OneVsRestSVC) -> None:
        if not isinstance(domain, Domain):
            raise TypeError(f"domain must be a Domain, got {type(domain).__name__}")
        if not isinstance(classifier, OneVsRestSVC):
            raise TypeError(f"classifier must be a OneVsRestSVC, got {type(classifier).__name__}")
        if not hasattr(classifier, "estimators_"):
            raise ValueError("classifier is not fitted; call classifier.fit(...) first")
        if classifier.n_features_in_ != domain.state_dim:
            raise ValueError(
                f"classifier takes {classifier.n_features_in_}-D states, domain "
                f"{domain.name!r} has {domain.state_dim}"
            )
        if classifier.intercept_.device != domain.device:
            raise ValueError(
                f"classifier is on {classifier.intercept_.device}, domain on {domain.device}"
            )
        if classifier.n_classes_ != domain.n_actions:
            raise ValueError(
                f"classifier has {classifier.n_classes_} classes, domain {domain.n_actions} actions"
            )
        self.domain = domain
        self.classifier = classifier
        self._kernel_actor: _KernelActor | None = None

    @property
    def n_support_vectors(self) -> list[int]:
        """Support vectors per action's classifier."""
        return [int(e.support_vectors_.shape[0]) for e in self.classifier.estimators_]

    def decision_function(self, states: Tensor) -> Tensor:
        """``[N, n_actions]`` decision values at raw ``states`` (differentiable).

        Parameters
        ----------
        states : Tensor
            ``[N, d]`` raw states on the domain's device.

        Returns
        -------
        Tensor
            ``[N, n_actions]``; the policy takes the argmax of each row.
        """
        _check_shape(states, self.domain)
        return self.classifier.decision_function(self.domain.scale(states))

    @torch.no_grad()
    def __call__(self, states: Tensor) -> Tensor:
        _check_shape(states, self.domain)
        return self._actor()(states)

    def _actor(self) -> Callable[[Tensor], Tensor]:
        """The fast path: actions without the per-call checks (see :class:`Policy`)."""
        if self._kernel_actor is None:
            self._kernel_actor = _KernelActor([self])
        return self._kernel_actor

    def act(self, observation: Any) -> int:
        """The action index in one state.

        Parameters
        ----------
        observation : sequence of float or numpy.ndarray
            One state of the domain, ``[d]``, in the domain's order (:attr:`Domain.state_names`).

        Returns
        -------
        int
            An index into ``domain.actions``.
        """
        return _act_one(self, self.domain, observation)

    def save(self, path: str | os.PathLike) -> None:
        """Write the policy to ``path`` (plain tensors and JSON; see :func:`load_policy`).

        The write is atomic: the content goes to a temporary file in the same folder,
        is flushed to disk, then renamed over ``path``, so a full disk or a crash leaves
        any previous file intact. The file carries a SHA-256 checksum of its content.

        Parameters
        ----------
        path : str or os.PathLike
            The file; its folder must exist.

        Raises
        ------
        TypeError, ValueError
            ``path`` is not a path, is a directory or is in a missing/unwritable folder.
        OSError
            The write failed (the previous file, if any, is untouched).
        """
        check_output_path(path, "policy file")
        params = dataclasses.asdict(self.domain.params)
        try:
            params_json = json.dumps(params)
        except TypeError as exc:
            raise ValueError(
                f"the parameters of domain {self.domain.name!r} must be JSON-serialisable "
                f"(numbers, strings, lists) to be saved: {exc}"
            ) from exc
        payload = {
            "format": POLICY_FORMAT,
            "version": POLICY_FORMAT_VERSION,
            "domain": self.domain.name,
            "domain_params": params_json,
            "dtype": str(self.domain.dtype).removeprefix("torch."),
            "classifier": self.classifier.to_dict(),
        }
        payload["checksum"] = _checksum(payload)
        buffer = io.BytesIO()
        torch.save(payload, buffer)
        atomic_write(path, buffer.getvalue(), "policy file")


def _feed(h: Any, value: Any) -> None:
    """Hash ``value`` (nested dicts, lists, tensors, JSON scalars) canonically into ``h``."""
    if isinstance(value, dict):
        h.update(b"{")
        for key in sorted(value, key=str):
            _feed(h, str(key))
            _feed(h, value[key])
        h.update(b"}")
    elif isinstance(value, list | tuple):
        h.update(b"[")
        for v in value:
            _feed(h, v)
        h.update(b"]")
    elif isinstance(value, Tensor):
        t = value.detach().cpu().contiguous()
        h.update(f"T{t.dtype}{list(t.shape)}".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    else:
        h.update(f"{type(value).__name__}:{value!r};".encode())


def _checksum(payload: dict[str, Any]) -> str:
    h = hashlib.sha256()
    _feed(h, {k: v for k, v in payload.items() if k != "checksum"})
    return h.hexdigest()


def _uses_features(policy: SVMPolicy) -> bool:
    """Whether a POLY policy is evaluated through the explicit feature map (many SVs).

    Decided per policy, from its own support vectors, so that a policy gets the same
    numbers alone and batched with others (the two forms differ by rounding).
    """
    c = policy.classifier
    S, d, deg = int(c.support_vectors_.shape[0]), int(c.n_features_in_), int(c.degree)
    if c.kernel != "poly" or S == 0 or not (c.gamma > 0 and c.coef0 >= 0):
        return False
    return math.comb(d + deg, deg) * (deg + 1) < S


def _kernel_key(policy: SVMPolicy) -> tuple:
    c = policy.classifier
    return (
        c.kernel,
        float(c.gamma),
        int(c.degree),
        float(c.coef0),
        policy.domain.name,
        _uses_features(policy),
        c.intercept_.dtype,
    )


class _KernelActor:
    """argmax_a f_a(scale(s)) for one SVM policy, or for several in one batched expansion.

    The hot path of every rollout and evaluation step: the scaling is folded into one
    multiply-add and the kernel block is built in place. With ``P`` policies (the
    candidates of an iteration, evaluated together) the states come in ``P`` equal blocks,
    block ``j`` following policy ``j``; the policies' support vectors are padded to a common
    count (with zero coefficients) so that one batched matrix product serves every block
    with no work spent on another policy's support vectors. Decision values equal
    :meth:`SVMPolicy.decision_function` up to rounding.
    """

    def __init__(self, policies: Sequence[SVMPolicy]) -> None:
        first = policies[0]
        if len({_kernel_key(p) for p in policies}) != 1:
            raise ValueError(
                "policies batched in one kernel expansion must share the kernel, its "
                "parameters and the domain"
            )
        clf0 = first.classifier
        self.kernel = clf0.kernel
        self.gamma, self.degree = float(clf0.gamma), int(clf0.degree)
        self.coef0 = float(clf0.coef0)
        dom = first.domain
        dtype, device = clf0.intercept_.dtype, clf0.intercept_.device
        # the classifier's dtype may differ from the domain's (a float64 file loaded for a
        # float32 domain): the policy computes in the classifier's
        self.dtype = dtype
        span = (dom.state_high - dom.state_low).to(dtype)
        self.a = 2.0 / span  # scale(s) = a * s + b
        self.b = -2.0 * dom.state_low.to(dtype) / span - 1.0
        self.n_actions = A = dom.n_actions
        self.n_policies = P = len(policies)
        d = dom.state_dim
        # A Python int: the hot path may be recorded by torch.jit.trace, which must not
        # see tensor-valued branches.
        self.n_sv = S = max(int(p.classifier.support_vectors_.shape[0]) for p in policies)
        sv = torch.zeros(P, S, d, dtype=dtype, device=device)
        W = torch.zeros(P, S, A, dtype=dtype, device=device)
        for j, p in enumerate(policies):
            m = p.classifier.coef_matrix_
            sv[j, : m.shape[0]] = p.classifier.support_vectors_
            W[j, : m.shape[0]] = m
        self.intercept = torch.stack([p.classifier.intercept_ for p in policies])[:, None, :]
        self.sv_t = sv.transpose(1, 2).contiguous()  # [P, d, S]
        self.neg_gamma_sv_sq = -self.gamma * (sv * sv).sum(2)[:, None, :]  # [P, 1, S]
        self.ones = torch.ones(1, d, 1, dtype=dtype, device=device)
        self.W = W
        self.primal = None
        if _uses_features(first):  # the same for every member (part of the kernel key)
            # f = φ(z)ᵀ (Σ_j c_j φ(sv_j)) + b: rank·(degree + 1) per state, not S·(d + 2)
            feats = polynomial_features(sv, self.gamma, self.coef0, self.degree)  # [P, S, F]
            self.primal = feats.transpose(1, 2) @ W  # [P, F, A]
        # Rows per kernel block: bounds its memory for large rollout batches.
        self.chunk = max(1024, _DECISION_CHUNK_ELEMENTS // max(1, S * P))
        self.recordable_rows = self.chunk * P  # beyond it, __call__ branches on the size

    def decision(self, states: Tensor) -> Tensor:
        """``[P, n, n_actions]`` decision values, block ``j`` of ``states`` under policy j."""
        P = self.n_policies
        if states.dtype != self.dtype:
            states = states.to(self.dtype)
        z = torch.addcmul(self.b, states, self.a).view(P, -1, states.shape[1])
        if self.n_sv == 0:
            return self.intercept.expand(P, z.shape[1], self.n_actions)
        if self.primal is not None:
            feats = polynomial_features(z, self.gamma, self.coef0, self.degree)
            return torch.baddbmm(self.intercept, feats, self.primal)
        if self.kernel == "rbf":
            # exp(−γ‖z − sv‖²) = exp(2γ z·sv − γ‖sv‖² − γ‖z‖²), the exponent clamped at 0;
            # ‖z‖² as a product with ones: a reduction over 2–4 columns is ~6× slower
            G = torch.baddbmm(self.neg_gamma_sv_sq, z, self.sv_t, alpha=2.0 * self.gamma)
            zz = torch.bmm(z * z, self.ones.expand(z.shape[0], -1, -1))
            G.sub_(zz, alpha=self.gamma).clamp_max_(0.0).exp_()
        else:
            G = torch.bmm(z, self.sv_t).mul_(self.gamma).add_(self.coef0).pow_(self.degree)
        return torch.baddbmm(self.intercept, G, self.W)

    def _act_block(self, states: Tensor) -> Tensor:
        return self.decision(states).argmax(dim=2).reshape(-1)

    def __call__(self, states: Tensor) -> Tensor:
        P = self.n_policies
        if states.shape[0] <= self.chunk * P:
            return self._act_block(states)
        if P == 1:
            return torch.cat([self._act_block(part) for part in states.split(self.chunk)])
        # several policies' blocks: the same slice of every block at a time
        blocks = states.view(P, -1, states.shape[1])
        parts = [
            self._act_block(part.reshape(-1, states.shape[1])).view(P, -1)
            for part in blocks.split(self.chunk, dim=1)
        ]
        return torch.cat(parts, dim=1).reshape(-1)


def as_actor(policy: Callable[[Tensor], Tensor]) -> Callable[[Tensor], Tensor]:
    """The fastest function states → actions for ``policy`` (its own ``_actor`` if any).

    Parameters
    ----------
    policy : Policy

    Returns
    -------
    callable
        ``states [N, d] -> actions [N]``, without the per-call input checks.
    """
    fast = getattr(policy, "_actor", None)
    return fast() if callable(fast) else policy


class PolicySet:
    """Several policies simulated in one batch of equal blocks of episodes.

    Policy ``j`` drives rows ``j·n, …, (j+1)·n − 1`` of the batch. SVM policies that share
    a kernel are evaluated together in one batched kernel expansion (their own support
    vectors only); any other policy is called on its own rows.

    Parameters
    ----------
    policies : sequence of Policy
        The members, in block order.
    """

    def __init__(self, policies: Sequence[Callable[[Tensor], Tensor]]) -> None:
        if len(policies) == 0:
            raise ValueError("a PolicySet needs at least one policy")
        self.policies = list(policies)

    def __len__(self) -> int:
        return len(self.policies)

    def actor(self, block: int, device: torch.device | str) -> Callable[[Tensor], Tensor]:
        """A function ``states [len(self) * block, d] -> actions``, block by block.

        Parameters
        ----------
        block : int
            Rows per policy.
        device : torch.device or str
            Where the states live.

        Returns
        -------
        callable
        """
        groups: dict[tuple, list[int]] = {}
        parts: list[tuple[Callable, list[int]]] = []
        for j, p in enumerate(self.policies):
            if isinstance(p, SVMPolicy):
                groups.setdefault(_kernel_key(p), []).append(j)
            else:
                parts.append((as_actor(p), [j]))
        for members in groups.values():
            parts.insert(0, (_KernelActor([self.policies[j] for j in members]), members))
        P = len(self.policies)
        if len(parts) == 1:
            only = parts[0][0]

            def single(states: Tensor) -> Tensor:
                return only(states)

            single.recordable_rows = getattr(only, "recordable_rows", 0)
            return single
        offsets = torch.arange(block, device=device)
        plan = [
            (actor, torch.cat([offsets + j * block for j in members])) for actor, members in parts
        ]

        def act(states: Tensor) -> Tensor:
            out = torch.empty(P * block, dtype=torch.long, device=states.device)
            for actor, rows in plan:
                out.index_copy_(0, rows, actor(states.index_select(0, rows)).long())
            return out

        act.recordable_rows = min(getattr(actor, "recordable_rows", 0) for actor, _ in parts)
        return act


_FLOAT_DTYPES = {"float32": torch.float32, "float64": torch.float64}


class _Fields:
    """Checks of the fields of a loaded policy file; every failure names the file and field."""

    def __init__(self, path: str) -> None:
        self.path = path

    def fail(self, field: str, problem: str) -> ValueError:
        return ValueError(f"{self.path!r} is not a valid torchdrcpi policy: {field} {problem}")

    def get(self, data: Any, key: str, field: str, types: type | tuple) -> Any:
        if not isinstance(data, dict) or key not in data:
            raise self.fail(field, "is missing")
        value = data[key]
        if isinstance(value, bool) and bool not in (
            types if isinstance(types, tuple) else (types,)
        ):
            raise self.fail(field, f"must be {_names(types)}, got {value!r}")
        if not isinstance(value, types):
            raise self.fail(field, f"must be {_names(types)}, got {type(value).__name__}")
        return value

    def number(self, data: Any, key: str, field: str, rule: str) -> float:
        v = self.get(data, key, field, (int, float))
        ok = math.isfinite(v) and (v > 0 if rule == "> 0" else v >= 0 if rule == ">= 0" else True)
        if not ok:
            raise self.fail(field, f"must be a finite number {rule}, got {v!r}")
        return v

    def tensor(self, data: Any, key: str, field: str, shape: tuple, floating: bool) -> Tensor:
        t = self.get(data, key, field, Tensor)
        if floating and t.dtype not in _FLOAT_DTYPES.values():
            raise self.fail(field, f"must be float32 or float64, got {t.dtype}")
        if not floating and t.dtype not in (torch.int64, torch.int32):
            raise self.fail(field, f"must be an integer tensor, got {t.dtype}")
        wrong = t.ndim != len(shape) or any(
            w is not None and w != n for w, n in zip(shape, t.shape, strict=True)
        )
        if wrong:
            want = "[" + ", ".join("n" if w is None else str(w) for w in shape) + "]"
            raise self.fail(field, f"must have shape {want}, got {list(t.shape)}")
        if floating and not bool(torch.isfinite(t).all()):
            raise self.fail(field, "contains NaN or infinite values")
        return t


def _names(types: type | tuple) -> str:
    types = types if isinstance(types, tuple) else (types,)
    return " or ".join(t.__name__ for t in types)


def _check_header(payload: Any, f: _Fields) -> None:
    """Validate the fields of a policy file that describe it and its domain."""
    if not isinstance(payload, dict) or payload.get("format") != POLICY_FORMAT:
        raise ValueError(f"{f.path!r} is not a torchdrcpi policy file")
    version = payload.get("version")
    if isinstance(version, bool) or version not in READABLE_VERSIONS:
        raise ValueError(
            f"{f.path!r} has policy format version {version!r}; this torchdrcpi reads "
            f"versions {list(READABLE_VERSIONS)}"
        )
    if version >= 2:
        stored = f.get(payload, "checksum", "checksum", str)
        if stored != _checksum(payload):
            raise ValueError(
                f"{f.path!r} fails its checksum: the file was modified after it was saved "
                "(or is damaged)"
            )
    f.get(payload, "domain", "domain", str)
    params_json = f.get(payload, "domain_params", "domain_params", str)
    try:
        params = json.loads(params_json)
    except json.JSONDecodeError as exc:
        raise f.fail("domain_params", f"is not JSON: {exc}") from None
    if not isinstance(params, dict):
        raise f.fail("domain_params", f"must be a JSON object, got {type(params).__name__}")
    dtype_name = f.get(payload, "dtype", "dtype", str)
    if dtype_name not in _FLOAT_DTYPES:
        raise f.fail("dtype", f"must be one of {list(_FLOAT_DTYPES)}, got {dtype_name!r}")


def _check_classifier(payload: dict, f: _Fields, domain: Domain) -> None:
    """Validate every field of the classifier of a policy file, against ``domain``."""
    clf = f.get(payload, "classifier", "classifier", dict)
    config = f.get(clf, "config", "classifier.config", dict)
    kernel = f.get(config, "kernel", "classifier.config.kernel", str)
    if kernel not in ("rbf", "poly"):
        raise f.fail("classifier.config.kernel", f"must be 'rbf' or 'poly', got {kernel!r}")
    for key in ("C", "gamma", "tol"):
        f.number(config, key, f"classifier.config.{key}", "> 0")
    f.number(config, "coef0", "classifier.config.coef0", "finite")
    degree = f.get(config, "degree", "classifier.config.degree", int)
    if degree < 1:
        raise f.fail("classifier.config.degree", f"must be an integer >= 1, got {degree!r}")
    max_iter = config.get("max_iter")
    if max_iter is not None and (
        isinstance(max_iter, bool) or not isinstance(max_iter, int) or max_iter < 1
    ):
        raise f.fail("classifier.config.max_iter", f"must be None or >= 1, got {max_iter!r}")
    param_dtype = config.get("dtype")
    if param_dtype is not None and param_dtype not in _FLOAT_DTYPES:
        raise f.fail(
            "classifier.config.dtype", f"must be None, float32 or float64, got {param_dtype!r}"
        )
    tensor_dtype = f.get(config, "tensor_dtype", "classifier.config.tensor_dtype", str)
    if tensor_dtype not in _FLOAT_DTYPES:
        raise f.fail(
            "classifier.config.tensor_dtype",
            f"must be one of {list(_FLOAT_DTYPES)}, got {tensor_dtype!r}",
        )
    d = f.get(config, "n_features_in", "classifier.config.n_features_in", int)
    estimators = f.get(clf, "estimators", "classifier.estimators", list)
    if not estimators:
        raise f.fail("classifier.estimators", "is empty (one binary classifier per action)")
    _check_against(f, d, len(estimators), domain)
    for a, e in enumerate(estimators):
        base = f"classifier.estimators[{a}]"
        if not isinstance(e, dict):
            raise f.fail(base, f"must be a dict, got {type(e).__name__}")
        sv = f.tensor(e, "support_vectors", f"{base}.support_vectors", (None, d), True)
        n = sv.shape[0]
        f.tensor(e, "dual_coef", f"{base}.dual_coef", (n,), True)
        f.tensor(e, "intercept", f"{base}.intercept", (), True)
        support = f.tensor(e, "support", f"{base}.support", (n,), False)
        if support.numel() and bool((support < 0).any()):
            raise f.fail(f"{base}.support", "holds negative indices")
        is_constant = f.get(e, "is_constant", f"{base}.is_constant", bool)
        if is_constant and n:
            raise f.fail(f"{base}.is_constant", f"is True but there are {n} support vectors")
        n_iter = f.get(e, "n_iter", f"{base}.n_iter", int)
        if n_iter < 0:
            raise f.fail(f"{base}.n_iter", f"must be >= 0, got {n_iter!r}")
        f.number(e, "objective", f"{base}.objective", "finite")


def _check_against(f: _Fields, d: int, n_classes: int, domain: Domain) -> None:
    if d != domain.state_dim:
        raise f.fail(
            "classifier.config.n_features_in",
            f"is {d}, but domain {domain.name!r} has {domain.state_dim}-D states",
        )
    if n_classes != domain.n_actions:
        raise f.fail(
            "classifier.estimators",
            f"has {n_classes} classifiers, but domain {domain.name!r} has "
            f"{domain.n_actions} actions",
        )


def _load_random_grid(
    payload: dict, shown: str, domain: Domain | None, device: Any
) -> RandomGridPolicy:
    """A :class:`RandomGridPolicy` from a file whose header :func:`_check_header` passed."""
    resolution = _Fields(shown).get(payload, "resolution", "resolution", int)
    if resolution < 1:
        raise _Fields(shown).fail("resolution", f"must be an integer >= 1, got {resolution!r}")
    name = payload["domain"]
    try:
        if domain is None:
            if name not in domains_module.available():
                raise ValueError(
                    f"the policy in {shown!r} was made for domain {name!r}, which is not "
                    "registered; pass domain=... to load_policy"
                )
            domain = domains_module.make(
                name,
                device=device,
                dtype=_FLOAT_DTYPES[payload["dtype"]],
                **json.loads(payload["domain_params"]),
            )
        elif name != domain.name:
            raise ValueError(
                f"the policy in {shown!r} was made for domain {name!r}, "
                f"not for the given {domain.name!r}"
            )
        try:
            return RandomGridPolicy.from_table(domain, payload["table"], resolution)
        except ValueError as exc:  # table and resolution disagree: name the file
            raise _Fields(shown).fail("table", f"does not fit the resolution: {exc}") from None
    except (KeyError, TypeError, AttributeError, RuntimeError) as exc:
        raise ValueError(f"{shown!r} is a corrupt policy file: {exc!r}") from exc


def load_policy(
    path: str | os.PathLike, *, domain: Domain | None = None, device: Any = None
) -> SVMPolicy | RandomGridPolicy:
    """Load a policy written by :meth:`SVMPolicy.save` or :meth:`RandomGridPolicy.save`.

    The file is read with ``torch.load(weights_only=True)`` (no code runs), its checksum
    verified, and every field checked (types, shapes, finiteness, ranges, agreement with
    the domain) before anything is built from it.

    Parameters
    ----------
    path : path-like
        The file.
    domain : Domain, optional
        The domain to attach; required for a user-defined domain, otherwise rebuilt from the
        name and parameters stored in the file.
    device : optional
        Where to rebuild a registered domain (default: the CPU). Only without ``domain``.

    Returns
    -------
    SVMPolicy or RandomGridPolicy
        The policy the file holds, on ``domain``.

    Raises
    ------
    FileNotFoundError
        No such file.
    TypeError
        ``path`` is not a path, or ``domain`` is not a :class:`~torchdrcpi.domains.Domain`.
    ValueError
        The file is not a torchdrcpi policy, is damaged or edited (checksum), has another
        format version, or a field is invalid; the message names the file and the field.
    """
    if isinstance(path, bool) or not isinstance(path, str | bytes | os.PathLike):
        raise TypeError(f"path must be a str or os.PathLike, got {type(path).__name__}")
    if domain is not None and not isinstance(domain, Domain):
        raise TypeError(
            f"domain must be a Domain object (or None to rebuild the domain stored in the "
            f"file), got {type(domain).__name__} {domain!r}"
        )
    if domain is not None and device is not None:
        raise ValueError("device is for a domain rebuilt from the file; the given one has its own")
    shown = os.fsdecode(os.fspath(path))
    if os.path.isdir(shown):
        raise ValueError(f"{shown!r} is a directory, not a policy file")
    check_input_file(shown, "policy file")  # a FIFO would block torch.load forever
    try:
        payload = torch.load(shown, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise
    except Exception as exc:  # torch raises several types for corrupt files
        raise ValueError(f"{shown!r} is not a readable torchdrcpi policy: {exc}") from exc
    fields = _Fields(shown)
    _check_header(payload, fields)
    if payload.get("kind") == RANDOM_GRID_KIND:
        return _load_random_grid(payload, shown, domain, device)
    name = payload["domain"]
    if domain is None:
        if name not in domains_module.available():
            raise ValueError(
                f"the policy in {shown!r} was trained on domain {name!r}, which is not "
                "registered; pass domain=... to load_policy"
            )
        params = json.loads(payload["domain_params"])
        try:
            domain = domains_module.make(
                name, device=device, dtype=_FLOAT_DTYPES[payload["dtype"]], **params
            )
        except TypeError as exc:
            raise fields.fail("domain_params", f"are invalid: {exc}") from None
        except ValueError as exc:
            if device is not None and "device" in str(exc):
                raise
            raise fields.fail("domain_params", f"are invalid: {exc}") from None
    elif name != domain.name:
        raise ValueError(
            f"the policy in {shown!r} was trained on domain {name!r}, "
            f"not on the given {domain.name!r}"
        )
    _check_classifier(payload, fields, domain)
    try:
        classifier = OneVsRestSVC.from_dict(payload["classifier"], device=domain.device)
    except (KeyError, TypeError, AttributeError, ValueError, RuntimeError, IndexError) as exc:
        raise ValueError(f"{shown!r} is a corrupt policy file: {exc!r}") from exc
    return SVMPolicy(domain, classifier)
