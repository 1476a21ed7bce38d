"""``quadrecover config --list``: every ``--set`` and ``--world-set`` key with its default and unit.

The defaults are the parameter files' values as loaded (``OnboardConfig.load``'s files for
``--set``, ``world.spec.nominal_data`` for ``--world-set``). The units are the files' own
comments: each key's trailing comment, else the comment block above it (a block above a run
of keys with nothing between them documents them all), whose first clause is the unit when
it starts with one ("m/s, ...", "kg m². ..."); keys whose comment names none (flags, names,
probabilities) show none. Lines are found with PyYAML's node positions, so a ``#`` inside a
value is never read as a comment.
"""

from __future__ import annotations

import re
from pathlib import Path

import yaml

from .main import add_verb

# the sections of --set, by file (onboard.stack.OnboardConfig.load); mission.yaml's are under "mission."
SET_FILES = {"estimation.yaml": "", "control.yaml": "", "mission.yaml": "mission."}
# a --world-set key read from another place in its file than section.name (world.spec.nominal_data)
WORLD_RENAMED = {"link.latency": "sim.link_latency"}
# the first word of a unit (a comment that starts otherwise names none)
UNIT_WORDS = {"1", "m", "s", "ms", "kg", "N", "rad", "deg", "Hz", "DN", "px", "g", "W", "V", "A"}


def add_parser(sub):
    p = add_verb(
        sub,
        "config",
        help="list the --set (on-board) and --world-set (world) keys with their defaults and units",
        description="List every key that --set (the stack's belief: estimation.yaml, control.yaml, "
        "mission.yaml) and --world-set (the world's truth) accept, with its default value and its unit "
        "(from the parameter file's comment; params/*.yaml say where each value comes from).",
        examples=["quadrecover config --list", "quadrecover config --list control.position"],
    )
    p.add_argument(
        "--list",
        nargs="?",
        const="",
        required=True,
        metavar="TEXT",
        help="list the keys (only those containing TEXT, if given)",
    )
    return p


def _flat(node: dict, prefix: str = "") -> dict[str, object]:
    out = {}
    for k, v in node.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _units(comment: str) -> list[str]:
    """The units a comment starts with: "m/s, ..." -> ["m/s"]; "rad/s and m/s^2, ..." and
    "1, a scale, and rad, a rotation" -> two, for the keys under it in order; [] if none."""
    out = []
    for part in re.split(r",? and ", comment.strip()):
        unit = unit_of(part)
        if not unit:
            break
        out.append(unit)
    return out


def key_units(path: Path) -> dict[str, str]:
    """{dotted key: its unit, "" if its comment names none or not unambiguously} of every leaf
    of a YAML mapping file (module doc). A run of keys under one comment block shares it: a
    key the block names as "key (unit)" has that unit; as many units as keys pair in order;
    one unit is all of theirs; otherwise only the first key's is known."""
    text = path.read_text()
    lines = text.splitlines()
    runs: list[tuple[str, list[tuple[str, str]]]] = []  # (block above, [(key, trailing comment)])

    def block_above(line: int) -> str:
        parts = []
        i = line - 1
        while i >= 0 and lines[i].strip().startswith("#"):
            parts.append(lines[i].strip().lstrip("#").strip())
            i -= 1
        return " ".join(reversed(parts))

    def walk(node, prefix: str) -> None:
        last_line = -2
        for key_node, value_node in node.value:
            key, line = f"{prefix}{key_node.value}", key_node.start_mark.line
            if isinstance(value_node, yaml.MappingNode):
                walk(value_node, key + ".")
                last_line = -2
                continue
            end = value_node.end_mark  # after the value: a "#" inside it is not a comment
            rest = lines[end.line][end.column :] if end.line < len(lines) else ""
            trailing = rest.partition("#")[2].strip()
            above = block_above(line)
            if above or line != last_line + 1 or not runs:
                runs.append((above, []))
            runs[-1][1].append((key, trailing))
            last_line = end.line

    root = yaml.compose(text)
    if isinstance(root, yaml.MappingNode):
        walk(root, "")
    out = {}
    for block, keys in runs:
        shared = _units(block)
        for i, (key, trailing) in enumerate(keys):
            name = key.rsplit(".", 1)[-1]
            named = re.search(rf"`?\b{re.escape(name)}\b`? \(([^)]+)\)", block)
            if trailing:
                out[key] = unit_of(trailing)
            elif named and unit_of(named.group(1)):
                out[key] = unit_of(named.group(1))
            elif len(keys) == 1:
                out[key] = unit_of(block)
            elif len(shared) == len(keys):
                out[key] = shared[i]
            elif len(shared) == 1 or i == 0:
                out[key] = shared[0] if shared else ""
            else:
                out[key] = ""
    return out


