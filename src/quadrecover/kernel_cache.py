"""Keeps numba's on-disk kernel cache true to the sources.

numba checks a cached kernel against its own source file only. A kernel that reads another
module's constants (a layout's offsets: ``world_parts`` reads ``dynamics.K_SIZE``) keeps the
old values when only that other module changes, and then reads the wrong slots. So, at import,
if any source file of the package changed since the cache was written, every cached kernel
of the package is dropped and compiled again on first use (about 40 s).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

_ROOT = Path(__file__).parent
_STAMP = _ROOT / "__pycache__" / "kernel_sources.stamp"


def sources_stamp() -> str:
    """A hash of the size and modification time of every Python source of the package."""
    h = hashlib.sha256()
    for p in sorted(_ROOT.rglob("*.py")):
        st = p.stat()
        h.update(f"{p.relative_to(_ROOT)}:{st.st_size}:{st.st_mtime_ns}\n".encode())
    return h.hexdigest()


def drop_stale_kernels() -> bool:
    """Delete the package's cached kernels if a source changed since they were cached; True if it did."""
    stamp = sources_stamp()
    try:
        if _STAMP.read_text() == stamp:
            return False
    except OSError:
        pass
    for p in list(_ROOT.rglob("__pycache__/*.nb[ic]")):
        try:
            p.unlink()
        except OSError:  # another process of a campaign got there first
            pass
    try:
        _STAMP.parent.mkdir(exist_ok=True)
        tmp = _STAMP.with_suffix(f".{os.getpid()}.tmp")  # each process its own, then one rename
        tmp.write_text(stamp)
        tmp.replace(_STAMP)
    except OSError:  # a read-only install: numba then cannot cache either
        pass
    return True
