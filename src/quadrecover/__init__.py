"""quadrecover: automatic re-initialisation and failure recovery of a monocular-vision quadrotor.

Implements Faessler, Fontana, Forster, Scaramuzza, ICRA 2015. See README.md and docs/ARCHITECTURE.md.
"""

import os

# The simulator multiplies tiny matrices at every physics step (the hand's tremor), and
# OpenBLAS's worker threads then spin between calls: a throw without vision used two cores
# for the work of one (47 vs 92 simulated seconds per CPU second, `quadrecover bench`), and a
# campaign's workers took each other's cores. One thread unless the user says otherwise; it
# takes effect if numpy is not imported yet (the CLI, campaign workers).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from .kernel_cache import drop_stale_kernels  # noqa: E402

__version__ = "0.1.0"

drop_stale_kernels()  # before any kernel is loaded from numba's cache
