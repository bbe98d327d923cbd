"""The acrobot's arm figure draws the links where forward kinematics puts them: elbow
``l1 (sin θ, -cos θ)``, tip ``elbow + l2 (sin(θ+ψ), -cos(θ+ψ))`` (pivot at the origin,
θ = ψ = 0 hanging down), computed here by hand, for lengths other than the defaults."""

import math
import re

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import pytest
import torch

from torchdrcpi import domains, plotting
from torchdrcpi.cli import main

L1, L2 = 1.3, 0.7


@pytest.fixture(scope="module")
def arm():
    return domains.make("acrobot", l1=L1, l2=L2, lc1=0.65, lc2=0.35)


def _hold(s):  # no torque
    return torch.ones(s.shape[0], dtype=torch.long)


def _by_hand(theta, psi):
    elbow = (L1 * math.sin(theta), -L1 * math.cos(theta))
    tip = (elbow[0] + L2 * math.sin(theta + psi), elbow[1] - L2 * math.cos(theta + psi))
    return elbow, tip


def _drawn(ax):
    """(pivot, elbow, tip) as the frame's two link lines draw them."""
    link1 = next(line for line in ax.lines if line.get_gid() == "link1")
    link2 = next(line for line in ax.lines if line.get_gid() == "link2")
    (x0, x1), (y0, y1) = link1.get_data()
    (x1b, x2), (y1b, y2) = link2.get_data()
    assert (x1b, y1b) == (x1, y1), "link 2 starts where link 1 ends"
    return (x0, y0), (x1, y1), (x2, y2)


@pytest.mark.parametrize(
    "theta, psi",
    [(0.0, 0.0), (math.pi / 2, 0.0), (math.pi, 0.0), (0.0, math.pi / 2), (-2.0, 1.0), (2.5, -2.9)],
)
def test_links_of_a_held_state_are_at_the_hand_computed_positions(arm, theta, psi):
    fig = plotting.plot_acrobot_swing(
        _hold, arm, max_steps=0, frames=1, state=(theta, 0.0, psi, 0.0)
    )
    (ax,) = [a for a in fig.axes if a.lines]
    pivot, elbow, tip = _drawn(ax)
    want_elbow, want_tip = _by_hand(theta, psi)
    assert pivot == pytest.approx((0.0, 0.0), abs=1e-12)
    assert elbow == pytest.approx(want_elbow, abs=1e-6)  # pk parses the URDF in float32
    assert tip == pytest.approx(want_tip, abs=1e-6)
    plt.close(fig)


def test_frames_follow_the_episode_and_its_kinematics(arm):
    fig = plotting.plot_acrobot_swing(_hold, arm, max_steps=60, frames=5, seed=3)
    (trajectory,) = plotting.simulate_trajectories(_hold, arm, episodes=1, max_steps=60, seed=3)
    frames = [a for a in fig.axes if a.lines]
    steps = [int(re.match(r"step (\d+)", a.get_title()).group(1)) for a in frames]
    assert steps == [0, 15, 30, 45, 60]
    for ax, t in zip(frames, steps, strict=True):
        theta, _, psi, _ = trajectory[t].tolist()
        _, elbow, tip = _drawn(ax)
        want_elbow, want_tip = _by_hand(theta, psi)
        assert elbow == pytest.approx(want_elbow, abs=1e-6)
        assert tip == pytest.approx(want_tip, abs=1e-6)
    # the arm moved: the frames are not one state drawn five times
    assert len({round(_drawn(a)[2][0], 6) for a in frames}) > 1
    plt.close(fig)


def test_the_goal_is_named_when_the_tip_is_above_it(arm):
    fig = plotting.plot_acrobot_swing(
        _hold, arm, max_steps=0, frames=1, state=(math.pi, 0.0, 0.0, 0.0)
    )
    assert "(goal)" in fig.axes[0].get_title()
    assert "tip above the goal height at step 0" in fig._suptitle.get_text()
    plt.close(fig)


def test_the_animation_has_one_frame_per_drawn_step(arm, tmp_path):
    from PIL import Image

    path = tmp_path / "swing.gif"
    plotting.plot_acrobot_swing(_hold, arm, None, max_steps=20, gif=path, gif_every=4)
    plt.close("all")
    with Image.open(path) as gif:
        assert gif.format == "GIF"
        assert gif.n_frames == len(range(0, 20, 4)) + 1  # and the last state


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"domain": "mountain_car"}, "not the acrobot"),
        ({"gif": "swing.png"}, "must end in .gif"),
        ({"frames": 0}, "frames"),
        ({"gif_every": 0}, "gif_every"),
        ({"state": (0.0, 0.0, 0.0)}, "4 variables"),
        ({"state": (0.0, float("nan"), 0.0, 0.0)}, r"state\[1\]"),
        ({"max_steps": -1}, "max_steps"),
    ],
)
def test_bad_arguments_are_refused_before_any_simulation(kwargs, match, tmp_path, monkeypatch):
    def no_simulation(*args, **kw):
        raise AssertionError("simulated before checking its arguments")

    monkeypatch.setattr(plotting, "simulate_trajectories", no_simulation)
    domain = domains.make(kwargs.pop("domain", "acrobot"))
    if "gif" in kwargs:
        kwargs["gif"] = tmp_path / kwargs["gif"]
    with pytest.raises(ValueError, match=match):
        plotting.plot_acrobot_swing(_hold, domain, **kwargs)


def test_the_command_line_refuses_the_arm_of_another_domain_before_the_fit(capsys, tmp_path):
    assert main(["fit", "mountain_car", "--plot-arm", str(tmp_path / "arm.png")]) == 2
    assert "not the acrobot" in capsys.readouterr().err
    assert main(["fit", "acrobot", "--plot-arm", str(tmp_path / "arm.txt")]) == 2
    assert "--plot-arm" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


@pytest.mark.slow  # 5-20 s
def test_the_command_line_draws_the_arm_after_an_acrobot_fit(capsys, tmp_path):
    path = tmp_path / "arm.png"
    argv = ["fit", "Acrobot-v1", "--quiet", "--plot-arm", str(path)]
    for k, v in {"K": 4, "U": 40, "M": 10, "L": 1, "max_iterations": 1}.items():
        argv += ["--set", f"{k}={v}"]
    argv += ["--set", "evaluation_episodes=2", "--set", "evaluation_steps=100"]
    assert main(argv) == 0
    assert f"figure of the arm written to {path}" in capsys.readouterr().out
    assert path.stat().st_size > 10_000
    assert plt.get_fignums() == []
