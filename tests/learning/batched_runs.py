"""Helpers of the tests that compare fits run two ways (batched attempts against one by one):
the fields two such runs must share, random small configurations, a fixed random policy."""

import random

import torch


def same_runs(a, b):
    assert [(r.iteration, r.attempt, r.probe_kind, r.accepted) for r in a.history] == [
        (r.iteration, r.attempt, r.probe_kind, r.accepted) for r in b.history
    ]
    assert [r.training_sizes for r in a.history] == [r.training_sizes for r in b.history]
    assert [r.evaluation for r in a.history] == [r.evaluation for r in b.history]
    assert a.evaluation == b.evaluation and a.initial_evaluation == b.initial_evaluation
    assert (a.iterations, a.rollouts, a.simulation_steps, a.evaluation_steps) == (
        b.iterations,
        b.rollouts,
        b.simulation_steps,
        b.evaluation_steps,
    )


def random_config(rng: random.Random) -> dict:
    L = rng.randint(1, 4)
    return {
        "L": L,
        "recovery_attempts": rng.randint(0, L),
        "K": rng.choice([1, 2, 4]),
        "H": rng.choice([3, 10, 30]),
        # U=1..3 probes often give no training data at all: attempts without a candidate
        "U": rng.choice([1, 2, 3, 12]),
        "M": rng.choice([1, 2, 5]),
        "acceptance": rng.choice(["return", "success"]),
        "rollouts": rng.choice(["fixed", "adaptive"]),
        "crn": rng.choice([False, True]),
        "evaluation_episodes": rng.choice([1, 3, 8]),
        "evaluation_steps": rng.choice([5, 20, 60]),
        "max_iterations": rng.randint(1, 4),
        "initial_resolution": rng.choice([1, 2, 5]),
        "round_size": 1,
    }


class Sometimes:
    """Right with probability p per state (a fixed random map), else left."""

    def __init__(self, p, seed):
        self.p, self.seed = p, seed

    def __call__(self, s):
        g = torch.Generator().manual_seed(self.seed)
        table = torch.rand(64, generator=g) < self.p
        idx = ((s[:, 0] + 1.0) * 31.5).round().long().clamp(0, 63)
        return table[idx].long()
