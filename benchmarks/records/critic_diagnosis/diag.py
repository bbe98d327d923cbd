"""V-hat quality for a fitted Acrobot-v1 policy, per training-target option."""

import sys
import time

import torch

from torchdrcpi.critic import fit_value
from torchdrcpi.episodes import simulate, visited_states
from torchdrcpi.result import load_result

torch.set_num_threads(1)
r = load_result(sys.argv[1])
dom, pol = r.domain, r.policy
g = dom.gamma
G = torch.Generator().manual_seed(12345)
A = dom.n_actions
M = 20
HOR = 500


def traj(states, first=None, T=HOR):
    """states [T+1,N,d], rewards [T,N] (0 after the end), alive-before [T,N]"""
    s = states.clone()
    N = s.shape[0]
    alive = torch.ones(N, dtype=torch.bool)
    S = [s.clone()]
    R = []
    AL = []
    for t in range(T):
        a = pol(s) if (first is None or t > 0) else first
        s2, rew, term = dom.step(s, a, G, validate=False)
        R.append(torch.where(alive, rew, torch.zeros_like(rew)))
        AL.append(alive.clone())
        s = torch.where(alive[:, None], s2, s)
        alive = alive & ~term
        S.append(s.clone())
        if not alive.any():
            break
    return torch.stack(S), torch.stack(R), torch.stack(AL), alive


def rtg(R):
    """discounted return-to-go at each t: [T+1,N]"""
    T = R.shape[0]
    out = torch.zeros(T + 1, R.shape[1], dtype=R.dtype)
    for t in range(T - 1, -1, -1):
        out[t] = R[t] + g * out[t + 1]
    return out


def probes(n):
    return visited_states(dom, pol, n, episodes=max(10, n // 50), max_steps=500, generator=G).states


def tails(n):
    """s_m of rollouts from probe states (random first action), non-terminal."""
    p = probes(2 * n)
    first = torch.randint(A, (p.shape[0],), generator=G)
    S, _, _, alive = traj(p, first, T=M)
    return S[-1][alive][:n]  # alive after M steps


def mc(states, K=16):
    rep = states.repeat_interleave(K, 0)
    ep = simulate(dom, pol, rep, max_steps=HOR, generator=G)
    ret = ep.returns.view(-1, K)
    return ret.mean(1), ret.var(1) / K


t0 = time.time()
U = dom.sample_uniform(800, G)
Q = tails(800)
P = probes(800)
tests = {}
for name, S in (("uniform", U), ("tails", Q), ("probes", P)):
    m, nv = mc(S)
    tests[name] = (S, m, nv)
    print(
        f"test {name}: n={S.shape[0]} mean V {m.mean():.2f} std {m.std():.2f} "
        f"MC-noise var {nv.mean():.3f}",
        flush=True,
    )
print("mc done", time.time() - t0, flush=True)


def feat_raw(S):
    return dom.scale(S)


def feat_sc(S):
    z = dom.scale(S)
    th, ps = S[:, 0], S[:, 2]
    return torch.stack(
        (torch.cos(th), torch.sin(th), z[:, 1], torch.cos(ps), torch.sin(ps), z[:, 3]), 1
    )


def train_starts(n, from_="uniform", visits=False):
    S0 = dom.sample_uniform(n, G) if from_ == "uniform" else probes(n)
    S, R, AL, _ = traj(S0)
    if not visits:
        return S0, rtg(R)[0]
    Gt = rtg(R)
    T = R.shape[0]
    keep = AL & (torch.arange(T)[:, None] <= HOR - 250)
    return S[:T][keep], Gt[:T][keep]


def train_tails(n):
    p = probes(n)
    first = torch.randint(A, (p.shape[0],), generator=G)
    S, R, AL, _ = traj(p, first)
    Gt = rtg(R)
    ok = AL[M] if R.shape[0] > M else torch.zeros(p.shape[0], dtype=torch.bool)
    return S[M][ok], Gt[M][ok]


def score(V, feat):
    out = []
    for name, (S, m, nv) in tests.items():
        pred = V(feat(S))
        mse = ((pred - m) ** 2).mean()
        r2 = 1 - (mse - nv.mean()) / (m.var() - nv.mean())
        out.append(f"{name}: rmse {mse.sqrt():5.2f} R2 {r2:6.3f}")
    return " | ".join(out)


trainsets = {
    "starts1000": train_starts(1000),
    "starts4000": train_starts(4000),
    "starts1000+visits": train_starts(1000, visits=True),
    "probes1000": train_starts(1000, "probes"),
    "probes1000+visits": train_starts(1000, "probes", visits=True),
    "tails1000": train_tails(1000),
    "tails4000": train_tails(4000),
}
print("train sets done", time.time() - t0, flush=True)
for tname, (S, y) in trainsets.items():
    for fname, feat in (("raw", feat_raw), ("sincos", feat_sc)):
        for L, w, ridge in (
            (500, 2.0, 1e-3),
            (500, 8.0, 1e-5),
            (1000, 4.0, 1e-5),
            (1000, 16.0, 1e-6),
        ):
            if S.shape[0] > 30000:
                idx = torch.randperm(S.shape[0], generator=G)[:30000]
                S2, y2 = S[idx], y[idx]
            else:
                S2, y2 = S, y
            V = fit_value(feat(S2), y2, landmarks=L, gamma=w, ridge=ridge, generator=G)
            print(
                f"{tname:18s} n={S2.shape[0]:6d} {fname:6s} L{L} w{w} r{ridge:g}: {score(V, feat)}",
                flush=True,
            )
print("total", time.time() - t0)
