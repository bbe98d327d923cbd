"""Errors that name the argument: observations, domains, policies, jobs and paths."""

from __future__ import annotations

import os

import pytest
import torch

from torchdrcpi import experiments
from torchdrcpi.evaluation import evaluate
from torchdrcpi.policies import load_policy


def test_errors_name_the_argument(grid_policy, pend, saved_grid):
    with pytest.raises(TypeError, match="observation must be 2 numbers"):
        grid_policy.act("ab")
    with pytest.raises(TypeError, match="observation must be 2 numbers"):
        grid_policy.act(["a", "b"])
    with pytest.raises(TypeError, match=r"domain must be a Domain.*make\('mountain_car'\)"):
        evaluate("mountain_car", grid_policy)
    with pytest.raises(TypeError, match="policy must be a policy"):
        evaluate(pend, "not a policy")
    with pytest.raises(TypeError, match="jobs must be a sequence of Job"):
        experiments.sweep("abc")
    with pytest.raises(TypeError, match="got an item 'abc'"):
        experiments.sweep(["abc"])
    # a bytes path is a path: it loads, and a missing one is FileNotFoundError
    assert torch.equal(load_policy(os.fsencode(saved_grid)).table, load_policy(saved_grid).table)
    with pytest.raises(FileNotFoundError):
        load_policy(os.fsencode(saved_grid.with_name("missing.pt")))
