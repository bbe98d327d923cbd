"""Default fits never crash, and the batched iteration equals the sequential one.

The batched iteration (several attempts in one evaluation loop, with early stopping) must
give exactly what the one-by-one definition gives, whatever the attempt counts, the
recovery attempts, attempts without training data (no candidate) and stopped blocks.
"""

import dataclasses
import random

import pytest
import torch

import torchdrcpi
from tests.learning.batched_runs import Sometimes as _Sometimes
from tests.learning.batched_runs import random_config as _random_config
from tests.learning.batched_runs import same_runs as _same_runs
from tests.learning.fit_checks import assert_sound_fit
from tests.walk import Walk
from torchdrcpi.evaluation import Stopped, _evaluate_blocks, evaluate
from torchdrcpi.policies import RandomGridPolicy


@pytest.mark.parametrize("seed", [9, 10, 14])
def test_default_mountain_car_fit_on_seeds_that_crashed(seed):
    # seeds 9 and 14: a batched group of directed attempts without any training data left
    # nothing to evaluate; seed 10: every block of a batch ended or was stopped at once
    # the library's defaults of the time (before robust acceptance and restarts)
    then = {"acceptance": "return", "restarts": 0, "noise_free_fraction": 0.0}
    result = torchdrcpi.fit("mountain_car", seed=seed, progress=False, **then)
    assert result.attempts == len(result.history) >= 1
    assert 0.0 <= result.evaluation.success_rate <= 1.0
    assert_sound_fit(result, seed)


@pytest.mark.parametrize("case", range(40))
def test_batched_iteration_equals_sequential_on_random_small_configurations(case):
    rng = random.Random(1000 + case)
    kw = _random_config(rng)
    walk = Walk(step=rng.choice([0.25, 0.5]), noise_std=rng.choice([0.0, 0.1]))
    walk.reward_range = (0.0, 1.0)  # enables early stopping with return acceptance
    seed = rng.randint(0, 10_000)
    runs = [
        torchdrcpi.fit(walk, seed=seed, batch_attempts=m, progress=False, **kw)
        for m in (False, True, "auto")
    ]
    _same_runs(runs[1], runs[0])
    _same_runs(runs[2], runs[0])


@pytest.mark.parametrize("case", range(8))
def test_batched_iteration_equals_sequential_on_mountain_car(case):
    rng = random.Random(2000 + case)
    kw = _random_config(rng)
    kw.update(H=rng.choice([20, 60]), evaluation_steps=rng.choice([200, 400]))
    kw.update(U=rng.choice([2, 20, 40]), M=rng.choice([2, 10]))
    seed = rng.randint(0, 10_000)
    a, b = (
        torchdrcpi.fit("mountain_car", seed=seed, batch_attempts=m, progress=False, **kw)
        for m in (True, False)
    )
    _same_runs(a, b)


@pytest.mark.parametrize("case", range(30))
def test_stopped_blocks_leave_the_others_exactly_as_alone(case):
    """Any stop rule (some blocks, all blocks, at any step) leaves the evaluation of every
    block that was not stopped equal to its evaluation alone on the same episodes."""
    rng = random.Random(3000 + case)
    walk = Walk(step=0.25, noise_std=rng.choice([0.0, 0.2]))
    walk.reward_range = (0.0, 1.0)
    P = rng.randint(1, 6)
    members = [_Sometimes(rng.random(), rng.randint(0, 99)) for _ in range(P)]
    E, T = rng.choice([1, 4, 9]), rng.choice([3, 15, 40])
    when = rng.randint(0, T)
    victims = sorted(rng.sample(range(P), rng.randint(0, P)))

    def rule(bounds):
        assert len(bounds) == P
        return victims if rule.t == when else []

    def counting_rule(bounds):
        out = rule(bounds)
        rule.t += 1
        return out

    rule.t = 0
    seed = rng.randint(0, 10_000)
    shared = torch.Generator().manual_seed(seed)
    out, transitions = _evaluate_blocks(walk, members, E, T, [shared] * P, counting_rule)
    assert len(out) == P
    for j, policy in enumerate(members):
        alone = evaluate(walk, policy, E, T, torch.Generator().manual_seed(seed))
        if isinstance(out[j], Stopped):  # a set of one can be stopped too
            assert j in victims and out[j].step == when + 1 < T
            assert 0 < out[j].steps <= E * (when + 1)
        else:
            assert out[j] == alone
    assert 0 <= transitions <= P * E * T


