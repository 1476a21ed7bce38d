"""The compiled parts of the simulator's loop (``sim.run_throw``), and the loop itself.

What the loop measures while it runs (peaks, heights, estimate errors) and the hold monitor's
state are one float vector, the monitor (layout ``MONITOR``, measures ``M_*``); the rotor
commands on their way over the autopilot link are another, the link (layout ``LINK``, a
FIFO). ``fly_free`` is the whole loop compiled for the common case of free flight without
vision, composed of the components' own compiled steps on their own vectors: the world's
(``world.world_advance``), the stack's (``onboard.tick.stack_step``, ``range_step``), the
link's and the monitor's below. ``sim.run_throw`` runs the same steps in Python whenever
something needs Python (vision, a flip, a ground command, the hand, a full log), and hands
over to ``fly_free`` whenever it can; a test checks that both fly a throw the same, bit for
bit (docs/ARCHITECTURE.md).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .onboard.estimation.height import H_Z
from .onboard.recovery.supervisor import SUP_STAGE
from .onboard.tick import S_N_EV, S_Q, S_Z_REF, range_step, stack_parts, stack_step
from .statevec import slot_view, slots
from .world.dynamics import height_above_ground
from .world.world import ADVANCE_REFILL, W, advance_parts, world_parts

# Without a full log, metrics and the hold monitor read the stack's telemetry at 100 Hz
# (every 5th IMU sample): enough for 0.1 m / 0.3 m bounds, and a fifth of the cost.
TELEMETRY_DECIMATION = 5


# sim.HoldMonitor's state: first entry into the final stage (s, NaN: none), the largest
# height error (m, stage-3 runs), when the hold bound was first broken (s, NaN: never), and
# the current stage-3 window: its start (s, NaN: not in stage 3) and whether it broke (0/1)
H_T_FINAL, H_MAX_ERR, H_LEFT_AT, H_T_WINDOW, H_BROKEN, H_SIZE = slots(
    "hold state", t_final=1, max_err=1, left_at=1, t_window=1, broken=1
)


@njit(cache=True)
def hold_height(h, t, stage, z_ref, z_true, settle_time, tolerance):
    """Stage-3 runs, judged over the whole run: every entry into stage 3 opens a window;
    from ``settle_time`` into it, |z_true − z_ref| above ``tolerance``, a non-finite
    reference, or leaving stage 3 breaks it (the first break is ``H_LEFT_AT``). Held at the
    end means: in stage 3 at the end, in a window that did not break (``held_at_end``)."""
    if stage != 3:
        if h[H_T_WINDOW] == h[H_T_WINDOW]:  # left stage 3
            if t >= h[H_T_WINDOW] + settle_time and h[H_LEFT_AT] != h[H_LEFT_AT]:
                h[H_LEFT_AT] = t
            h[H_T_WINDOW] = math.nan
        return
    if h[H_T_WINDOW] != h[H_T_WINDOW]:  # entered stage 3: a new window
        h[H_T_WINDOW], h[H_BROKEN] = t, 0.0
        if h[H_T_FINAL] != h[H_T_FINAL]:
            h[H_T_FINAL] = t
        return
    if t < h[H_T_WINDOW] + settle_time:
        return
    err = abs(z_true - z_ref) if math.isfinite(z_ref) else math.inf
    if err > h[H_MAX_ERR]:
        h[H_MAX_ERR] = err
    if err > tolerance:
        h[H_BROKEN] = 1.0
        if h[H_LEFT_AT] != h[H_LEFT_AT]:
            h[H_LEFT_AT] = t


def held_at_end(h, t_end: float, settle_time: float) -> bool:
    """Stage-3 runs: still in a stage-3 window at the end, unbroken and settled."""
    tw = h[H_T_WINDOW]
    return tw == tw and h[H_BROKEN] == 0.0 and t_end >= tw + settle_time


# ---- what the loop measures, in one float vector (the compiled flight loop fills it too)
(
    M_ACC_IMU,  # m/s², peak IMU acceleration in the hand
    M_ACC_TRUTH,  # m/s², peak true acceleration in the hand
    M_RATE_IMU,  # rad/s, peak IMU rate
    M_RATE_TRUTH,  # rad/s, peak true rate
    M_SPEED_TRUTH,  # m/s, peak true speed
    M_Z_RELEASE,  # m, true height at release
    M_Z_MIN,  # m, lowest true height after release
    M_ATT_SQ,  # sums for the tilt-error RMS (rad²; count)
    M_ATT_N,
    M_H_SQ,  # sums for the height-error RMS (m²; count)
    M_H_N,
    M_N_IMU,  # IMU samples so far
    M_T_TOUCH,  # s, first ground contact after release (NaN: none)
    M_SIZE,
) = slots(
    "measures",
    acc_imu=1,
    acc_truth=1,
    rate_imu=1,
    rate_truth=1,
    speed_truth=1,
    z_release=1,
    z_min=1,
    att_sq=1,
    att_n=1,
    h_sq=1,
    h_n=1,
    n_imu=1,
    t_touch=1,
)

# The monitor: the measures, the hold state, and what the stage-3 hold needs: settle time and
# height tolerance (s, m), and the release time (s).
MONITOR = slots("monitor", m=M_SIZE, hold=H_SIZE, settle=1, tolerance=1, t_release=1)


def new_monitor(settle: float, tolerance: float, t_release: float) -> np.ndarray:
    """A monitor vector (layout ``MONITOR``) before the run: nothing measured yet."""
    b = np.zeros(MONITOR.size)
    m = MONITOR.m
    b[m + M_Z_RELEASE] = b[m + M_T_TOUCH] = math.nan
    b[m + M_Z_MIN] = math.inf
    b[MONITOR.hold + H_T_FINAL] = b[MONITOR.hold + H_LEFT_AT] = b[MONITOR.hold + H_T_WINDOW] = math.nan
    b[MONITOR.settle], b[MONITOR.tolerance], b[MONITOR.t_release] = settle, tolerance, t_release
    return b


@njit(cache=True)
def monitor_measures(b):
    """The measures of a monitor vector (layout ``M_*``), a view."""
    return b[MONITOR.m : MONITOR.m + M_SIZE]


@njit(cache=True)
def monitor_hold(b):
    """The hold state of a monitor vector (layout ``H_*``), a view."""
    return b[MONITOR.hold : MONITOR.hold + H_SIZE]


@njit(cache=True)
def observe_truth(m, released, p, v, q, omega, a, h):
    """The truth at a sensor time: False if it is not finite; else the paper's peaks of the
    whole throw (the push in the hand and the flight) and the heights after release (h: m,
    above the ground below, ``dynamics.height_above_ground``)."""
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
            m[M_Z_RELEASE] = h
        if h < m[M_Z_MIN]:
            m[M_Z_MIN] = h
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

# The link vector: FIFO head and length, the latency (s), the motors' command now (N, 4),
# then the FIFO's rows [t, f1..f4] (as many as ``link_rows``).
LINK = slots("link", head=1, count=1, latency=1, cmd=4)


def link_rows(latency: float, dt: float) -> int:
    """FIFO rows that never fill: at most one command per physics step dt is on the link."""
    return max(8, int(math.ceil(latency / dt)) + 2)


def new_link(latency: float, dt: float, cmd0) -> np.ndarray:
    """A link vector with an empty FIFO; the motors start at ``cmd0`` (N, 4)."""
    b = np.zeros(LINK.size + 5 * link_rows(latency, dt))
    b[LINK.latency] = latency
    b[LINK.cmd : LINK.cmd + 4] = cmd0
    return b


@njit(cache=True)
def link_command(b):
    """The motors' command now (N, 4), a view of the link vector."""
    return b[LINK.cmd : LINK.cmd + 4]


