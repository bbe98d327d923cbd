"""The episode engine's stepper: one policy call and one domain transition for the batch.

:class:`Stepper` runs the first policy step eagerly (checking the policy's actions once),
the following ones through a step function, and, once a batch layout has run
``_RECORD_AFTER`` steps, records that function with ``torch.jit.trace`` where the domain
allows it (see :mod:`torchdrcpi.episodes`). Results are identical either way.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable

import torch
from torch import Tensor

from torchdrcpi.domains import Domain

# Record the step (with trace) once it has run this many steps eagerly in one layout: a
# recording costs 10-30 ms on a CPU, about what 250 replayed steps save (~50-100 µs each).
_RECORD_AFTER = 256

#: ``(states, alive, returns, lengths)`` after a step.
StepOut = tuple[Tensor, Tensor, Tensor, Tensor]
#: The domain part of a step: ``(states, actions, noise, alive, returns, lengths,
#: discount) -> StepOut``.
Advance = Callable[[Tensor, Tensor, Tensor, Tensor, Tensor, Tensor, Tensor], StepOut]
#: A whole step from the states: ``(states, noise, alive, returns, lengths, discount)``.
Step = Callable[[Tensor, Tensor, Tensor, Tensor, Tensor, Tensor], StepOut]
Actor = Callable[[Tensor], Tensor]
#: A batch stepper: ``(held actions or None, states, noise, alive, returns, lengths,
#: discount) -> StepOut``.
StepsBatch = Callable[[Tensor | None, Tensor, Tensor, Tensor, Tensor, Tensor, Tensor], StepOut]


def check_actions(actions: Tensor, n: int, domain: Domain, who: str) -> None:
    """Raise ``TypeError`` / ``ValueError`` unless ``actions`` are ``n`` valid indices.

    Parameters
    ----------
    actions : Tensor
        What a policy returned (anything: the check says what is wrong).
    n : int
        States it was called on.
    domain : Domain
        Whose actions they must be.
    who : str
        The policy, as the message names it.
    """
    try:
        domain.check_actions(actions, n)
    except (TypeError, ValueError) as exc:
        raise type(exc)(
            f"{who} returned invalid actions: {exc}; allowed: [0, {domain.n_actions}) "
            f"{domain.action_names}, integer indices, one per state"
        ) from None


def advance_for(domain: Domain, noise_std: float) -> Advance:
    """The domain part of a step, shared by the eager and the recorded paths.

    Parameters
    ----------
    domain : Domain
        The simulator.
    noise_std : float
        Its control noise (the noise given to the step is scaled by it).

    Returns
    -------
    callable
        ``(states, actions, noise, alive, returns, lengths, discount) -> (states, alive,
        returns, lengths)``.
    """
    values = domain.actions

    def advance(
        s: Tensor,
        a: Tensor,
        noise: Tensor,
        alive: Tensor,
        returns: Tensor,
        lengths: Tensor,
        discount: Tensor,
    ) -> StepOut:
        u = values.index_select(0, a)
        if noise_std > 0.0:
            u = u + noise * noise_std
        s_next, r, term = domain.transition(s, u, validate=False)  # start states checked
        returns = returns + torch.where(alive, r, 0.0) * discount
        lengths = lengths + alive.long()
        alive = alive & ~term
        # Ended episodes keep their last state, so the policy never sees what lies past a
        # termination (which may be outside the domain's valid region).
        s = torch.where(alive[:, None], s_next, s)
        return s, alive, returns, lengths

    return advance


def _same(x: Tensor, y: Tensor) -> bool:
    """Equal values; NaN equal to NaN (overflowed states are reported by the finite check)."""
    if torch.equal(x, y):
        return True
    return x.is_floating_point() and torch.allclose(x, y, rtol=0.0, atol=0.0, equal_nan=True)


def _record(
    fn: Callable[..., StepOut], args: tuple[Tensor, ...], who: str
) -> Callable[..., StepOut]:
    """``torch.jit.trace(fn)`` if it replays ``fn`` exactly on ``args``, else ``fn``."""
    try:
        with warnings.catch_warnings():
            # torch deprecates jit.trace, but nothing replaces it here yet. Measured on a
            # shared 2-core CPU (torch 2.13, one thread): simulate of 100 mountain-car
            # episodes (274k transitions) eager 1.31-1.35 s, jit.trace 1.06-1.12 s,
            # torch.compile 0.89 s but after a 25 s first call (inductor's C++ build, again
            # for every new batch layout); whole fits, two runs each, eager / traced:
            # fit("mountain_car") 5.3-5.9 s / 4.7-5.8 s, fit("pendulum") 10.9-13.8 s /
            # 10.5-11.2 s. So the step stays traced, and the deprecation note is the
            # library's to act on, not the user's: it is not shown. The tracer's other
            # warnings flag Python branches on sizes (the replay is checked against the
            # eager step below).
            warnings.filterwarnings("ignore", "`torch.jit.trace` is deprecated", DeprecationWarning)
            warnings.simplefilter("ignore", torch.jit.TracerWarning)
            traced = torch.jit.trace(fn, args, check_trace=False)
        same = all(_same(x, y) for x, y in zip(fn(*args), traced(*args), strict=True))
    except Exception:  # tracing is an optimisation: any failure means eager
        return fn
    if not same:
        warnings.warn(
            f"{who}: the recorded step differs from the eager one (is the transition "
            "free of value-dependent branches?); running eagerly",
            RuntimeWarning,
            stacklevel=5,
        )
        return fn
    return traced


def make_step(
    act: Actor,
    advance: Advance,
    domain: Domain,
    args: tuple[Tensor, Tensor, Tensor, Tensor, Tensor, Tensor] | None = None,
) -> Step:
    """The step from the second policy call on: policy + domain, recorded given ``args``.

    The library's own policies are recorded with the domain in one graph; a user's policy
    (which may branch on values) stays eager and only the domain part is recorded.

    Parameters
    ----------
    act : callable
        The policy's actor, states -> actions.
    advance : callable
        The domain part (:func:`advance_for`).
    domain : Domain
        The simulator (its name for a warning, its actions for example inputs).
    args : tuple of Tensor, optional
        Example inputs ``(states, noise, alive, returns, lengths, discount)``: record the
        step on them. None: the eager step.

    Returns
    -------
    callable
        ``(states, noise, alive, returns, lengths, discount) -> (states, alive, returns,
        lengths)``.
    """

    def step(
        s: Tensor, eps: Tensor, alive: Tensor, returns: Tensor, lengths: Tensor, disc: Tensor
    ) -> StepOut:
        return advance(s, act(s), eps, alive, returns, lengths, disc)

    if args is None:
        return step
    who = f"domain {domain.name!r}"
    s = args[0]
    if getattr(act, "recordable_rows", 0) >= s.shape[0]:
        return _record(step, args, who)
    # example actions (every action, in turn), not a policy call: a policy may cost a lot
    # (a planner) or count its calls, and only the domain part is recorded here
    a = torch.arange(s.shape[0], device=s.device) % domain.n_actions
    recorded = _record(advance, (s, a, *args[1:]), who)
    if recorded is advance:
        return step

    def mixed(
        s: Tensor, eps: Tensor, alive: Tensor, returns: Tensor, lengths: Tensor, disc: Tensor
    ) -> StepOut:
        return recorded(s, act(s).long(), eps, alive, returns, lengths, disc)

    return mixed


class Stepper:
    """Steps a batch: forced actions, the first (checked) policy call, then the step.

    Parameters
    ----------
    domain : Domain
        The simulator.
    trace : bool
        Record the step once a layout has run :data:`_RECORD_AFTER` steps.
    act : callable
        The policy's actor for the first layout.
    who : str
        How an invalid action's message names the policy.
    """

    def __init__(self, domain: Domain, trace: bool, act: Actor, who: str) -> None:
        self.domain = domain
        self.trace = trace
        self.advance = advance_for(domain, domain.noise_std)
        self.act, self.who = act, who
        self.step: Step | None = None  # eager until recorded (see _RECORD_AFTER)
        self.eager_steps = 0  # steps run eagerly in the current layout

    def __call__(
        self,
        held: Tensor | None,
        s: Tensor,
        eps: Tensor,
        alive: Tensor,
        returns: Tensor,
        lengths: Tensor,
        disc: Tensor,
    ) -> StepOut:
        """One transition of the batch: with the ``held`` actions if given, else the policy's.

        Parameters
        ----------
        held : Tensor or None
            ``[n]`` int64 forced actions of this step.
        s, eps, alive, returns, lengths, disc : Tensor
            The batch's states, this step's noise, alive flags, returns and lengths, and
            the step's discount.

        Returns
        -------
        tuple of Tensor
            The states, alive flags, returns and lengths after the step.
        """
        if held is not None:
            out = self.advance(s, held, eps, alive, returns, lengths, disc)
        elif self.step is None:
            a = self.act(s)
            check_actions(a, s.shape[0], self.domain, self.who)
            a = a if a.dtype == torch.int64 else a.long()
            out = self.advance(s, a, eps, alive, returns, lengths, disc)
            self.step = make_step(self.act, self.advance, self.domain)
        else:
            out = self.step(s, eps, alive, returns, lengths, disc)
        if self.step is not None:
            self.eager_steps += 1
            if self.trace and self.eager_steps == _RECORD_AFTER:  # long enough to pay for it
                s1, alive1, returns1, lengths1 = out
                example = (s1, eps, alive1, returns1, lengths1, disc)
                self.step = make_step(self.act, self.advance, self.domain, example)
        return out

    def relayout(self, act: Actor, who: str) -> None:
        """A new batch layout (fewer blocks): its actor, and its own step, recorded in turn.

        Parameters
        ----------
        act : callable
            The actor of the remaining policies.
        who : str
            How an invalid action's message names them.
        """
        self.act, self.who = act, who
        self.step, self.eager_steps = make_step(act, self.advance, self.domain), 0
