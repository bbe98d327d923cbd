"""The episode engine against hand-computed episodes and independent step-by-step loops."""

import math

import pytest
import torch

import torchdrcpi
from tests.walk import Walk
from torchdrcpi import domains
from torchdrcpi.episodes import NoiseStreams, simulate
from torchdrcpi.evaluation import Evaluation, evaluate, evaluate_many
from torchdrcpi.policies import PolicySet, RandomGridPolicy
from torchdrcpi.rollouts import estimate_q, estimate_q_many
from torchdrcpi.threads import thread_policy


def always(action):
    return lambda s: torch.full((s.shape[0],), action, dtype=torch.long)


def test_simulate_hand_computed_returns_lengths_and_termination():
    walk = Walk()  # step 0.25, γ = 0.9, reward 1 on reaching x >= 1
    g = walk.gamma
    states = torch.tensor([[0.0], [0.5], [0.75], [-1.0]], dtype=torch.float64)
    ep = simulate(walk, always(1), states, max_steps=6)
    # right from 0: 4 steps; from 0.5: 2; from 0.75: 1; from -1: 8 > 6, cut at 6 steps
    assert ep.lengths.tolist() == [4, 2, 1, 6]
    assert ep.terminated.tolist() == [True, True, True, False]
    torch.testing.assert_close(
        ep.returns, torch.tensor([g**3, g, 1.0, 0.0], dtype=torch.float64), rtol=0, atol=1e-15
    )
    assert ep.transitions == 4 + 2 + 1 + 6
    # a forced first action, then the policy
    first = torch.tensor([0, 0, 0, 1])
    ep = simulate(walk, always(1), states, first_actions=first, max_steps=10)
    # left first: 0 -> -0.25 then 5 right steps; 0.5 -> 0.25 then 3; 0.75 -> 0.5 then 2
    assert ep.lengths.tolist() == [6, 4, 3, 8]
    torch.testing.assert_close(
        ep.returns,
        torch.tensor([g**5, g**3, g**2, g**7], dtype=torch.float64),
        rtol=0,
        atol=1e-15,
    )


def test_termination_on_the_last_allowed_step_counts_as_terminated():
    walk = Walk()
    ep = simulate(walk, always(1), torch.tensor([[0.5]], dtype=torch.float64), max_steps=2)
    assert ep.lengths.tolist() == [2] and ep.terminated.tolist() == [True]


def _reference_q(domain, policy, states, k, horizon):
    """Each trajectory stepped alone, one domain.step per transition."""
    q = torch.zeros(states.shape[0], domain.n_actions, dtype=domain.dtype)
    steps = 0
    for i in range(states.shape[0]):
        for a in range(domain.n_actions):
            total = 0.0
            for _ in range(k):
                s, act, ret, disc = states[i : i + 1], torch.tensor([a]), 0.0, 1.0
                for _t in range(horizon):
                    s, r, term = domain.step(s, act)
                    ret += disc * float(r)
                    disc *= domain.gamma
                    steps += 1
                    if bool(term):
                        break
                    act = policy(s)
                total += ret
            q[i, a] = total / k
    return q, steps


def test_estimate_q_equals_a_step_by_step_reference_without_noise():
    mc = domains.make("mountain_car", noise_std=0.0)
    pi = RandomGridPolicy(mc, seed=3, resolution=6)
    states = mc.sample_uniform(4, torch.Generator().manual_seed(0))
    states[0] = torch.tensor([0.45, 0.06], dtype=torch.float64)  # reaches the goal
    est = estimate_q(mc, pi, states, n_rollouts=2, horizon=40)
    q, steps = _reference_q(mc, pi, states, 2, 40)
    torch.testing.assert_close(est.q, q, rtol=0, atol=1e-15)
    assert est.simulation_steps == steps
    assert est.rollouts == 4 * 3 * 2


