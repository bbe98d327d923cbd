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
import json
import math
import os
from collections.abc import Callable, Sequence
from typing import Any, Protocol, runtime_checkable

import torch
from torch import Tensor

from torchdrcpi import domains as domains_module
from torchdrcpi.domains import Domain
from torchdrcpi.svm import OneVsRestSVC
from torchdrcpi.svm.kernels import polynomial_features

POLICY_FORMAT = "torchdrcpi.policy"
POLICY_FORMAT_VERSION = 1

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
    # Shape and device only: a full finiteness check would cost a host sync per step.
    if not isinstance(states, Tensor) or states.ndim != 2 or states.shape[1] != domain.state_dim:
        got = tuple(states.shape) if isinstance(states, Tensor) else type(states).__name__
        raise ValueError(
            f"states must be a tensor of shape [N, {domain.state_dim}] "
            f"({', '.join(domain.state_names)}), got {got}"
        )
    if states.device != domain.device:
        raise ValueError(f"states are on {states.device}, the policy's domain on {domain.device}")


def _act_one(policy: Callable[[Tensor], Tensor], domain: Domain, observation: Any) -> int:
    """The action index ``policy`` takes in one state given as a sequence or array."""
    state = torch.as_tensor(observation, dtype=domain.dtype, device=domain.device)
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
        if int(resolution) < 1:
            raise ValueError(f"resolution must be >= 1, got {resolution}")
        self.domain = domain
        self.resolution = int(resolution)
        g = torch.Generator().manual_seed(int(seed))
        n_cells = self.resolution**domain.state_dim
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

        :func:`load_policy` reads it back; the loaded policy takes the same actions.

        Parameters
        ----------
        path : path-like
            The file to write.
        """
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
        torch.save(payload, path)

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

        Parameters
        ----------
        path : path-like
            The file to write.
        """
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
        torch.save(payload, path)


