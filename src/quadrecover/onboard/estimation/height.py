"""Height filter of Sec. II-F, equations (27)–(28): a fixed-gain Kalman filter on height z
and vertical velocity ż above the ground.

Prediction (27) integrates the IMU's vertical acceleration z̃_imu = (q ⊙ ã)_z − g (specific
force rotated into the world frame, gravity removed) over Δt. Update (28) adds
K · (z̃ − z_prior) for a tilt-compensated range reading z̃ = d · (e_z^B)_z: the sensor measures
the distance d along body −z, and over flat ground the height is d cos(tilt).

The gain K is fixed, as in the paper, and derived once (at parameter construction) as the
steady-state Kalman gain of the model the filter assumes: x = [z, ż], range updates every
T = ``range_period`` seconds, the acceleration error a white sequence of standard deviation
σ_a = ``acc_noise_std`` held over each step (process noise Q = G Gᵀ σ_a² with
G = [T²/2, T]), and a range noise σ_r = ``range_noise_std`` (R = σ_r²). The prior covariance
P solves the discrete algebraic Riccati equation
    P = F P Fᵀ − F P Hᵀ (H P Hᵀ + R)⁻¹ H P Fᵀ + Q,   F = [[1, T], [0, 1]], H = [1, 0],
and K = P Hᵀ (H P Hᵀ + R)⁻¹ (``steady_state_gain``; scipy solves it, once, off the hot path).

A reading is rejected (``update_range`` returns False, nothing changes, a counter counts it)
when it is missing (NaN), outside [range_min, range_max], taken at a tilt above ``max_tilt``
(the beam may miss the ground under the vehicle), or an outlier: |z̃ − z_prior| above
``innovation_gate``. After ``max_consecutive_rejections`` consecutive outliers the filter
re-initialises its height on the reading (the ground under the vehicle changed, e.g. it
flew off a table), keeping ż.

Prediction and update are compiled kernels (numba, no fast-math) on a state vector (layout
``H_*``), so that the stack's compiled tick runs the same code; ``HeightFilter`` is their
Python face.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ...config import ConfigError, check_positive, check_range
from ...messages import RangeSample
from ...statevec import slot, slots
from ...vehicle import G


def _floats(v) -> list[float]:
    """Plain Python floats of a small vector (numpy scalars are slow in scalar arithmetic)."""
    return v.tolist() if isinstance(v, np.ndarray) else [float(x) for x in v]


def steady_state_gain(
    acc_noise_std: float, range_noise_std: float, range_period: float
) -> tuple[float, float]:
    """Steady-state Kalman gain K = (K_z, K_ż) of (28) for the model in the module docstring."""
    from scipy.linalg import solve_discrete_are

    T = range_period
    F = np.array([[1.0, T], [0.0, 1.0]])
    G = np.array([[0.5 * T * T], [T]])
    H = np.array([[1.0, 0.0]])
    Q = G @ G.T * acc_noise_std**2
    R = np.array([[range_noise_std**2]])
    P = solve_discrete_are(F.T, H.T, Q, R)  # prior covariance of the steady state
    K = P @ H.T / (H @ P @ H.T + R)
    return float(K[0, 0]), float(K[1, 0])


@dataclass(frozen=True, slots=True)
class HeightParams:
    """Noise model, gates and limits of (27)–(28). Defaults and sources: params/estimation.yaml.

    ``K`` is derived, not configured: the steady-state gain of the stated noise model.
    """

    acc_noise_std: float  # m/s², σ_a: white vertical-acceleration error held over a step
    range_noise_std: float  # m, σ_r: range reading noise
    range_period: float  # s, T: period of the range updates the gain is designed for
    range_min: float  # m, shortest reading the sensor gives (below: implausible)
    range_max: float  # m, longest reading the sensor gives (above: implausible)
    max_tilt: float  # rad, readings at a larger tilt are not used
    innovation_gate: float  # m, readings further than this from z_prior are outliers
    max_consecutive_rejections: int  # outliers in a row before re-initialising z on the reading
    dt_max: float  # s, longest prediction step; longer steps are clamped (and counted)

    def __post_init__(self) -> None:
        check_positive("acc_noise_std", self.acc_noise_std)
        check_positive("range_noise_std", self.range_noise_std)
        check_positive("range_period", self.range_period)
        check_positive("range_min", self.range_min)
        check_positive("range_max", self.range_max)
        if self.range_min >= self.range_max:
            raise ConfigError(f"range_min ({self.range_min}) must be below range_max ({self.range_max})")
        check_range("max_tilt", self.max_tilt, 0.0, 0.5 * math.pi - 1e-3)
        check_positive("innovation_gate", self.innovation_gate)
        if self.max_consecutive_rejections < 1:
            raise ConfigError(
                f"max_consecutive_rejections must be >= 1, got {self.max_consecutive_rejections}"
            )
        check_positive("dt_max", self.dt_max)

    @property
    def K(self) -> tuple[float, float]:
        """(K_z in 1, K_ż in 1/s) of (28): the steady-state gain of the stated noise model."""
        return steady_state_gain(self.acc_noise_std, self.range_noise_std, self.range_period)


@dataclass(frozen=True, slots=True)
class HeightState:
    z: float
    z_dot: float
    initialized: bool
    t_init: float
    n_accepted: int
    n_rejected_missing: int
    n_rejected_range: int
    n_rejected_tilt: int
    n_rejected_outlier: int
    n_reinitialized: int
    n_skipped_predict: int
    consecutive_outliers: int


# Layout of the state vector (floats; flags 0/1, counters exact up to 2^53).
H_Z, H_Z_DOT, H_INIT, H_T_INIT, H_N, H_SIZE = slots(
    "height state",
    z=1,  # m
    z_dot=1,  # m/s
    init=1,  # initialised
    t_init=1,  # s (NaN before)
    n=8,  # counters (the HeightState fields n_accepted … consecutive_outliers)
)
N_ACCEPTED, N_MISSING, N_RANGE, N_TILT, N_OUTLIER, N_REINIT, N_SKIP_PREDICT, H_CONSECUTIVE = range(
    H_N, H_N + 8
)

# Layout of the parameter vector.
P_KZ, P_KZD, P_COS_MAX_TILT, P_DT_MAX, P_GATE, P_MAX_REJECTIONS, P_RANGE_MIN, P_RANGE_MAX = range(8)
P_SIZE = 8


def height_param_vector(p: HeightParams) -> np.ndarray:
    kz, kzd = p.K
    return np.array(
        [
            kz,
            kzd,
            math.cos(p.max_tilt),
            p.dt_max,
            p.innovation_gate,
            float(p.max_consecutive_rejections),
            p.range_min,
            p.range_max,
        ]
    )


@njit(cache=True)
def height_reset(st):
    """Back to uninitialised, counters at zero."""
    st[:] = 0.0
    st[H_Z] = st[H_Z_DOT] = st[H_T_INIT] = math.nan


def new_height_state() -> np.ndarray:
    st = np.zeros(H_SIZE)
    height_reset(st)
    return st


@njit(cache=True)
def height_initialize(st, z, t, z_dot):
    """Start the filter at height z (m) and vertical velocity z_dot (m/s) at time t."""
    if not (math.isfinite(z) and math.isfinite(z_dot)):
        return  # safe fallback: stay uninitialised
    st[H_Z] = z
    st[H_Z_DOT] = z_dot
    st[H_INIT] = 1.0
    st[H_T_INIT] = t
    st[H_CONSECUTIVE] = 0.0


@njit(cache=True)
def vertical_acceleration(q, ax, ay, az, g):
    """z̃_imu of (27): (q ⊙ ã)_z − g in m/s², from the third row of R_WB (q: 4 floats)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return 2.0 * (x * z - w * y) * ax + 2.0 * (y * z + w * x) * ay + (1.0 - 2.0 * (x * x + y * y)) * az - g


