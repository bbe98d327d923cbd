"""gymnasium's own tasks, by gymnasium's yardstick: torchdrcpi against stable-baselines3's DQN.

For each task (``MountainCar-v0``, ``Acrobot-v1``, ``CartPole-v1``), on the same machine in
one run:

- torchdrcpi: ``torchdrcpi.fit(id, seed=s)`` with the id's settings
  (:mod:`torchdrcpi.domains.gym_ids`), one run per seed;
- DQN (stable-baselines3) with the RL Zoo's hyper-parameters for that id
  (rl-baselines3-zoo ``hyperparams/dqn.yml``, commit ce95481b), one run per DQN seed;
  for the Box-action ids (``Pendulum-v1``, ``MountainCarContinuous-v0``) SAC instead, at the
  Zoo's ``hyperparams/sac.yml`` (commit 00128b5d), one run per ``--dqn-seeds`` seed.

Every final policy is judged the same way, as stable-baselines3's ``evaluate_policy``
does: the mean (± std) undiscounted episode reward over 100 episodes of gymnasium's own
environment (reset seeds 0–99), deterministic actions, beside the success rate.

**Transitions.** DQN learns from one stream of environment steps: its count is the steps
``learn`` took (``model.num_timesteps``: whole ``train_freq`` batches, so 50,176 for
``CartPole-v1``'s 50,000). torchdrcpi learns with a *generative model*: it resets its simulator to
any state it likes and runs many rollouts at once, which a real environment does not
allow; its count is every transition it simulated (rollouts, candidate evaluations, the
speculative work of batched attempts and, with ``best_of > 1``, the runs not kept). The two
counts measure different kinds of access to the environment; read them side by side, not
as a ratio of sample efficiency.

Run: ``python -m benchmarks.gym_tasks [--seeds 0 1 ...] [--dqn-seeds 0] [--tasks ...]``,
``--quick`` for a smoke test with tiny settings (seconds, not a result). Needs gymnasium
and, for DQN, stable-baselines3 (a benchmark-only dependency; ``--no-dqn`` skips it,
``--no-torchdrcpi`` runs DQN alone). On a 2-core CPU the full run takes about 40 minutes
for torchdrcpi's 30 fits (35 of them for the acrobot's 10) and 1–7 minutes per DQN run
(``CartPole-v1`` about 1, ``MountainCar-v0`` 3, ``Acrobot-v1`` 5–7); ``--records FILE``
makes it resumable, and two processes (``--no-dqn`` and ``--no-torchdrcpi``) can share one
record, a process per core.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict, dataclass, field

import numpy as np
import torch

import torchdrcpi
import torchdrcpi.gym
from benchmarks._common import append_row, commit, platform_stamp, read_rows
from torchdrcpi.domains import gym_ids

TASKS = ("MountainCar-v0", "Acrobot-v1", "CartPole-v1", "Pendulum-v1", "MountainCarContinuous-v0")

# What a good DQN-family agent reaches (RL Zoo): stricter than gymnasium's reward_threshold
# for the acrobot (-100) and the cart-pole (475). "solved" below is gymnasium's threshold
# (Pendulum-v1 has none: the table's -160). The two Box-action ids: the mean rewards their
# fits are held to (benchmarks/continuous_control.py).
TARGETS = {
    "MountainCar-v0": -110.0,
    "Acrobot-v1": -80.0,
    "CartPole-v1": 500.0,
    "Pendulum-v1": -160.0,
    "MountainCarContinuous-v0": 93.5,
}

# The baseline of each id: DQN for the Discrete-action ids, SAC for the Box-action ones.
BASELINE = {
    "MountainCar-v0": "DQN",
    "Acrobot-v1": "DQN",
    "CartPole-v1": "DQN",
    "Pendulum-v1": "SAC",
    "MountainCarContinuous-v0": "SAC",
}

# rl-baselines3-zoo, hyperparams/sac.yml (commit 00128b5d46d497b772f3bd891ae9f520919e8971):
# Pendulum-v1 changes only the learning rate from SAC's defaults; MountainCarContinuous-v0
# is the Zoo's tuned gSDE entry (state-dependent exploration, log_std_init -3.67).
ZOO_SAC: dict[str, dict] = {
    "Pendulum-v1": {"n_timesteps": 20_000, "learning_rate": 1e-3},
    "MountainCarContinuous-v0": {
        "n_timesteps": 50_000,
        "learning_rate": 3e-4,
        "buffer_size": 50_000,
        "batch_size": 512,
        "ent_coef": 0.1,
        "train_freq": 32,
        "gradient_steps": 32,
        "gamma": 0.9999,
        "tau": 0.01,
        "learning_starts": 0,
        "use_sde": True,
        "policy_kwargs": {"log_std_init": -3.67, "net_arch": [64, 64]},
    },
}

# rl-baselines3-zoo, hyperparams/dqn.yml (commit ce95481b041fe5314c1b2f1a53940d169b9253fc):
# the settings behind the Zoo's published DQN scores (CartPole-v1 500 at 50k steps,
# MountainCar-v0 -100.8 at 120k, Acrobot-v1 -76.6 at 100k). gradient_steps=-1: as many
# gradient steps as environment steps since the last update.
ZOO: dict[str, dict] = {
    "CartPole-v1": {
        "n_timesteps": 50_000,
        "learning_rate": 2.3e-3,
        "batch_size": 64,
        "buffer_size": 100_000,
        "learning_starts": 1000,
        "gamma": 0.99,
        "target_update_interval": 10,
        "train_freq": 256,
        "gradient_steps": 128,
        "exploration_fraction": 0.16,
        "exploration_final_eps": 0.04,
        "policy_kwargs": {"net_arch": [256, 256]},
    },
    "MountainCar-v0": {
        "n_timesteps": 120_000,
        "learning_rate": 4e-3,
        "batch_size": 128,
        "buffer_size": 10_000,
        "learning_starts": 1000,
        "gamma": 0.98,
        "target_update_interval": 600,
        "train_freq": 16,
        "gradient_steps": 8,
        "exploration_fraction": 0.2,
        "exploration_final_eps": 0.07,
        "policy_kwargs": {"net_arch": [256, 256]},
    },
    "Acrobot-v1": {
        "n_timesteps": 100_000,
        "learning_rate": 6.3e-4,
        "batch_size": 128,
        "buffer_size": 50_000,
        "learning_starts": 0,
        "gamma": 0.99,
        "target_update_interval": 250,
        "train_freq": 4,
        "gradient_steps": -1,
        "exploration_fraction": 0.12,
        "exploration_final_eps": 0.1,
        "policy_kwargs": {"net_arch": [256, 256]},
    },
}

# --quick: enough to run every code path once
QUICK_FIT = dict(
    attempts=2, n_rollouts=2, horizon=20, n_uniform=30, n_directed=10, max_iterations=2
)
QUICK_DQN_STEPS = 2000


@dataclass
class Row:
    """One method, task and seed: the final policy's score and what it cost."""

    task: str
    method: str
    seed: int
    mean_reward: float
    std_reward: float
    success_rate: float
    transitions: int
    wall_s: float
    solved: bool
    meets_target: bool
    # where it ran (FitResult.platform; older rows have none): fits are reproducible from
    # their seed on one platform, not across processors
    platform: dict[str, str] = field(default_factory=dict)


