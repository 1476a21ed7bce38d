"""The on-board package never imports the world or the simulator (docs/ARCHITECTURE.md, data flow)."""

import ast
import subprocess
import sys
from pathlib import Path

import quadrecover.onboard

FORBIDDEN = ("quadrecover.world", "quadrecover.sim")
ONBOARD_DIR = Path(quadrecover.onboard.__file__).parent


def _imported_modules(source: str, package: str) -> list[str]:
    """Absolute names of every module ``source`` imports, relative imports resolved against
    ``package`` (the dotted package the file lives in)."""
    parts = package.split(".")
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out.extend(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = parts[: len(parts) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.append(mod)
            out.extend(f"{mod}.{alias.name}" for alias in node.names)
    return out


def _package_of(path: Path) -> str:
    rel = path.relative_to(ONBOARD_DIR.parent.parent).with_suffix("")
    return ".".join(rel.parts[:-1])


def _forbidden(name: str) -> bool:
    return any(name == f or name.startswith(f + ".") for f in FORBIDDEN)


def test_onboard_sources_import_nothing_from_world_or_sim():
    files = sorted(ONBOARD_DIR.rglob("*.py"))
    assert len(files) > 10  # the walk found the package
    bad = [
        (str(f.relative_to(ONBOARD_DIR)), m)
        for f in files
        for m in _imported_modules(f.read_text(), _package_of(f))
        if _forbidden(m)
    ]
    assert bad == []


def test_the_import_walk_resolves_relative_imports():
    # GIVEN a file of quadrecover.onboard.control importing ..world and sim, THEN the walk names them
    names = _imported_modules(
        "from ...world import World\nfrom ... import sim\nimport quadrecover.sim\n",
        "quadrecover.onboard.control",
    )
    assert "quadrecover.world" in names and "quadrecover.sim" in names
    assert all(_forbidden(n) for n in ("quadrecover.world.world", "quadrecover.sim"))
    assert not _forbidden("quadrecover.simulation_free")
    assert _package_of(ONBOARD_DIR / "control" / "attitude.py") == "quadrecover.onboard.control"


def test_importing_the_stack_in_a_fresh_interpreter_loads_no_world_or_sim_module():
    code = (
        "import sys, quadrecover.onboard.stack, quadrecover.onboard.bench\n"
        "import pkgutil, importlib, quadrecover.onboard as o\n"
        "for m in pkgutil.walk_packages(o.__path__, 'quadrecover.onboard.'):\n"
        "    importlib.import_module(m.name)\n"
        "bad = [m for m in sys.modules if m.startswith(('quadrecover.world', 'quadrecover.sim'))]\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == ""
