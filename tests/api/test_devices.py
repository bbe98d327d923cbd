"""A device given with its index is the device its tensors report."""

import pytest
import torch

import torchdrcpi
from tests.sizes import TINY_SWEEP
from torchdrcpi import domains

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


def test_a_device_with_its_index_is_the_device_its_tensors_report():
    from torchdrcpi.policies import RandomGridPolicy

    domain = domains.make("pendulum", device="cpu:0")
    assert domain.device == torch.empty(0).device
    s = domain.sample_initial(4, torch.Generator().manual_seed(0))
    domain.step(s, torch.zeros(4, dtype=torch.long))  # refused before: cpu vs cpu:0
    result = torchdrcpi.fit("pendulum", device="cpu:0", progress=False, **TINY_SWEEP)
    assert result.domain.device == torch.device("cpu")
    RandomGridPolicy(domain, seed=0)(s)
    if torch.cuda.is_available():  # "cuda" is cuda:0 for the tensors made there
        assert (
            domains.make("pendulum", device="cuda").device == torch.empty(0, device="cuda").device
        )
