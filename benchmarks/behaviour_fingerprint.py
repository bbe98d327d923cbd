"""A fingerprint of what fits do, to check that a refactoring changes no behaviour.

Runs small fits that reach every branch of the loop (the paper's and the library's recipes
on the three domains, batched and one-by-one attempts, adaptive rollouts, restarts,
recovery and visited probes, several runs, the three gymnasium ids) and prints, per case,
a SHA-256 of its whole history (every record's numbers and tensors, the evaluations and
the work counts) and of its saved policy file. Two revisions behave the same when they
print the same lines on the same machine::

    python -m benchmarks.behaviour_fingerprint > before.txt   # on the old revision
    python -m benchmarks.behaviour_fingerprint > after.txt    # on the new one
    diff before.txt after.txt
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import os
import sys
import tempfile
import time
import warnings

import torch

import torchdrcpi

SMALL = dict(K=8, U=100, M=25, L=3, H=100, evaluation_episodes=10, evaluation_steps=400)
ACRO = dict(K=8, U=200, M=40, L=3, H=100, evaluation_episodes=10, evaluation_steps=1000)
TINY_GYM = dict(K=6, U=80, M=20, L=2, H=80, evaluation_episodes=8, evaluation_steps=300)

CASES: dict[str, dict] = {
    "pendulum paper": dict(domain="pendulum", recipe="paper", max_iterations=3, **SMALL),
    "pendulum library": dict(domain="pendulum", max_iterations=3, restarts=2, **SMALL),
    "mountain_car paper": dict(domain="mountain_car", recipe="paper", max_iterations=3, **SMALL),
    "mountain_car library": dict(domain="mountain_car", max_iterations=4, restarts=3, **SMALL),
    "mountain_car rcpi": dict(domain="mountain_car", algorithm="rcpi", max_iterations=3, **SMALL),
    "mountain_car batched": dict(
        domain="mountain_car", batch_attempts=True, max_iterations=3, restarts=2, **SMALL
    ),
    "mountain_car one-by-one": dict(
        domain="mountain_car", batch_attempts=False, max_iterations=3, **SMALL
    ),
    "mountain_car adaptive": dict(
        domain="mountain_car",
        rollouts="adaptive",
        round_size=3,
        crn=True,
        max_iterations=2,
        **SMALL,
    ),
    "mountain_car extras": dict(
        domain="mountain_car",
        recovery_attempts=1,
        visited_fraction=0.5,
        keep_improving=True,
        restarts=2,
        preserve_policy=True,
        noise_free_fraction=0.3,
        first_action_steps=3,
        success_steps=200,
        max_iterations=3,
        **SMALL,
    ),
    "mountain_car best_of": dict(domain="mountain_car", best_of=2, max_iterations=2, **SMALL),
    "acrobot paper rbf": dict(domain="acrobot", recipe="paper", max_iterations=2, **ACRO),
    "acrobot library poly": dict(
        domain="acrobot", kernel="poly", max_iterations=2, restarts=1, **ACRO
    ),
    "MountainCar-v0": dict(domain="MountainCar-v0", max_iterations=2, restarts=2, **SMALL),
    "Acrobot-v1": dict(domain="Acrobot-v1", max_iterations=2, **TINY_GYM),
    "CartPole-v1": dict(domain="CartPole-v1", max_iterations=2, **TINY_GYM),
}


def _feed(h, value) -> None:
    """Hash ``value`` (tensors by dtype, shape and bytes; dataclasses by their fields)."""
    if isinstance(value, torch.Tensor):
        t = value.detach().cpu().contiguous()
        h.update(f"T{t.dtype}{tuple(t.shape)}".encode())
        h.update(t.numpy().tobytes() if t.numel() else b"")
    elif dataclasses.is_dataclass(value) and not isinstance(value, type):
        for f in dataclasses.fields(value):  # by field, not class name (names may change)
            if f.name in ("seconds", "candidate"):  # wall time; the candidate is the policy
                continue
            h.update(f.name.encode())
            _feed(h, getattr(value, f.name))
    elif isinstance(value, (list, tuple)):
        h.update(f"L{len(value)}".encode())
        for x in value:
            _feed(h, x)
    elif isinstance(value, dict):
        for k in sorted(value):
            h.update(repr(k).encode())
            _feed(h, value[k])
    else:
        h.update(repr(value).encode())


def fingerprint(result) -> tuple[str, str]:
    """SHA-256 of the result's history and counts, and of its policy file."""
    h = hashlib.sha256()
    for name in (
        "history",
        "iterations",
        "attempts",
        "rollouts",
        "simulation_steps",
        "evaluation_steps",
        "speculative",
        "evaluation",
        "evaluation_noise_free",
        "initial_evaluation",
        "stopped_by",
        "kept_run",
        "run_selection",
        "other_runs",
    ):
        h.update(name.encode())
        _feed(h, getattr(result, name))
    for r in result.history:  # each candidate's SVM, by its support vectors and duals
        clf = r.candidate.classifier if r.candidate is not None else None
        _feed(h, None if clf is None else [clf.support_vectors_, clf.coef_matrix_, clf.intercept_])
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "policy.pt")
        result.policy.save(path)
        with open(path, "rb") as f:
            policy = hashlib.sha256(f.read()).hexdigest()
    return h.hexdigest()[:16], policy[:16]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", help="case names to run (default: all)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    warnings.simplefilter("ignore")
    for name, params in CASES.items():
        if args.only and name not in args.only:
            continue
        t0 = time.perf_counter()
        result = torchdrcpi.fit(progress=False, seed=3, **params)
        history, policy = fingerprint(result)
        seconds = time.perf_counter() - t0
        print(
            f"{name:24s} history {history} policy {policy} attempts {result.attempts:3d} "
            f"iterations {result.iterations}"
        )
        print(f"  ({seconds:.1f} s)", file=sys.stderr)


if __name__ == "__main__":
    main()
