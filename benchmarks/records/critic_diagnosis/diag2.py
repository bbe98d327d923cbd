"""V-hat of the implemented options (box / visited) on the tails test set."""

import sys
import time

import torch

from torchdrcpi.critic import fit_value, visited_targets
from torchdrcpi.episodes import simulate, visited_states
from torchdrcpi.result import load_result

torch.set_num_threads(1)
r = load_result(sys.argv[1])
dom, pol = r.domain, r.policy
G = torch.Generator().manual_seed(777)
A = dom.n_actions
M = 20
HOR = 500


def tails(n):
    p = visited_states(dom, pol, 2 * n, episodes=40, max_steps=HOR, generator=G).states
    first = torch.randint(A, (p.shape[0],), generator=G)
    ep = simulate(dom, pol, p, first_actions=first, max_steps=M, generator=G, final_states=True)
    return ep.final_states[~ep.terminated][:n]


def mc(S, K=16):
    ret = simulate(dom, pol, S.repeat_interleave(K, 0), max_steps=HOR, generator=G).returns.view(
        -1, K
    )
    return ret.mean(1), ret.var(1).mean() / K


T = tails(1000)
y, nv = mc(T)
print(f"tails test n={T.shape[0]} std {y.std():.2f} noise var {nv:.2f}")


def score(V):
    mse = ((V(dom.scale(T)) - y) ** 2).mean()
    return f"rmse {mse.sqrt():5.2f} R2 {1 - (mse - nv) / (y.var() - nv):6.3f}"


sets = {}
for n in (1000, 4000):
    S0 = dom.sample_uniform(n, G)
    ep = simulate(dom, pol, S0, max_steps=HOR, generator=G)
    sets[f"box{n}"] = (S0, ep.returns, ep.transitions)
    f = visited_targets(dom, pol, dom.sample_initial(n, G), max_steps=HOR, every=M, generator=G)
    sets[f"visited{n}"] = (f.states, f.returns, f.transitions)
for name, (S, ret, tr) in sets.items():
    for L, w, rr in ((500, 2.0, 1e-3), (500, 8.0, 1e-5), (1000, 8.0, 1e-5), (1000, 16.0, 1e-6)):
        t0 = time.time()
        V = fit_value(dom.scale(S), ret, landmarks=L, gamma=w, ridge=rr, generator=G)
        print(
            f"{name:12s} targets {S.shape[0]:6d} transitions {tr:8d} L{L} w{w} r{rr:g}: "
            f"{score(V)} ({time.time() - t0:.2f}s)",
            flush=True,
        )
