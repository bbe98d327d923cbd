"""The domains' physics against external references.

- ``derivatives`` against values computed by hand (plain ``math``, the paper's formulas
  re-typed here, plus a few worked-out numbers);
- the RK4 step against a tight ``scipy.integrate.solve_ivp`` integration;
- mountain car and acrobot, noise off, against gymnasium's environments;
- the closed-form acrobot tip height against pytorch-kinematics' forward kinematics.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.integrate import solve_ivp

from torchdrcpi import domains

gym = pytest.importorskip("gymnasium")
from gymnasium.envs.classic_control.acrobot import AcrobotEnv  # noqa: E402
from gymnasium.envs.classic_control.mountain_car import MountainCarEnv  # noqa: E402


def gen(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def t64(rows) -> torch.Tensor:
    return torch.tensor(rows, dtype=torch.float64)


# ------------------------------------------------------------- by-hand values
def pendulum_rhs(theta, theta_dot, u, g=9.8, m=2.0, M=8.0, l=0.5):
    a = 1.0 / (m + M)
    num = g * math.sin(theta) - a * m * l * theta_dot**2 * math.sin(2 * theta) / 2
    num -= a * math.cos(theta) * u
    return theta_dot, num / (4 * l / 3 - a * m * l * math.cos(theta) ** 2)


def acrobot_rhs(theta, theta_dot, psi, psi_dot, tau, book=False):
    m1 = m2 = l1 = I1 = I2 = 1.0
    lc1 = lc2 = 0.5
    g = 9.8
    d1 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * math.cos(psi)) + I1 + I2
    d2 = m2 * (lc2**2 + l1 * lc2 * math.cos(psi)) + I2
    phi2 = m2 * lc2 * g * math.cos(theta + psi - math.pi / 2)
    phi1 = (
        -m2 * l1 * lc2 * psi_dot**2 * math.sin(psi)
        - 2 * m2 * l1 * lc2 * theta_dot * psi_dot * math.sin(psi)
        + (m1 * lc1 + m2 * l1) * g * math.cos(theta - math.pi / 2)
        + phi2
    )
    extra = -m2 * l1 * lc2 * theta_dot**2 * math.sin(psi) if book else 0.0
    psi_ddot = (tau + d2 / d1 * phi1 + extra - phi2) / (m2 * lc2**2 + I2 - d2**2 / d1)
    theta_ddot = -(d2 * psi_ddot + phi1) / d1
    return theta_dot, theta_ddot, psi_dot, psi_ddot


def test_pendulum_derivatives_worked_values():
    env = domains.make("pendulum")
    # upright at rest: θ̈ = −α u / (4l/3 − α m l) = −0.1 u / (2/3 − 0.1)
    d = env.derivatives(t64([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]]), t64([0.0, 50.0, -50.0]))
    assert d[:, 1].tolist() == pytest.approx([0.0, -5 / (2 / 3 - 0.1), 5 / (2 / 3 - 0.1)])
    # horizontal, no force: θ̈ = g / (4l/3) = 9.8 / (2/3) = 14.7
    d = env.derivatives(t64([[math.pi / 2, 3.0]]), t64([0.0]))
    assert d[0].tolist() == pytest.approx([3.0, 14.7])


def test_pendulum_derivatives_by_hand():
    env = domains.make("pendulum")
    rows = [(0.3, -1.2, 20.0), (-1.1, 2.5, -50.0), (1.4, 4.0, 50.0), (-0.05, -6.0, 3.3)]
    got = env.derivatives(t64([r[:2] for r in rows]), t64([r[2] for r in rows]))
    want = [pendulum_rhs(*r) for r in rows]
    assert got.tolist() == [pytest.approx(w, rel=1e-12) for w in want]


def test_acrobot_derivatives_worked_values():
    env = domains.make("acrobot")
    # d1 = 0.25 + (1 + 0.25 + 1) + 2 = 4.5, d2 = 0.75 + 1 = 1.75, denominator of ψ̈:
    den = 0.25 + 1 - 1.75**2 / 4.5
    # hanging at rest, unit torque: φ1 = φ2 = 0
    d = env.derivatives(t64([[0.0, 0.0, 0.0, 0.0]]), t64([1.0]))
    assert d[0].tolist() == pytest.approx([0.0, -1.75 / den / 4.5, 0.0, 1 / den], abs=1e-12)
    # horizontal (θ = π/2, ψ = 0), at rest, no torque: φ2 = 4.9, φ1 = 14.7 + 4.9
    psi_ddot = (1.75 / 4.5 * 19.6 - 4.9) / den
    d = env.derivatives(t64([[math.pi / 2, 0.0, 0.0, 0.0]]), t64([0.0]))
    assert d[0].tolist() == pytest.approx(
        [0.0, -(1.75 * psi_ddot + 19.6) / 4.5, 0.0, psi_ddot], abs=1e-12
    )
    assert psi_ddot == pytest.approx(4.780488, abs=1e-6)


@pytest.mark.parametrize("variant", ["paper", "book"])
def test_acrobot_derivatives_by_hand(variant):
    env = domains.make("acrobot", variant=variant)
    rows = [
        (0.3, -1.2, 0.8, 2.0, 1.0),
        (-2.9, 10.0, -1.7, -25.0, -0.4),
        (1.0, 3.0, 3.1, 0.0, 0.0),
        (-0.2, 0.5, -0.3, 7.5, 1.3),
    ]
    got = env.derivatives(t64([r[:4] for r in rows]), t64([r[4] for r in rows]))
    want = [acrobot_rhs(*r, book=variant == "book") for r in rows]
    assert got.tolist() == [pytest.approx(w, rel=1e-12, abs=1e-12) for w in want]


def test_acrobot_variants_differ_only_with_theta_dot():
    paper, book = domains.make("acrobot"), domains.make("acrobot", variant="book")
    s = t64([[0.3, 0.0, 0.8, 2.0], [0.3, 2.0, 0.8, 2.0]])
    u = t64([0.5, 0.5])
    dp, db = paper.derivatives(s, u), book.derivatives(s, u)
    assert torch.allclose(dp[0], db[0]) and not torch.allclose(dp[1], db[1])


# --------------------------------------------------------- RK4 vs fine solver
def reference_step(env, state, u, rhs):
    sol = solve_ivp(lambda t, y: rhs(*y, u), (0.0, env.params.dt), state, rtol=1e-12, atol=1e-12)
    return sol.y[:, -1]


@pytest.mark.parametrize(
    ("name", "rhs", "states"),
    [
        ("pendulum", pendulum_rhs, [[0.1, -0.3, 20.0], [1.2, 3.0, -50.0], [-0.7, -4.0, 50.0]]),
        (
            "acrobot",
            acrobot_rhs,
            [
                [0.1, 0.2, -0.3, 0.4, 1.0],
                [2.0, -5.0, 1.0, 12.0, -1.0],
                [-1.0, 8.0, 2.5, -20.0, 0.3],
            ],
        ),
    ],
)
def test_rk4_matches_fine_integration(name, rhs, states):
    """One RK4 step is accurate, sub-steps converge at 4th order to the true flow."""
    errors = []
    for substeps in (1, 2, 4):
        env = domains.make(name, substeps=substeps)
        s, u = t64([r[:-1] for r in states]), t64([r[-1] for r in states])
        got = torch.stack(env.integrate(s, u), dim=1).numpy()
        want = np.array([reference_step(env, r[:-1], r[-1], rhs) for r in states])
        errors.append(np.abs(got - want).max())
    assert errors[0] < 1e-3  # one RK4 step over dt (measured ~2e-4 / ~4e-4)
    assert errors[0] / errors[1] > 10 and errors[1] / errors[2] > 10  # ~2^4 per halving
    assert errors[2] < 1e-5


def test_pendulum_falls_and_rewards():
    env = domains.make("pendulum", noise_std=0.0)
    s = t64([[0.0, 0.0], [1.5, 5.0], [-1.5, -5.0], [0.1, 0.0]])
    ns, r, done = env.step(s, torch.tensor([1, 1, 1, 1]))
    assert done.tolist() == [False, True, True, False]
    assert r.tolist() == [1.0, 0.0, 0.0, 1.0]
    assert ns[1, 0] > math.pi / 2 and ns[2, 0] < -math.pi / 2  # θ is not wrapped
    assert ns[0].tolist() == [0.0, 0.0]  # the upright equilibrium


# ----------------------------------------------------------------- gymnasium
def random_states_and_actions(env, n, seed):
    g = gen(seed)
    return env.sample_uniform(n, g), torch.randint(0, 3, (n,), generator=g)


def test_mountain_car_matches_gymnasium():
    env = domains.make("mountain_car", noise_std=0.0)
    s, a = random_states_and_actions(env, 3000, 0)
    g = gen(1)  # near the left wall, moving left: the inelastic wall
    s[:200, 0] = -1.2 + 0.05 * torch.rand(200, generator=g, dtype=torch.float64)
    s[:200, 1] = -0.07 * torch.rand(200, generator=g, dtype=torch.float64)
    s[200:400, 0] = 0.45 + 0.05 * torch.rand(200, generator=g, dtype=torch.float64)  # the goal
    ns, r, done = env.step(s, a)
    ref = MountainCarEnv()
    ref.reset(seed=0)
    want, want_done = [], []
    for state, action in zip(s.numpy(), a.tolist(), strict=True):
        ref.state = state.copy()
        _, _, terminated, _, _ = ref.step(action)
        want.append(np.asarray(ref.state, dtype=np.float64))
        want_done.append(terminated)
    np.testing.assert_allclose(ns.numpy(), np.array(want), rtol=0, atol=1e-15)
    assert done.tolist() == want_done
    assert r.tolist() == [float(d) for d in want_done]
    assert 0 < sum(want_done) < 3000 and int((ns[:200, 1] == 0).sum()) > 10


@pytest.mark.parametrize(("variant", "book_or_nips"), [("paper", "nips"), ("book", "book")])
def test_acrobot_matches_gymnasium(variant, book_or_nips):
    env = domains.make("acrobot", noise_std=0.0, variant=variant)
    s, a = random_states_and_actions(env, 400, 2)
    ns, r, done = env.step(s, a)
    ref = AcrobotEnv()
    ref.reset(seed=0)
    ref.dt, ref.book_or_nips = env.params.dt, book_or_nips
    for i, (state, action) in enumerate(zip(s.numpy(), a.tolist(), strict=True)):
        th, th_dot, psi, psi_dot = state
        ref.state = np.array([th, psi, th_dot, psi_dot])  # gymnasium's order
        _, reward, terminated, _, _ = ref.step(action)
        g1, g2, g1_dot, g2_dot = ref.state
        np.testing.assert_allclose(ns[i].numpy(), [g1, g1_dot, g2, g2_dot], rtol=0, atol=1e-12)
        assert bool(done[i]) == terminated and float(r[i]) == reward
    assert 0 < int(done.sum()) < 400
    # the clip of the velocities is exercised on these states
    assert bool((ns[:, 3].abs() == 9 * math.pi).any())


# ---------------------------------------------------------------- kinematics
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("lengths", [{}, {"l1": 0.75, "l2": 1.25, "lc1": 0.25, "lc2": 0.625}])
def test_acrobot_pk_kinematics_equals_closed_form(dtype, lengths):
    env = domains.make("acrobot", dtype=dtype, **lengths)
    l1, l2 = env.params.l1, env.params.l2
    s = env.sample_uniform(500, gen(4))
    elbow, tip = env.kinematics(s)
    th, psi = s[:, 0], s[:, 2]
    atol = 1e-12 if dtype == torch.float64 else 1e-5
    assert elbow.dtype == dtype and elbow.shape == tip.shape == (500, 2)
    assert torch.allclose(elbow, torch.stack((l1 * th.sin(), -l1 * th.cos()), 1), atol=atol)
    tip_want = torch.stack(
        (l1 * th.sin() + l2 * (th + psi).sin(), -l1 * th.cos() - l2 * (th + psi).cos()), 1
    )
    assert torch.allclose(tip, tip_want, atol=atol)
    # the hot path's closed form is pk's tip height; the goal test agrees with it
    assert torch.allclose(env.tip_height(s), tip[:, 1], atol=atol)
    close = (tip[:, 1] - l1).abs() < 1e-4
    assert torch.equal(env.is_goal(s)[~close], (tip[:, 1] > l1)[~close])
    com = env.chain.forward_kinematics(s[:, [0, 2]])["link2_com"].get_matrix()[:, 1, 3]
    want = -l1 * th.cos() - env.params.lc2 * (th + psi).cos()
    assert torch.allclose(com, want, atol=atol)


def test_acrobot_goal_and_rewards():
    env = domains.make("acrobot", noise_std=0.0)
    s = t64([[math.pi, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]])  # upright, hanging
    ns, r, done = env.step(s, torch.tensor([1, 1]))
    assert done.tolist() == [True, False] and r.tolist() == [0.0, -1.0]
    assert bool((ns[:, 0].abs() <= math.pi).all())


@pytest.mark.slow  # tens of seconds on a 2-core machine: in the full suite, not the fast one
def test_pendulum_probe_box_holds_recoverable_fast_states():
    """The θ̇ range must hold every recoverable state. A simple bang-bang
    controller u = ±50 N by the sign of θ + k θ̇ already recovers states faster than 6 rad/s
    (noise off); all of them must lie inside the probe box."""
    wide = domains.make("pendulum", noise_std=0.0, theta_dot_max=12.0)
    th = torch.linspace(-1.5, 1.5, 31, dtype=torch.float64)
    om = torch.linspace(-9.0, 9.0, 91, dtype=torch.float64)
    s0 = torch.cartesian_prod(th, om)
    recovered = torch.zeros(len(s0), dtype=torch.bool)
    for k in (0.1, 0.2, 0.3, 0.5):
        s, alive = s0.clone(), torch.ones(len(s0), dtype=torch.bool)
        for _ in range(100):
            # θ̈ has −α cos θ · u: a positive force corrects a positive lean
            u = torch.where(s[:, 0] + k * s[:, 1] > 0, 2, 0)
            s2, _, term = wide.step(s, u, validate=False)
            alive &= ~term
            s = torch.where(alive[:, None], s2, s)
        recovered |= alive & (s[:, 0].abs() < 0.2) & (s[:, 1].abs() < 1.0)
    fastest = float(s0[recovered][:, 1].abs().max())
    assert fastest > 6.0  # the old default box (±6) cut recoverable states off
    assert fastest <= domains.make("pendulum").params.theta_dot_max
