from typing import ClassVar

import pytest
import torch

import torchdrcpi
from tests.walk import Walk
from torchdrcpi.acceptance import score
from torchdrcpi.algorithms import policy_iteration
from torchdrcpi.api import resolve_config
from torchdrcpi.config import Config
from torchdrcpi.evaluation import Evaluation
from torchdrcpi.policies import SVMPolicy
from torchdrcpi.svm import OneVsRestSVC

# Small but real settings: a few seconds per run on 2 cores.
FAST = {"K": 8, "U": 60, "M": 20, "L": 2, "evaluation_episodes": 20, "max_iterations": 3}


def test_paper_defaults_and_overrides():
    c = resolve_config("acrobot", "drcpi", "poly", {})
    assert (c.attempts, c.n_rollouts, c.horizon, c.epsilon, c.C) == (4, 50, 100, 0.2, 10.0)
    assert (c.n_uniform, c.n_directed, c.degree, c.coef0) == (800, 100, 4, 1.0)
    c = resolve_config("pendulum", "rcpi", "poly", {"K": 7, "horizon": 20})
    assert (c.n_uniform, c.n_directed, c.degree, c.n_rollouts, c.horizon) == (200, 50, 2, 7, 20)
    assert c.dominance == "relative" and c.acceptance == "robust" and c.restarts == 8
    c = resolve_config("pendulum", "rcpi", "poly", {"recipe": "paper"})
    assert (c.acceptance, c.restarts, c.degree) == ("return", 0, 2)


@pytest.mark.parametrize(
    "params, match",
    [
        ({"K": 0}, "n_rollouts"),
        ({"epsilon": -0.1}, "epsilon"),
        ({"M": 0}, "n_directed"),
        ({"C": 0.0}, "C must be a finite number > 0"),
        ({"epsilon": "big"}, r"epsilon must be a finite number in \[0, 1\]"),
        ({"dominance": "vote"}, "unknown dominance"),
        ({"wibble": 1}, "unknown parameter 'wibble'"),
        ({"K": 5, "n_rollouts": 5}, "given twice"),
        ({"attempts": 2.5}, "attempts"),
    ],
)
def test_invalid_parameters_are_rejected(params, match):
    with pytest.raises(ValueError, match=match):
        torchdrcpi.fit("pendulum", progress=False, **params)


def test_config_groups_partition_its_fields_and_are_read_only_views():
    import dataclasses

    from torchdrcpi.config import RULES

    c = Config(kernel="poly", C=3.0, n_rollouts=7, rollouts="adaptive", round_size=5)
    views = [c.loop, c.svm, c.rollout, c.labels, c.probes, c.evaluation, c.critic_settings]
    names = [f.name for view in views for f in dataclasses.fields(view)]
    assert sorted(names) == sorted(f.name for f in dataclasses.fields(Config)) == sorted(RULES)
    assert all(getattr(view, n) == getattr(c, n) for view in views for n in view.__dict__)
    assert (c.svm.kernel, c.svm.C, c.rollout.n_rollouts) == ("poly", 3.0, 7)
    assert c.labels.rule == {"rule": "relative", "epsilon": 0.2, "z": 2.0}
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.svm.C = 1.0
    assert (
        Config(noise_free_fraction=0.2, round_size=5, rollouts="adaptive").rollout.noise_free_trials
        == 1
    )
    clf = OneVsRestSVC(**c.svm.params, device=torch.device("cpu"), dtype=torch.float64)
    assert (clf.kernel, clf.C, clf.gamma, clf.degree, clf.tol) == ("poly", 3.0, 1.0, 4, 1e-3)


def test_unknown_names_are_rejected():
    with pytest.raises(ValueError, match="unknown domain"):
        torchdrcpi.fit("hopper", progress=False)  # not a domain
    with pytest.raises(ValueError, match="unknown algorithm"):
        torchdrcpi.fit("pendulum", algorithm="dqn", progress=False)
    with pytest.raises(ValueError, match="unknown kernel"):
        torchdrcpi.fit("pendulum", kernel="linear", progress=False)
    with pytest.raises(ValueError, match="seed"):
        torchdrcpi.fit("pendulum", seed=-1, progress=False)


