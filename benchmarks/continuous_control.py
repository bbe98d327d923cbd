"""Tuning and held-out runs of the two Box-action ids: ``Pendulum-v1`` and
``MountainCarContinuous-v0``.

Each row is one fit, ``torchdrcpi.fit(id, seed=s, threads=1, ...)`` with a named variant of
settings on top of the id's own (``"preset"``: none, the table's settings), judged by
gymnasium's yardstick: :func:`torchdrcpi.gym.evaluate` over 100 episodes of gymnasium's own
environment (reset seeds 0-99), the mean undiscounted episode reward. The variants were
compared on the tuning seeds 100-104; the table's settings are reported on the held-out
seeds 0-9 and, where a held-out seed led to a change, on fresh seeds 10-19.

Run: ``python -m benchmarks.continuous_control --task Pendulum-v1 --variants preset
--seeds 0 1 2 --records benchmarks/records/continuous_control.jsonl`` (resumable: a row
already in the record, by task, variant and seed, is not run again).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from typing import Any

import torchdrcpi
import torchdrcpi.gym
from benchmarks.gym_tasks import (
    fit_transitions,  # the same count of transitions as the SAC comparison
)
from torchdrcpi import presets
from torchdrcpi._records_file import append_line, drop_torn_tail
from torchdrcpi.domains import gym_ids

TASKS = ("Pendulum-v1", "MountainCarContinuous-v0")

# The targets these fits are held to (mean reward on every seed), and the stricter ones.
TARGETS = {"Pendulum-v1": (-160.0, -151.9), "MountainCarContinuous-v0": (93.5, 94.7)}

# name -> (domain_params, fit settings), both on top of the id's own
VARIANTS: dict[str, tuple[dict[str, Any], dict[str, Any]]] = {
    "preset": ({}, {}),
    # MountainCarContinuous-v0: the size of the two forces (the penalty is 0.1 u² a step)
    "mcc-a0.25": ({"action_max": 0.25}, {}),
    "mcc-a0.5": ({"action_max": 0.5}, {}),
    "mcc-a1.0": ({"action_max": 1.0}, {}),
    "mcc-3levels": ({"levels": 3}, {}),
    # ... and what gets a fit out of a first policy that never reaches the goal
    "mcc-noise0.3": ({"noise_std": 0.3}, {}),
    "mcc-stat": ({}, {"dominance": "statistical", "keep_improving": True, "restarts": 16}),
    "mcc-a0.5-stat": (
        {"action_max": 0.5},
        {"dominance": "statistical", "keep_improving": True, "restarts": 16},
    ),
    "mcc-a0.5-best2": ({"action_max": 0.5}, {"best_of": 2}),
    "mcc-a0.4-best2": ({"action_max": 0.4}, {"best_of": 2}),
    "pen-kg10": ({}, {"kernel_gamma": 10.0}),
    # MountainCar-v0's recipe (torchdrcpi.presets) on the ±0.5 forces: long evaluations
    # during the fit, so that a first improvement shows before it reaches 999 steps
    "mcc-mc0-recipe": (
        {"action_max": 0.5},
        dict(presets.GYM_SETTINGS["MountainCar-v0"], success_steps=999),
    ),
    # MountainCarContinuous-v0 on its id's settings (MountainCar-v0's recipe): rollouts long
    # enough to see the goal from where a policy that swings once too often needs ~440 steps
    "mcc-recipe-H500": ({}, {"horizon": 500}),
    "pen-kg10-U500": ({}, {"kernel_gamma": 10.0, "n_uniform": 500}),
    "pen-kg30": ({}, {"kernel_gamma": 30.0}),
    # Pendulum-v1: the number of torques, the probes, the discount
    "pen-relative": ({}, {"dominance": "relative"}),
    "pen-5levels": ({"levels": 5}, {}),
    "pen-U500": ({}, {"n_uniform": 500}),
    "pen-gamma0.995": ({"gamma": 0.995}, {}),
    # ... and the classifier's data: an SVM trained on exact labels (value iteration on a
    # fine grid) at 200 uniform states scores about -190 (kernel_gamma 10) or -160 (30), at
    # 1000 about -140: the probe set, not the rollouts, limits a fit of 200 probes
    "pen-U1000-kg30": ({}, {"n_uniform": 1000, "kernel_gamma": 30.0}),
    # ... and on those settings, the better of two runs (the id's setting now): against a
    # fit that settles on a policy leaving some starts hanging (held-out seed 0: -163.2)
    "pen-best2": ({}, {"best_of": 2}),
}


def run(task: str, variant: str, seed: int) -> dict[str, Any]:
    """One fit and its gymnasium evaluation, as a record row."""
    import gymnasium as gym

    domain_params, settings = VARIANTS[variant]
    t0 = time.perf_counter()
    r = torchdrcpi.fit(
        task,
        seed=seed,
        progress=False,
        threads=1,
        domain_params=domain_params or None,
        **settings,
    )
    wall = time.perf_counter() - t0
    ev = torchdrcpi.gym.evaluate(r.policy, gym.make(task), episodes=100, seed=0, batch=20)
    return {
        "task": task,
        "variant": variant,
        "domain_params": domain_params,
        "settings": settings,
        # what the id itself set when this row ran (the table changes as it is tuned)
        "id_domain_params": dict(gym_ids.get(task).domain_params),
        "id_settings": dict(gym_ids.get(task).settings),
        "seed": seed,
        "mean_reward": ev.mean_reward,
        "std_reward": ev.std_reward,
        "min_reward": min(ev.episode_rewards),
        "success_rate": ev.success_rate,
        "mean_steps": ev.mean_steps,
        "transitions": fit_transitions(r),
        "wall_s": wall,
        "iterations": r.iterations,
        "meets_target": ev.mean_reward >= TARGETS[task][0],
        "beyond": ev.mean_reward >= TARGETS[task][1],
        "platform": r.platform,
    }


def reference(task: str, levels: list[float], episodes: int = 100) -> float:
    """The mean gymnasium reward (reset seeds 0..episodes-1) of a hand-written controller
    restricted to ``levels``: what the discrete action set allows, independent of any fit.

    ``Pendulum-v1``: while ``cos θ <= 0.85``, the full torque in the direction of θ̇ as long
    as the energy ``θ̇²/2 + 15 (cos θ - 1)`` is below the upright's (0), else none; near the
    upright a PD law ``-10 θ - 2 θ̇``;
    ``MountainCarContinuous-v0``: push with the velocity. Each chooses the level nearest to
    its torque or force.
    """
    import math

    import gymnasium as gym
    import numpy as np

    env = gym.make(task)
    grid = np.asarray(levels, dtype=np.float64)
    totals = []
    for k in range(episodes):
        obs, _ = env.reset(seed=k)
        total, done = 0.0, False
        while not done:
            if task == "Pendulum-v1":
                th, thdot = math.atan2(obs[1], obs[0]), float(obs[2])
                energy = 0.5 * thdot**2 + 15.0 * (math.cos(th) - 1.0)  # 0 upright, at rest
                if math.cos(th) > 0.85:
                    u = -10.0 * th - 2.0 * thdot
                else:
                    u = math.copysign(2.0, thdot) if energy < 0.0 else 0.0
            else:
                u = math.copysign(1.0, float(obs[1]))
            a = grid[np.argmin(np.abs(grid - u))]
            obs, r, terminated, truncated, _ = env.step(np.array([a], dtype=np.float32))
            total, done = total + float(r), terminated or truncated
        totals.append(total)
    return float(np.mean(totals))


def exact_labels_bound(
    sizes: list[int], kernel_gammas: list[float], grid: tuple[int, int] = (360, 321)
) -> list[tuple[int, float, float]]:
    """``Pendulum-v1``: what the classifier can do with perfect labels, independent of any
    rollout.

    Value iteration (γ = 0.99, the domain's) on a ``grid`` of (θ, θ̇) with bilinear
    interpolation, periodic in θ and clamped at ±8 in θ̇, gives Q* of the noise-free
    domain; each SVM is then trained, as a fit trains its candidates (C = 10, the states
    scaled to [-1, 1]²), on ``size`` uniform states labelled by the best action of Q* (one
    positive set per action, all others negative), and judged in gymnasium's environment
    (100 episodes, reset seeds 0-99).

    Returns
    -------
    list of (size, kernel_gamma, mean reward)
        The last row's size is 0 for the greedy policy of Q* itself (the bound of the action
        set; kernel_gamma nan).
    """
    import math

    import gymnasium as gym
    import torch

    from torchdrcpi.domains import PendulumSwingUp
    from torchdrcpi.dominance import sets_from_masks
    from torchdrcpi.policies import Policy, SVMPolicy
    from torchdrcpi.svm import OneVsRestSVC

    dom = PendulumSwingUp(dtype=torch.float64)
    nt, nv = grid
    vmax = dom.params.max_speed
    th = torch.linspace(-math.pi, math.pi, nt + 1, dtype=torch.float64)[:-1]
    tv = torch.linspace(-vmax, vmax, nv, dtype=torch.float64)
    cells = torch.cartesian_prod(th, tv)

    def interp(v: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        ft = (s[:, 0] + math.pi) / (2 * math.pi) * nt
        i0 = ft.floor().long()
        wt, i0 = ft - i0, i0 % nt
        i1 = (i0 + 1) % nt
        fv = ((s[:, 1] + vmax) / (2 * vmax) * (nv - 1)).clamp(0, nv - 1 - 1e-9)
        j0 = fv.floor().long()
        wv = fv - j0
        return (
            v[i0, j0] * (1 - wt) * (1 - wv)
            + v[i1, j0] * wt * (1 - wv)
            + v[i0, j0 + 1] * (1 - wt) * wv
            + v[i1, j0 + 1] * wt * wv
        )

    def successors(s: torch.Tensor) -> list[tuple[torch.Tensor, torch.Tensor]]:
        n = s.shape[0]
        return [
            dom.step(s, torch.full((n,), a, dtype=torch.long))[:2] for a in range(dom.n_actions)
        ]

    steps = successors(cells)
    v = torch.zeros(nt, nv, dtype=torch.float64)
    for _ in range(5000):
        new = torch.stack([r + dom.gamma * interp(v, s2) for s2, r in steps]).amax(0)
        new = new.reshape(nt, nv)
        change = float((new - v).abs().max())
        v = new
        if change < 1e-6:
            break

    def q_star(s: torch.Tensor) -> torch.Tensor:
        return torch.stack([r + dom.gamma * interp(v, s2) for s2, r in successors(s)], dim=1)

    class Greedy(Policy):  # Q*'s greedy policy, played through gym.evaluate like a fit's
        domain = dom

        def __call__(self, states: torch.Tensor) -> torch.Tensor:
            return q_star(states).argmax(1)

        def save(self, path: Any) -> None:
            raise NotImplementedError("a benchmark's reference policy is not saved")

    env = gym.make("Pendulum-v1")
    rows = []
    for size in sizes:
        states = dom.sample_uniform(size, torch.Generator().manual_seed(0))
        positive = torch.nn.functional.one_hot(q_star(states).argmax(1), dom.n_actions).bool()
        sets = [
            (dom.scale(t.states), t.labels) for t in sets_from_masks(states, positive, ~positive)
        ]
        for kg in kernel_gammas:
            clf = OneVsRestSVC(kernel="rbf", C=10.0, gamma=kg, dtype=torch.float64).fit(sets)
            ev = torchdrcpi.gym.evaluate(SVMPolicy(dom, clf), env, episodes=100, batch=20)
            rows.append((size, kg, ev.mean_reward))
    greedy = torchdrcpi.gym.evaluate(Greedy(), env, episodes=100, batch=20)
    rows.append((0, math.nan, greedy.mean_reward))
    return rows


def load(path: str) -> list[dict[str, Any]]:
    """The rows of a JSONL record ([] if there is none)."""
    if not os.path.exists(path):
        return []
    drop_torn_tail(path)
    with open(path) as f:
        return [json.loads(line) for line in f if line.strip()]


def table(rows: list[dict[str, Any]]) -> str:
    """The rows as a markdown table: task, variant, seed, mean (min) reward, success,
    transitions, wall time."""
    lines = [
        "| task | variant | seed | mean reward | worst episode | success | transitions | wall s |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['task']} | {r['variant']} | {r['seed']} | {r['mean_reward']:.1f} | "
            f"{r['min_reward']:.1f} | {100 * r['success_rate']:.0f}% | "
            f"{r['transitions']:,} | {r['wall_s']:.0f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", choices=TASKS, required=True)
    parser.add_argument("--variants", nargs="+", choices=list(VARIANTS), default=["preset"])
    parser.add_argument("--seeds", type=int, nargs="+", default=list(range(100, 105)))
    parser.add_argument("--records", default="benchmarks/records/continuous_control.jsonl")
    parser.add_argument(
        "--reference",
        type=float,
        nargs="+",
        metavar="LEVEL",
        help="instead of fitting: the hand-written controller's mean reward with these levels",
    )
    parser.add_argument("--table", action="store_true", help="print the record's rows")
    parser.add_argument(
        "--exact-labels",
        type=int,
        nargs="+",
        metavar="SIZE",
        help="instead of fitting (Pendulum-v1): SVMs trained on SIZE states labelled by "
        "value iteration, for kernel_gamma 10, 30 and 100",
    )
    args = parser.parse_args(argv)
    if args.exact_labels:
        print("| states | kernel_gamma | mean reward |\n|---:|---:|---:|")
        for size, kg, mean in exact_labels_bound(args.exact_labels, [10.0, 30.0, 100.0]):
            name = f"{size} | {kg:g}" if size else "Q*'s greedy policy | –"
            print(f"| {name} | {mean:.1f} |")
        return
    if args.table:
        print(table([r for r in load(args.records) if r["task"] == args.task]), end="")
        return
    if args.reference:
        print(f"{args.task} reference {args.reference}: {reference(args.task, args.reference):.2f}")
        return
    done = {(r["task"], r["variant"], r["seed"]) for r in load(args.records)}
    for variant in args.variants:
        for seed in args.seeds:
            if (args.task, variant, seed) in done:
                continue
            row = run(args.task, variant, seed)
            append_line(args.records, json.dumps(row) + "\n")
            print(
                f"{args.task} {variant} seed {seed}: mean reward {row['mean_reward']:.2f} "
                f"(min {row['min_reward']:.1f}), {row['transitions']:,} transitions, "
                f"{row['wall_s']:.1f} s",
                flush=True,
            )


if __name__ == "__main__":
    main()
