"""Attributes that read and write one slot of an object's float state vector ``st``.

The compiled kernels keep their state in float vectors (flags 0/1, counters exact up to 2^53,
NaN for "none"); the classes around them (the on-board estimators, the simulator's hold
monitor) show the slots as typed attributes with these two helpers.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import carray, njit, types
from numba.extending import intrinsic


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


def slots(name: str, **shapes):
    """The layout of a float vector: each keyword is a named slot, of that many floats or of
    a (rows, cols) block, laid out one after the other in the order given (so they never
    overlap), plus ``size``, the vector's length.

    Returns a namedtuple of offsets. Compiled kernels read it as constants (``S[L.z_ref]``)
    or modules unpack it into ``S_*`` names; ``views`` gives the slots of a vector as arrays.
    ``docs/ARCHITECTURE.md`` says how to add a slot."""
    if "size" in shapes:
        raise ValueError(f"layout {name}: 'size' is reserved for the vector's length")
    offsets, i = [], 0
    for key, shape in shapes.items():
        dims = shape if isinstance(shape, tuple) else (shape,)
        if not dims or len(dims) > 2 or any(type(d) is not int or d < 1 for d in dims):
            raise ValueError(
                f"layout {name}: slot {key} must be a positive int or (rows, cols), got {shape!r}"
            )
        offsets.append(i)
        i += math.prod(dims)
    cls = namedtuple(f"{name.title().replace(' ', '')}Slots", [*shapes, "size"])
    cls.shapes = dict(shapes)  # on the class: two layouts with equal offsets are equal tuples
    return cls(*offsets, i)


def shapes(layout) -> dict:
    """{slot: its size or (rows, cols)} of a layout made by ``slots``."""
    return dict(type(layout).shapes)


def views(layout, vec: np.ndarray) -> dict[str, np.ndarray]:
    """The slots of ``vec`` (a float vector of ``layout.size``) as arrays sharing its memory."""
    if vec.shape != (layout.size,):
        raise ValueError(f"a vector of {layout.size} floats is needed for this layout, got shape {vec.shape}")
    out = {}
    for key, shape in type(layout).shapes.items():
        i = getattr(layout, key)
        dims = shape if isinstance(shape, tuple) else (shape,)
        out[key] = vec[i : i + math.prod(dims)].reshape(dims)
    return out


# ---- slots of a vector inside compiled code


@intrinsic
def _address_of(typingctx, vec, offset):
    """The address of ``vec[offset]`` (a C-contiguous float64 vector) as a float64 pointer."""
    if not (
        isinstance(vec, types.Array) and vec.dtype == types.float64 and vec.ndim == 1 and vec.layout == "C"
    ):
        return None
    if not isinstance(offset, types.Integer):
        return None

    def codegen(context, builder, signature, args):
        array = context.make_array(signature.args[0])(context, builder, args[0])
        return builder.gep(array.data, [args[1]])

    return types.CPointer(types.float64)(vec, offset), codegen


@njit(cache=True, inline="always")
def slot_view(vec, offset, shape):
    """A slot of ``vec`` (offset, size or (rows, cols)) as an array that does not own its
    memory: compiled kernels use these for their bundles' parts. A view made by slicing holds
    a reference to ``vec``, and numba counts it in and out around every call of a kernel that
    takes a bundle of such views: about 15 ns a view and call, 0.2–0.3 µs for a bundle of a
    dozen (docs/ARCHITECTURE.md, "What keeps the compiled code fast"). These views are valid
    while ``vec`` lives, so they never leave the compiled code; Python uses ``views``."""
    return carray(_address_of(vec, offset), shape)
