"""Result files: a whole :class:`~torchdrcpi.FitResult` saved and loaded without refitting.

This module is the codec: :func:`save_result` reads the fields of the result it is given,
and :func:`read_result` returns the fields of the result a file holds;
:mod:`torchdrcpi.result` builds the :class:`~torchdrcpi.FitResult` (this module imports
neither it nor :mod:`torchdrcpi.api`).

A result file is a ``torch.save`` dict of plain data only: JSON text for the numbers and
names, named tensors for the probe states and boundary projections, and policy files (as
:meth:`~torchdrcpi.SVMPolicy.save` writes them, as bytes) for the final policy and every
accepted candidate. It carries a SHA-256 checksum over all of it. Loading reads it with
``torch.load(weights_only=True)`` (no code runs), verifies the checksum, then checks every
field (types, ranges, shapes) before anything is built; the policies go through
:func:`~torchdrcpi.load_policy`'s own checks.

The candidates of attempts that were *not* accepted are not stored (they are never the
policy of any iteration); after loading, their ``candidate`` is None. Everything
:meth:`~torchdrcpi.FitResult.plot`, :meth:`~torchdrcpi.FitResult.plot_learning_curve` and
:meth:`~torchdrcpi.FitResult.summary` read is stored.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import math
import os
import tempfile
from typing import Any

import torch
from torch import Tensor

from torchdrcpi import _validate as v
from torchdrcpi._io import (
    atomic_write,
    check_format_version,
    check_output_path,
    check_path_argument,
    json_object,
    load_payload,
    tensor_problem,
)
from torchdrcpi._validate import FLOAT_DTYPES
from torchdrcpi.boundary import BoundaryProjections
from torchdrcpi.config import Config
from torchdrcpi.domains import Domain, gym_ids
from torchdrcpi.evaluation import Evaluation
from torchdrcpi.policies import load_policy
from torchdrcpi.records import AttemptRecord, WorkCount

RESULT_FORMAT = "torchdrcpi-result"
RESULT_FORMAT_VERSION = 1
_EVALUATIONS = ("evaluation", "evaluation_noise_free", "initial_evaluation")
_COUNTS = ("seed", "iterations", "attempts", "rollouts", "simulation_steps", "evaluation_steps")
_BOUNDARY_TENSORS = ("actions", "support_vectors", "projections", "normals", "spreads")
_BOUNDARY_COUNTS = ("n_attempted", "n_not_converged", "n_outside")


def _policy_bytes(policy: Any, folder: str) -> Tensor:
    """The policy's own file format, as a uint8 tensor (validated again on loading)."""
    path = os.path.join(folder, "policy.pt")
    policy.save(path)
    with open(path, "rb") as f:
        data = f.read()
    return torch.frombuffer(bytearray(data), dtype=torch.uint8).clone()


def _evaluation_dict(e: Any) -> dict[str, Any] | None:
    return None if e is None else dataclasses.asdict(e)


def _checksum(meta: str, tensors: dict[str, Tensor], policies: dict[str, Tensor]) -> str:
    h = hashlib.sha256(meta.encode("utf-8"))
    for group, items in (("t", tensors), ("p", policies)):
        for name in sorted(items):
            t = items[name].detach().cpu().contiguous()
            h.update(f"|{group}:{name}:{t.dtype}:{list(t.shape)}|".encode())
            if t.numel():
                h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    return h.hexdigest()


