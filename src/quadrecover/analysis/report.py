"""The campaign report: numbers (``report.json``), PNG figures and one HTML page.

``compute_report(df)`` turns store rows into plain numbers, grouped by (envelope, controller,
vo), so that a paper-stack campaign and an ArduPilot-baseline campaign on the same throws
appear side by side; ``write_report(dir)`` loads the campaign in `dir` (and companion
campaigns: sibling directories with the same envelope and seed but another controller or
VO, or any given with ``extra``), writes ``report.json``, the figures and ``report.html``.
Every number on the page comes from ``report.json``; a test recomputes them from the store.

What is reported (the paper's Sec. IV-B): the success rate with a 95 % Wilson interval
against the paper's "more than 85 %", over the decided throws (a run that ended before its hold
window fitted, outcome ``undecided``, is counted apart: neither a success nor a failure);
release-to-lock time and time in each stage (the paper: "within approximately two to three
seconds"); success over release body rate ×
release speed and over release tilt; failure classes with the throw indices to replay; the
envelope table (max acceleration, body rate, speed over successful throws) against the
paper's 25 m/s², 650 °/s, 3.6 m/s indoor and 40 m/s², 800 °/s, 6 m/s outdoor; the
baseline's time to upright, height lost and height hold; achieved time / physical bound.
"""

from __future__ import annotations

import html
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

from .stats import proportion, summary

PAPER_SUCCESS = 0.85  # the paper's "success rate of more than 85 %" (Sec. IV-B)
PAPER_RECOVERY_TIME = (2.0, 3.0)  # s, "within approximately two to three seconds" (Sec. V)
PAPER_ENVELOPE = {  # Sec. IV-B: max acceleration m/s², body rate deg/s, speed m/s reached
    "indoor": {"acc": 25.0, "rate_dps": 650.0, "speed": 3.6},
    "outdoor": {"acc": 40.0, "rate_dps": 800.0, "speed": 6.0},
}
RATE_BINS_DPS = {"indoor": np.linspace(0.0, 650.0, 6), "outdoor": np.linspace(0.0, 800.0, 6)}
SPEED_BINS = {"indoor": np.linspace(0.0, 3.6, 5), "outdoor": np.linspace(0.0, 6.0, 5)}
TILT_BINS_DEG = np.linspace(0.0, 180.0, 7)
STAGES = (1, 2, 3, 4, 5)
MAX_REPLAY = 20  # indices listed per failure class
GROUP_KEYS = ("envelope", "controller", "vo")


def group_name(key: tuple) -> str:
    return "/".join(str(k) for k in key)


def _finite(x: float):
    """JSON-safe float: None for NaN/inf."""
    x = float(x)
    return x if math.isfinite(x) else None


def _col(df: pd.DataFrame, name: str) -> pd.Series:
    return (
        pd.to_numeric(df[name], errors="coerce") if name in df.columns else pd.Series(np.nan, index=df.index)
    )


def _summary(values) -> dict:
    return {k: (v if k == "n" else _finite(v)) for k, v in summary(values).items()}


def _grid(df: pd.DataFrame, x: str, x_bins, y: str | None = None, y_bins=None) -> dict:
    """Success counts over bins of x (and y): n, k, rate per cell (right-closed last bin)."""
    xv = _col(df, x).to_numpy()
    ok = _col(df, "success").fillna(0).to_numpy() > 0
    xi = np.clip(np.digitize(xv, x_bins[1:-1], right=False), 0, len(x_bins) - 2)
    valid = np.isfinite(xv)
    if y is None:
        n = [int(np.sum(valid & (xi == i))) for i in range(len(x_bins) - 1)]
        k = [int(np.sum(valid & ok & (xi == i))) for i in range(len(x_bins) - 1)]
        return {"x": x, "x_edges": [float(e) for e in x_bins], "n": n, "k": k}
    yv = _col(df, y).to_numpy()
    yi = np.clip(np.digitize(yv, y_bins[1:-1], right=False), 0, len(y_bins) - 2)
    valid &= np.isfinite(yv)
    n = [
        [int(np.sum(valid & (xi == i) & (yi == j))) for i in range(len(x_bins) - 1)]
        for j in range(len(y_bins) - 1)
    ]
    k = [
        [int(np.sum(valid & ok & (xi == i) & (yi == j))) for i in range(len(x_bins) - 1)]
        for j in range(len(y_bins) - 1)
    ]
    return {
        "x": x,
        "y": y,
        "x_edges": [float(e) for e in x_bins],
        "y_edges": [float(e) for e in y_bins],
        "n": n,
        "k": k,
    }


