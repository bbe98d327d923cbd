"""Several policies acting in one batch: :class:`PolicySet` and the SVM policies' actor.

:class:`KernelActor` is the hot path of every rollout and evaluation step of an SVM
policy: the scaling to [−1, 1]^d is folded into one multiply-add and the kernel
expansion (:class:`~torchdrcpi.svm.kernels.StackedExpansion`) serves one policy or the
``P`` candidates of an iteration in one batched product.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Sequence
from typing import Any

import torch
from torch import Tensor

from torchdrcpi.policies.base import as_actor

__all__ = ["KernelActor", "PolicySet", "kernel_key"]

# Rows of states per kernel block: the [rows, n_SV] block is built, exponentiated and
# contracted in about 2 MiB, so it stays in a core's cache between those passes; a 128 MiB
# block made each pass a trip to memory and the rollouts 2-3x slower (docs/performance.md).
# Batches up to 1024 rows per policy stay one block: they are bound by the cost per
# operation, and their step is recorded with the policy inside only while it is one block.
_DECISION_BLOCK_BYTES = 1 << 21
_MIN_BLOCK_ROWS = 1024


def kernel_key(policy: Any) -> tuple[Any, ...]:
    """What SVM policies must share to act through one :class:`KernelActor`.

    The kernel and its parameters, the evaluation form (feature map or kernel), the dtype
    and device, and the domain's **state box** (it gives the scaling, folded into the
    actor once for all members), action count and state dimension — not the domain's name:
    two domains of one name with different boxes scale states differently.

    Parameters
    ----------
    policy : SVMPolicy

    Returns
    -------
    tuple
    """
    c, dom = policy.classifier, policy.domain
    spec = c._kernel_params()
    n_sv = int(c.support_vectors_.shape[0])
    return (
        spec,
        spec.uses_features(n_sv, int(c.n_features_in_)),
        c.intercept_.dtype,
        str(c.intercept_.device),
        dom.dtype,
        tuple(dom.state_low.tolist()),
        tuple(dom.state_high.tolist()),
        int(dom.n_actions),
        int(dom.state_dim),
    )


class KernelActor:
    """argmax_a f_a(scale(s)) for one SVM policy, or for several in one batched expansion.

    With ``P`` policies (the candidates of an iteration, evaluated together) the states
    come in ``P`` equal blocks, block ``j`` following policy ``j``. Decision values equal
    :meth:`SVMPolicy.decision_function` up to rounding, and a policy gets the same numbers
    alone and batched.

    Parameters
    ----------
    policies : sequence of SVMPolicy
        Members with equal :func:`kernel_key`.
    """

    def __init__(self, policies: Sequence[Any]) -> None:
        first = policies[0]
        key = kernel_key(first)
        if any(kernel_key(p) != key for p in policies[1:]):
            raise ValueError(
                "policies batched in one kernel expansion must share the kernel, its "
                "parameters, the dtype and the domain's state box and actions"
            )
        # here, not at the top: the engine imports this module for PolicySet, and simulating
        # a policy that is not an SVM needs no classifier code
        from torchdrcpi.svm.kernels import StackedExpansion

        clf0 = first.classifier
        dom = first.domain
        # the classifier's dtype may differ from the domain's (a float64 file loaded for a
        # float32 domain): the policy computes in the classifier's
        self.dtype = dtype = clf0.intercept_.dtype
        span = (dom.state_high - dom.state_low).to(dtype)
        self.a = 2.0 / span  # scale(s) = a * s + b
        self.b = -2.0 * dom.state_low.to(dtype) / span - 1.0
        self.n_actions = dom.n_actions
        self.n_policies = P = len(policies)
        self.expansion = StackedExpansion(
            clf0._kernel_params(),
            [p.classifier.support_vectors_ for p in policies],
            [p.classifier.coef_matrix_ for p in policies],
            [p.classifier.intercept_ for p in policies],
            features=key[1],
        )
        self.n_sv = S = self.expansion.n_sv
        # Rows per kernel block (see _DECISION_BLOCK_BYTES): larger batches are cut.
        elements = _DECISION_BLOCK_BYTES // dtype.itemsize
        self.chunk = max(_MIN_BLOCK_ROWS, elements // max(1, S * P))
        self.recordable_rows = self.chunk * P  # beyond it, __call__ branches on the size

    def decision(self, states: Tensor) -> Tensor:
        """``[P, n, n_actions]`` decision values, block ``j`` of ``states`` under policy j.

        Parameters
        ----------
        states : Tensor
            ``[P * n, d]`` raw states.

        Returns
        -------
        Tensor
        """
        if states.dtype != self.dtype:
            states = states.to(self.dtype)
        z = torch.addcmul(self.b, states, self.a).view(self.n_policies, -1, states.shape[1])
        return self.expansion(z)

    def _act_block(self, states: Tensor) -> Tensor:
        return self.decision(states).argmax(dim=2).reshape(-1)

    def __call__(self, states: Tensor) -> Tensor:
        P = self.n_policies
        if states.shape[0] <= self.recordable_rows:  # one block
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


class PolicySet:
    """Several policies simulated in one batch of equal blocks of episodes.

    Policy ``j`` drives rows ``j·n, …, (j+1)·n − 1`` of the batch. Policies that can act
    together (SVM policies with one kernel and state box) are evaluated in one batched
    kernel expansion (their own support vectors only); any other policy is called on its
    own rows.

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

    def __repr__(self) -> str:
        return f"PolicySet({self.policies!r})"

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
        groups: dict[tuple[Any, Hashable], list[int]] = {}
        parts: list[tuple[Callable, list[int]]] = []
        for j, p in enumerate(self.policies):
            key = getattr(p, "_batch_key", lambda: None)()
            if key is not None:
                groups.setdefault((type(p), key), []).append(j)
            else:
                parts.append((as_actor(p), [j]))
        for (cls, _), members in groups.items():
            parts.insert(0, (cls._batched_actor([self.policies[j] for j in members]), members))
        P = len(self.policies)
        if len(parts) == 1:
            only = parts[0][0]

            def single(states: Tensor) -> Tensor:
                return only(states)

            single.recordable_rows = getattr(only, "recordable_rows", 0)  # type: ignore[attr-defined]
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

        rows_each = (getattr(actor, "recordable_rows", 0) for actor, _ in parts)
        act.recordable_rows = min(rows_each)  # type: ignore[attr-defined]
        return act
