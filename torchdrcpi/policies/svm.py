"""The classifier policy: states scaled to [−1, 1]^d, then argmax_a f_a of a one-vs-rest SVM."""

from __future__ import annotations

import os
from collections.abc import Callable, Hashable, Sequence
from typing import TYPE_CHECKING, Any

import torch
from torch import Tensor

from torchdrcpi import _validate as v
from torchdrcpi.domains import Domain
from torchdrcpi.policies import _format
from torchdrcpi.policies.base import Policy, check_states
from torchdrcpi.policies.batch import KernelActor, kernel_key
from torchdrcpi.svm import OneVsRestSVC

if TYPE_CHECKING:
    from torchdrcpi.policies._numpy import NumpyActor

__all__ = ["SVMPolicy"]


class SVMPolicy(Policy):
    """The one-vs-rest SVM policy: action = argmax_a f_a(scale(s)).

    Ties and "no positive" are resolved by the largest decision value **[choice]**.

    Parameters
    ----------
    domain : Domain
        Scales raw states to [−1, 1]^d.
    classifier : OneVsRestSVC
        Fitted on scaled states, one binary problem per action.
    """

    def __init__(self, domain: Domain, classifier: OneVsRestSVC) -> None:
        v.instance(domain, "domain", Domain)
        v.instance(classifier, "classifier", OneVsRestSVC)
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
        self._kernel_actor: KernelActor | None = None

    @property
    def n_support_vectors(self) -> list[int]:
        """Support vectors per action's classifier."""
        return [int(e.support_vectors_.shape[0]) for e in self.classifier.estimators_]

    def _describe(self) -> dict[str, Any]:
        return {"kernel": self.classifier.kernel, "support_vectors": self.n_support_vectors}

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
        check_states(states, self.domain)
        return self.classifier.decision_function(self.domain.scale(states))

    @torch.no_grad()
    def __call__(self, states: Tensor) -> Tensor:
        check_states(states, self.domain)
        return self._actor()(states)

    def _actor(self) -> Callable[[Tensor], Tensor]:
        """The fast path: actions without the per-call checks (see :class:`Policy`)."""
        if self._kernel_actor is None:
            self._kernel_actor = KernelActor([self])
        return self._kernel_actor

    def _numpy_actor(self) -> NumpyActor | None:
        """The NumPy actor (:func:`torchdrcpi.policies._numpy.kernel_actor`); None for a
        subclass that acts otherwise (its own ``__call__``)."""
        if type(self).__call__ is not SVMPolicy.__call__:
            return None
        from torchdrcpi.policies._numpy import kernel_actor

        return kernel_actor(self)

    def _batch_key(self) -> Hashable:
        return kernel_key(self)

    @classmethod
    def _batched_actor(cls, policies: Sequence[Policy]) -> Callable[[Tensor], Tensor]:
        return KernelActor(policies)

    def save(self, path: str | os.PathLike) -> None:
        """Write the policy to ``path`` (plain tensors and JSON; see ``load_policy``).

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
        _format.write(path, self.domain, {}, {"classifier": self.classifier.to_dict()})
