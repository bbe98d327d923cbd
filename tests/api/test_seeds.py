"""Seeds of any size run a fit end to end."""

from __future__ import annotations

import math

import torchdrcpi
from tests.sizes import TINY


def test_the_largest_seeds_run_end_to_end():
    for seed in (2**64 - 1, 2**64, 2**200):
        r = torchdrcpi.fit("pendulum", seed=seed, **TINY)
        assert r.seed == seed and math.isfinite(r.evaluation.mean_return)
