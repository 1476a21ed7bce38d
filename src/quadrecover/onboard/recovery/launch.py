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

Beyond the paper (``lever_arm_uncertainty`` δr, the tumbling test): the compensation is only
as good as r. A centre of mass a centimetre off and an IMU mounted a centimetre off leave
|ω|² δr (3–4 m/s² at 13 rad/s and 2 cm) in the compensated norm of a free tumble, above
(29)'s threshold. A third test fires when (29)'s window mean is below the threshold widened by
min(δr · mean |ω|², ``tumble_widen_max``) *and* the rotation in that window is torque-free:
the mean of |ω̇ − ω̇_Euler| is below ``tumble_torque_free_max``, with ω̇_Euler = −J⁻¹(ω × Jω)
of (4) at zero torque on the believed inertia J. With the rotors idle a thrown vehicle spins
freely; a hand turning an IMU fast applies torques (BROAD 07: the windows this test's
widening would let through have a mean of 40 rad/s² or more, params/estimation.yaml).
``lever_arm_uncertainty`` = 0 turns it off. The mean |ω̇| of finite differences carries the
gyro's noise, σ √2 / Δt per sample, ~1 rad/s² at 500 Hz on an MPU-6000 but tens at 8 kHz: on a
fast IMU the test would not pass (it never fires early, it stops helping).

Bad samples never raise: a non-finite sample is skipped and counted (it does not enter the
window, and it resets the finite difference).

The detector is one compiled kernel (``launch_update``, numba, no fast-math) on a state vector
(layout ``L_*``) and ring buffers of the two windows, so that the stack's compiled tick runs
the same code; ``LaunchDetector`` is its Python face.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ...config import ConfigError, check_finite, check_positive, check_range
from ...messages import ImuSample
from ...statevec import optional_slot, slot, slots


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
    lever_arm_uncertainty: float  # m, δr: the tumbling test widens (29) by δr |ω|² (0: off)
    tumble_widen_max: float  # m/s², the widening's cap
    tumble_torque_free_max: float  # rad/s², mean |ω̇ − ω̇_Euler| below which a rotation is torque-free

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
        check_range("lever_arm_uncertainty", self.lever_arm_uncertainty, 0.0, 0.2)
        check_range("tumble_widen_max", self.tumble_widen_max, 0.0, 9.0)
        check_positive("tumble_torque_free_max", self.tumble_torque_free_max)

    @property
    def threshold(self) -> float:
        """|c_idle| + t_launch of (29), m/s²."""
        return abs(self.c_idle) + self.t_launch

    @property
    def fast_threshold(self) -> float:
        """|c_idle| + fast_t_launch, m/s², the short window's threshold."""
        return abs(self.c_idle) + self.fast_t_launch


@njit(cache=True)
def launch_condition(acc_norm_mean, threshold):
    """(29): ||ã||_mean < |c_idle| + t_launch, the threshold (``LaunchParams.threshold``)."""
    return acc_norm_mean < threshold


def lever_arm_specific_force(omega_B: np.ndarray, omega_dot_B: np.ndarray, r_B: np.ndarray) -> np.ndarray:
    """ω̇ × r + ω × (ω × r) in m/s²: what an IMU at r sees beyond the centre's specific force."""
    omega_B = np.asarray(omega_B, dtype=float)
    return np.cross(omega_dot_B, r_B) + np.cross(omega_B, np.cross(omega_B, r_B))


