"""The campaign report: numbers (``report.json``), PNG figures and one self-contained HTML page.

``compute_report(df)`` turns store rows into plain numbers, grouped by (envelope, controller,
vo), so that a paper-stack campaign and an ArduPilot-baseline campaign on the same throws
appear side by side; ``write_report(dir)`` loads the campaign in `dir` (and companion
campaigns: sibling directories with the same envelope and seed but another controller or
VO, or any given with ``extra``), writes ``report.json``, the figures and ``report.html``.
Every number on the page comes from ``report.json``; a test recomputes them from the store.
The page embeds its figures (PNG as data URIs) and loads nothing else.

What is reported (the paper's Sec. IV-B): each campaign's success definition as flown
(position lock with vision; height hold for ``--vo none`` and the baseline, which have no
position source); the success rate with a 95 % Wilson interval against the paper's "more
than 85 %", over the decided throws (a run that ended before its hold window fitted, outcome
``undecided``, is counted apart: neither a success nor a failure); release-to-lock time,
compared with the paper's "within approximately two to three seconds" only when vision ran,
and time in each stage; success over release body rate × release speed and over release
tilt, and every throw as a point over its release state; failure classes with the throw
indices to replay and, per failure, ``best-flight``'s verdict read from ``best_flight.json``
in the campaign folder (``quadrecover best-flight --campaign DIR --json DIR/best_flight.json``:
recoverable = a recovering flight was found, not found = unknown, not searched); the envelope
table (max acceleration, body rate, speed over successful throws) against the paper's
25 m/s², 650 °/s, 3.6 m/s indoor and 40 m/s², 800 °/s, 6 m/s outdoor; the baseline's time to
upright, height lost and height hold; achieved time / physical bound; a sortable table of
every throw with the command that flies it again; and each campaign's provenance (spec,
``--set``/``--world-set``, git commit, versions). Compared campaigns are labelled by what
differs between them.
"""

from __future__ import annotations

import base64
import html
import json
import math
import shlex
import textwrap
import warnings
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
# best-flight's verdicts, read from each campaign folder if there:
# ``quadrecover best-flight --campaign DIR --json DIR/best_flight.json``
BEST_FLIGHT_FILE = "best_flight.json"
BEST_FLIGHT_WORLD = "campaign's true world"  # its rows' "world" when searched with --campaign
VERDICTS = ("recoverable", "not found", "not searched")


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


def success_definition(controller: str, vo: str, criteria=None) -> str:
    """What "recovered" meant for a campaign flown with `controller` and `vo`, in words, with
    the thresholds of ``params/sim.yaml`` (``sim.SuccessCriteria``)."""
    if criteria is None:
        from ..sim import load_criteria

        criteria = load_criteria()
    c = criteria
    if final_stage(controller, vo) == 5:
        return (
            f"position lock: stage 5 reached, then the true position within {c.lock_radius:g} m of the "
            f"locked point and above {c.min_height:g} m for {c.hold_window:g} s, held at the end of the run"
        )
    why = "ArduPilot Throw-mode baseline" if controller == "ardupilot" else "--vo none, stages 1–3"
    return (
        f"height hold ({why}, no position source): stage 3 reached and, from {c.settle_time:g} s "
        f"after it, the true height within {c.height_tolerance:g} m of the stage-3 reference to the "
        "end of the run, no ground contact after release"
    )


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


def verdicts_of(df: pd.DataFrame) -> pd.Series:
    """best-flight's verdict of each row (``_best_flight``; "not searched" without one)."""
    if "_best_flight" not in df.columns:
        return pd.Series("not searched", index=df.index)
    return df["_best_flight"].fillna("not searched").astype(str).replace("", "not searched")


def _verdict_counts(verdicts: pd.Series) -> dict:
    return {v: int((verdicts == v).sum()) for v in VERDICTS}


