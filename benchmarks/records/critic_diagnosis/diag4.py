"""Targets for pi_0 (the random grid policy): how much signal each option carries."""

import torch

from torchdrcpi.critic import visited_targets
from torchdrcpi.episodes import simulate
from torchdrcpi.policies import RandomGridPolicy
from torchdrcpi.result import load_result

torch.set_num_threads(1)
r = load_result("pol_m20_s100.pt")
dom = r.domain
for seed in (1, 2):
    pol = RandomGridPolicy(dom, seed, 10)
    G = torch.Generator().manual_seed(seed)
    f = visited_targets(dom, pol, dom.sample_initial(1000, G), max_steps=500, every=20, generator=G)
    ep = simulate(dom, pol, dom.sample_uniform(1000, G), max_steps=500, generator=G)
    epd = simulate(dom, pol, dom.sample_initial(200, G), max_steps=500, generator=G)
    print(
        f"pi0 seed {seed}: from D success {epd.terminated.float().mean():.2f}; "
        f"visited targets n={f.returns.numel()} mean {f.returns.mean():.2f} "
        f"std {f.returns.std():.2f}; box targets mean {ep.returns.mean():.2f} "
        f"std {ep.returns.std():.2f} mean length {ep.lengths.float().mean():.1f}"
    )
