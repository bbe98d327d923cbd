"""Every figure entry point closes a figure it wrote (pyplot keeps none open, matplotlib
never warns of too many) and leaves one it only returns open, for ``plt.show()``."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import pytest
import torch

import torchdrcpi
from torchdrcpi import domains, plotting
from torchdrcpi.cli import main

FAST = {"K": 6, "U": 60, "M": 20, "L": 2, "evaluation_episodes": 5, "max_iterations": 2}


@pytest.fixture(scope="module")
def mc():
    return torchdrcpi.fit("mountain_car", seed=0, progress=False, **FAST)


def _swing(s):  # torque along the shoulder's swing
    return torch.where(s[:, 1] > 0, 2, 0)


def _records():
    """Two sweep records by hand (the fields plot_learning_curves reads)."""
    return [
        {
            "status": "ok",
            "domain": "pendulum",
            "kernel": "rbf",
            "algorithm": alg,
            "initial": [0.1, 0.0],
            "curve": [[100, 0.5, 0.4], [300, 0.9, 1.0]],
            "rollouts": 400,
        }
        for alg in ("rcpi", "drcpi")
    ]


ENTRY_POINTS = {
    "FitResult.plot": lambda r, p: r.plot(p),
    "FitResult.plot_learning_curve": lambda r, p: r.plot_learning_curve(p),
    "FitResult.plot_trajectory": lambda r, p: r.plot_trajectory(p, episodes=1, max_steps=20),
    "plot_iterations": lambda r, p: plotting.plot_iterations(r.history, r.policy, r.domain, p),
    "plot_learning_curve": lambda r, p: plotting.plot_learning_curve(
        r.history, r.domain, p, initial_evaluation=r.initial_evaluation, evaluation=r.evaluation
    ),
    "plot_trajectory": lambda r, p: plotting.plot_trajectory(
        r.policy, r.domain, p, episodes=1, max_steps=20
    ),
    "plot_policy_slices": lambda r, p: plotting.plot_policy_slices(
        _swing, domains.make("acrobot"), path=p, resolution=20
    ),
    "plot_learning_curves": lambda r, p: plotting.plot_learning_curves(_records(), p),
    "plot_acrobot_swing": lambda r, p: plotting.plot_acrobot_swing(
        _swing, domains.make("acrobot"), p, max_steps=10, frames=3
    ),
}


@pytest.mark.parametrize("name", sorted(ENTRY_POINTS))
def test_a_written_figure_is_closed_and_a_returned_one_stays_open(name, mc, tmp_path):
    draw = ENTRY_POINTS[name]
    path = tmp_path / "figure.png"
    fig = draw(mc, path)
    assert path.stat().st_size > 1000
    assert plt.get_fignums() == [], f"{name} left figures open after writing {path.name}"
    # the closed figure is still the user's: it can be written again
    again = tmp_path / "again.png"
    fig.savefig(again)
    assert again.stat().st_size > 1000
    fig = draw(mc, None)
    assert fig.number in plt.get_fignums(), f"{name} closed a figure it did not write"


@pytest.mark.slow  # 5-20 s
def test_many_saved_figures_raise_no_too_many_figures_warning(mc, tmp_path):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # matplotlib's "more than 20 figures"
        for k in range(22):
            mc.plot_learning_curve(tmp_path / f"curve{k}.png")
    assert plt.get_fignums() == []


def test_the_animation_leaves_no_figure_open(tmp_path):
    path = tmp_path / "swing.gif"
    plotting.plot_acrobot_swing(
        _swing, domains.make("acrobot"), None, max_steps=6, frames=2, gif=path
    )
    plt.close("all")
    plotting.plot_acrobot_swing(
        _swing, domains.make("acrobot"), tmp_path / "s.png", max_steps=6, frames=2, gif=path
    )
    assert plt.get_fignums() == []


def test_the_command_line_leaves_no_figure_open(tmp_path):
    path = tmp_path / "fig.png"
    argv = ["fit", "mountain_car", "--quiet", "--plot", str(path)]
    for k, v in FAST.items():
        argv += ["--set", f"{k}={v}"]
    assert main(argv) == 0
    assert path.stat().st_size > 10_000
    assert plt.get_fignums() == []
