"""Candidates sure to lose are rejected early, and nothing the fit decides changes.

A candidate's evaluation stops once no outcome of its remaining episodes could beat perf(π_k)
(its record then has ``rejected_at`` and no evaluation). These tests check the claim two
independent ways: every rejected candidate, evaluated in full on the same episodes, is
indeed not better than π_k; and a fit with the rejection switched off (the stop rule's test
patched to "never sure") learns exactly the same policies.
"""

import warnings

import pytest
import torch

import torchdrcpi
import torchdrcpi.acceptance as acc
from tests.walk import Walk
from torchdrcpi._progress import format_record
from torchdrcpi._streams import Streams
from torchdrcpi.acceptance import Judge, StopRule, score
from torchdrcpi.config import Config
from torchdrcpi.evaluation import Evaluation, Stopped, _evaluate_blocks

# keep_improving with restarts: iterations after the first success, where most candidates
# lose; success_steps < evaluation_steps makes success known early (gymnasium's time limit)
MC = {
    "evaluation_episodes": 12,
    "evaluation_steps": 800,
    "success_steps": 300,
    "keep_improving": True,
    "restarts": 3,
    "progress": False,
}


def _fit(domain, seed, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # small budgets: poor-policy and max_iterations notes
        return torchdrcpi.fit(domain, seed=seed, **kw)


def _without_rejection(monkeypatch):
    monkeypatch.setattr(StopRule, "_loses", lambda self, b: False)


def _currents(result):
    """perf(π_k) when each attempt ran: the initial evaluation, then each accepted one's."""
    current, out = result.initial_evaluation, []
    for r in result.history:
        out.append(current)
        if r.accepted:
            current = r.evaluation
    return out


@pytest.mark.slow  # tens of seconds on a 2-core machine: in the full suite, not the fast one
@pytest.mark.parametrize("seed", [2, 3])
def test_every_rejected_candidate_is_no_better_in_full(seed):
    result = _fit("mountain_car", seed, **MC)
    pairs = zip(result.history, _currents(result), strict=True)
    rejected = [(r, cur) for r, cur in pairs if r.rejected_at is not None]
    assert rejected, "this configuration must reject some candidates early"
    dom, c = result.domain, result.config
    goal = dom.termination_is_success
    for r, current in rejected:
        assert r.evaluation is None and not r.accepted and r.candidate is not None
        assert 1 <= r.rejected_at < c.evaluation_steps
        assert 0 < r.evaluation_steps < 2 * c.evaluation_episodes * c.evaluation_steps
        gen = Streams(seed, dom.device).generator("evaluation")  # the same episodes
        (full,), _ = _evaluate_blocks(
            dom,
            [r.candidate],
            c.evaluation_episodes,
            c.evaluation_steps,
            [gen],
            paired=True,
            success_steps=c.success_steps,
        )
        assert isinstance(full, Evaluation)
        assert score(full, c.acceptance, goal) <= score(current, c.acceptance, goal)
        # it ran fewer transitions than the full evaluation
        assert r.evaluation_steps < full.total_steps


@pytest.mark.parametrize(
    ("domain", "seed", "kw"),
    [
        ("mountain_car", 3, MC),
        ("mountain_car", 2, {**MC, "acceptance": "return", "batch_attempts": False}),
        (
            "pendulum",
            0,
            {
                "K": 4,
                "U": 40,
                "M": 10,
                "L": 3,
                "H": 40,
                "evaluation_episodes": 10,
                "evaluation_steps": 300,
                "max_iterations": 3,
                "progress": False,
            },
        ),
    ],
)
@pytest.mark.slow  # 5-20 s
def test_fits_with_and_without_rejection_learn_the_same(monkeypatch, domain, seed, kw):
    a = _fit(domain, seed, **kw)
    with monkeypatch.context() as m:
        _without_rejection(m)
        b = _fit(domain, seed, **kw)
    assert [(r.iteration, r.attempt, r.accepted) for r in a.history] == [
        (r.iteration, r.attempt, r.accepted) for r in b.history
    ]
    for ra, rb in zip(a.history, b.history, strict=True):
        assert rb.rejected_at is None
        if ra.rejected_at is None:
            assert ra.evaluation == rb.evaluation
            assert ra.evaluation_steps == rb.evaluation_steps
        else:  # b evaluated it in full, and did not accept it either
            assert rb.evaluation is not None and not rb.accepted
            assert ra.evaluation_steps < rb.evaluation_steps
        assert ra.training_sizes == rb.training_sizes
    assert a.evaluation == b.evaluation and a.evaluation_noise_free == b.evaluation_noise_free
    assert (a.iterations, a.rollouts, a.simulation_steps) == (
        b.iterations,
        b.rollouts,
        b.simulation_steps,
    )
    assert a.evaluation_steps <= b.evaluation_steps
    sa, sb = a.policy.classifier, b.policy.classifier
    assert torch.equal(sa.support_vectors_, sb.support_vectors_)
    assert any(r.rejected_at is not None for r in a.history)  # or the test shows nothing


def test_a_single_candidate_stops_once_its_return_cannot_win():
    # the walk with a cost per step: "left" never reaches the goal, so its mean return falls
    # below "right"'s as soon as its episodes have run longer than right's
    walk = Walk(step=0.25, noise_std=0.0)
    walk.reward_range = (0.0, 1.0)
    right = torchdrcpi.policies.RandomGridPolicy(walk, 0, 1)
    left = torchdrcpi.policies.RandomGridPolicy(walk, 0, 1)
    right.table = torch.ones_like(right.table)
    left.table = torch.zeros_like(left.table)
    cfg = Config(acceptance="return", evaluation_episodes=5, evaluation_steps=400)
    judge = Judge(walk, cfg, Streams(0, walk.device))
    best = judge.current(right)
    rule = StopRule(judge, best, 1, with_final=False)
    out, transitions = judge.evaluate([left], [judge.acceptance_episodes()], rule)
    assert isinstance(out[0], Stopped) and rule.losers == {0}
    # left earns 0; it is sure to lose once the most it can still earn, γ^t summed over the
    # remaining steps, is below right's mean return (the rule looks every _STOP_EVERY steps)
    g, T, every = walk.gamma, cfg.evaluation_steps, acc._STOP_EVERY
    t = next(
        t
        for t in range(T)
        if (t + 1) % every == 0 and (g ** (t + 1) - g**T) / (1 - g) < best.mean_return
    )
    assert out[0].step == t + 1 and out[0].steps == transitions == 5 * (t + 1)
    # a better candidate is never stopped as a loser
    rule = StopRule(judge, best, 1, with_final=False)
    out, _ = judge.evaluate([right], [judge.acceptance_episodes()], rule)
    assert out[0] == best and rule.losers == set()


def test_the_progress_line_and_the_result_file_say_where_a_candidate_was_rejected(tmp_path):
    result = _fit("mountain_car", 2, **MC)
    r = next(r for r in result.history if r.rejected_at is not None)
    line = format_record(r)
    assert f"rejected at evaluation step {r.rejected_at}" in line and "ACCEPTED" not in line
    assert f"rejected at step {r.rejected_at}" in repr(r)
    path = tmp_path / "fit.pt"
    result.save(path)
    back = torchdrcpi.load_result(path)
    assert [h.rejected_at for h in back.history] == [h.rejected_at for h in result.history]

    from tests.result_files import tampered as tampered_file

    def tampered(change):  # ``change`` edits the history
        return tampered_file(path, tmp_path / "changed.pt", lambda meta: change(meta["history"]))

    def older_file(history):  # written before rejected_at existed: loads, with None
        for h in history:
            del h["rejected_at"]

    assert all(h.rejected_at is None for h in torchdrcpi.load_result(tampered(older_file)).history)
    i = next(i for i, h in enumerate(result.history) if h.accepted)

    def accepted_and_rejected(history):
        history[i]["rejected_at"] = 5

    with pytest.raises(ValueError, match=rf"history\[{i}\]\.rejected_at is set on an attempt"):
        torchdrcpi.load_result(tampered(accepted_and_rejected))


def test_the_engine_passes_return_sums_every_sums_every_steps_only():
    from torchdrcpi.episodes import simulate
    from torchdrcpi.policies import PolicySet

    walk = Walk(step=0.01, noise_std=0.0)  # from x ≤ 0 the goal takes over 100 steps
    left, right = (torchdrcpi.policies.RandomGridPolicy(walk, 0, 1) for _ in range(2))
    left.table, right.table = torch.zeros_like(left.table), torch.ones_like(right.table)
    states = torch.zeros(4, 1, dtype=walk.dtype)
    seen = []

    def watch(t, sums, alive):
        seen.append((t, sums is not None, list(alive)))
        return []

    ep = simulate(
        walk, PolicySet([left, right]), states, max_steps=30, on_blocks=watch, sums_every=8
    )
    assert [t for t, with_sums, _ in seen if with_sums] == [7, 15, 23]
    assert [t for t, _, _ in seen] == list(range(30))  # after every step
    assert all(alive == [2, 2] for _, _, alive in seen)  # nobody reaches the goal in 30
    assert not ep.stopped.any()
    with pytest.raises(ValueError, match="sums_every must be an integer >= 1"):
        simulate(walk, PolicySet([left, right]), states, max_steps=3, on_blocks=watch, sums_every=0)


def test_a_block_that_ends_between_two_checks_reports_its_final_return_sum():
    # the bug this guards against: a block that left the batch between two checks kept the
    # sum of the check before, and a later check read a stale (too high or too low) bound
    from torchdrcpi.episodes import simulate
    from torchdrcpi.policies import PolicySet

    walk = Walk(step=0.25, noise_std=0.0)  # "right" from x = 0 ends at the 4th step
    left, right = (torchdrcpi.policies.RandomGridPolicy(walk, 0, 1) for _ in range(2))
    left.table, right.table = torch.zeros_like(left.table), torch.ones_like(right.table)
    states = torch.zeros(6, 1, dtype=walk.dtype)
    seen = {}

    def watch(t, sums, alive):
        if sums is not None:
            seen[t] = (list(sums), list(alive))
        return []

    ep = simulate(
        walk, PolicySet([left, right]), states, max_steps=30, on_blocks=watch, sums_every=8
    )
    assert int(ep.lengths[3:].max()) == 4  # right's block ended at step 4, between checks
    sums, alive = seen[7]
    assert alive == [3, 0]
    assert sums[1] == pytest.approx(float(ep.returns[3:].sum()), rel=1e-12) and sums[1] > 0


class _CostlyWalk(Walk):
    """The walk with costs (−1 per step to the right, −0.9 to the left, 0 at the goal):
    negative rewards, where a stale or loose return bound would err the other way."""

    reward_range = (-1.0, 0.0)

    def _transition(self, states, controls):
        x, _, terminated = super()._transition(states, controls)
        cost = torch.where(controls > 0, -1.0, -0.9).to(self.dtype)
        return x, torch.where(terminated, 0.0, cost), terminated


@pytest.mark.parametrize("acceptance", ["return", "robust", "success"])
def test_the_rule_on_random_candidates_with_costs_batched_alone_and_in_full(acceptance):
    """Random candidates on the walk with costs (negative rewards; blocks end at any step):
    each candidate stops at the same step batched as alone, and every one stopped as a
    loser is no better than π_k in full."""
    rejected = sum(_random_candidates(acceptance, case) for case in range(12))
    assert rejected > 0  # or the test shows nothing


def _random_candidates(acceptance: str, case: int) -> int:
    import random

    from tests.learning.batched_runs import Sometimes as _Sometimes

    rng = random.Random(6000 + case)
    walk = _CostlyWalk(step=0.25, noise_std=rng.choice([0.0, 0.3]))
    E, T = rng.choice([3, 8]), rng.choice([30, 60])
    success_steps = rng.choice([None, T // 2 - 1])  # success known early, between checks
    cfg = Config(
        acceptance=acceptance,
        evaluation_episodes=E,
        evaluation_steps=T,
        success_steps=success_steps,
    )
    judge = Judge(walk, cfg, Streams(rng.randint(0, 999), walk.device))
    goal = walk.termination_is_success
    incumbent = _Sometimes(rng.random(), rng.randint(0, 99))
    best = judge.current(incumbent)
    cands = [_Sometimes(rng.random(), rng.randint(0, 99)) for _ in range(rng.randint(1, 5))]
    rule = StopRule(judge, best, len(cands), with_final=False)
    together, _ = judge.evaluate(cands, [judge.acceptance_episodes()] * len(cands), rule)
    winner = next(
        (
            i
            for i, e in enumerate(together)
            if isinstance(e, Evaluation) and judge.improves(e, best)
        ),
        None,
    )
    for i, (cand, e) in enumerate(zip(cands, together, strict=True)):
        alone_rule = StopRule(judge, best, 1, with_final=False)
        (alone,), _ = judge.evaluate([cand], [judge.acceptance_episodes()], alone_rule)
        (full,), _ = judge.evaluate([cand], [judge.acceptance_episodes()], None)
        if i in rule.losers or winner is None or i <= winner:
            assert e == alone  # the same Evaluation, or stopped at the same step
        if isinstance(alone, Stopped):
            assert alone_rule.losers == {0}
            assert score(full, acceptance, goal) <= score(best, acceptance, goal)
        else:
            assert alone == full
    return len(rule.losers)
