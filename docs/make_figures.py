"""Regenerate the figures of docs/results.md (Figures 1–2, acrobot slices, learning curves)
and the acrobot page's arm swinging up (docs/_static/acrobot_swing.png).

Run: ``python docs/make_figures.py [--records docs/results/runs.jsonl]`` (a few minutes).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import torchdrcpi
from torchdrcpi import experiments, plotting

OUT = Path(__file__).with_name("results")
STATIC = Path(__file__).with_name("_static")
# Two panels per row: each map and its title stay legible at the docs' page width.
COLUMNS = 2


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--records", default=str(OUT / "runs.jsonl"))
    args = parser.parse_args()
    OUT.mkdir(exist_ok=True)
    for domain in ("pendulum", "mountain_car"):
        for algorithm in ("drcpi", "rcpi"):
            r = torchdrcpi.fit(domain, algorithm=algorithm, seed=0, progress=False)
            r.plot(OUT / f"{domain}_{algorithm}_iterations.png", columns=COLUMNS)
            print(domain, algorithm, r.iterations, "iterations")
    r = torchdrcpi.fit("acrobot", seed=0, progress=False)
    plotting.plot_policy_slices(
        r.policy, r.domain, path=OUT / "acrobot_drcpi_slices.png", probes=r.history[-1].probe_states
    )
    r.plot(OUT / "acrobot_drcpi_iterations.png", columns=COLUMNS)
    # reset seed 1: the shortest of this policy's episodes from seeds 0-5 (1018 steps),
    # so that eight frames show the whole swing-up
    r.plot_arm(STATIC / "acrobot_swing.png", seed=1)
    records = experiments.read_records(args.records)
    for domain in ("pendulum", "mountain_car", "acrobot"):
        if any(x["domain"] == domain and x.get("status") == "ok" for x in records):
            plotting.plot_learning_curves(
                records, OUT / f"{domain}_rbf_curves.png", domain=domain, kernel="rbf"
            )


if __name__ == "__main__":
    main()
