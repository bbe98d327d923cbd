import time

import torch

import torchdrcpi

torch.set_num_threads(1)
t = time.perf_counter()
r = torchdrcpi.fit("Acrobot-v1", seed=100, progress=False, critic=True, critic_steps=20)
r.save("pol_m20_s100.pt")
print("done", time.perf_counter() - t, r.iterations)
