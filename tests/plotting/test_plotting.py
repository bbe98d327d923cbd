"""Figures render headless to non-trivial images (no snapshot comparisons)."""

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest
import torch

import torchdrcpi
from torchdrcpi import domains, experiments, plotting
from torchdrcpi.cli import main

FAST = {"K": 6, "U": 60, "M": 20, "L": 2, "evaluation_episodes": 10, "max_iterations": 2}


def _distinct_colors(path) -> int:
    img = matplotlib.image.imread(path)
    rgb = (img[..., :3] * 255).astype(np.uint8).reshape(-1, 3)
    return len(np.unique(rgb, axis=0))


@pytest.fixture(scope="module")
def mc_result():
    # seed and iteration budget chosen so that the run ends by a rejected directed iteration
    return torchdrcpi.fit("mountain_car", seed=0, progress=False, **{**FAST, "max_iterations": 6})


def test_iterations_figure(mc_result, tmp_path):
    path = tmp_path / "iters.png"
    fig = mc_result.plot(path)
    assert path.stat().st_size > 10_000
    assert _distinct_colors(path) > 20
    # One panel per accepted iteration, each with the policy image and the scatter layers,
    # plus the final policy with the directed probes of the last (rejected) attempts.
    used = [ax for ax in fig.axes if ax.images]
    last = [r for r in mc_result.history if r.iteration == mc_result.iterations + 1]
    assert last and last[0].probe_kind == "directed" and not last[0].accepted
    assert len(used) == mc_result.iterations + 1
    assert "probes at the action boundaries\n(no better policy found)" in used[-1].get_title()
    assert used[0].get_title().startswith("iteration 1:")
    assert all(len(ax.collections) >= 1 for ax in used)


def test_policy_map_shows_every_action_of_a_known_policy(tmp_path):
    mc = domains.make("mountain_car")

    def by_velocity(s):
        return torch.bucketize(s[:, 1].contiguous(), torch.tensor([-0.02, 0.02], dtype=s.dtype))

    ax = plotting.policy_map(by_velocity, mc, resolution=60)
    img = ax.images[0].get_array()
    assert sorted(np.unique(img).tolist()) == [0, 1, 2]
    # Velocity is the y axis: the bottom row is "left" (0), the top row "right" (2).
    assert (img[0] == 0).all() and (img[-1] == 2).all()
    ax.figure.savefig(tmp_path / "map.png")


def test_acrobot_slices(tmp_path):
    ac = domains.make("acrobot")
    pi = torchdrcpi.RandomGridPolicy(ac, seed=0, resolution=4)
    probes = ac.sample_uniform(50, torch.Generator().manual_seed(0))
    path = tmp_path / "slices.png"
    fig = plotting.plot_policy_slices(pi, ac, path=path, probes=probes)
    assert len([a for a in fig.axes if a.images]) == 3
    assert _distinct_colors(path) > 20
    with pytest.raises(ValueError, match="4-D"):
        plotting.plot_policy_slices(pi, domains.make("pendulum"))


def test_learning_curves_from_a_sweep(tmp_path):
    jobs = experiments.make_jobs(["pendulum"], ["rbf"], runs=1)
    tiny = {**FAST, "H": 20, "evaluation_steps": 100, "evaluation_episodes": 5}
    records = experiments.sweep(jobs, params=tiny, progress=False)
    path = tmp_path / "curves.png"
    fig = plotting.plot_learning_curves(records, path, domain="pendulum")
    labels = {t.get_text().split()[0] for t in fig.axes[0].get_legend().get_texts()}
    assert labels == {"RCPI", "DRCPI"}
    assert _distinct_colors(path) > 10
    with pytest.raises(ValueError, match="no successful runs"):
        plotting.plot_learning_curves(records, domain="acrobot")


def test_cli_fit_plot(tmp_path):
    path = tmp_path / "fig.png"
    argv = ["fit", "pendulum", "--quiet", "--plot", str(path)]
    for k, v in {**FAST, "evaluation_steps": 200}.items():
        argv += ["--set", f"{k}={v}"]
    assert main(argv) == 0
    assert path.stat().st_size > 10_000