def score(act, gym_id: str, episodes: int = 100) -> tuple[float, float, float]:
    """Mean and std episode reward and success rate of ``act`` over reset seeds 0..episodes-1."""
    import gymnasium as gym

    env = gym.make(gym_id)
    task = gym_ids.get(gym_id)
    totals, wins = [], 0
    for k in range(episodes):
        obs, _ = env.reset(seed=k)
        total, steps = 0.0, 0
        while True:
            obs, reward, terminated, truncated, _ = env.step(act(obs))
            total, steps = total + float(reward), steps + 1
            if terminated or truncated:
                break
        totals.append(total)
        # cart-pole and pendulum succeed by lasting the limit; the goal tasks by terminating
        # before it
        goal = torchdrcpi.domains.make(task.domain).termination_is_success
        wins += terminated if goal else (steps == task.max_episode_steps)
    env.close()
    t = np.asarray(totals)
    return float(t.mean()), float(t.std()), wins / episodes


def fit_transitions(r) -> int:
    """Every transition a fit simulated: rollouts, evaluations, batched attempts' extra
    work and, with ``best_of > 1``, the runs not kept."""
    return (
        r.simulation_steps
        + r.evaluation_steps
        + r.speculative.simulation_steps
        + r.speculative.evaluation_steps
        + r.other_runs.simulation_steps
        + r.other_runs.evaluation_steps
    )


