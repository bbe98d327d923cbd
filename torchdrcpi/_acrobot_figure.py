"""The acrobot's arm swinging up: a strip of frames, and optionally a GIF of every step.

The link positions come from the pytorch-kinematics chain the acrobot domain builds from
its URDF (:meth:`torchdrcpi.domains.Acrobot.kinematics`), for the states of one episode
of the policy (:func:`torchdrcpi.plotting.simulate_trajectories`).
:func:`torchdrcpi.plotting.plot_acrobot_swing` is the public entry point.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import torch
from torch import Tensor

import torchdrcpi._validate as v
from torchdrcpi._io import atomic_write, check_output_path
from torchdrcpi._plot_base import finish, start
from torchdrcpi.domains import Domain
from torchdrcpi.domains.acrobot import Acrobot

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

LINK_COLORS = ("tab:blue", "tab:orange")
#: Steps of the tip's path drawn behind the arm (2 s at dt = 0.05).
TRAIL = 40


def check_acrobot(domain: Domain) -> Acrobot:
    """``domain`` as the acrobot (the one domain with an arm to draw), or a ValueError."""
    if not isinstance(domain, Acrobot):
        raise ValueError(
            f"the arm figure draws the acrobot's two links; {domain.name!r} is not the "
            "acrobot (torchdrcpi.domains.make('acrobot') or the gymnasium id 'Acrobot-v1')"
        )
    return domain


def check_gif_path(path: str | os.PathLike, what: str = "gif") -> str:
    """Raise unless an animation can be written to ``path`` (``.gif``, pillow installed)."""
    path = check_output_path(path, what)
    if os.path.splitext(path)[1].lower() != ".gif":
        raise ValueError(f"{what} {path!r} must end in .gif: the animation is written as a GIF")
    try:
        import PIL  # noqa: F401  (matplotlib depends on pillow; checked all the same)
    except ImportError:
        raise ImportError("the animation needs pillow: python -m pip install pillow") from None
    return path


def start_state(domain: Domain, state: Sequence[float] | Tensor) -> Tensor:
    """``[1, 4]``: the one start state, four finite numbers, in the domain's dtype/device."""
    values = state.tolist() if isinstance(state, Tensor) else list(state)
    if len(values) != 4:
        raise ValueError(
            f"state must give the acrobot's 4 variables (θ, θ̇, ψ, ψ̇), got {len(values)}"
        )
    values = [v.real(x, f"state[{k}]") for k, x in enumerate(values)]
    return torch.tensor([values], dtype=domain.dtype, device=domain.device)


def frame_steps(last: int, frames: int) -> list[int]:
    """``frames`` steps spread evenly over ``0 … last``, both ends included, no repeats."""
    if last == 0 or frames == 1:
        return [last]
    return sorted({round(k * last / (frames - 1)) for k in range(frames)})


def arm_points(domain: Acrobot, states: Tensor) -> Tensor:
    """``[N, 3, 2]``: pivot, elbow and tip of the arm for each state, from the kinematics."""
    s = states.to(device=domain.device, dtype=domain.dtype)
    elbow, tip = domain.kinematics(s)
    pivot = torch.zeros_like(elbow)
    return torch.stack((pivot, elbow, tip), dim=1).detach().cpu().double()


def draw_arm(ax: Axes, domain: Acrobot, points: Tensor, trail: Tensor) -> list:
    """One frame: the goal height, the tip's path so far, the two links and the joints.

    Returns
    -------
    list of Line2D
        The tip's path, link 1, link 2 and the joints: what a next frame moves.
    """
    p = domain.params
    reach = 1.1 * (p.l1 + p.l2)
    ax.axhline(p.l1, color="tab:green", linestyle="--", linewidth=1.2, label="goal height")
    (path,) = ax.plot(
        trail[:, 0], trail[:, 1], color="0.6", linewidth=0.8, label=f"tip's last {TRAIL} steps"
    )
    links = [
        ax.plot(
            points[k : k + 2, 0],
            points[k : k + 2, 1],
            color=LINK_COLORS[k],
            linewidth=4,
            solid_capstyle="round",
            label=f"link {k + 1}",
            gid=f"link{k + 1}",
        )[0]
        for k in range(2)
    ]
    (joints,) = ax.plot(points[:, 0], points[:, 1], "o", color="k", markersize=4, gid="joints")
    ax.set_xlim(-reach, reach)
    ax.set_ylim(-reach, reach)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    return [path, *links, joints]


def _reached(domain: Acrobot, trajectory: Tensor) -> bool:
    """Whether the episode's last state is the goal (the tip above the goal height)."""
    return bool(domain.is_goal(trajectory[-1:].to(domain.device, domain.dtype))[0])


