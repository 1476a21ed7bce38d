"""``quadrecover faults``: the faults ``--faults`` accepts, with their arguments and defaults.

The names and default arguments are ``world.faults.FAULTS``; each fault's argument names and
description are its entry in that module's docstring (``name[:arg:...]`` and the indented text
under it), so the list and the code cannot drift apart (a test checks every fault has one).
"""

from __future__ import annotations

import re
import textwrap

from .main import UserError, add_verb

# an entry of world/faults.py's docstring: ``name[:a:b]`` and its indented description
_ENTRY = re.compile(r"^``(\w+)(?:\[:([\w:]+)\])?``\n((?:    .*\n?)+)", re.MULTILINE)


def add_parser(sub):
    p = add_verb(
        sub,
        "faults",
        help="list the faults --faults accepts (name[:arg:...]) with their arguments and defaults",
        description="List every fault of `throw --faults` and `campaign --faults`: its arguments with their "
        "defaults, and what it does (world/faults.py). Write a fault as name or name:arg:arg..., e.g. "
        "camera_blackout:3:1 (a 1 s blackout 3 s after release).",
        examples=["quadrecover faults", "quadrecover faults imu_spike"],
    )
    p.add_argument("name", nargs="?", help="show only this fault (default: every fault)")
    return p


def fault_docs() -> dict[str, tuple[list[str], str]]:
    """{name: (argument names, description)} from world/faults.py's docstring."""
    from ..world import faults

    return {
        m.group(1): (
            m.group(2).split(":") if m.group(2) else [],
            " ".join(m.group(3).replace("``", "").split()),
        )
        for m in _ENTRY.finditer(faults.__doc__ or "")
    }


def listing(name: str | None = None, width: int = 80) -> list[str]:
    """The lines `faults [NAME]` prints."""
    from ..world.faults import FAULTS

    docs = fault_docs()
    names = sorted(FAULTS) if name is None else [name]
    lines: list[str] = []
    for n in names:
        arg_names, text = docs.get(n, ([], "(not described in world/faults.py)"))
        defaults = FAULTS[n]
        args = [f"{a}={d:g}" for a, d in zip(arg_names, defaults)] if len(arg_names) == len(defaults) else []
        shown = ", ".join(args) if args else ":".join(f"{d:g}" for d in defaults)
        head = n + (f"[:{':'.join(arg_names)}]" if arg_names else "") + f"  (defaults: {shown})"
        lines += textwrap.wrap(head, width, subsequent_indent="  ")
        lines += textwrap.wrap(text, width, initial_indent="    ", subsequent_indent="    ")
    return lines


def run(args) -> int:
    from ..world.faults import FAULTS

    if args.name is not None and args.name not in FAULTS:
        raise UserError(f"unknown fault {args.name!r}; known: {', '.join(sorted(FAULTS))}")
    from rich.console import Console

    print("\n".join(listing(args.name, Console().width)))
    return 0
