"""The domain protocol: a batched, pure, generative-model simulator.

A *domain* is a small MDP simulator that can be reset to any state (a generative
model). Every method is batched over a leading dimension ``N``: states are
``[N, d]`` tensors, actions ``[N]`` integer indices into :attr:`Domain.actions`.
All randomness comes from an explicit :class:`torch.Generator`.

Writing your own domain
-----------------------
Subclass :class:`Domain` (or :class:`~torchdrcpi.domains.ContinuousDomain` for an ODE
integrated with RK4), give it a frozen dataclass of parameters with at least ``noise_std`` and
``gamma``, set the spaces in ``__init__`` and implement :meth:`Domain._transition`
on *noisy* control values. About thirty lines::

    from dataclasses import dataclass
    import torch
    from torchdrcpi.domains import Domain

    @dataclass(frozen=True)
    class WalkParams:
        step: float = 0.1
        noise_std: float = 0.05  # std of the Gaussian noise on the control
        gamma: float = 0.9

    class Walk(Domain):
        '''Walk on [-1, 1]; reaching x >= 1 ends the episode with reward 1.'''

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

        def _transition(self, states, controls):
            x = (states[:, 0] + self.params.step * controls).clamp(max=1.0)
            terminated = x >= 1.0
            return x[:, None], terminated.to(self.dtype), terminated

The base class then provides the validated :meth:`Domain.step`, the noise,
:meth:`Domain.sample_uniform`, :meth:`Domain.sample_initial`, :meth:`Domain.scale`
and :meth:`Domain.unscale`. To reject bad parameter values, give the dataclass a
``__post_init__`` that calls :func:`check_common_params` (as the built-in domains do).
"""

from __future__ import annotations

import copy
import dataclasses
import functools
from collections.abc import Sequence
from typing import Any, ClassVar

import torch
from torch import Tensor

from torchdrcpi import _validate
from torchdrcpi._limits import check_device
from torchdrcpi.domains._physics import (
    MAX_PARAMETER,
    MAX_SUBSTEPS,
    check_actions_tensor,
    check_common_params,
    check_domain_params,
    check_initial_box,
    check_positive,
    check_state_box,
    first_true,
    resolve_params,
    rk4,
)

__all__ = [
    "MAX_PARAMETER",
    "MAX_SUBSTEPS",
    "Domain",
    "check_common_params",
    "check_positive",
    "rk4",
]


