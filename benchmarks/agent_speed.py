"""What one decision of a fitted policy costs in gymnasium, against the environment's step.

For each task (default ``CartPole-v1``): ``torchdrcpi.fit(id, seed=0)`` (or ``--policy
FILE`` of a saved policy), then on one core (``torch.set_num_threads(1)``):

- ``env.step`` in microseconds: the time of ``env.step(action)`` (gymnasium's own
  environment with its wrappers, resets included when an episode ends), per call;
- ``agent(obs)`` through torch (the path every call took before the NumPy actor:
  ``policy.act(agent.to_state(obs))``, a tensor per observation, the checked torch call)
  and through :func:`torchdrcpi.gym.agent`'s NumPy actor, per call, on the states of one
  episode;
- ``evaluate`` of 100 episodes (reset seeds 0-99), one at a time and with ``batch=100``,
  once through the NumPy actor and once through torch (a subclass that keeps the policy's
  torch ``__call__`` and so gets no NumPy actor), wall seconds.

Each per-call figure is the median over ``--repeats`` passes of ``--calls`` calls. On a
shared machine the absolute numbers move with the load; the ratios move less.

Run: ``python -m benchmarks.agent_speed [--tasks CartPole-v1 ...] [--policy FILE]``.
Needs gymnasium.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

import torchdrcpi
import torchdrcpi.gym
from torchdrcpi.policies import SVMPolicy


class TorchPathPolicy(SVMPolicy):
    """The same policy acting through torch: its own ``__call__``, so no NumPy actor."""

    def __init__(self, policy: SVMPolicy) -> None:
        super().__init__(policy.domain, policy.classifier)

    def __call__(self, states: torch.Tensor) -> torch.Tensor:
        return super().__call__(states)


def per_call_us(fn, args: list, repeats: int) -> float:
    """Median over ``repeats`` passes of the mean time of ``fn(x)`` for ``x`` in ``args``."""
    passes = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for x in args:
            fn(x)
        passes.append((time.perf_counter() - t0) / len(args) * 1e6)
    return statistics.median(passes)


def step_us(env, actions: list[int], repeats: int) -> float:
    """Median time of one ``env.step`` (a reset wherever an episode ended is not timed)."""
    passes = []
    for r in range(repeats):
        env.reset(seed=r)
        spent = 0.0
        for a in actions:
            t0 = time.perf_counter()
            _, _, terminated, truncated, _ = env.step(a)
            spent += time.perf_counter() - t0
            if terminated or truncated:
                env.reset()
        passes.append(spent / len(actions) * 1e6)
    return statistics.median(passes)


def episode_observations(env, act, calls: int) -> list[np.ndarray]:
    """Observations of the policy's own episodes (reset seeds 0, 1, ...), ``calls`` of them."""
    out, seed = [], 0
    obs, _ = env.reset(seed=seed)
    while len(out) < calls:
        out.append(obs)
        obs, _, terminated, truncated, _ = env.step(act(obs))
        if terminated or truncated:
            seed += 1
            obs, _ = env.reset(seed=seed)
    return out


def seconds(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def measure(task: str, policy, calls: int, repeats: int, episodes: int) -> dict:
    import gymnasium as gym

    env = gym.make(task)
    act = torchdrcpi.gym.agent(policy, env)
    observations = episode_observations(env, act, calls)
    actions = [act(o) for o in observations]
    row = {
        "task": task,
        "support vectors": sum(policy.n_support_vectors),
        "env.step us": step_us(env, actions, repeats),
        "agent torch us": per_call_us(lambda o: policy.act(act.to_state(o)), observations, repeats),
        "agent numpy us": per_call_us(act, observations, repeats),
    }
    torch_policy = TorchPathPolicy(policy)
    for name, p in (("numpy", policy), ("torch", torch_policy)):
        for batch in (1, episodes):
            row[f"evaluate {name} batch={batch} s"] = seconds(
                lambda p=p, batch=batch: torchdrcpi.gym.evaluate(
                    p, env, episodes=episodes, batch=batch
                )
            )
    same = torchdrcpi.gym.evaluate(policy, env, episodes=episodes) == torchdrcpi.gym.evaluate(
        torch_policy, env, episodes=episodes
    )
    row["numpy == torch episodes"] = same
    env.close()
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", nargs="+", default=["CartPole-v1"])
    parser.add_argument("--policy", help="a saved policy of the (single) task instead of a fit")
    parser.add_argument("--calls", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--episodes", type=int, default=100)
    args = parser.parse_args()
    torch.set_num_threads(1)
    rows = []
    for task in args.tasks:
        if args.policy:
            policy = torchdrcpi.load_policy(args.policy)
        else:
            policy = torchdrcpi.fit(task, seed=0, progress=False).policy
        rows.append(measure(task, policy, args.calls, args.repeats, args.episodes))
    keys = list(rows[0])
    width = max(len(k) for k in keys)
    print(f"{'':{width}}  " + "  ".join(f"{r['task']:>14}" for r in rows))
    for key in keys[1:]:
        cells = []
        for r in rows:
            value = r[key]
            text = f"{value:.1f}" if isinstance(value, float) and key.endswith("us") else None
            text = text or (f"{value:.2f}" if isinstance(value, float) else str(value))
            cells.append(f"{text:>14}")
        print(f"{key:{width}}  " + "  ".join(cells))
    for r in rows:
        print(
            f"{r['task']}: agent(obs) {r['agent numpy us'] / r['env.step us']:.2f}x env.step "
            f"(torch path {r['agent torch us'] / r['env.step us']:.1f}x)"
        )


if __name__ == "__main__":
    main()
