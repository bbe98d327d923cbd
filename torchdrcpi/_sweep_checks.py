"""A sweep's arguments, checked before any run starts or any record is written: its jobs
and the :func:`~torchdrcpi.fit` parameters they share."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from torchdrcpi import _validate as v
from torchdrcpi import domains
from torchdrcpi._batching import estimate_memory
from torchdrcpi._limits import check_memory
from torchdrcpi._records_file import Job
from torchdrcpi._validate import FLOAT_DTYPES
from torchdrcpi.config import ALGORITHMS, KERNELS
from torchdrcpi.presets import resolve_config

__all__ = ["check_jobs", "check_params", "recordable_params"]


def check_jobs(jobs: Sequence[Job]) -> list[Job]:
    """``jobs`` checked one by one before anything runs or is written, seeds as ``int``.

    Parameters
    ----------
    jobs : sequence of Job
        The runs of a sweep.

    Returns
    -------
    list of Job
        The same jobs; a NumPy integer seed becomes a Python ``int`` (records are JSON).

    Raises
    ------
    TypeError
        ``jobs`` is not a sequence of :class:`Job`.
    ValueError
        A job names an unknown domain, kernel or algorithm, or its seed is not an integer
        >= 0 (a record of it would make the records file unreadable); the message names
        the job (``jobs[i].seed``) and what is allowed.
    """
    if isinstance(jobs, str | bytes) or not isinstance(jobs, Sequence):
        raise TypeError(
            f"jobs must be a sequence of Job (see make_jobs), got {type(jobs).__name__}"
        )
    bad = next((j for j in jobs if not isinstance(j, Job)), None)
    if bad is not None:
        raise TypeError(
            f"jobs must be a sequence of Job (see make_jobs), got an item {bad!r} of type "
            f"{type(bad).__name__}"
        )
    checked = []
    for i, job in enumerate(jobs):
        for name, allowed in (
            ("domain", tuple(domains.available())),
            ("kernel", KERNELS),
            ("algorithm", ALGORITHMS),
        ):
            value = getattr(job, name)
            if not isinstance(value, str) or value not in allowed:
                raise ValueError(f"jobs[{i}].{name} must be one of {allowed}, got {value!r}")
        seed = v.seed(job.seed, f"jobs[{i}].seed")
        checked.append(job if type(job.seed) is int else dataclasses.replace(job, seed=seed))
    return checked


def recordable_params(params: dict[str, Any] | None) -> dict[str, Any]:
    """``params`` as every record will hold them (JSON), checked before anything runs.

    A ``torch.device`` becomes its name and a numpy scalar its Python value (``fit`` takes
    both); anything else JSON cannot hold as given is refused, naming the parameter.

    Parameters
    ----------
    params : dict or None
        :func:`torchdrcpi.fit` keyword parameters shared by every run.

    Returns
    -------
    dict
        A new dict; ``{}`` for None.

    Raises
    ------
    TypeError
        ``params`` is not a dict, or a value JSON cannot hold (the message names it).
    """
    if params is None:
        return {}
    if not isinstance(params, dict):
        raise TypeError(f"params must be a dict, got {type(params).__name__}")
    out = {}
    for name, value in params.items():
        if isinstance(value, torch.device):
            value = str(value)
        elif isinstance(value, np.generic):
            value = value.item()
        try:
            same = json.loads(json.dumps(value)) == value
        except (TypeError, ValueError):
            same = False
        if not same:
            raise TypeError(
                f"params[{name!r}] = {value!r} cannot be recorded as JSON (every run's record "
                "holds its params); give a number, string, bool, None, or a list or dict of them"
            )
        out[name] = value
    return out


def check_params(jobs: Sequence[Job], params: dict[str, Any], local: bool = True) -> None:
    """Raise ``ValueError`` before anything runs if ``params`` are invalid for any job.

    Checks the names and values of the parameters, the device, and the memory estimate of
    each (domain, kernel, algorithm) against the memory the device has.

    Parameters
    ----------
    jobs : sequence of Job
        The runs to check.
    params : dict
        :func:`torchdrcpi.fit` keyword parameters shared by every run.
    local : bool
        The runs use this machine: check the device and the memory here too (a Ray
        sweep's runs use the cluster's nodes, whose devices this machine need not have).
    """
    if not isinstance(params, dict):
        raise TypeError(f"params must be a dict, got {type(params).__name__}")
    reserved = sorted(set(params) & {"domain", "algorithm", "kernel", "seed", "progress"})
    if reserved:
        raise ValueError(f"params must not set {reserved}: every job sets them itself")
    rest = {k: v for k, v in params.items() if k not in ("dtype", "device")}
    if "dtype" in params and params["dtype"] not in FLOAT_DTYPES:
        raise ValueError(f"dtype must be one of {tuple(FLOAT_DTYPES)}, got {params['dtype']!r}")
    dtype = FLOAT_DTYPES[params["dtype"]] if "dtype" in params else None
    for domain, kernel in sorted({(j.domain, j.kernel) for j in jobs}):
        dom = domains.make(domain, device=params.get("device") if local else None, dtype=dtype)
        for algorithm in sorted({j.algorithm for j in jobs}):
            config = resolve_config(domain, algorithm, kernel, rest)
            if local:
                check_memory(estimate_memory(dom, config), dom.device)