def save_result(result: Any, path: str | os.PathLike) -> None:
    """Write ``result`` to ``path`` atomically; :func:`read_result` reads it back.

    Parameters
    ----------
    result : FitResult
        What :func:`torchdrcpi.fit` returned (its fields are read by name).
    path : str or os.PathLike
        The file; its folder must exist.

    Raises
    ------
    TypeError, ValueError
        ``path`` cannot be written, or the domain's parameters are not JSON-serialisable.
    OSError
        The write failed (a previous file at ``path`` is untouched).
    """
    check_output_path(path, "result file")
    tensors: dict[str, Tensor] = {}
    policies: dict[str, Tensor] = {}
    history = []
    with tempfile.TemporaryDirectory(prefix="torchdrcpi-result-") as folder:
        policies["policy"] = _policy_bytes(result.policy, folder)
        for i, r in enumerate(result.history):
            tensors[f"history.{i}.probe_states"] = r.probe_states.detach().cpu()
            entry: dict[str, Any] = {
                "iteration": r.iteration,
                "attempt": r.attempt,
                "probe_kind": r.probe_kind,
                "training_sizes": [list(p) for p in r.training_sizes],
                "support_vectors": list(r.support_vectors),
                "evaluation": _evaluation_dict(r.evaluation),
                "accepted": r.accepted,
                "rollouts": r.rollouts,
                "simulation_steps": r.simulation_steps,
                "evaluation_steps": r.evaluation_steps,
                "seconds": r.seconds,
                "boundary": None,
                "candidate": False,
                "rejected_at": r.rejected_at,
            }
            b = r.boundary
            if b is not None:
                entry["boundary"] = {k: int(getattr(b, k)) for k in _BOUNDARY_COUNTS}
                for k in _BOUNDARY_TENSORS:
                    tensors[f"history.{i}.boundary.{k}"] = getattr(b, k).detach().cpu()
            if r.accepted and r.candidate is not None:  # the policy of an iteration
                policies[f"candidate.{i}"] = _policy_bytes(r.candidate, folder)
                entry["candidate"] = True
            history.append(entry)
    meta = {
        "domain": result.domain.name,
        "config": dataclasses.asdict(result.config),
        **{k: int(getattr(result, k)) for k in _COUNTS},
        "wall_time_s": float(result.wall_time_s),
        "stopped_by": result.stopped_by,
        "speculative": dataclasses.asdict(result.speculative),
        **{k: _evaluation_dict(getattr(result, k)) for k in _EVALUATIONS},
        # several runs (Config.best_of): which was kept, every run's score, the others' work
        "runs": {
            "kept": int(result.kept_run),
            "selection": [_evaluation_dict(e) for e in result.run_selection],
            "other_runs": dataclasses.asdict(result.other_runs),
        },
        "history": history,
        "platform": _platform_to_save(result.platform),
        # a fit by gymnasium id: the id and gymnasium's episode rewards (absent before)
        "task": {
            "id": result.task_id,
            "episode_rewards": [float(r) for r in result.episode_rewards],
        },
    }
    meta_json = json.dumps(meta, sort_keys=True)
    payload = {
        "format": RESULT_FORMAT,
        "version": RESULT_FORMAT_VERSION,
        "meta": meta_json,
        "tensors": tensors,
        "policies": policies,
        "checksum": _checksum(meta_json, tensors, policies),
    }
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    atomic_write(path, buffer.getvalue(), "result file")


def _platform_to_save(platform: Any) -> dict[str, str]:
    """``FitResult.platform`` as the loader will take it back: strings to strings."""
    if not isinstance(platform, dict):
        raise TypeError(f"platform must be a dict of str to str, got {type(platform).__name__}")
    for key, value in platform.items():
        if not isinstance(key, str) or not isinstance(value, str):
            raise TypeError(
                f"platform must map str to str; {key!r}: {value!r} is not (the result file "
                "could not be loaded back)"
            )
    return dict(platform)


