"""Launch detection of Sec. III-A, equation (29), and a tumbling-robust variant.

(29): the launch is detected when the accelerometer norm averaged over the last
``window`` seconds (paper: 50 ms) drops below |c_idle| + t_launch (paper: t_launch = 2.0 m/s²).
Held, carried or put down, the accelerometer reads about g ≈ 9.8 m/s² on average, so the
condition cannot hold; in free fall it reads the mass-normalised thrust, |c_idle| with the
motors idling. The window must be covered by valid samples (``min_coverage`` of it) before
the detector may fire, so it never fires on the first samples or across a data gap.

Beyond the paper (``lever_arm_compensation``): an IMU at r = ``lever_arm`` from the centre
of mass measures, on top of the centre's specific force, ω̇ × r + ω × (ω × r). In a
ballistic tumble at 13 rad/s with |r| ≈ 2 cm that is 3–4 m/s², and (29) never fires. The
robust detector subtracts that term before taking the norm, with ω̇ a backward finite
difference of the gyro. Where r is unknown, ``estimate_lever_arm`` fits it by least squares
on a free-fall segment, where the centre's specific force is zero (up to drag), so that
ã = (ω̇^∧ + ω^∧ω^∧) r is linear in r.

Beyond the paper (``fast_window``, ``fast_t_launch``): a second, shorter window with a
stricter threshold may fire first. (29) can fire only once about (g − t_launch)/g of its
50 ms is free fall, ~45 ms after release, and the rotors start only then. Fast flicks of a
hand-held IMU dip the norm for 20–30 ms (BROAD trial 07: to 1.0 m/s²); the stricter
threshold keeps the short window off those dips with the margin (29) keeps on them
(params/estimation.yaml gives the measurements). ``fast_window`` = 0 is the paper's (29).

Bad samples never raise: a non-finite sample is skipped and counted (it does not enter the
window, and it resets the finite difference).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from ...config import ConfigError, check_finite, check_positive, check_range
from ...messages import ImuSample


@dataclass(frozen=True, slots=True)
class LaunchParams:
    """Thresholds of (29) and the lever-arm model. Defaults and sources: params/estimation.yaml."""

    window: float  # s, averaging window of ||ã||_mean (paper: 0.05)
    t_launch: float  # m/s², threshold t_launch above |c_idle| (paper: 2.0)
    c_idle: float  # m/s², mass-normalised idle thrust c_idle of (29) (0 with motors off)
    min_coverage: float  # 1, fraction of the window the valid samples must span to fire
    lever_arm_compensation: bool  # subtract ω̇ × r + ω × (ω × r) before the norm (beyond the paper)
    lever_arm: tuple[float, float, float]  # m, r: IMU position from the centre of mass, body FLU
    dt_max: float  # s, a step longer than this resets the finite difference ω̇ (a data gap)
    fast_window: float  # s, the shorter window (0: off, the paper's (29) alone)
    fast_t_launch: float  # m/s², its threshold above |c_idle| (beyond the paper)

    def __post_init__(self) -> None:
        check_positive("window", self.window)
        check_positive("t_launch", self.t_launch)
        check_finite("c_idle", self.c_idle)
        check_range("min_coverage", self.min_coverage, 0.0, 1.0)
        if len(self.lever_arm) != 3:
            raise ConfigError("lever_arm must have 3 entries (x, y, z) in m")
        for i, v in enumerate(self.lever_arm):
            check_range(f"lever_arm[{i}]", v, -0.5, 0.5)
        check_positive("dt_max", self.dt_max)
        check_range("fast_window", self.fast_window, 0.0, self.window)
        check_positive("fast_t_launch", self.fast_t_launch)

    @property
    def threshold(self) -> float:
        """|c_idle| + t_launch of (29), m/s²."""
        return abs(self.c_idle) + self.t_launch

    @property
    def fast_threshold(self) -> float:
        """|c_idle| + fast_t_launch, m/s², the short window's threshold."""
        return abs(self.c_idle) + self.fast_t_launch


def launch_condition(acc_norm_mean: float, c_idle: float, t_launch: float) -> bool:
    """(29): ||ã||_mean < |c_idle| + t_launch."""
    return acc_norm_mean < abs(c_idle) + t_launch


def lever_arm_specific_force(omega_B: np.ndarray, omega_dot_B: np.ndarray, r_B: np.ndarray) -> np.ndarray:
    """ω̇ × r + ω × (ω × r) in m/s²: what an IMU at r sees beyond the centre's specific force."""
    omega_B = np.asarray(omega_B, dtype=float)
    return np.cross(omega_dot_B, r_B) + np.cross(omega_B, np.cross(omega_B, r_B))