def group_numbers(df: pd.DataFrame, envelope: str, replay_dir: str | None = None, criteria=None) -> dict:
    """Every number of the report for one group of rows (one envelope, controller, VO)."""
    controller = str(df["controller"].iloc[0]) if "controller" in df.columns and len(df) else "paper"
    vo = str(df["vo"].iloc[0]) if "vo" in df.columns and len(df) else "own"
    final = final_stage(controller, vo)
    vision = final == 5
    outcomes = {str(o): int(c) for o, c in sorted(df["outcome"].astype(str).value_counts().items())}
    # a run that ended before its hold window fitted is neither a success nor a failure
    df = df[df["outcome"].astype(str) != "undecided"]
    success = _col(df, "success").fillna(0).astype(int)
    n, k = int(len(df)), int(success.sum())
    p = proportion(k, n)
    ok = df[success > 0]
    out = {
        "controller": controller,
        "vo": vo,
        "success_definition": success_definition(controller, vo, criteria),
        "vision": vision,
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
    }
    # the paper's 2–3 s is release to position lock: a height hold (stage 3) is not compared
    to_final = _col(ok, f"dt_stage{final}").dropna().to_numpy()
    out["within_paper_3s"] = int(np.sum(to_final <= PAPER_RECOVERY_TIME[1])) if vision else None
    out["vs_paper_recovery_time"] = (
        {
            "median_s": _finite(np.median(to_final)) if len(to_final) else None,
            "within_3s": out["within_paper_3s"],
            "n": len(to_final),
        }
        if vision
        else None
    )
    # failure classes with the throws to replay
    failures = {}
    bad = df[success == 0]
    bad_verdicts = verdicts_of(bad)
    out["best_flight"] = _verdict_counts(bad_verdicts)
    for cls, rows in sorted(
        bad.groupby(bad["failure_class"].fillna("").astype(str)), key=lambda kv: (-len(kv[1]), kv[0])
    ):
        idx = sorted(int(i) for i in rows["idx"])
        failures[cls or "unclassified"] = {
            "count": len(idx),
            "physically_unrecoverable": int(_col(rows, "phys_unrecoverable").fillna(0).sum()),
            "best_flight": _verdict_counts(bad_verdicts.loc[rows.index]),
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
    """Report numbers of all groups in `df` (rows of one or several campaigns). A group is
    shown by its ``label`` (column ``_label``: what differs between the compared campaigns)."""
    from ..sim import load_criteria

    criteria = load_criteria()
    groups = {}
    if len(df):
        if "_group" not in df.columns:
            df = df.assign(_group=label_groups(df))
        for name, rows in df.groupby("_group", sort=True):
            envelope = str(rows["envelope"].iloc[0]) if "envelope" in rows else "outdoor"
            replay = str(rows["_campaign"].iloc[0]) if "_campaign" in rows else (replay_dirs or {}).get(name)
            g = group_numbers(
                rows.drop(columns=["_group", "_campaign", "_label"], errors="ignore"),
                envelope,
                replay,
                criteria,
            )
            label = str(rows["_label"].iloc[0]) if "_label" in rows else name
            groups[name] = {"label": label, "campaign": replay, **g}
    return {
        "paper": {
            "success": PAPER_SUCCESS,
            "recovery_time_s": list(PAPER_RECOVERY_TIME),
            "envelope": PAPER_ENVELOPE,
        },
        "groups": groups,
        "outcome_differences": outcome_differences(df),
    }


def outcome_differences(df: pd.DataFrame) -> dict:
    """The throws every compared campaign flew (same envelope, seed and index) whose outcome
    or failure class differs between them: {"shared": how many were flown by all, "throws":
    [{"idx", "outcomes": {group: "outcome failure_class"}}]}; none with one campaign."""
    if not len(df) or "_group" not in df.columns or df["_group"].nunique() < 2:
        return {"shared": 0, "throws": []}
    key = df["envelope"].astype(str) + "/" + df["seed"].astype(str) + "/" + df["idx"].astype(str)
    what = (df["outcome"].astype(str) + " " + df["failure_class"].fillna("").astype(str)).str.strip()
    table = pd.DataFrame({"key": key, "idx": df["idx"], "group": df["_group"], "what": what})
    wide = table.pivot_table(index=["key", "idx"], columns="group", values="what", aggfunc="first").dropna()
    differ = wide[wide.nunique(axis=1) > 1]
    return {
        "shared": len(wide),
        "throws": [{"idx": int(idx), "outcomes": dict(row)} for (_, idx), row in differ.iterrows()],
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


def best_flight_verdicts(out_dir: Path) -> tuple[dict[int, str], dict]:
    """best-flight's verdict per throw index from ``BEST_FLIGHT_FILE`` in `out_dir` ("recoverable"
    or "not found"), and what was read: {file, rows, used, ignored, note}. Only rows searched
    in the campaign's true world count (``best-flight --campaign``; rows of ``--index`` alone
    searched the nominal world, which need not be the campaign's). An unreadable file is
    reported, not raised: the report of a finished campaign must still be written."""
    path = Path(out_dir) / BEST_FLIGHT_FILE
    info = {"file": str(path), "rows": 0, "used": 0, "ignored": 0, "note": ""}
    if not path.is_file():
        info["note"] = "absent"
        return {}, info
    try:
        rows = json.loads(path.read_text())
        if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
            raise ValueError("not a list of rows")
        found = {}
        for r in rows:
            if r.get("world") != BEST_FLIGHT_WORLD:
                info["ignored"] += 1
                continue
            found[int(r["index"])] = "recoverable" if bool(r["best_flight_recovers"]) else "not found"
    except (ValueError, KeyError, TypeError, UnicodeDecodeError) as exc:
        info["note"] = f"unreadable ({type(exc).__name__}: {exc})"[:200]
        return {}, info
    info.update(rows=len(rows), used=len(found))
    if info["ignored"]:
        info["note"] = (
            f"{info['ignored']} rows not searched in this campaign's world (run best-flight --campaign)"
        )
    return found, info


def campaign_info(out_dir: Path) -> dict:
    """What ``campaign.json`` says a campaign was (spec, versions, created, code changes), the
    command that flies it again and its best-flight file; {} fields when it has none."""
    from ..campaign.spec import CampaignSpec, read_campaign_json

    try:
        doc = read_campaign_json(out_dir)
    except (FileNotFoundError, ValueError):
        doc = {}
    spec = doc.get("spec", {})
    try:  # an older campaign.json lacks later fields: their defaults are what it flew
        spec = CampaignSpec.from_json(spec).to_json() if spec else spec
    except (ValueError, TypeError):
        pass
    _, bf = best_flight_verdicts(out_dir)
    return {
        "dir": str(out_dir),
        "created": doc.get("created", ""),
        "spec": spec,
        "versions": doc.get("versions", {}),
        "code_changes": doc.get("code_changes", []),
        "command": campaign_command(spec, out_dir) if spec else "",
        "best_flight": bf,
    }


def _yaml_value(v) -> str:
    """A --set/--world-set value as its flag takes it (YAML; JSON is YAML)."""
    import yaml

    if isinstance(v, str):
        try:
            if yaml.safe_load(v) == v:
                return v
        except yaml.YAMLError:
            pass
    return json.dumps(v, separators=(",", ":"))


def _spec_flags(spec: dict) -> list[str]:
    """The flags that ``campaign`` and ``throw`` share, for a stored spec's non-default values."""
    out = ["--vo", str(spec.get("vo", "own"))]
    if spec.get("controller", "paper") != "paper":
        out += ["--controller", str(spec["controller"])]
    if float(spec.get("envelope_scale", 1.0)) != 1.0:
        out += ["--envelope-scale", repr(float(spec["envelope_scale"]))]
    if float(spec.get("duration", 10.0)) != 10.0:
        out += ["--duration", repr(float(spec["duration"]))]
    if spec.get("vehicle_spread", "none") != "none":
        out += ["--vehicle-spread", str(spec["vehicle_spread"])]
    if spec.get("faults"):
        out += ["--faults", *map(str, spec["faults"])]
    if spec.get("binning") is not None:
        out += ["--binning", str(spec["binning"])]
    if spec.get("link", "inprocess") != "inprocess":
        out += ["--link", str(spec["link"])] + (["--realtime"] if spec.get("link_realtime") else [])
    for flag, key in (("--set", "config_overrides"), ("--world-set", "world_overrides")):
        if spec.get(key):
            out += [flag, *(f"{k}={_yaml_value(v)}" for k, v in sorted(spec[key].items()))]
    return out


def refly_command(spec: dict, index: int) -> str:
    """The ``quadrecover throw`` command that flies throw `index` of a campaign with `spec`
    again, in the same world, without the campaign folder (``throw --campaign DIR --index i``
    is the same with it): today's flags, ``--seed`` the campaign's master seed and ``--index``
    the throw."""
    parts = ["quadrecover", "throw", "--envelope", str(spec.get("envelope", "outdoor"))]
    parts += ["--seed", str(spec.get("seed", 0)), "--index", str(int(index)), *_spec_flags(spec)]
    return shlex.join(parts)


def campaign_command(spec: dict, out_dir: Path) -> str:
    """The ``quadrecover campaign`` command that flies the campaign with `spec` again."""
    parts = ["quadrecover", "campaign", "--envelope", str(spec.get("envelope", "outdoor"))]
    parts += ["--throws", str(spec.get("throws", 0)), "--seed", str(spec.get("seed", 0)), *_spec_flags(spec)]
    if not spec.get("stop_when_decided", False):  # campaign only (throw always flies it all)
        parts.append("--full-duration")
    return shlex.join([*parts, "--out", str(out_dir)])


def _flown_as(info: dict) -> dict[str, str]:
    """A campaign's settings as flag → value (throws left out: the counts are on the page)."""
    spec = info["spec"]
    out = {
        "--envelope": str(spec.get("envelope", "")),
        "--seed": str(spec.get("seed", "")),
        "--vo": str(spec.get("vo", "")),
        "--controller": str(spec.get("controller", "")),
        "--faults": " ".join(map(str, spec.get("faults", []))) or "none",
        "--duration": f"{spec.get('duration', '')}",
        "--envelope-scale": f"{spec.get('envelope_scale', '')}",
        "--vehicle-spread": str(spec.get("vehicle_spread", "")),
        "--binning": str(spec.get("binning") or "the files'"),
        "--link": str(spec.get("link", "inprocess")) + (" --realtime" if spec.get("link_realtime") else ""),
    }
    for flag, key in (("--set", "config_overrides"), ("--world-set", "world_overrides")):
        for k, v in sorted((spec.get(key) or {}).items()):
            out[f"{flag} {k}"] = _yaml_value(v)
    out["code"] = str(info["versions"].get("git", ""))[:10] or "unknown"
    return out


def compared_labels(infos: list[dict]) -> dict[str, str]:
    """Each campaign's label: what differs between the campaigns shown together. The first
    campaign (the report's own) is the reference: it is named by its values of the settings
    that differ (without the overrides it does not set), every other one by where it differs
    from it ("no --set KEY" for an override it lacks). A label that says nothing, or the same
    as another's, gets the folder's name. One campaign alone: "" (nothing to compare)."""
    if len(infos) < 2:
        return {i["dir"]: "" for i in infos}
    flown = [_flown_as(i) for i in infos]
    keys = list(dict.fromkeys(k for f in flown for k in f))
    differs = [k for k in keys if len({f.get(k) for f in flown}) > 1]

    def piece(f, k):
        if k not in f:
            return f"no {k}"
        return f"{k}={f[k]}" if k.startswith(("--set ", "--world-set ")) else f"{k} {f[k]}"

    ref = flown[0]
    labels = {infos[0]["dir"]: ", ".join(piece(ref, k) for k in differs if k in ref)}
    for info, f in zip(infos[1:], flown[1:]):
        labels[info["dir"]] = ", ".join(piece(f, k) for k in differs if f.get(k) != ref.get(k))
    counts = pd.Series(list(labels.values())).value_counts()
    return {
        d: (f"{v} [{Path(d).name}]" if v and counts[v] > 1 else v or Path(d).name) for d, v in labels.items()
    }


def load_campaigns(dirs: list[Path], infos: list[dict] | None = None) -> pd.DataFrame:
    """Rows of every campaign in `dirs`, with their directory (``_campaign``), group
    (``_group``), label (``_label``, what differs between the campaigns) and best-flight
    verdict (``_best_flight``: "recoverable", "not found", "not searched"; "" for a success)."""
    from ..campaign.store import load_results

    infos = infos if infos is not None else [campaign_info(Path(d)) for d in dirs]
    labels = compared_labels(infos)
    frames = []
    for d in dirs:
        rows = load_results(d)
        verdicts, _ = best_flight_verdicts(Path(d))
        failed = _col(rows, "success").fillna(0) == 0
        found = pd.Series(
            [verdicts.get(int(i), "not searched") if i == i else "not searched" for i in _col(rows, "idx")],
            index=rows.index,
            dtype=object,
        )
        frames.append(
            rows.assign(_campaign=str(d), _label=labels.get(str(d), ""), _best_flight=found.where(failed, ""))
        )
    df = pd.concat(frames, ignore_index=True).copy() if frames else pd.DataFrame()
    if len(df):
        df["_group"] = label_groups(df)
        # a lone campaign has nothing to differ from: its group's name
        df["_label"] = df["_label"].where(df["_label"] != "", df["_group"])
    return df


# ----------------------------------------------------------------------------------- figures


def _figures(
    numbers: dict, df: pd.DataFrame, out: Path, every: pd.DataFrame | None = None
) -> list[tuple[str, str]]:
    """The PNG figures in `out` from the decided rows `df` (and, for the per-throw scatter,
    `every` row): [(file name, caption)]. Groups are shown by their labels."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = numbers["groups"]
    names = list(groups)
    # labels say what differs between campaigns and can be long: wrapped, legends beside the axes
    shown = {g: textwrap.fill(groups[g].get("label", g), 40) for g in names}
    figs = []

    def legend(ax):
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))

    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]

    def save(fig, name, caption):
        with warnings.catch_warnings():  # a crowded figure (many campaigns) keeps its own layout
            warnings.simplefilter("ignore", UserWarning)
            fig.tight_layout()
        fig.savefig(out / name, dpi=110, bbox_inches="tight")
        plt.close(fig)
        figs.append((name, caption))

    # success rate with Wilson CI, one row per campaign
    fig, ax = plt.subplots(figsize=(7, 1.2 + 0.6 * len(names)))
    for i, g in enumerate(names):
        r = groups[g]
        if r["success_rate"] is None:
            continue
        lo, hi = r["wilson95"]
        ax.errorbar(
            [100 * r["success_rate"]],
            [i],
            xerr=[[100 * (r["success_rate"] - lo)], [100 * (hi - r["success_rate"])]],
            fmt="o",
            capsize=6,
            color=colors[i % len(colors)],
        )
    ax.axvline(100 * PAPER_SUCCESS, ls="--", color="k", label="paper: > 85 %")
    ax.set_yticks(range(len(names)), [shown[g] for g in names], fontsize=8)
    ax.set_ylim(len(names) - 0.5, -0.5)
    ax.set_xlabel("success rate (%) with 95 % Wilson CI")
    ax.set_xlim(0, 100)
    legend(ax)
    save(
        fig,
        "success_rate.png",
        "Success rate per campaign with 95 % Wilson interval, against the paper's 85 %.",
    )

    # release-to-lock time
    fig, ax = plt.subplots(figsize=(9, 3.5))
    for i, g in enumerate(names):
        rows = _rows(df, g)
        final = groups[g]["final_stage"]
        x = _col(rows[_col(rows, "success") > 0], f"dt_stage{final}").dropna()
        if len(x):
            ax.hist(
                x,
                bins=30,
                alpha=0.5,
                label=f"{shown[g]}: stage {final} (median {np.median(x):.2f} s)",
                color=colors[i % len(colors)],
            )
    # the paper's 2–3 s is to position lock: shown only beside campaigns that locked
    vision = any(groups[g]["vision"] for g in names)
    if vision:
        ax.axvspan(*PAPER_RECOVERY_TIME, color="grey", alpha=0.2, label="paper: 2–3 s to position lock")
    ax.set_xlabel("release → final stage (s): 5 = position lock, 3 = height hold; successful throws")
    ax.set_ylabel("throws")
    legend(ax)
    save(
        fig,
        "time_to_lock.png",
        "Time from release to the final stage (position lock, stage 5; height hold, stage 3, for runs without a position source) over successful throws"
        + (
            ", against the paper's 2–3 s to position lock."
            if vision
            else " (no campaign here locked a position: the paper's 2–3 s is not compared)."
        ),
    )

    # time in each stage
    fig, ax = plt.subplots(figsize=(9, 3.5))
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
            ax.plot([], [], color=colors[i % len(colors)], lw=6, alpha=0.5, label=shown[g])
    ax.set_xticks(STAGES[:-1], [f"stage {s}" for s in STAGES[:-1]])
    ax.set_ylabel("time in stage (s)")
    legend(ax)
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
        ax.set_title(shown[g].replace(" [", "\n["), fontsize=8)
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
    fig, ax = plt.subplots(figsize=(9, 3.5))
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
            label=shown[g],
            color=colors[i % len(colors)],
        )
    ax.axhline(100 * PAPER_SUCCESS, ls="--", color="k", lw=1)
    ax.set_xlabel("release tilt (deg; 180 = upside down)")
    ax.set_ylabel("success (%) with 95 % CI")
    ax.set_ylim(0, 100)
    legend(ax)
    save(fig, "success_vs_tilt.png", "Success over release attitude (tilt of the thrust axis from vertical).")

    # failure classes
    fig, ax = plt.subplots(
        figsize=(7, 0.5 + 0.35 * max(1, sum(len(groups[g]["failure_classes"]) for g in names)))
    )
    labels, counts, cols = [], [], []
    for i, g in enumerate(names):
        for cls, f in groups[g]["failure_classes"].items():
            labels.append(f"{shown[g]}: {cls}")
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
            ax.set_xticks(range(1, len(keep) + 1), [textwrap.fill(shown[g], 24) for g, _ in keep], fontsize=6)
        ax.set_ylabel(label)
    save(
        fig,
        "uprighting_height.png",
        "Side by side: launch detection, time to upright, height lost, height hold (max true height error after settling, throws that reached the hold stage).",
    )

    # achieved / physical bound
    fig, ax = plt.subplots(figsize=(9, 3.5))
    for i, g in enumerate(names):
        x = _col(_rows(df, g), "ratio_stage2").dropna()
        x = x[np.isfinite(x)]
        if len(x):
            ax.hist(
                np.clip(x, 0, 50),
                bins=40,
                alpha=0.5,
                label=f"{shown[g]} (median {np.median(x):.1f})",
                color=colors[i % len(colors)],
            )
    ax.set_xlabel("achieved release → stage 2 time / physical lower bound (clipped at 50)")
    ax.set_ylabel("throws")
    legend(ax)
    save(
        fig,
        "ratio_to_bound.png",
        "How close the stage-1 uprighting comes to the time-optimal bound (analysis/limits.py; in still air).",
    )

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
            f"{groups[g].get('label', g)}: success (%) per quartile of each drawn world parameter (SI units), 95 % CI",
            fontsize=9,
        )
        save(
            fig,
            "success_vs_true.png",
            f"{groups[g].get('label', g)}: success against each parameter the spread drew (quartiles of its draws, 95 % Wilson "
            "intervals); the parameters whose quartiles differ most come first.",
        )
    figs.insert(1, _scatter(groups, shown, df if every is None else every, out, plt))
    return figs


SCATTER_PANELS = (  # (x, y) release-state columns, with their axis labels
    ("rel_rate_dps", "release body rate (deg/s)", "rel_speed", "release speed (m/s)"),
    ("rel_tilt_deg", "release tilt (deg; 180 = upside down)", "rel_rate_dps", "release body rate (deg/s)"),
    ("rel_vz", "release vertical speed (m/s)", "rel_height", "release height (m)"),
)


def _scatter(groups: dict, shown: dict, df: pd.DataFrame, out: Path, plt) -> tuple[str, str]:
    """Every throw as a point over its release state, coloured by outcome and failure class:
    one row of panels per group, the same colour for a class in every row."""
    names = list(groups)
    classes = sorted({c for g in names for c in groups[g]["failure_classes"]})
    palette = [c for i, c in enumerate(plt.get_cmap("tab10").colors) if i != 2]  # green is success
    colour = {c: palette[i % len(palette)] for i, c in enumerate(classes)}
    fig, axes = plt.subplots(len(names), len(SCATTER_PANELS), figsize=(13, 3.4 * len(names)), squeeze=False)
    for row, g in zip(axes, names):
        rows = _rows(df, g)
        outcome = rows["outcome"].astype(str) if len(rows) else pd.Series(dtype=str)
        ok = _col(rows, "success").fillna(0) > 0
        undecided = outcome == "undecided"
        cls = (
            rows["failure_class"].fillna("").astype(str).replace("", "unclassified") if len(rows) else outcome
        )
        for ax, (x, xl, y, yl) in zip(row, SCATTER_PANELS):
            xv, yv = _col(rows, x), _col(rows, y)
            ax.scatter(
                xv[ok], yv[ok], s=9, color="tab:green", alpha=0.6, label=f"recovered ({int(ok.sum())})"
            )
            for c in classes:
                m = ~ok & ~undecided & (cls == c)
                if m.any():
                    ax.scatter(xv[m], yv[m], s=16, color=colour[c], marker="x", label=f"{c} ({int(m.sum())})")
            if undecided.any():
                ax.scatter(
                    xv[undecided],
                    yv[undecided],
                    s=12,
                    color="grey",
                    marker="s",
                    label=f"undecided ({int(undecided.sum())})",
                )
            ax.set_xlabel(xl, fontsize=8)
            ax.set_ylabel(yl, fontsize=8)
            ax.tick_params(labelsize=7)
            ax.grid(alpha=0.3)
        row[0].set_title(shown[g], fontsize=9, loc="left")
        if row[-1].get_legend_handles_labels()[0]:
            row[-1].legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5))
    name = "success_vs_release.png"
    fig.tight_layout()
    fig.savefig(out / name, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return (
        name,
        "Every throw over its release state (body rate × speed, tilt × body rate, vertical speed × height): "
        "recovered in green, failures by class, undecided in grey.",
    )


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


THROW_COLUMNS = (  # the per-throw table: (key, header, digits; None = text)
    ("campaign", "campaign (folder)", None),
    ("idx", "throw", None),
    ("outcome", "outcome", None),
    ("failure_class", "failure class", None),
    ("best_flight", "best-flight", None),
    ("rel_height", "release height (m)", 2),
    ("rel_speed", "release speed (m/s)", 2),
    ("rel_vz", "release vz (m/s)", 2),
    ("rel_rate_dps", "release body rate (deg/s)", 0),
    ("rel_tilt_deg", "release tilt (deg)", 0),
    ("release_to_final_s", "release → final stage (s)", 2),
    ("command", "fly it again", None),
)


def throw_table(df: pd.DataFrame, infos: list[dict]) -> list[dict]:
    """One row per throw of every campaign (``THROW_COLUMNS``), with the command that flies it again."""
    if not len(df):
        return []
    specs = {i["dir"]: i["spec"] for i in infos}
    out = []
    for _, r in df.sort_values(["_group", "idx"]).iterrows():
        spec = specs.get(str(r.get("_campaign", "")), {})
        final = final_stage(str(r.get("controller", "paper")), str(r.get("vo", "own")))
        row = {
            "group": str(r["_group"]),
            "label": str(r.get("_label", r["_group"])),
            "campaign": Path(str(r["_campaign"])).name if "_campaign" in r else str(r["_group"]),
            "idx": int(r["idx"]),
            "outcome": str(r.get("outcome", "")),
            "failure_class": str(r.get("failure_class") or ""),
            "best_flight": str(r.get("_best_flight") or ""),
            "release_to_final_s": _finite(pd.to_numeric(r.get(f"dt_stage{final}"), errors="coerce"))
            if pd.to_numeric(r.get("success"), errors="coerce") == 1
            else None,
            "command": refly_command(spec, int(r["idx"])) if spec else "",
        }
        for key in ("rel_height", "rel_speed", "rel_vz", "rel_rate_dps", "rel_tilt_deg"):
            row[key] = _finite(pd.to_numeric(r.get(key), errors="coerce"))
        out.append(row)
    return out


PROVENANCE_ROWS = (  # (header, function of a campaign_info)
    ("label", lambda i, labels: labels.get(i["dir"], "")),
    ("directory", lambda i, _: i["dir"]),
    ("created", lambda i, _: i["created"]),
    ("flown with", lambda i, _: i["command"]),
    ("envelope", lambda i, _: i["spec"].get("envelope", "")),
    ("throws", lambda i, _: i["spec"].get("throws", "")),
    ("master seed", lambda i, _: i["spec"].get("seed", "")),
    ("--vo", lambda i, _: i["spec"].get("vo", "")),
    ("--controller", lambda i, _: i["spec"].get("controller", "")),
    ("--faults", lambda i, _: " ".join(map(str, i["spec"].get("faults", []))) or "none"),
    ("--duration (s)", lambda i, _: i["spec"].get("duration", "")),
    (
        "throws stopped when decided",
        lambda i, _: {True: "yes", False: "no (--full-duration)"}.get(i["spec"].get("stop_when_decided"), ""),
    ),
    ("--envelope-scale", lambda i, _: i["spec"].get("envelope_scale", "")),
    ("--vehicle-spread", lambda i, _: i["spec"].get("vehicle_spread", "")),
    (
        "--set",
        lambda i, _: (
            "\n".join(
                f"{k}={_yaml_value(v)}" for k, v in sorted((i["spec"].get("config_overrides") or {}).items())
            )
            or "none"
        ),
    ),
    (
        "--world-set",
        lambda i, _: (
            "\n".join(
                f"{k}={_yaml_value(v)}" for k, v in sorted((i["spec"].get("world_overrides") or {}).items())
            )
            or "none"
        ),
    ),
    ("git commit", lambda i, _: i["versions"].get("git", "") or "unknown"),
    *(
        (name, lambda i, _, name=name: i["versions"].get(name, ""))
        for name in ("quadrecover", "python", "numpy", "numba", "scipy", "pandas")
    ),
    (
        "resumed with other code",
        lambda i, _: (
            "\n".join(
                f"{c.get('at', '')}: git {str(c.get('versions', {}).get('git', ''))[:10]}"
                for c in i["code_changes"]
            )
            or "no"
        ),
    ),
    (
        BEST_FLIGHT_FILE,
        lambda i, _: (
            f"verdicts on {i['best_flight']['used']} throw(s)"
            + (f"; {i['best_flight']['note']}" if i["best_flight"]["note"] else "")
            if i["best_flight"]["note"] != "absent"
            else "absent"
        ),
    ),
)


def provenance(infos: list[dict], labels: dict[str, str]) -> list[dict]:
    """The provenance table: [{row, values (one per campaign), differs}]."""
    out = []
    for name, get in PROVENANCE_ROWS:
        values = [str(get(i, labels)) for i in infos]
        out.append({"row": name, "values": values, "differs": len(set(values)) > 1})
    return out


SORT_SCRIPT = """
for (const th of document.querySelectorAll("table.sortable thead th")) {
  th.title = "click to sort";
  th.addEventListener("click", () => {
    const body = th.closest("table").tBodies[0], i = th.cellIndex;
    const asc = th.dataset.order !== "asc";
    for (const h of th.parentNode.children) delete h.dataset.order;
    th.dataset.order = asc ? "asc" : "desc";
    const key = (r) => {
      const t = r.cells[i].dataset.v ?? r.cells[i].textContent, x = parseFloat(t);
      return Number.isNaN(x) ? t : x;
    };
    const rows = [...body.rows].sort((a, b) => {
      const x = key(a), y = key(b);
      const c = typeof x === typeof y ? (x < y ? -1 : x > y ? 1 : 0) : typeof x === "number" ? -1 : 1;
      return asc ? c : -c;
    });
    body.append(...rows);
  });
}
"""


def _data_uri(path: Path) -> str:
    return "data:image/png;base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def _html(numbers: dict, figs: list[tuple[str, str]], title: str, out_dir: Path) -> str:
    g = numbers["groups"]
    e = html.escape

    def lab(name):
        return e(g[name].get("label", name))

    definitions = "".join(
        f"<tr><td>{lab(name)}</td><td>{e(r['success_definition'])}</td></tr>" for name, r in g.items()
    )
    rows = []
    for name, r in g.items():
        lo, hi = r["wilson95"]
        paper = r["vs_paper_recovery_time"]
        vs_paper = (
            f"median {_fmt(paper['median_s'], 2, 1, ' s')}; {paper['within_3s']} of {paper['n']} within 3 s"
            if paper
            else "not compared: no position lock without vision"
        )
        rows.append(
            f"<tr><td>{lab(name)}</td><td>{r['n']} ({r['undecided']})</td><td>{r['successes']}</td><td>{_fmt(r['success_rate'], 1, 100, ' %')}</td>"
            f"<td>[{_fmt(lo, 1, 100)}, {_fmt(hi, 1, 100)}] %</td><td>{e(r['vs_paper_85'])}</td>"
            f"<td>{_fmt(r['release_to_final_s']['median'], 2, 1, ' s')} (stage {r['final_stage']})</td><td>{e(vs_paper)}</td>"
            f"<td>{_fmt(r['time_to_upright_s']['median'], 3, 1, ' s')}</td>"
            f"<td>{_fmt(r['launch_latency_s']['median'], 3, 1, ' s')}</td>"
            f"<td>{_fmt(r['height_lost_m']['median'], 2, 1, ' m')}</td><td>{_fmt(r['hold_height_err_max_m']['median'], 3, 1, ' m')}</td>"
            f"<td>{_fmt(r['ratio_stage2_to_bound']['median'], 1)} / {_fmt(r['ratio_stage3_to_bound']['median'], 1)}</td></tr>"
        )
    env_rows = []
    for name, r in g.items():
        v = r["envelope_successful"]
        paper = v["paper"] or {}
        env_rows.append(
            f"<tr><td>{lab(name)}</td><td>{_fmt(v['max_acc_imu'], 1)} / {_fmt(v['max_acc_truth'], 1)}</td><td>{_fmt(paper.get('acc'), 0)}</td>"
            f"<td>{_fmt(v['max_rate_imu_dps'], 0)} / {_fmt(v['max_rate_truth_dps'], 0)}</td><td>{_fmt(paper.get('rate_dps'), 0)}</td>"
            f"<td>{_fmt(v['max_speed_truth'], 2)}</td><td>{_fmt(paper.get('speed'), 1)}</td></tr>"
        )
    stage_rows = []
    for name, r in g.items():
        cells = "".join(f"<td>{_fmt(r['time_in_stage_s'][str(s)]['median'], 2)}</td>" for s in STAGES[:-1])
        cells += "".join(f"<td>{_fmt(r['release_to_stage_s'][str(s)]['median'], 2)}</td>" for s in STAGES)
        stage_rows.append(f"<tr><td>{lab(name)}</td>{cells}</tr>")
    fail_rows = []
    for name, r in g.items():
        for cls, f in r["failure_classes"].items():
            verdicts = "".join(f"<td>{f['best_flight'][v]}</td>" for v in VERDICTS)
            fail_rows.append(
                f"<tr><td>{lab(name)}</td><td>{e(cls)}</td><td>{f['count']}</td>{verdicts}"
                f"<td>{e(', '.join(map(str, f['indices'])))}</td><td><code>{e(f['replay'])}</code></td></tr>"
            )
    n_bound = sum(f["physically_unrecoverable"] for r in g.values() for f in r["failure_classes"].values())
    n_failed = sum(f["count"] for r in g.values() for f in r["failure_classes"].values())
    true_rows = []
    for name, r in g.items():
        for d in r["by_true_parameter"]:
            cells = "".join(
                f"<td>{b['lo']:.4g} – {b['hi']:.4g}: {b['k']}/{b['n']} = {_fmt(b['rate'], 0, 100, ' %')}</td>"
                for b in d["bins"]
            )
            true_rows.append(
                f"<tr><td>{lab(name)}</td><td>{e(d['param'])}</td>{cells}<td>{_fmt(d['spread'], 0, 100, ' %')}</td></tr>"
            )
    true_table = (
        "<h2>Success against each drawn world parameter (quartiles of its draws)</h2>"
        '<div class="scroll"><table id="by_true"><tr><th>campaign</th><th>parameter (SI)</th>'
        + "".join(f"<th>quartile {i + 1}</th>" for i in range(TRUE_BINS))
        + "<th>largest − smallest</th></tr>"
        + "".join(true_rows)
        + "</table></div>"
        if true_rows
        else ""
    )
    diff = numbers.get("outcome_differences") or {"shared": 0, "throws": []}
    differences = ""
    if len(g) > 1:
        names = list(g)
        head = "".join(f"<th>{lab(n)}</th>" for n in names)
        body = "".join(
            f"<tr><td>{d['idx']}</td>"
            + "".join(f"<td>{e(d['outcomes'].get(n, '–'))}</td>" for n in names)
            + "</tr>"
            for d in diff["throws"]
        )
        differences = (
            f"<h2>Throws flown differently</h2><p>{diff['shared']} throws were flown by every campaign here "
            f"(same envelope, seed and index); {len(diff['throws'])} of them ended differently:</p>"
            f'<div class="scroll"><table id="differences"><tr><th>throw</th>{head}</tr>{body}</table></div>'
        )
    images = "\n".join(
        f'<figure><img src="{_data_uri(out_dir / n)}" alt="{e(c)}"><figcaption>{e(c)}</figcaption></figure>'
        for n, c in figs
    )

    def cell(row, key, digits):
        v = row[key]
        if digits is None:
            text = "–" if v in ("", None) else str(v)
            return f"<td><code>{e(text)}</code></td>" if key == "command" and v else f"<td>{e(text)}</td>"
        if v is None:
            return "<td>–</td>"
        return f'<td data-v="{v!r}">{v:.{digits}f}</td>'

    throws = "".join(
        "<tr>" + "".join(cell(t, k, d) for k, _, d in THROW_COLUMNS) + "</tr>" for t in numbers["throws"]
    )
    throw_head = "".join(f"<th>{e(h)}</th>" for _, h, _ in THROW_COLUMNS)
    prov = numbers["provenance"]
    prov_head = "".join(f"<th>{e(Path(i['dir']).name)}</th>" for i in prov["campaigns"])
    prov_rows = "".join(
        f"<tr{' class=differs' if r['differs'] else ''}><th>{e(r['row'])}</th>"
        + "".join(f"<td>{e(v).replace(chr(10), '<br>')}</td>" for v in r["values"])
        + "</tr>"
        for r in prov["rows"]
    )
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{e(title)}</title>
<style>body{{font-family:sans-serif;max-width:1200px;margin:2em auto}}table{{border-collapse:collapse;margin:1em 0}}
td,th{{border:1px solid #bbb;padding:3px 8px;font-size:90%;vertical-align:top}}th{{background:#eee}}img{{max-width:100%}}figure{{margin:1.5em 0}}
table.sortable thead th{{cursor:pointer;position:sticky;top:0}}th[data-order=asc]::after{{content:" ▲"}}th[data-order=desc]::after{{content:" ▼"}}
.scroll{{max-height:40em;overflow:auto}}.wide{{overflow-x:auto}}#throws code{{white-space:nowrap}}tr.differs td,tr.differs th{{background:#fff3c4}}code{{font-size:85%}}</style></head>
<body><h1>{e(title)}</h1>
<p>Simulated throw campaigns reproducing Faessler et al., ICRA 2015, Sec. IV-B. Intervals are 95 % Wilson score
intervals; the paper reports a success rate above 85 % and recovery (release to position lock) within about
2–3 s. Rates are over the decided throws; undecided runs (the run ended inside a hold window) are counted apart.
Compared campaigns are named by what differs between them (Provenance, below).</p>
<h2>Success as flown</h2>
<table id="definitions"><tr><th>campaign</th><th>a throw is recovered when (thresholds of params/sim.yaml)</th></tr>
{definitions}</table>
<h2>Success</h2>
<div class="wide"><table id="success"><tr><th>campaign</th><th>throws decided (undecided)</th><th>successes</th><th>success rate</th><th>95 % CI</th><th>vs paper 85 %</th>
<th>median release→final stage</th><th>vs paper's 2–3 s to position lock</th><th>median release→upright</th><th>median launch latency</th><th>median height lost</th><th>median height-hold max error</th><th>median achieved / physical bound, stage 2 / stage 3</th></tr>
{"".join(rows)}</table></div>
<h2>Envelope of successful throws (IMU / truth)</h2>
<div class="wide"><table id="envelope"><tr><th>campaign</th><th>max acc (m/s²)</th><th>paper</th><th>max body rate (deg/s)</th><th>paper</th><th>max speed (m/s)</th><th>paper</th></tr>
{"".join(env_rows)}</table></div>
<h2>Stage timing (medians, s)</h2>
<div class="wide"><table id="stages"><tr><th>campaign</th>{"".join(f"<th>in stage {s}</th>" for s in STAGES[:-1])}{"".join(f"<th>release→stage {s}</th>" for s in STAGES)}</tr>
{"".join(stage_rows)}</table></div>
<h2>Failure classes</h2>
<p>Whether a controller could have saved a failed throw: <code>quadrecover best-flight --campaign DIR --json DIR/{BEST_FLIGHT_FILE}</code>
searches rotor commands that recover it through the simulator's dynamics, in the throw's true world; this report reads
<code>{BEST_FLIGHT_FILE}</code> in each campaign folder. Recoverable: a recovering flight was found. Not found: none was
found, which does not show the throw unrecoverable. Not searched: no verdict in the file (or no file). The physical lower
bound (analysis/limits.py) flags {n_bound} of these {n_failed} failed throws as unrecoverable by any controller; a throw it
does not flag is not shown recoverable.</p>
<div class="wide"><table id="failures"><tr><th>campaign</th><th>class</th><th>throws</th><th>best-flight: recoverable</th><th>not found</th><th>not searched</th><th>indices (first {MAX_REPLAY})</th><th>replay</th></tr>
{"".join(fail_rows)}</table></div>
{differences}
{true_table}
{images}
<h2>Every throw</h2>
<p>Click a column's header to sort by it. The command flies the throw again in the same world (as
<code>quadrecover throw --campaign DIR --index i</code> does with the campaign folder at hand).</p>
<div class="scroll"><table id="throws" class="sortable"><thead><tr>{throw_head}</tr></thead><tbody>
{throws}</tbody></table></div>
<h2>Provenance</h2>
<p>From each campaign's campaign.json; rows that differ between the campaigns are highlighted.</p>
<div class="wide"><table id="provenance"><tr><th></th>{prov_head}</tr>
{prov_rows}</table></div>
<p>Numbers: report.json beside this page.</p>
<script>{SORT_SCRIPT}</script>
</body></html>
"""


def write_report(
    out_dir: str | Path, extra: list[str | Path] = (), companions: bool = True, figures: bool = True
) -> Path:
    """Write report.json, the PNG figures and report.html (self-contained: the figures are
    embedded) into `out_dir`; returns the HTML path."""
    out_dir = Path(out_dir)
    dirs = [out_dir] + [Path(d) for d in extra]
    if companions:
        dirs += [d for d in find_companions(out_dir) if d not in dirs]
    dirs = list(dict.fromkeys(d.resolve() for d in dirs))  # each campaign once
    infos = [campaign_info(d) for d in dirs]
    df = load_campaigns(dirs, infos)
    numbers = compute_report(df)
    numbers["campaigns"] = [str(d) for d in dirs]
    labels = {str(d): lab for d, lab in zip(dirs, _labels_of(df, dirs))}
    numbers["provenance"] = {
        "campaigns": [{**i, "label": labels[i["dir"]]} for i in infos],
        "rows": provenance(infos, labels),
    }
    numbers["throws"] = throw_table(df, infos)
    (out_dir / "report.json").write_text(json.dumps(numbers, indent=1, sort_keys=False) + "\n")
    decided = df[df["outcome"].astype(str) != "undecided"] if len(df) else df  # as the rates
    figs = _figures(numbers, decided, out_dir, every=df) if figures and len(decided) else []
    path = out_dir / "report.html"
    path.write_text(_html(numbers, figs, f"quadrecover campaign report: {out_dir.name}", out_dir))
    return path


def _labels_of(df: pd.DataFrame, dirs: list[Path]) -> list[str]:
    """The label each campaign's rows are shown by (its directory's name without rows)."""
    if not len(df):
        return [d.name for d in dirs]
    first = df.groupby("_campaign")["_label"].first()
    return [str(first.get(str(d), d.name)) for d in dirs]
