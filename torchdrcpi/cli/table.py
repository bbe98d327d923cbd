"""``torchdrcpi table``: Table I, many seeded RCPI and DRCPI runs, aggregated."""

from __future__ import annotations

import argparse
import sys

from torchdrcpi import domains
from torchdrcpi._io import atomic_write, check_output_path
from torchdrcpi.cli._common import (
    EXPECTED_ERRORS,
    SET_EPILOG,
    add_command,
    add_recipe_option,
    add_set_option,
    in_typed_words,
    output_failed,
    parse_set,
)
from torchdrcpi.svm.kernels import KERNELS

__all__ = ["add_parser", "run"]


def add_parser(sub, names: list[str]) -> None:
    """The ``table`` subcommand.

    Parameters
    ----------
    sub : argparse subparsers action
        Where to add it.
    names : list of str
        The domains' names.
    """
    p_table = add_command(
        sub,
        "table",
        run,
        "reproduce Table I: many seeded RCPI and DRCPI runs, aggregated",
        description="Run RCPI and DRCPI for every domain, kernel and seed, and print Table "
        "I. The full table (--runs 10) takes about an hour on a 2-core CPU with 2 workers; "
        "--dry-run prints the plan and its estimated time without running anything.",
        epilog=SET_EPILOG,
    )
    p_table.add_argument(
        "--domain", choices=(*names, "all"), default="all", help="one domain, or all"
    )
    p_table.add_argument(
        "--kernel", choices=(*KERNELS, "all"), default="all", help="one kernel, or both"
    )
    p_table.add_argument("--runs", type=int, default=10, help="seeds per algorithm")
    p_table.add_argument("--seed", type=int, default=0, help="first seed")
    p_table.add_argument("--workers", type=int, default=1, help="worker processes")
    p_table.add_argument(
        "--executor",
        choices=("local", "ray"),
        default="local",
        help="local worker processes, or one Ray task per run (needs the ray extra; "
        "see docs/cluster.md)",
    )
    p_table.add_argument(
        "--address",
        default=None,
        help="Ray cluster to join: auto, HOST:PORT or ray://HOST:PORT "
        "(default: a local Ray instance)",
    )
    p_table.add_argument(
        "--records",
        metavar="FILE",
        default="torchdrcpi_runs.jsonl",
        help="JSON-lines file of finished runs; rerunning resumes from it",
    )
    p_table.add_argument(
        "--json", metavar="FILE", help="write the aggregated table as JSON (default: not written)"
    )
    p_table.add_argument(
        "--markdown", metavar="FILE", help="write the table as markdown (default: not written)"
    )
    add_recipe_option(p_table)
    add_set_option(
        p_table, "override a parameter of every run; repeatable; the names: torchdrcpi params"
    )
    p_table.add_argument(
        "--dry-run",
        action="store_true",
        help="print the runs to do and their estimated time, then exit without running",
    )
    p_table.add_argument("--quiet", action="store_true", help="no per-run progress")


def _dry_run(args: argparse.Namespace, names: list[str], kernels: list[str], params: dict) -> int:
    """``table --dry-run``: the plan and its time, with at most one run per CPU core at once
    (local workers beyond the cores share them: no faster than one per core)."""
    from torchdrcpi import _validate as v
    from torchdrcpi import experiments
    from torchdrcpi.threads import max_threads

    jobs = experiments.make_jobs(names, kernels, args.runs, args.seed)
    workers = v.positive_int(args.workers, "--workers", high=None)
    cores = max_threads()
    at_once = min(workers, cores) if args.executor == "local" else workers
    with in_typed_words(params):  # plan checks the parameters as the sweep does
        experiments.plan(  # the sweep's checks, with the workers asked for
            jobs,
            params=params,
            workers=workers,
            records_path=args.records,
            executor=args.executor,
            address=args.address,
        )
        rows, seconds = experiments.plan(
            jobs,
            params=params,
            workers=at_once,
            records_path=args.records,
            executor=args.executor,
            address=args.address,
        )
    print(experiments.format_plan(rows, seconds, at_once), end="")
    if at_once < workers:
        print(
            f"--workers {workers} on {cores} CPU core{'s' if cores != 1 else ''}: the estimate "
            f"runs at most {cores} at once (more workers share the cores, no faster)"
        )
    given = sorted(k for k in params if k != "recipe")
    if given:
        print(
            f"the times are those of the default settings; --set {', '.join(given)} may "
            "make each run faster or slower"
        )
    return 0


def run(args: argparse.Namespace) -> int:
    """``torchdrcpi table``: plan or run the sweep, print the table, write its files.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    int
        0; 1 when runs failed; 2 when Ray is missing or an output could not be written.
    """
    from torchdrcpi import experiments

    # "all": the paper's Table I domains (the cart-pole is gymnasium's, not the paper's)
    paper = [n for n in domains.available() if n != "cartpole"]
    names = paper if args.domain == "all" else [args.domain]
    kernels = list(KERNELS) if args.kernel == "all" else [args.kernel]
    if args.executor == "ray" and not experiments.ray_available():
        hint = experiments.RAY_INSTALL_HINT
        print(f"torchdrcpi: error: --executor ray needs Ray: {hint}", file=sys.stderr)
        return 2
    own = {
        "seed": "--seed",
        "progress": "--quiet",
        "domain": "--domain",
        "kernel": "--kernel",
        "recipe": "--recipe",
    }
    params = parse_set(args.set, own)
    if args.recipe != "library":
        params["recipe"] = args.recipe
    # Checked before the plan as before the sweep (an empty path is refused).
    if args.records is not None:
        check_output_path(args.records, "--records")
    if args.dry_run:
        return _dry_run(args, names, kernels, params)
    # Every output is checked before the sweep, not after it.
    for option, path in (("--json", args.json), ("--markdown", args.markdown)):
        if path is not None:
            check_output_path(path, option)
    # The sweep checks the parameters (once) before anything runs.
    with in_typed_words(params):
        rows, config, records = experiments.table(
            names,
            kernels,
            args.runs,
            seed=args.seed,
            params=params,
            workers=args.workers,
            records_path=args.records,
            progress=not args.quiet,
            executor=args.executor,
            address=args.address,
        )
    markdown = experiments.to_markdown(rows)
    print(markdown, end="")
    failed = [r for r in records if r["status"] != "ok"]
    for r in failed:
        print(f"FAILED {r['domain']} {r['kernel']} {r['algorithm']} seed {r['seed']}: {r['error']}")
    status = 1 if failed else 0
    outputs = (
        ("--json", args.json, lambda: experiments.to_json(rows, config)),
        ("--markdown", args.markdown, lambda: markdown),
    )
    for option, path, text in outputs:
        if path is not None:
            try:
                atomic_write(path, text(), option)
            except EXPECTED_ERRORS as exc:
                output_failed(f"{option} output", path, exc)
                status = 2
    return status