def test_run_figures_take_the_run_parts_not_the_api_result(mc_result):
    """plotting draws from (history, policy, domain); it does not import the api."""
    import ast
    from pathlib import Path

    for module in ("plotting.py", "_plot_base.py"):
        tree = ast.parse((Path(torchdrcpi.__file__).parent / module).read_text())
        imported = [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
        imported += [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
        assert "torchdrcpi.api" not in imported and "torchdrcpi" not in imported, module
    r = mc_result
    fig = plotting.plot_iterations(r.history, r.policy, r.domain, evaluation=r.evaluation)
    assert fig._suptitle.get_text() == "mountain_car"
    fig = plotting.plot_learning_curve(
        r.history, r.domain, initial_evaluation=r.initial_evaluation, evaluation=r.evaluation
    )
    assert f"{r.iterations} iterations, {r.attempts} attempts" in fig._suptitle.get_text()


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"max_panels": 0}, "max_panels"),
        ({"max_panels": -1}, "max_panels"),
        ({"fixed": [0.0]}, "all 2 state variables"),
        ({"fixed": [0.0, float("nan")]}, r"fixed\[1\]"),
        ({"resolution": 1}, "resolution"),
        ({"columns": 0}, "columns"),
    ],
)
def test_iterations_figure_refuses_bad_arguments_before_drawing(mc_result, kw, match):
    """max_panels=0 drew "no attempt improved" and -1 dropped the last iteration, silently."""
    calls = []

    def policy(s):
        calls.append(len(s))
        return mc_result.policy(s)

    with pytest.raises(ValueError, match=match):
        plotting.plot_iterations(mc_result.history, policy, mc_result.domain, **kw)
    assert calls == []


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"slices": []}, "at least one"),
        ({"slices": [(0.0, 0.0, 1.0)]}, r"slices\[0\] must be a \(value, value\) pair"),
        ({"slices": [(0.0, float("inf"))]}, r"slices\[0\]\[1\]"),
        ({"resolution": 0}, "resolution"),
    ],
)
def test_policy_slices_refuse_bad_arguments(kw, match):
    ac = domains.make("acrobot")
    pi = torchdrcpi.RandomGridPolicy(ac, seed=0, resolution=4)
    with pytest.raises(ValueError, match=match):
        plotting.plot_policy_slices(pi, ac, **kw)


def test_policy_map_refuses_bad_dims():
    mc = domains.make("mountain_car")
    with pytest.raises(ValueError, match="different"):
        plotting.policy_map(lambda s: s[:, 0].long() * 0, mc, dims=(1, 1))
    with pytest.raises(ValueError, match="dims"):
        plotting.policy_map(lambda s: s[:, 0].long() * 0, mc, dims=(0, 2))


def test_plot_arguments_as_tensors_and_negative_dims_are_accepted():
    """The checks take what indexing took before them: 0-d tensors, negative dims."""
    ac = domains.make("acrobot")
    pi = torchdrcpi.RandomGridPolicy(ac, seed=0, resolution=4)
    fig = plotting.plot_policy_slices(pi, ac, torch.tensor([[0.0, 0.0], [1.0, 0.0]]))
    assert [a.get_title() for a in fig.axes if a.images][1].startswith("psi = 1.00")
    ax = plotting.policy_map(pi, ac, fixed=[torch.tensor(0.0)] * 4, dims=(-2, -1))
    assert ax.get_xlabel() == ac.state_names[2] and ax.get_ylabel() == ac.state_names[3]
    ax = plotting.policy_map(pi, ac, dims=torch.tensor([2, 3]), resolution=torch.tensor(5))
    assert ax.images[0].get_array().shape == (5, 5)


def test_trajectory_plot_refuses_bad_dims_before_simulating():
    calls = []

    def policy(s):
        calls.append(len(s))
        return torch.zeros(len(s), dtype=torch.long)

    with pytest.raises(ValueError, match="different"):
        plotting.plot_trajectory(policy, domains.make("mountain_car"), dims=(0, 0))
    assert calls == []