def test_estimate_q_many_gives_each_probe_set_its_own_numbers():
    pend = domains.make("pendulum")
    pi = RandomGridPolicy(pend, seed=1)
    sets = [pend.sample_uniform(n, torch.Generator().manual_seed(n)) for n in (5, 3)]
    gens = [torch.Generator().manual_seed(10 + j) for j in range(2)]
    together = estimate_q_many(pend, pi, sets, 4, 30, gens)
    for j, s in enumerate(sets):
        alone = estimate_q(pend, pi, s, 4, 30, torch.Generator().manual_seed(10 + j))
        assert torch.equal(together[j].q, alone.q) and torch.equal(together[j].std, alone.std)
        assert together[j].simulation_steps == alone.simulation_steps


@pytest.fixture(scope="module")
def pendulum_policies():
    kw = {"K": 4, "U": 40, "L": 2, "evaluation_episodes": 10, "evaluation_steps": 100}
    result = torchdrcpi.fit("pendulum", algorithm="rcpi", progress=False, max_iterations=2, **kw)
    return [r.candidate for r in result.history if r.candidate is not None]


def test_evaluate_many_equals_separate_evaluations(pendulum_policies):
    pend = pendulum_policies[0].domain
    grid = RandomGridPolicy(pend, seed=0)
    members = [grid, *pendulum_policies, grid]
    shared = torch.Generator().manual_seed(5)
    other = torch.Generator().manual_seed(6)
    gens = [shared] * (len(members) - 1) + [other]
    together = evaluate_many(pend, members, 30, 400, gens)
    for j, p in enumerate(members):
        seed = 6 if j == len(members) - 1 else 5
        assert together[j] == evaluate(pend, p, 30, 400, torch.Generator().manual_seed(seed))


def test_recorded_step_equals_eager_step(pendulum_policies):
    pend = pendulum_policies[0].domain
    states = pend.sample_initial(64, torch.Generator().manual_seed(0))
    out = []
    for trace in (True, False):
        gen = torch.Generator().manual_seed(1)
        out.append(
            simulate(pend, pendulum_policies[0], states, max_steps=300, generator=gen, trace=trace)
        )
    assert torch.equal(out[0].returns, out[1].returns)
    assert torch.equal(out[0].lengths, out[1].lengths)
    assert out[0].transitions == out[1].transitions


def test_steps_are_recorded_only_once_a_layout_has_run_long(monkeypatch):
    """Short calls stay eager; a long one records its step at _RECORD_AFTER, and a set of
    policies records again after its layout shrinks; the episodes are those of eager."""
    import torchdrcpi._engine_step as engine

    recorded = []
    real = engine._record

    def counting(fn, args, who):
        recorded.append(int(args[0].shape[0]))
        return real(fn, args, who)

    monkeypatch.setattr(engine, "_record", counting)
    walk, after = Walk(), engine._RECORD_AFTER
    states = torch.zeros(32, 1, dtype=torch.float64)
    runs = {}
    for steps in (after - 1, after + 40):
        for trace in (True, False):
            recorded.clear()
            ep = simulate(walk, always(0), states, max_steps=steps, trace=trace)  # never ends
            runs[steps, trace] = (ep, list(recorded))
    assert runs[after - 1, True][1] == []  # too short: never recorded
    assert runs[after + 40, True][1] == [32]
    assert runs[after - 1, False][1] == runs[after + 40, False][1] == []
    for steps in (after - 1, after + 40):
        a, b = runs[steps, True][0], runs[steps, False][0]
        assert torch.equal(a.returns, b.returns) and torch.equal(a.lengths, b.lengths)
        assert a.lengths.tolist() == [steps] * 32
    # two blocks, the first of which ends after 4 steps: the set runs its first layout
    # eagerly and records the one left (one block) once that has run long enough
    recorded.clear()
    both = PolicySet([always(1), always(0)])
    ep = simulate(walk, both, torch.cat([states, states]), max_steps=2 * after, trace=True)
    assert ep.lengths.tolist() == [4] * 32 + [2 * after] * 32
    assert recorded == [32]


def test_shared_noise_rows_give_identical_episodes():
    pend = domains.make("pendulum")
    s = pend.sample_initial(3, torch.Generator().manual_seed(0))
    states = torch.cat([s, s])
    noise = NoiseStreams([torch.Generator().manual_seed(2)], [3], torch.arange(3).repeat(2))
    ep = simulate(pend, RandomGridPolicy(pend, seed=4), states, max_steps=50, noise=noise)
    assert torch.equal(ep.returns[:3], ep.returns[3:])
    assert torch.equal(ep.lengths[:3], ep.lengths[3:])