def test_a_set_whose_blocks_all_end_or_stop_in_the_same_step():
    walk = Walk(step=1.0)  # from x = 0, "right" reaches the goal in one step
    walk.reward_range = (0.0, 1.0)
    left, right = (RandomGridPolicy(walk, 0, 1) for _ in range(2))
    left.table = torch.zeros_like(left.table)
    right.table = torch.ones_like(right.table)
    gen = torch.Generator().manual_seed(0)
    # block 0 ends at step 0 (all reach the goal); block 1 is stopped at the same step
    out, _ = _evaluate_blocks(walk, [right, left], 3, 10, [gen, gen], lambda b: [1])
    assert out[0].success_rate == 1.0 and out[1] == Stopped(step=1, steps=3)


# The default sweeps: every seed is a whole default fit (tens of seconds each on a 2-core
# machine); the seeds that once crashed (9, 10, 14) run in the fast suite above, so the slow
# sweep covers the first two seeds of each domain, each seed a test of its own (the
# 30-seed results are benchmarks.robustness's, on the results page).
@pytest.mark.slow
@pytest.mark.parametrize("seed", range(2))
@pytest.mark.parametrize("domain", ["mountain_car", "pendulum"])
def test_default_fit_never_crashes_on_seeds_0_and_1(domain, seed):
    result = torchdrcpi.fit(domain, seed=seed, progress=False)
    assert_sound_fit(result, seed)


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(4))
def test_acrobot_default_code_paths_never_crash_on_seeds_0_to_3(seed):
    # the acrobot's default method (statistical dominance, success acceptance, adaptive
    # rollouts with common random numbers, a recovery attempt) at the smallest sizes
    small = {"K": 6, "H": 20, "U": 40, "M": 10, "evaluation_episodes": 10}
    small |= {"evaluation_steps": 200, "max_iterations": 3}
    result = torchdrcpi.fit("acrobot", seed=seed, progress=False, **small)
    assert_sound_fit(result, seed)


SMALL = {"K": 4, "U": 30, "M": 10, "H": 30, "evaluation_episodes": 12, "evaluation_steps": 300}


def test_noise_free_success_is_the_same_policy_from_the_same_states_without_noise():
    from torchdrcpi._streams import Streams as _Streams
    from torchdrcpi.episodes import simulate

    with pytest.warns(torchdrcpi.PoorPolicyWarning):
        r = torchdrcpi.fit("mountain_car", seed=3, progress=False, **SMALL)
    assert r.domain.noise_std > 0
    quiet = r.domain.without_noise()
    assert quiet.noise_std == 0.0 and r.domain.noise_std > 0  # a copy, the original kept
    gen = _Streams(3, r.domain.device).generator("final")
    assert r.evaluation_noise_free == evaluate(quiet, r.policy, 12, 300, gen)
    # the same initial states as the noisy final evaluation
    gen_a = _Streams(3, r.domain.device).generator("final")
    gen_b = _Streams(3, r.domain.device).generator("final")
    starts_noisy = r.domain.sample_initial(12, gen_a)
    starts_quiet = quiet.sample_initial(12, gen_b)
    assert torch.equal(starts_noisy, starts_quiet)
    # by hand: a noise-free episode from those states
    ep = simulate(quiet, r.policy, starts_quiet, max_steps=300)
    goal = ep.terminated & (ep.lengths < 300)
    assert r.evaluation_noise_free.success_rate == pytest.approx(goal.double().mean().item())
    assert r.evaluation_noise_free.mean_steps == pytest.approx(ep.lengths.double().mean().item())
    assert "noise-free: success" in r.summary() and "with noise: success" in r.summary()