@njit(cache=True)
def link_send(b, t, f):
    """A command sent at t: it takes effect one latency later (if the FIFO were full, its
    oldest command would be dropped; ``link_rows`` sizes it so that it never is)."""
    rows = (b.shape[0] - LINK.size) // 5  # the FIFO's rows [t, f1..f4] (flat: no view on the hot path)
    if b[LINK.count] == rows:
        b[LINK.head] = (b[LINK.head] + 1) % rows
        b[LINK.count] -= 1
    j = LINK.size + 5 * (int(b[LINK.head] + b[LINK.count]) % rows)
    b[j] = t + b[LINK.latency]
    for i in range(4):
        b[j + 1 + i] = f[i]
    b[LINK.count] += 1


@njit(cache=True)
def link_deliver(b, t):
    """The commands that take effect by t (within 10⁻¹² s) become the motors' command, in order."""
    rows = (b.shape[0] - LINK.size) // 5
    while b[LINK.count] > 0 and b[LINK.size + 5 * int(b[LINK.head])] <= t + 1e-12:
        h = int(b[LINK.head])
        j = LINK.size + 5 * h
        for i in range(4):
            b[LINK.cmd + i] = b[j + 1 + i]
        b[LINK.head] = (h + 1) % rows
        b[LINK.count] -= 1