class _Check:
    """Field checks of a loaded result file; every failure names the file and the field."""

    def __init__(self, shown: str) -> None:
        self.shown = shown

    def fail(self, field: str, problem: str) -> ValueError:
        return ValueError(f"{self.shown!r} is not a valid torchdrcpi result: {field} {problem}")

    def get(self, data: Any, key: str, field: str, kinds: type | tuple[type, ...]) -> Any:
        if not isinstance(data, dict) or key not in data:
            raise self.fail(field, "is missing")
        value = data[key]
        kinds = kinds if isinstance(kinds, tuple) else (kinds,)
        if (isinstance(value, bool) and bool not in kinds) or not isinstance(value, kinds):
            names = " or ".join("null" if k is type(None) else k.__name__ for k in kinds)
            raise self.fail(field, f"must be {names}, got {value!r}")
        return value

    def count(self, data: Any, key: str, field: str) -> int:
        value = self.get(data, key, field, int)
        if value < 0:
            raise self.fail(field, f"must be >= 0, got {value!r}")
        return value

    def number(self, data: Any, key: str, field: str) -> float:
        value = self.get(data, key, field, (int, float))
        try:
            finite = math.isfinite(value)
        except OverflowError:  # an int beyond the float range (10**400)
            finite = False
        if not finite:
            raise self.fail(field, f"must be a finite number, got {value!r}")
        return float(value)

    def tensor(self, items: dict, key: str, floating: bool, rows: int | None = None) -> Tensor:
        if key not in items:
            raise self.fail(f"tensor {key}", "is missing")
        t = items[key]
        if floating and t.dtype not in FLOAT_DTYPES.values():
            raise self.fail(f"tensor {key}", f"must be float32 or float64, got {t.dtype}")
        if not floating and t.dtype not in (torch.int64, torch.int32):
            raise self.fail(f"tensor {key}", f"must be an integer tensor, got {t.dtype}")
        if rows is not None and (t.ndim < 1 or t.shape[0] != rows):
            raise self.fail(f"tensor {key}", f"must have {rows} rows, got shape {list(t.shape)}")
        return t

    def evaluation(self, data: Any, key: Any, field: str, optional: bool = False) -> Any:
        e = self.get(data, key, field, (dict, type(None)) if optional else dict)
        if e is None:
            return None
        floats = {k: self.number(e, k, f"{field}.{k}") for k in ("mean_return", "std_return")}
        rate = self.number(e, "success_rate", f"{field}.success_rate")
        if not 0 <= rate <= 1:
            raise self.fail(f"{field}.success_rate", f"must be in [0, 1], got {rate!r}")
        extra = sorted(set(e) - {f.name for f in dataclasses.fields(Evaluation)})
        if extra:
            raise self.fail(field, f"has unknown fields {extra}")
        quiet = None  # the noise-free twin of a robust acceptance evaluation
        if e.get("noise_free") is not None:
            quiet = self.evaluation(e, "noise_free", f"{field}.noise_free")
            if quiet.noise_free is not None:
                raise self.fail(f"{field}.noise_free", "must not have a noise-free twin itself")
        return Evaluation(
            success_rate=rate,
            mean_steps=self.number(e, "mean_steps", f"{field}.mean_steps"),
            episodes=self.count(e, "episodes", f"{field}.episodes"),
            steps=self.count(e, "steps", f"{field}.steps"),
            noise_free=quiet,
            **floats,
        )


def _foreign(shown: str, payload: Any) -> ValueError:
    """The error for a readable file that is not a result file: what it is, if it tells."""
    from torchdrcpi.policies._format import POLICY_FORMAT

    if isinstance(payload, dict) and payload.get("format") == POLICY_FORMAT:
        return ValueError(
            f"{shown!r} is not a torchdrcpi result file: it is a torchdrcpi policy file; "
            "read it with torchdrcpi.load_policy"
        )
    what = "a dict" if isinstance(payload, dict) else f"a {type(payload).__name__}"
    return ValueError(
        f"{shown!r} is not a torchdrcpi result file (it holds {what}); a result file is "
        "what FitResult.save writes"
    )


def _load(path: str | os.PathLike) -> tuple[str, Any]:
    """``load_payload`` of a result file, torch's failure told in the library's words (no
    advice to load it with ``weights_only=False``, which would run the file's code)."""
    try:
        return load_payload(path, "result file", "result")
    except ValueError as exc:
        cause = exc.__cause__
        if cause is None:  # a directory, a FIFO, ...: load_payload's own words
            raise
        shown = os.fsdecode(os.fspath(path))
        why = (
            "it holds Python objects other than tensors and plain data (torch.save of a "
            "model or an arbitrary pickle)"
            if "weights_only" in str(cause)
            else "torch.load cannot read it (not a torch file, or truncated)"
        )
        raise ValueError(
            f"{shown!r} is not a readable torchdrcpi result file: {why}; a result file is "
            "what FitResult.save writes"
        ) from None


