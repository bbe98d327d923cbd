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


def check_outputs(domain: Domain, n: int, states: object, rewards: object, term: object) -> None:
    """Raise ``ValueError`` unless a transition of ``n`` states returned ``[n, d]`` next
    states in the domain's dtype, ``[n]`` floating rewards and ``[n]`` bool terminations,
    on the domain's device.

    Parameters
    ----------
    domain : Domain
        Whose step it was (named in the message).
    n : int
        States stepped.
    states, rewards, term : object
        What its transition returned.
    """
    outputs = (
        ("next states", states, (n, domain.state_dim), domain.dtype),
        ("rewards", rewards, (n,), None),
        ("terminated", term, (n,), torch.bool),
    )
    for what, x, shape, dtype in outputs:
        if not isinstance(x, Tensor):
            problem = f"a {type(x).__name__}"
        elif tuple(x.shape) != shape:
            problem = f"shape {list(x.shape)}"
        elif (x.dtype != dtype) if dtype is not None else not x.dtype.is_floating_point:
            problem = f"dtype {x.dtype}"
        elif x.device != domain.device:
            problem = f"device {x.device}"
        else:
            continue
        want = "a floating dtype" if dtype is None else f"dtype {dtype}"
        raise ValueError(
            f"domain {domain.name!r}: its transition returned {what} of {problem} for {n} "
            f"states; they must be a tensor of shape {list(shape)} and {want} on "
            f"{domain.device} (one row per state: next states [N, d], rewards [N], "
            "terminated [N] bool)"
        )


def checked_actor(act: Actor, domain: Domain, who: str) -> Actor:
    """``act`` with every output checked, cheaply: type, dtype, shape and device at each
    call (attribute reads, no reduction); the index range, which needs a reduction and a
    host transfer, only off the CPU, where an index out of range is a fatal device error
    (on the CPU the step's own lookup raises, and :func:`make_step` names the cause).

    Parameters
    ----------
    act : callable
        A policy's actor, states -> actions.
    domain : Domain
        Whose actions they must be.
    who : str
        The policy, as the message names it.

    Returns
    -------
    callable
        States -> int64 actions.
    """
    device, on_cpu = domain.device, domain.device.type == "cpu"

    def checked(s: Tensor) -> Tensor:
        a = act(s)
        if (
            not isinstance(a, Tensor)
            or a.dtype != torch.int64
            or a.shape != s.shape[:1]
            or a.device != device
            or not on_cpu
        ):
            check_actions(a, s.shape[0], domain, who)
            a = a.long()
        return a

    return checked


def advance_for(domain: Domain, noise_std: float, check: bool = False) -> Advance:
    """The domain part of a step, shared by the eager and the recorded paths.

    Parameters
    ----------
    domain : Domain
        The simulator.
    noise_std : float
        Its control noise (the noise given to the step is scaled by it).
    check : bool
        Check the transition's outputs (:func:`check_outputs`): for the first step of a
        simulation.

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
        if check:
            check_outputs(domain, s.shape[0], s_next, r, term)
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
    who: str = "the policy",
) -> Step:
    """The step from the second policy call on: policy + domain, recorded given ``args``.

    The library's own policies are recorded with the domain in one graph; a user's policy
    (which may branch on values) stays eager, its actions checked at every call
    (:func:`checked_actor`), and only the domain part is recorded.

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
    who : str
        How an invalid action's message names the policy.

    Returns
    -------
    callable
        ``(states, noise, alive, returns, lengths, discount) -> (states, alive, returns,
        lengths)``.
    """

    # the library's own actors (recordable) are trusted; any other's actions are checked
    trusted = getattr(act, "recordable_rows", 0) > 0
    actor = act if trusted else checked_actor(act, domain, who)

    def explained(a: Tensor, n: int) -> None:
        # a failing lookup of the actions (an index out of range on the CPU): say so
        if not trusted:
            check_actions(a, n, domain, who)

    def step(
        s: Tensor, eps: Tensor, alive: Tensor, returns: Tensor, lengths: Tensor, disc: Tensor
    ) -> StepOut:
        a = actor(s)
        try:
            return advance(s, a, eps, alive, returns, lengths, disc)
        except (IndexError, RuntimeError):
            explained(a, s.shape[0])
            raise

    if args is None:
        return step
    label = f"domain {domain.name!r}"
    s = args[0]
    if getattr(act, "recordable_rows", 0) >= s.shape[0]:
        return _record(step, args, label)
    # example actions (every action, in turn), not a policy call: a policy may cost a lot
    # (a planner) or count its calls, and only the domain part is recorded here
    a = torch.arange(s.shape[0], device=s.device) % domain.n_actions
    recorded = _record(advance, (s, a, *args[1:]), label)
    if recorded is advance:
        return step

    def mixed(
        s: Tensor, eps: Tensor, alive: Tensor, returns: Tensor, lengths: Tensor, disc: Tensor
    ) -> StepOut:
        a = actor(s).long()
        try:
            return recorded(s, a, eps, alive, returns, lengths, disc)
        except (IndexError, RuntimeError):
            explained(a, s.shape[0])
            raise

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
        # the first transition of a simulation checks the domain's outputs
        self.first: Advance | None = advance_for(domain, domain.noise_std, check=True)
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
        advance = self.advance
        if self.first is not None:
            advance, self.first = self.first, None
        if held is not None:
            out = advance(s, held, eps, alive, returns, lengths, disc)
        elif self.step is None:
            a = self.act(s)
            check_actions(a, s.shape[0], self.domain, self.who)
            a = a if a.dtype == torch.int64 else a.long()
            out = advance(s, a, eps, alive, returns, lengths, disc)
            self.step = make_step(self.act, self.advance, self.domain, who=self.who)
        else:
            out = self.step(s, eps, alive, returns, lengths, disc)
        if self.step is not None:
            self.eager_steps += 1
            if self.trace and self.eager_steps == _RECORD_AFTER:  # long enough to pay for it
                s1, alive1, returns1, lengths1 = out
                example = (s1, eps, alive1, returns1, lengths1, disc)
                self.step = make_step(self.act, self.advance, self.domain, example, self.who)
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
        self.step, self.eager_steps = make_step(act, self.advance, self.domain, who=who), 0