class LaunchDetector:
    """Moving-window test of (29), optionally on the lever-arm-compensated accelerometer, and
    optionally a shorter window with a stricter threshold (either fires)."""

    __slots__ = (
        "params",
        "_thr",
        "_fast_thr",
        "_fast_buf",
        "_fast_sum",
        "_rx",
        "_ry",
        "_rz",
        "_comp",
        "_buf",
        "_sum",
        "_t_prev",
        "_w_prev",
        "_n_since_resum",
        "launched",
        "t_launch",
        "n_samples",
        "n_skipped_nonfinite",
        "n_skipped_time",
        "last_mean",
        "last_norm",
        "last_fast_mean",
        "fired_by",
    )

    def __init__(self, params: LaunchParams) -> None:
        self.params = params
        self._thr = params.threshold
        self._fast_thr = params.fast_threshold
        self._rx, self._ry, self._rz = params.lever_arm
        self._comp = params.lever_arm_compensation
        self.reset()

    def reset(self) -> None:
        """Forget the window and re-arm (``launched`` False)."""
        self._buf: deque[tuple[float, float]] = deque()
        self._sum = 0.0
        self._fast_buf: deque[tuple[float, float]] = deque()
        self._fast_sum = 0.0
        self._t_prev = math.nan
        self._w_prev: tuple[float, float, float] | None = None
        self._n_since_resum = 0
        self.launched = False
        self.t_launch: float | None = None
        self.n_samples = 0
        self.n_skipped_nonfinite = 0
        self.n_skipped_time = 0
        self.last_mean = math.nan  # m/s², ||ã||_mean of the last update (NaN while not covered)
        self.last_norm = math.nan  # m/s², (compensated) norm of the last sample
        self.last_fast_mean = math.nan  # m/s², mean over fast_window (NaN while off or not covered)
        self.fired_by = ""  # "eq29" or "fast_window": which test fired

    def update_imu(self, sample: ImuSample) -> bool:
        """Feed one IMU sample; True on the tick the launch is detected (once until reset)."""
        return self.update(sample.t, *sample.gyro_B.tolist(), *sample.acc_B.tolist())

    def update(self, t: float, gx: float, gy: float, gz: float, ax: float, ay: float, az: float) -> bool:
        """Same as ``update_imu`` on plain floats."""
        if not math.isfinite(ax + ay + az + t) or (self._comp and not math.isfinite(gx + gy + gz)):
            self.n_skipped_nonfinite += 1
            self._w_prev = None  # no finite difference across a bad sample
            return False
        t_prev = self._t_prev
        if t_prev == t_prev and not t > t_prev:
            self.n_skipped_time += 1
            return False
        if self._comp:
            w_prev = self._w_prev
            if w_prev is not None and t - t_prev <= self.params.dt_max:
                inv_dt = 1.0 / (t - t_prev)
                dwx = (gx - w_prev[0]) * inv_dt  # backward difference for ω̇
                dwy = (gy - w_prev[1]) * inv_dt
                dwz = (gz - w_prev[2]) * inv_dt
            else:
                dwx = dwy = dwz = 0.0
            rx, ry, rz = self._rx, self._ry, self._rz
            # ω × r, then ω × (ω × r) + ω̇ × r
            cx = gy * rz - gz * ry
            cy = gz * rx - gx * rz
            cz = gx * ry - gy * rx
            ax -= gy * cz - gz * cy + dwy * rz - dwz * ry
            ay -= gz * cx - gx * cz + dwz * rx - dwx * rz
            az -= gx * cy - gy * cx + dwx * ry - dwy * rx
            self._w_prev = (gx, gy, gz)
        self._t_prev = t
        self.n_samples += 1
        norm = math.sqrt(ax * ax + ay * ay + az * az)
        self.last_norm = norm

        buf = self._buf
        buf.append((t, norm))
        self._sum += norm
        t_start = t - self.params.window
        while buf[0][0] <= t_start:
            self._sum -= buf.popleft()[1]
        self._n_since_resum += 1
        if self._n_since_resum >= 4096:  # bound the round-off of the running sums
            self._sum = math.fsum(v for _, v in buf)
            self._fast_sum = math.fsum(v for _, v in self._fast_buf)
            self._n_since_resum = 0
        # covered: the samples in the window span enough of it; the oldest sample stands for
        # one sample period before it, unless it follows a gap
        dt = t - t_prev if t_prev == t_prev else 0.0
        lead = dt if dt <= self.params.dt_max else 0.0
        min_coverage = self.params.min_coverage
        fast = False
        fast_window = self.params.fast_window
        if fast_window > 0.0:  # the same running mean over the shorter window
            fbuf = self._fast_buf
            fbuf.append((t, norm))
            self._fast_sum += norm
            t_fast = t - fast_window
            while fbuf[0][0] <= t_fast:
                self._fast_sum -= fbuf.popleft()[1]
            if t - fbuf[0][0] + lead < min_coverage * fast_window:
                self.last_fast_mean = math.nan
            else:
                fast_mean = self._fast_sum / len(fbuf)
                self.last_fast_mean = fast_mean
                fast = fast_mean < self._fast_thr
        if t - buf[0][0] + lead < min_coverage * self.params.window:
            self.last_mean = math.nan
            eq29 = False
        else:
            mean = self._sum / len(buf)
            self.last_mean = mean
            eq29 = mean < self._thr  # (29)
        if self.launched or not (eq29 or fast):
            return False
        self.launched = True
        self.t_launch = t
        self.fired_by = "eq29" if eq29 else "fast_window"
        return True