# Layout of the state vector (floats; flags 0/1, NaN = none).
(
    L_T_PREV,  # s, last accepted sample
    L_W_PREV,  # 3: rad/s, last gyro sample for the finite difference ω̇
    L_HAS_W_PREV,
    L_SUM,  # 3: running sums of (29)'s window: norm, |ω|², |ω̇ − ω̇_Euler|
    L_FAST_SUM,  # the fast window's: norm
    L_N_SINCE_RESUM,
    L_LAUNCHED,
    L_T_LAUNCH,
    L_FIRED_BY,  # 0 not yet, 1 (29), 2 the fast window, 3 the tumbling test
    L_N_SAMPLES,
    L_N_SKIP_NONFINITE,
    L_N_SKIP_TIME,
    L_LAST_MEAN,
    L_LAST_NORM,
    L_LAST_FAST_MEAN,
    L_LAST_WIDEN,  # m/s², the tumbling test's widening (NaN while not covered)
    L_LAST_TORQUE_RES,  # rad/s², its mean |ω̇ − ω̇_Euler|
    L_HEAD,  # ring buffers: oldest index, length
    L_COUNT,
    L_FAST_HEAD,
    L_FAST_COUNT,
    L_SIZE,
) = slots(
    "launch state",
    t_prev=1,
    w_prev=3,
    has_w_prev=1,
    sum=3,
    fast_sum=1,
    n_since_resum=1,
    launched=1,
    t_launch=1,
    fired_by=1,
    n_samples=1,
    n_skip_nonfinite=1,
    n_skip_time=1,
    last_mean=1,
    last_norm=1,
    last_fast_mean=1,
    last_widen=1,
    last_torque_res=1,
    head=1,
    count=1,
    fast_head=1,
    fast_count=1,
)
FIRED_BY = ("", "eq29", "fast_window", "tumbling")

# Ring buffers ``buf`` (BUF_ROWS, BUFFER): rows t, norm, |ω|², |ω̇ − ω̇_Euler| of the (29) window,
# then t, norm of the fast window.
BUF_ROWS = 6
FAST_ROW = 4
# 4096 samples span the 50 ms window up to 80 kHz; beyond that the oldest sample is dropped.
BUFFER = 4096
RESUM_EVERY = 4096  # samples between exact re-sums of the running sums (bounds their round-off)

# Layout of the parameter vector.
(
    P_WINDOW,
    P_FAST_WINDOW,
    P_THR,
    P_FAST_THR,
    P_R,
    P_COMP,
    P_DT_MAX,
    P_MIN_COVERAGE,
    P_DR,
    P_WIDEN_MAX,
    P_TF_MAX,
    P_EULER,  # 3: (J_y − J_z)/J_x, (J_z − J_x)/J_y, (J_x − J_y)/J_z of ω̇_Euler
    P_SIZE,
) = slots(
    "launch parameters",
    window=1,
    fast_window=1,
    thr=1,
    fast_thr=1,
    r=3,
    comp=1,
    dt_max=1,
    min_coverage=1,
    dr=1,
    widen_max=1,
    tf_max=1,
    euler=3,
)


def launch_param_vector(p: LaunchParams, inertia=None) -> np.ndarray:
    """The kernel's parameters; ``inertia`` (kg m², diag J) is the vehicle's believed one, which
    the tumbling test needs (and only it: None is allowed while the test is off). The test acts
    only on the compensated norm (its ω̇ and r): without the compensation it is off."""
    dr = p.lever_arm_uncertainty if p.lever_arm_compensation else 0.0
    if dr > 0.0:
        if inertia is None:
            raise ConfigError(
                "launch: the tumbling test (lever_arm_uncertainty > 0) needs the vehicle's inertia"
            )
        jx, jy, jz = (float(v) for v in inertia)
        for i, v in enumerate((jx, jy, jz)):
            check_positive(f"inertia[{i}]", v)
        euler = ((jy - jz) / jx, (jz - jx) / jy, (jx - jy) / jz)
    else:
        euler = (0.0, 0.0, 0.0)
    return np.array(
        [
            p.window,
            p.fast_window,
            p.threshold,
            p.fast_threshold,
            *p.lever_arm,
            float(p.lever_arm_compensation),
            p.dt_max,
            p.min_coverage,
            dr,
            p.tumble_widen_max,
            p.tumble_torque_free_max,
            *euler,
        ]
    )


