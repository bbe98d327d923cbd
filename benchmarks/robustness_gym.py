"""The library's policies judged in simulators we did not write: gymnasium's own.

Fits mountain car and the acrobot with the library's defaults on the given seeds, then runs
each policy noise-free in gymnasium's ``MountainCar-v0`` and in ``AcrobotEnv`` set to the
domain's physics (``dt = 0.05``, ``book_or_nips = "nips"``), 100 episodes of up to 3000
steps (the library's success criterion), and prints, per seed, the fit's own success with
and without noise beside gymnasium's.

Run: ``python -m benchmarks.robustness_gym [--seeds 100-104] [--domain mountain_car]``
(needs the ``gym`` extra). About 10–60 s per seed and domain on a 2-core CPU.
"""

from __future__ import annotations

import argparse
import warnings

import torchdrcpi
from benchmarks._common import parse_seeds
from torchdrcpi import gym as tgym


def make_env(domain: str):
    """gymnasium's environment matching the built-in domain, 3000-step limit."""
    import gymnasium

    if domain == "mountain_car":
        return gymnasium.make("MountainCar-v0", max_episode_steps=3000)
    env = gymnasium.make("Acrobot-v1", max_episode_steps=3000)
    env.unwrapped.dt = 0.05
    env.unwrapped.book_or_nips = "nips"
    return env


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="100-104")
    parser.add_argument("--domain", action="append", choices=("mountain_car", "acrobot"))
    parser.add_argument("--kernel", default="rbf", choices=("rbf", "poly"))
    parser.add_argument("--episodes", type=int, default=100)
    args = parser.parse_args(argv)
    print(
        "| Domain | Kernel | Seed | Fit success (noise) | Fit success (noise-free) "
        "| gymnasium success | gymnasium mean steps |"
    )
    print("|---|---|---:|---:|---:|---:|---:|")
    for domain in args.domain or ["mountain_car", "acrobot"]:
        for seed in parse_seeds(args.seeds):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                r = torchdrcpi.fit(domain, kernel=args.kernel, seed=seed, progress=False)
            g = tgym.evaluate(r.policy, make_env(domain), episodes=args.episodes, seed=0)
            print(
                f"| {domain} | {args.kernel} | {seed} | {100 * r.evaluation.success_rate:.0f}% "
                f"| {100 * r.evaluation_noise_free.success_rate:.0f}% "
                f"| {100 * g.success_rate:.0f}% | {g.mean_steps:.0f} |",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