@njit(cache=True)
def height_predict(st, pp, acc_z_W, dt):
    """(27) with the vertical acceleration acc_z_W = (q ⊙ ã)_z − g (m/s²) over dt (s)."""
    if st[H_INIT] == 0.0:
        return
    if not (math.isfinite(acc_z_W) and dt > 0.0):  # NaN dt fails dt > 0 too
        st[N_SKIP_PREDICT] += 1.0
        return
    if dt > pp[P_DT_MAX]:
        dt = pp[P_DT_MAX]
        st[N_SKIP_PREDICT] += 1.0
    st[H_Z] += dt * st[H_Z_DOT] + 0.5 * dt * dt * acc_z_W
    st[H_Z_DOT] += dt * acc_z_W


@njit(cache=True)
def height_measurement(st, pp, distance, qx, qy):
    """Tilt-compensated height of a reading (q_x, q_y of q_WB), NaN (and counted) if it is not usable."""
    if not math.isfinite(distance):
        st[N_MISSING] += 1.0
        return math.nan
    if distance < pp[P_RANGE_MIN] or distance > pp[P_RANGE_MAX]:
        st[N_RANGE] += 1.0
        return math.nan
    cos_tilt = 1.0 - 2.0 * (qx * qx + qy * qy)  # (e_z^B)_z
    if not cos_tilt >= pp[P_COS_MAX_TILT]:
        st[N_TILT] += 1.0
        return math.nan
    return distance * cos_tilt


@njit(cache=True)
def height_update(st, pp, distance, qx, qy):
    """(28) on the tilt-compensated reading; False if rejected (nothing changes then)."""
    if st[H_INIT] == 0.0:
        return False
    z_meas = height_measurement(st, pp, distance, qx, qy)
    if z_meas != z_meas:
        return False
    innovation = z_meas - st[H_Z]
    if abs(innovation) > pp[P_GATE]:
        st[N_OUTLIER] += 1.0
        st[H_CONSECUTIVE] += 1.0
        if st[H_CONSECUTIVE] >= pp[P_MAX_REJECTIONS]:
            st[H_Z] = z_meas  # the ground moved under us: take the reading, keep ż
            st[H_CONSECUTIVE] = 0.0
            st[N_REINIT] += 1.0
            return True
        return False
    st[H_CONSECUTIVE] = 0.0
    st[H_Z] += pp[P_KZ] * innovation
    st[H_Z_DOT] += pp[P_KZD] * innovation
    st[N_ACCEPTED] += 1.0
    return True


