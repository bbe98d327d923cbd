"""Transitions to a successful mountain-car policy: torchdrcpi's DRCPI against DQN.

DQN (stable-baselines3, the RL Zoo's tuned hyper-parameters for ``MountainCar-v0``) learns
from one environment stream; every ``--eval-every`` environment steps its greedy policy is
evaluated on 100 episodes of gymnasium's own ``MountainCarEnv`` (200-step limit) and we
report the environment steps at which it first reaches the goal in ≥ 95% of them. DRCPI
learns with a generative model (it resets the simulator to any state and runs thousands
of rollouts at once); we report all the transitions it simulated — rollouts, candidate
evaluations and speculative work — and the success of its final policy on the same
gymnasium episodes, without noise (``torchdrcpi.gym`` is not needed: the adapter below
maps gymnasium's observation, which is already the domain's state order).

Run: ``python -m benchmarks.dqn_mountain_car [--seeds 0 1 2] [--timesteps 120000]``
(needs ``stable-baselines3``, a benchmark-only dependency).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

import torchdrcpi
from benchmarks.gym_tasks import ZOO as _GYM_ZOO

# the RL Zoo's MountainCar-v0 settings, defined once in gym_tasks.py (benchmarks/ is the
# script's directory)
ZOO = {k: v for k, v in _GYM_ZOO["MountainCar-v0"].items() if k != "n_timesteps"}


def gym_success(act, episodes: int = 100, seed: int = 0) -> float:
    """Fraction of gymnasium MountainCar-v0 episodes (200 steps) that reach the goal."""
    import gymnasium as gym

    env = gym.make("MountainCar-v0")
    wins = 0
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        for _ in range(200):
            obs, _, terminated, truncated, _ = env.step(act(obs))
            if terminated or truncated:
                wins += int(terminated)
                break
    env.close()
    return wins / episodes


def run_dqn(seed: int, timesteps: int, eval_every: int) -> dict:
    import gymnasium as gym
    from stable_baselines3 import DQN
    from stable_baselines3.common.callbacks import BaseCallback

    first = {"steps": None}

    class Probe(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % eval_every == 0 and first["steps"] is None:

                def act(obs):
                    return int(self.model.predict(obs, deterministic=True)[0])

                if gym_success(act, episodes=100, seed=10_000) >= 0.95:
                    first["steps"] = self.num_timesteps
            return True

    t0 = time.perf_counter()
    model = DQN("MlpPolicy", gym.make("MountainCar-v0"), seed=seed, verbose=0, **ZOO)
    model.learn(total_timesteps=timesteps, callback=Probe())
    final = gym_success(lambda o: int(model.predict(o, deterministic=True)[0]), 100, 10_000)
    return {"steps_to_95": first["steps"], "final": final, "seconds": time.perf_counter() - t0}


def run_drcpi(seed: int) -> dict:
    t0 = time.perf_counter()
    r = torchdrcpi.fit("mountain_car", seed=seed, progress=False)
    policy = r.policy

    def act(obs):
        s = torch.as_tensor(np.asarray(obs, dtype=np.float64))[None]
        return int(policy(s)[0])

    transitions = (
        r.simulation_steps
        + r.evaluation_steps
        + r.speculative.simulation_steps
        + r.speculative.evaluation_steps
    )
    return {
        "transitions": transitions,
        "rollout_transitions": r.simulation_steps,
        "final": gym_success(act, 100, 10_000),
        "seconds": time.perf_counter() - t0,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--timesteps", type=int, default=120_000)
    parser.add_argument("--eval-every", type=int, default=10_000)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(
        f"{'method':<8} {'seed':>4} {'transitions to >=95%':>22} {'final success':>14} "
        f"{'wall s':>7}"
    )
    for seed in args.seeds:
        d = run_drcpi(seed)
        print(
            f"{'DRCPI':<8} {seed:>4} {d['transitions']:>22,} {100 * d['final']:>13.0f}% "
            f"{d['seconds']:>7.1f}   (rollouts {d['rollout_transitions']:,})",
            flush=True,
        )
        q = run_dqn(seed, args.timesteps, args.eval_every)
        steps = f"{q['steps_to_95']:,}" if q["steps_to_95"] else f"not within {args.timesteps:,}"
        print(
            f"{'DQN':<8} {seed:>4} {steps:>22} {100 * q['final']:>13.0f}% {q['seconds']:>7.1f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