def run_torchdrcpi(gym_id: str, seed: int, quick: bool) -> Row:
    import gymnasium as gym

    t0 = time.perf_counter()
    r = torchdrcpi.fit(gym_id, seed=seed, progress=False, **(QUICK_FIT if quick else {}))
    wall = time.perf_counter() - t0
    transitions = fit_transitions(r)
    act = torchdrcpi.gym.agent(r.policy, gym.make(gym_id))
    mean, std, success = score(act, gym_id)
    threshold = gym_ids.get(gym_id).reward_threshold
    return Row(
        gym_id,
        "torchdrcpi",
        seed,
        mean,
        std,
        success,
        transitions,
        wall,
        mean >= threshold,
        mean >= TARGETS[gym_id],
        {"commit": commit(), **r.platform},
    )


def _run_sb3(algorithm: str, zoo: dict, gym_id: str, seed: int, quick: bool, discrete: bool) -> Row:
    """Train stable-baselines3's ``algorithm`` ("DQN" or "SAC") with the RL Zoo settings
    ``zoo[gym_id]`` and score its deterministic policy as ours is scored."""
    import gymnasium as gym
    import stable_baselines3

    hp = dict(zoo[gym_id])
    steps = hp.pop("n_timesteps")
    if quick:
        steps = QUICK_DQN_STEPS
        if "learning_starts" in hp:
            hp["learning_starts"] = min(hp["learning_starts"], 500)
    where = platform_stamp("cpu")
    t0 = time.perf_counter()
    model = getattr(stable_baselines3, algorithm)(
        "MlpPolicy", gym.make(gym_id), seed=seed, verbose=0, **hp
    )
    model.learn(total_timesteps=steps)
    wall = time.perf_counter() - t0

    def act(o):
        a = model.predict(o, deterministic=True)[0]
        return int(a) if discrete else a

    mean, std, success = score(act, gym_id)
    threshold = gym_ids.get(gym_id).reward_threshold
    return Row(
        gym_id,
        algorithm,
        seed,
        mean,
        std,
        success,
        # the environment steps it took: learn() collects train_freq steps at a time, so
        # it can pass total_timesteps (CartPole-v1: 50,176 of 50,000)
        int(model.num_timesteps),
        wall,
        mean >= threshold,
        mean >= TARGETS[gym_id],
        where,
    )


def run_dqn(gym_id: str, seed: int, quick: bool) -> Row:
    return _run_sb3("DQN", ZOO, gym_id, seed, quick, discrete=True)


def run_sac(gym_id: str, seed: int, quick: bool) -> Row:
    return _run_sb3("SAC", ZOO_SAC, gym_id, seed, quick, discrete=False)


def load_records(path: str) -> dict[tuple[str, str, int], Row]:
    """The rows of a JSONL record, by (task, method, seed); {} if the file does not exist."""
    rows = {}
    for line in read_rows(path):  # a row a killed run left torn runs again
        r = Row(**line)
        rows[(r.task, r.method, r.seed)] = r
    return rows


def append_record(path: str, row: Row) -> None:
    """Append one row as a JSON line, flushed to disk (a killed run keeps what it finished)."""
    append_row(path, asdict(row))


def _ratio(wall: float, dqn: float) -> str:
    """torchdrcpi's wall time over DQN's: ``1/n`` when faster (one decimal under 10),
    ``n.n×`` when slower."""
    if wall > dqn:
        return f"{wall / dqn:.1f}×"
    n = dqn / wall
    return f"1/{n:.1f}" if n < 10 else f"1/{n:.0f}"  # 1/1.7 rather than a rounded 1/2