def test_a_noise_free_domain_reports_one_evaluation():
    r = torchdrcpi.fit(
        "mountain_car", seed=0, progress=False, domain_params={"noise_std": 0.0}, **SMALL
    )
    assert r.evaluation_noise_free == r.evaluation
    assert "noise-free" not in r.summary()


def test_fit_warns_when_success_without_noise_is_poor(monkeypatch):
    from torchdrcpi import api

    r = torchdrcpi.fit("pendulum", seed=0, progress=False, **SMALL)
    good = r.evaluation
    bad = dataclasses.replace(good, success_rate=0.2)
    r.evaluation, r.evaluation_noise_free = good, bad
    assert "20% without noise" in api.poor_success(r)
    r.evaluation, r.evaluation_noise_free = bad, good
    assert "20% of 12 episodes with noise" in api.poor_success(r)
    r.evaluation = r.evaluation_noise_free = good
    assert good.success_rate >= 0.5 and api.poor_success(r) is None
    with pytest.warns(api.PoorPolicyWarning, match="without noise"):
        r.evaluation_noise_free = bad
        api._warn_if_poor(r)


def test_restarts_run_only_after_a_failed_iteration_of_a_poor_policy_within_budget():
    kw = dict(SMALL, L=2, max_iterations=4, progress=False, acceptance="robust")
    runs = {b: torchdrcpi.fit("mountain_car", seed=3, restarts=b, **kw) for b in (0, 3)}
    none, some = runs[0], runs[3]
    assert all(h.probe_kind != "uniform-restart" for h in none.history)
    restarts = [h for h in some.history if h.probe_kind == "uniform-restart"]
    assert 1 <= len(restarts) <= 3
    for h in restarts:
        assert h.attempt > 2 and len(h.probe_states) == 30
        before = [g for g in some.history if g.iteration == h.iteration and g.attempt < h.attempt]
        # every attempt before it in its iteration failed
        assert [g.attempt for g in before] == list(range(1, h.attempt))
        assert not any(g.accepted for g in before)
    # the runs agree up to the first restart
    first = some.history.index(restarts[0])
    assert [(g.iteration, g.attempt, g.evaluation) for g in some.history[:first]] == [
        (g.iteration, g.attempt, g.evaluation) for g in none.history[:first]
    ]
    # a policy already at the bar never restarts
    never = torchdrcpi.fit("mountain_car", seed=3, restarts=3, restart_below=0.0, **kw)
    assert all(h.probe_kind != "uniform-restart" for h in never.history)
    # ... unless it keeps improving: then the failed iterations spend the budget all the same
    keeps = torchdrcpi.fit(
        "mountain_car", seed=3, restarts=3, restart_below=0.0, keep_improving=True, **kw
    )
    assert any(h.probe_kind == "uniform-restart" for h in keeps.history)
    assert sum(h.probe_kind == "uniform-restart" for h in keeps.history) <= 3
    with pytest.raises(ValueError, match="restarts"):
        torchdrcpi.fit("mountain_car", restarts=-1, **kw)
    with pytest.raises(ValueError, match="restart_below"):
        torchdrcpi.fit("mountain_car", restart_below=1.5, **kw)
    with pytest.raises(ValueError, match="keep_improving"):
        torchdrcpi.fit("mountain_car", keep_improving=1, **kw)
    with pytest.raises(ValueError, match="success_steps"):
        torchdrcpi.fit("mountain_car", success_steps=301, **kw)  # over evaluation_steps