def _kernel_key(policy: SVMPolicy) -> tuple:
    c = policy.classifier
    return (c.kernel, float(c.gamma), int(c.degree), float(c.coef0), policy.domain.name)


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
        span = dom.state_high - dom.state_low
        self.a = 2.0 / span  # scale(s) = a * s + b
        self.b = -2.0 * dom.state_low / span - 1.0
        self.n_actions = A = dom.n_actions
        self.n_policies = P = len(policies)
        d = dom.state_dim
        dtype, device = clf0.intercept_.dtype, clf0.intercept_.device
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
        self.sv_sq = (sv * sv).sum(2)[:, None, :]  # [P, 1, S]
        self.W = W
        self.primal = None
        if self.kernel == "poly" and S:
            deg = self.degree
            if self.gamma > 0 and self.coef0 >= 0 and math.comb(d + deg, deg) * (deg + 1) < S:
                # f = φ(z)ᵀ (Σ_j c_j φ(sv_j)) + b: rank·(degree + 1) per state, not S·(d + 2)
                feats = polynomial_features(sv, self.gamma, self.coef0, deg)  # [P, S, F]
                self.primal = feats.transpose(1, 2) @ W  # [P, F, A]
        # Rows per kernel block: bounds its memory for large rollout batches.
        self.chunk = max(1024, _DECISION_CHUNK_ELEMENTS // max(1, S * P))
        self.recordable_rows = self.chunk * P  # beyond it, __call__ branches on the size

    def decision(self, states: Tensor) -> Tensor:
        """``[P, n, n_actions]`` decision values, block ``j`` of ``states`` under policy j."""
        P = self.n_policies
        z = torch.addcmul(self.b, states, self.a).view(P, -1, states.shape[1])
        if self.n_sv == 0:
            return self.intercept.expand(P, z.shape[1], self.n_actions)
        if self.primal is not None:
            feats = polynomial_features(z, self.gamma, self.coef0, self.degree)
            return torch.baddbmm(self.intercept, feats, self.primal)
        if self.kernel == "rbf":
            # exp(-γ ‖z − sv‖²) with ‖z − sv‖² = ‖sv‖² − 2 z·sv + ‖z‖², clamped at 0
            G = torch.baddbmm(self.sv_sq, z, self.sv_t, alpha=-2.0)
            G.add_((z * z).sum(2, keepdim=True)).clamp_min_(0.0).mul_(-self.gamma).exp_()
        else:
            G = torch.bmm(z, self.sv_t).mul_(self.gamma).add_(self.coef0).pow_(self.degree)
        return torch.baddbmm(self.intercept, G, self.W)

    def _act_block(self, states: Tensor) -> Tensor:
        return self.decision(states).argmax(dim=2).reshape(-1)

    def __call__(self, states: Tensor) -> Tensor:
        if states.shape[0] <= self.chunk * self.n_policies:
            return self._act_block(states)
        if self.n_policies > 1:  # only rollouts are this large, and they use one policy
            raise ValueError("a batch of several policies is limited to their chunk size")
        return torch.cat([self._act_block(part) for part in states.split(self.chunk)])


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


def _load_random_grid(
    payload: dict, path: str | os.PathLike, domain: Domain | None, device: Any
) -> RandomGridPolicy:
    try:
        if domain is None:
            name = payload["domain"]
            if name not in domains_module.available():
                raise ValueError(
                    f"the policy was trained on domain {name!r}, which is not registered; "
                    "pass domain=... to load_policy"
                )
            domain = domains_module.make(
                name,
                device=device,
                dtype=getattr(torch, payload["dtype"]),
                **json.loads(payload["domain_params"]),
            )
        elif payload["domain"] != domain.name:
            raise ValueError(
                f"the policy was made for domain {payload['domain']!r}, "
                f"not for the given {domain.name!r}"
            )
        return RandomGridPolicy.from_table(domain, payload["table"], payload["resolution"])
    except (KeyError, TypeError, AttributeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{os.fspath(path)!r} is a corrupt policy file: {exc!r}") from exc


def load_policy(
    path: str | os.PathLike, *, domain: Domain | None = None, device: Any = None
) -> SVMPolicy | RandomGridPolicy:
    """Load a policy written by :meth:`SVMPolicy.save` or :meth:`RandomGridPolicy.save`.

    Parameters
    ----------
    path : path-like
        The file.
    domain : Domain, optional
        The domain to attach; required for a user-defined domain, otherwise rebuilt from the
        name and parameters stored in the file.
    device : optional
        Where to rebuild a registered domain (default: the CPU).

    Returns
    -------
    SVMPolicy or RandomGridPolicy
        The policy the file holds, on ``domain``.

    Raises
    ------
    ValueError
        If the file is not a torchdrcpi policy, is corrupt, or has another format version.
    """
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise
    except Exception as exc:  # torch raises several types for corrupt files
        raise ValueError(f"{os.fspath(path)!r} is not a readable torchdrcpi policy: {exc}") from exc
    if not isinstance(payload, dict) or payload.get("format") != POLICY_FORMAT:
        raise ValueError(f"{os.fspath(path)!r} is not a torchdrcpi policy file")
    if payload.get("version") != POLICY_FORMAT_VERSION:
        raise ValueError(
            f"{os.fspath(path)!r} has policy format version {payload.get('version')!r}; "
            f"this torchdrcpi reads version {POLICY_FORMAT_VERSION}"
        )
    if payload.get("kind") == RANDOM_GRID_KIND:
        return _load_random_grid(payload, path, domain, device)
    try:
        if domain is None:
            name = payload["domain"]
            if name not in domains_module.available():
                raise ValueError(
                    f"the policy was trained on domain {name!r}, which is not registered; "
                    "pass domain=... to load_policy"
                )
            params = json.loads(payload["domain_params"])
            domain = domains_module.make(
                name, device=device, dtype=getattr(torch, payload["dtype"]), **params
            )
        elif payload["domain"] != domain.name:
            raise ValueError(
                f"the policy was trained on domain {payload['domain']!r}, "
                f"not on the given {domain.name!r}"
            )
        classifier = OneVsRestSVC.from_dict(payload["classifier"], device=domain.device)
    except (KeyError, TypeError, AttributeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{os.fspath(path)!r} is a corrupt policy file: {exc!r}") from exc
    if classifier.n_features_in_ != domain.state_dim:
        raise ValueError(
            f"the policy expects {classifier.n_features_in_}-D states, "
            f"domain {domain.name!r} has {domain.state_dim}"
        )
    return SVMPolicy(domain, classifier)
