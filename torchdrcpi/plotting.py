"""Figures: policy maps with support vectors and probe states (the paper's Figures 1–2),
policy slices for the 4-D acrobot, and learning curves from a Table I sweep.

Every function returns its :class:`matplotlib.figure.Figure` and, given ``path``, writes it.
Nothing here is imported by the algorithms; matplotlib is loaded on first use.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable, Sequence
from typing import TYPE_CHECKING, Any

import torch
from torch import Tensor

from torchdrcpi.domains import Domain

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from torchdrcpi.api import FitResult


def _plt():
    import matplotlib

    if os.environ.get("DISPLAY") is None and os.environ.get("MPLBACKEND") is None:
        matplotlib.use("Agg")  # headless machines, CI
    import matplotlib.pyplot as plt

    return plt


def _action_colors(n: int) -> list:
    plt = _plt()
    return [plt.get_cmap("tab10")(i) for i in range(n)]


def _action_handles(domain: Domain) -> list:
    """Legend patches: one colour per action, labelled with the action names."""
    from matplotlib.patches import Patch

    colors = _action_colors(domain.n_actions)
    names = domain.action_names or [f"action {a}" for a in range(domain.n_actions)]
    return [Patch(color=c, alpha=0.55, label=n) for c, n in zip(colors, names, strict=False)]


def _finish(fig: Figure, path: str | os.PathLike | None) -> Figure:
    if path is not None:
        fig.savefig(path, dpi=110, bbox_inches="tight")
    return fig


def policy_map(
    policy: Callable[[Tensor], Tensor],
    domain: Domain,
    *,
    ax: Axes | None = None,
    dims: tuple[int, int] = (0, 1),
    fixed: Sequence[float] | None = None,
    resolution: int = 200,
    legend: bool = True,
) -> Axes:
    """Draw the action the policy takes on a grid over two state dimensions.

    Parameters
    ----------
    policy : callable
        Raw states ``[N, d]`` → action indices.
    domain : Domain
    ax : Axes, optional
    dims : (int, int)
        The two state dimensions on the x and y axes.
    fixed : sequence of float, optional
        Raw values of all ``d`` state variables; those of ``dims`` are ignored (default:
        the centre of the state box). Needed to slice a 4-D domain.
    resolution : int
        Grid points per axis.
    legend : bool
        Add a legend with the action names.
    """
    plt = _plt()
    from matplotlib.colors import ListedColormap

    if ax is None:
        _, ax = plt.subplots(figsize=(5, 4))
    i, j = dims
    lo, hi = domain.state_low.cpu().double(), domain.state_high.cpu().double()
    base = (lo + hi) / 2 if fixed is None else torch.as_tensor(fixed, dtype=torch.float64)
    xs = torch.linspace(float(lo[i]), float(hi[i]), resolution, dtype=torch.float64)
    ys = torch.linspace(float(lo[j]), float(hi[j]), resolution, dtype=torch.float64)
    gx, gy = torch.meshgrid(xs, ys, indexing="xy")
    grid = base.repeat(gx.numel(), 1)
    grid[:, i], grid[:, j] = gx.reshape(-1), gy.reshape(-1)
    with torch.no_grad():
        actions = policy(grid.to(device=domain.device, dtype=domain.dtype)).cpu()
    colors = _action_colors(domain.n_actions)
    ax.imshow(
        actions.reshape(resolution, resolution).numpy(),
        origin="lower",
        extent=(float(lo[i]), float(hi[i]), float(lo[j]), float(hi[j])),
        aspect="auto",
        cmap=ListedColormap(colors),
        vmin=-0.5,
        vmax=domain.n_actions - 0.5,
        interpolation="nearest",
        alpha=0.55,
    )
    names = domain.state_names
    ax.set_xlabel(names[i] if names else f"s[{i}]")
    ax.set_ylabel(names[j] if names else f"s[{j}]")
    if legend:
        ax.legend(handles=_action_handles(domain), loc="upper right", fontsize=7, framealpha=0.8)
    return ax


def _overlay(
    ax: Axes,
    domain: Domain,
    policy: Any,
    probes: Tensor | None,
    dims: tuple[int, int],
) -> None:
    """Support vectors (edge colour = their action's classifier) and probe states."""
    i, j = dims
    if probes is not None and len(probes):
        p = probes.detach().cpu().double()
        ax.scatter(p[:, i], p[:, j], s=6, c="k", marker=".", label="probe states", zorder=3)
    classifier = getattr(policy, "classifier", None)
    if classifier is not None:
        colors = _action_colors(domain.n_actions)
        for a, est in enumerate(classifier.estimators_):
            if est.is_constant_ or len(est.support_vectors_) == 0:
                continue
            sv = domain.unscale(est.support_vectors_.to(domain.device, domain.dtype))
            sv = sv.detach().cpu().double()
            ax.scatter(
                sv[:, i],
                sv[:, j],
                s=28,
                facecolors="none",
                edgecolors=[colors[a]],
                linewidths=1.2,
                zorder=4,
            )


def plot_iterations(
    result: FitResult,
    path: str | os.PathLike | None = None,
    *,
    max_panels: int = 8,
    fixed: Sequence[float] | None = None,
    resolution: int = 150,
) -> Figure:
    """Figures 1–2: per iteration, the policy map, its support vectors and the probe states
    that trained it (uniform at iteration 1, directed later for DRCPI).

    For a domain with more than two state variables the maps are slices over the first two
    at ``fixed`` (default: the centre of the box, e.g. ψ = ψ̇ = 0 for the acrobot) and the
    probe states are projected on them.
    """
    plt = _plt()
    accepted = [r for r in result.history if r.accepted][:max_panels]
    # The last iteration improved on nothing; its first directed attempt still shows where
    # DRCPI looks next: probes around the *final* policy's boundaries.
    last = [r for r in result.history if r.iteration == result.iterations + 1]
    tail = [last[0]] if last and last[0].probe_kind == "directed" and not last[0].accepted else []
    domain = result.domain
    panels = max(1, len(accepted) + len(tail))
    cols = min(panels, 4)
    rows = math.ceil(panels / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.6 * rows), squeeze=False)
    for ax in axes.flat[panels:]:
        ax.axis("off")
    if not accepted:
        policy_map(result.policy, domain, ax=axes[0, 0], fixed=fixed, resolution=resolution)
        axes[0, 0].set_title("initial policy (no attempt improved)")
    for ax, r in zip(axes.flat, accepted, strict=False):
        policy_map(r.candidate, domain, ax=ax, fixed=fixed, resolution=resolution, legend=False)
        _overlay(ax, domain, r.candidate, r.probe_states, (0, 1))
        ax.set_title(
            f"iteration {r.iteration}: {r.probe_kind} probes ({len(r.probe_states)}), "
            f"SVs {sum(r.support_vectors)}",
            fontsize=8,
        )
    for r in tail:
        ax = axes.flat[len(accepted)]
        policy_map(result.policy, domain, ax=ax, fixed=fixed, resolution=resolution, legend=False)
        _overlay(ax, domain, result.policy, r.probe_states, (0, 1))
        ax.set_title(
            f"final policy and the next {len(r.probe_states)} directed probes (not improving)",
            fontsize=8,
        )
    handles = _action_handles(domain)
    handles.append(plt.Line2D([], [], marker=".", color="k", linestyle="", label="probe states"))
    handles.append(
        plt.Line2D(
            [],
            [],
            marker="o",
            color="gray",
            markerfacecolor="none",
            linestyle="",
            label="support vectors",
        )
    )
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8)
    c = result.config
    fig.suptitle(f"{c.algorithm.upper()} on {domain.name} ({c.kernel}), seed {result.seed}")
    fig.tight_layout(rect=(0, 0.06, 1, 0.95))
    return _finish(fig, path)


