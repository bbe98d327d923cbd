"""Which parts of the recipe make the acrobot work: dominance rule × acceptance rule.

The paper's literal recipe (relative dominance with ε = 0.2, return-based acceptance) is
compared with the statistical dominance test and success-first acceptance, alone and
together (the library's acrobot default), for RCPI and DRCPI, seed 0, RBF kernel.

Run: ``python -m benchmarks.acrobot_recipe [--seeds 0 1] [--threads 1]``.
"""

from __future__ import annotations

import argparse

import torch

import torchdrcpi

VARIANTS = [
    ("paper (relative, return)", {"dominance": "relative", "acceptance": "return"}),
    ("statistical, return", {"dominance": "statistical", "acceptance": "return"}),
    ("relative, success", {"dominance": "relative", "acceptance": "success"}),
    ("statistical, success (default)", {"dominance": "statistical", "acceptance": "success"}),
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="*", default=[0])
    parser.add_argument("--algorithms", nargs="*", default=["drcpi", "rcpi"])
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    header = (
        f"{'variant':<32}{'alg':<7}{'seed':>5}{'time s':>8}{'iter':>5}{'att':>5}"
        f"{'rollouts':>10}{'sim steps':>12}{'data/att':>9}{'success':>9}{'steps':>7}"
    )
    print(header)
    print("-" * len(header))
    for label, params in VARIANTS:
        for algorithm in args.algorithms:
            for seed in args.seeds:
                r = torchdrcpi.fit(
                    "acrobot", algorithm=algorithm, seed=seed, progress=False, **params
                )
                data = sum(p + n for h in r.history for p, n in h.training_sizes) / r.attempts
                print(
                    f"{label:<32}{algorithm:<7}{seed:>5}{r.wall_time_s:>8.1f}{r.iterations:>5}"
                    f"{r.attempts:>5}{r.rollouts:>10,}{r.simulation_steps:>12,}{data:>9.0f}"
                    f"{100 * r.evaluation.success_rate:>8.0f}%{r.evaluation.mean_steps:>7.0f}",
                    flush=True,
                )


if __name__ == "__main__":
    main()