@pytest.mark.parametrize(
    "bad, error, match",
    [
        (lambda s: torch.zeros(s.shape[0]), TypeError, "dtype torch.float32"),
        (lambda s: torch.full((s.shape[0],), 7), ValueError, r"allowed: \[0, 2\)"),
        (lambda s: torch.zeros(s.shape[0], 1, dtype=torch.long), ValueError, "shape"),
        (lambda s: s[:, 0].tolist(), TypeError, "torch.Tensor"),
    ],
)
def test_bad_policy_outputs_inside_a_rollout_get_a_clear_error(bad, error, match):
    walk = Walk()
    states = torch.zeros(3, 1, dtype=torch.float64)
    with pytest.raises(error, match=match):
        estimate_q(walk, bad, states, 2, 5)
    with pytest.raises(error, match=match):
        evaluate(walk, bad, 3, 5)


def test_policy_sets_need_equal_blocks():
    walk = Walk()
    with pytest.raises(ValueError, match="equal blocks"):
        simulate(
            walk,
            PolicySet([always(0), always(1)]),
            torch.zeros(3, 1, dtype=torch.float64),
            max_steps=3,
        )


def test_thread_policy_restores_the_callers_setting():
    before = torch.get_num_threads()
    with thread_policy("cpu") as n:
        assert n == 1 and torch.get_num_threads() == 1
    assert torch.get_num_threads() == before
    with pytest.raises(ValueError, match="threads"):
        with thread_policy("cpu", 0):
            pass
    walk = Walk(noise_std=0.05)
    torchdrcpi.fit(
        walk, progress=False, H=10, K=2, U=10, L=1, evaluation_steps=20, max_iterations=1, threads=1
    )
    assert torch.get_num_threads() == before


@pytest.mark.parametrize("domain", ["pendulum", "mountain_car"])
@pytest.mark.parametrize("mode", [True, "auto"])
def test_batched_attempts_equal_sequential_attempts(domain, mode):
    kw = {
        "K": 6,
        "U": 40,
        "M": 10,
        "L": 3,
        "evaluation_episodes": 15,
        "evaluation_steps": 300,
        "max_iterations": 3,
        "progress": False,
    }
    a, b = (torchdrcpi.fit(domain, seed=2, batch_attempts=m, **kw) for m in (mode, False))
    assert (a.iterations, a.attempts, a.rollouts, a.simulation_steps, a.evaluation_steps) == (
        b.iterations,
        b.attempts,
        b.rollouts,
        b.simulation_steps,
        b.evaluation_steps,
    )
    assert a.evaluation == b.evaluation and a.initial_evaluation == b.initial_evaluation
    assert b.speculative.attempts == 0 and b.speculative.evaluation_steps == 0
    for ra, rb in zip(a.history, b.history, strict=True):
        assert (ra.iteration, ra.attempt, ra.probe_kind, ra.accepted) == (
            rb.iteration,
            rb.attempt,
            rb.probe_kind,
            rb.accepted,
        )
        assert ra.training_sizes == rb.training_sizes
        assert ra.evaluation == rb.evaluation
        assert (ra.rollouts, ra.simulation_steps) == (rb.rollouts, rb.simulation_steps)
        assert torch.equal(ra.probe_states, rb.probe_states)
    if isinstance(a.policy, torchdrcpi.SVMPolicy):
        ca, cb = a.policy.classifier, b.policy.classifier
        assert torch.equal(ca.support_vectors_, cb.support_vectors_)
        assert torch.equal(ca.coef_matrix_, cb.coef_matrix_)
        assert torch.equal(ca.intercept_, cb.intercept_)
    if mode is True:  # every iteration batched: its L attempts all ran
        per_iter = max(r.iteration for r in a.history)
        within = [h for h in a.history if h.attempt <= kw["L"]]  # restarts run one by one
        assert a.speculative.attempts == per_iter * kw["L"] - len(within)
    assert a.speculative.evaluation_steps >= 0
    assert not math.isnan(a.evaluation.mean_return)


