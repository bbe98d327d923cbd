"""What every finished fit must give, whatever it learned: the checks of the crash sweeps."""

from __future__ import annotations

import math

import torch


def assert_sound_fit(result, seed: int) -> None:
    """``result`` is a whole fit: its attempts recorded, its final evaluation within its
    bounds (success a fraction, the return finite and within what the rewards allow, the
    episodes asked for), and a policy that gives a valid action for any state of the box."""
    config, domain, ev = result.config, result.domain, result.evaluation
    assert result.attempts == len(result.history) >= 1, seed
    assert 0.0 <= ev.success_rate <= 1.0, (seed, ev)
    assert math.isfinite(ev.mean_return) and math.isfinite(ev.std_return), (seed, ev)
    assert ev.episodes == config.evaluation_episodes, (seed, ev)
    assert 1.0 <= ev.mean_steps <= config.evaluation_steps, (seed, ev)
    if domain.reward_range is not None and domain.gamma < 1.0:
        low, high = domain.reward_range
        bound = 1e-9 + max(abs(low), abs(high)) / (1.0 - domain.gamma)
        assert abs(ev.mean_return) <= bound, (seed, ev, bound)
    states = domain.sample_uniform(256, torch.Generator().manual_seed(seed))
    actions = result.policy(states)
    assert actions.shape == (256,) and not actions.is_floating_point(), seed
    assert bool(((actions >= 0) & (actions < domain.n_actions)).all()), seed
