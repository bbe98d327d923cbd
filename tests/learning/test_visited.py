"""Probes from the states π_k visits from D (``visited_fraction``), checked by hand on the
walk, whose episodes are deterministic without noise."""

import random

import pytest
import torch

import torchdrcpi
from tests.learning.batched_runs import random_config as _random_config
from tests.learning.batched_runs import same_runs as _same_runs
from tests.walk import Walk
from torchdrcpi._streams import Streams as _Streams
from torchdrcpi.config import Config
from torchdrcpi.episodes import visited_states
from torchdrcpi.policies import SVMPolicy


class Always:
    """A policy that takes one action everywhere."""

    def __init__(self, action: int) -> None:
        self.action = action

    def __call__(self, states):
        return torch.full((states.shape[0],), self.action, dtype=torch.long)


def _path(domain, policy, max_steps):
    """The states one noise-free episode from x = 0 is in before each of its transitions,
    stepped one state at a time."""
    s, out = torch.zeros(1, 1, dtype=domain.dtype), []
    for _ in range(max_steps):
        out.append(float(s[0, 0]))
        s, _, terminated = domain.step(s, policy(s))
        if bool(terminated[0]):
            break
    return out


def test_visited_states_are_the_states_of_the_episodes_before_each_decision():
    walk = Walk(step=0.25)
    gen = torch.Generator().manual_seed(0)
    # right every step: x = 0, 0.25, 0.5, 0.75 before its 4 transitions; x = 1 terminates
    v = visited_states(walk, Always(1), 12, episodes=3, max_steps=50, generator=gen)
    assert (v.pool, v.transitions) == (12, 12)
    assert sorted(v.states[:, 0].tolist()) == sorted([0.0, 0.25, 0.5, 0.75] * 3)
    # cut by max_steps: 2 decisions per episode
    v = visited_states(walk, Always(1), 4, episodes=2, max_steps=2, generator=gen)
    assert (v.pool, v.transitions) == (4, 4)
    assert sorted(v.states[:, 0].tolist()) == [0.0, 0.0, 0.25, 0.25]
    # more states than the pool: drawn with replacement, all from the pool
    v = visited_states(walk, Always(0), 20, episodes=1, max_steps=5, generator=gen)
    assert v.pool == 5 and v.states.shape == (20, 1)
    assert set(v.states[:, 0].tolist()) <= {0.0, -0.25, -0.5, -0.75, -1.0}
    # the same generator seed, the same draw
    a, b = (
        visited_states(walk, Always(1), 5, episodes=4, max_steps=9, generator=g).states
        for g in (torch.Generator().manual_seed(7), torch.Generator().manual_seed(7))
    )
    assert torch.equal(a, b)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"n": -1}, "n must be an integer >= 0"),
        ({"episodes": 0}, "episodes must be an integer >= 1"),
        ({"max_steps": 2.5}, "max_steps must be an integer >= 1"),
    ],
)
def test_visited_states_refuses_bad_counts(kw, match):
    args = {"n": 3, "episodes": 2, "max_steps": 4, **kw}
    n = args.pop("n")
    with pytest.raises(ValueError, match=match):
        visited_states(Walk(), Always(1), n, generator=torch.Generator(), **args)


def test_config_checks_visited_fraction():
    assert Config(visited_fraction=0.5).probes.visited_fraction == 0.5
    assert Config().visited_fraction == 0.0  # the paper's probes
    for bad in (-0.1, 1.5, "half", float("nan")):
        with pytest.raises(ValueError, match="visited_fraction"):
            Config(visited_fraction=bad)


@pytest.mark.parametrize("case", range(6))
def test_uniform_probes_after_pi0_come_from_the_states_pi_k_visits(case):
    rng = random.Random(7000 + case)
    kw = _random_config(rng)
    kw.update(algorithm="rcpi", U=12, visited_fraction=rng.choice([0.5, 1.0]), restarts=2)
    kw.update(keep_improving=True, max_iterations=3)
    walk = Walk(step=rng.choice([0.25, 0.5]))
    result = torchdrcpi.fit(walk, seed=case, progress=False, **kw)
    n_visited = round(kw["visited_fraction"] * 12)
    policy, checked = None, 0
    for rec in result.history:
        if isinstance(policy, SVMPolicy):  # after π0: the first n_visited probes are visited
            path = set(_path(walk, policy, kw["evaluation_steps"]))
            assert set(rec.probe_states[:n_visited, 0].tolist()) <= path
            streams = _Streams(case, walk.device)
            gen = streams.generator("visited", rec.iteration, rec.attempt)
            again = visited_states(
                walk,
                policy,
                n_visited,
                episodes=kw["evaluation_episodes"],
                max_steps=kw["evaluation_steps"],
                generator=gen,
            )
            assert torch.equal(rec.probe_states[:n_visited], again.states)
            # the rest are uniform, from the attempt's own stream
            gen = streams.generator("probes", rec.iteration, rec.attempt)
            uniform = walk.sample_uniform(12 - n_visited, gen)
            assert torch.equal(rec.probe_states[n_visited:], uniform)
            # the episodes that found them are counted with the rollouts
            assert rec.simulation_steps >= again.transitions
            checked += 1
        else:
            assert rec.probe_states.shape == (12, 1)
        if rec.accepted:
            policy = rec.candidate
    if result.iterations:
        assert checked >= 1


@pytest.mark.parametrize("case", range(6))
def test_batched_iteration_equals_sequential_with_visited_probes(case):
    rng = random.Random(8000 + case)
    kw = _random_config(rng)
    kw.update(visited_fraction=rng.choice([0.25, 1.0]), restarts=rng.randint(0, 2))
    kw["keep_improving"] = rng.choice([False, True])
    walk = Walk(step=rng.choice([0.25, 0.5]), noise_std=rng.choice([0.0, 0.1]))
    seed = rng.randint(0, 10_000)
    runs = [
        torchdrcpi.fit(walk, seed=seed, batch_attempts=m, progress=False, **kw)
        for m in (False, True)
    ]
    _same_runs(runs[1], runs[0])
