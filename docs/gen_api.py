"""Write docs/api.md, the API reference, from the package's docstrings.

Run: ``python docs/gen_api.py`` (the tests check that the committed file is up to date).
"""

from __future__ import annotations

import importlib
import inspect
import sys
from pathlib import Path

MODULES = [
    "torchdrcpi",
    "torchdrcpi.domains",
    "torchdrcpi.svm",
    "torchdrcpi.dominance",
    "torchdrcpi.policies",
    "torchdrcpi.boundary",
    "torchdrcpi.rollouts",
    "torchdrcpi.evaluation",
    "torchdrcpi.algorithms",
    "torchdrcpi.api",
    "torchdrcpi.experiments",
    "torchdrcpi.plotting",
]


def _public(module) -> list[tuple[str, object]]:
    names = getattr(module, "__all__", None)
    if names is None:
        names = [
            n
            for n, obj in vars(module).items()
            if not n.startswith("_")
            and (inspect.isfunction(obj) or inspect.isclass(obj))
            and getattr(obj, "__module__", "") == module.__name__
        ]
    out = []
    for n in names:
        obj = getattr(module, n)
        if inspect.isfunction(obj) or inspect.isclass(obj):
            out.append((n, obj))
    return out


def _signature(obj) -> str:
    try:
        return str(inspect.signature(obj))
    except (TypeError, ValueError):
        return "(...)"


def render() -> str:
    lines = [
        "# API reference",
        "",
        "Generated from the docstrings by `python docs/gen_api.py`; do not edit by hand.",
        "",
    ]
    for name in MODULES:
        module = importlib.import_module(name)
        lines += [f"## `{name}`", "", inspect.cleandoc(module.__doc__ or ""), ""]
        if name == "torchdrcpi":  # re-exports: documented in their own modules below
            exported = ", ".join(f"`{n}` ({obj.__module__})" for n, obj in _public(module))
            lines += [f"Exports: {exported}.", ""]
            continue
        for n, obj in _public(module):
            kind = "class" if inspect.isclass(obj) else "def"
            lines += [f"### {kind} `{n}{_signature(obj)}`", ""]
            doc = inspect.getdoc(obj)
            if doc:
                lines += ["```text", doc, "```", ""]
            if inspect.isclass(obj):
                for m, member in vars(obj).items():
                    if m.startswith("_") or not (
                        inspect.isfunction(member) or isinstance(member, (classmethod, property))
                    ):
                        continue
                    fn = member.__func__ if isinstance(member, classmethod) else member
                    sig = "" if isinstance(member, property) else _signature(fn)
                    mdoc = inspect.getdoc(fn) or ""
                    first = mdoc.splitlines()[0] if mdoc else ""
                    lines.append(f"- `{n}.{m}{sig}` — {first}")
                lines.append("")
    return "\n".join(lines).rstrip() + "\n"


def main() -> None:
    path = Path(__file__).with_name("api.md")
    text = render()
    if "--check" in sys.argv:
        if not path.exists() or path.read_text(encoding="utf-8") != text:
            sys.exit("docs/api.md is out of date: run python docs/gen_api.py")
        return
    path.write_text(text, encoding="utf-8")


if __name__ == "__main__":
    main()
