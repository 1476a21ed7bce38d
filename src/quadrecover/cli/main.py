"""The ``quadrecover`` command: one verb per job, each in ``cli/<verb>.py`` with
``add_parser(subparsers)`` and ``run(args) -> int``. Known errors print one line, exit 2 (argparse's
code for a usage error)."""

from __future__ import annotations

import argparse
import importlib
import os
import re
import shlex
import sys

from ..config import ConfigError

# verb -> module in this package; a verb appears once its module exists
VERBS = [
    "throw",
    "campaign",
    "sweep",
    "report",
    "replay",
    "bench",
    "best_flight",
    "export",
    "onboard",
    "world",
    "faults",
    "config",
]

DESCRIPTION = """\
A simulated quadrotor that is thrown into the air and recovers by itself: it
catches its attitude, brakes the fall, holds its height, initialises monocular
visual odometry in flight and locks its position (Faessler et al., ICRA 2015).
One throw, seeded campaigns of many, one-parameter sweeps of the world's truth,
reports, real-log replay, and the on-board stack as a MAVLink companion.

Throws are drawn from an envelope (outdoor by default) and a master seed
(--seed): throw --index i of seed S is the same throw in `throw`, `campaign`,
`sweep` and `best-flight`. `quadrecover VERB --help` shows a verb's options,
their defaults and examples; `quadrecover faults` and `quadrecover config
--list` list what --faults, --set and --world-set accept."""

EPILOG = """\
examples:
  quadrecover throw --out runs/throw
  quadrecover throw --seed 0 --index 7 --vo none --faults imu_spike
  quadrecover campaign --throws 100 --vo none --workers 2 --out runs/c
  quadrecover report runs/c"""


class UserError(Exception):
    """An error caused by the user's input (bad file, bad option): one line, exit 2."""


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Every option's default in its help (argparse's own value, or the help's words where
    the default is computed, e.g. the campaign's own on --resume); prose filled to the
    terminal, indented lines (the examples) kept as written."""

    def _fill_text(self, text, width, indent):
        paras = []
        for para in text.split("\n\n"):
            lines = para.splitlines()
            if any(line.startswith(" ") for line in lines):
                paras.append("\n".join(indent + line for line in lines))
            else:
                paras.append(super()._fill_text(para, width, indent))
        return "\n\n".join(paras)

    def _get_help_string(self, action):
        text = action.help or ""
        if action.nargs == 0 or action.required or not action.option_strings:
            return text  # a flag is off unless given; a required value has no default
        if re.search(r"\bdefault\b", text, re.IGNORECASE) or action.default is None:
            return text  # the text says it (a test checks that every option's help does)
        d = action.default
        shown = "none" if d in ((), []) else " ".join(map(str, d)) if isinstance(d, list | tuple) else str(d)
        return f"{text} (default: {shown.replace('%', '%%')})"


def add_verb(sub, name: str, *, help: str, examples: list[str], description: str | None = None):
    """A verb's parser with the shared help layout: its defaults and ``examples`` (each one
    command, checked by a test to parse) in its ``--help``."""
    epilog = "example" + ("s" if len(examples) > 1 else "") + ":\n" + "\n".join(f"  {e}" for e in examples)
    return sub.add_parser(
        name, help=help, description=description or help, epilog=epilog, formatter_class=HelpFormatter
    )


class _Renamed(argparse.Action):
    """A flag that was renamed: refused with the new spelling (old commands must not fly
    another throw silently: ``throw --seed`` meant the index before it meant the master seed)."""

    def __init__(self, option_strings, dest, new: str = "", **kwargs):
        super().__init__(
            option_strings, argparse.SUPPRESS, nargs="?", default=argparse.SUPPRESS, help=argparse.SUPPRESS
        )
        self.new = new

    def __call__(self, parser, namespace, values, option_string=None):
        parser.error(f"{option_string} was renamed: {self.new}")


def add_renamed(p, old: str, new: str) -> None:
    """``old`` refused with the message ``new`` (see ``_Renamed``); hidden from --help."""
    p.add_argument(old, action=_Renamed, new=new)


def version_text() -> str:
    """The package version and the git commit of the code that runs (as a campaign records it)."""
    import subprocess
    from pathlib import Path

    from .. import __version__
    from ..campaign.spec import _git_commit

    commit = _git_commit()
    if not commit:
        return f"quadrecover {__version__} (git commit unknown: not run from a git checkout)"
    try:  # read-only: `git diff` does not write the index
        dirty = (
            subprocess.run(
                ["git", "diff", "--quiet", "HEAD", "--"],
                cwd=Path(__file__).parent,
                capture_output=True,
                timeout=5,
            ).returncode
            == 1
        )
    except (OSError, subprocess.SubprocessError):
        dirty = False
    return f"quadrecover {__version__} (git {commit}{', with uncommitted changes' if dirty else ''})"


class _Version(argparse.Action):
    """--version, with the git commit looked up only when asked."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest, nargs=0, default=default, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        print(version_text())
        parser.exit()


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
count_int = _int_in(1, None, ">= 1")  # throws, workers: none would do nothing


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="quadrecover", description=DESCRIPTION, epilog=EPILOG, formatter_class=HelpFormatter
    )
    parser.add_argument("--version", action=_Version, help="print the version and git commit, and exit")
    sub = parser.add_subparsers(dest="verb", required=True, metavar="VERB")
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


def resume_command(argv: list[str], args) -> str | None:
    """The command that continues an interrupted run (None for a verb without --resume, or
    before it knows its folder): the same options, its folder and --resume."""
    out = getattr(args, "resume_out", None)
    if out is None:
        return None
    parts = ["quadrecover", *(a for a in argv if a != "--resume")]
    if args.out is None:
        parts += ["--out", str(out)]
    return shlex.join([*parts, "--resume"])


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except BrokenPipeError:  # `quadrecover faults | head`: the reader is gone, nothing to say
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except (UserError, ConfigError, FileNotFoundError) as exc:
        print(f"quadrecover {args.verb}: error: {exc}", file=sys.stderr)
        return USER_ERROR
    except OSError as exc:  # a path the user gave: a file where a folder is needed, no permission, ...
        print(f"quadrecover {args.verb}: error: {exc.strerror or exc}: {exc.filename or ''}", file=sys.stderr)
        return USER_ERROR
    except KeyboardInterrupt:
        again = resume_command(argv, args)
        print(
            f"quadrecover {args.verb}: interrupted" + (f"; continue with: {again}" if again else ""),
            file=sys.stderr,
        )
        return 130


if __name__ == "__main__":  # python -m: run the imported module, whose UserError the verbs raise
    from quadrecover.cli.main import main as _main

    sys.exit(_main())
