"""Q-hat at probe states: critic (box / visited targets) vs H=100 rollouts vs long-MC truth."""

import sys
import time

import torch

from torchdrcpi.critic import Truncation, fit_value, visited_targets
from torchdrcpi.episodes import simulate, visited_states
from torchdrcpi.result import load_result
from torchdrcpi.rollouts import estimate_q_many

torch.set_num_threads(1)
r = load_result(sys.argv[1])
dom, pol = r.domain, r.policy
G = torch.Generator().manual_seed(99)
HOR = 500
M = int(sys.argv[2]) if len(sys.argv) > 2 else 20
P = visited_states(dom, pol, 300, episodes=30, max_steps=HOR, generator=G).states
t0 = time.time()
truth = estimate_q_many(dom, pol, [P], 64, HOR, [G])[0].q  # [n, A]
print("truth", time.time() - t0, flush=True)
best = truth.max(1).values
gap = best - truth.topk(2, 1).values[:, 1]


def report(name, q):
    pick = q.argmax(1)
    regret = best - truth.gather(1, pick[:, None])[:, 0]
    big = gap > 1.0
    agree = (pick == truth.argmax(1))[big].float().mean()
    print(
        f"{name:28s} mean regret {regret.mean():.3f}  argmax agrees {agree:.3f} "
        f"(gap>1: {int(big.sum())})  mean bias {(q - truth).mean():+.2f}",
        flush=True,
    )


report("full H=100 K=50", estimate_q_many(dom, pol, [P], 50, 100, [G])[0].q)
report("full H=500 K=50", estimate_q_many(dom, pol, [P], 50, HOR, [G])[0].q)
S0 = dom.sample_uniform(1000, G)
ep = simulate(dom, pol, S0, max_steps=HOR, generator=G)
f = visited_targets(dom, pol, dom.sample_initial(1000, G), max_steps=HOR, every=M, generator=G)
V = {
    "box L500 w2": fit_value(
        dom.scale(S0), ep.returns, landmarks=500, gamma=2.0, ridge=1e-3, generator=G
    ),
    "visited L500 w2": fit_value(
        dom.scale(f.states), f.returns, landmarks=500, gamma=2.0, ridge=1e-3, generator=G
    ),
    "visited L1000 w8": fit_value(
        dom.scale(f.states), f.returns, landmarks=1000, gamma=8.0, ridge=1e-5, generator=G
    ),
    "zero": lambda z: torch.zeros(z.shape[0], dtype=z.dtype),
}
for name, val in V.items():
    report(
        f"critic m{M} {name}",
        estimate_q_many(dom, pol, [P], 50, 100, [G], truncation=Truncation(val, M))[0].q,
    )
# the oracle: a critic that is the truth itself (MC of V at s_m) is too costly; instead m=H
print("total", time.time() - t0)