def test_batched_evaluation_stops_candidates_that_cannot_matter():
    """A candidate sure to beat π_k makes the later candidates and π_k's final evaluation
    pointless: they are stopped early, and the accepted candidate's numbers do not change."""
    walk = Walk(noise_std=0.0)
    walk.reward_range = (0.0, 1.0)
    left, right = always(0), always(1)
    # members: π0 (left, never reaches), candidates right, left, left, then π0's final
    gen = torch.Generator().manual_seed(0)
    members = [left, right, left, left, left]
    calls = []

    def rule(bounds):
        calls.append(bounds)
        # the first candidate is sure to be better as soon as its low bound beats π0's high
        return [2, 3, 4] if bounds[1].return_low > bounds[0].return_high else []

    from torchdrcpi.evaluation import Stopped, _evaluate_blocks

    out, transitions = _evaluate_blocks(walk, members, 4, 200, [gen] * 4 + [gen], rule)
    assert not isinstance(out[0], Stopped) and not isinstance(out[1], Stopped)
    assert all(isinstance(e, Stopped) for e in out[2:])
    assert out[1] == evaluate(walk, right, 4, 200, torch.Generator().manual_seed(0))
    assert transitions < 5 * 4 * 200  # the stopped blocks did not run all 200 steps


def test_success_acceptance_stops_early_and_matches_sequential():
    kw = {
        "K": 6,
        "U": 40,
        "M": 10,
        "L": 3,
        "evaluation_episodes": 15,
        "evaluation_steps": 400,
        "max_iterations": 3,
        "acceptance": "success",
        "progress": False,
    }
    a, b = (torchdrcpi.fit("mountain_car", seed=1, batch_attempts=m, **kw) for m in (True, False))
    assert [(r.iteration, r.attempt, r.accepted) for r in a.history] == [
        (r.iteration, r.attempt, r.accepted) for r in b.history
    ]
    assert [r.evaluation for r in a.history] == [r.evaluation for r in b.history]
    assert a.evaluation == b.evaluation and a.simulation_steps == b.simulation_steps


def test_auto_batches_the_directed_attempts_before_a_recovery_attempt():
    from torchdrcpi._batching import AttemptGroup, schedule
    from torchdrcpi.config import Config

    def _groups(cfg, boundary):  # (numbers, batched) pairs
        return [(list(g.numbers), g.batched) for g in schedule(cfg, boundary)]

    class Directed:  # a boundary with projections
        def __len__(self):
            return 3

    cfg = Config(attempts=4, n_directed=50, n_uniform=200, recovery_attempts=1)
    assert _groups(cfg, Directed()) == [([1, 2, 3], True), ([4], False)]
    assert _groups(cfg, None) == [([n], False) for n in (1, 2, 3, 4)]  # uniform iteration
    assert _groups(Config(attempts=4, batch_attempts=True), None) == [([1, 2, 3, 4], True)]
    big = Config(attempts=4, n_directed=100, n_uniform=200)
    assert _groups(big, Directed()) == [([n], False) for n in (1, 2, 3, 4)]  # L·M > U
    # the last group of an iteration, when batched, carries π_k's final evaluation
    assert schedule(cfg, Directed())[0] == AttemptGroup((1, 2, 3), batched=True)
    no_recovery = Config(attempts=3, n_directed=50, n_uniform=200)
    assert schedule(no_recovery, Directed()) == [AttemptGroup((1, 2, 3), True, True)]
    kw = {
        "K": 6,
        "U": 40,
        "M": 10,
        "L": 3,
        "evaluation_episodes": 15,
        "evaluation_steps": 300,
        "max_iterations": 3,
        "recovery_attempts": 1,
        "progress": False,
    }
    a, b = (torchdrcpi.fit("mountain_car", seed=2, batch_attempts=m, **kw) for m in ("auto", False))
    assert [(r.iteration, r.attempt, r.probe_kind, r.accepted) for r in a.history] == [
        (r.iteration, r.attempt, r.probe_kind, r.accepted) for r in b.history
    ]
    assert a.evaluation == b.evaluation and a.simulation_steps == b.simulation_steps