def new_launch_state() -> tuple[np.ndarray, np.ndarray]:
    """(state vector, ring buffers) of a re-armed detector."""
    st = np.zeros(L_SIZE)
    for i in (
        L_T_PREV,
        L_T_LAUNCH,
        L_LAST_MEAN,
        L_LAST_NORM,
        L_LAST_FAST_MEAN,
        L_LAST_WIDEN,
        L_LAST_TORQUE_RES,
    ):
        st[i] = math.nan
    return st, np.zeros((BUF_ROWS, BUFFER))


@njit(cache=True)
def exact_sum(x, start, n):
    """Correctly rounded sum of the ring-buffer values x[start], x[start + 1], … (n of them,
    wrapping): Shewchuk's partials with the final rounding of Python's ``math.fsum``."""
    partials = np.empty(64)
    m = 0
    for j in range(n):
        v = x[(start + j) % x.shape[0]]
        i = 0
        for k in range(m):
            y = partials[k]
            if abs(v) < abs(y):
                v, y = y, v
            hi = v + y
            lo = y - (hi - v)
            if lo != 0.0:
                partials[i] = lo
                i += 1
            v = hi
        partials[i] = v
        m = i + 1
    if m == 0:
        return 0.0
    m -= 1
    hi = partials[m]
    lo = 0.0
    while m > 0:
        v = hi
        m -= 1
        y = partials[m]
        hi = v + y
        lo = y - (hi - v)
        if lo != 0.0:
            break
    if m > 0 and ((lo < 0.0 and partials[m - 1] < 0.0) or (lo > 0.0 and partials[m - 1] > 0.0)):
        y = lo * 2.0
        v = hi + y
        if y == v - hi:
            hi = v
    return hi


@njit(cache=True)
def _drop_oldest(st, buf, row, nv, i_sum, head, cap):
    for v in range(nv):
        st[i_sum + v] -= buf[row + 1 + v, head]
    return (head + 1) % cap


@njit(cache=True)
def _push(st, buf, row, nv, i_head, i_count, i_sum, t, v0, v1, v2, t_start):
    """Append t to row ``row`` of buf and the nv values v0, v1, v2 to the rows after it (their
    running sums in st[i_sum:i_sum + nv]), drop the samples at or before t_start; returns the
    time of the oldest sample left."""
    cap = buf.shape[1]
    head, count = int(st[i_head]), int(st[i_count])
    if count == cap:  # full: drop the oldest
        head = _drop_oldest(st, buf, row, nv, i_sum, head, cap)
        count -= 1
    j = (head + count) % cap
    buf[row, j] = t
    buf[row + 1, j] = v0
    st[i_sum] += v0
    if nv > 1:
        buf[row + 2, j] = v1
        buf[row + 3, j] = v2
        st[i_sum + 1] += v1
        st[i_sum + 2] += v2
    count += 1
    while buf[row, head] <= t_start:
        head = _drop_oldest(st, buf, row, nv, i_sum, head, cap)
        count -= 1
    st[i_head], st[i_count] = head, count
    return buf[row, head]


