"""Command line: ``torchdrcpi fit DOMAIN ...`` and ``torchdrcpi domains``."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from torchdrcpi import domains
from torchdrcpi._io import atomic_write, check_output_path
from torchdrcpi.domains import gym_ids

# fit() keywords that have their own option: --set must not give them a second time.
_OWN_OPTIONS = {
    "algorithm": "--algorithm",
    "kernel": "--kernel",
    "seed": "--seed",
    "device": "--device",
    "dtype": "--dtype",
    "progress": "--quiet",
    "domain": "the DOMAIN argument",
}
# The errors a bad command line, a bad file or a failing output produce: reported in one
# line with exit code 2, never as a traceback.
_EXPECTED_ERRORS = (ValueError, TypeError, OSError)


def _build_parser() -> argparse.ArgumentParser:
    names = domains.available()
    parser = argparse.ArgumentParser(
        prog="torchdrcpi",
        description=(
            "Classification-based rollout policy iteration (RCPI) and directed exploration "
            f"(DRCPI) with kernel SVM policies. Domains: {', '.join(names)}."
        ),
    )
    from torchdrcpi import __version__

    parser.add_argument("--version", action="version", version=f"torchdrcpi {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p_domains = sub.add_parser("domains", help="list the domains and their parameters")
    p_domains.set_defaults(handler=_cmd_domains)

    p_fit = sub.add_parser("fit", help="learn a policy on a domain and print a summary")
    p_fit.add_argument("domain", choices=names + gym_ids.ids())  # a name or a gymnasium id
    p_fit.add_argument("--algorithm", choices=("drcpi", "rcpi"), default="drcpi")
    p_fit.add_argument("--kernel", choices=("rbf", "poly"), default="rbf")
    p_fit.add_argument("--seed", type=int, default=0)
    p_fit.add_argument("--device", default=None, help="torch device, e.g. cpu or cuda")
    p_fit.add_argument("--dtype", choices=("float64", "float32"), default="float64")
    p_fit.add_argument("--save", metavar="FILE", help="write the final policy to FILE")
    p_fit.add_argument(
        "--plot", metavar="FILE.png", help="draw the policy map per iteration (Figures 1-2)"
    )
    p_fit.add_argument(
        "--set",
        metavar="NAME=VALUE",
        action="append",
        default=[],
        help="override a parameter (e.g. --set K=20 --set dominance=statistical); repeatable",
    )
    p_fit.add_argument(
        "--domain-param",
        metavar="NAME=VALUE",
        action="append",
        default=[],
        help="set a parameter of the simulator (e.g. --domain-param noise_std=0.0); "
        "see `torchdrcpi domains`; repeatable",
    )
    p_fit.add_argument("--quiet", action="store_true", help="no per-attempt progress lines")
    p_fit.set_defaults(handler=_cmd_fit)

    p_table = sub.add_parser(
        "table", help="reproduce Table I: many seeded RCPI and DRCPI runs, aggregated"
    )
    p_table.add_argument("--domain", choices=(*names, "all"), default="all")
    p_table.add_argument("--kernel", choices=("rbf", "poly", "all"), default="all")
    p_table.add_argument("--runs", type=int, default=10, help="seeds per algorithm (default 10)")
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
        help="JSON-lines file of finished runs; rerunning resumes from it "
        "(default: torchdrcpi_runs.jsonl)",
    )
    p_table.add_argument("--json", metavar="FILE", help="write the aggregated table as JSON")
    p_table.add_argument("--markdown", metavar="FILE", help="write the table as markdown")
    p_table.add_argument("--set", metavar="NAME=VALUE", action="append", default=[])
    p_table.add_argument("--quiet", action="store_true", help="no per-run progress lines")
    p_table.set_defaults(handler=_cmd_table)
    return parser


def _parse_value(text: str):
    if text.lower() in ("true", "false"):  # e.g. --set crn=false
        return text.lower() == "true"
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return text


def _cmd_domains(args: argparse.Namespace) -> int:
    for name in domains.available():
        d = domains.make(name)
        print(f"{name}: state ({', '.join(d.state_names)}), actions {list(d.action_names)}")
        print(f"  {d.params}")
    return 0


def _parse_set(items: list[str], own: dict[str, str] | None = None) -> dict:
    own = _OWN_OPTIONS if own is None else own
    params = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise ValueError(f"--set expects NAME=VALUE, got {item!r}")
        if name in own:
            raise ValueError(f"--set {name}=...: use {own[name]} instead")
        params[name] = _parse_value(value)
    return params


def _output_failed(what: str, path: str, exc: BaseException) -> None:
    print(f"torchdrcpi: error: could not write {what} {path!r}: {exc}", file=sys.stderr)


def _cmd_fit(args: argparse.Namespace) -> int:
    from torchdrcpi.api import fit

    params = _parse_set(args.set)
    domain_params = _parse_set(args.domain_param) or None
    # Every output is checked before the (long) training, not after it.
    if args.save:
        check_output_path(args.save, "--save")
    if args.plot:
        check_output_path(args.plot, "--plot")
    result = fit(
        args.domain,
        algorithm=args.algorithm,
        kernel=args.kernel,
        seed=args.seed,
        device=args.device,
        dtype=args.dtype,
        progress=not args.quiet,
        domain_params=domain_params,
        **params,
    )
    if args.quiet:
        print(result.summary())
    _warn_if_poor(result)
    status = 0
    # One failing output does not cost the others: each is tried, failures are reported.
    if args.save:
        try:  # every policy fit returns can be saved (π0 too)
            result.policy.save(args.save)
            print(f"policy written to {args.save}")
        except _EXPECTED_ERRORS as exc:
            _output_failed("the policy to", args.save, exc)
            status = 2
    if args.plot:
        try:
            result.plot(args.plot)
            print(f"figure written to {args.plot}")
        except Exception as exc:  # matplotlib raises many types (missing extra, bad format)
            _output_failed("the figure to", args.plot, exc)
            status = 2
    return status


POOR_SUCCESS = 0.5


def _warn_if_poor(result) -> None:
    """A warning on stderr when the final policy succeeds in under half of its episodes."""
    rate = result.evaluation.success_rate
    if rate >= POOR_SUCCESS:
        return
    what = "the random initial policy" if result.iterations == 0 else "the final policy"
    print(
        f"torchdrcpi: warning: {what} succeeds in only {100 * rate:.0f}% of "
        f"{result.evaluation.episodes} episodes; try another --seed, more rollouts "
        "(--set K=...), or the domain's defaults",
        file=sys.stderr,
    )


def _cmd_table(args: argparse.Namespace) -> int:
    from torchdrcpi import experiments

    # "all": the paper's Table I domains (the cart-pole is gymnasium's, not the paper's)
    paper = [n for n in domains.available() if n != "cartpole"]
    names = paper if args.domain == "all" else [args.domain]
    kernels = ["rbf", "poly"] if args.kernel == "all" else [args.kernel]
    if args.executor == "ray" and not experiments.ray_available():
        hint = experiments.RAY_INSTALL_HINT
        print(f"torchdrcpi: error: --executor ray needs Ray: {hint}", file=sys.stderr)
        return 2
    own = {"seed": "--seed", "progress": "--quiet", "domain": "--domain", "kernel": "--kernel"}
    params = _parse_set(args.set, own)
    # Every output is checked before the sweep, not after it.
    if args.records:
        check_output_path(args.records, "--records")
    for option, path in (("--json", args.json), ("--markdown", args.markdown)):
        if path:
            check_output_path(path, option)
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
        if path:
            try:
                atomic_write(path, text(), option)
            except _EXPECTED_ERRORS as exc:
                _output_failed(f"{option} output", path, exc)
                status = 2
    return status


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``torchdrcpi`` console script.

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments after the program name; default ``sys.argv[1:]``.

    Returns
    -------
    int
        The exit status: 0 on success, 1 when runs failed (``table``), 2 on a usage or
        parameter error.
    """
    parser = _build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        return args.handler(args)
    except _EXPECTED_ERRORS as exc:
        text = str(exc) if not isinstance(exc, OSError) else f"{type(exc).__name__}: {exc}"
        print(f"torchdrcpi: error: {text}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