@pytest.mark.parametrize("case", range(12))
def test_batched_iteration_equals_sequential_with_a_success_horizon(case):
    """success_steps changes the success bounds of early stopping: batched ≡ one by one."""
    rng = random.Random(4000 + case)
    kw = _random_config(rng)
    kw["acceptance"] = rng.choice(["success", "robust"])
    kw["success_steps"] = rng.randint(1, kw["evaluation_steps"])
    kw.update(keep_improving=rng.choice([False, True]), restarts=rng.randint(0, 3))
    walk = Walk(step=rng.choice([0.25, 0.5]), noise_std=rng.choice([0.0, 0.1]))
    walk.reward_range = (0.0, 1.0)
    seed = rng.randint(0, 10_000)
    runs = [
        torchdrcpi.fit(walk, seed=seed, batch_attempts=m, progress=False, **kw)
        for m in (False, True)
    ]
    _same_runs(runs[1], runs[0])
    # the final policy's success is the goal within success_steps, by hand
    quiet = walk.without_noise() if walk.noise_std else walk
    from torchdrcpi._streams import Streams as _Streams
    from torchdrcpi.episodes import simulate

    gen = _Streams(seed, walk.device).generator("final")
    starts = quiet.sample_initial(kw["evaluation_episodes"], gen)
    if walk.noise_std == 0:
        ep = simulate(quiet, runs[0].policy, starts, max_steps=kw["evaluation_steps"])
        hit = ep.terminated & (ep.lengths <= kw["success_steps"])
        assert runs[0].evaluation.success_rate == pytest.approx(hit.double().mean().item())


def test_robust_acceptance_compares_the_worse_success_of_the_pair():
    from torchdrcpi.acceptance import score
    from torchdrcpi.evaluation import Evaluation

    def ev(success, ret, quiet=None):
        return Evaluation(ret, 0.0, success, 10.0, 10, 100, quiet)

    shaky = ev(0.95, 0.30, ev(0.40, 0.10))  # needs the noise
    steady = ev(0.80, 0.20, ev(0.80, 0.20))
    assert score(steady, "robust", True) > score(shaky, "robust", True)
    assert score(shaky, "return", True) > score(steady, "return", True)  # the paper's rule
    # without a noise-free twin (a noise-free domain) it is success, then return
    assert score(ev(0.5, 0.1), "robust", True) == (0.5, 0.1)


@pytest.mark.parametrize("case", range(6))
def test_paired_evaluation_equals_noisy_and_noise_free_evaluations_apart(case):
    rng = random.Random(4000 + case)
    walk = Walk(step=0.25, noise_std=0.3)
    P = rng.randint(1, 4)
    members = [_Sometimes(rng.random(), rng.randint(0, 99)) for _ in range(P)]
    E, T, seed = rng.choice([1, 5]), rng.choice([4, 30]), rng.randint(0, 999)
    shared = torch.Generator().manual_seed(seed)
    out, _ = _evaluate_blocks(walk, members, E, T, [shared] * P, paired=True)
    for j, policy in enumerate(members):
        noisy = evaluate(walk, policy, E, T, torch.Generator().manual_seed(seed))
        quiet = evaluate(walk.without_noise(), policy, E, T, torch.Generator().manual_seed(seed))
        assert out[j] == dataclasses.replace(noisy, noise_free=quiet)


@pytest.mark.parametrize("adaptive", [False, True])
def test_noise_free_trials_are_noise_free_and_leave_the_other_trials_alone(adaptive):
    from torchdrcpi.rollouts import estimate_q_adaptive_many, estimate_q_many

    walk = Walk(step=0.25, noise_std=0.4)
    states = torch.tensor([[0.0], [0.5], [0.8], [-0.5]], dtype=walk.dtype)

    def q_of(domain, K, quiet):
        if adaptive:  # one round of K trials
            return estimate_q_adaptive_many(
                domain,
                _Sometimes(0.5, 1),
                [states],
                K,
                40,
                lambda j, r: torch.Generator().manual_seed(7),
                round_size=K,
                noise_free_trials=quiet,
            )[0]
        gen = torch.Generator().manual_seed(7)
        return estimate_q_many(
            domain, _Sometimes(0.5, 1), [states], K, 40, [gen], noise_free_trials=quiet
        )[0]

    calm = q_of(walk.without_noise(), 1, 0).q  # deterministic: one trial says it all
    noisy = q_of(walk, 2, 0)
    mixed = q_of(walk, 2, 1)
    # trial 0 ran without noise; trial 1 is one of the two noisy trials of the plain run
    second = 2 * mixed.q - calm
    spread = noisy.std / 2**0.5
    lo, hi = noisy.q - spread, noisy.q + spread
    assert torch.all(torch.isclose(second, hi) | torch.isclose(second, lo))
    assert not torch.allclose(mixed.q, noisy.q)
    with pytest.raises(ValueError, match="noise_free_trials"):
        q_of(walk, 2, 2)


