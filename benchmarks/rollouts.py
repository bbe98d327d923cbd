"""Rollout throughput with the SVM policy in the loop, and full RCPI/DRCPI run times.

Part 1 — rollout transitions/s of :func:`torchdrcpi.rollouts.estimate_q` under an SVM policy
with n_SV support vectors, float64 and float32, beside a *floor*: the time of the policy's
unavoidable arithmetic alone (one [n_traj, d] × [d, n_SV] matmul and n_traj × n_SV exps per
step, timed on this machine), so the table says how close the whole step gets to it.

Part 2 (``--full``) — wall time, iterations, attempts, rollouts, simulation steps, return
and success of the paper-parameter runs (seed 0) per domain and algorithm.

Run: ``python -m benchmarks.rollouts [--quick] [--full] [--threads N]``.
"""

from __future__ import annotations

import argparse
import time

import torch

import torchdrcpi
from torchdrcpi import domains
from torchdrcpi.policies import SVMPolicy
from torchdrcpi.rollouts import estimate_q
from torchdrcpi.svm import OneVsRestSVC


def svm_policy(domain, n_sv: int, seed: int = 0) -> SVMPolicy:
    """A policy with about ``n_sv`` support vectors: random labels make most points SVs."""
    gen = torch.Generator().manual_seed(seed)
    per_class = max(2, n_sv // domain.n_actions)
    sets = []
    for _ in range(domain.n_actions):
        z = torch.rand(per_class, domain.state_dim, generator=gen, dtype=domain.dtype) * 2 - 1
        y = torch.where(torch.rand(per_class, generator=gen) < 0.5, 1.0, -1.0).to(domain.dtype)
        sets.append((z, y))
    clf = OneVsRestSVC(kernel="rbf", C=10.0, gamma=1.0, dtype=domain.dtype).fit(sets)
    return SVMPolicy(domain, clf)


def floor_seconds(n_traj: int, n_sv: int, d: int, dtype, steps: int) -> float:
    """Time of the policy's bare arithmetic per rollout batch: matmul + exp per step."""
    x = torch.rand(n_traj, d, dtype=dtype)
    sv = torch.rand(n_sv, d, dtype=dtype)
    coef = torch.rand(n_sv, 3, dtype=dtype)
    t0 = time.perf_counter()
    for _ in range(steps):
        torch.exp(x @ sv.T) @ coef
    return time.perf_counter() - t0


def rollout_table(quick: bool) -> None:
    print("rollouts under an SVM policy (K = 50, H = 100 unless --quick)")
    header = (
        f"{'domain':<13}{'dtype':<9}{'n_SV':>6}{'n_traj':>9}{'trans/s':>12}"
        f"{'floor trans/s':>15}{'floor/ours':>12}"
    )
    print(header)
    print("-" * len(header))
    horizon = 20 if quick else 100
    for name, n_states in (("mountain_car", 50), ("acrobot", 100)):
        for dtype in (torch.float64, torch.float32):
            domain = domains.make(name, dtype=dtype)
            for n_sv in (100, 300, 1000):
                if quick and n_sv == 300:
                    continue
                policy = svm_policy(domain, n_sv)
                actual_sv = sum(policy.n_support_vectors)
                gen = torch.Generator().manual_seed(0)
                states = domain.sample_uniform(n_states, gen)
                t0 = time.perf_counter()
                est = estimate_q(domain, policy, states, 50, horizon, gen)
                dt = time.perf_counter() - t0
                n_traj = n_states * domain.n_actions * 50
                floor_dt = floor_seconds(
                    n_traj, actual_sv, domain.state_dim, dtype, est.simulation_steps // n_traj
                )
                ours = est.simulation_steps / dt
                floor = est.simulation_steps / floor_dt
                print(
                    f"{name:<13}{str(dtype).removeprefix('torch.'):<9}{actual_sv:>6}{n_traj:>9}"
                    f"{ours:>12,.0f}{floor:>15,.0f}{floor_dt / dt:>12.2f}"
                )


def full_runs(domain_names: list[str]) -> None:
    print("\nfull runs, paper parameters, seed 0, RBF kernel")
    header = (
        f"{'domain':<13}{'algorithm':<10}{'time s':>8}{'iter':>6}{'att':>5}{'rollouts':>10}"
        f"{'sim steps':>12}{'return':>10}{'success':>9}"
    )
    print(header)
    print("-" * len(header))
    for name in domain_names:
        for algorithm in ("drcpi", "rcpi"):
            r = torchdrcpi.fit(name, algorithm=algorithm, seed=0, progress=False)
            print(
                f"{name:<13}{algorithm:<10}{r.wall_time_s:>8.1f}{r.iterations:>6}{r.attempts:>5}"
                f"{r.rollouts:>10,}{r.simulation_steps:>12,}{r.evaluation.mean_return:>10.4f}"
                f"{100 * r.evaluation.success_rate:>8.0f}%",
                flush=True,
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter horizon, fewer rows")
    parser.add_argument("--full", action="store_true", help="also time full runs")
    parser.add_argument("--domains", nargs="*", default=domains.available())
    parser.add_argument("--threads", type=int, default=None, help="torch.set_num_threads")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    rollout_table(args.quick)
    if args.full:
        full_runs(args.domains)


if __name__ == "__main__":
    main()
