"""quadrecover: automatic re-initialisation and failure recovery of a monocular-vision quadrotor.

Implements Faessler, Fontana, Forster, Scaramuzza, ICRA 2015. See README.md and docs/ARCHITECTURE.md.
"""

from .kernel_cache import drop_stale_kernels

__version__ = "0.1.0"

drop_stale_kernels()  # before any kernel is loaded from numba's cache
