"""The campaign result store: one SQLite file, one row per finished throw.

File ``<campaign dir>/throws.sqlite``, table ``throws``. ``idx`` (the throw index) is the
INTEGER PRIMARY KEY, so a throw can be stored only once; each row is committed in its own
transaction as soon as the throw finishes (WAL journal), so a killed campaign loses at most
the throws still in flight, and ``--resume`` runs exactly the indices not in the table.
Only the campaign's main process writes; workers return rows.

Columns (added on first use, so new metrics need no migration; types REAL, INTEGER, TEXT):

====================  ====================================================================
idx                   throw index i (scenario = throw_for_index(envelope, seed, i))
seed, run_seed        master seed; simulation seed of the throw (spec.run_seed)
envelope, vo,         campaign settings, repeated per row so stores can be concatenated
controller,           (stop_when_decided: 1 if the throw stopped once its outcome was fixed,
stop_when_decided,    0 with --full-duration; link: inprocess, mavlink (lock-step) or
link                  mavlink-realtime)
sc_*                  scenario parameters, flattened (vectors as sc_<name>_0, _1, …)
rel_height,           release state: height (m), speed |v| (m/s), vertical speed (m/s),
rel_speed, rel_vz,    body-rate magnitude (deg/s), tilt (deg)
rel_rate_dps,
rel_tilt_deg
outcome               Outcome value: recovered, crashed, timeout, diverged, nan, error,
                      undecided (the run ended before its hold window fitted; rates leave it out)
success               1 if outcome == recovered else 0
failure_class         "" if recovered, else e.g. ground_contact_stage1
t_release             s, simulated release time (absolute)
dt_stage1..5          s, release → first entry of stage k (NULL if never reached)
dur_stage1..5         s, time spent in stage k (entry of the next stage − entry of k)
dt_lock               s, release → position lock (NULL if never locked)
m_*                   ThrowResult.metrics (height_lost, peak_acc_imu, peak_acc_truth,
                      peak_rate_imu, peak_rate_truth, peak_speed_truth, att_err_rms_deg, …);
                      with stop_when_decided, those of the whole run are over the flown part
flown_duration        s after release the throw flew: the duration, less if it stopped when
                      decided (a crash) or at a NaN or an exception
bound_t_level,        s, physical lower bounds from analysis.limits: to level, to the stage
bound_t_stage2,       1→2 guards, to stopping vertical motion; best-case lowest height (m);
bound_t_stop,         1 if physically unrecoverable
bound_z_min,
phys_unrecoverable
ratio_stage2,         achieved / bound: dt_stage2 / bound_t_stage2, dt_stage3 / bound_t_stop
ratio_stage3
n_events, events      number of on-board events and their JSON list [[t, source, text], …]
error                 exception text if the flight raised ("" otherwise)
wall_s, cpu_s         wall-clock and process-CPU seconds of the flight  (NOT deterministic)
link_latency_ms_      over --link mavlink only: setpoint latency, ms of wall clock from an IMU
median, _p99,         sample sent to its setpoint back, median and p99; setpoints that never
link_timeouts         came (NOT deterministic)
====================  ====================================================================

Everything except ``wall_s``, ``cpu_s`` and the ``link_*`` timings is a deterministic function of (spec, idx): two runs of the same
campaign — interrupted and resumed, 1 or K workers, local or Dask — give equal stores
(``store_frames_equal``). NaN floats are stored as NULL (SQLite's rule) and read back as NaN.
"""

from __future__ import annotations

import math
import sqlite3
from pathlib import Path

import numpy as np
import pandas as pd

STORE_FILE = "throws.sqlite"
TABLE = "throws"
NONDETERMINISTIC_COLUMNS = (
    "wall_s",
    "cpu_s",
    "link_latency_ms_median",
    "link_latency_ms_p99",
    "link_timeouts",
)
LEADING_COLUMNS = (
    "idx",
    "seed",
    "run_seed",
    "envelope",
    "vo",
    "controller",
    "outcome",
    "success",
    "failure_class",
)


INTEGER_COLUMNS = frozenset(
    {
        "idx",
        "seed",
        "run_seed",
        "success",
        "phys_unrecoverable",
        "n_events",
        "stop_when_decided",
        "link_timeouts",
    }
)


def _sql_type(name: str, value) -> str:
    """Column type from its name and first value. Numbers are REAL unless the column is known
    to be an integer, so that the type never depends on which throw happened to arrive first."""
    if name in INTEGER_COLUMNS:
        return "INTEGER"
    if isinstance(value, str):
        return "TEXT"
    return "REAL"