def plot_swing(
    policy: Callable[[Tensor], Tensor],
    domain: Domain,
    path: str | os.PathLike | None,
    *,
    state: Sequence[float] | Tensor | None,
    frames: int,
    columns: int,
    max_steps: int,
    seed: int,
    noise: bool,
    gif: str | os.PathLike | None,
    gif_every: int,
    simulate: Callable[..., list[Tensor]],
) -> Figure:
    """The body of :func:`torchdrcpi.plotting.plot_acrobot_swing` (arguments as there;
    ``simulate`` is :func:`torchdrcpi.plotting.simulate_trajectories`, passed in so that
    this module does not import the one that imports it)."""
    domain = check_acrobot(domain)
    frames = v.positive_int(frames, "frames")
    columns = v.positive_int(columns, "columns")
    gif_every = v.positive_int(gif_every, "gif_every")
    gif = None if gif is None else check_gif_path(gif)
    states = None if state is None else start_state(domain, state)
    plt = start(path)
    (trajectory,) = simulate(
        policy, domain, episodes=1, max_steps=max_steps, seed=seed, noise=noise, states=states
    )
    points = arm_points(domain, trajectory)
    last = len(trajectory) - 1
    reached = _reached(domain, trajectory)
    dt = domain.params.dt
    steps = frame_steps(last, frames)
    cols = min(columns, len(steps))
    rows = math.ceil(len(steps) / cols)
    # square frames laid out in inches: frame, gap and title heights, the suptitle above and
    # the legend below (tight_layout misplaces axes of a fixed aspect)
    size, gap, title, top, bottom, margin = 2.2, 0.15, 0.3, 0.55, 0.45, 0.1
    width = cols * size + (cols - 1) * gap + 2 * margin
    height = rows * (size + title) + top + bottom - title
    fig, axes = plt.subplots(rows, cols, figsize=(width, height), squeeze=False)
    fig.subplots_adjust(
        left=margin / width,
        right=1 - margin / width,
        bottom=bottom / height,
        top=1 - top / height,
        wspace=gap / size,
        hspace=title / size,
    )
    for ax in axes.flat[len(steps) :]:
        ax.axis("off")
    for ax, t in zip(axes.flat, steps, strict=False):
        draw_arm(ax, domain, points[t], points[max(0, t - TRAIL) : t + 1, 2])
        end = " (goal)" if t == last and reached else ""
        ax.set_title(f"step {t} ({t * dt:.1f} s){end}", fontsize=8)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(handles), fontsize=8, frameon=False)
    outcome = (
        f"tip above the goal height at step {last} ({last * dt:.1f} s)"
        if reached
        else f"goal not reached in {last} steps"
    )
    noise_words = "with" if noise else "without"
    fig.suptitle(f"acrobot swing-up ({noise_words} control noise): {outcome}", fontsize=10)
    if gif is not None:
        _write_gif(domain, points, gif, gif_every, reached, dt)
    return finish(fig, path)


def _write_gif(
    domain: Acrobot, points: Tensor, path: str, every: int, reached: bool, dt: float
) -> None:
    """Every ``every``-th state as one GIF frame at the simulator's pace, the last one held
    for a second; written atomically.

    Each frame is drawn once on the Agg canvas and handed to pillow (matplotlib's
    ``PillowWriter`` draws every frame three times, slow for an episode of 1000 steps).
    """
    from PIL import Image

    plt = start(None)
    fig, ax = plt.subplots(figsize=(3.0, 3.2), dpi=72)
    last = len(points) - 1
    steps = [*range(0, last, every), last]
    path_line, link1, link2, joints = draw_arm(ax, domain, points[0], points[:1, 2])
    fig.tight_layout()
    images = []
    try:
        for t in steps:  # the artists moved, not redrawn
            trail = points[max(0, t - TRAIL) : t + 1, 2]
            path_line.set_data(trail[:, 0], trail[:, 1])
            link1.set_data(points[t, :2, 0], points[t, :2, 1])
            link2.set_data(points[t, 1:, 0], points[t, 1:, 1])
            joints.set_data(points[t, :, 0], points[t, :, 1])
            end = " (goal)" if t == last and reached else ""
            ax.set_title(f"step {t} ({t * dt:.1f} s){end}", fontsize=9)
            fig.canvas.draw()
            rgba = fig.canvas.buffer_rgba()  # type: ignore[attr-defined]
            size = fig.canvas.get_width_height()
            images.append(Image.frombuffer("RGBA", size, rgba, "raw", "RGBA", 0, 1).convert("RGB"))
    finally:
        plt.close(fig)
    frame_ms = round(1000 * dt * every)
    durations = [frame_ms] * (len(images) - 1) + [1000]

    def write(f) -> None:
        images[0].save(
            f, format="GIF", save_all=True, append_images=images[1:], duration=durations, loop=0
        )

    atomic_write(path, write, "gif")
