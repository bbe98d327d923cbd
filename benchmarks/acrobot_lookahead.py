"""How far an ``Acrobot-v1`` policy is from one exact improvement step, and whether an SVM
learns that step.

``Acrobot-v1`` is deterministic, so from any state the number of steps to the goal of
"take action a, then follow π" is exact after one noise-free rollout. The *lookahead
policy* of π takes, at every state, the action with the fewest such steps (π's own action
on ties): one step of exact policy iteration, with the simulator consulted at every
decision. By the policy improvement theorem it is never worse than π. It needs the
simulator to act (the library has it as a planner, ``LookaheadPolicy``); here it measures
how much a classifier would gain if it could reproduce that step.

For each seed this script fits ``torchdrcpi.fit("Acrobot-v1", seed=s)`` (or loads a saved
result), then reports, noise-free in torchdrcpi's simulator from starts of gymnasium's
reset distribution:

- π's mean steps to the goal, and its mean reward in gymnasium's own environment;
- the lookahead policy's mean steps from its own starts, its mean reward in gymnasium's
  environment (gymnasium steps the episodes, the lookahead runs in torchdrcpi's simulator),
  and at how many of the states it visits it acts differently from π ("changed" states);
- SVMs trained on the lookahead policy's choices along its trajectories (for every state:
  the chosen action positive, the strictly worse ones negative), for several costs C and
  widths γ: the share of the changed states whose choice each reproduces, the share of the
  other states where it keeps π's action, its mean steps, and its mean reward in gymnasium;
- how local the lookahead's changes are: at a changed state's nearest visited neighbour (in
  the SVMs' scaled space), how often the changed choice is also a best action there; and,
  for comparison, how often π's action is a best action at the other states' neighbours;
  and π's median decision margin (its best minus its second decision value) at both kinds.

Run: ``python -m benchmarks.acrobot_lookahead [--seeds 100 101] [--starts 150]
[--results DIR]`` (``--results``: reuse ``DIR/Acrobot-v1_<seed>.pt`` files and save new
fits there). About 5 minutes per seed on a 2-core CPU, most of it the fit; needs gymnasium.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

import torch

import torchdrcpi
import torchdrcpi.gym
from torchdrcpi.episodes import simulate
from torchdrcpi.policies import LookaheadPolicy, SVMPolicy
from torchdrcpi.svm import OneVsRestSVC

SVM_GRID = [(10.0, 1.0), (100.0, 10.0), (1000.0, 50.0)]  # (C, γ); the id fits with (10, 1)
CAP = 500  # gymnasium's episode limit: a rollout that does not reach the goal counts CAP + 1


def steps_to_goal(quiet, policy, starts: torch.Tensor) -> torch.Tensor:
    """``[N]`` noise-free episode lengths (CAP where the goal is not reached)."""
    ep = simulate(quiet, policy, starts, max_steps=CAP)
    return torch.where(ep.terminated, ep.lengths, torch.full_like(ep.lengths, CAP))


def action_steps(quiet, policy, states: torch.Tensor) -> torch.Tensor:
    """``[n, A]`` exact steps to the goal of "action a, then π" (CAP + 1: not within CAP)."""
    n, A = states.shape[0], quiet.n_actions
    first = torch.arange(A, device=states.device).repeat(n)
    ep = simulate(quiet, policy, states.repeat_interleave(A, 0), first_actions=first, max_steps=CAP)
    lengths = torch.where(ep.terminated, ep.lengths, torch.full_like(ep.lengths, CAP + 1))
    return lengths.view(n, A)


def lookahead_choice(steps: torch.Tensor, own: torch.Tensor) -> torch.Tensor:
    """``[n]`` the lookahead's action: π's own (``own``) where it is among the fewest
    ``steps``, else the first action with the fewest."""
    keep = steps.gather(1, own[:, None])[:, 0] == steps.min(1).values
    return torch.where(keep, own, steps.argmin(1))


def lookahead_episodes(quiet, policy, starts: torch.Tensor):
    """The lookahead policy from ``starts``, all episodes in one batch.

    Returns the states it decided in ``[m, d]``, their action steps ``[m, A]``, π's action
    there ``[m]``, and every episode's length ``[N]``.
    """
    s, alive = starts, torch.arange(starts.shape[0])
    lengths = torch.zeros(starts.shape[0], dtype=torch.long)
    seen, steps, own = [], [], []
    for _ in range(CAP):
        if s.shape[0] == 0:
            break
        q = action_steps(quiet, policy, s)
        mine = policy(s).long()
        seen.append(s), steps.append(q), own.append(mine)
        s, _, terminated = quiet.step(s, lookahead_choice(q, mine), None, validate=False)
        lengths[alive] += 1
        alive, s = alive[~terminated], s[~terminated]
    return torch.cat(seen), torch.cat(steps), torch.cat(own), lengths


def distil(domain, config, states, steps, own, C: float, gamma: float) -> SVMPolicy:
    """A one-vs-rest SVM on the lookahead policy's choices (positive) and the strictly worse
    actions (negative); actions tied with the choice are left out of their problem."""
    tied = steps == steps.min(1, keepdim=True).values
    chosen = lookahead_choice(steps, own)
    positive = torch.zeros_like(tied)
    positive[torch.arange(len(chosen)), chosen] = True
    negative = ~tied
    svm = dataclasses.replace(config.svm, C=C, kernel_gamma=gamma)
    clf = OneVsRestSVC(**svm.params, device=domain.device, dtype=domain.dtype)
    sets = []
    for a in range(domain.n_actions):
        rows = positive[:, a] | negative[:, a]
        labels = torch.where(positive[rows, a], 1.0, -1.0).to(domain.dtype)
        sets.append((domain.scale(states[rows]), labels))
    return SVMPolicy(domain, clf.fit(sets))


def neighbour_agreement(domain, states, steps, chosen, rows, limit=2000) -> tuple[float, float]:
    """For the first ``limit`` of ``rows``: how often ``chosen`` is also a best action at the
    nearest other visited state (scaled space), and that neighbour's median distance."""
    idx = rows.nonzero()[:limit, 0]
    z = domain.scale(states)
    d = torch.cdist(z[idx], z)
    d[torch.arange(len(idx)), idx] = float("inf")
    nearest = d.min(1)
    best = steps == steps.min(1, keepdim=True).values
    agree = best[nearest.indices, chosen[idx]].double().mean().item()
    return agree, nearest.values.median().item()


