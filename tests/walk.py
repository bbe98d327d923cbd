"""A tiny deterministic domain whose Q values and episodes can be computed by hand."""

from __future__ import annotations

from dataclasses import dataclass

from torchdrcpi.domains import Domain


@dataclass(frozen=True)
class WalkParams:
    step: float = 0.25
    noise_std: float = 0.0
    gamma: float = 0.9


class Walk(Domain):
    """x in [-1, 1]; actions move by ∓step; reaching x >= 1 gives reward 1 and terminates.

    x is clamped at -1 on the left.
    """

    name = "walk"
    state_names = ("x",)
    action_names = ("left", "right")
    termination_is_success = True
    params_class = WalkParams

    def __init__(self, params=None, *, device=None, dtype=None, **overrides):
        super().__init__(params, device=device, dtype=dtype, **overrides)
        self.actions = self.tensor([-1.0, 1.0])
        self.state_low = self.tensor([-1.0])
        self.state_high = self.tensor([1.0])
        self.initial_low = self.tensor([0.0])
        self.initial_high = self.tensor([0.0])

    def _transition(self, states, controls):
        x = (states[:, 0] + self.params.step * controls).clamp(min=-1.0)
        terminated = x >= 1.0 - 1e-12
        return x[:, None], terminated.to(self.dtype), terminated
