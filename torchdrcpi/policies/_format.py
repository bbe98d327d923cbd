"""The policy file: format, checksum, writing, and the checks of a loaded file's fields.

A file holds plain tensors and JSON-able values only, so
:func:`~torchdrcpi.policies.load_policy` (in ``_load``, which builds the policies) reads it
with ``torch.load(weights_only=True)`` and loading never runs code. Version 2 adds a
SHA-256 checksum of the content; version 1 files (no checksum) are still read, with every
field validated.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import math
import os
from typing import Any

import torch
from torch import Tensor

from torchdrcpi import _validate as v
from torchdrcpi._io import atomic_write, check_output_path, json_object, tensor_problem
from torchdrcpi._validate import FLOAT_DTYPES
from torchdrcpi.domains import Domain
from torchdrcpi.svm import KernelSpec
from torchdrcpi.svm.kernels import KERNELS
from torchdrcpi.svm.solver import check_finite_expansion

__all__ = ["POLICY_FORMAT", "POLICY_FORMAT_VERSION", "READABLE_VERSIONS"]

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
        for item in value:
            _feed(h, item)
        h.update(b"]")
    elif isinstance(value, Tensor):
        t = value.detach().cpu().contiguous()
        h.update(f"T{t.dtype}{list(t.shape)}".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    else:
        h.update(f"{type(value).__name__}:{value!r};".encode())


def _checksum(payload: dict[str, Any]) -> str:
    h = hashlib.sha256()
    _feed(h, {k: x for k, x in payload.items() if k != "checksum"})
    return h.hexdigest()


class Fields:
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
        x = self.get(data, key, field, (int, float))
        ok = _is_finite(x) and (x > 0 if rule == "> 0" else x >= 0 if rule == ">= 0" else True)
        if not ok:
            raise self.fail(field, f"must be a finite number {rule}, got {x!r}")
        return x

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


def _is_finite(x: float) -> bool:
    """Whether ``x`` is finite; an int beyond the float range (10**400) is not."""
    try:
        return math.isfinite(x)
    except OverflowError:
        return False


# Deeper than any policy file (payload, classifier, estimators, one estimator, a field).
_MAX_DEPTH = 16


def check_plain(payload: dict, f: Fields) -> None:
    """Refuse, before the checksum reads them, tensors no policy holds (sparse, meta) and
    nesting deeper than any policy file's; the message names the field."""
    stack: list[tuple[str, Any, int]] = [(str(k), x, 1) for k, x in payload.items()]
    while stack:
        field, value, depth = stack.pop()
        if isinstance(value, Tensor):
            problem = tensor_problem(value)
            if problem:
                raise f.fail(field, problem)
        elif isinstance(value, dict | list | tuple):
            if depth >= _MAX_DEPTH:
                raise f.fail(field, f"nests deeper than {_MAX_DEPTH} levels")
            items = value.items() if isinstance(value, dict) else enumerate(value)
            for k, x in items:
                sub = f"{field}[{k}]" if not isinstance(value, dict) else f"{field}.{k}"
                stack.append((sub, x, depth + 1))


def _names(types: type | tuple) -> str:
    types = types if isinstance(types, tuple) else (types,)
    return " or ".join(t.__name__ for t in types)


def check_header(payload: Any, f: Fields) -> None:
    """Validate the fields of a policy file that describe it and its domain."""
    if not isinstance(payload, dict) or payload.get("format") != POLICY_FORMAT:
        raise ValueError(f"{f.path!r} is not a torchdrcpi policy file")
    version = payload.get("version")
    if isinstance(version, bool) or version not in READABLE_VERSIONS:
        raise ValueError(
            f"{f.path!r} has policy format version {version!r}; this torchdrcpi reads "
            f"versions {list(READABLE_VERSIONS)}"
        )
    check_plain(payload, f)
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


def check_classifier(payload: dict, f: Fields, domain: Domain) -> None:
    """Validate every field of the classifier of a policy file, against ``domain``.

    Parameters
    ----------
    payload : dict
        The file's content (its header checked by :func:`check_header`).
    f : Fields
        The checks, naming the file.
    domain : Domain
        The domain the policy is loaded on.

    Raises
    ------
    ValueError
        A field is missing or invalid, or does not fit ``domain``; the message names it.
    """
    clf = f.get(payload, "classifier", "classifier", dict)
    config = f.get(clf, "config", "classifier.config", dict)
    kernel, degree = _check_config(config, f)
    d = f.get(config, "n_features_in", "classifier.config.n_features_in", int)
    estimators = f.get(clf, "estimators", "classifier.estimators", list)
    if not estimators:
        raise f.fail("classifier.estimators", "is empty (one binary classifier per action)")
    _check_against(f, d, len(estimators), domain)
    for a, e in enumerate(estimators):
        _check_estimator(e, f"classifier.estimators[{a}]", d, f)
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


def _check_config(config: dict, f: Fields) -> tuple[str, int]:
    """The classifier's settings; returns its kernel and degree."""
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
    if max_iter is not None:
        try:
            v.positive_int(max_iter, "classifier.config.max_iter", high=None)
        except v.InvalidArgument:
            raise f.fail(
                "classifier.config.max_iter", f"must be None or >= 1, got {max_iter!r}"
            ) from None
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
    return kernel, degree


def _check_estimator(e: Any, base: str, d: int, f: Fields) -> None:
    """One binary classifier of the file: its expansion's tensors and its counts."""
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


def _check_against(f: Fields, d: int, n_classes: int, domain: Domain) -> None:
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
