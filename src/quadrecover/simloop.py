"""The compiled parts of the simulator's loop (``sim.run_throw``).

What the loop measures while it runs (peaks, heights, estimate errors: ``observe_*`` into one
float vector, layout ``M_*``), the FIFO of rotor commands on their way over the autopilot
link (``pending_*``), and ``fly_free``: the whole loop compiled for the common case of free
flight without vision, calling the same kernels as the Python loop does through the world's
and the stack's classes (physics ``world.dynamics``, IMU ``world.imu.measure``, range
``world.rangefinder.range_measure``, the on-board tick ``onboard.tick``). ``sim.run_throw``
hands over to it whenever it can and takes back whenever something needs Python; a test
checks that both loops fly a throw the same, bit for bit.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .onboard.estimation.height import H_Z
from .onboard.recovery.supervisor import SUP_STAGE
from .onboard.tick import (
    S_LAW,
    S_N_EV,
    S_Q,
    S_Z_REF,
    TICK_IDLE,
    TICK_THRUSTS,
    drop_imu_sample,
    imu_sample_ok,
    nonfinite_event,
    range_tick,
    stack_tick,
)
from .world.dynamics import S_WIND0, contact_acceleration, physics_steps
from .world.imu import measure
from .world.rangefinder import range_measure

# Without a full log, metrics and the hold monitor read the stack's telemetry at 100 Hz
# (every 5th IMU sample): enough for 0.1 m / 0.3 m bounds, and a fifth of the cost.
TELEMETRY_DECIMATION = 5


# sim.HoldMonitor's state vector: first entry into the final stage (NaN: none), the largest
# height error (m, stage-3 runs), when the hold bound was broken (NaN: never)
H_T_FINAL, H_MAX_ERR, H_LEFT_AT = 0, 1, 2


@njit(cache=True)
def hold_height(h, t, stage, z_ref, z_true, settle_time, tolerance):
    """Stage-3 runs: from ``settle_time`` after stage 3 is first entered, the largest
    |z_true − z_ref| and the first time it exceeded ``tolerance`` (h: layout H_*)."""
    if h[H_T_FINAL] != h[H_T_FINAL]:
        if stage == 3:
            h[H_T_FINAL] = t
        return
    if t < h[H_T_FINAL] + settle_time or not math.isfinite(z_ref):
        return
    err = abs(z_true - z_ref)
    if err > h[H_MAX_ERR]:
        h[H_MAX_ERR] = err
    if err > tolerance and h[H_LEFT_AT] != h[H_LEFT_AT]:
        h[H_LEFT_AT] = t


# ---- what the loop measures, in one float vector (the compiled flight loop fills it too)
(
    M_ACC_IMU,
    M_ACC_TRUTH,
    M_RATE_IMU,
    M_RATE_TRUTH,
    M_SPEED_TRUTH,
    M_Z_RELEASE,
    M_Z_MIN,
    M_ATT_SQ,
    M_ATT_N,
    M_H_SQ,
    M_H_N,
    M_N_IMU,
    M_T_TOUCH,
) = range(13)
M_SIZE = 13


def new_measures() -> np.ndarray:
    m = np.zeros(M_SIZE)
    m[M_Z_RELEASE] = m[M_T_TOUCH] = math.nan
    m[M_Z_MIN] = math.inf
    return m


@njit(cache=True)
def observe_truth(m, released, p, v, q, omega, a):
    """The truth at a sensor time: False if it is not finite; else the paper's peaks of the
    whole throw (the push in the hand and the flight) and the heights after release."""
    px, py, pz = p[0], p[1], p[2]
    if (px + py + pz + q[0] + q[1] + q[2] + q[3]) * 0.0 != 0.0:  # NaN or inf somewhere
        return False
    if not released:
        x = math.sqrt(a[0] * a[0] + a[1] * a[1] + (a[2] + 9.81) ** 2)
        if x > m[M_ACC_TRUTH]:
            m[M_ACC_TRUTH] = x
    x = math.sqrt(omega[0] * omega[0] + omega[1] * omega[1] + omega[2] * omega[2])
    if x > m[M_RATE_TRUTH]:
        m[M_RATE_TRUTH] = x
    x = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if x > m[M_SPEED_TRUTH]:
        m[M_SPEED_TRUTH] = x
    if released:
        if m[M_Z_RELEASE] != m[M_Z_RELEASE]:
            m[M_Z_RELEASE] = pz
        if pz < m[M_Z_MIN]:
            m[M_Z_MIN] = pz
    return True


@njit(cache=True)
def observe_imu(m, released, gx, gy, gz, ax, ay, az):
    """An IMU sample: its peaks (acceleration in the hand, rate over the whole throw)."""
    if not released:
        x = math.sqrt(ax * ax + ay * ay + az * az)
        if x > m[M_ACC_IMU]:
            m[M_ACC_IMU] = x
    x = math.sqrt(gx * gx + gy * gy + gz * gz)
    if x > m[M_RATE_IMU]:
        m[M_RATE_IMU] = x


@njit(cache=True)
def observe_estimates(m, released, stage, q_hat, q_true, z_hat, z_true):
    """The stack's estimates against the truth (at telemetry rate): tilt error from stage 1,
    height error from stage 2, as sums for their RMS."""
    if released and stage >= 1:
        e = tilt_error(q_hat, q_true)
        m[M_ATT_SQ] += e * e
        m[M_ATT_N] += 1.0
    if released and stage >= 2 and math.isfinite(z_hat):
        h = z_hat - z_true
        m[M_H_SQ] += h * h
        m[M_H_N] += 1.0


@njit(cache=True)
def tilt_error(q_hat, q_true):
    """Angle between the estimated and true gravity directions in body axes, rad (quaternions as 4 floats).

    Heading is not observable from the IMU (the estimate's yaw is arbitrary), so the
    comparison is of q⁻¹ ⊙ e_z (the third row of R_WB), which does not depend on it.
    """
    aw, ax, ay, az = q_hat[0], q_hat[1], q_hat[2], q_hat[3]
    bw, bx, by, bz = q_true[0], q_true[1], q_true[2], q_true[3]
    c = (
        4.0 * (ax * az - aw * ay) * (bx * bz - bw * by)
        + 4.0 * (ay * az + aw * ax) * (by * bz + bw * bx)
        + (1.0 - 2.0 * (ax * ax + ay * ay)) * (1.0 - 2.0 * (bx * bx + by * by))
    )
    return math.acos(max(-1.0, min(1.0, c)))


# ---- rotor commands on their way over the autopilot link: a FIFO of (time they take effect, f1..f4)


def pending_rows(latency: float, dt: float) -> int:
    """FIFO rows that never fill: at most one command per physics step dt is on the link."""
    return max(8, int(math.ceil(latency / dt)) + 2)


@njit(cache=True)
def pending_push(pq, ix, t, f):
    """Append (t, f) to the FIFO pq (ix[IX_HEAD], ix[IX_COUNT]; sized by ``pending_rows``, so
    it does not fill: if it did, its oldest command would be dropped)."""
    rows = pq.shape[0]
    if ix[IX_COUNT] == rows:
        ix[IX_HEAD] = (ix[IX_HEAD] + 1) % rows
        ix[IX_COUNT] -= 1
    j = (ix[IX_HEAD] + ix[IX_COUNT]) % rows
    pq[j, 0] = t
    for i in range(4):
        pq[j, 1 + i] = f[i]
    ix[IX_COUNT] += 1


@njit(cache=True)
def pending_pop_due(pq, ix, t, cmd):
    """The commands that take effect by t (within 10⁻¹² s) become the motor command, in order."""
    while ix[IX_COUNT] > 0 and pq[ix[IX_HEAD], 0] <= t + 1e-12:
        for i in range(4):
            cmd[i] = pq[ix[IX_HEAD], 1 + i]
        ix[IX_HEAD] = (ix[IX_HEAD] + 1) % pq.shape[0]
        ix[IX_COUNT] -= 1


# int state of the loop: FIFO head and length; world step; IMU noise row; range uniform row;
# touch-downs in the impacts buffer
IX_HEAD, IX_COUNT, IX_N, IX_IMU_ROW, IX_RANGE_ROW, IX_N_IMPACTS = range(6)
IX_SIZE = 6

# why fly_free returned
FLY_DONE, FLY_REFILL, FLY_EVENTS, FLY_NAN, FLY_IMPACTS = range(5)


@njit(cache=True)
def fly_free(
    s,
    kv,
    dt,
    t_stop,
    t_release,
    ground,
    impacts,
    cmd,
    pq,
    ix,
    latency,
    m,
    hold,
    settle,
    tolerance,
    imu_sched,
    imu_st,
    noise,
    range_sched,
    geo,
    uniforms,
    last_cmd,
    idle,
    S,
    ks,
    k,
    a_st,
    a_pp,
    l_st,
    l_buf,
    l_pp,
    h_st,
    h_pp,
    s_st,
    s_pp,
    tr,
    ev,
):
    """The simulator's loop (``run_throw``) in free flight without vision, compiled: the world
    (``World.advance``: physics, the IMU and the range sensor with the world's schedules), the
    on-board tick (``OnboardStack.update_imu`` / ``update_range`` through tick.py's kernels),
    the link latency and what the loop measures, until something needs Python: the end
    (t ≥ t_stop), a used-up noise block, events to log, a non-finite truth, or touch-downs
    for the world's list (rows of ``impacts``: t, speed; ``ground``: [in contact]).

    ``imu_sched``, ``range_sched``: [t0, period, n, t_next] of each sensor; ``last_cmd``: the
    stack's last command (N, 4), kept when a sample is dropped or the law fails."""
    imu_out = np.empty(6)
    b = np.empty(S_WIND0)  # the truth at a sample time
    while True:
        if ix[IX_IMU_ROW] >= noise.shape[0] or ix[IX_RANGE_ROW] >= uniforms.shape[0]:
            return FLY_REFILL
        t_next = min(imu_sched[3], range_sched[3])
        n0 = ix[IX_N]
        steps, impact = physics_steps(s, cmd, kv, n0, dt, t_next, t_stop)
        n = n0 + steps
        ix[IX_N] = n
        t = n * dt
        if impact >= 0.0:  # the last step touched the ground; the ones before did not
            if not (ground[0] != 0.0 and steps == 1) and impact > 0.0:  # a touch-down (World.impacts)
                j = ix[IX_N_IMPACTS]
                impacts[j, 0], impacts[j, 1] = t, impact
                ix[IX_N_IMPACTS] = j + 1
            ground[0] = 1.0
        else:
            ground[0] = 0.0
        if t >= t_release and m[M_T_TOUCH] != m[M_T_TOUCH] and ground[0] != 0.0:
            m[M_T_TOUCH] = t
        t_due = t + 1e-9 * dt
        imu_due = imu_sched[3] <= t_due
        range_due = range_sched[3] <= t_due
        if not (imu_due or range_due):
            if ix[IX_N_IMPACTS] > 0:
                return FLY_IMPACTS
            if not t < t_stop:
                return FLY_DONE
            continue
        # ---- the truth at the sample time (World.truth), the samples (World._sample_due)
        b[:] = s[:S_WIND0]  # [p v q ω | a (3) | q̇ (4) | α (3) | f (4)]
        if ground[0] != 0.0:
            contact_acceleration(b, kv)
        p, v, q, omega, a_W, alpha = b[0:3], b[3:6], b[6:10], b[10:13], b[13:16], b[20:23]
        released = t >= t_release
        if imu_due:
            measure(q, a_W, omega, alpha, imu_st, noise, ix[IX_IMU_ROW], imu_out)
            ix[IX_IMU_ROW] += 1
            while imu_sched[3] <= t_due:
                imu_sched[2] += 1.0
                imu_sched[3] = imu_sched[0] + imu_sched[2] * imu_sched[1]
        if range_due:
            u = uniforms[ix[IX_RANGE_ROW]]
            distance = range_measure(q, p, geo, u[0], u[1], u[2], u[3])
            ix[IX_RANGE_ROW] += 1
            while range_sched[3] <= t_due:
                range_sched[2] += 1.0
                range_sched[3] = range_sched[0] + range_sched[2] * range_sched[1]
        if not observe_truth(m, released, p, v, q, omega, a_W):
            return FLY_NAN
        if imu_due:
            gx, gy, gz, ax, ay, az = imu_out[0], imu_out[1], imu_out[2], imu_out[3], imu_out[4], imu_out[5]
            if imu_sample_ok(S, t, gx, gy, gz, ax, ay, az):
                code, _ = stack_tick(
                    S,
                    ks,
                    k,
                    a_st,
                    a_pp,
                    l_st,
                    l_buf,
                    l_pp,
                    h_st,
                    h_pp,
                    s_st,
                    s_pp,
                    tr,
                    ev,
                    t,
                    gx,
                    gy,
                    gz,
                    ax,
                    ay,
                    az,
                )
                if code == TICK_THRUSTS:
                    last_cmd[:] = S[S_LAW : S_LAW + 4]
                elif code == TICK_IDLE:
                    last_cmd[:] = idle
                else:
                    nonfinite_event(S, ev, t)
            else:
                drop_imu_sample(S, ev, t)
            observe_imu(m, released, gx, gy, gz, ax, ay, az)
            pending_push(pq, ix, t + latency, last_cmd)
            m[M_N_IMU] += 1.0
            if m[M_N_IMU] % TELEMETRY_DECIMATION == 0.0:
                stage = int(s_st[SUP_STAGE])
                q_hat = S[S_Q : S_Q + 4]
                observe_estimates(m, released, stage, q_hat, q, h_st[H_Z], p[2])
                hold_height(hold, t, stage, S[S_Z_REF], p[2], settle, tolerance)
        if range_due:
            range_tick(S, ks, h_st, h_pp, s_st, ev, t, distance)
        pending_pop_due(pq, ix, t, cmd)
        if S[S_N_EV] > 0.0:
            return FLY_EVENTS
        if ix[IX_N_IMPACTS] > 0:
            return FLY_IMPACTS
        if not t < t_stop:
            return FLY_DONE