class HeightFilter:
    """Fixed-gain Kalman filter (27)–(28) on height above ground and vertical velocity.

    The state is the float vector ``st`` (layout ``H_*``), updated in place by the compiled
    kernels ``height_predict`` and ``height_update``; the attributes below read it."""

    __slots__ = ("params", "pp", "st")

    def __init__(self, params: HeightParams) -> None:
        self.params = params
        self.pp = height_param_vector(params)
        self.st = new_height_state()

    def reset(self) -> None:
        height_reset(self.st)

    z = slot(H_Z)  # m, height of the range sensor above ground, world z up
    z_dot = slot(H_Z_DOT)  # m/s
    initialized = slot(H_INIT, bool)
    t_init = slot(H_T_INIT)
    n_accepted = slot(N_ACCEPTED, int)
    n_rejected_missing = slot(N_MISSING, int)
    n_rejected_range = slot(N_RANGE, int)
    n_rejected_tilt = slot(N_TILT, int)
    n_rejected_outlier = slot(N_OUTLIER, int)
    n_reinitialized = slot(N_REINIT, int)
    n_skipped_predict = slot(N_SKIP_PREDICT, int)
    consecutive_outliers = slot(H_CONSECUTIVE, int)

    def initialize(self, z: float, t: float, z_dot: float = 0.0) -> None:
        """Start the filter at height z (m) and vertical velocity z_dot (m/s) at time t."""
        height_initialize(self.st, float(z), float(t), float(z_dot))

    def initialize_from_range(self, sample: RangeSample, q_WB: np.ndarray) -> bool:
        """Initialise on a usable tilt-compensated reading (ż = 0); False if it is not usable."""
        z = self.tilt_compensated_checked(sample.distance, q_WB)
        if z != z:
            return False
        self.initialize(z, sample.t)
        return True

    # ------------------------------------------------------------------ (27)
    def predict(self, acc_z_W: float, dt: float) -> None:
        """(27) with the vertical acceleration acc_z_W = (q ⊙ ã)_z − g (m/s²) over dt (s)."""
        height_predict(self.st, self.pp, float(acc_z_W), float(dt))

    # ------------------------------------------------------------------ (28)
    def update_range(self, sample: RangeSample, q_WB: np.ndarray) -> bool:
        """(28) on the tilt-compensated reading; False if rejected (nothing changes then)."""
        if not self.st[H_INIT]:
            return False
        _, qx, qy, _ = _floats(q_WB)
        return height_update(self.st, self.pp, float(sample.distance), qx, qy)

    def tilt_compensated_checked(self, distance: float, q_WB: np.ndarray) -> float:
        """Tilt-compensated height of a reading, NaN (and counted) if it is not usable."""
        _, qx, qy, _ = _floats(q_WB)
        return height_measurement(self.st, self.pp, float(distance), qx, qy)

    @staticmethod
    def tilt_compensated(distance: float, q_WB: np.ndarray, max_tilt: float = 0.5 * math.pi) -> float:
        """d · (e_z^B)_z, the height under flat ground; NaN if d is not finite or tilt ≥ max_tilt."""
        if not math.isfinite(distance):
            return math.nan
        _, qx, qy, _ = _floats(q_WB)
        cos_tilt = 1.0 - 2.0 * (qx * qx + qy * qy)
        if not cos_tilt > math.cos(max_tilt):
            return math.nan
        return distance * cos_tilt

    @staticmethod
    def vertical_acceleration(acc_B: np.ndarray, q_WB: np.ndarray, g: float = G) -> float:
        """z̃_imu of (27) in m/s² (the kernel ``vertical_acceleration`` the stack's tick runs)."""
        ax, ay, az = _floats(acc_B)
        return vertical_acceleration(tuple(_floats(q_WB)), ax, ay, az, g)

    # ------------------------------------------------------------------ state
    def get_state(self) -> HeightState:
        return HeightState(
            z=self.z,
            z_dot=self.z_dot,
            initialized=self.initialized,
            t_init=self.t_init,
            n_accepted=self.n_accepted,
            n_rejected_missing=self.n_rejected_missing,
            n_rejected_range=self.n_rejected_range,
            n_rejected_tilt=self.n_rejected_tilt,
            n_rejected_outlier=self.n_rejected_outlier,
            n_reinitialized=self.n_reinitialized,
            n_skipped_predict=self.n_skipped_predict,
            consecutive_outliers=self.consecutive_outliers,
        )

    def set_state(self, s: HeightState) -> None:
        for name in HeightState.__dataclass_fields__:
            setattr(self, name, getattr(s, name))