def _max(series: pd.Series):
    s = series[np.isfinite(series)]
    return _finite(s.max()) if len(s) else None


def final_stage(controller: str, vo: str) -> int:
    """The stage a success ends in: 5 (position lock) for the paper's stack with vision, else 3
    (height hold: the stages-1–3 stack and the ArduPilot baseline have no position source)."""
    return 5 if controller == "paper" and vo != "none" else 3


TRUE_BINS = 4  # a spread's drawn parameters: success per quartile of each


def by_true_parameter(df: pd.DataFrame, success: pd.Series) -> list[dict]:
    """Success against each parameter a spread drew (store columns ``true_*``), binned into
    quartiles of its draws: [{param, bins: [{lo, hi, n, k, rate, wilson95}], spread}], the
    parameters whose quartiles differ most first (``spread``: largest minus smallest rate)."""
    out = []
    for col in sorted(c for c in df.columns if str(c).startswith("true_")):
        x = pd.to_numeric(df[col], errors="coerce").to_numpy(float)
        ok = np.isfinite(x)
        if ok.sum() < TRUE_BINS or np.unique(x[ok]).size < 2:
            continue
        edges = np.unique(np.quantile(x[ok], np.linspace(0.0, 1.0, TRUE_BINS + 1)))
        which = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, len(edges) - 2)
        bins = []
        for b in range(len(edges) - 1):
            m = ok & (which == b)
            p = proportion(int(success[m].sum()), int(m.sum()))
            bins.append(
                {
                    "lo": float(edges[b]),
                    "hi": float(edges[b + 1]),
                    "n": p.n,
                    "k": p.k,
                    "rate": _finite(p.rate),
                    "wilson95": [p.lo, p.hi],
                }
            )
        rates = [b["rate"] for b in bins if b["rate"] is not None]
        out.append({"param": col[5:], "bins": bins, "spread": max(rates) - min(rates) if rates else 0.0})
    return sorted(out, key=lambda d: -d["spread"])