def summary(rows: list[Row]) -> str:
    """Per task and method: seeds solved, worst and mean reward, mean transitions and wall
    time, and torchdrcpi's wall time as a fraction of DQN's (means over seeds)."""
    lines = [
        "| task | method | seeds | solved | at target | worst mean reward | mean of means | "
        "transitions (mean) | wall s (mean) | wall time / DQN's (SAC's) |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for task in dict.fromkeys(r.task for r in rows):
        dqn = [r.wall_s for r in rows if r.task == task and r.method == BASELINE[task]]
        for method in ("torchdrcpi", BASELINE[task]):
            rs = [r for r in rows if r.task == task and r.method == method]
            if not rs:
                continue
            wall = float(np.mean([r.wall_s for r in rs]))
            ratio = _ratio(wall, float(np.mean(dqn))) if dqn and method == "torchdrcpi" else ""
            lines.append(
                f"| {task} | {method} | {len(rs)} | {sum(r.solved for r in rs)}/{len(rs)} | "
                f"{sum(r.meets_target for r in rs)}/{len(rs)} | "
                f"{min(r.mean_reward for r in rs):.1f} | "
                f"{np.mean([r.mean_reward for r in rs]):.1f} | "
                f"{np.mean([r.transitions for r in rs]):,.0f} | {wall:.1f} | {ratio} |"
            )
    return "\n".join(lines) + "\n"


def table(rows: list[Row]) -> str:
    """The rows as a markdown table."""
    lines = [
        "| task | method | seed | mean reward (± std) | success | transitions | wall s | solved "
        "| target |",
        "|---|---|---:|---:|---:|---:|---:|:---:|:---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r.task} | {r.method} | {r.seed} | {r.mean_reward:.1f} ± {r.std_reward:.1f} | "
            f"{100 * r.success_rate:.0f}% | {r.transitions:,} | {r.wall_s:.1f} | "
            f"{'yes' if r.solved else 'no'} | {'yes' if r.meets_target else 'no'} |"
        )
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", choices=TASKS, default=list(TASKS))
    parser.add_argument("--seeds", type=int, nargs="+", default=list(range(10)))
    parser.add_argument("--dqn-seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--no-dqn", action="store_true", help="torchdrcpi only")
    parser.add_argument(
        "--no-torchdrcpi",
        action="store_true",
        help="DQN only (e.g. a second process beside a --no-dqn one, on the same --records)",
    )
    parser.add_argument("--quick", action="store_true", help="tiny settings: a smoke test")
    parser.add_argument("--json", metavar="FILE", help="also write the rows as JSON")
    parser.add_argument(
        "--records",
        metavar="FILE",
        help="resumable JSONL record: rows already there are not run again, new rows are "
        "appended as they finish",
    )
    args = parser.parse_args(argv)
    if args.no_dqn and args.no_torchdrcpi:
        parser.error("--no-dqn and --no-torchdrcpi leave nothing to run")
    torch.set_num_threads(1)
    done = load_records(args.records) if args.records else {}
    rows = []

    def run(method: str, gym_id: str, seed: int) -> None:
        key = (gym_id, method, seed)
        if key in done:
            rows.append(done[key])
        else:
            fn = {"torchdrcpi": run_torchdrcpi, "DQN": run_dqn, "SAC": run_sac}[method]
            rows.append(fn(gym_id, seed, args.quick))
            if args.records:
                append_record(args.records, rows[-1])
        print(table(rows[-1:]).splitlines()[-1], flush=True)

    for gym_id in args.tasks:
        if not args.no_torchdrcpi:
            for seed in args.seeds:
                run("torchdrcpi", gym_id, seed)
        if not args.no_dqn:
            for seed in args.dqn_seeds:
                run(BASELINE[gym_id], gym_id, seed)
    print()
    print(table(rows), end="")
    print()
    print(summary(rows), end="")
    if args.json:
        from torchdrcpi._io import atomic_write

        atomic_write(args.json, json.dumps([asdict(r) for r in rows], indent=1), "--json")


if __name__ == "__main__":
    main()