@pytest.mark.slow  # 5-20 s
def test_candidates_stopped_after_the_accepted_one_are_fine():
    # the paper's pendulum DRCPI on seed 1 accepts a directed candidate whose batch-mates
    # after it are stopped early: only those before it must have been evaluated
    a, b = (
        torchdrcpi.fit("pendulum", seed=1, recipe="paper", batch_attempts=m, progress=False)
        for m in ("auto", False)
    )
    _same_runs(a, b)
    assert a.speculative.evaluation_steps > 0


def test_policy_preserving_labels_by_hand():
    from torchdrcpi.dominance import preserve_policy

    positive = torch.tensor([[False, True, False], [False, False, False], [False, False, False]])
    negative = torch.tensor([[True, False, False], [False, False, False], [True, False, False]])
    actions = torch.tensor([0, 2, 1])
    pos, neg = preserve_policy(positive, negative, actions)
    # state 0 has a dominating action: unchanged; states 1, 2 keep π_k's action
    assert pos.tolist() == [[False, True, False], [False, False, True], [False, True, False]]
    assert neg.tolist() == [[True, False, False], [True, True, False], [True, False, True]]


def test_preserve_policy_only_changes_runs_after_pi0():
    kw = dict(L=2, K=4, U=20, M=10, H=20, evaluation_episodes=8, evaluation_steps=40)
    kw |= {"max_iterations": 3, "progress": False, "seed": 1}
    a = torchdrcpi.fit(Walk(noise_std=0.1), preserve_policy=True, **kw)
    b = torchdrcpi.fit(Walk(noise_std=0.1), **kw)
    first = [h for h in a.history if h.iteration == 1]
    assert [h.training_sizes for h in first] == [h.training_sizes for h in b.history[: len(first)]]
    later = [h for h in a.history if h.iteration > 1]
    assert later
    for h in later:  # every probe state is labelled, for each action's classifier
        assert all(p + n == len(h.probe_states) for p, n in h.training_sizes)


def test_noise_free_fraction_counts_trials_per_round_or_per_k():
    from torchdrcpi.config import Config

    def noise_free_trials(config):
        return config.rollout.noise_free_trials

    assert noise_free_trials(Config(noise_free_fraction=0.2, rollouts="adaptive")) == 2
    assert noise_free_trials(Config(noise_free_fraction=0.1, rollouts="adaptive")) == 1
    assert noise_free_trials(Config(noise_free_fraction=0.2)) == 10  # of K = 50
    small_rounds = Config(noise_free_fraction=0.2, rollouts="adaptive", round_size=1)
    assert noise_free_trials(small_rounds) == 0
    for bad in (1.0, -0.1, True, "0.2"):
        with pytest.raises(ValueError, match="noise_free_fraction"):
            Config(noise_free_fraction=bad)


def test_fit_and_the_loop_share_one_progress_contract():
    from torchdrcpi._progress import reporter as _reporter
    from torchdrcpi._validate import progress as check_progress

    for ok in (True, False, None, print, 0, 1, 2):
        check_progress(ok)
        _reporter(ok)
    for bad in ("yes", 0.5, 3, -1):
        with pytest.raises(TypeError, match="True, False, None, a verbosity level 0, 1 or 2"):
            check_progress(bad)
        with pytest.raises(TypeError, match="True, False, None, a verbosity level 0, 1 or 2"):
            _reporter(bad)
    quiet = torchdrcpi.fit("mountain_car", seed=3, progress=None, **SMALL, max_iterations=1)
    assert quiet.attempts >= 1