def group_numbers(df: pd.DataFrame, envelope: str, replay_dir: str | None = None) -> dict:
    """Every number of the report for one group of rows (one envelope, controller, VO)."""
    controller = str(df["controller"].iloc[0]) if "controller" in df.columns and len(df) else "paper"
    vo = str(df["vo"].iloc[0]) if "vo" in df.columns and len(df) else "own"
    final = final_stage(controller, vo)
    outcomes = {str(o): int(c) for o, c in sorted(df["outcome"].astype(str).value_counts().items())}
    # a run that ended before its hold window fitted is neither a success nor a failure
    df = df[df["outcome"].astype(str) != "undecided"]
    success = _col(df, "success").fillna(0).astype(int)
    n, k = int(len(df)), int(success.sum())
    p = proportion(k, n)
    ok = df[success > 0]
    out = {
        "n": n,
        "successes": k,
        "success_rate": _finite(p.rate) if n else None,
        "wilson95": [_finite(p.lo), _finite(p.hi)],
        "vs_paper_85": p.excludes(PAPER_SUCCESS),
        "outcomes": outcomes,
        "undecided": outcomes.get("undecided", 0),
        "final_stage": final,
        "release_to_lock_s": _summary(_col(ok, "dt_lock")),
        "release_to_final_s": _summary(_col(ok, f"dt_stage{final}")),
        "release_to_stage_s": {str(s): _summary(_col(df, f"dt_stage{s}")) for s in STAGES},
        "time_in_stage_s": {str(s): _summary(_col(df, f"dur_stage{s}")) for s in STAGES},
        "within_paper_3s": int(np.sum(_col(ok, f"dt_stage{final}").to_numpy() <= PAPER_RECOVERY_TIME[1])),
    }
    # failure classes with the throws to replay
    failures = {}
    bad = df[success == 0]
    for cls, rows in sorted(
        bad.groupby(bad["failure_class"].fillna("").astype(str)), key=lambda kv: (-len(kv[1]), kv[0])
    ):
        idx = sorted(int(i) for i in rows["idx"])
        failures[cls or "unclassified"] = {
            "count": len(idx),
            "physically_unrecoverable": int(_col(rows, "phys_unrecoverable").fillna(0).sum()),
            "indices": idx[:MAX_REPLAY],
            "replay": f"quadrecover throw --campaign {replay_dir or 'DIR'} --index {idx[0]}",
        }
    out["failure_classes"] = failures
    # the envelope actually reached by successful throws (the paper's way of reporting it)
    out["envelope_successful"] = {
        "max_acc_imu": _max(_col(ok, "m_peak_acc_imu")),
        "max_acc_truth": _max(_col(ok, "m_peak_acc_truth")),
        "max_rate_imu_dps": _max(np.degrees(_col(ok, "m_peak_rate_imu"))),
        "max_rate_truth_dps": _max(np.degrees(_col(ok, "m_peak_rate_truth"))),
        "max_speed_truth": _max(_col(ok, "m_peak_speed_truth")),
        "paper": PAPER_ENVELOPE.get(envelope),
    }
    out["grid_rate_speed"] = _grid(
        df, "rel_rate_dps", RATE_BINS_DPS[envelope], "rel_speed", SPEED_BINS[envelope]
    )
    out["grid_tilt"] = _grid(df, "rel_tilt_deg", TILT_BINS_DEG)
    # what the baseline comparison needs: uprighting, height lost, height hold
    out["time_to_upright_s"] = _summary(_col(df, "dt_stage2"))
    out["height_lost_m"] = _summary(_col(df, "m_height_lost"))
    out["height_err_rms_m"] = _summary(_col(df, "m_height_err_rms"))  # height estimate vs truth
    out["hold_height_err_max_m"] = _summary(_col(df, "m_hold_height_err_max"))  # |z − z_ref| while holding
    out["launch_latency_s"] = _summary(_col(df, "m_launch_latency"))  # release → launch detected
    # physical limit
    out["phys_unrecoverable"] = int(_col(df, "phys_unrecoverable").fillna(0).sum())
    out["ratio_stage2_to_bound"] = _summary(_col(df, "ratio_stage2"))
    out["ratio_stage3_to_bound"] = _summary(_col(df, "ratio_stage3"))
    out["by_true_parameter"] = by_true_parameter(df.reset_index(drop=True), success.reset_index(drop=True))
    return out


def label_groups(df: pd.DataFrame) -> pd.Series:
    """Group label of each row: "envelope/controller/vo", plus the campaign directory's name
    when several campaigns share that key (e.g. two variants of the baseline)."""
    keys = [k for k in GROUP_KEYS if k in df.columns]
    base = df[keys].astype(str).agg("/".join, axis=1) if keys else pd.Series("all", index=df.index)
    if "_campaign" not in df.columns:
        return base
    n_dirs = df.groupby(base)["_campaign"].transform("nunique")
    named = base + " [" + df["_campaign"].map(lambda p: Path(p).name) + "]"
    return base.where(n_dirs <= 1, named)


