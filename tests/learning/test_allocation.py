"""Adaptive rollout allocation, common random numbers across actions, recovery attempts."""

from dataclasses import dataclass

import pytest
import torch

import torchdrcpi
from torchdrcpi import domains
from torchdrcpi.domains import Domain
from torchdrcpi.dominance import BUDGET, DOMINANT, TIED, UNDECIDED, sequential_decision
from torchdrcpi.episodes import NoiseStreams, simulate
from torchdrcpi.policies import RandomGridPolicy
from torchdrcpi.rollouts import estimate_q_adaptive_many, estimate_q_many


@dataclass(frozen=True)
class _CounterParams:
    noise_std: float = 0.5
    gamma: float = 1.0


def _table(rows):
    return torch.tensor(rows, dtype=torch.float64)


def test_decision_rule_on_hand_made_tables():
    k = 8
    up = [1.0 + 0.01 * (i % 2) for i in range(k)]  # mean 1.005, tiny spread
    low = [0.2 + 0.01 * (i % 3) for i in range(k)]
    noisy = [1.0 if i % 2 else 0.0 for i in range(k)]  # mean 0.5, spread 0.53
    returns = _table(
        [
            [up, low, low],  # a0 clearly best: decided, a0 +, a1 a2 −
            [[0.0] * k, [0.0] * k, [0.0] * k],  # every rollout 0: tied
            [up, up, up],  # equal returns: tied
            [up, noisy, low],  # a1's gap ≈ 0.5 ± 0.6: undecided
        ]
    )
    d = sequential_decision(returns, rule="relative", epsilon=0.2, delta=0.05, n_rounds=5)
    assert d.status.tolist() == [DOMINANT, TIED, TIED, UNDECIDED]
    assert d.positive.tolist()[0] == [True, False, False]
    assert d.negative.tolist()[0] == [False, True, True]
    assert not d.positive[1:].any() and not d.negative[1:].any()  # only decided states
    assert d.live.tolist() == [False, False, False, True]
    spent = sequential_decision(returns, delta=0.05, n_rounds=5, budget_spent=True)
    assert spent.status.tolist() == [DOMINANT, TIED, TIED, BUDGET]
    # out of budget, the point estimates decide as with a fixed K: a0 +, a1 a2 −
    assert spent.positive[3].tolist() == [True, False, False]
    assert spent.negative[3].tolist() == [False, True, True]
    silent = sequential_decision(returns, n_rounds=5, budget_spent=True, budget_labels=False)
    assert not silent.positive[3].any() and not silent.negative[3].any()


def test_decision_rule_margin_and_close_actions():
    # a1 is 10% below a0 (close under ε = 0.2), a2 far below: a0 +, a2 −, a1 nothing.
    k = 10
    a0 = [1.0 + 0.001 * i for i in range(k)]
    a1 = [0.9 + 0.001 * i for i in range(k)]
    a2 = [0.1 + 0.001 * i for i in range(k)]
    d = sequential_decision(_table([[a0, a1, a2]]), rule="relative", epsilon=0.2, n_rounds=1)
    assert d.status.tolist() == [DOMINANT]
    assert d.positive.tolist() == [[True, False, False]]
    assert d.negative.tolist() == [[False, False, True]]
    # The statistical rule has no margin: a1's 0.1 gap is dominated too.
    d = sequential_decision(_table([[a0, a1, a2]]), rule="statistical", n_rounds=1)
    assert d.negative.tolist() == [[False, True, True]]


def test_paired_bounds_need_fewer_rollouts_for_common_noise():
    # Both actions share a large common noise term; the paired gap is exactly 0.1.
    g = torch.Generator().manual_seed(0)
    common = torch.randn(6, generator=g, dtype=torch.float64)
    a0 = -40.0 + common
    a1 = a0 - 0.1
    returns = torch.stack([a0, a1])[None]
    unpaired = sequential_decision(returns, rule="statistical", n_rounds=1, paired=False)
    paired = sequential_decision(returns, rule="statistical", n_rounds=1, paired=True)
    assert unpaired.status.tolist() == [UNDECIDED]
    assert paired.status.tolist() == [DOMINANT]