@dataclass(frozen=True, slots=True)
class LeverArmFit:
    """Least-squares lever arm r (and optional accelerometer offset) from a free-fall segment."""

    r_B: tuple[float, float, float]  # m, IMU position from the centre of mass, body frame
    offset_B: tuple[float, float, float]  # m/s², fitted constant specific-force offset (0 if not fitted)
    n: int  # samples used
    rms_before: float  # m/s², rms of the accelerometer (free fall: ideally 0) before compensation
    rms_after: float  # m/s², rms residual after compensation
    singular_values: tuple[float, ...]  # of the regressor: small ones mean poorly excited directions


def estimate_lever_arm(
    t: np.ndarray,
    gyro_B: np.ndarray,
    acc_B: np.ndarray,
    fit_offset: bool = False,
) -> LeverArmFit:
    """Fit r in ã = ω̇ × r + ω × (ω × r) (+ b) over a free-fall segment, by least squares.

    In free fall the centre of mass has zero specific force (up to drag), so the accelerometer
    reads only the lever-arm term, linear in r: ã = (ω̇^∧ + ω^∧ ω^∧) r, ω̇ from central
    differences of the gyro (offline: the whole segment is available). The segment must be
    unpowered and tumbling; the component of r along a fixed spin axis is unobservable (it
    shows as a small singular value) and does not matter for the compensation in that motion.
    ``fit_offset`` adds a constant offset b (accelerometer bias, drag); it is poorly separable
    from r when |ω| is nearly constant, so it is off by default.
    """
    t = np.asarray(t, dtype=float)
    w = np.asarray(gyro_B, dtype=float)
    a = np.asarray(acc_B, dtype=float)
    ok = np.isfinite(t) & np.isfinite(w).all(axis=1) & np.isfinite(a).all(axis=1)
    t, w, a = t[ok], w[ok], a[ok]
    n = len(t)
    if n < 5:
        raise ValueError(f"need at least 5 finite samples in the free-fall segment, got {n}")
    w_dot = np.gradient(w, t, axis=0)

    def skew_rows(v: np.ndarray) -> np.ndarray:
        z = np.zeros(len(v))
        return np.stack(
            [
                np.stack([z, -v[:, 2], v[:, 1]], axis=1),
                np.stack([v[:, 2], z, -v[:, 0]], axis=1),
                np.stack([-v[:, 1], v[:, 0], z], axis=1),
            ],
            axis=1,
        )

    W = skew_rows(w)
    A = skew_rows(w_dot) + W @ W  # (n, 3, 3)
    if fit_offset:
        A = np.concatenate([A, np.broadcast_to(np.eye(3), (n, 3, 3))], axis=2)
    A2 = A.reshape(3 * n, -1)
    y = a.reshape(-1)
    x, *_ = np.linalg.lstsq(A2, y, rcond=None)
    sv = np.linalg.svd(A2, compute_uv=False)
    resid = y - A2 @ x
    r = tuple(float(v) for v in x[:3])
    off = tuple(float(v) for v in x[3:6]) if fit_offset else (0.0, 0.0, 0.0)
    return LeverArmFit(
        r_B=r,
        offset_B=off,
        n=n,
        rms_before=float(np.sqrt(np.mean(y * y))),
        rms_after=float(np.sqrt(np.mean(resid * resid))),
        singular_values=tuple(float(s) for s in sv),
    )