@njit(cache=True)
def launch_update(st, buf, pp, t, gx, gy, gz, ax, ay, az):
    """Feed one IMU sample (floats); True on the sample the launch is detected (once until re-armed)."""
    comp = pp[P_COMP] != 0.0
    if not math.isfinite(ax + ay + az + t) or (comp and not math.isfinite(gx + gy + gz)):
        st[L_N_SKIP_NONFINITE] += 1.0
        st[L_HAS_W_PREV] = 0.0  # no finite difference across a bad sample
        return False
    t_prev = st[L_T_PREV]
    if t_prev == t_prev and not t > t_prev:
        st[L_N_SKIP_TIME] += 1.0
        return False
    tumble = pp[P_DR] > 0.0  # the tumbling test is on (only with the compensation: its ω̇ and r)
    torque_res = 0.0
    if comp:
        if st[L_HAS_W_PREV] != 0.0 and t - t_prev <= pp[P_DT_MAX]:
            inv_dt = 1.0 / (t - t_prev)
            dwx = (gx - st[L_W_PREV]) * inv_dt  # backward difference for ω̇
            dwy = (gy - st[L_W_PREV + 1]) * inv_dt
            dwz = (gz - st[L_W_PREV + 2]) * inv_dt
            # ω̇ − ω̇_Euler, ω̇_Euler = −J⁻¹(ω × Jω) of (4) with τ = 0 (previous sample's ω: the
            # backward difference's midpoint is between the two, the error is O(Δt) of a smooth ω)
            if tumble:
                wx, wy, wz = st[L_W_PREV], st[L_W_PREV + 1], st[L_W_PREV + 2]
                ex = dwx - pp[P_EULER] * wy * wz
                ey = dwy - pp[P_EULER + 1] * wz * wx
                ez = dwz - pp[P_EULER + 2] * wx * wy
                torque_res = math.sqrt(ex * ex + ey * ey + ez * ez)
        else:
            dwx = dwy = dwz = 0.0
        rx, ry, rz = pp[P_R], pp[P_R + 1], pp[P_R + 2]
        # ω × r, then ω × (ω × r) + ω̇ × r
        cx = gy * rz - gz * ry
        cy = gz * rx - gx * rz
        cz = gx * ry - gy * rx
        ax -= gy * cz - gz * cy + dwy * rz - dwz * ry
        ay -= gz * cx - gx * cz + dwz * rx - dwx * rz
        az -= gx * cy - gy * cx + dwx * ry - dwy * rx
        st[L_W_PREV], st[L_W_PREV + 1], st[L_W_PREV + 2] = gx, gy, gz
        st[L_HAS_W_PREV] = 1.0
    st[L_T_PREV] = t
    st[L_N_SAMPLES] += 1.0
    norm = math.sqrt(ax * ax + ay * ay + az * az)
    st[L_LAST_NORM] = norm

    window = pp[P_WINDOW]
    nv = 3 if tumble else 1  # the tumbling test's |ω|² and torque residual beside the norm
    w2 = gx * gx + gy * gy + gz * gz if tumble else 0.0
    t_oldest = _push(st, buf, 0, nv, L_HEAD, L_COUNT, L_SUM, t, norm, w2, torque_res, t - window)
    st[L_N_SINCE_RESUM] += 1.0
    if st[L_N_SINCE_RESUM] >= RESUM_EVERY:  # bound the round-off of the running sums
        for v in range(nv):
            st[L_SUM + v] = exact_sum(buf[1 + v], int(st[L_HEAD]), int(st[L_COUNT]))
        st[L_FAST_SUM] = exact_sum(buf[FAST_ROW + 1], int(st[L_FAST_HEAD]), int(st[L_FAST_COUNT]))
        st[L_N_SINCE_RESUM] = 0.0
    # covered: the samples in the window span enough of it; the oldest sample stands for
    # one sample period before it, unless it follows a gap
    dt = t - t_prev if t_prev == t_prev else 0.0
    lead = dt if dt <= pp[P_DT_MAX] else 0.0
    min_coverage = pp[P_MIN_COVERAGE]
    fast = False
    fast_window = pp[P_FAST_WINDOW]
    if fast_window > 0.0:  # the same running mean over the shorter window
        f_oldest = _push(
            st, buf, FAST_ROW, 1, L_FAST_HEAD, L_FAST_COUNT, L_FAST_SUM, t, norm, 0.0, 0.0, t - fast_window
        )
        if t - f_oldest + lead < min_coverage * fast_window:
            st[L_LAST_FAST_MEAN] = math.nan
        else:
            fast_mean = st[L_FAST_SUM] / st[L_FAST_COUNT]
            st[L_LAST_FAST_MEAN] = fast_mean
            fast = launch_condition(fast_mean, pp[P_FAST_THR])
    tumbling = False
    if t - t_oldest + lead < min_coverage * window:
        st[L_LAST_MEAN] = st[L_LAST_WIDEN] = st[L_LAST_TORQUE_RES] = math.nan
        eq29 = False
    else:
        n = st[L_COUNT]
        mean = st[L_SUM] / n
        st[L_LAST_MEAN] = mean
        eq29 = launch_condition(mean, pp[P_THR])  # (29)
        if tumble:  # the tumbling test: (29) widened by δr |ω|², in a torque-free spin
            widen = min(pp[P_DR] * st[L_SUM + 1] / n, pp[P_WIDEN_MAX])
            res = st[L_SUM + 2] / n
            st[L_LAST_WIDEN], st[L_LAST_TORQUE_RES] = widen, res
            tumbling = res < pp[P_TF_MAX] and launch_condition(mean, pp[P_THR] + widen)
    if st[L_LAUNCHED] != 0.0 or not (eq29 or fast or tumbling):
        return False
    st[L_LAUNCHED] = 1.0
    st[L_T_LAUNCH] = t
    st[L_FIRED_BY] = 1.0 if eq29 else (2.0 if fast else 3.0)
    return True


