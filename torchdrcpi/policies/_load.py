"""The policy loader: a policy file, checked field by field, back to its policy.

:mod:`~torchdrcpi.policies._format` holds the format and the checks of its fields and knows
no policy class; this module builds the policies it describes.
"""

from __future__ import annotations

import json
import os
from typing import Any

from torchdrcpi import domains as domains_module
from torchdrcpi._io import check_path_argument, load_payload
from torchdrcpi._validate import FLOAT_DTYPES
from torchdrcpi.domains import Domain
from torchdrcpi.policies import _format
from torchdrcpi.policies.grid import RandomGridPolicy
from torchdrcpi.policies.svm import SVMPolicy
from torchdrcpi.svm import OneVsRestSVC

__all__ = ["load_policy"]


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
        name and parameters stored in the file. The policy computes on its device and in
        its dtype (a float32 file given a float64 domain is converted, and back).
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
    check_path_argument(path)
    _check_domain_argument(domain, device)
    shown, payload = load_payload(path, "policy file", "policy")
    fields = _format.Fields(shown)
    _format.check_header(payload, fields)
    if payload.get("kind") == _format.RANDOM_GRID_KIND:
        return _load_random_grid(payload, shown, domain, device)
    return _load_svm(payload, fields, domain, device)


def _check_domain_argument(domain: Any, device: Any) -> None:
    """``domain`` and ``device`` as :func:`load_policy` takes them (before any reading)."""
    if domain is not None and not isinstance(domain, Domain):
        raise TypeError(
            f"domain must be a Domain object (or None to rebuild the domain stored in the "
            f"file), got {type(domain).__name__} {domain!r}"
        )
    if domain is not None and device is not None:
        raise ValueError("device is for a domain rebuilt from the file; the given one has its own")


def _load_svm(
    payload: dict, fields: _format.Fields, domain: Domain | None, device: Any
) -> SVMPolicy:
    """An :class:`SVMPolicy` from a file whose header :func:`_format.check_header` passed."""
    shown = fields.path
    name = payload["domain"]
    if domain is None:
        domain = _rebuild_domain(payload, fields, device)
    elif name != domain.name:
        raise ValueError(
            f"the policy in {shown!r} was trained on domain {name!r}, "
            f"not on the given {domain.name!r}"
        )
    _format.check_classifier(payload, fields, domain)
    try:
        classifier = OneVsRestSVC.from_dict(
            payload["classifier"], device=domain.device, dtype=domain.dtype
        )
    except (KeyError, TypeError, AttributeError, ValueError, RuntimeError, IndexError) as exc:
        raise ValueError(f"{shown!r} is a corrupt policy file: {exc!r}") from exc
    return SVMPolicy(domain, classifier)


def _rebuild_domain(payload: dict, fields: _format.Fields, device: Any) -> Domain:
    """The registered domain an SVM policy file names, with its stored parameters."""
    name = payload["domain"]
    if name not in domains_module.available():
        raise ValueError(
            f"the policy in {fields.path!r} was trained on domain {name!r}, which is not "
            "registered; pass domain=... to load_policy"
        )
    params = json.loads(payload["domain_params"])
    try:
        return domains_module.make(
            name, device=device, dtype=FLOAT_DTYPES[payload["dtype"]], **params
        )
    except TypeError as exc:
        raise fields.fail("domain_params", f"are invalid: {exc}") from None
    except ValueError as exc:
        if device is not None and "device" in str(exc):
            raise
        raise fields.fail("domain_params", f"are invalid: {exc}") from None


def _load_random_grid(
    payload: dict, shown: str, domain: Domain | None, device: Any
) -> RandomGridPolicy:
    """A :class:`RandomGridPolicy` from a file whose header :func:`_format.check_header`
    passed."""
    fields = _format.Fields(shown)
    resolution = fields.get(payload, "resolution", "resolution", int)
    if resolution < 1:
        raise fields.fail("resolution", f"must be an integer >= 1, got {resolution!r}")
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
                dtype=FLOAT_DTYPES[payload["dtype"]],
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
            raise fields.fail("table", f"does not fit the resolution: {exc}") from None
    except (KeyError, TypeError, AttributeError, RuntimeError) as exc:
        raise ValueError(f"{shown!r} is a corrupt policy file: {exc!r}") from exc