def compute_report(df: pd.DataFrame, replay_dirs: dict | None = None) -> dict:
    """Report numbers of all groups in `df` (rows of one or several campaigns)."""
    groups = {}
    if len(df):
        if "_group" not in df.columns:
            df = df.assign(_group=label_groups(df))
        for name, rows in df.groupby("_group", sort=True):
            envelope = str(rows["envelope"].iloc[0]) if "envelope" in rows else "outdoor"
            replay = str(rows["_campaign"].iloc[0]) if "_campaign" in rows else (replay_dirs or {}).get(name)
            groups[name] = group_numbers(
                rows.drop(columns=["_group", "_campaign"], errors="ignore"), envelope, replay
            )
    return {
        "paper": {
            "success": PAPER_SUCCESS,
            "recovery_time_s": list(PAPER_RECOVERY_TIME),
            "envelope": PAPER_ENVELOPE,
        },
        "groups": groups,
    }


# ----------------------------------------------------------------------------------- loading


def find_companions(out_dir: Path) -> list[Path]:
    """Sibling campaign dirs flown on the same throws (same envelope and seed), e.g. the baseline."""
    from ..campaign.spec import read_spec

    try:
        me = read_spec(out_dir)
    except (FileNotFoundError, ValueError):
        return []
    found = []
    for d in sorted(
        p for p in out_dir.resolve().parent.iterdir() if p.is_dir() and p.resolve() != out_dir.resolve()
    ):
        try:
            other = read_spec(d)
        except (FileNotFoundError, ValueError, TypeError):
            continue
        if (other.envelope, other.seed) == (me.envelope, me.seed) and (other.controller, other.vo) != (
            me.controller,
            me.vo,
        ):
            found.append(d)
    return found


def load_campaigns(dirs: list[Path]) -> pd.DataFrame:
    """Rows of every campaign in `dirs`, with their directory (``_campaign``) and group (``_group``)."""
    from ..campaign.store import load_results

    frames = [load_results(d).assign(_campaign=str(d)) for d in dirs]
    df = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
    if len(df):
        df["_group"] = label_groups(df)
    return df


# ----------------------------------------------------------------------------------- figures


