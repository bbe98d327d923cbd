"""A noise-free batch of policies whose episodes end at different times."""

import torch

from tests.walk import Walk


def test_noise_free_batch_of_policies_whose_episodes_end_at_different_times():
    # Regression: with noise_std = 0 the engine dropped finished blocks by indexing an empty
    # noise tensor (IndexError); evaluate_many must match evaluate policy by policy.
    from torchdrcpi.evaluation import evaluate, evaluate_many

    domain = Walk(noise_std=0.0)
    right = lambda s: torch.ones(s.shape[0], dtype=torch.long)  # noqa: E731
    left = lambda s: torch.zeros(s.shape[0], dtype=torch.long)  # noqa: E731
    g = torch.Generator().manual_seed(0)
    both = evaluate_many(domain, [right, left], 4, 30, [g, g])
    assert both[0] == evaluate(domain, right, 4, 30, torch.Generator().manual_seed(0))
    assert both[1] == evaluate(domain, left, 4, 30, torch.Generator().manual_seed(0))
    assert both[0].success_rate == 1.0 and both[1].success_rate == 0.0