def gym_reward(policy) -> float:
    import gymnasium as gym

    return torchdrcpi.gym.evaluate(policy, gym.make("Acrobot-v1")).mean_reward


def lookahead_gym_reward(policy) -> float:
    """The lookahead policy's mean episode reward in gymnasium's own ``Acrobot-v1`` (reset
    seeds 0–99): the library's :class:`~torchdrcpi.policies.LookaheadPolicy` over
    gymnasium's 500-step limit (its returns rank actions as the steps above do), gymnasium
    stepping the episodes side by side."""
    import gymnasium as gym

    planner = LookaheadPolicy(policy, horizon=CAP)
    return torchdrcpi.gym.evaluate(planner, gym.make("Acrobot-v1"), batch=100).mean_reward


def fitted(seed: int, folder: str | None):
    path = os.path.join(folder, f"Acrobot-v1_{seed}.pt") if folder else None
    if path and os.path.exists(path):
        return torchdrcpi.load_result(path)
    result = torchdrcpi.fit("Acrobot-v1", seed=seed, progress=False)
    if path:
        result.save(path)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="*", default=[100, 101, 102])
    parser.add_argument("--starts", type=int, default=150, help="lookahead episodes per seed")
    parser.add_argument("--eval-starts", type=int, default=200)
    parser.add_argument("--results", default=None, help="folder of saved fits to reuse")
    args = parser.parse_args()
    torch.set_num_threads(1)
    if args.results:
        os.makedirs(args.results, exist_ok=True)
    header = (
        f"{'seed':>5} {'policy':<28}{'steps':>8}{'gym reward':>12}"
        f"{'changed kept':>14}{'others kept':>13}{'SVs':>8}{'time s':>8}"
    )
    print(header)
    print("-" * len(header))
    for seed in args.seeds:
        t0 = time.perf_counter()
        result = fitted(seed, args.results)
        domain, config, policy = result.domain, result.config, result.policy
        quiet = domain.without_noise()
        gen = torch.Generator(device=domain.device).manual_seed(1_000_003 * (seed + 1))
        ev = domain.sample_initial(args.eval_starts, gen)
        starts = domain.sample_initial(args.starts, gen)
        mean = steps_to_goal(quiet, policy, ev).double().mean().item()
        sv = sum(policy.n_support_vectors)
        row = f"{seed:>5} {'π (the fit)':<28}{mean:>8.2f}{gym_reward(policy):>12.2f}"
        print(f"{row}{'':>14}{'':>13}{sv:>8}{time.perf_counter() - t0:>8.1f}", flush=True)

        t0 = time.perf_counter()
        states, steps, own, lengths = lookahead_episodes(quiet, policy, starts)
        changed = steps.gather(1, own[:, None])[:, 0] > steps.min(1).values
        note = f"{int(changed.sum())}/{len(own)} changed"
        look = lookahead_gym_reward(policy)
        row = f"{seed:>5} {'lookahead of π':<28}{lengths.double().mean().item():>8.2f}{look:>12.2f}"
        print(f"{row}{note:>27}{'':>8}{time.perf_counter() - t0:>8.1f}", flush=True)

        best = steps.min(1, keepdim=True).values
        chosen = lookahead_choice(steps, own)
        agree, dist = neighbour_agreement(domain, states, steps, chosen, changed)
        agree_others, _ = neighbour_agreement(domain, states, steps, chosen, ~changed)
        top2 = policy.decision_function(states).detach().topk(2, dim=1).values
        margin = top2[:, 0] - top2[:, 1]  # π's decision margin: small near its boundaries
        print(
            f"{seed:>5}   changed choice also best at the nearest visited state: {agree:.0%} "
            f"(median distance {dist:.3f}); π's action at the other states': {agree_others:.0%}"
            f"; π's median margin {margin[changed].median():.2f} at changed states, "
            f"{margin[~changed].median():.2f} at the others",
            flush=True,
        )
        for C, gamma in SVM_GRID:
            t0 = time.perf_counter()
            cand = distil(domain, config, states, steps, own, C, gamma)
            act = cand(states).long()
            good = steps.gather(1, act[:, None])[:, 0] == best[:, 0]
            kept_changed = good[changed].double().mean().item()
            kept_others = (act[~changed] == own[~changed]).double().mean().item()
            mean = steps_to_goal(quiet, cand, ev).double().mean().item()
            label = f"SVM on it, C={C:g} γ={gamma:g}"
            row = f"{seed:>5} {label:<28}{mean:>8.2f}{gym_reward(cand):>12.2f}"
            row += f"{kept_changed:>14.1%}{kept_others:>13.1%}{sum(cand.n_support_vectors):>8}"
            print(f"{row}{time.perf_counter() - t0:>8.1f}", flush=True)


if __name__ == "__main__":
    main()
