"""Ground truth of the simulated vehicle at one instant: what sensors sample and logs record.

The on-board stack never sees this (docs/ARCHITECTURE.md, data flow). Frames are in the names:
``_W`` world (z up), ``_B`` body (x forward, y left, z thrust axis).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(slots=True)
class TruthState:
    """The true state of the vehicle at time ``t``.

    The world builds a fresh one per step (its arrays are never reused, so they are safe to
    keep) and hands the same object to every sensor of that step: read it, do not modify it.
    """

    t: float  # s, simulated time
    p_W: np.ndarray  # m, position of the centre of mass r in (1), shape (3,)
    v_W: np.ndarray  # m/s, velocity v in (1)-(2), shape (3,)
    q_WB: np.ndarray  # unit quaternion [w, x, y, z], body -> world, q in (2)-(3), shape (4,)
    omega_B: np.ndarray  # rad/s, body rates ω = [p, q, r] in (3)-(4), shape (3,)
    a_W: np.ndarray  # m/s², linear acceleration v̇ of the centre of mass (gravity included), shape (3,)
    alpha_B: np.ndarray  # rad/s², angular acceleration ω̇ in body axes, shape (3,)
    thrusts: np.ndarray  # N, actual rotor thrusts f_1..f_4 after motor lag, shape (4,)

    def copy(self) -> TruthState:
        return TruthState(
            self.t,
            self.p_W.copy(),
            self.v_W.copy(),
            self.q_WB.copy(),
            self.omega_B.copy(),
            self.a_W.copy(),
            self.alpha_B.copy(),
            self.thrusts.copy(),
        )