def _figures(numbers: dict, df: pd.DataFrame, out: Path) -> list[tuple[str, str]]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = numbers["groups"]
    names = list(groups)
    figs = []
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]

    def save(fig, name, caption):
        fig.tight_layout()
        fig.savefig(out / name, dpi=110, bbox_inches="tight")
        plt.close(fig)
        figs.append((name, caption))

    # success rate with Wilson CI
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for i, g in enumerate(names):
        r = groups[g]
        if r["success_rate"] is None:
            continue
        lo, hi = r["wilson95"]
        ax.errorbar(
            [i],
            [100 * r["success_rate"]],
            yerr=[[100 * (r["success_rate"] - lo)], [100 * (hi - r["success_rate"])]],
            fmt="o",
            capsize=6,
            color=colors[i % len(colors)],
        )
    ax.axhline(100 * PAPER_SUCCESS, ls="--", color="k", label="paper: > 85 %")
    ax.set_xticks(range(len(names)), names, rotation=25, ha="right")
    ax.set_ylabel("success rate (%) with 95 % Wilson CI")
    ax.set_ylim(0, 100)
    ax.legend(loc="lower right")
    save(
        fig,
        "success_rate.png",
        "Success rate per campaign with 95 % Wilson interval, against the paper's 85 %.",
    )

    # release-to-lock time
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for i, g in enumerate(names):
        rows = _rows(df, g)
        final = groups[g]["final_stage"]
        x = _col(rows[_col(rows, "success") > 0], f"dt_stage{final}").dropna()
        if len(x):
            ax.hist(
                x,
                bins=30,
                alpha=0.5,
                label=f"{g}: stage {final} (median {np.median(x):.2f} s)",
                color=colors[i % len(colors)],
            )
    ax.axvspan(*PAPER_RECOVERY_TIME, color="grey", alpha=0.2, label="paper: 2–3 s")
    ax.set_xlabel("release → final stage (s): 5 = position lock, 3 = height hold; successful throws")
    ax.set_ylabel("throws")
    ax.legend(fontsize=8)
    save(
        fig,
        "time_to_lock.png",
        "Time from release to the final stage (position lock, stage 5; height hold, stage 3, for runs without a position source) over successful throws.",
    )

    # time in each stage
    fig, ax = plt.subplots(figsize=(7, 3.5))
    width = 0.8 / max(1, len(names))
    for i, g in enumerate(names):
        rows = _rows(df, g)
        data = [_col(rows, f"dur_stage{s}").dropna().to_numpy() for s in STAGES[:-1]]
        pos = [s + (i - (len(names) - 1) / 2) * width for s in STAGES[:-1]]
        keep = [(p, d) for p, d in zip(pos, data) if len(d)]
        if keep:
            bp = ax.boxplot(
                [d for _, d in keep],
                positions=[p for p, _ in keep],
                widths=width * 0.9,
                showfliers=False,
                patch_artist=True,
            )
            for b in bp["boxes"]:
                b.set_facecolor(colors[i % len(colors)])
                b.set_alpha(0.5)
            ax.plot([], [], color=colors[i % len(colors)], lw=6, alpha=0.5, label=g)
    ax.set_xticks(STAGES[:-1], [f"stage {s}" for s in STAGES[:-1]])
    ax.set_ylabel("time in stage (s)")
    ax.legend(fontsize=8)
    save(fig, "time_in_stage.png", "Time spent in each stage (entry of the next stage − entry of this one).")

    # success over body rate × speed
    fig, axes = plt.subplots(1, len(names), figsize=(4.2 * max(1, len(names)), 3.6), squeeze=False)
    for ax, g in zip(axes[0], names):
        grid = groups[g]["grid_rate_speed"]
        n, k = np.array(grid["n"], float), np.array(grid["k"], float)
        rate = np.where(n > 0, k / np.maximum(n, 1), np.nan)
        im = ax.pcolormesh(grid["x_edges"], grid["y_edges"], 100 * rate, vmin=0, vmax=100, cmap="RdYlGn")
        xc = 0.5 * (np.array(grid["x_edges"][1:]) + grid["x_edges"][:-1])
        yc = 0.5 * (np.array(grid["y_edges"][1:]) + grid["y_edges"][:-1])
        for j, y in enumerate(yc):
            for i, x in enumerate(xc):
                if n[j, i]:
                    ax.text(x, y, f"{int(k[j, i])}/{int(n[j, i])}", ha="center", va="center", fontsize=7)
        ax.set_title(g.replace(" [", "\n["), fontsize=8)
        ax.set_xlabel("release body rate (deg/s)")
        ax.set_ylabel("release speed (m/s)")
    fig.colorbar(im, ax=axes[0].tolist(), label="success (%)")
    figs_before = len(figs)
    fig.savefig(out / "grid_rate_speed.png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    figs.insert(
        figs_before,
        (
            "grid_rate_speed.png",
            "Success over release body rate × release speed (successes/throws per cell).",
        ),
    )

    # success over release tilt
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for i, g in enumerate(names):
        grid = groups[g]["grid_tilt"]
        edges = np.array(grid["x_edges"])
        centres = 0.5 * (edges[1:] + edges[:-1])
        ps = [proportion(k, n) for k, n in zip(grid["k"], grid["n"])]
        m = [p.n > 0 for p in ps]
        ax.errorbar(
            centres[m],
            [100 * p.rate for p, mm in zip(ps, m) if mm],
            yerr=[
                [100 * (p.rate - p.lo) for p, mm in zip(ps, m) if mm],
                [100 * (p.hi - p.rate) for p, mm in zip(ps, m) if mm],
            ],
            fmt="o-",
            capsize=4,
            label=g,
            color=colors[i % len(colors)],
        )
    ax.axhline(100 * PAPER_SUCCESS, ls="--", color="k", lw=1)
    ax.set_xlabel("release tilt (deg; 180 = upside down)")
    ax.set_ylabel("success (%) with 95 % CI")
    ax.set_ylim(0, 100)
    ax.legend(fontsize=8)
    save(fig, "success_vs_tilt.png", "Success over release attitude (tilt of the thrust axis from vertical).")

    # failure classes
    fig, ax = plt.subplots(
        figsize=(7, 0.5 + 0.35 * max(1, sum(len(groups[g]["failure_classes"]) for g in names)))
    )
    labels, counts, cols = [], [], []
    for i, g in enumerate(names):
        for cls, f in groups[g]["failure_classes"].items():
            labels.append(f"{g}: {cls}")
            counts.append(f["count"])
            cols.append(colors[i % len(colors)])
    if labels:
        ax.barh(range(len(labels)), counts, color=cols)
        ax.set_yticks(range(len(labels)), labels, fontsize=8)
        ax.invert_yaxis()
    ax.set_xlabel("failed throws")
    save(fig, "failure_classes.png", "Failure classes (which stage, which condition).")

    # baseline comparison: uprighting, height lost, height hold
    fig, axes = plt.subplots(1, 4, figsize=(14, 3.5))
    panels = [
        ("m_launch_latency", "release → launch detected (s)"),
        ("dt_stage2", "release → upright, stage 2 (s)"),
        ("m_height_lost", "height lost (m)"),
        ("m_hold_height_err_max", "height hold: max |z − z_ref| (m)"),
    ]
    for ax, (col, label) in zip(axes, panels):
        data = [_col(_rows(df, g), col).dropna().to_numpy() for g in names]
        keep = [(g, d) for g, d in zip(names, data) if len(d)]
        if keep:
            ax.boxplot([d for _, d in keep], showfliers=False)
            ax.set_xticks(range(1, len(keep) + 1), [g for g, _ in keep], rotation=15, fontsize=8)
        ax.set_ylabel(label)
    save(
        fig,
        "uprighting_height.png",
        "Side by side: launch detection, time to upright, height lost, height hold (max true height error after settling, throws that reached the hold stage).",
    )

    # achieved / physical bound
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for i, g in enumerate(names):
        x = _col(_rows(df, g), "ratio_stage2").dropna()
        x = x[np.isfinite(x)]
        if len(x):
            ax.hist(
                np.clip(x, 0, 50),
                bins=40,
                alpha=0.5,
                label=f"{g} (median {np.median(x):.1f})",
                color=colors[i % len(colors)],
            )
    ax.set_xlabel("achieved release → stage 2 time / physical lower bound (clipped at 50)")
    ax.set_ylabel("throws")
    ax.legend(fontsize=8)
    save(fig, "ratio_to_bound.png", "How close the stage-1 uprighting comes to the time-optimal bound.")

    # a spread: success against each drawn parameter (the first group that has one)
    spread = next(
        ((g, groups[g]["by_true_parameter"]) for g in names if groups[g]["by_true_parameter"]), None
    )
    if spread is not None:
        g, params = spread
        cols = 4
        rows_ = -(-len(params) // cols)
        fig, axes = plt.subplots(rows_, cols, figsize=(3.3 * cols, 2.4 * rows_), squeeze=False)
        for ax, d in zip(axes.flat, params):
            centres = [0.5 * (b["lo"] + b["hi"]) for b in d["bins"]]
            rate = np.array([100 * (b["rate"] if b["rate"] is not None else np.nan) for b in d["bins"]])
            lo = np.array([100 * b["wilson95"][0] for b in d["bins"]])
            hi = np.array([100 * b["wilson95"][1] for b in d["bins"]])
            ax.errorbar(centres, rate, yerr=[rate - lo, hi - rate], fmt="o-", capsize=3)
            ax.set_title(d["param"], fontsize=8)
            ax.set_ylim(-3, 103)
            ax.tick_params(labelsize=7)
            ax.grid(alpha=0.3)
        for ax in list(axes.flat)[len(params) :]:
            ax.axis("off")
        fig.suptitle(
            f"{g}: success (%) per quartile of each drawn world parameter (SI units), 95 % CI", fontsize=9
        )
        save(
            fig,
            "success_vs_true.png",
            f"{g}: success against each parameter the spread drew (quartiles of its draws, 95 % Wilson "
            "intervals); the parameters whose quartiles differ most come first.",
        )
    return figs


def _rows(df: pd.DataFrame, group: str) -> pd.DataFrame:
    if not len(df):
        return df
    label = df["_group"] if "_group" in df.columns else label_groups(df)
    return df[label == group]


# ----------------------------------------------------------------------------------- HTML


def _fmt(x, digits=2, scale=1.0, unit=""):
    if x is None:
        return "–"
    return f"{x * scale:.{digits}f}{unit}"


def _html(numbers: dict, figs: list[tuple[str, str]], title: str) -> str:
    g = numbers["groups"]
    e = html.escape
    rows = []
    for name, r in g.items():
        lo, hi = r["wilson95"]
        rows.append(
            f"<tr><td>{e(name)}</td><td>{r['n']} ({r['undecided']})</td><td>{r['successes']}</td><td>{_fmt(r['success_rate'], 1, 100, ' %')}</td>"
            f"<td>[{_fmt(lo, 1, 100)}, {_fmt(hi, 1, 100)}] %</td><td>{e(r['vs_paper_85'])}</td>"
            f"<td>{_fmt(r['release_to_final_s']['median'], 2, 1, ' s')} (stage {r['final_stage']})</td><td>{_fmt(r['time_to_upright_s']['median'], 3, 1, ' s')}</td>"
            f"<td>{_fmt(r['launch_latency_s']['median'], 3, 1, ' s')}</td>"
            f"<td>{_fmt(r['height_lost_m']['median'], 2, 1, ' m')}</td><td>{_fmt(r['hold_height_err_max_m']['median'], 3, 1, ' m')}</td>"
            f"<td>{_fmt(r['ratio_stage2_to_bound']['median'], 1)} / {_fmt(r['ratio_stage3_to_bound']['median'], 1)}</td>"
            f"<td>{r['phys_unrecoverable']}</td></tr>"
        )
    env_rows = []
    for name, r in g.items():
        v = r["envelope_successful"]
        paper = v["paper"] or {}
        env_rows.append(
            f"<tr><td>{e(name)}</td><td>{_fmt(v['max_acc_imu'], 1)} / {_fmt(v['max_acc_truth'], 1)}</td><td>{_fmt(paper.get('acc'), 0)}</td>"
            f"<td>{_fmt(v['max_rate_imu_dps'], 0)} / {_fmt(v['max_rate_truth_dps'], 0)}</td><td>{_fmt(paper.get('rate_dps'), 0)}</td>"
            f"<td>{_fmt(v['max_speed_truth'], 2)}</td><td>{_fmt(paper.get('speed'), 1)}</td></tr>"
        )
    stage_rows = []
    for name, r in g.items():
        cells = "".join(f"<td>{_fmt(r['time_in_stage_s'][str(s)]['median'], 2)}</td>" for s in STAGES[:-1])
        cells += "".join(f"<td>{_fmt(r['release_to_stage_s'][str(s)]['median'], 2)}</td>" for s in STAGES)
        stage_rows.append(f"<tr><td>{e(name)}</td>{cells}</tr>")
    fail_rows = []
    for name, r in g.items():
        for cls, f in r["failure_classes"].items():
            fail_rows.append(
                f"<tr><td>{e(name)}</td><td>{e(cls)}</td><td>{f['count']}</td><td>{f['physically_unrecoverable']}</td>"
                f"<td>{e(', '.join(map(str, f['indices'])))}</td><td><code>{e(f['replay'])}</code></td></tr>"
            )
    true_rows = []
    for name, r in g.items():
        for d in r["by_true_parameter"]:
            cells = "".join(
                f"<td>{b['lo']:.4g} – {b['hi']:.4g}: {b['k']}/{b['n']} = {_fmt(b['rate'], 0, 100, ' %')}</td>"
                for b in d["bins"]
            )
            true_rows.append(
                f"<tr><td>{e(name)}</td><td>{e(d['param'])}</td>{cells}<td>{_fmt(d['spread'], 0, 100, ' %')}</td></tr>"
            )
    true_table = (
        "<h2>Success against each drawn world parameter (quartiles of its draws)</h2>"
        '<table id="by_true"><tr><th>campaign</th><th>parameter (SI)</th>'
        + "".join(f"<th>quartile {i + 1}</th>" for i in range(TRUE_BINS))
        + "<th>largest − smallest</th></tr>"
        + "".join(true_rows)
        + "</table>"
        if true_rows
        else ""
    )
    images = "\n".join(
        f'<figure><img src="{e(n)}" alt="{e(c)}"><figcaption>{e(c)}</figcaption></figure>' for n, c in figs
    )
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{e(title)}</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto}}table{{border-collapse:collapse;margin:1em 0}}
td,th{{border:1px solid #bbb;padding:3px 8px;font-size:90%}}th{{background:#eee}}img{{max-width:100%}}figure{{margin:1.5em 0}}</style></head>
<body><h1>{e(title)}</h1>
<p>Simulated throw campaigns reproducing Faessler et al., ICRA 2015, Sec. IV-B. Success as the README defines it
(with vision: position lock reached and held; without: the stage-3 height held), thresholds in params/sim.yaml. Intervals are 95 % Wilson score intervals; the paper reports a success rate above 85 % and recovery
within about 2–3 s.</p>
<h2>Success</h2>
<table id="success"><tr><th>campaign</th><th>throws decided (undecided)</th><th>successes</th><th>success rate</th><th>95 % CI</th><th>vs paper 85 %</th>
<th>median release→final stage</th><th>median release→upright</th><th>median launch latency</th><th>median height lost</th><th>median height-hold max error</th><th>median achieved / physical bound, stage 2 / stage 3</th><th>physically unrecoverable</th></tr>
{"".join(rows)}</table>
<h2>Envelope of successful throws (IMU / truth)</h2>
<table id="envelope"><tr><th>campaign</th><th>max acc (m/s²)</th><th>paper</th><th>max body rate (deg/s)</th><th>paper</th><th>max speed (m/s)</th><th>paper</th></tr>
{"".join(env_rows)}</table>
<h2>Stage timing (medians, s)</h2>
<table id="stages"><tr><th>campaign</th>{"".join(f"<th>in stage {s}</th>" for s in STAGES[:-1])}{"".join(f"<th>release→stage {s}</th>" for s in STAGES)}</tr>
{"".join(stage_rows)}</table>
<h2>Failure classes</h2>
<table id="failures"><tr><th>campaign</th><th>class</th><th>throws</th><th>of which physically unrecoverable</th><th>indices (first {MAX_REPLAY})</th><th>replay</th></tr>
{"".join(fail_rows)}</table>
{true_table}
<p>Whether a controller could have saved a failed throw: <code>quadrecover best-flight --campaign DIR --workers 2</code>
searches rotor commands that recover it through the simulator's dynamics (found = recoverable).</p>
{images}
<p>Numbers: <a href="report.json">report.json</a>.</p>
</body></html>
"""


def write_report(
    out_dir: str | Path, extra: list[str | Path] = (), companions: bool = True, figures: bool = True
) -> Path:
    """Write report.json, the PNG figures and report.html into `out_dir`; returns the HTML path."""
    out_dir = Path(out_dir)
    dirs = [out_dir] + [Path(d) for d in extra]
    if companions:
        dirs += [d for d in find_companions(out_dir) if d not in dirs]
    dirs = list(dict.fromkeys(d.resolve() for d in dirs))  # each campaign once
    df = load_campaigns(dirs)
    numbers = compute_report(df)
    numbers["campaigns"] = [str(d) for d in dirs]
    (out_dir / "report.json").write_text(json.dumps(numbers, indent=1, sort_keys=False) + "\n")
    decided = df[df["outcome"].astype(str) != "undecided"] if len(df) else df  # as the rates
    figs = _figures(numbers, decided, out_dir) if figures and len(decided) else []
    path = out_dir / "report.html"
    path.write_text(_html(numbers, figs, f"quadrecover campaign report: {out_dir.name}"))
    return path