def _read(path: str | os.PathLike) -> tuple[str, dict[str, Any]]:
    check_path_argument(path)
    shown, payload = _load(path)
    if not isinstance(payload, dict) or payload.get("format") != RESULT_FORMAT:
        raise _foreign(shown, payload)
    check_format_version(payload.get("version"), RESULT_FORMAT_VERSION, repr(shown), "result")
    c = _Check(shown)
    meta_json = c.get(payload, "meta", "meta", str)
    for group in ("tensors", "policies"):
        items = c.get(payload, group, group, dict)
        if not all(isinstance(k, str) and isinstance(v, Tensor) for k, v in items.items()):
            raise c.fail(group, "must map names to tensors")
        for name, t in items.items():  # before the checksum reads their bytes
            problem = tensor_problem(t)
            if problem:
                raise c.fail(f"{group}.{name}", problem)
    if any(t.dtype != torch.uint8 or t.ndim != 1 for t in payload["policies"].values()):
        raise c.fail("policies", "must be 1-D uint8 tensors (policy files)")
    stored = c.get(payload, "checksum", "checksum", str)
    if stored != _checksum(meta_json, payload["tensors"], payload["policies"]):
        raise ValueError(
            f"{shown!r} fails its checksum: the file was modified after it was saved "
            "(or is damaged)"
        )
    return shown, {**payload, "meta": json_object(meta_json, "meta", c.fail)}


def _load_policy(
    data: Tensor, folder: str, domain: Domain | None, shown: str, what: str, device: Any = None
) -> Any:
    path = os.path.join(folder, "policy.pt")
    with open(path, "wb") as f:
        f.write(data.numpy().tobytes())
    try:
        return load_policy(path, domain=domain, device=device)
    except ValueError as exc:
        text = str(exc).replace(repr(path), f"{what} of {shown!r}")
        raise ValueError(text) from None


def _on(t: Tensor, domain: Domain) -> Tensor:
    """A loaded tensor on the domain's device, floating ones in its dtype."""
    return t.to(domain.device, domain.dtype) if t.is_floating_point() else t.to(domain.device)


def read_result(
    path: str | os.PathLike, *, domain: Domain | None = None, device: Any = None
) -> dict[str, Any]:
    """The fields of the result a file holds (the body of :func:`torchdrcpi.load_result`).

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    domain : Domain, optional
        The domain to attach (see :func:`torchdrcpi.load_result`).
    device : optional
        Where to rebuild a registered domain; only without ``domain``.

    Returns
    -------
    dict
        :class:`~torchdrcpi.FitResult`'s fields by name, every one checked.

    Raises
    ------
    FileNotFoundError, TypeError, ValueError
        As :func:`torchdrcpi.load_result`.
    """
    shown, payload = _read(path)
    meta, policies = payload["meta"], payload["policies"]
    c = _Check(shown)
    if "policy" not in policies:
        raise c.fail("policies.policy", "is missing")
    with tempfile.TemporaryDirectory(prefix="torchdrcpi-result-") as folder:
        policy = _load_policy(policies["policy"], folder, domain, shown, "the policy", device)
        dom = policy.domain
        name = c.get(meta, "domain", "domain", str)
        if name != dom.name:
            raise c.fail("domain", f"is {name!r}, but the policy's domain is {dom.name!r}")
        config_dict = c.get(meta, "config", "config", dict)
        try:
            config = Config(**config_dict)
        except (TypeError, ValueError) as exc:
            raise c.fail("config", f"is invalid: {exc}") from None
        speculative = _work(c, c.get(meta, "speculative", "speculative", dict), "speculative")
        stopped_by = c.get(meta, "stopped_by", "stopped_by", str)
        runs = _runs(c, meta, config, stopped_by == "interrupted")
        history = [
            _attempt(c, payload, folder, dom, i, h)
            for i, h in enumerate(c.get(meta, "history", "history", list))
        ]
    where = _platform(c, meta)
    return {
        "policy": policy,
        "domain": dom,
        "config": config,
        "history": history,
        **{k: c.count(meta, k, k) for k in _COUNTS},
        "speculative": speculative,
        "wall_time_s": c.number(meta, "wall_time_s", "wall_time_s"),
        "stopped_by": stopped_by,
        **{k: c.evaluation(meta, k, k) for k in _EVALUATIONS},
        **runs,
        "platform": where,
        **_task(c, meta, config),
    }


