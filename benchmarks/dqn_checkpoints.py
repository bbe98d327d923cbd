"""DQN's score along its training: the final model against the best checkpoint.

``benchmarks/gym_tasks.py`` judges each DQN run by its final model. The RL Zoo's training
script also evaluates during training and keeps the best model, and its published scores
are single runs. This script trains stable-baselines3's DQN with the Zoo's
hyper-parameters for one gymnasium id and seed, scores a checkpoint every ``--every``
steps on 20 episodes (reset seeds 0–19), and then scores the final model and the best
checkpoint on the benchmark's 100 episodes (reset seeds 0–99), so that the two readings
of "what DQN reaches" can be told apart.

Run: ``python benchmarks/dqn_checkpoints.py CartPole-v1 [--seed 0] [--every 25000]``.
Needs gymnasium and stable-baselines3 (benchmark-only dependencies).
"""

from __future__ import annotations

import argparse
import copy
import time

import torch
from gym_tasks import TASKS, ZOO, score  # benchmarks/ is the script's directory


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("task", choices=TASKS)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--every", type=int, default=25_000, help="steps between checkpoints")
    args = parser.parse_args(argv)
    if args.every < 1:
        parser.error(f"--every must be >= 1, got {args.every}")
    import gymnasium as gym
    from stable_baselines3 import DQN

    torch.set_num_threads(1)
    hp = dict(ZOO[args.task])
    total = hp.pop("n_timesteps")
    model = DQN("MlpPolicy", gym.make(args.task), seed=args.seed, verbose=0, **hp)
    print(f"| {args.task} DQN seed {args.seed}: steps | mean reward, 20 episodes | wall s |")
    print("|---:|---:|---:|")
    best, best_score, done, t0 = None, -float("inf"), 0, time.perf_counter()
    while done < total:
        chunk = min(args.every, total - done)
        model.learn(total_timesteps=chunk, reset_num_timesteps=done == 0)
        done += chunk
        mean = score(lambda o: int(model.predict(o, deterministic=True)[0]), args.task, 20)[0]
        print(f"| {done:,} | {mean:.1f} | {time.perf_counter() - t0:.0f} |", flush=True)
        if mean > best_score:
            best, best_score = copy.deepcopy(model.policy.state_dict()), mean
    final = score(lambda o: int(model.predict(o, deterministic=True)[0]), args.task)
    model.policy.load_state_dict(best)
    kept = score(lambda o: int(model.predict(o, deterministic=True)[0]), args.task)
    print()
    print("| model | mean reward (± std), 100 episodes |")
    print("|---|---:|")
    print(f"| final ({total:,} steps) | {final[0]:.1f} ± {final[1]:.1f} |")
    print(f"| best checkpoint (20 episodes: {best_score:.1f}) | {kept[0]:.1f} ± {kept[1]:.1f} |")


if __name__ == "__main__":
    main()
