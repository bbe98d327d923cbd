"""Throughput of the batched torch simulators (env-steps per second).

For each domain, dtype and batch size B, one ``step`` of ``torchdrcpi.domains`` (noise
on, input validation off as in a rollout loop, and on) beside, in the same run, a
plain-numpy vectorised version of the same equations and, for mountain car and
acrobot, gymnasium's single-environment loop. Also pytorch-kinematics' forward
kinematics against the closed-form tip height the acrobot's step uses.

Usage::

    python -m benchmarks.simulators            # ~40 s
    python -m benchmarks.simulators --quick    # ~15 s
    python -m benchmarks.simulators --device cuda
    python -m benchmarks.simulators --threads 0  # torch's default intra-op threads
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable

import numpy as np
import torch

from torchdrcpi import domains

# ------------------------------------------------------------- numpy twins
# The same equations as torchdrcpi.domains, vectorised over a batch in numpy.


def np_pendulum(p, s, u):
    def f(th, thd):
        a = 1.0 / (p.m + p.M)
        sin, cos = np.sin(th), np.cos(th)
        num = p.g * sin - a * p.m * p.l * thd**2 * sin * cos - a * cos * u
        return thd, num / (4 * p.l / 3 - a * p.m * p.l * cos**2)

    th, thd = np_rk4(f, (s[:, 0], s[:, 1]), p.dt)
    fell = np.abs(th) > p.theta_max
    return np.stack((th, thd), 1), (~fell).astype(s.dtype), fell


def np_mountain_car(p, s, u):
    x, v = s[:, 0], s[:, 1]
    v = np.clip(v + (u * p.force - np.cos(3 * x) * p.gravity), -p.v_max, p.v_max)
    x = np.clip(x + v, p.x_min, p.x_max)
    v = np.where((x == p.x_min) & (v < 0), 0.0, v)
    goal = x >= p.goal
    return np.stack((x, v), 1), goal.astype(s.dtype), goal


def np_acrobot(p, s, tau):
    m1, m2, l1, lc1, lc2, I1, I2, g = p.m1, p.m2, p.l1, p.lc1, p.lc2, p.I1, p.I2, p.g

    def f(th, thd, psi, psid):
        d1 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * np.cos(psi)) + I1 + I2
        d2 = m2 * (lc2**2 + l1 * lc2 * np.cos(psi)) + I2
        phi2 = m2 * lc2 * g * np.cos(th + psi - math.pi / 2)
        phi1 = (
            -m2 * l1 * lc2 * psid**2 * np.sin(psi)
            - 2 * m2 * l1 * lc2 * psid * thd * np.sin(psi)
            + (m1 * lc1 + m2 * l1) * g * np.cos(th - math.pi / 2)
            + phi2
        )
        psidd = (tau + d2 / d1 * phi1 - phi2) / (m2 * lc2**2 + I2 - d2**2 / d1)
        return thd, -(d2 * psidd + phi1) / d1, psid, psidd

    th, thd, psi, psid = np_rk4(f, tuple(s.T), p.dt)
    th = np.remainder(th + math.pi, 2 * math.pi) - math.pi
    psi = np.remainder(psi + math.pi, 2 * math.pi) - math.pi
    thd, psid = np.clip(thd, -p.max_vel1, p.max_vel1), np.clip(psid, -p.max_vel2, p.max_vel2)
    goal = -p.l1 * np.cos(th) - p.l2 * np.cos(th + psi) > p.l1
    return np.stack((th, thd, psi, psid), 1), goal.astype(s.dtype) - 1, goal


def np_rk4(f, y, h):
    k1 = f(*y)
    k2 = f(*(a + 0.5 * h * b for a, b in zip(y, k1, strict=True)))
    k3 = f(*(a + 0.5 * h * b for a, b in zip(y, k2, strict=True)))
    k4 = f(*(a + h * b for a, b in zip(y, k3, strict=True)))
    return tuple(
        a + h / 6 * (b1 + 2 * b2 + 2 * b3 + b4)
        for a, b1, b2, b3, b4 in zip(y, k1, k2, k3, k4, strict=True)
    )


NUMPY = {"pendulum": np_pendulum, "mountain_car": np_mountain_car, "acrobot": np_acrobot}


# ------------------------------------------------------------------ timing
def rate(fn: Callable[[], object], batch: int, budget: float, sync: Callable = lambda: None):
    """Env-steps per second of ``fn`` (one call = ``batch`` steps).

    Best of 5 rounds: the minimum filters out other processes' load on a shared machine.
    """
    fn()
    sync()
    t0, calls = time.perf_counter(), 0
    while time.perf_counter() - t0 < budget / 6:  # calibrate one round's length
        fn()
        calls += 1
    sync()
    per_round = max(1, calls)
    best = math.inf
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(per_round):
            fn()
        sync()
        best = min(best, (time.perf_counter() - t0) / per_round)
    return batch / best


def bench_torch(name, dtype, batch, budget, device, validate):
    env = domains.make(name, dtype=dtype, device=device)
    g = torch.Generator(device=device).manual_seed(0)
    s = env.sample_uniform(batch, g)
    a = torch.randint(0, env.n_actions, (batch,), generator=g, device=device)
    sync = torch.cuda.synchronize if env.device.type == "cuda" else (lambda: None)
    return rate(lambda: env.step(s, a, g, validate=validate), batch, budget, sync)


def bench_numpy(name, dtype, batch, budget):
    env = domains.make(name, dtype=dtype)
    p, f = env.params, NUMPY[name]
    rng = np.random.default_rng(0)
    s = env.sample_uniform(batch, torch.Generator().manual_seed(0)).numpy()
    values = env.actions.numpy()
    a = rng.integers(0, 3, batch)
    np_dtype = s.dtype

    def step():
        u = values[a] + p.noise_std * rng.standard_normal(batch, dtype=np_dtype)
        return f(p, s, u)

    return rate(step, batch, budget)


def bench_gymnasium(name, budget):
    import gymnasium as gym

    if name == "mountain_car":
        env = gym.make("MountainCar-v0").unwrapped
    else:
        env = gym.make("Acrobot-v1").unwrapped
        env.dt, env.book_or_nips = 0.05, "nips"
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 3, 100_000).tolist()
    it = iter(actions * 100)

    def step():
        _, _, terminated, _, _ = env.step(next(it))
        if terminated:
            env.reset()

    return rate(step, 1, budget)


def bench_kinematics(batch, budget):
    env = domains.make("acrobot")
    s = env.sample_uniform(batch, torch.Generator().manual_seed(0))
    env.kinematics(s)  # build the chain outside the timing
    pk_rate = rate(lambda: env.kinematics(s), batch, budget)
    cf_rate = rate(lambda: env.tip_height(s), batch, budget)
    return pk_rate, cf_rate


# -------------------------------------------------------------------- main
def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter timings (~15 s)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch intra-op threads (default 1, like numpy; 0 = torch's default). On a "
        "shared machine several threads oversubscribe the cores and run far slower.",
    )
    ap.add_argument("--domains", nargs="*", default=domains.available())
    args = ap.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    budget = 0.08 if args.quick else 0.3
    sizes = [100, 1_000, 10_000, 100_000]
    print(
        f"torch {torch.__version__}, numpy {np.__version__}, device {args.device}, "
        f"{torch.get_num_threads()} torch threads; env-steps/s (best of 5)"
    )
    gym_rates = {n: bench_gymnasium(n, budget) for n in args.domains if n != "pendulum"}
    head = (
        f"{'domain':<13} {'dtype':<8} {'B':>7} {'torch':>11} {'torch+chk':>11} "
        f"{'numpy':>11} {'torch/np':>8} {'torch/gym':>9}"
    )
    print(head)
    print("-" * len(head))
    for name in args.domains:
        for dtype in (torch.float32, torch.float64):
            for batch in sizes:
                t = bench_torch(name, dtype, batch, budget, args.device, validate=False)
                tc = bench_torch(name, dtype, batch, budget, args.device, validate=True)
                n = bench_numpy(name, dtype, batch, budget)
                gy = f"{t / gym_rates[name]:9.0f}" if name in gym_rates else f"{'-':>9}"
                print(
                    f"{name:<13} {str(dtype)[6:]:<8} {batch:>7} {t:11.3g} {tc:11.3g} "
                    f"{n:11.3g} {t / n:8.2f} {gy}"
                )
    for name, r in gym_rates.items():
        print(f"gymnasium single-env loop, {name}: {r:.3g} steps/s")
    if "acrobot" in args.domains:
        for batch in (1_000, 100_000):
            pk_rate, cf_rate = bench_kinematics(batch, budget)
            print(
                f"acrobot tip height, B={batch}: pytorch-kinematics FK {pk_rate:.3g} states/s, "
                f"closed form {cf_rate:.3g} states/s ({cf_rate / pk_rate:.0f}x)"
            )


if __name__ == "__main__":
    main()