def plot_policy_slices(
    policy: Callable[[Tensor], Tensor],
    domain: Domain,
    slices: Iterable[Sequence[float]] = ((0.0, 0.0), (math.pi / 2, 0.0), (-math.pi / 2, 0.0)),
    path: str | os.PathLike | None = None,
    *,
    probes: Tensor | None = None,
    resolution: int = 150,
) -> Figure:
    """Slices of a 4-D policy over its first two variables (acrobot: θ, θ̇) at given values
    of the last two (ψ, ψ̇); ``probes`` are projected on every slice."""
    plt = _plt()
    slices = [tuple(s) for s in slices]
    if domain.state_dim != 4:
        raise ValueError(f"policy slices need a 4-D domain, {domain.name} has {domain.state_dim}")
    fig, axes = plt.subplots(1, len(slices), figsize=(4.2 * len(slices), 3.6), squeeze=False)
    for k, (ax, (a, b)) in enumerate(zip(axes[0], slices, strict=True)):
        fixed = [0.0, 0.0, a, b]
        policy_map(policy, domain, ax=ax, fixed=fixed, resolution=resolution, legend=k == 0)
        _overlay(ax, domain, policy, probes, (0, 1))
        n2, n3 = domain.state_names[2], domain.state_names[3]
        ax.set_title(f"{n2} = {a:.2f}, {n3} = {b:.2f}", fontsize=9)
    fig.tight_layout()
    return _finish(fig, path)


def plot_learning_curves(
    records: Iterable[dict[str, Any]],
    path: str | os.PathLike | None = None,
    *,
    domain: str | None = None,
    kernel: str | None = None,
) -> Figure:
    """Return and success of the current policy vs cumulative rollouts, RCPI vs DRCPI.

    ``records`` are the per-run records of :func:`torchdrcpi.experiments.sweep`; each run
    is a step curve (the policy changes only when an attempt is accepted).
    """
    plt = _plt()
    runs = [
        r
        for r in records
        if r.get("status") == "ok"
        and (domain is None or r["domain"] == domain)
        and (kernel is None or r["kernel"] == kernel)
    ]
    if not runs:
        raise ValueError("no successful runs match the requested domain/kernel")
    fig, (ax_r, ax_s) = plt.subplots(1, 2, figsize=(10, 3.8))
    colors = {"rcpi": "tab:blue", "drcpi": "tab:red"}
    labelled = set()
    for r in runs:
        pts = [[0, *r["initial"]], *r["curve"]]
        total = r["rollouts"]
        pts.append([max(total, pts[-1][0]), pts[-1][1], pts[-1][2]])
        x = [p[0] for p in pts]
        label = None if r["algorithm"] in labelled else r["algorithm"].upper()
        labelled.add(r["algorithm"])
        color = colors.get(r["algorithm"], "gray")
        ax_r.step(x, [p[1] for p in pts], where="post", color=color, alpha=0.6, label=label)
        ax_s.step(x, [p[2] for p in pts], where="post", color=color, alpha=0.6, label=label)
    for ax, name in ((ax_r, "return of the current policy"), (ax_s, "success rate")):
        ax.set_xlabel("cumulative rollouts")
        ax.set_ylabel(name)
        ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 0))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    title = " / ".join(x for x in (domain, kernel) if x) or "all runs"
    fig.suptitle(f"learning curves: {title}")
    fig.tight_layout()
    return _finish(fig, path)
