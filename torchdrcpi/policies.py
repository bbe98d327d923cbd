"""Policies: callables from raw states ``[N, d]`` to action indices ``[N]``.

* :class:`RandomGridPolicy` — the seeded random deterministic initial policy π0 (SPEC §5):
  a random action per cell of a regular grid over the scaled box [−1, 1]^d **[choice]**.
* :class:`SVMPolicy` — the classifier policy: states are scaled to [−1, 1]^d by the domain,
  then the one-vs-rest SVM picks argmax_a f_a(s) **[choice: ties and "no positive" resolved
  by the largest decision value]**.

Both work for any ``N`` on the domain's device and dtype. :meth:`SVMPolicy.save` writes plain
tensors and JSON-able values only; :func:`load_policy` reads them back with
``torch.load(weights_only=True)``, so loading a file never runs code.
"""

from __future__ import annotations

import dataclasses
import json
import os
from typing import Any

import torch
from torch import Tensor

from torchdrcpi import domains as domains_module
from torchdrcpi.domains import Domain
from torchdrcpi.svm import OneVsRestSVC

POLICY_FORMAT = "torchdrcpi.policy"
POLICY_FORMAT_VERSION = 1

# Rows of states per decision-function call: bounds the [rows, n_SV] kernel block in memory.
_DECISION_CHUNK_ELEMENTS = 1 << 24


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


class RandomGridPolicy:
    """A random action per cell of a ``resolution``^d grid over the scaled state box.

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
        z = self.domain.scale(states)
        cells = ((z + 1.0) * (0.5 * self.resolution)).long().clamp_(0, self.resolution - 1)
        return self.table[(cells * self._strides).sum(dim=1)]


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

    @property
    def n_support_vectors(self) -> list[int]:
        """Support vectors per action's classifier."""
        return [int(e.support_vectors_.shape[0]) for e in self.classifier.estimators_]

    def decision_function(self, states: Tensor) -> Tensor:
        """``[N, n_actions]`` decision values at raw ``states`` (differentiable)."""
        _check_shape(states, self.domain)
        return self.classifier.decision_function(self.domain.scale(states))

    @torch.no_grad()
    def __call__(self, states: Tensor) -> Tensor:
        _check_shape(states, self.domain)
        n_sv = max(1, sum(self.n_support_vectors))
        chunk = max(1024, _DECISION_CHUNK_ELEMENTS // n_sv)
        if states.shape[0] <= chunk:
            return self.decision_function(states).argmax(dim=1)
        return torch.cat(
            [self.decision_function(part).argmax(dim=1) for part in states.split(chunk)]
        )

    def save(self, path: str | os.PathLike) -> None:
        """Write the policy to ``path`` (plain tensors and JSON; see :func:`load_policy`)."""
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


def load_policy(
    path: str | os.PathLike, *, domain: Domain | None = None, device: Any = None
) -> SVMPolicy:
    """Load a policy written by :meth:`SVMPolicy.save`.

    Parameters
    ----------
    path : path-like
        The file.
    domain : Domain, optional
        The domain to attach; required for a user-defined domain, otherwise rebuilt from the
        name and parameters stored in the file.
    device : optional
        Where to rebuild a registered domain (default: the CPU).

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