def unit_of(comment: str) -> str:
    """The unit a comment starts with ("m/s, the ..." -> "m/s"), or "" if it starts with none."""
    clause = re.split(r", |\. |: |;|\.$", comment.strip(), maxsplit=1)[0].strip()
    if not _is_unit(clause.split(" ", 1)[0]):
        return ""
    if len(clause) <= 24:
        return clause
    words = clause.split()  # a long clause: its unit words ("N per rotor at output 0" -> "N per rotor")
    kept = words[:1]
    for i, w in enumerate(words[1:], 1):
        if not (_is_unit(w) or (w == "per" and i + 1 < len(words)) or kept[-1] == "per"):
            break
        kept.append(w)
    return " ".join(kept)


def _is_unit(word: str) -> bool:
    return re.split(r"[/(^·*²³]", word, maxsplit=1)[0] in UNIT_WORDS


def set_keys() -> list[tuple[str, object, str, str]]:
    """(key, default, unit, file) of every --set key."""
    from ..config import PARAMS_DIR, load_yaml

    rows = []
    for name, prefix in SET_FILES.items():
        path = PARAMS_DIR / name
        units = key_units(path)
        for key, value in _flat(load_yaml(path)).items():
            rows.append((prefix + key, value, units.get(key, ""), name))
    return rows


def world_keys() -> list[tuple[str, object, str, str]]:
    """(key, default, unit, file) of every --world-set key."""
    from ..config import PARAMS_DIR
    from ..world.spec import SECTIONS, nominal_data

    units = {name: key_units(PARAMS_DIR / name) for name in set(SECTIONS.values())}
    rows = []
    for key, value in _flat(nominal_data()).items():
        name = SECTIONS[key.split(".")[0]]
        rows.append((key, value, units[name].get(WORLD_RENAMED.get(key, key), ""), name))
    return rows


def _shown(value) -> str:
    return yaml.safe_dump(value, default_flow_style=True, width=10**6).strip().removesuffix("\n...").strip()


def listing(text: str = "") -> list[str]:
    """The lines `config --list TEXT` prints: the keys containing ``text``, in two groups."""
    groups = [
        ("--set KEY=VALUE (the stack's belief)", set_keys()),
        ("--world-set KEY=VALUE (the world's truth; the stack keeps its belief)", world_keys()),
    ]
    lines = []
    for title, rows in groups:
        rows = [r for r in rows if text in r[0]]
        if not rows:
            continue
        wk = max(len("key"), *(len(r[0]) for r in rows))
        wv = max(len("default"), *(len(_shown(r[1])) for r in rows))
        if lines:
            lines.append("")
        lines += [title, f"  {'key':<{wk}}  {'default':<{wv}}  unit (file)"]
        for key, value, unit, name in rows:
            lines.append(f"  {key:<{wk}}  {_shown(value):<{wv}}  {unit or '-'} ({name})")
    if lines:
        lines += [
            "",
            "Units from each file's comment ('-': it names none: a flag, a name, a count, or not clearly).",
        ]
    return lines


def run(args) -> int:
    from .main import UserError

    lines = listing(args.list)
    if not lines:
        raise UserError(f"--list {args.list}: no --set or --world-set key contains it")
    print("\n".join(lines))
    return 0
