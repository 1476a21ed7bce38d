"""Attributes that read and write one slot of an object's float state vector ``st``.

The compiled kernels keep their state in float vectors (flags 0/1, counters exact up to 2^53,
NaN for "none"); the classes around them (the on-board estimators, the simulator's hold
monitor) show the slots as typed attributes with these two helpers.
"""

from __future__ import annotations

import math


def slot(i: int, kind=float, doc: str | None = None) -> property:
    """Slot ``i`` of ``self.st`` as ``kind`` (float, int or bool); assigning stores a float."""
    return property(lambda self: kind(self.st[i]), lambda self, v: self.st.__setitem__(i, float(v)), doc=doc)


def optional_slot(i: int, doc: str | None = None) -> property:
    """Slot ``i`` of ``self.st`` as a float, None where it holds NaN (assigning None stores NaN)."""

    def get(self) -> float | None:
        x = float(self.st[i])
        return None if x != x else x

    def put(self, v: float | None) -> None:
        self.st[i] = math.nan if v is None else float(v)

    return property(get, put, doc=doc)
