"""What every figure of :mod:`torchdrcpi.plotting` is drawn with: matplotlib on first use,
the figure file (format from the extension, atomic write, the figure closed once written),
action colours, the policy map with its support vectors, probe states, start region and
goal, and the titles' performance and slice notes.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import torch
from torch import Tensor

import torchdrcpi._validate as v
from torchdrcpi._io import atomic_write, check_output_path
from torchdrcpi._limits import check_rows
from torchdrcpi._progress import format_performance
from torchdrcpi.domains import Domain

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure


def pyplot():
    """``matplotlib.pyplot``, imported on first use (the Agg backend on a headless machine)."""
    import matplotlib

    if os.environ.get("DISPLAY") is None and os.environ.get("MPLBACKEND") is None:
        matplotlib.use("Agg")  # headless machines, CI
    import matplotlib.pyplot as plt

    return plt


def figure_formats() -> list[str]:
    """The file extensions a figure can be written as (``"png"``, ``"pdf"``, ``"svg"``, ...).

    Returns
    -------
    list of str
        Sorted, lower case, without the dot.
    """
    from matplotlib.backend_bases import FigureCanvasBase

    return sorted(FigureCanvasBase.get_supported_filetypes())


def check_figure_path(path: str | os.PathLike, what: str = "path") -> tuple[str, str]:
    """Raise unless a figure can be written to ``path``; return it and its format.

    The format is the extension of ``path``; without one, matplotlib would write
    ``path + ".png"`` instead, so a missing or unknown extension is refused.

    Parameters
    ----------
    path : str or os.PathLike
        The figure file; its extension names the format.
    what : str
        The name the messages give it, e.g. ``"--plot"``.

    Returns
    -------
    path : str
        ``path`` as a string.
    format : str
        Its extension, lower case (one of :func:`figure_formats`).

    Raises
    ------
    TypeError
        ``path`` is not a path.
    ValueError
        ``path`` is a directory or a non-regular file, its folder is missing or not
        writable, or it has no or an unknown extension.
    """
    path = check_output_path(path, what)
    fmt = os.path.splitext(path)[1][1:].lower()
    formats = figure_formats()
    if fmt not in formats:
        got = f"extension {fmt!r}" if fmt else "no extension"
        raise ValueError(
            f"{what} {path!r} has {got}; the figure format is taken from it, one of: "
            f"{', '.join(formats)}"
        )
    return path, fmt


def start(path: str | os.PathLike | None):
    """Check the figure's target (a bad one fails before the drawing, not after it), then
    return ``matplotlib.pyplot``."""
    if path is not None:
        check_figure_path(path)
    return pyplot()


def finish(fig: Figure, path: str | os.PathLike | None) -> Figure:
    """Write ``fig`` to ``path`` (when given) atomically, in the format of its extension.

    A written figure is closed: pyplot lets go of it (a loop of saved figures does not
    pile up open ones, and matplotlib does not warn after 20), while the returned object
    can still be saved again or shown with ``display(fig)``. Without ``path`` the figure
    stays open, for ``plt.show()`` or a notebook.
    """
    if path is not None:
        path, fmt = check_figure_path(path)

        def write(f):
            fig.savefig(f, format=fmt, dpi=110, bbox_inches="tight")

        try:
            atomic_write(path, write, "figure file")
        finally:
            pyplot().close(fig)
    return fig


def action_colors(n: int) -> list:
    """One colour per action (matplotlib's ``tab10``)."""
    plt = pyplot()
    return [plt.get_cmap("tab10")(i) for i in range(n)]


def action_handles(domain: Domain) -> list:
    """Legend patches: one colour per action, labelled with the action names."""
    from matplotlib.patches import Patch

    colors = action_colors(domain.n_actions)
    names = domain.action_names or [f"action {a}" for a in range(domain.n_actions)]
    return [Patch(color=c, alpha=0.55, label=n) for c, n in zip(colors, names, strict=False)]


def _number(x: Any) -> Any:
    """A 0-d tensor as its Python number (a tensor's elements, as ``tolist`` gives them)."""
    return x.item() if isinstance(x, Tensor) and x.ndim == 0 else x


def default_dims(domain: Domain) -> tuple[int, int]:
    """The two state variables a policy map shows unless told otherwise.

    The cart-pole's pole angle and angular velocity ``(θ, θ̇)``: at the centre of the box
    the cart's ``(x, ẋ)`` slice shows little but the sign of θ = 0. Otherwise the first
    two, or ``(0, 0)`` for a domain of one variable (a strip over it).

    Parameters
    ----------
    domain : Domain

    Returns
    -------
    (int, int)
    """
    from torchdrcpi.domains.cartpole import CartPole

    if isinstance(domain, CartPole):
        return (2, 3)
    return (0, 0) if domain.state_dim == 1 else (0, 1)


def check_dims(domain: Domain, dims: Any = None) -> tuple[int, int]:
    """Two different state dimensions of ``domain`` (negative ones count from the end).

    Parameters
    ----------
    domain : Domain
    dims : (int, int) or None
        None: :func:`default_dims` (``(θ, θ̇)`` for the cart-pole, the first two variables
        otherwise, ``(0, 0)`` for a domain of one variable: its map is a strip over that
        variable, the only dimension it has).

    Returns
    -------
    (int, int)
        The dimensions as non-negative Python ints (equal only for a 1-D domain).
    """
    d = domain.state_dim
    if dims is None:
        return default_dims(domain)
    try:
        i, j = (_number(k) for k in dims)
    except (TypeError, ValueError):
        raise ValueError(f"dims must be two state dimensions, got {dims!r}") from None
    # negative dimensions count from the end, as in indexing
    i, j = (v.integer(k, "dims", low=-d, high=d - 1) % d for k in (i, j))
    if i == j and d > 1:
        raise ValueError(f"dims must be two different state dimensions, got {dims!r}")
    return i, j


def check_map(
    domain: Domain,
    fixed: Sequence[float] | None,
    resolution: int,
    dims: tuple[int, int] | None = None,
) -> tuple[list[float] | None, int, tuple[int, int]]:
    """The arguments of a policy map, checked before anything is drawn or evaluated.

    Parameters
    ----------
    domain : Domain
    fixed : sequence of float or None
        One finite value per state variable, or None.
    resolution : int
        At least 2 grid points per axis, and a grid that fits in memory.
    dims : (int, int) or None
        Two different state dimensions (negative ones count from the end); None: the
        default of :func:`check_dims`.

    Returns
    -------
    (list of float or None, int, (int, int))
        ``fixed``, ``resolution`` and ``dims`` as plain Python numbers.
    """
    d = domain.state_dim
    resolution = v.integer(_number(resolution), "resolution", low=2)
    # the grid (float64 and the domain's dtype) and its actions, refused before any work
    check_rows(
        resolution**2, 16 * d + 16, "the policy map's grid", torch.device("cpu"), "resolution"
    )
    i, j = check_dims(domain, dims)
    if fixed is not None:
        values = list(fixed.tolist() if isinstance(fixed, Tensor) else fixed)
        if len(values) != d:
            raise ValueError(
                f"fixed must give all {d} state variables of {domain.name} "
                f"({', '.join(domain.state_names)}), got {len(values)}"
            )
        fixed = [v.real(_number(x), f"fixed[{k}]") for k, x in enumerate(values)]
    return fixed, resolution, (i, j)


def policy_map(
    policy: Callable[[Tensor], Tensor],
    domain: Domain,
    *,
    ax: Axes | None = None,
    dims: tuple[int, int] | None = None,
    fixed: Sequence[float] | None = None,
    resolution: int = 200,
    legend: bool = True,
    marks: bool = True,
) -> Axes:
    """Draw the action the policy takes on a grid over two state dimensions.

    Parameters
    ----------
    policy : callable
        Raw states ``[N, d]`` → action indices.
    domain : Domain
    ax : Axes, optional
    dims : (int, int), optional
        The two state dimensions on the x and y axes; default :func:`default_dims`
        (``(θ, θ̇)`` for the cart-pole, the first two otherwise, or for a domain of one
        variable ``(0, 0)``: a strip over that variable).
    fixed : sequence of float, optional
        Raw values of all ``d`` state variables; those of ``dims`` are ignored (default:
        the centre of the state box). Needed to slice a 4-D domain.
    resolution : int
        Grid points per axis.
    legend : bool
        Add a legend: the action names, and the marks drawn.
    marks : bool
        Draw the start region (the box of D, dashed, where the domain sets one) and the
        mountain car's goal ``x >= goal`` (a green line), see :func:`landmarks`.

    Returns
    -------
    matplotlib.axes.Axes
        The axes drawn on.
    """
    fixed, resolution, (i, j) = check_map(domain, fixed, resolution, dims)
    plt = pyplot()
    from matplotlib.colors import ListedColormap

    if ax is None:
        _, ax = plt.subplots(figsize=(5, 4))
    lo, hi = domain.state_low.cpu().double(), domain.state_high.cpu().double()
    base = (lo + hi) / 2 if fixed is None else torch.as_tensor(fixed, dtype=torch.float64)
    strip = i == j  # a 1-D domain: one row of cells over its variable
    xs = torch.linspace(float(lo[i]), float(hi[i]), resolution, dtype=torch.float64)
    ys = torch.linspace(float(lo[j]), float(hi[j]), 1 if strip else resolution, dtype=torch.float64)
    gx, gy = torch.meshgrid(xs, ys, indexing="xy")
    grid = base.repeat(gx.numel(), 1)
    grid[:, j], grid[:, i] = gy.reshape(-1), gx.reshape(-1)  # (x last: a strip's variable)
    with torch.no_grad():
        actions = policy(grid.to(device=domain.device, dtype=domain.dtype)).cpu()
    colors = action_colors(domain.n_actions)
    y_extent = (0.0, 1.0) if strip else (float(lo[j]), float(hi[j]))
    ax.imshow(
        actions.reshape(len(ys), resolution).numpy(),
        origin="lower",
        extent=(float(lo[i]), float(hi[i]), *y_extent),
        aspect="auto",
        cmap=ListedColormap(colors),
        vmin=-0.5,
        vmax=domain.n_actions - 0.5,
        interpolation="nearest",
        alpha=0.55,
    )
    names = domain.state_names
    ax.set_xlabel(names[i] if names else f"s[{i}]")
    if strip:
        ax.set_yticks([])
    else:
        ax.set_ylabel(names[j] if names else f"s[{j}]")
    drawn = landmarks(ax, domain, (i, j)) if marks else set()
    if legend:
        handles, labels = legend_handles(domain, drawn)
        ax.legend(
            handles,
            labels,
            loc="upper right",
            fontsize=7,
            framealpha=0.8,
            handler_map=tuple_handler(),
        )
    return ax


def overlay(
    ax: Axes,
    domain: Domain,
    policy: Any,
    probes: Tensor | None,
    dims: tuple[int, int],
) -> set[str]:
    """Support vectors (edge colour = their action's classifier) and probe states.

    Returns
    -------
    set of str
        What was drawn, for the legend: ``"probes"`` and/or ``"support vectors"``.
    """
    i, j = dims
    drawn: set[str] = set()

    def ys(x: Tensor) -> Tensor:  # a strip (1-D domain) draws its points across its middle
        return torch.full_like(x[:, i], 0.5) if i == j else x[:, j]

    if probes is not None and len(probes):
        p = probes.detach().cpu().double()
        ax.scatter(p[:, i], ys(p), s=6, c="k", marker=".", label="probe states", zorder=3)
        drawn.add("probes")
    classifier = getattr(policy, "classifier", None)
    if classifier is not None:
        colors = action_colors(domain.n_actions)
        for a, est in enumerate(classifier.estimators_):
            if est.is_constant_ or len(est.support_vectors_) == 0:
                continue
            sv = domain.unscale(est.support_vectors_.to(domain.device, domain.dtype))
            sv = sv.detach().cpu().double()
            ax.scatter(
                sv[:, i],
                ys(sv),
                s=28,
                facecolors="none",
                edgecolors=[colors[a]],
                linewidths=1.2,
                zorder=4,
            )
            drawn.add("support vectors")
    return drawn


def _mountain_goal(domain: Domain) -> float | None:
    """The mountain car's goal position (``x >= goal`` ends an episode), else None."""
    from torchdrcpi.domains.mountain_car import MountainCar

    return float(domain.params.goal) if isinstance(domain, MountainCar) else None


def landmarks(ax: Axes, domain: Domain, dims: tuple[int, int]) -> set[str]:
    """The start region (the box of D, where the domain sets one) and the mountain car's
    goal, on a policy map over ``dims``.

    Returns
    -------
    set of str
        What was drawn, for the legend: ``"start"`` and/or ``"goal"``.
    """
    from matplotlib.patches import Rectangle

    i, j = dims
    drawn: set[str] = set()
    if domain.initial_low is not None and domain.initial_high is not None and i != j:
        lo, hi = domain.initial_low.cpu().double(), domain.initial_high.cpu().double()
        # a box of zero height (the car starts at rest) is drawn as its line
        ax.add_patch(
            Rectangle(
                (float(lo[i]), float(lo[j])),
                float(hi[i] - lo[i]),
                float(hi[j] - lo[j]),
                fill=False,
                edgecolor="k",
                linestyle="--",
                linewidth=1.6,
                zorder=5,
            )
        )
        drawn.add("start")
    goal = _mountain_goal(domain)
    if goal is not None and 0 in (i, j):
        # the map ends at the goal (the probe box is [x_min, goal]): a band beyond it
        get, set_, span = (
            (ax.get_xlim, ax.set_xlim, ax.axvspan)
            if i == 0
            else (ax.get_ylim, ax.set_ylim, ax.axhspan)
        )
        low, high = get()
        beyond = goal + 0.04 * (high - low)
        span(goal, beyond, color="tab:green", alpha=0.8, linewidth=0, zorder=5)
        set_(low, max(high, beyond))
        drawn.add("goal")
    return drawn


def legend_handles(domain: Domain, drawn: set[str]) -> tuple[list, list[str]]:
    """Legend entries for the actions and what :func:`overlay` / :func:`landmarks` drew.

    Returns
    -------
    handles, labels : list, list of str
        For ``legend(handles, labels, handler_map=tuple_handler())``: support vectors are one
        entry of circles in the action colours they are drawn in.
    """
    from matplotlib.patches import Patch

    plt = pyplot()
    handles: list = action_handles(domain)
    labels = [h.get_label() for h in handles]
    if "probes" in drawn:
        handles.append(plt.Line2D([], [], marker=".", color="k", linestyle=""))
        labels.append("probe states")
    if "support vectors" in drawn:
        circles = tuple(
            plt.Line2D([], [], marker="o", markerfacecolor="none", markeredgecolor=c, linestyle="")
            for c in action_colors(domain.n_actions)
        )
        handles.append(circles)
        labels.append("support vectors (in their action's colour)")
    if "start" in drawn:
        handles.append(plt.Line2D([], [], color="k", linestyle="--"))
        labels.append("start states")
    goal = _mountain_goal(domain)
    if "goal" in drawn and goal is not None:
        handles.append(Patch(color="tab:green", alpha=0.8))
        labels.append(f"goal (x ≥ {goal:g})")
    return handles, labels


def tuple_handler() -> dict:
    """The ``handler_map`` that draws a tuple of handles side by side (support vectors)."""
    from matplotlib.legend_handler import HandlerTuple

    return {tuple: HandlerTuple(ndivide=None)}


def perf(evaluation, goal: bool = True) -> str:
    """An evaluation as the progress log writes it, or ``"no evaluation"``."""
    if evaluation is None:
        return "no evaluation"
    e = evaluation
    return format_performance(e.success_rate, e.mean_steps, e.mean_return, goal)


def slice_note(domain: Domain, fixed: Sequence[float] | None, dims=None) -> str:
    """``"\nat ψ = 0.00, ψ̇ = 0.00"`` (a line of its own) for a domain of more than two
    variables: the values of the variables the map does not show (``dims``, default
    :func:`default_dims`)."""
    if domain.state_dim <= 2:
        return ""
    dims = default_dims(domain) if dims is None else dims
    lo, hi = domain.state_low.cpu().double(), domain.state_high.cpu().double()
    base = ((lo + hi) / 2).tolist() if fixed is None else [float(v) for v in fixed]
    names = domain.state_names or [f"s[{k}]" for k in range(domain.state_dim)]
    parts = [f"{names[k]} = {base[k]:.2f}" for k in range(domain.state_dim) if k not in dims]
    return "\nat " + ", ".join(parts)
