"""The policy file: format, checksum, writing and the validating loader.

A file holds plain tensors and JSON-able values only, so :func:`load_policy` reads it with
``torch.load(weights_only=True)`` and loading never runs code. Version 2 adds a SHA-256
checksum of the content; version 1 files (no checksum) are still read, with every field
validated.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import math
import os
from typing import TYPE_CHECKING, Any

import torch
from torch import Tensor

from torchdrcpi import domains as domains_module
from torchdrcpi._io import atomic_write, check_input_file, check_output_path, json_object
from torchdrcpi._validate import FLOAT_DTYPES
from torchdrcpi.domains import Domain
from torchdrcpi.svm import KernelSpec, OneVsRestSVC
from torchdrcpi.svm.kernels import KERNELS
from torchdrcpi.svm.solver import check_finite_expansion

if TYPE_CHECKING:
    from torchdrcpi.policies.grid import RandomGridPolicy
    from torchdrcpi.policies.svm import SVMPolicy

__all__ = ["POLICY_FORMAT", "POLICY_FORMAT_VERSION", "READABLE_VERSIONS", "load_policy"]

POLICY_FORMAT = "torchdrcpi.policy"
POLICY_FORMAT_VERSION = 2
READABLE_VERSIONS = (1, 2)
RANDOM_GRID_KIND = "random_grid"


def domain_json(domain: Domain) -> str:
    """The domain's parameters as JSON (a ``ValueError`` naming the domain if they are not)."""
    try:
        return json.dumps(dataclasses.asdict(domain.params))
    except TypeError as exc:
        raise ValueError(
            f"the parameters of domain {domain.name!r} must be JSON-serialisable "
            f"(numbers, strings, lists) to be saved: {exc}"
        ) from exc


def write(path: str | os.PathLike, domain: Domain, head: dict, body: dict) -> None:
    """Write a policy file: the header of ``domain``, ``head`` and ``body`` fields, checksum.

    Atomic (a temporary file in the same folder, flushed, renamed over ``path``).
    """
    check_output_path(path, "policy file")
    payload = {
        "format": POLICY_FORMAT,
        "version": POLICY_FORMAT_VERSION,
        **head,
        "domain": domain.name,
        "domain_params": domain_json(domain),
        "dtype": str(domain.dtype).removeprefix("torch."),
        **body,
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
        if floating and t.dtype not in FLOAT_DTYPES.values():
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
    json_object(f.get(payload, "domain_params", "domain_params", str), "domain_params", f.fail)
    dtype_name = f.get(payload, "dtype", "dtype", str)
    if dtype_name not in FLOAT_DTYPES:
        raise f.fail("dtype", f"must be one of {list(FLOAT_DTYPES)}, got {dtype_name!r}")


def _check_classifier(payload: dict, f: _Fields, domain: Domain) -> None:
    """Validate every field of the classifier of a policy file, against ``domain``."""
    clf = f.get(payload, "classifier", "classifier", dict)
    config = f.get(clf, "config", "classifier.config", dict)
    kernel = f.get(config, "kernel", "classifier.config.kernel", str)
    if kernel not in KERNELS:
        raise f.fail("classifier.config.kernel", f"must be one of {KERNELS}, got {kernel!r}")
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
    if param_dtype is not None and param_dtype not in FLOAT_DTYPES:
        raise f.fail(
            "classifier.config.dtype", f"must be None, float32 or float64, got {param_dtype!r}"
        )
    tensor_dtype = f.get(config, "tensor_dtype", "classifier.config.tensor_dtype", str)
    if tensor_dtype not in FLOAT_DTYPES:
        raise f.fail(
            "classifier.config.tensor_dtype",
            f"must be one of {list(FLOAT_DTYPES)}, got {tensor_dtype!r}",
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
    # The overflow test a fit runs on its training set, on the stored expansion: finite
    # fields can still make every decision value infinite (coef0 = 1e300, degree 1e6).
    try:
        spec = KernelSpec(kernel, config["gamma"], degree, config["coef0"])
    except ValueError as exc:
        raise f.fail("classifier.config", f"describes no valid kernel: {exc}") from None
    for a, e in enumerate(estimators):
        try:
            check_finite_expansion(spec, e["support_vectors"], e["dual_coef"], config["C"])
        except ValueError as exc:
            raise f.fail(f"classifier.estimators[{a}]", f"overflows: {exc}") from None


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
    from torchdrcpi.policies.grid import RandomGridPolicy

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
                name, device=device, dtype=FLOAT_DTYPES[payload["dtype"]], **params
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
        classifier = OneVsRestSVC.from_dict(
            payload["classifier"], device=domain.device, dtype=domain.dtype
        )
    except (KeyError, TypeError, AttributeError, ValueError, RuntimeError, IndexError) as exc:
        raise ValueError(f"{shown!r} is a corrupt policy file: {exc!r}") from exc
    from torchdrcpi.policies.svm import SVMPolicy

    return SVMPolicy(domain, classifier)