def test_decision_rule_rejects_bad_input():
    with pytest.raises(ValueError, match="shape"):
        sequential_decision(torch.zeros(3, 2))
    with pytest.raises(ValueError, match="delta"):
        sequential_decision(torch.zeros(1, 2, 3), delta=1.5)


class _Counter(Domain):
    """x ↦ x; the reward is the (noisy) control itself, so a return reads its noise."""

    name = "counter"
    state_names = ("x",)
    action_names = ("a", "b", "c")
    termination_is_success = True
    params_class = _CounterParams

    def __init__(self, params=None, *, device=None, dtype=None, **overrides):
        super().__init__(params, device=device, dtype=dtype, **overrides)
        self.actions = self.tensor([0.0, 0.0, 1.0])  # a and b: the same control
        self.state_low = self.tensor([-1.0])
        self.state_high = self.tensor([1.0])

    def _transition(self, states, controls):
        zero = torch.zeros_like(controls, dtype=torch.bool)
        return states, controls, zero


def test_crn_gives_identical_noise_across_actions_and_independent_across_states():
    dom = _Counter()
    states = torch.zeros(2, 1, dtype=torch.float64)  # two copies of the same state
    pi = lambda s: torch.zeros(s.shape[0], dtype=torch.long)  # noqa: E731
    est = estimate_q_many(dom, pi, [states], 3, 1, [torch.Generator().manual_seed(0)], crn=True)
    q = est[0].q
    assert torch.equal(q[:, 0], q[:, 1])  # same control, same noise: same returns
    torch.testing.assert_close(q[:, 2], q[:, 0] + 1.0, rtol=0, atol=1e-12)
    assert q[0, 0] != q[1, 0]  # the other state has its own noise
    ind = estimate_q_many(dom, pi, [states], 3, 1, [torch.Generator().manual_seed(0)])[0].q
    assert not torch.equal(ind[:, 0], ind[:, 1])  # without CRN: independent noise
    # adaptive rounds with CRN share the noise the same way, round after round
    ad = estimate_q_adaptive_many(
        dom,
        pi,
        [states],
        6,
        1,
        lambda j, r: torch.Generator().manual_seed(r),
        round_size=3,
        crn=True,
        rule="statistical",
    )[0]
    assert torch.equal(ad.q[:, 0], ad.q[:, 1])


