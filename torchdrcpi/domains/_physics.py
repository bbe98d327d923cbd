"""Helpers of the domains' physics: parameter checks and the RK4 integrator.

Re-exported by :mod:`torchdrcpi.domains.base`, where users import them from.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import torch
from torch import Tensor

from torchdrcpi import _validate

__all__ = [
    "MAX_PARAMETER",
    "MAX_SUBSTEPS",
    "check_actions_tensor",
    "check_common_params",
    "check_domain_params",
    "check_initial_box",
    "check_positive",
    "check_state_box",
    "first_true",
    "resolve_params",
    "rk4",
]

#: The most RK4 sub-steps per control step. Each sub-step is a whole RK4 step (four
#: evaluations of the derivatives, ~0.5-1 ms for a batch of 100 states on one CPU core), so
#: at 1000 a control step costs about a second and a fit days; nor can more sub-steps make
#: a step more accurate: RK4's error falls as ``(dt / substeps)**4``, which at 1000 sub-steps
#: of the built-in domains' ``dt`` (0.05-0.1 s) is already below float64's rounding.
MAX_SUBSTEPS = 1000

#: The largest magnitude of a float parameter :func:`check_common_params` accepts. The
#: built-in domains' parameters are of order 0.01-100 in SI units; each one alone at ±1e6
#: still keeps every built-in step finite from any state of its box (measured: at 1e9 the
#: acrobot's ``lc2`` makes its dynamics singular, from 1e50 the pendulum's and acrobot's
#: physics overflow, at 1e308 the box widths themselves do).
MAX_PARAMETER = 1e6


def check_common_params(params: Any, *, max_magnitude: float = MAX_PARAMETER) -> None:
    """Validate the fields most domains share; raise ``ValueError`` on a bad one.

    Checks, when the field exists: ``noise_std >= 0``, ``0 < gamma <= 1``, ``dt > 0``,
    ``substeps`` an integer in ``[1, MAX_SUBSTEPS]``, and that every float field is a
    finite number of magnitude at most ``max_magnitude``. Parameter dataclasses call it
    from ``__post_init__``.

    Parameters
    ----------
    params : dataclass instance
        The parameters to check.
    max_magnitude : float
        The bound on ``|value|`` of every float field (default :data:`MAX_PARAMETER`); a
        user's domain whose units need larger values may pass its own.

    Raises
    ------
    ValueError
        Naming the field and the rule it breaks.
    """
    for f in dataclasses.fields(params):
        v = getattr(params, f.name)
        if f.type in (float, "float") or isinstance(v, float):
            # bounded, not only finite: 1e308 would overflow the box widths and the physics
            _validate.real(
                v, f"{type(params).__name__}.{f.name}", low=-max_magnitude, high=max_magnitude
            )
    if hasattr(params, "noise_std") and not params.noise_std >= 0.0:
        raise ValueError(f"noise_std must be >= 0 (0 = noise-free), got {params.noise_std!r}")
    if hasattr(params, "gamma") and not 0.0 < params.gamma <= 1.0:
        raise ValueError(f"gamma must be in (0, 1], got {params.gamma!r}")
    if hasattr(params, "dt") and not params.dt > 0.0:
        raise ValueError(f"dt must be > 0, got {params.dt!r}")
    if hasattr(params, "substeps"):
        _validate.positive_int(params.substeps, "substeps", high=MAX_SUBSTEPS)


def check_positive(params: Any, *names: str) -> None:
    """Raise ``ValueError`` unless every named field of ``params`` is ``> 0``.

    Parameters
    ----------
    params : dataclass instance
        The parameters to check.
    *names : str
        Fields that must be positive.
    """
    for name in names:
        v = getattr(params, name)
        if not v > 0:
            raise ValueError(f"{type(params).__name__}.{name} must be > 0, got {v!r}")


def first_true(mask: Tensor) -> int | None:
    """Index of the first True of a 1-D bool ``mask`` (the first offending row), or None.

    Parameters
    ----------
    mask : Tensor
        ``[N]`` bool.

    Returns
    -------
    int or None
    """
    hits = mask.nonzero()
    return int(hits[0, 0]) if hits.numel() else None


def resolve_params(name: str, params_class: type, params: Any, overrides: dict) -> Any:
    """A domain's parameters: ``params`` (default ``params_class()``) with ``overrides``.

    Parameters
    ----------
    name : str
        The domain's name, for the message.
    params_class : type
        The domain's parameter dataclass.
    params : dataclass instance or None
        The given parameters.
    overrides : dict
        Field values that replace those of ``params``.

    Returns
    -------
    dataclass instance
        Validated by the dataclass's ``__post_init__``.
    """
    if params is None:
        params = params_class()
    elif not isinstance(params, params_class):
        raise TypeError(f"params must be a {params_class.__name__}, got {type(params).__name__}")
    if overrides:
        allowed = [f.name for f in dataclasses.fields(params)]
        unknown = sorted(set(overrides) - set(allowed))
        if unknown:
            raise ValueError(
                f"unknown parameter(s) {unknown} for domain {name!r}; allowed: {allowed}"
            )
        params = dataclasses.replace(params, **overrides)  # re-runs validation
    return params


def check_state_box(name: str, state_names: tuple[str, ...], low: Tensor, high: Tensor) -> None:
    """Raise ``ValueError`` unless ``[low, high]`` is a box of positive, finite width.

    :meth:`Domain.scale` divides by the width, so a zero-width (or inverted, or non-finite)
    box would turn every state into NaN or infinity far from where it is defined.

    Parameters
    ----------
    name : str
        The domain's name, for the message.
    state_names : tuple of str
        Names of the state variables (empty: ``s[k]``).
    low, high : Tensor
        ``[d]`` bounds of the state box.
    """
    names = state_names or tuple(f"s[{k}]" for k in range(low.numel()))
    if low.shape != high.shape or low.ndim != 1 or low.shape[0] != len(names):
        raise ValueError(
            f"domain {name!r}: state_low and state_high must both have shape "
            f"[{len(names)}] (one value per state variable {names}), got "
            f"{list(low.shape)} and {list(high.shape)}"
        )
    # the width itself must be finite too: bounds of ±1e308 are, their difference is not
    k = first_true(~(torch.isfinite(high - low) & (high > low)))
    if k is not None:
        raise ValueError(
            f"domain {name!r}: the state box needs finite bounds with state_high > "
            f"state_low and a finite width in every dimension (states are scaled by its "
            f"width), but {names[k]} has low {float(low[k])!r} and high {float(high[k])!r}"
        )


def check_initial_box(
    name: str,
    state_names: tuple[str, ...],
    box: tuple[Tensor, Tensor],
    initial: tuple[Tensor | None, Tensor | None],
) -> None:
    """Raise ``ValueError`` unless the initial box lies inside the state box.

    Episodes start there, and a policy is learnt and judged on the state box: an initial
    box outside it would have evaluations start where no probe was (a custom domain's
    ``[5, 6]`` in ``[-1, 1]`` reported "success 100% in 1 step"). A box of zero width in a
    dimension (a fixed start) is fine; an inverted one is not.

    Parameters
    ----------
    name : str
        The domain's name, for the message.
    state_names : tuple of str
        Names of the state variables (empty: ``s[k]``).
    box : tuple of Tensor
        ``(state_low, state_high)``, already checked by :func:`check_state_box`.
    initial : tuple of Tensor or None
        ``(initial_low, initial_high)``; both None: the state box.
    """
    (low, high), (ilow, ihigh) = box, initial
    if ilow is None and ihigh is None:
        return
    if ilow is None or ihigh is None:
        raise ValueError(
            f"domain {name!r}: initial_low and initial_high must be set together (or "
            "neither, for the state box)"
        )
    if not (isinstance(ilow, Tensor) and isinstance(ihigh, Tensor)):
        raise TypeError(f"domain {name!r}: initial_low and initial_high must be tensors")
    names = state_names or tuple(f"s[{k}]" for k in range(low.numel()))
    if ilow.shape != low.shape or ihigh.shape != low.shape:
        raise ValueError(
            f"domain {name!r}: initial_low and initial_high must both have shape "
            f"{list(low.shape)} (one value per state variable {names}), got "
            f"{list(ilow.shape)} and {list(ihigh.shape)}"
        )
    ilow, ihigh = ilow.to(low), ihigh.to(low)
    rules = [
        (torch.isfinite(ilow) & torch.isfinite(ihigh), "finite bounds"),
        (ilow <= ihigh, "initial_low <= initial_high"),
        ((low <= ilow) & (ihigh <= high), "to lie inside the state box"),
    ]
    for ok, rule in rules:
        k = first_true(~ok)
        if k is not None:
            raise ValueError(
                f"domain {name!r}: the initial box (where episodes start) needs {rule} in "
                f"every dimension, but {names[k]} has initial "
                f"[{float(ilow[k])!r}, {float(ihigh[k])!r}] and state box "
                f"[{float(low[k])!r}, {float(high[k])!r}]"
            )


def check_actions_tensor(name: str, actions: Any, dtype: torch.dtype, device: Any) -> None:
    """Raise unless ``actions`` is a finite 1-D tensor of at least one control value, in
    the domain's dtype and on its device (each action's value is added to the noise and
    handed to the dynamics as is).

    Parameters
    ----------
    name : str
        The domain's name, for the message.
    actions : object
        What the domain set as its ``actions``.
    dtype : torch.dtype
        The domain's dtype.
    device : torch.device
        The domain's device.
    """
    if actions is None:
        raise ValueError(
            f"domain {name!r} sets no actions: assign self.actions, a 1-D tensor of the "
            "actions' control values (e.g. self.tensor([-1.0, 1.0])), in __init__"
        )
    if not isinstance(actions, Tensor) or actions.dtype != dtype or actions.device != device:
        got = f"{actions.dtype} on {actions.device}" if isinstance(actions, Tensor) else actions
        raise TypeError(
            f"domain {name!r}: actions must be a tensor of {dtype} on {device} (use "
            f"self.tensor([...])), got {type(actions).__name__ if got is actions else got}"
        )
    if actions.ndim != 1 or actions.numel() == 0:
        raise ValueError(
            f"domain {name!r}: actions must be a 1-D tensor of at least one control value, "
            f"got shape {list(actions.shape)}"
        )
    if not bool(torch.isfinite(actions).all()):
        raise ValueError(f"domain {name!r}: actions must be finite, got {actions.tolist()}")


def check_domain_params(name: str, params_class: Any) -> None:
    """Raise ``TypeError`` unless ``params_class`` is a dataclass with ``gamma`` and
    ``noise_std`` fields (what every domain's discount and control noise read).

    Parameters
    ----------
    name : str
        The domain's name, for the message.
    params_class : object
        The domain's ``params_class``.
    """
    if not (isinstance(params_class, type) and dataclasses.is_dataclass(params_class)):
        raise _validate.InvalidArgument(
            f"domain {name!r}: params_class must be a dataclass (see the custom-domain "
            f"guide), got {params_class!r}",
            "params_class",
        )
    fields = {f.name for f in dataclasses.fields(params_class)}
    for field in ("gamma", "noise_std"):
        if field not in fields:
            raise _validate.InvalidArgument(
                f"domain {name!r}: {params_class.__name__} has no field {field!r}; a "
                "domain's parameters need gamma (the discount factor, in (0, 1]) and "
                "noise_std (the control noise's standard deviation, >= 0)",
                f"{params_class.__name__}.{field}",
            )


def rk4(derivs, y: tuple[Tensor, ...], u: Tensor, dt: float, substeps: int = 1):
    """Classic fourth-order Runge-Kutta over ``dt``, control ``u`` held constant.

    Parameters
    ----------
    derivs : callable
        ``derivs(y, u) -> dy`` on tuples of state columns (contiguous ``[N]`` tensors;
        columns avoid a stack/unbind per stage).
    y : tuple of Tensor
        State columns at the start of the step.
    u : Tensor
        ``[N]`` control, constant over the step.
    dt : float
        Length of the control step.
    substeps : int
        Number of equal RK4 sub-steps of ``dt / substeps``.

    Returns
    -------
    tuple of Tensor
        The state columns after ``dt``.
    """
    h = dt / substeps
    for _ in range(substeps):
        # torch.add(a, b, alpha=c) = a + c*b in one op: eager torch pays per op
        k1 = derivs(y, u)
        k2 = derivs(tuple(torch.add(a, b, alpha=0.5 * h) for a, b in zip(y, k1, strict=True)), u)
        k3 = derivs(tuple(torch.add(a, b, alpha=0.5 * h) for a, b in zip(y, k2, strict=True)), u)
        k4 = derivs(tuple(torch.add(a, b, alpha=h) for a, b in zip(y, k3, strict=True)), u)
        # y + h/6 (k1 + 2 k2 + 2 k3 + k4)
        y = tuple(
            torch.add(a, (b1 + b4).add_(b2 + b3, alpha=2.0), alpha=h / 6.0)
            for a, b1, b2, b3, b4 in zip(y, k1, k2, k3, k4, strict=True)
        )
    return y
