"""DQN's score along its training: the final model against the best checkpoint.

``benchmarks/gym_tasks.py`` judges each DQN run by its final model. The RL Zoo's training
script also evaluates during training and keeps the best model, and its published scores
are single runs. This script trains stable-baselines3's DQN with the Zoo's
hyper-parameters for one gymnasium id and seed, scores a checkpoint every ``--every``
steps on 20 episodes (reset seeds 0–19), and then scores the final model and the best
checkpoint on the benchmark's 100 episodes (reset seeds 0–99), so that the two readings
of "what DQN reaches" can be told apart.

Run: ``python -m benchmarks.dqn_checkpoints CartPole-v1 [--seed 0] [--every 25000]``.
Needs gymnasium and stable-baselines3 (benchmark-only dependencies).
"""

from __future__ import annotations

import argparse
import copy
import time

import torch

from benchmarks.gym_tasks import TASKS, ZOO, score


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
    from stable_baselines3.common.callbacks import BaseCallback

    torch.set_num_threads(1)
    hp = dict(ZOO[args.task])
    total = hp.pop("n_timesteps")
    model = DQN("MlpPolicy", gym.make(args.task), seed=args.seed, verbose=0, **hp)
    print(f"| {args.task} DQN seed {args.seed}: steps | mean reward, 20 episodes | wall s |")
    print("|---:|---:|---:|")
    kept = {"score": -float("inf"), "state": None}
    t0 = time.perf_counter()

    def act(obs):
        return int(model.predict(obs, deterministic=True)[0])

    class Checkpoints(BaseCallback):
        """Scores the model every ``--every`` steps inside one ``learn`` call (splitting
        the call would restart the exploration schedule)."""

        def _on_step(self) -> bool:
            if self.num_timesteps % args.every == 0:
                mean = score(act, args.task, 20)[0]
                wall = time.perf_counter() - t0
                print(f"| {self.num_timesteps:,} | {mean:.1f} | {wall:.0f} |", flush=True)
                if mean > kept["score"]:
                    kept.update(score=mean, state=copy.deepcopy(model.policy.state_dict()))
            return True

    model.learn(total_timesteps=total, callback=Checkpoints())
    final = score(act, args.task)
    best_score = kept["score"]
    if kept["state"] is not None:
        model.policy.load_state_dict(kept["state"])
    kept = score(act, args.task)
    print()
    print("| model | mean reward (± std), 100 episodes |")
    print("|---|---:|")
    print(f"| final ({model.num_timesteps:,} steps) | {final[0]:.1f} ± {final[1]:.1f} |")
    print(f"| best checkpoint (20 episodes: {best_score:.1f}) | {kept[0]:.1f} ± {kept[1]:.1f} |")


if __name__ == "__main__":
    main()