class Domain:
    """Base class of the batched simulators.

    Subclasses set the class attributes :attr:`name`, :attr:`state_names`,
    :attr:`action_names`, :attr:`termination_is_success` and :attr:`params_class`,
    assign the tensors :attr:`actions`, :attr:`state_low`, :attr:`state_high` (and
    optionally :attr:`initial_low` / :attr:`initial_high`, or override
    :meth:`sample_initial`) in ``__init__`` after calling ``super().__init__``, and
    implement :meth:`_transition`.

    A domain holds its physics and parameters only; the fit settings of the built-in
    domains live in :mod:`torchdrcpi.presets`. A user's domain may declare its own as class
    attributes: ``paper_settings`` (fit parameters by their long names, e.g.
    ``{"degree": 4}``: what ``recipe="paper"`` uses on top of the paper's common ones) and
    ``recommended_settings`` (where the library's defaults for it depart from the paper's:
    ``{"all": {...}, "drcpi": {...}, "rcpi": {...}}``, each optional, applied on top of
    ``paper_settings`` and of the library-wide defaults). Without them it gets the paper's
    common settings and the library-wide ones, never another domain's.

    Parameters
    ----------
    params : dataclass instance, optional
        The domain's parameters; default ``params_class()`` (the paper's values).
    device : torch.device or str, optional
        Device of every tensor the domain makes; default ``"cpu"``. A device this machine
        does not have raises ``ValueError`` listing those it has.
    dtype : torch.dtype, optional
        Floating dtype of states, controls and rewards; default ``torch.float64``.
    **overrides
        Field values that replace those of ``params`` (``dataclasses.replace``).

    Attributes
    ----------
    actions : Tensor
        ``[n_actions]`` control value of each discrete action.
    state_low, state_high : Tensor
        ``[state_dim]`` box for uniform probe states and for :meth:`scale`.
    initial_low, initial_high : Tensor or None
        Box of the initial distribution D; ``None`` means the state box.
    """

    name: ClassVar[str] = "domain"
    state_names: ClassVar[tuple[str, ...]] = ()
    action_names: tuple[str, ...] = ()
    #: True if termination means the goal was reached (mountain car, acrobot); False
    #: if it means failure (pendulum falling).
    termination_is_success: ClassVar[bool] = True
    #: True if :meth:`_transition` is branch-free tensor code: the same sequence of tensor
    #: operations whatever the values (Python branches on parameters are fine, ``if``
    #: on a tensor's value is not). The episode engine then records each step once with
    #: ``torch.jit.trace`` and replays it, about halving the per-step overhead of small
    #: batches; a recording that does not reproduce the eager step is discarded.
    traceable: ClassVar[bool] = False
    #: ``(r_min, r_max)`` bounds of every step's reward, or None if unknown. With them,
    #: a batched evaluation can stop candidates early once their results cannot change
    #: which attempt is accepted (return acceptance only).
    reward_range: ClassVar[tuple[float, float] | None] = None
    params_class: ClassVar[type]

    actions: Tensor
    state_low: Tensor
    state_high: Tensor
    initial_low: Tensor | None = None
    initial_high: Tensor | None = None

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        init = cls.__dict__.get("__init__")
        if init is None:
            return

        @functools.wraps(init)
        def checked_init(self, *args: Any, **kw: Any) -> None:
            init(self, *args, **kw)
            if type(self).__init__ is checked_init:  # the outermost __init__ has finished
                self._check_box()

        cls.__init__ = checked_init  # type: ignore[method-assign]  # wrapped, on purpose

    def _check_box(self) -> None:
        """Once the subclass has set its spaces: finite 1-D actions, a state box of
        positive width and an initial box inside it."""
        check_actions_tensor(self.name, getattr(self, "actions", None), self.dtype, self.device)
        low, high = getattr(self, "state_low", None), getattr(self, "state_high", None)
        if isinstance(low, Tensor) and isinstance(high, Tensor):
            check_state_box(self.name, self.state_names, low, high)
            check_initial_box(
                self.name, self.state_names, (low, high), (self.initial_low, self.initial_high)
            )
        # (not set yet: the first use fails with its own error)

    def __init__(
        self,
        params: Any = None,
        *,
        device: torch.device | str | None = None,
        dtype: torch.dtype | None = None,
        **overrides: Any,
    ) -> None:
        check_domain_params(self.name, getattr(type(self), "params_class", None))
        params = resolve_params(self.name, self.params_class, params, overrides)
        # a user's dataclass need not call check_common_params; these two every domain uses
        where = type(params).__name__
        _validate.real(params.gamma, f"{where}.gamma", low=0.0, high=1.0, low_open=True)
        _validate.real(params.noise_std, f"{where}.noise_std", low=0.0)
        dtype = torch.float64 if dtype is None else dtype
        if not isinstance(dtype, torch.dtype) or not dtype.is_floating_point:
            raise ValueError(f"dtype must be a floating torch.dtype, got {dtype!r}")
        self.params = params
        self.device = check_device(device)
        self.dtype = dtype

    # ----------------------------------------------------------------- helpers
    def tensor(self, values: Sequence[float] | float) -> Tensor:
        """A tensor of ``values`` on the domain's device, in its dtype.

        Parameters
        ----------
        values : float or sequence of float
            The values.

        Returns
        -------
        Tensor
        """
        return torch.tensor(values, dtype=self.dtype, device=self.device)

    @property
    def gamma(self) -> float:
        """Discount factor."""
        return float(self.params.gamma)

    @property
    def noise_std(self) -> float:
        """Standard deviation of the Gaussian noise added to the control."""
        return float(self.params.noise_std)

    def without_noise(self) -> Domain:
        """The same simulator without control noise (``noise_std = 0``).

        A shallow copy sharing every tensor; only the parameters differ. With the same
        generator it starts from the same initial states as this domain, since the noise
        is drawn after them (and not at all without noise).

        Returns
        -------
        Domain
            ``self`` when it is already noise-free.
        """
        if self.noise_std == 0.0:
            return self
        clone = copy.copy(self)
        clone.params = dataclasses.replace(self.params, noise_std=0.0)
        return clone

    @property
    def n_actions(self) -> int:
        """Number of discrete actions."""
        return int(self.actions.shape[0])

    @property
    def state_dim(self) -> int:
        """Dimension ``d`` of the state."""
        return len(self.state_names)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.params!r}, device={self.device}, dtype={self.dtype})"

    # -------------------------------------------------------------- validation
    def check_generator(self, generator: torch.Generator | None) -> None:
        """Raise unless ``generator`` is None or a :class:`torch.Generator` of the domain's device.

        Parameters
        ----------
        generator : torch.Generator or None
            A random source for :meth:`controls` or the samplers.

        Raises
        ------
        TypeError
            Not a generator.
        ValueError
            A generator of another device type.
        """
        if generator is not None and not isinstance(generator, torch.Generator):
            raise TypeError(
                f"generator must be a torch.Generator or None, got {type(generator).__name__}"
            )
        if generator is not None and generator.device.type != self.device.type:
            raise ValueError(
                f"generator is on {generator.device}, the domain on {self.device}; "
                f"use torch.Generator(device={str(self.device)!r})"
            )

    def check_states(self, states: Tensor) -> None:
        """Raise unless ``states`` is a finite ``[N, d]`` tensor of the domain's dtype and device.

        Parameters
        ----------
        states : Tensor
            ``[N, d]`` states in the domain's dtype, on its device.

        Raises
        ------
        TypeError
            Not a tensor, or another dtype.
        ValueError
            Another device or shape, or NaN/infinite values.
        """
        if not isinstance(states, Tensor):
            raise TypeError(f"states must be a torch.Tensor, got {type(states).__name__}")
        if states.dtype != self.dtype:
            raise TypeError(f"states have dtype {states.dtype}, the domain uses {self.dtype}")
        if states.device != self.device:
            raise ValueError(f"states are on {states.device}, the domain on {self.device}")
        if states.ndim != 2 or states.shape[1] != self.state_dim:
            raise ValueError(
                f"states must have shape [N, {self.state_dim}] "
                f"({', '.join(self.state_names)}), got {list(states.shape)}"
            )
        if not bool(torch.isfinite(states).all()):
            raise ValueError("states contain NaN or infinite values")

    def check_actions(self, actions: Tensor, n: int | None = None) -> None:
        """Raise unless ``actions`` is an integer ``[n]`` tensor of valid indices.

        Parameters
        ----------
        actions : Tensor
            Action indices.
        n : int, optional
            The number of actions expected (any if None).

        Raises
        ------
        TypeError
            Not an integer tensor.
        ValueError
            Another device or shape, or an index outside ``[0, n_actions)``.
        """
        if not isinstance(actions, Tensor):
            raise TypeError(f"actions must be a torch.Tensor, got {type(actions).__name__}")
        if actions.dtype == torch.bool or actions.dtype.is_floating_point or actions.is_complex():
            raise TypeError(
                f"actions must be integer indices in [0, {self.n_actions}), "
                f"got dtype {actions.dtype}"
            )
        if actions.device != self.device:
            raise ValueError(f"actions are on {actions.device}, the domain on {self.device}")
        if actions.ndim != 1 or (n is not None and actions.shape[0] != n):
            want = "[N]" if n is None else f"[{n}]"
            raise ValueError(f"actions must have shape {want}, got {list(actions.shape)}")
        if actions.numel() and bool((actions.min() < 0) | (actions.max() >= self.n_actions)):
            raise ValueError(
                f"action indices must be in [0, {self.n_actions}) {self.action_names}, "
                f"got values in [{int(actions.min())}, {int(actions.max())}]"
            )

    # ------------------------------------------------------------ the dynamics
    def controls(self, actions: Tensor, generator: torch.Generator | None = None) -> Tensor:
        """Applied (noisy) controls: ``actions_values[a] + noise_std * N(0, 1)``.

        The standard normals are drawn in float32 and cast to the domain's dtype:
        torch's float64 CPU sampler is scalar code, ~5x slower, and the noise is the
        bulk of a cheap step's cost. A side effect: float32 and float64 domains draw
        the same noise from the same seed. With ``noise_std == 0`` nothing is drawn.

        Parameters
        ----------
        actions : Tensor
            ``[N]`` integer action indices.
        generator : torch.Generator, optional
            The random source (the global RNG if None), on the domain's device type.

        Returns
        -------
        Tensor
            ``[N]`` control values in the domain's dtype.
        """
        # index_select is faster than advanced indexing; it takes int32/int64 indices only
        u = self.actions.index_select(
            0, actions if actions.dtype == torch.int64 else actions.long()
        )
        if self.params.noise_std > 0.0:
            self.check_generator(generator)
            noise = torch.randn(
                u.shape, generator=generator, dtype=torch.float32, device=self.device
            )
            u = torch.add(u, noise.to(self.dtype), alpha=self.params.noise_std)
        return u

    def step(
        self,
        states: Tensor,
        actions: Tensor,
        generator: torch.Generator | None = None,
        *,
        validate: bool = True,
    ) -> tuple[Tensor, Tensor, Tensor]:
        """Advance every state by one control step.

        Parameters
        ----------
        states : Tensor
            ``[N, d]`` states in the domain's dtype and device.
        actions : Tensor
            ``[N]`` integer action indices.
        generator : torch.Generator, optional
            Source of the control noise (global RNG if ``None``).
        validate : bool
            Check the inputs (a few reductions and a host sync) and the outputs; turn off
            in hot loops whose inputs are known good.

        Returns
        -------
        next_states : Tensor
            ``[N, d]``.
        rewards : Tensor
            ``[N]`` in the domain's dtype.
        terminated : Tensor
            ``[N]`` bool, True where the step ended the episode.

        Raises
        ------
        TypeError, ValueError
            With ``validate``: bad states (wrong type, dtype, device or shape, NaN or
            infinite), actions or generator; or a step whose physics overflowed.

        Notes
        -----
        Finite states far outside the state box (say ``θ̇ = 1e200``) can overflow the
        physics: the next state is then infinite or NaN, and as every comparison with NaN
        is false, such a row reads as not terminated with the reward of a non-terminal
        step. With ``validate=True`` (the default) a step that turns finite states into
        non-finite ones raises ``ValueError`` naming the first such row instead of
        returning it; with ``validate=False`` the rows are returned as computed (the
        episode engine only starts from states inside the domain's boxes, where the
        built-in physics stays finite).
        """
        if not validate:
            return self.transition(states, self.controls(actions, generator), validate=False)
        self.check_states(states)
        self.check_actions(actions, states.shape[0])
        self.check_generator(generator)
        out = self.transition(states, self.controls(actions, generator), validate=False)
        i = first_true(~torch.isfinite(out[0]).all(dim=1) | ~torch.isfinite(out[1]))
        if i is not None:
            raise ValueError(
                f"the physics overflowed: finite state {states[i].tolist()} stepped to "
                f"{out[0][i].tolist()} (reward {float(out[1][i])}); states far outside the "
                f"box [{self.state_low.tolist()}, {self.state_high.tolist()}] are not "
                "simulated reliably"
            )
        return out

    def transition(
        self, states: Tensor, controls: Tensor, *, validate: bool = True
    ) -> tuple[Tensor, Tensor, Tensor]:
        """Deterministic step on given (continuous) control values ``[N]``.

        The library's one batched step hook, around the subclass's :meth:`_transition`:
        :meth:`step` (after drawing the noise), the episode engine and the trajectory plots
        all advance states through it.

        Parameters
        ----------
        states : Tensor
            ``[N, d]`` states in the domain's dtype, on its device.
        controls : Tensor
            ``[N]`` control values (e.g. ``domain.actions[a]``, with or without noise).
        validate : bool
            Check the states as :meth:`step` does and the controls (finite, ``[N]``, the
            domain's dtype and device); off in hot loops whose inputs are known good. The
            output is returned as computed (see the notes of :meth:`step` on overflow).

        Returns
        -------
        next_states, rewards, terminated : Tensor
            As for :meth:`step`.
        """
        if validate:
            self.check_states(states)
            if not isinstance(controls, Tensor) or controls.shape != states.shape[:1]:
                raise ValueError(f"controls must be a tensor of shape [{states.shape[0]}]")
            if controls.dtype != self.dtype or controls.device != self.device:
                raise TypeError(f"controls must be {self.dtype} on {self.device}")
            if not bool(torch.isfinite(controls).all()):
                raise ValueError("controls contain NaN or infinite values")
        return self._transition(states, controls)

    def _transition(self, states: Tensor, controls: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """The dynamics: ``(next_states, rewards, terminated)`` for noisy ``controls``.

        Subclasses implement it (see the custom-domain guide). It must be pure and batched: no
        state kept between calls, no randomness of its own (the noise is already in
        ``controls``), each row independent, any ``N``, dtype and device kept.

        Parameters
        ----------
        states : Tensor
            ``[N, d]`` states in the domain's dtype, on its device.
        controls : Tensor
            ``[N]`` noisy control values, ``actions[a] + noise_std * ξ``.

        Returns
        -------
        next_states : Tensor
            ``[N, d]``, in the dtype and on the device of ``states``.
        rewards, terminated : Tensor
            ``[N]`` rewards in the domain's dtype, and ``[N]`` bool, True where this step
            ended the episode.
        """
        raise NotImplementedError

    # --------------------------------------------------------- state sampling
    def _uniform(
        self, low: Tensor, high: Tensor, n: int, generator: torch.Generator | None
    ) -> Tensor:
        n = _validate.non_negative_int(n, "n")
        self.check_generator(generator)
        u = torch.rand(
            (int(n), self.state_dim), generator=generator, dtype=self.dtype, device=self.device
        )
        return low + (high - low) * u

    def sample_uniform(self, n: int, generator: torch.Generator | None = None) -> Tensor:
        """``[n, d]`` states uniform over the box ``[state_low, state_high]``.

        Parameters
        ----------
        n : int
            Number of states.
        generator : torch.Generator, optional
            The random source (the global RNG if None), on the domain's device type.

        Returns
        -------
        Tensor
        """
        return self._uniform(self.state_low, self.state_high, n, generator)

    def sample_initial(self, n: int, generator: torch.Generator | None = None) -> Tensor:
        """``[n, d]`` states from the initial distribution D (uniform on its box).

        Parameters
        ----------
        n, generator
            As for :meth:`sample_uniform`.

        Returns
        -------
        Tensor
            ``[n, d]`` in the initial box (the state box when the domain sets none).
        """
        low = self.state_low if self.initial_low is None else self.initial_low
        high = self.state_high if self.initial_high is None else self.initial_high
        return self._uniform(low, high, n, generator)

    # ---------------------------------------------------------------- scaling
    def scale(self, states: Tensor) -> Tensor:
        """Map the state box affinely onto ``[-1, 1]^d`` (states outside map outside).

        Parameters
        ----------
        states : Tensor
            ``[N, d]`` raw states.

        Returns
        -------
        Tensor
            ``[N, d]`` scaled states, the space the SVMs see.
        """
        return 2.0 * (states - self.state_low) / (self.state_high - self.state_low) - 1.0

    def unscale(self, z: Tensor) -> Tensor:
        """Inverse of :meth:`scale`: from the SVMs' space back to raw states.

        Parameters
        ----------
        z : Tensor
            Scaled states, ``[N, d]``.

        Returns
        -------
        Tensor
            The raw states, ``[N, d]``.
        """
        return self.state_low + 0.5 * (z + 1.0) * (self.state_high - self.state_low)
