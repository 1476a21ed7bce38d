"""The SQLite result store: one row per throw, NaN as NULL, canonical column order."""

import math
import sqlite3

import pytest

from quadrecover.campaign.store import ResultStore, read_frame, store_frames_equal


def test_store_round_trip_keeps_values_and_nan(tmp_path):
    with ResultStore(tmp_path / "s.sqlite") as store:
        store.append({"idx": 1, "outcome": "crashed", "success": 0, "m_x": math.nan, "dt_lock": math.nan})
        store.append(
            {"idx": 0, "outcome": "recovered", "success": 1, "m_x": 0.1 + 0.2, "dt_lock": 2.5, "m_new": 3}
        )
    df = read_frame(tmp_path / "s.sqlite")
    assert list(df["idx"]) == [0, 1]
    assert df.loc[0, "m_x"] == 0.1 + 0.2  # bit-exact float
    assert math.isnan(df.loc[1, "m_x"]) and math.isnan(df.loc[1, "m_new"])
    assert list(df.columns[:3]) == ["idx", "outcome", "success"]


def test_duplicate_throw_index_is_rejected(tmp_path):
    with ResultStore(tmp_path / "s.sqlite") as store:
        store.append({"idx": 3, "success": 1})
        with pytest.raises(sqlite3.IntegrityError):
            store.append({"idx": 3, "success": 0})
        assert store.count() == 1


def test_column_types_do_not_depend_on_arrival_order(tmp_path):
    rows = [{"idx": 0, "m_a": 2, "success": 1}, {"idx": 1, "m_a": 2.5, "success": 0}]
    for name, order in (("a", rows), ("b", rows[::-1])):
        with ResultStore(tmp_path / f"{name}.sqlite") as store:
            for r in order:
                store.append(r)
    a, b = read_frame(tmp_path / "a.sqlite"), read_frame(tmp_path / "b.sqlite")
    assert store_frames_equal(a, b)
    assert a["m_a"].dtype == float


def test_wall_time_is_excluded_from_equality(tmp_path):
    for name, wall in (("a", 1.0), ("b", 2.0)):
        with ResultStore(tmp_path / f"{name}.sqlite") as store:
            store.append({"idx": 0, "success": 1, "wall_s": wall})
    assert store_frames_equal(read_frame(tmp_path / "a.sqlite"), read_frame(tmp_path / "b.sqlite"))