def _task(c: _Check, meta: dict, config: Config) -> dict[str, Any]:
    """``task_id`` and ``episode_rewards``: None and () for files written before them."""
    if "task" not in meta:
        return {"task_id": None, "episode_rewards": ()}
    task = c.get(meta, "task", "task", dict)
    task_id = c.get(task, "id", "task.id", (str, type(None)))
    if task_id is not None and gym_ids.get(task_id) is None:
        raise c.fail("task.id", f"must be one of {gym_ids.ids()} or null, got {task_id!r}")
    listed = c.get(task, "episode_rewards", "task.episode_rewards", list)
    rewards = tuple(
        c.number({"r": r}, "r", f"task.episode_rewards[{i}]") for i, r in enumerate(listed)
    )
    if rewards and (task_id is None or len(rewards) != config.evaluation_episodes):
        raise c.fail(
            "task.episode_rewards",
            f"must hold one reward per evaluation episode ({config.evaluation_episodes}) of "
            f"a gymnasium id, got {len(rewards)} for id {task_id!r}",
        )
    return {"task_id": task_id, "episode_rewards": rewards}


def _work(c: _Check, data: dict, field: str) -> WorkCount:
    """A :class:`WorkCount` of counts, each checked."""
    return WorkCount(
        **{
            f.name: c.count(data, f.name, f"{field}.{f.name}")
            for f in dataclasses.fields(WorkCount)
        }
    )


def _runs(c: _Check, meta: dict, config: Config, interrupted: bool) -> dict[str, Any]:
    """``kept_run``, ``run_selection`` and ``other_runs``: the choice among several runs
    (of fewer than ``best_of`` when the fit was interrupted)."""
    kept, selection, other_runs = 0, (), WorkCount()
    if "runs" in meta:  # (absent from files written before Config.best_of)
        runs = c.get(meta, "runs", "runs", dict)
        kept = c.count(runs, "kept", "runs.kept")
        listed = c.get(runs, "selection", "runs.selection", list)
        selection = tuple(
            c.evaluation(dict(enumerate(listed)), i, f"runs.selection[{i}]")
            for i in range(len(listed))
        )
        other_runs = _work(c, c.get(runs, "other_runs", "runs.other_runs", dict), "runs.other_runs")
        runs_done = len(selection) <= config.best_of if interrupted else False
        if (selection or kept) and not (
            kept < len(selection) and (len(selection) == config.best_of or runs_done)
        ):
            shown_runs = f"keeps run {kept} of {len(selection)}"
            raise c.fail("runs", f"{shown_runs}, but config.best_of is {config.best_of}")
    return {"kept_run": kept, "run_selection": selection, "other_runs": other_runs}


def _is_count(value: Any) -> bool:
    """Whether ``value`` is an integer >= 0 (a bool is not)."""
    try:
        v.non_negative_int(value, "count", high=None)
    except v.InvalidArgument:
        return False
    return True