def _sql_value(value):
    if value is None:
        return None
    if isinstance(value, (bool, np.bool_)):
        return int(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return None if math.isnan(v) else v
    if isinstance(value, (int, str)):
        return value
    return str(value)


class ResultStore:
    """Append-only throw table with a unique throw index (see module docstring)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._con = sqlite3.connect(self.path, timeout=30.0)
        self._con.execute("PRAGMA journal_mode=WAL")
        self._con.execute("PRAGMA synchronous=NORMAL")
        self._con.execute(f"CREATE TABLE IF NOT EXISTS {TABLE} (idx INTEGER PRIMARY KEY)")
        self._con.commit()
        self._columns = self._read_columns()

    @classmethod
    def in_dir(cls, out_dir: str | Path) -> ResultStore:
        return cls(Path(out_dir) / STORE_FILE)

    def _read_columns(self) -> set[str]:
        return {row[1] for row in self._con.execute(f"PRAGMA table_info({TABLE})")}

    def done_indices(self) -> set[int]:
        return {int(r[0]) for r in self._con.execute(f"SELECT idx FROM {TABLE}")}

    def count(self) -> int:
        return int(self._con.execute(f"SELECT COUNT(*) FROM {TABLE}").fetchone()[0])

    def count_undecided(self) -> int:
        """Rows whose run ended before its judgement fitted (outcome 'undecided')."""
        if "outcome" not in self._columns:
            return 0
        q = f"SELECT COUNT(*) FROM {TABLE} WHERE outcome = 'undecided'"
        return int(self._con.execute(q).fetchone()[0])

    def count_success(self) -> int:
        if "success" not in self._columns:
            return 0
        return int(self._con.execute(f"SELECT COALESCE(SUM(success), 0) FROM {TABLE}").fetchone()[0])

    def delete_errors(self) -> list[int]:
        """Remove the rows of throws whose flight raised (outcome 'error'); returns their indices."""
        if "outcome" not in self._columns:
            return []
        with self._con:
            idx = [int(r[0]) for r in self._con.execute(f"SELECT idx FROM {TABLE} WHERE outcome = 'error'")]
            self._con.execute(f"DELETE FROM {TABLE} WHERE outcome = 'error'")
        return idx

    def append(self, row: dict) -> None:
        """Insert one throw's row in its own transaction; a duplicate index raises."""
        if "idx" not in row:
            raise ValueError("a campaign row needs 'idx'")
        with self._con:
            for name, value in row.items():
                if name not in self._columns:
                    self._con.execute(f'ALTER TABLE {TABLE} ADD COLUMN "{name}" {_sql_type(name, value)}')
                    self._columns.add(name)
            names = list(row)
            cols = ", ".join(f'"{n}"' for n in names)
            marks = ", ".join("?" for _ in names)
            self._con.execute(
                f"INSERT INTO {TABLE} ({cols}) VALUES ({marks})", [_sql_value(row[n]) for n in names]
            )

    def frame(self) -> pd.DataFrame:
        return read_frame(self.path, con=self._con)

    def close(self) -> None:
        # fold the WAL into the main file: throws.sqlite alone is then the whole store
        self._con.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        self._con.close()

    def __enter__(self) -> ResultStore:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _canonical_order(columns) -> list[str]:
    lead = [c for c in LEADING_COLUMNS if c in columns]
    return lead + sorted(c for c in columns if c not in LEADING_COLUMNS)


def read_frame(path: str | Path, con: sqlite3.Connection | None = None) -> pd.DataFrame:
    """All rows, ordered by throw index, columns in a canonical order (independent of arrival)."""
    path = Path(path)
    if path.is_dir():
        path = path / STORE_FILE
    own = con is None
    if own:
        if not path.is_file():
            raise FileNotFoundError(f"no result store {path}")
        con = sqlite3.connect(path, timeout=30.0)
    try:
        df = pd.read_sql_query(f"SELECT * FROM {TABLE} ORDER BY idx", con)
    finally:
        if own:
            con.close()
    df = df[_canonical_order(df.columns)]
    for c in df.columns:  # all-NULL REAL columns come back as object: make them float NaN
        if df[c].dtype == object and df[c].isna().all():
            df[c] = df[c].astype(float)
    return df.reset_index(drop=True)


def load_results(out_dir: str | Path) -> pd.DataFrame:
    """The campaign's rows as a DataFrame (see the column table above)."""
    return read_frame(Path(out_dir) / STORE_FILE)


def deterministic_part(df: pd.DataFrame) -> pd.DataFrame:
    """Without the wall-clock columns, and without columns that hold no value at all (a column
    is created by the first row that has it, so a deleted error row can leave an empty one)."""
    df = df.drop(columns=[c for c in NONDETERMINISTIC_COLUMNS if c in df.columns])
    return df[[c for c in df.columns if df[c].notna().any()]]


def store_frames_equal(a: pd.DataFrame, b: pd.DataFrame) -> bool:
    """True if two stores hold the same throws with the same deterministic content."""
    a, b = deterministic_part(a), deterministic_part(b)
    if list(a.columns) != list(b.columns) or len(a) != len(b):
        return False
    return bool(a.equals(b))


def load_scenario(out_dir: str | Path, index: int):
    """(scenario, settings) of throw `index` of the campaign in `out_dir`, to fly it again.

    ``settings`` holds the keyword arguments of ``sim.run_throw`` for that throw: seed, vo,
    controller, duration, config_overrides, world (its truth), binning. ``quadrecover throw --campaign DIR --index i``
    calls ``run_throw(scenario, **settings, record=True)``. It flies the whole duration, also for
    a campaign that stopped its throws when decided: the same outcome and failure class, and the
    log after a crash too.
    """
    from .flight import scenario_for, world_for
    from .spec import read_spec, run_seed

    spec = read_spec(out_dir)
    if not 0 <= index < spec.throws:
        raise ValueError(f"throw index {index} outside the campaign's 0..{spec.throws - 1}")
    settings = {
        "seed": run_seed(spec.seed, index),
        "vo": spec.vo,
        "controller": spec.controller,
        "duration": spec.duration,
        "config_overrides": dict(spec.config_overrides) or None,
        "world": world_for(spec, index),
        "binning": spec.binning,
    }
    return scenario_for(spec, index), settings