class _CostlyWalk(Walk):
    """The walk with costs: −1 per step to the right, −0.9 to the left, 0 at the goal."""

    reward_range = (-1.0, 0.0)

    def _transition(self, states, controls):
        x, _, terminated = super()._transition(states, controls)
        cost = torch.where(controls > 0, -1.0, -0.9).to(self.dtype)
        return x, torch.where(terminated, 0.0, cost), terminated


def test_early_stop_bounds_survive_an_underflowing_discount():
    # γ^(max_steps) underflows to 0 here; the bounds must still count the reward to come,
    # so a candidate that is not better is never thought sure to be better.
    walk = _CostlyWalk(gamma=0.5)
    right, left = always(1), always(0)
    from torchdrcpi.evaluation import _evaluate_blocks

    def rule(bounds):  # candidate 1 (left) sure to beat π0 (right)? Then stop 2 and 3.
        return [2, 3] if bounds[1].return_low > bounds[0].return_high else []

    members = [right, left, right, right]
    gen = torch.Generator().manual_seed(0)
    out, _ = _evaluate_blocks(walk, members, 3, 1100, [gen] * 4, rule)
    assert all(isinstance(e, Evaluation) for e in out)  # left (−1.8) is worse than right (−1.75)
    assert out[1].mean_return < out[0].mean_return


def test_batched_policies_beyond_the_chunk_size_and_a_float32_domain(monkeypatch, tmp_path):
    import torchdrcpi.policies.batch as P

    kw = {"K": 4, "U": 40, "L": 2, "evaluation_episodes": 10, "evaluation_steps": 60}
    result = torchdrcpi.fit("pendulum", algorithm="rcpi", progress=False, max_iterations=1, **kw)
    cands = [r.candidate for r in result.history if r.candidate is not None]
    cands = [cands[0], cands[-1] if len(cands) > 1 else result.policy]
    pend = cands[0].domain
    monkeypatch.setattr(P, "_DECISION_BLOCK_BYTES", 64)  # tiny blocks: 1024 rows each
    together = evaluate_many(pend, cands, 1100, 20, [torch.Generator().manual_seed(3)] * 2)
    for c, e in zip(cands, together, strict=True):
        assert e == evaluate(pend, c, 1100, 20, torch.Generator().manual_seed(3))
    # a float64 policy file loaded for a float32 domain acts (in float64)
    path = tmp_path / "p.pt"
    cands[0].save(path)
    p32 = torchdrcpi.load_policy(path, domain=domains.make("pendulum", dtype=torch.float32))
    s = torch.zeros(4, 2, dtype=torch.float32)
    assert torch.equal(p32(s), cands[0](s.double()))


def test_poly_policies_give_the_same_numbers_alone_and_batched():
    kw = {"K": 4, "U": 60, "L": 2, "evaluation_episodes": 10, "evaluation_steps": 100}
    result = torchdrcpi.fit(
        "pendulum", algorithm="rcpi", kernel="poly", progress=False, max_iterations=2, **kw
    )
    cands = [r.candidate for r in result.history if r.candidate is not None]
    pend = cands[0].domain
    together = evaluate_many(pend, cands, 20, 200, [torch.Generator().manual_seed(4)] * len(cands))
    for c, e in zip(cands, together, strict=True):
        assert e == evaluate(pend, c, 20, 200, torch.Generator().manual_seed(4))


class _CountingWalk(Walk):
    """Counts the calls of the public step hook."""

    calls = 0

    def transition(self, states, controls, *, validate=True):
        type(self).calls += 1
        return super().transition(states, controls, validate=validate)


def test_engine_steps_through_the_public_transition_hook():
    walk = _CountingWalk()
    states = torch.tensor([[-1.0], [-1.0]], dtype=torch.float64)
    simulate(walk, always(1), states, max_steps=5, trace=False)
    assert _CountingWalk.calls == 5
    # Domain.step goes through the same hook
    walk.step(states, torch.ones(2, dtype=torch.long))
    assert _CountingWalk.calls == 6
