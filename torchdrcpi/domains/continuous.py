"""Domains given by an ODE, integrated with RK4 (the pendulum, the acrobot, yours)."""

from __future__ import annotations

import torch
from torch import Tensor

from torchdrcpi.domains._physics import rk4
from torchdrcpi.domains.base import Domain

__all__ = ["ContinuousDomain"]


class ContinuousDomain(Domain):
    """A domain given by an ODE ``ds/dt = f(s, u)``, integrated with RK4.

    Subclasses implement :meth:`_derivs` on tuples of state columns and, in
    :meth:`_transition`, call :meth:`integrate` and then apply bounds, rewards and
    termination. The parameters need ``dt`` and ``substeps``.
    """

    def _derivs(self, cols: tuple[Tensor, ...], u: Tensor) -> tuple[Tensor, ...]:
        raise NotImplementedError

    def derivatives(self, states: Tensor, controls: Tensor) -> Tensor:
        """Continuous-time right-hand side ``ds/dt`` at ``states`` under ``controls``.

        Parameters
        ----------
        states : Tensor
            ``[N, d]`` states in the domain's dtype, on its device.
        controls : Tensor
            ``[N]`` control values.

        Returns
        -------
        Tensor
            ``[N, d]``.
        """
        return torch.stack(self._derivs(states.unbind(1), controls), dim=1)

    def integrate(self, states: Tensor, controls: Tensor) -> tuple[Tensor, ...]:
        """State columns after one control step ``dt`` (``substeps`` RK4 steps).

        Parameters
        ----------
        states : Tensor
            ``[N, d]`` states in the domain's dtype, on its device.
        controls : Tensor
            ``[N]`` control values, held over the step.

        Returns
        -------
        tuple of Tensor
            ``d`` columns ``[N]`` of the integrated state (before bounds and wrapping).
        """
        p = self.params
        return rk4(self._derivs, states.unbind(1), controls, p.dt, p.substeps)
