"""Command line: ``torchdrcpi fit DOMAIN ...`` and ``torchdrcpi domains``."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from torchdrcpi import domains


def _build_parser() -> argparse.ArgumentParser:
    names = domains.available()
    parser = argparse.ArgumentParser(
        prog="torchdrcpi",
        description=(
            "Classification-based rollout policy iteration (RCPI) and directed exploration "
            f"(DRCPI) with kernel SVM policies. Domains: {', '.join(names)}."
        ),
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p_domains = sub.add_parser("domains", help="list the domains and their parameters")
    p_domains.set_defaults(handler=_cmd_domains)

    p_fit = sub.add_parser("fit", help="learn a policy on a domain and print a summary")
    p_fit.add_argument("domain", choices=names)
    p_fit.add_argument("--algorithm", choices=("drcpi", "rcpi"), default="drcpi")
    p_fit.add_argument("--kernel", choices=("rbf", "poly"), default="rbf")
    p_fit.add_argument("--seed", type=int, default=0)
    p_fit.add_argument("--device", default=None, help="torch device, e.g. cpu or cuda")
    p_fit.add_argument("--dtype", choices=("float64", "float32"), default="float64")
    p_fit.add_argument("--save", metavar="FILE", help="write the final policy to FILE")
    p_fit.add_argument(
        "--set",
        metavar="NAME=VALUE",
        action="append",
        default=[],
        help="override a parameter (e.g. --set K=20 --set dominance=statistical); repeatable",
    )
    p_fit.add_argument("--quiet", action="store_true", help="no per-attempt progress lines")
    p_fit.set_defaults(handler=_cmd_fit)
    return parser


def _parse_value(text: str):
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


def _cmd_fit(args: argparse.Namespace) -> int:
    import torch

    from torchdrcpi.api import fit

    params = {}
    for item in args.set:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise ValueError(f"--set expects NAME=VALUE, got {item!r}")
        params[name] = _parse_value(value)
    result = fit(
        args.domain,
        algorithm=args.algorithm,
        kernel=args.kernel,
        seed=args.seed,
        device=args.device,
        dtype=getattr(torch, args.dtype),
        progress=not args.quiet,
        **params,
    )
    if args.quiet:
        print(result.summary())
    if args.save:
        if not hasattr(result.policy, "save"):
            print("no attempt improved on the random initial policy: nothing to save")
            return 1
        result.policy.save(args.save)
        print(f"policy written to {args.save}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``torchdrcpi`` console script."""
    parser = _build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        return args.handler(args)
    except ValueError as exc:
        print(f"torchdrcpi: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
