"""Rollout efficiency of DRCPI: fixed K vs adaptive allocation, CRN, recovery attempts.

Runs DRCPI (RBF) on the chosen domains and seeds for each variant and appends one JSON line
per run to ``--records`` (resumable: runs already recorded are skipped). Besides the
library's own evaluation (100 noisy episodes from D, 3000 steps), every mountain-car policy
is also evaluated noise-free from 100 starts evenly spaced over D (x ∈ [−0.6, −0.4],
ẋ = 0) in the library's simulator with ``noise_std=0``.

Usage::

    python -m benchmarks.rollout_efficiency --domains pendulum mountain_car acrobot \\
        --seeds 0-9 --variants paper adaptive --records docs/results/rollout_efficiency.jsonl
    python -m benchmarks.rollout_efficiency --records docs/results/rollout_efficiency.jsonl \\
        --report

"Simulation steps" are rollout transitions (the generative-model work), as in Table I.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import torch

import torchdrcpi
from benchmarks._common import RECORDS, append_row, parse_seeds, read_rows
from torchdrcpi import domains

VARIANTS = {
    "paper": {},
    "crn": {"crn": True},
    "adaptive": {"rollouts": "adaptive"},
    "adaptive+crn": {"rollouts": "adaptive", "crn": True},
    "recovery": {"recovery_attempts": 1},
    "adaptive+crn+recovery": {"rollouts": "adaptive", "crn": True, "recovery_attempts": 1},
}


def noise_free_success(policy, n: int = 100) -> float:
    """Fraction of noise-free mountain-car episodes from evenly spaced starts that exit."""
    mc = domains.make("mountain_car", noise_std=0.0)
    x = torch.linspace(-0.6, -0.4, n, dtype=torch.float64)
    starts = torch.stack([x, torch.zeros_like(x)], 1)
    from torchdrcpi.episodes import simulate

    ep = simulate(mc, policy, starts, max_steps=3000)
    return float((ep.terminated & (ep.lengths < 3000)).double().mean())


def run(domain: str, seed: int, variant: str, params: dict) -> dict:
    t0 = time.perf_counter()
    r = torchdrcpi.fit(domain, seed=seed, progress=False, threads=1, **params)
    rec = {
        "domain": domain,
        "seed": seed,
        "variant": variant,
        "params": params,
        "simulation_steps": r.simulation_steps,
        "rollouts": r.rollouts,
        "attempts": r.attempts,
        "iterations": r.iterations,
        "success": r.evaluation.success_rate,
        "return": r.evaluation.mean_return,
        "time_s": time.perf_counter() - t0,
        "probe_kinds": [h.probe_kind for h in r.history],
    }
    if domain == "mountain_car":
        rec["noise_free_success"] = noise_free_success(r.policy)
    return rec


def report(path: str) -> str:
    recs = read_rows(path)
    rows: dict = {}
    for r in recs:
        rows.setdefault((r["domain"], r["variant"]), []).append(r)
    base = {d: {r["seed"]: r for r in v} for (d, var), v in rows.items() if var == "paper"}
    out = [
        "| Domain | Variant | Seeds | Simulation steps | × paper (same seeds) | Rollouts | "
        "Success | Min success | Noise-free success |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    order = list(VARIANTS)
    for (d, var), v in sorted(rows.items(), key=lambda kv: (kv[0][0], order.index(kv[0][1]))):
        v = sorted(v, key=lambda r: r["seed"])
        seeds = [r["seed"] for r in v]
        steps = sum(r["simulation_steps"] for r in v) / len(v)
        same = [s for s in seeds if s in base.get(d, {})]
        ratio = (
            sum(next(r for r in v if r["seed"] == s)["simulation_steps"] for s in same)
            / sum(base[d][s]["simulation_steps"] for s in same)
            if same
            else float("nan")
        )
        succ = [r["success"] for r in v]
        nf = [r["noise_free_success"] for r in v if "noise_free_success" in r]
        out.append(
            f"| {d} | {var} | {seeds[0]}–{seeds[-1]} ({len(v)}) | {steps:,.0f} | {ratio:.2f} | "
            f"{sum(r['rollouts'] for r in v) / len(v):,.0f} | {100 * sum(succ) / len(v):.1f}% | "
            f"{100 * min(succ):.0f}% | "
            + (f"{100 * sum(nf) / len(nf):.1f}% (min {100 * min(nf):.0f}%)" if nf else "—")
            + " |"
        )
    return "\n".join(out)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--domains", nargs="+", default=["pendulum", "mountain_car", "acrobot"])
    p.add_argument("--seeds", default="0-2")
    p.add_argument("--variants", nargs="+", default=["paper", "adaptive+crn"])
    p.add_argument("--records", default=str(RECORDS / "rollout_efficiency.jsonl"))
    p.add_argument("--report", action="store_true", help="print the table of the records")
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    if a.report:
        print(report(a.records))
        return
    done = {(r["domain"], r["seed"], r["variant"]) for r in read_rows(a.records)}
    for d in a.domains:
        for var in a.variants:
            for s in parse_seeds(a.seeds):
                if (d, s, var) in done:
                    continue
                rec = run(d, s, var, VARIANTS[var])
                append_row(a.records, rec)
                print(
                    json.dumps({k: v for k, v in rec.items() if k != "probe_kinds"}),
                    file=sys.stderr,
                    flush=True,
                )


if __name__ == "__main__":
    main()