def _attempt(
    c: _Check, payload: dict[str, Any], folder: str, dom: Domain, i: int, h: Any
) -> AttemptRecord:
    """The ``i``-th record of the history, every field checked."""
    tensors, policies = payload["tensors"], payload["policies"]
    base = f"history[{i}]"
    if not isinstance(h, dict):
        raise c.fail(base, f"must be an object, got {type(h).__name__}")
    probes = c.tensor(tensors, f"history.{i}.probe_states", True)
    if probes.ndim != 2 or probes.shape[1] != dom.state_dim:
        raise c.fail(
            f"tensor history.{i}.probe_states",
            f"must have shape [n, {dom.state_dim}], got {list(probes.shape)}",
        )
    sizes = c.get(h, "training_sizes", f"{base}.training_sizes", list)
    ok = all(isinstance(p, list) and len(p) == 2 and all(_is_count(n) for n in p) for p in sizes)
    svs = c.get(h, "support_vectors", f"{base}.support_vectors", list)
    if not ok:
        raise c.fail(f"{base}.training_sizes", "must be [positives, negatives] pairs")
    if not all(_is_count(n) for n in svs):
        raise c.fail(f"{base}.support_vectors", "must be counts >= 0")
    boundary = _boundary(c, tensors, dom, i, h)
    accepted = c.get(h, "accepted", f"{base}.accepted", bool)
    candidate = None
    if c.get(h, "candidate", f"{base}.candidate", bool):
        if f"candidate.{i}" not in policies:
            raise c.fail(f"policies.candidate.{i}", "is missing")
        candidate = _load_policy(
            policies[f"candidate.{i}"], folder, dom, c.shown, f"the candidate of {base}"
        )
    kind = c.get(h, "probe_kind", f"{base}.probe_kind", str)
    # absent from files written before candidates could be rejected early
    rejected_at = None
    if h.get("rejected_at") is not None:
        rejected_at = c.count(h, "rejected_at", f"{base}.rejected_at")
        if accepted or h.get("evaluation") is not None:
            raise c.fail(
                f"{base}.rejected_at",
                "is set on an attempt that was accepted or has an evaluation",
            )
    return AttemptRecord(
        iteration=c.count(h, "iteration", f"{base}.iteration"),
        attempt=c.count(h, "attempt", f"{base}.attempt"),
        probe_kind=kind,
        probe_states=_on(probes, dom),
        training_sizes=[(p[0], p[1]) for p in sizes],
        support_vectors=list(svs),
        evaluation=c.evaluation(h, "evaluation", f"{base}.evaluation", True),
        accepted=accepted,
        rollouts=c.count(h, "rollouts", f"{base}.rollouts"),
        simulation_steps=c.count(h, "simulation_steps", f"{base}.simulation_steps"),
        evaluation_steps=c.count(h, "evaluation_steps", f"{base}.evaluation_steps"),
        seconds=c.number(h, "seconds", f"{base}.seconds"),
        boundary=boundary,
        candidate=candidate,
        rejected_at=rejected_at,
    )


def _boundary(
    c: _Check, tensors: dict[str, Tensor], dom: Domain, i: int, h: dict
) -> BoundaryProjections | None:
    """The boundary projections of the ``i``-th attempt, or None where it made none."""
    base = f"history[{i}]"
    b = c.get(h, "boundary", f"{base}.boundary", (dict, type(None)))
    if b is None:
        return None
    key = f"history.{i}.boundary"
    arrays: dict[str, Any] = {
        k: _on(c.tensor(tensors, f"{key}.{k}", k != "actions"), dom) for k in _BOUNDARY_TENSORS
    }
    counts: dict[str, Any] = {k: c.count(b, k, f"{base}.boundary.{k}") for k in _BOUNDARY_COUNTS}
    return BoundaryProjections(**arrays, **counts)


def _platform(c: _Check, meta: dict) -> dict[str, str]:
    """Where the fit ran; empty for files written before it was recorded."""
    where: dict[str, str] = {}
    if "platform" in meta:
        where = c.get(meta, "platform", "platform", dict)
        for key, value in where.items():
            if not isinstance(value, str):
                raise c.fail(f"platform.{key}", f"must be str, got {value!r}")
    return where
