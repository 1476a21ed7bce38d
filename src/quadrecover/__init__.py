"""quadrecover: automatic re-initialisation and failure recovery of a monocular-vision quadrotor.

Implements Faessler, Fontana, Forster, Scaramuzza, ICRA 2015. See README.md and docs/ARCHITECTURE.md.
"""

__version__ = "0.1.0"