def test_success_first_score_orders_by_success_then_steps():
    def ev(ret, succ, steps):
        return Evaluation(ret, 0.0, succ, steps, 10, 0)

    goal = [ev(-50.0, 0.5, 900), ev(-50.0, 0.6, 2000), ev(-50.0, 0.6, 700)]
    ranked = sorted(goal, key=lambda e: score(e, "success", True))
    assert [e.mean_steps for e in ranked] == [900, 2000, 700]
    assert score(ev(1.0, 0.1, 5), "return", True) > score(ev(0.5, 1.0, 5), "return", True)


def test_user_defined_domain_learns_to_walk_right():
    walk = Walk(noise_std=0.05)
    result = torchdrcpi.fit(
        walk, algorithm="rcpi", seed=0, progress=False, H=20, evaluation_steps=50, **FAST
    )
    assert isinstance(result.policy, SVMPolicy)
    assert result.evaluation.success_rate == 1.0
    states = torch.linspace(-0.9, 0.9, 19, dtype=torch.float64)[:, None]
    assert (result.policy(states) == 1).all()


def test_records_and_totals_are_consistent():
    walk = Walk(noise_std=0.05)
    seen = []
    result = torchdrcpi.fit(
        walk, seed=1, progress=seen.append, H=20, evaluation_steps=50, max_iterations=2, K=4
    )
    assert seen == result.history
    assert result.attempts == len(result.history)
    assert result.rollouts == sum(r.rollouts for r in result.history)
    for r in result.history:
        n_probes = r.probe_states.shape[0]
        assert r.rollouts == n_probes * walk.n_actions * 4
        assert r.simulation_steps <= r.rollouts * 20
    accepted = [r for r in result.history if r.accepted]
    assert len(accepted) == result.iterations
    assert result.history[0].probe_kind == "uniform"
    assert "rollouts" in result.summary()


@pytest.mark.slow
def test_pendulum_drcpi_learns_to_balance_and_is_reproducible():
    kwargs = {"seed": 0, "progress": False, "evaluation_steps": 1000, **FAST}
    a = torchdrcpi.fit("pendulum", **kwargs)
    assert a.evaluation.success_rate >= 0.9
    b = torchdrcpi.fit("pendulum", **kwargs)
    assert (a.rollouts, a.simulation_steps, a.iterations) == (
        b.rollouts,
        b.simulation_steps,
        b.iterations,
    )
    assert a.evaluation == b.evaluation
    for ra, rb in zip(a.history, b.history, strict=True):
        assert torch.equal(ra.probe_states, rb.probe_states)


@pytest.mark.slow
def test_mountain_car_drcpi_learns_to_exit_with_directed_probes():
    result = torchdrcpi.fit("mountain_car", seed=0, progress=False, **{**FAST, "K": 20})
    assert result.evaluation.success_rate >= 0.9
    kinds = {r.probe_kind for r in result.history}
    assert "directed" in kinds
    directed = [r for r in result.history if r.probe_kind == "directed"]
    assert all(r.probe_states.shape[0] == 20 for r in directed)
    assert all(r.boundary is not None and len(r.boundary) > 0 for r in directed)


def test_policy_iteration_on_config_directly():
    walk = Walk(noise_std=0.05)
    cfg = Config(
        algorithm="rcpi",
        n_rollouts=4,
        horizon=20,
        n_uniform=30,
        attempts=1,
        evaluation_episodes=5,
        evaluation_steps=40,
        max_iterations=1,
    )
    with pytest.warns(UserWarning, match="max_iterations"):
        out = policy_iteration(walk, cfg, seed=0)
    assert out.stopped_by == "max_iterations" and out.iterations == 1


def test_float32_follows_through_the_whole_run():
    walk = Walk(noise_std=0.05, dtype=torch.float32)
    result = torchdrcpi.fit(walk, progress=False, H=20, evaluation_steps=50, max_iterations=2, K=4)
    assert result.history[0].probe_states.dtype == torch.float32
    assert result.policy.classifier.intercept_.dtype == torch.float32
    states = torch.zeros(3, 1, dtype=torch.float32)
    assert result.policy.decision_function(states).dtype == torch.float32
    with pytest.raises(ValueError, match="device/dtype"):
        torchdrcpi.fit(walk, dtype=torch.float64, progress=False)


