"""The critic for the rollouts against the library's defaults, judged in gymnasium.

For each task (a gymnasium id), seed and variant (the defaults, or the defaults with the
critic and its settings), ``torchdrcpi.fit(id, seed=s, **variant)`` runs and its final
policy is judged as ``benchmarks.gym_tasks`` judges it: the mean (± std) episode
reward over 100 episodes of gymnasium's own environment (reset seeds 0–99), and the
transitions and wall time of the fit counted the same way. Rows go to a JSONL record,
one per (task, variant, seed); a run with the same record skips the rows it holds, so a
killed run resumes.

Run: ``python -m benchmarks.critic --tasks Acrobot-v1 --seeds 100 101 --variants defaults
critic-m20 [--records benchmarks/records/critic.jsonl]``.
"""

from __future__ import annotations

import argparse
import time

import torchdrcpi
import torchdrcpi.gym
from benchmarks._common import RECORDS, append_row, commit, read_rows
from benchmarks.gym_tasks import TARGETS, fit_transitions, score  # the DQN comparison's yardstick

# the critic's kernel from the tail-state diagnosis: 1000 landmarks, width 8, ridge 1e-5
_L1000_W8 = {"critic_landmarks": 1000, "critic_gamma": 8.0, "critic_ridge": 1e-5}


def _critic(steps: int, targets: str, **extra) -> dict:
    """The critic with m = ``steps``, trained on ``targets``, with the L1000-w8 kernel."""
    return {"critic": True, "critic_steps": steps, "critic_targets": targets, **_L1000_W8, **extra}


VARIANTS: dict[str, dict] = {
    "defaults": {},
    "critic-m20": {"critic": True, "critic_steps": 20},
    "critic-m40": {"critic": True, "critic_steps": 40},
    "critic-m60": {"critic": True, "critic_steps": 60},
    "critic-m40-starts4000": {"critic": True, "critic_steps": 40, "critic_starts": 4000},
    # targets where V̂ is queried: the states π_k visits from D every m steps
    "critic-m20-visited": {"critic": True, "critic_steps": 20, "critic_targets": "visited"},
    "critic-m20-both-L1000-w8": _critic(20, "both"),
    "critic-m30-both-L1000-w8": _critic(30, "both"),
    "critic-m40-both-L1000-w8": _critic(40, "both"),
    # cheaper than m = 40 with both target sets (66M transitions a fit on seeds 100-103):
    # m = 35, or m = 40 with half the restarts
    "critic-m35-both-L1000-w8": _critic(35, "both"),
    "critic-m40-both-L1000-w8-r8": _critic(40, "both", restarts=8),
    "critic-m20-visited-L1000-w8": _critic(20, "visited"),
}


def run(task: str, variant: str, seed: int) -> dict:
    """One fit and its gymnasium score."""
    import gymnasium as gym

    t0 = time.perf_counter()
    r = torchdrcpi.fit(task, seed=seed, progress=False, **VARIANTS[variant])
    wall = time.perf_counter() - t0
    transitions = fit_transitions(r)
    mean, std, success = score(torchdrcpi.gym.agent(r.policy, gym.make(task)), task)
    return {
        "task": task,
        "variant": variant,
        "settings": VARIANTS[variant],
        "seed": seed,
        "mean_reward": mean,
        "std_reward": std,
        "success_rate": success,
        "transitions": transitions,
        "wall_s": wall,
        "iterations": r.iterations,
        "attempts": r.attempts,
        "meets_target": mean >= TARGETS.get(task, float("-inf")),
        "platform": {"commit": commit(), **r.platform},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=["Acrobot-v1"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[100, 101])
    parser.add_argument("--variants", nargs="+", choices=VARIANTS, default=list(VARIANTS))
    parser.add_argument("--records", default=str(RECORDS / "critic.jsonl"))
    args = parser.parse_args()
    done = {(r["task"], r["variant"], r["seed"]) for r in read_rows(args.records)}
    for task in args.tasks:
        for seed in args.seeds:
            for variant in args.variants:
                if (task, variant, seed) in done:
                    continue
                row = run(task, variant, seed)
                append_row(args.records, row)
                print(
                    f"{task} {variant:28s} seed {seed:3d}: reward {row['mean_reward']:7.1f} "
                    f"± {row['std_reward']:5.1f}, {row['transitions']:>12,} transitions, "
                    f"{row['wall_s']:6.1f} s",
                    flush=True,
                )


if __name__ == "__main__":
    main()
