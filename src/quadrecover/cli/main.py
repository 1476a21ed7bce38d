"""The ``quadrecover`` command: one verb per job, each in ``cli/<verb>.py`` with
``add_parser(subparsers)`` and ``run(args) -> int``. Known errors print one line, exit 2 (argparse's
code for a usage error)."""

from __future__ import annotations

import argparse
import importlib
import sys

from ..config import ConfigError

# verb -> module in this package; a verb appears once its module exists
VERBS = ["throw", "campaign", "sweep", "report", "replay", "bench", "best_flight", "export", "onboard"]


class UserError(Exception):
    """An error caused by the user's input (bad file, bad option): one line, exit 2."""


def _int_in(lo: int, hi: int | None, what: str):
    """An argparse type: an integer in [lo, hi) (hi None: no upper bound)."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
        if v < lo or (hi is not None and v >= hi):
            raise argparse.ArgumentTypeError(f"must be {what}, got {v}")
        return v

    return parse


seed_int = _int_in(0, 2**63, "in [0, 2^63)")  # a seed (numpy's seeds are non-negative)
index_int = _int_in(0, None, ">= 0")  # a throw index


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="quadrecover", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="verb", required=True)
    for verb in VERBS:
        try:
            module = importlib.import_module(f"quadrecover.cli.{verb}")
        except ModuleNotFoundError as exc:
            if exc.name == f"quadrecover.cli.{verb}":
                continue
            raise
        p = module.add_parser(sub)
        p.set_defaults(run=module.run)
    return parser


USER_ERROR = 2  # the exit code of a user error, as argparse's for a bad option


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except (UserError, ConfigError, FileNotFoundError) as exc:
        print(f"quadrecover {args.verb}: error: {exc}", file=sys.stderr)
        return USER_ERROR
    except OSError as exc:  # a path the user gave: a file where a folder is needed, no permission, ...
        print(f"quadrecover {args.verb}: error: {exc.strerror or exc}: {exc.filename or ''}", file=sys.stderr)
        return USER_ERROR
    except KeyboardInterrupt:
        print(f"quadrecover {args.verb}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # python -m: run the imported module, whose UserError the verbs raise
    from quadrecover.cli.main import main as _main

    sys.exit(_main())