def test_drcpi_falls_back_to_uniform_probes_when_every_classifier_is_constant():
    # On the walk "right" dominates everywhere: the accepted classifiers are constant (+1 for
    # right, −1 for left), have no support vectors, hence no boundary to probe around.
    walk = Walk(noise_std=0.05)
    result = torchdrcpi.fit(
        walk, seed=0, progress=False, H=20, U=30, K=4, evaluation_steps=50, max_iterations=3
    )
    assert result.history[0].accepted and result.history[0].support_vectors == [0, 0]
    later = result.history[1:]
    assert later and all(r.probe_kind == "uniform-fallback" for r in later)
    assert all(len(r.probe_states) == 30 and r.boundary is None for r in later)


def test_directed_attempts_probe_m_states_and_totals_add_up():
    result = torchdrcpi.fit(
        "pendulum",
        seed=1,
        progress=False,
        K=6,
        U=60,
        M=20,
        L=1,
        evaluation_episodes=10,
        evaluation_steps=200,
        max_iterations=2,
        restarts=0,  # only the L attempts of each iteration
    )
    first, second = result.history
    assert (first.probe_kind, len(first.probe_states), first.rollouts) == (
        "uniform",
        60,
        60 * 3 * 6,
    )
    assert second.probe_kind == "directed"
    assert len(second.probe_states) == 20 and second.rollouts == 20 * 3 * 6
    # Directed probes lie in the state box.
    box = result.domain
    assert ((second.probe_states >= box.state_low) & (second.probe_states <= box.state_high)).all()
    assert len(second.boundary) > 0 and second.boundary.n_attempted >= len(second.boundary)
    initial = result.initial_evaluation  # noisy and noise-free episodes (robust acceptance)
    assert result.evaluation_steps == initial.steps + initial.noise_free.steps + sum(
        r.evaluation_steps for r in result.history
    )
    if second.evaluation is not None:
        e = second.evaluation
        assert second.evaluation_steps == e.steps + e.noise_free.steps
    else:  # rejected early: part of its 2 × 10 episodes of at most 200 steps
        assert second.rejected_at is not None and not second.accepted
        assert 0 < second.evaluation_steps < 2 * 10 * 200
    assert result.simulation_steps == sum(r.simulation_steps for r in result.history)


def test_library_departures_and_the_paper_recipe():
    lib = resolve_config("mountain_car", "drcpi", "rbf", {})
    assert (lib.rollouts, lib.crn, lib.recovery_attempts) == ("adaptive", True, 1)
    paper = resolve_config("mountain_car", "drcpi", "rbf", {"recipe": "paper"})
    assert (paper.rollouts, paper.crn, paper.recovery_attempts) == ("fixed", False, 0)
    acro = resolve_config("acrobot", "drcpi", "rbf", {"recipe": "paper"})
    assert (acro.dominance, acro.acceptance, acro.n_uniform) == ("relative", "return", 800)
    # RCPI and the pendulum keep the paper's rollouts
    assert resolve_config("mountain_car", "rcpi", "rbf", {}).rollouts == "fixed"
    assert resolve_config("pendulum", "drcpi", "rbf", {}).rollouts == "fixed"
    with pytest.raises(ValueError, match="recipe"):
        resolve_config("pendulum", "drcpi", "rbf", {"recipe": "mine"})


def test_a_domain_declares_its_own_settings_whatever_its_name():
    from tests.walk import Walk
    from torchdrcpi.domains import MountainCar

    class Named(Walk):
        name = "acrobot"  # a name is not a domain: no acrobot settings for it

    assert resolve_config(Named(), "drcpi", "rbf", {}).n_uniform == 200

    class Tuned(Walk):
        paper_settings: ClassVar = {"degree": 3}
        recommended_settings: ClassVar = {"all": {"n_rollouts": 7}, "rcpi": {"horizon": 11}}

    rcpi, drcpi = (resolve_config(Tuned(), a, "rbf", {}) for a in ("rcpi", "drcpi"))
    assert (rcpi.degree, rcpi.n_rollouts, rcpi.horizon) == (3, 7, 11)
    assert (drcpi.degree, drcpi.n_rollouts, drcpi.horizon) == (3, 7, 100)
    paper = resolve_config(Tuned(), "rcpi", "rbf", {"recipe": "paper"})
    assert (paper.degree, paper.n_rollouts, paper.horizon) == (3, 50, 100)
    # by name and by object, the same
    assert resolve_config("mountain_car", "drcpi", "rbf", {}) == resolve_config(
        MountainCar(), "drcpi", "rbf", {}
    )