def _reference_adaptive(dom, pi, states, k_max, horizon, seed, R, crn, rule):
    """One state at a time, the rounds written out: what the batched rounds must equal."""
    n, A = states.shape[0], dom.n_actions
    n_rounds = -(-k_max // R)
    out = []
    for i in range(n):
        table = []
        for r in range(n_rounds):
            act = torch.arange(A).repeat_interleave(R)
            tr = torch.arange(R).repeat(A)
            rows = i * R + tr if crn else (i * A + act) * R + tr
            size = n * R if crn else n * A * R
            noise = NoiseStreams([torch.Generator().manual_seed(seed + r)], [size], rows)
            ep = simulate(
                dom,
                pi,
                states[i : i + 1].repeat(A * R, 1),
                first_actions=act,
                max_steps=horizon,
                noise=noise,
            )
            table.append(ep.returns.view(A, R))
            d = sequential_decision(
                torch.cat(table, 1)[None],
                rule=rule,
                n_rounds=n_rounds,
                budget_spent=r + 1 == n_rounds,
                paired=crn,
            )
            if not bool(d.live[0]):
                break
        out.append((torch.cat(table, 1).mean(1), (r + 1) * R, int(d.status[0])))
    return out


@pytest.mark.parametrize("crn", [False, True])
def test_batched_adaptive_rounds_equal_a_per_state_reference(crn):
    dom = domains.make("pendulum")
    pi = RandomGridPolicy(dom, seed=4, resolution=5)
    sets = [dom.sample_uniform(n, torch.Generator().manual_seed(n)) for n in (6, 4)]
    kw = {"round_size": 4, "crn": crn, "rule": "statistical"}
    together = estimate_q_adaptive_many(
        dom, pi, sets, 12, 25, lambda j, r: torch.Generator().manual_seed(100 * j + r), **kw
    )
    statuses = set()
    for j, s in enumerate(sets):
        ref = _reference_adaptive(dom, pi, s, 12, 25, 100 * j, 4, crn, "statistical")
        est = together[j]
        for i, (q, k, status) in enumerate(ref):
            torch.testing.assert_close(est.q[i], q, rtol=0, atol=1e-12)
            assert int(est.counts[i]) == k and int(est.decision.status[i]) == status
            statuses.add(status)
        assert est.rollouts == int(est.counts.sum()) * dom.n_actions
    assert len(statuses) >= 2  # the instance exercises stopping at different rounds


def test_recovery_attempts_probe_uniformly_after_failed_directed_ones():
    kw = {"K": 4, "U": 30, "M": 10, "L": 2, "evaluation_episodes": 10, "evaluation_steps": 200}
    kw |= {"max_iterations": 3, "progress": False, "seed": 1, "restarts": 0}
    r = torchdrcpi.fit("pendulum", recovery_attempts=1, **kw)
    later = [h for h in r.history if h.iteration > 1]
    assert later, "the run must reach a directed iteration"
    for h in r.history:
        if h.iteration == 1:
            assert h.probe_kind == "uniform"
        elif h.attempt == 2:  # the last attempt of a directed iteration
            assert h.probe_kind == "uniform-recovery" and len(h.probe_states) == 30
        else:
            assert h.probe_kind in ("directed", "uniform-fallback")
    plain = torchdrcpi.fit("pendulum", **kw)
    assert all(h.probe_kind != "uniform-recovery" for h in plain.history)
    with pytest.raises(ValueError, match="recovery_attempts"):
        torchdrcpi.fit("pendulum", recovery_attempts=3, **kw)


def test_adaptive_crn_recovery_batched_equals_sequential():
    kw = {"K": 8, "U": 30, "M": 10, "L": 2, "evaluation_episodes": 10, "evaluation_steps": 200}
    kw |= {"max_iterations": 2, "progress": False, "seed": 3, "rollouts": "adaptive"}
    kw |= {"crn": True, "round_size": 4, "recovery_attempts": 1}
    a, b = (torchdrcpi.fit("mountain_car", batch_attempts=x, **kw) for x in (True, False))
    assert (a.attempts, a.rollouts, a.simulation_steps) == (
        b.attempts,
        b.rollouts,
        b.simulation_steps,
    )
    assert a.evaluation == b.evaluation
    for ra, rb in zip(a.history, b.history, strict=True):
        assert ra.training_sizes == rb.training_sizes and ra.probe_kind == rb.probe_kind


def test_adaptive_budget_is_rounded_up_to_whole_rounds():
    # The documented rounding: K = 5 with rounds of 4 spends up to 8, exactly as K = 8.
    dom = domains.make("pendulum")
    pi = RandomGridPolicy(dom, seed=4, resolution=5)
    sets = [dom.sample_uniform(12, torch.Generator().manual_seed(3))]

    def run(k):
        gens = lambda j, r: torch.Generator().manual_seed(100 * j + r)  # noqa: E731
        kw = {"round_size": 4, "rule": "statistical"}
        return estimate_q_adaptive_many(dom, pi, sets, k, 25, gens, **kw)[0]

    five, eight = run(5), run(8)
    assert int(five.counts.max()) == 8  # some state used the whole rounded-up budget
    torch.testing.assert_close(five.q, eight.q, rtol=0, atol=0)
    assert torch.equal(five.counts, eight.counts)
    assert int(run(4).counts.max()) == 4