class LaunchDetector:
    """Moving-window test of (29), optionally on the lever-arm-compensated accelerometer,
    optionally a shorter window with a stricter threshold, and optionally the tumbling test
    (any of them fires). ``inertia`` (kg m², diag J, the vehicle's believed) is needed by the
    tumbling test only.

    The state is ``st`` (layout ``L_*``) and ``buf`` (the windows), updated in place by the
    compiled ``launch_update``; the attributes below read them."""

    __slots__ = ("params", "pp", "st", "buf")

    def __init__(self, params: LaunchParams, inertia=None) -> None:
        self.params = params
        self.pp = launch_param_vector(params, inertia)
        self.st, self.buf = new_launch_state()

    def reset(self) -> None:
        """Forget the window and re-arm (``launched`` False)."""
        self.st[:] = new_launch_state()[0]

    launched = slot(L_LAUNCHED, bool)
    n_samples = slot(L_N_SAMPLES, int)
    n_skipped_nonfinite = slot(L_N_SKIP_NONFINITE, int)
    n_skipped_time = slot(L_N_SKIP_TIME, int)
    last_mean = slot(L_LAST_MEAN)  # m/s², ||ã||_mean of the last update (NaN while not covered)
    last_norm = slot(L_LAST_NORM)  # m/s², (compensated) norm of the last sample
    last_fast_mean = slot(L_LAST_FAST_MEAN)  # m/s², mean over fast_window (NaN while off or not covered)
    last_widen = slot(L_LAST_WIDEN)  # m/s², the tumbling test's widening (NaN while off or not covered)
    last_torque_res = slot(L_LAST_TORQUE_RES)  # rad/s², its mean |ω̇ − ω̇_Euler| (NaN likewise)

    t_launch = optional_slot(L_T_LAUNCH, "s, time of the sample the launch was detected on (None before).")

    @property
    def fired_by(self) -> str:
        """Which test fired: "eq29", "fast_window" or "tumbling" ("" before)."""
        return FIRED_BY[int(self.st[L_FIRED_BY])]

    def update_imu(self, sample: ImuSample) -> bool:
        """Feed one IMU sample; True on the tick the launch is detected (once until reset)."""
        return self.update(sample.t, *sample.gyro_B.tolist(), *sample.acc_B.tolist())

    def update(self, t: float, gx: float, gy: float, gz: float, ax: float, ay: float, az: float) -> bool:
        """Same as ``update_imu`` on plain floats."""
        return launch_update(
            self.st,
            self.buf,
            self.pp,
            float(t),
            float(gx),
            float(gy),
            float(gz),
            float(ax),
            float(ay),
            float(az),
        )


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
