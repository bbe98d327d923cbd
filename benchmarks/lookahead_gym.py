"""The fitted policies of gymnasium's ids with and without a lookahead planner, judged in
gymnasium's own environments.

For each task and seed: ``torchdrcpi.fit(id, seed=s)`` (the id's settings; or a saved
result from ``--results DIR``), then the mean (± std) episode reward over 100 episodes of
gymnasium's environment (reset seeds 0–99) of

- π, the fitted SVM policy (the numbers of ``benchmarks/gym_tasks.py``), and
- ``LookaheadPolicy(π, horizon=episode limit)``: at every state one noise-free rollout per
  action of π in torchdrcpi's simulator, the best action (π's own on ties). gymnasium steps
  the episodes; the planner consults torchdrcpi's simulator at every decision.

It also prints how many episodes the planner did no worse than π in (the improvement
theorem says all of them in the simulator; in gymnasium up to round-off, since the planner
plans from the float32 observation and gymnasium steps its float64 state), the planner's
simulated transitions per decision, and the wall time of each 100-episode evaluation (the
planner's with ``batch=100``: all episodes side by side).

The planner is not a fitted policy: it needs the simulator at every step, as a model-based
planner does, so it is not the same kind of agent as DQN's network or π.

Run: ``python -m benchmarks.lookahead_gym [--tasks Acrobot-v1 ...] [--seeds 0 1 ...]
[--results DIR] [--records FILE]`` (``--records``: resumable JSONL, rows already there are
not run again). Needs gymnasium. A fit takes 2–5 minutes on ``Acrobot-v1`` on a 2-core CPU,
under a minute on the others; the planner's evaluation 20–40 s on ``Acrobot-v1``.
"""

from __future__ import annotations

import argparse
import os
import time

import torch

import torchdrcpi
import torchdrcpi.gym
from benchmarks._common import append_row, read_rows
from benchmarks.gym_tasks import TARGETS, TASKS  # the RL Zoo's level per task
from torchdrcpi.domains import gym_ids
from torchdrcpi.policies import LookaheadPolicy


def fitted(task: str, seed: int, folder: str | None):
    """The fit of ``task`` for ``seed``, read from ``folder`` if saved there before."""
    path = os.path.join(folder, f"{task}_{seed}.pt") if folder else None
    if path and os.path.exists(path):
        return torchdrcpi.load_result(path)
    result = torchdrcpi.fit(task, seed=seed, progress=False)
    if path:
        result.save(path)
    return result


def run(task: str, seed: int, folder: str | None) -> dict:
    import gymnasium as gym

    result = fitted(task, seed, folder)
    policy = result.policy
    limit = gym_ids.get(task).max_episode_steps
    t0 = time.perf_counter()
    base = torchdrcpi.gym.evaluate(policy, gym.make(task))
    t1 = time.perf_counter()
    planner = LookaheadPolicy(policy, horizon=limit)
    plan = torchdrcpi.gym.evaluate(planner, gym.make(task), batch=100)
    t2 = time.perf_counter()
    no_worse = sum(p >= b for p, b in zip(plan.episode_rewards, base.episode_rewards, strict=True))
    return {
        "task": task,
        "seed": seed,
        "horizon": limit,
        "base_mean": base.mean_reward,
        "base_std": base.std_reward,
        "planner_mean": plan.mean_reward,
        "planner_std": plan.std_reward,
        "planner_success": plan.success_rate,
        "no_worse_episodes": int(no_worse),
        "planner_transitions_per_decision": planner.transitions / plan.steps,
        "base_eval_s": t1 - t0,
        "planner_eval_s": t2 - t1,
        "fit_platform": result.platform,  # where the fit ran (empty for older saved fits)
    }


def line(r: dict) -> str:
    return (
        f"| {r['task']} | {r['seed']} | {r['base_mean']:.1f} ± {r['base_std']:.1f} | "
        f"{r['planner_mean']:.1f} ± {r['planner_std']:.1f} | {100 * r['planner_success']:.0f}% | "
        f"{r['no_worse_episodes']}/100 | {r['planner_transitions_per_decision']:,.0f} | "
        f"{r['base_eval_s']:.1f} | {r['planner_eval_s']:.1f} |"
    )


HEADER = (
    "| task | seed | π: reward | planner: reward | planner: success | planner no worse | "
    "simulated transitions per decision | π: eval s | planner: eval s |\n"
    "|---|---:|---:|---:|---:|---:|---:|---:|---:|"
)


def summary(rows: list[dict]) -> str:
    """Per task: seeds, π's and the planner's worst and mean reward, the seeds at the RL
    Zoo's level, the episodes where the planner did no worse, and its cost."""
    lines = [
        "| task | seeds | π: worst | π: mean | planner: worst | planner: mean | "
        "planner at target | planner no worse (episodes) | transitions per decision | "
        "planner eval s (mean) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for task in dict.fromkeys(r["task"] for r in rows):
        rs = [r for r in rows if r["task"] == task]
        n, at = len(rs), sum(r["planner_mean"] >= TARGETS[task] for r in rs)

        def mean(key: str, rs=rs) -> float:
            return sum(r[key] for r in rs) / len(rs)

        lines.append(
            f"| {task} | {n} | {min(r['base_mean'] for r in rs):.1f} | {mean('base_mean'):.1f} | "
            f"{min(r['planner_mean'] for r in rs):.1f} | {mean('planner_mean'):.1f} | "
            f"{at}/{n} | {sum(r['no_worse_episodes'] for r in rs)}/{100 * n} | "
            f"{mean('planner_transitions_per_decision'):,.0f} | {mean('planner_eval_s'):.1f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", choices=TASKS, default=list(TASKS))
    parser.add_argument("--seeds", type=int, nargs="+", default=list(range(10)))
    parser.add_argument("--results", help="folder of saved fits to reuse (new fits saved there)")
    parser.add_argument("--records", help="resumable JSONL record")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    if args.results:
        os.makedirs(args.results, exist_ok=True)
    # a row the last run died writing runs again
    done = {(r["task"], r["seed"]): r for r in (read_rows(args.records) if args.records else [])}
    rows = []
    print(HEADER, flush=True)
    for task in args.tasks:
        for seed in args.seeds:
            r = done.get((task, seed))
            if r is None:
                r = run(task, seed, args.results)
                if args.records:  # one whole, synced line per row
                    append_row(args.records, r)
            rows.append(r)
            print(line(r), flush=True)
    print()
    print(summary(rows), end="")


if __name__ == "__main__":
    main()
