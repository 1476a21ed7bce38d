"""One-parameter sweeps: the same throws flown in worlds that differ in one true parameter.

A sweep is a folder of campaigns, one per value (``<param>=<value>/``, each a whole campaign
with its own ``campaign.json`` and store, so each resumes and none mixes with another), and
``sweep.json`` (what was swept and how), ``sweep.csv`` (one row per value) and ``sweep.png``
(success against the value with 95 % Wilson intervals) beside them.

``sweep.csv`` columns: ``value`` (the world's value, as YAML), ``x`` (the plotted number: the
value, or for a vector its largest component by magnitude; the factor with ``--factors``),
``throws`` (stored), ``judged`` (stored minus errors), ``recovered``, ``rate``, ``lo``, ``hi``
(fractions, Wilson 95 %), ``errors``, ``folder``.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..campaign.store import load_results
from ..config import ConfigError
from .stats import proportion

SWEEP_FILE = "sweep.json"


def parse_values(items: Sequence[str]) -> list[Any]:
    """The values of ``--values``/``--factors``: YAML scalars or lists, given as separate
    arguments, or as one comma-separated list of scalars (``0.34,0.39``)."""
    import yaml

    if len(items) == 1 and "," in items[0] and not items[0].lstrip().startswith("["):
        items = items[0].split(",")
    out = []
    for item in items:
        try:
            out.append(yaml.safe_load(item))
        except yaml.YAMLError:
            raise ConfigError(f"sweep value {item!r} is not valid YAML") from None
    if not out:
        raise ConfigError("a sweep needs at least one value")
    return out


def scaled(nominal: Any, factor: Any) -> Any:
    """The nominal value times a factor (element-wise for vectors)."""
    if not isinstance(factor, int | float) or isinstance(factor, bool) or not np.isfinite(factor):
        raise ConfigError(f"sweep factor must be a finite number, got {factor!r}")

    def times(v) -> float:  # 12 significant digits: 0.43 × 0.8 is 0.344, not 0.34400000000000003
        return float(f"{float(v) * factor:.12g}")

    if isinstance(nominal, list | tuple):
        return [times(v) for v in nominal]
    if isinstance(nominal, int | float) and not isinstance(nominal, bool):
        return times(nominal)
    raise ConfigError(f"a parameter of value {nominal!r} cannot be scaled")


def plotted(value: Any) -> float:
    """The number a value is plotted at: itself, or a vector's largest component by magnitude."""
    if isinstance(value, list | tuple):
        a = np.asarray(value, dtype=float)
        return float(a.flat[np.argmax(np.abs(a))]) if a.size else float("nan")
    return float(value)


def folder_name(param: str, value: Any) -> str:
    """A folder per value: ``vehicle.mass=0.52``, ``wind.mean_W=[3,0,0]``."""
    text = json.dumps(value, separators=(",", ":"))
    return f"{param}={text}".replace("/", "_")


def sweep_table(out: Path, points: list[dict]) -> pd.DataFrame:
    """One row per swept value from its campaign's store (columns in the module docstring)."""
    rows = []
    for pt in points:
        df = load_results(out / pt["folder"])
        outcome = df["outcome"].astype(str) if len(df) else pd.Series([], dtype=str)
        errors = int((outcome == "error").sum())
        judged = len(df) - errors - int((outcome == "undecided").sum())
        k = int(df["success"].sum()) if len(df) else 0
        p = proportion(k, judged)
        rows.append(
            {
                "value": json.dumps(pt["value"]),
                "x": pt["x"],
                "throws": len(df),
                "judged": judged,
                "recovered": k,
                "rate": p.rate,
                "lo": p.lo,
                "hi": p.hi,
                "errors": errors,
                "folder": pt["folder"],
            }
        )
    return pd.DataFrame(rows)


def plot_sweep(
    table: pd.DataFrame, meta: dict, path: Path, others: Sequence[tuple[str, pd.DataFrame]] = ()
) -> Path:
    """success (%) against the swept value, with 95 % Wilson intervals; ``others``: (label,
    table) of other sweeps of the same parameter drawn beside it (e.g. an earlier stack)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    curves = [("this stack" if others else "recovered", table), *others]
    for i, (label, t) in enumerate(curves):
        x = t["x"].to_numpy(float) + (i * 0.004 * np.ptp(t["x"].to_numpy(float)) if len(t) > 1 else 0.0)
        rate = 100 * t["rate"].to_numpy(float)
        err = np.vstack([rate - 100 * t["lo"].to_numpy(float), 100 * t["hi"].to_numpy(float) - rate])
        ax.errorbar(x, rate, yerr=err, fmt="o-" if i == 0 else "s--", capsize=4, color=f"C{i}", label=label)
    if meta.get("nominal_x") is not None and np.isfinite(meta["nominal_x"]):
        ax.axvline(meta["nominal_x"], color="0.5", ls="--", lw=1, label="the stack's belief (nominal)")
    xlabel = meta["param"] + (" (factor of the nominal)" if meta.get("factors") else "")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("recovered (%), 95 % Wilson intervals")
    ax.set_ylim(-3, 103)
    n = int(table["judged"].max()) if len(table) else 0
    also = ", ".join(f"{k}={v}" for k, v in sorted((meta.get("world_overrides") or {}).items()))
    onboard = ", ".join(f"{k}={v}" for k, v in sorted((meta.get("config_overrides") or {}).items()))
    ax.set_title(
        f"{meta['envelope']}, vo={meta['vo']}, {n} throws per value (seed {meta['seed']}): "
        f"the world's {meta['param']} apart from the stack's belief"
        + (f"\nworld also {also}" if also else "")
        + (f"\nstack with {onboard}" if onboard else ""),
        fontsize=8,
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def write_sweep_outputs(
    out: Path, meta: dict, points: list[dict], compare: Sequence[tuple[str, Path]] = ()
) -> tuple[pd.DataFrame, Path]:
    """sweep.csv and sweep.png from the campaigns flown so far; ``compare``: (label, folder)
    of other sweeps (their sweep.csv) to draw beside it."""
    table = sweep_table(out, points)
    table.to_csv(out / "sweep.csv", index=False)
    others = []
    for label, folder in compare:
        csv = Path(folder) / "sweep.csv"
        if not csv.is_file():
            raise ConfigError(f"--compare {folder}: no sweep.csv there")
        others.append((label, pd.read_csv(csv)))
    return table, plot_sweep(table, meta, out / "sweep.png", others)