# why fly_free returned
FLY_DONE, FLY_REFILL, FLY_EVENTS, FLY_NAN, FLY_IMPACTS = range(5)


@njit(cache=True)
def touch_time(mb, t, ground):
    """The first ground contact after release (``M_T_TOUCH``)."""
    m = MONITOR.m + M_T_TOUCH
    if t >= mb[MONITOR.t_release] and mb[m] != mb[m] and ground:
        mb[m] = t


@njit(cache=True)
def fly_free(wb, sb, lb, mb, t_stop):
    """The simulator's loop (``run_throw``) in free flight without vision, compiled, on the
    world's, the stack's, the link's and the monitor's vectors: the world's step
    (``advance_parts``), the stack's (``stack_step``, ``range_step``), the link's and the
    measures, until something needs Python: the end (t ≥ t_stop), a used-up block of random
    numbers, events to log, a non-finite truth, or touch-downs for the world's list."""
    w, sk = world_parts(wb), stack_parts(sb)
    m, hold = slot_view(mb, MONITOR.m, M_SIZE), slot_view(mb, MONITOR.hold, H_SIZE)
    cmd = slot_view(lb, LINK.cmd, 4)
    # the slots read on every sample, taken out of the bundles once
    c, b, due, imu_out, range_out = w.clock, w.truth, w.due, w.imu_out, w.range_out
    S, sup, hgt, stack_cmd = sk.S, sk.sup, sk.hgt, sk.cmd
    imu, rng_ = int(c[W.imu]), int(c[W.range])
    kv = w.kv.copy()  # the dynamics' coefficients apart from the state they step (advance_parts)
    while True:
        k = advance_parts(w, kv, cmd, t_stop)
        if k == ADVANCE_REFILL:
            return FLY_REFILL
        t = int(c[W.n]) * c[W.dt]
        touch_time(mb, t, c[W.ground] != 0.0)
        if k == 0:
            if c[W.n_impacts] > 0:
                return FLY_IMPACTS
            if not t < t_stop:
                return FLY_DONE
            continue
        released = t >= mb[MONITOR.t_release]
        # the truth [p v q ω | a (3) | q̇ (4) | α (3) | f (4)], as tuples (no views on the hot path)
        p, v, q = (b[0], b[1], b[2]), (b[3], b[4], b[5]), (b[6], b[7], b[8], b[9])
        omega, a_W = (b[10], b[11], b[12]), (b[13], b[14], b[15])
        h = height_above_ground(p[0], p[1], p[2], kv)  # what the judgement calls height
        if not observe_truth(m, released, p, v, q, omega, a_W, h):
            return FLY_NAN
        if due[imu] != 0.0:
            g = imu_out
            stack_step(sk, t, g[0], g[1], g[2], g[3], g[4], g[5])
            observe_imu(m, released, g[0], g[1], g[2], g[3], g[4], g[5])
            link_send(lb, t, stack_cmd)
            m[M_N_IMU] += 1.0
            if m[M_N_IMU] % TELEMETRY_DECIMATION == 0.0:
                stage = int(sup[SUP_STAGE])
                q_hat = (S[S_Q], S[S_Q + 1], S[S_Q + 2], S[S_Q + 3])
                observe_estimates(m, released, stage, q_hat, q, hgt[H_Z], h)
                hold_height(hold, t, stage, S[S_Z_REF], h, mb[MONITOR.settle], mb[MONITOR.tolerance])
        if due[rng_] != 0.0:
            range_step(sk, t, range_out[0])
        link_deliver(lb, t)
        if S[S_N_EV] > 0.0:
            return FLY_EVENTS
        if c[W.n_impacts] > 0:
            return FLY_IMPACTS
        if not t < t_stop:
            return FLY_DONE
