"""Figures: policy maps with support vectors and probe states (the paper's Figures 1–2),
policy slices for the 4-D acrobot, a run's learning curve, trajectories of a policy acting,
the acrobot's arm swinging up, and learning curves from a Table I sweep.

Every figure function returns its :class:`matplotlib.figure.Figure` and, given ``path``,
writes it and closes it: pyplot lets go of a written figure (saving many in a loop does
not pile up open ones), while the returned object can still be saved again or shown with
``display(fig)``. Without ``path`` the figure stays open, for ``plt.show()`` or a notebook.
The format follows the extension of ``path`` (``.png``, ``.pdf``, ``.svg``, ...;
:func:`check_figure_path` lists them) and is checked before anything is drawn. The write is
atomic, as for policies: a full disk or a failing write leaves the previous file intact.
A run's figures take its parts (the attempt records, the final policy, the domain), not the
api's result object. Nothing here is imported by the algorithms; matplotlib is loaded on
first use.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable, Sequence
from typing import TYPE_CHECKING, Any, cast

import torch
from torch import Tensor

import torchdrcpi._validate as v
from torchdrcpi._plot_base import (
    _number,
    check_dims,
    check_figure_path,
    check_map,
    figure_formats,
    finish,
    landmarks,
    legend_handles,
    overlay,
    perf,
    policy_map,
    slice_note,
    start,
    tuple_handler,
)
from torchdrcpi.domains import Domain
from torchdrcpi.episodes import follow

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from torchdrcpi.evaluation import Evaluation
    from torchdrcpi.records import AttemptRecord

__all__ = [
    "check_figure_path",
    "figure_formats",
    "plot_acrobot_swing",
    "plot_iterations",
    "plot_learning_curve",
    "plot_learning_curves",
    "plot_policy_slices",
    "plot_trajectory",
    "policy_map",
    "simulate_trajectories",
]


# The probe kinds of AttemptRecord.probe_kind, in the titles' words.
_PROBE_WORDS = {
    "uniform": "probes drawn uniformly",
    "directed": "probes at the action boundaries",
    "uniform-fallback": "uniform probes (no boundary found)",
    "uniform-recovery": "uniform probes (recovery attempt)",
    "uniform-restart": "uniform probes (restarted iteration)",
}


def _probe_words(record: AttemptRecord) -> str:
    """``"200 probes at the action boundaries"``: how many probes and of which kind."""
    return f"{len(record.probe_states)} {_PROBE_WORDS.get(record.probe_kind, record.probe_kind)}"


def plot_iterations(
    history: Sequence[AttemptRecord],
    policy: Callable[[Tensor], Tensor],
    domain: Domain,
    path: str | os.PathLike | None = None,
    *,
    evaluation: Evaluation | None = None,
    label: str | None = None,
    max_panels: int = 8,
    fixed: Sequence[float] | None = None,
    resolution: int = 150,
    columns: int = 4,
    dims: tuple[int, int] | None = None,
) -> Figure:
    """Figures 1–2: per iteration, the policy map, its support vectors and the probe states
    that trained it (uniform at iteration 1, directed later for DRCPI).

    Each panel's title gives the iteration, the number and kind of probes, the support
    vectors, and the policy's return and success (its acceptance evaluation; the final
    panel, the final evaluation). The start region (the box of D) is dashed and the
    mountain car's goal is a green line. For a domain with more than two state variables
    the maps are slices over two of them (``dims``: default θ, θ̇ for the cart-pole, the
    first two otherwise) at ``fixed`` (default: the centre of the box, e.g. ψ = ψ̇ = 0 for
    the acrobot), the titles say which slice, and the probe states are projected on them.
    :meth:`torchdrcpi.FitResult.plot` draws it for a fitted run.

    Parameters
    ----------
    history : sequence of AttemptRecord
        The run's attempts in order (``FitResult.history``): their candidates, probe
        states and acceptance evaluations make the panels.
    policy : callable
        The run's final policy (raw states ``[N, d]`` → action indices), drawn when no
        attempt improved and beside the probes of a last, rejected directed attempt.
    domain : Domain
        The simulator the run learned on.
    path : path-like, optional
        Also write the figure there (and close it, see the module's note).
    evaluation : Evaluation, optional
        The final policy's evaluation, quoted in the final panel's title.
    label : str, optional
        What the figure's title calls the run (e.g. ``"DRCPI on acrobot (rbf), seed 0"``);
        default the domain's name.
    max_panels : int
        Draw at most this many accepted iterations.
    fixed : sequence of float, optional
        Raw values of all state variables for the slice (those of the two axes are
        ignored); default the centre of the state box.
    resolution : int
        Grid points per axis of each map.
    columns : int
        Panels per row at most (1 puts one per row: legible on a narrow page).
    dims : (int, int), optional
        The two state variables of the maps (default as said above).

    Returns
    -------
    matplotlib.figure.Figure
    """
    columns = v.positive_int(columns, "columns")
    max_panels = v.positive_int(max_panels, "max_panels")
    fixed, resolution, dims = check_map(domain, fixed, resolution, dims)
    plt = start(path)
    accepted = [r for r in history if r.accepted]
    # The last iteration improved on nothing; its first directed attempt still shows where
    # DRCPI looks next: probes around the *final* policy's boundaries.
    last = [r for r in history if r.iteration == len(accepted) + 1]
    tail = [last[0]] if last and last[0].probe_kind == "directed" and not last[0].accepted else []
    accepted = accepted[:max_panels]
    note = slice_note(domain, fixed, dims)
    goal = domain.termination_is_success
    panels = max(1, len(accepted) + len(tail))
    cols = min(panels, columns)
    rows = math.ceil(panels / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.9 * rows), squeeze=False)
    for ax in axes.flat[panels:]:
        ax.axis("off")
    drawn: set[str] = set()

    def draw(ax, pi, probes, title: str) -> None:
        policy_map(
            pi,
            domain,
            ax=ax,
            dims=dims,
            fixed=fixed,
            resolution=resolution,
            legend=False,
            marks=False,
        )
        drawn.update(overlay(ax, domain, pi, probes, dims), landmarks(ax, domain, dims))
        ax.set_title(title, fontsize=8)

    if not accepted:
        draw(
            axes[0, 0],
            policy,
            None,
            f"initial policy (no attempt improved)\n{perf(evaluation, goal)}{note}",
        )
    for ax, r in zip(axes.flat, accepted, strict=False):
        # an accepted attempt keeps its candidate (typed optional for the others)
        candidate = cast("Callable[[Tensor], Tensor]", r.candidate)
        draw(
            ax,
            candidate,
            r.probe_states,
            f"iteration {r.iteration}: {sum(r.support_vectors)} support vectors,\n"
            f"learned from {_probe_words(r)}\n{perf(r.evaluation, goal)}{note}",
        )
    for r in tail:
        draw(
            axes.flat[len(accepted)],
            policy,
            r.probe_states,
            f"final policy, on fresh episodes:\n{perf(evaluation, goal)}\n"
            f"the next attempt's {_probe_words(r)}\n(no better policy found){note}",
        )
    handles, labels = legend_handles(domain, drawn)
    ncol = min(len(handles), 4 if cols > 1 else 2)
    fig.legend(
        handles, labels, loc="lower center", ncol=ncol, fontsize=8, handler_map=tuple_handler()
    )
    fig.suptitle(domain.name if label is None else label)
    # room in inches for the legend's rows below the panels (tight_layout leaves the title's)
    legend_height = 0.22 * math.ceil(len(handles) / ncol) + 0.1
    fig.tight_layout(rect=(0, legend_height / (3.9 * rows), 1, 1))
    return finish(fig, path)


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
    of the last two (ψ, ψ̇); ``probes`` are projected on every slice.

    Parameters
    ----------
    policy : callable
        Raw states ``[N, 4]`` → action indices.
    domain : Domain
        A 4-D domain.
    slices : iterable of (float, float)
        Values of the third and fourth state variables, one slice each; each panel's title
        says which.
    path : path-like, optional
        Also write the figure there.
    probes : Tensor, optional
        ``[n, 4]`` raw states to project on every slice.
    resolution : int
        Grid points per axis.

    Returns
    -------
    matplotlib.figure.Figure
    """
    if domain.state_dim != 4:
        raise ValueError(f"policy slices need a 4-D domain, {domain.name} has {domain.state_dim}")
    slices = [_slice_values(s, k) for k, s in enumerate(slices)]
    if not slices:
        raise ValueError("slices must give at least one (value, value) pair")
    _, resolution, _ = check_map(domain, None, resolution)
    plt = start(path)
    fig, axes = plt.subplots(1, len(slices), figsize=(4.2 * len(slices), 3.6), squeeze=False)
    for k, (ax, (a, b)) in enumerate(zip(axes[0], slices, strict=True)):
        fixed = [0.0, 0.0, a, b]
        policy_map(policy, domain, ax=ax, fixed=fixed, resolution=resolution, legend=k == 0)
        overlay(ax, domain, policy, probes, (0, 1))
        n2, n3 = domain.state_names[2], domain.state_names[3]
        ax.set_title(f"{n2} = {a:.2f}, {n3} = {b:.2f}", fontsize=9)
    fig.tight_layout()
    return finish(fig, path)


def _slice_values(pair: Any, k: int) -> tuple[float, float]:
    """One slice's two finite values (of the third and fourth state variables)."""
    try:
        a, b = pair
    except (TypeError, ValueError):
        raise ValueError(f"slices[{k}] must be a (value, value) pair, got {pair!r}") from None
    return v.real(_number(a), f"slices[{k}][0]"), v.real(_number(b), f"slices[{k}][1]")


def plot_learning_curve(
    history: Sequence[AttemptRecord],
    domain: Domain,
    path: str | os.PathLike | None = None,
    *,
    initial_evaluation: Evaluation,
    evaluation: Evaluation,
    label: str | None = None,
) -> Figure:
    """Return and success of the current policy over one run, per iteration and vs rollouts.

    Iteration 0 is the random initial policy π0; iteration k the policy accepted at
    iteration k, as its acceptance evaluation measured it. The final policy's evaluation
    on fresh episodes is the separate marker at the end.
    :meth:`torchdrcpi.FitResult.plot_learning_curve` draws it for a fitted run.

    Parameters
    ----------
    history : sequence of AttemptRecord
        The run's attempts in order (``FitResult.history``): the accepted ones' evaluations
        and every attempt's rollouts make the curves.
    domain : Domain
        The simulator (whether termination is success, and its name).
    path : path-like, optional
        Also write the figure there.
    initial_evaluation : Evaluation
        π0 under the acceptance evaluation, the curves' first point.
    evaluation : Evaluation
        The final policy on fresh episodes, the marker at the end.
    label : str, optional
        What the figure's title calls the run; default the domain's name.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = start(path)
    xs_it, xs_ro, rets, succ = [0], [0], [], []
    rets.append(initial_evaluation.mean_return)
    succ.append(initial_evaluation.success_rate)
    spent = 0
    for r in history:
        spent += r.rollouts
        if r.accepted and r.evaluation is not None:
            xs_it.append(r.iteration)
            xs_ro.append(spent)
            rets.append(r.evaluation.mean_return)
            succ.append(r.evaluation.success_rate)
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    ax_r, ax_s, ax_c = axes
    final = evaluation
    for ax, ys, name, fin in (
        (ax_r, rets, "discounted return of the current policy", final.mean_return),
        (ax_s, [100 * y for y in succ], "success rate (%)", 100 * final.success_rate),
    ):
        ax.plot(xs_it, ys, "o-", color="tab:red", label="accepted policy (acceptance episodes)")
        ax.plot(
            [xs_it[-1]], [fin], "D", color="k", markersize=7, label="final policy, fresh episodes"
        )
        ax.set_xlabel("iteration (0 = random π0)")
        ax.set_ylabel(name)
        ax.set_xticks(xs_it)
        ax.grid(alpha=0.3)
    ax_s.set_ylim(-3, 103)
    ax_r.legend(fontsize=7, loc="best")
    ax_c.step(
        [*xs_ro, max(spent, xs_ro[-1])],
        [100 * y for y in (*succ, succ[-1])],
        where="post",
        color="tab:red",
    )
    ax_c.plot(xs_ro, [100 * y for y in succ], "o", color="tab:red")
    ax_c.axvline(spent, color="gray", linestyle=":", label="rollouts spent in total")
    ax_c.set_xlabel("cumulative rollouts")
    ax_c.set_ylabel("success rate (%)")
    ax_c.set_ylim(-3, 103)
    ax_c.ticklabel_format(axis="x", style="sci", scilimits=(0, 0))
    ax_c.grid(alpha=0.3)
    ax_c.legend(fontsize=7, loc="lower right")
    iterations = sum(r.accepted for r in history)
    fig.suptitle(
        f"{domain.name if label is None else label}: "
        f"{perf(final, domain.termination_is_success)}\n"
        f"{iterations} iterations, {len(history)} attempts"
    )
    fig.tight_layout()
    return finish(fig, path)


def simulate_trajectories(
    policy: Callable[[Tensor], Tensor],
    domain: Domain,
    *,
    episodes: int = 3,
    max_steps: int = 500,
    seed: int = 0,
    noise: bool = True,
    states: Tensor | None = None,
) -> list[Tensor]:
    """States visited by ``policy`` from D, episode by episode.

    Parameters
    ----------
    policy : callable
        Raw states ``[N, d]`` → action indices.
    domain : Domain
        The simulator.
    episodes : int
        Episodes to run (ignored when ``states`` is given).
    max_steps : int
        Steps per episode at most.
    seed : int
        Seeds the initial states and the noise.
    noise : bool
        Apply the domain's control noise (as during learning); ``False`` steps the noise-free
        dynamics.
    states : Tensor, optional
        ``[E, d]`` start states instead of draws from D.

    Returns
    -------
    list of Tensor
        One ``[T_e + 1, d]`` float64 CPU tensor per episode, the start state included; an
        episode ends at termination or after ``max_steps`` steps.
    """
    episodes, max_steps, seed, noise = _check_trajectories(
        episodes, max_steps, seed, noise, states is None
    )
    g = torch.Generator(device=domain.device).manual_seed(int(seed))
    if states is None:
        s = domain.sample_initial(int(episodes), g)
    else:
        domain.check_states(states)
        s = states
    # the domain's own step (noise drawn, or none without it), unchecked after the start;
    # batch row = episode throughout (never compacted), each keeps the states it reached
    stepper = domain if noise else domain.without_noise()
    rows = [[x] for x in s.detach().cpu().double()]

    def observe(before: Tensor, after: Tensor, alive: Tensor) -> None:
        cpu = after.detach().cpu().double()
        for k in torch.nonzero(alive.cpu()).flatten().tolist():
            rows[k].append(cpu[k])

    never = (math.inf, 1.0)
    follow(
        stepper,
        policy,
        s,
        g,
        int(max_steps),
        observe=observe,
        check=False,
        compact_at=never,
        finite=False,
    )
    return [torch.stack(r) for r in rows]


def _check_trajectories(
    episodes: int, max_steps: int, seed: int, noise: bool, from_d: bool
) -> tuple[int, int, int, bool]:
    """The trajectory arguments checked (``episodes`` only where the starts come from D)."""
    if from_d:
        episodes = v.positive_int(episodes, "episodes")
    max_steps = v.non_negative_int(max_steps, "max_steps")  # 0: the start states alone
    return episodes, max_steps, v.seed(seed), v.boolean(noise, "noise")


def plot_trajectory(
    policy: Callable[[Tensor], Tensor],
    domain: Domain,
    path: str | os.PathLike | None = None,
    *,
    episodes: int = 3,
    max_steps: int = 500,
    seed: int = 0,
    noise: bool = True,
    dims: tuple[int, int] | None = None,
) -> Figure:
    """The policy acting: every state variable over time, and the phase portrait.

    The phase portrait (domains of two or more variables) draws the trajectories over the
    policy map of ``dims`` (for a domain of more than two variables, the map is the slice
    through the centre of the box, as its title says; the trajectories are projected on it).

    Parameters
    ----------
    policy, domain
        As for :func:`simulate_trajectories`.
    path : path-like, optional
        Also write the figure there.
    episodes, max_steps, seed, noise
        As for :func:`simulate_trajectories`.
    dims : (int, int), optional
        The two state variables of the phase portrait (default the first two).

    Returns
    -------
    matplotlib.figure.Figure
    """
    episodes, max_steps, seed, noise = _check_trajectories(episodes, max_steps, seed, noise, True)
    # the phase portrait's map: its dims, before any simulation (a 1-D domain has none)
    ij = check_dims(domain, dims) if domain.state_dim >= 2 else (0, 0)
    plt = start(path)
    trajectories = simulate_trajectories(
        policy, domain, episodes=episodes, max_steps=max_steps, seed=seed, noise=noise
    )
    d = domain.state_dim
    names = domain.state_names or [f"s[{k}]" for k in range(d)]
    phase = d >= 2  # a 1-D domain has no phase portrait
    ncols = d + 1 if phase else d
    fig = plt.figure(figsize=(max(4.0 * ncols, 6.0), 3.6))
    grid = fig.add_gridspec(1, ncols, width_ratios=[1] * d + ([1.3] if phase else []))
    colors = [plt.get_cmap("Dark2")(k % 8) for k in range(len(trajectories))]
    for k in range(d):
        ax = fig.add_subplot(grid[0, k])
        for e, traj in enumerate(trajectories):
            ax.plot(traj[:, k].numpy(), color=colors[e], linewidth=1)
        ax.set_xlabel("step")
        ax.set_ylabel(names[k])
        ax.grid(alpha=0.3)
    if phase:
        ax = fig.add_subplot(grid[0, d])
        policy_map(policy, domain, ax=ax, dims=ij, resolution=120, legend=True)
        for e, traj in enumerate(trajectories):
            xs, ys = traj[:, ij[0]].numpy(), traj[:, ij[1]].numpy()
            ax.plot(xs, ys, color=colors[e], linewidth=1.2)
            ax.plot(xs[:1], ys[:1], "o", color=colors[e], markersize=4)
            ax.plot(xs[-1:], ys[-1:], "x", color=colors[e], markersize=6)
        note = slice_note(domain, None, ij)
        ax.set_title(f"phase portrait (o start, x end){note}", fontsize=8)
    lengths = ", ".join(str(len(t) - 1) for t in trajectories)
    fig.suptitle(
        f"{domain.name}: {len(trajectories)} episodes from D "
        f"({'with' if noise else 'without'} control noise), steps {lengths}"
    )
    fig.tight_layout()
    return finish(fig, path)


def plot_acrobot_swing(
    policy: Callable[[Tensor], Tensor],
    domain: Domain,
    path: str | os.PathLike | None = None,
    *,
    frames: int = 8,
    columns: int = 4,
    max_steps: int = 3000,
    seed: int = 0,
    noise: bool = True,
    state: Sequence[float] | Tensor | None = None,
    gif: str | os.PathLike | None = None,
    gif_every: int = 2,
) -> Figure:
    """The acrobot's arm swinging up under ``policy``: one episode from D as a strip of frames.

    Each frame draws the two links (pivot at the origin, θ = ψ = 0 hanging down), the
    tip's path so far and the goal height (the tip above it ends the episode); the link
    positions come from the pytorch-kinematics chain of the domain
    (:meth:`torchdrcpi.domains.Acrobot.kinematics`). ``gif`` also writes every step as an
    animation (a GIF, by pillow). :meth:`torchdrcpi.FitResult.plot_arm` draws it
    for a fitted run; ``torchdrcpi fit acrobot --plot-arm FILE`` from the command line.

    Parameters
    ----------
    policy : callable
        Raw states ``[N, 4]`` → action indices.
    domain : Domain
        The acrobot (``torchdrcpi.domains.make("acrobot")``, or a result's domain).
    path : path-like, optional
        Also write the strip there (and close it, see the module's note).
    frames : int
        Frames in the strip, spread evenly over the episode (its first and last state
        included).
    columns : int
        Frames per row at most.
    max_steps, seed, noise
        As for :func:`simulate_trajectories` (one episode).
    state : sequence of 4 floats or Tensor, optional
        Start from this state ``(θ, θ̇, ψ, ψ̇)`` instead of a draw from D (e.g.
        ``(math.pi / 2, 0, 0, 0)``: the arm held out horizontally).
    gif : path-like, optional
        Also write the animation there, a ``.gif`` file (needs pillow, which matplotlib
        installs).
    gif_every : int
        Draw every this many steps in the animation (1: every step; the animation always
        runs at the simulator's pace, 2: 1 / (2 dt) = 10 frames per second).

    Returns
    -------
    matplotlib.figure.Figure
        The strip.
    """
    from torchdrcpi._acrobot_figure import plot_swing

    max_steps, seed, noise = _check_trajectories(1, max_steps, seed, noise, True)[1:]
    return plot_swing(
        policy,
        domain,
        path,
        state=state,
        frames=frames,
        columns=columns,
        max_steps=max_steps,
        seed=seed,
        noise=noise,
        gif=gif,
        gif_every=gif_every,
        simulate=simulate_trajectories,
    )


def _curve_on_grid(points: list[list[float]], grid, column: int):
    """Step-curve values (``where="post"``) of ``points`` at the x values of ``grid``."""
    import numpy as np

    xs = np.array([p[0] for p in points], dtype=float)
    ys = np.array([p[column] for p in points], dtype=float)
    idx = np.searchsorted(xs, grid, side="right") - 1
    return ys[np.clip(idx, 0, len(ys) - 1)]


def plot_learning_curves(
    records: Iterable[dict[str, Any]],
    path: str | os.PathLike | None = None,
    *,
    domain: str | None = None,
    kernel: str | None = None,
    band: tuple[float, float] = (0.25, 0.75),
    show_runs: bool = True,
) -> Figure:
    """Return and success of the current policy vs cumulative rollouts, RCPI vs DRCPI.

    ``records`` are the per-run records of :func:`torchdrcpi.experiments.sweep`; each run
    is a step curve (the policy changes only when an attempt is accepted). Per algorithm the
    figure draws the median over runs and a band between two quantiles (default the
    interquartile range), on the rollout counts where any run changed; a run that has
    stopped keeps its final value. Individual runs are drawn faintly.

    Parameters
    ----------
    records : iterable of dict
        Sweep records; failed runs are skipped.
    path : path-like, optional
        Also write the figure there.
    domain, kernel : str, optional
        Keep only the runs of this domain / kernel.
    band : (float, float)
        Lower and upper quantile of the band.
    show_runs : bool
        Draw every run as a thin line as well.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import numpy as np

    plt = start(path)
    runs = [
        r
        for r in records
        if r.get("status") == "ok"
        and (domain is None or r["domain"] == domain)
        and (kernel is None or r["kernel"] == kernel)
    ]
    if not runs:
        raise ValueError("no successful runs match the requested domain/kernel")
    if not 0.0 <= band[0] <= band[1] <= 1.0:
        raise ValueError(f"band must be two quantiles 0 <= low <= high <= 1, got {band!r}")
    fig, (ax_r, ax_s) = plt.subplots(1, 2, figsize=(10, 3.8))
    colors = {"rcpi": "tab:blue", "drcpi": "tab:red"}
    by_alg: dict[str, list[list[list[float]]]] = {}
    for r in runs:
        pts = [[0, *r["initial"]], *r["curve"]]
        pts.append([max(r["rollouts"], pts[-1][0]), pts[-1][1], pts[-1][2]])
        by_alg.setdefault(r["algorithm"], []).append(pts)
    for alg, curves in by_alg.items():
        color = colors.get(alg, "gray")
        grid = np.unique(np.concatenate([[p[0] for p in c] for c in curves]))
        for ax, column in ((ax_r, 1), (ax_s, 2)):
            if show_runs:
                for c in curves:
                    xs = [p[0] for p in c]
                    ax.step(xs, [p[column] for p in c], where="post", color=color, alpha=0.15)
            values = np.stack([_curve_on_grid(c, grid, column) for c in curves])
            lo, med, hi = np.quantile(values, [band[0], 0.5, band[1]], axis=0)
            ax.fill_between(grid, lo, hi, step="post", color=color, alpha=0.25, linewidth=0)
            ax.step(
                grid,
                med,
                where="post",
                color=color,
                linewidth=2,
                label=f"{alg.upper()} median of {len(curves)} "
                f"({100 * band[0]:.0f}–{100 * band[1]:.0f}% band)",
            )
    for ax, name in ((ax_r, "discounted return of the current policy"), (ax_s, "success rate")):
        ax.set_xlabel("cumulative rollouts")
        ax.set_ylabel(name)
        ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 0))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    title = " / ".join(x for x in (domain, kernel) if x) or "all runs"
    fig.suptitle(f"learning curves: {title}")
    fig.tight_layout()
    return finish(fig, path)
