"""The pictures a user asks for: a fit's learning curve, trajectories, titled panels, sweep
medians and bands."""

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest
import torch

import torchdrcpi
from tests.walk import Walk
from torchdrcpi import _plot_base, domains, plotting

FAST = {"K": 6, "U": 60, "M": 20, "L": 2, "evaluation_episodes": 10, "max_iterations": 3}


@pytest.fixture(scope="module")
def pendulum():
    return torchdrcpi.fit("pendulum", seed=0, progress=False, **FAST, evaluation_steps=200)


def test_learning_curve_of_one_fit(pendulum, tmp_path):
    path = tmp_path / "lc.png"
    fig = pendulum.plot_learning_curve(path)
    assert path.stat().st_size > 10_000
    _ax_r, ax_s, _ax_c = fig.axes
    accepted = [r for r in pendulum.history if r.accepted]
    xs, ys = ax_s.lines[0].get_data()
    assert list(xs) == [0, *[r.iteration for r in accepted]]
    expected = [
        pendulum.initial_evaluation.success_rate,
        *[r.evaluation.success_rate for r in accepted],
    ]
    np.testing.assert_allclose(ys, 100 * np.array(expected))
    # the final evaluation is its own marker
    assert ax_s.lines[1].get_data()[1][0] == pytest.approx(100 * pendulum.evaluation.success_rate)


def test_panel_titles_give_return_and_success(pendulum):
    fig = pendulum.plot()
    titles = [ax.get_title() for ax in fig.axes if ax.images]
    accepted = [r for r in pendulum.history if r.accepted]
    # one panel per accepted iteration, in order, then the final policy's
    assert len(accepted) > 0 and len(titles) == len(accepted) + 1
    for i, (title, r) in enumerate(zip(titles[:-1], accepted, strict=True)):
        assert title.startswith(f"iteration {i + 1}:")
        assert f"success {100 * r.evaluation.success_rate:.0f}%" in title
        assert "return" in title and "\nat " not in title
    final = pendulum.evaluation.success_rate
    assert titles[-1].startswith("final policy") and f"success {100 * final:.0f}%" in titles[-1]


def test_acrobot_panels_say_which_slice():
    ac = domains.make("acrobot")
    note = _plot_base.slice_note(ac, None)
    assert note == "\nat psi = 0.00, psi_dot = 0.00"
    # the cart-pole's maps are over the pole (theta, theta_dot), at the cart's centre
    assert _plot_base.slice_note(domains.make("cartpole"), None) == "\nat x = 0.00, x_dot = 0.00"
    pi = torchdrcpi.RandomGridPolicy(ac, seed=0, resolution=3)
    fig = plotting.plot_trajectory(pi, ac, episodes=2, max_steps=30)
    assert "\nat psi = 0.00, psi_dot = 0.00" in fig.axes[-1].get_title()
    fig = plotting.plot_policy_slices(pi, ac, ((1.0, 2.0),))
    assert fig.axes[0].get_title() == "psi = 1.00, psi_dot = 2.00"


def test_trajectory_follows_the_domain(tmp_path):
    mc = domains.make("mountain_car", noise_std=0.0)
    push = lambda s: torch.where(s[:, 1] >= 0, 2, 0)  # noqa: E731
    trajs = plotting.simulate_trajectories(push, mc, episodes=2, max_steps=400, noise=False)
    for t in trajs:
        # noise-free energy pumping reaches the goal; the last state is the terminal one
        assert t[-1, 0] >= 0.5 and (t[:-1, 0] < 0.5).all()
        s = t[0:1].clone()
        for k in range(1, 4):
            s, _, _ = mc.step(s, push(s))
            torch.testing.assert_close(s[0], t[k])
    path = tmp_path / "traj.png"
    fig = plotting.plot_trajectory(push, mc, path, episodes=2, max_steps=400, noise=False)
    assert path.stat().st_size > 10_000
    assert len(fig.axes[0].lines) == 2  # one line per episode
    # a 1-D domain: time series only
    walk = Walk()
    fig = plotting.plot_trajectory(lambda s: torch.ones(len(s), dtype=torch.long), walk)
    assert len(fig.axes) == 1


def test_sweep_curves_median_and_band():
    def record(alg, seed, curve, total):
        return {
            "status": "ok",
            "domain": "d",
            "kernel": "rbf",
            "algorithm": alg,
            "seed": seed,
            "initial": [0.0, 0.0],
            "curve": curve,
            "rollouts": total,
        }

    records = [
        record("drcpi", 0, [[10, 1.0, 0.2]], 30),
        record("drcpi", 1, [[20, 2.0, 0.4]], 30),
        record("drcpi", 2, [[30, 3.0, 0.6]], 30),
    ]
    fig = plotting.plot_learning_curves(records, band=(0.0, 1.0), show_runs=False)
    ax_r = fig.axes[0]
    median = ax_r.lines[0]
    xs, ys = median.get_data()
    # on the grid 0, 10, 20, 30 the three step curves are (0,0,0),(1,0,0),(1,2,0),(1,2,3)
    np.testing.assert_allclose(xs, [0, 10, 20, 30])
    np.testing.assert_allclose(ys, [0, 0, 1, 2])
    band = ax_r.collections[0].get_paths()[0].vertices
    assert band[:, 1].max() == pytest.approx(3.0) and band[:, 1].min() == pytest.approx(0.0)
    assert "median of 3" in ax_r.get_legend().get_texts()[0].get_text()
    with pytest.raises(ValueError, match="band"):
        plotting.plot_learning_curves(records, band=(0.8, 0.2))
