"""The on-board tick at IMU rate, compiled: estimators, supervisor and control law in one call.

``OnboardStack.update_imu`` (stack.py) runs, per IMU sample, in this order:

1. ``tick_estimate``: the attitude estimator (22)–(26) and, until it fires, the launch
   detector (29);
2. (Python, with vision or a commanded flip only: the vision estimate's IMU update, the
   flip's phase, the vision readings the supervisor needs);
3. ``tick_supervise``: the height filter's prediction (27) (or the vertical velocity
   dead-reckoned before it starts), the supervisor (Sec. III-B) and the stack's entry actions
   (start the height filter at 1→2, the reference height at 2→3, the position lock at 4→5,
   forget the locked position when falling back from 4–5);
4. (Python, with vision only: the references of (8) that vision gives);
5. ``control.law.control_law``: (8)–(21) and the allocation (6)–(7).

Without vision and without a flip in flight, ``stack_tick`` runs 1, 3 and 5 in one call
(steps 2 and 4 have nothing to do then); a test checks that it gives what the steps one by
one give. Everything the stack remembers between ticks is the state vector ``S`` (layout
``S_*``) and the estimators' own vectors. Events (launch, stage entries, entry actions) are
rows of the buffer ``ev`` (codes ``EV_*``), which the stack turns into its event log.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..vehicle import G
from .control._quat import heading
from .control.law import PHASE_NONE, control_law
from .estimation import attitude as att
from .estimation import height as hgt
from .recovery import launch as lch
from .recovery.supervisor import SUP_STAGE, TR_ROWS, supervisor_update

# ---- the stack's state vector
S_T = 0  # s, last accepted IMU sample (NaN before the first)
S_T_LAUNCH = 1  # s, launch detected at (NaN before)
S_HEIGHT_PENDING = 2  # stage 2 entered, the height filter waits for a usable range reading
S_VZ_DR = 3  # m/s, vertical velocity dead-reckoned from the IMU (height-filter start)
S_Z_REF = 4  # m, reference height (stage 3 on)
S_P_REF = 5  # 3: m, locked position (stage 5)
S_PSI_REF = 8  # rad, locked heading (stage 5); NaN = heading free
S_Q = 9  # 4: the attitude the controllers used on the last tick
S_Z, S_Z_DOT = 13, 14  # m, m/s: the height estimates (8) used on the last tick
S_LAW = 15  # 17: control_law's last result (f1..f4, c, rp_scale, yaw_scale, a_des, c_des, ω_des, τ)
S_N_EV = 32  # rows of ev in use
S_N_BAD_RANGE = 33  # range readings the height filter rejected
S_N_BAD_IMU = 34  # IMU samples dropped (non-finite or out of order)
S_SIZE = 35

# ---- its parameters (besides the law's gain vector)
KS_SETTLE, KS_VZ_STAND_IN, KS_MIN_REF_HEIGHT = 0, 1, 2
KS_SIZE = 3

# ---- the event buffer: rows [code, t, a, b, c, d, e, f]
EV_STAGE = 1  # columns 1..6: a row of the supervisor's transitions buffer (TR_*)
EV_LAUNCH = 2  # a: fired by (launch.FIRED_BY), b: (29)'s mean, c: the fast window's mean
EV_HEIGHT_KEPT = 3  # stage 2 entered with the height filter already running
EV_HEIGHT_WAITING = 4  # stage 2 entered: the filter starts on the next usable range reading
EV_REFERENCE_HEIGHT = 5  # a: z_ref (m)
EV_POSITION_LOCK = 6  # a, b, c: p_ref (m), d: psi_ref (rad)
EV_VISION_RESET = 7  # fell back from stages 4–5: forget the lock, re-initialise vision
EV_HEIGHT_INIT = 8  # the height filter started on a range reading: a z (m), b ż (m/s)
EV_IMU_DROPPED = 9  # an IMU sample was dropped (logged the first time and every 500th): a count
EV_NONFINITE = 10  # the law gave non-finite thrusts (a..d), the last command is kept
EV_ROWS = 32

# what stack_tick returns first
TICK_IDLE, TICK_THRUSTS, TICK_NONFINITE = 0, 1, 2


def new_stack_state() -> np.ndarray:
    s = np.full(S_SIZE, math.nan)
    s[S_HEIGHT_PENDING] = 0.0
    s[S_VZ_DR] = 0.0
    s[S_Q : S_Q + 4] = (1.0, 0.0, 0.0, 0.0)
    s[S_N_EV] = 0.0
    s[S_N_BAD_RANGE] = 0.0
    s[S_N_BAD_IMU] = 0.0
    return s


def new_event_buffer() -> np.ndarray:
    return np.zeros((EV_ROWS, 8))


@njit(cache=True)
def _event(S, ev, code, t, a, b, c, d):
    i = int(S[S_N_EV])
    if i >= ev.shape[0]:  # cannot happen (a tick logs at most ~20 events); drop, never crash
        return
    ev[i, 0], ev[i, 1], ev[i, 2], ev[i, 3], ev[i, 4], ev[i, 5] = code, t, a, b, c, d
    S[S_N_EV] = i + 1


@njit(cache=True)
def tick_estimate(S, a_st, a_pp, l_st, l_buf, l_pp, ev, t, gx, gy, gz, ax, ay, az):
    """Step 1: (22)–(26), then (29) until launch. Returns (launched on this tick, Δt since the last tick)."""
    t_prev = S[S_T]
    dt = t - t_prev if t_prev == t_prev else 0.0
    S[S_T] = t
    att.attitude_update(a_st, a_pp, t, gx, gy, gz, ax, ay, az)
    if l_st[lch.L_LAUNCHED] == 0.0 and lch.launch_update(l_st, l_buf, l_pp, t, gx, gy, gz, ax, ay, az):
        a_st[att.A_IN_FLIGHT] = 1.0
        S[S_T_LAUNCH] = t
        _event(
            S, ev, EV_LAUNCH, t, l_st[lch.L_FIRED_BY], l_st[lch.L_LAST_MEAN], l_st[lch.L_LAST_FAST_MEAN], 0.0
        )
        return True, dt
    return False, dt


@njit(cache=True)
def tick_supervise(
    S,
    ks,
    h_st,
    h_pp,
    s_st,
    s_pp,
    tr,
    ev,
    a_st,
    l_st,
    t,
    dt,
    q,
    omega,
    ax,
    ay,
    az,
    manoeuvre,
    vision_ready,
    vision_diverged,
    v_xy,
    p_vision,
    p_vision_ok,
):
    """Step 3: (27) (or dead reckoning), the supervisor and the entry actions.

    ``q``: the attitude in use (the IMU estimator's, or vision's in stages 4–5); ``omega``:
    the bias-corrected body rates; ``manoeuvre``: a commanded flip is flying;
    ``vision_*``, ``v_xy``: the vision readings of ``Observation``; ``p_vision``: the fused
    position the 4→5 lock takes (if ``p_vision_ok``). Returns (stage, cos tilt, tilt) of ``q``."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    launched = l_st[lch.L_LAUNCHED] != 0.0
    a_z = 2.0 * (x * z - w * y) * ax + 2.0 * (y * z + w * x) * ay + (1.0 - 2.0 * (x * x + y * y)) * az - G
    if h_st[hgt.H_INIT] != 0.0:
        hgt.height_predict(h_st, h_pp, a_z, dt)  # (27) with z̃_imu = (q ⊙ ã)_z − g
        S[S_VZ_DR] = h_st[hgt.H_Z_DOT]
    elif not launched and a_st[att.A_LAST_CORRECTED] != 0.0:
        S[S_VZ_DR] = 0.0  # still in the hand (the estimator's rest gate passed)
    else:
        S[S_VZ_DR] += a_z * dt  # dead reckoning through the push and stage 1

    # ---- supervisor (Sec. III-B)
    c = 1.0 - 2.0 * (x * x + y * y)  # cos tilt
    tilt = math.acos(1.0 if c > 1.0 else (-1.0 if c < -1.0 else c))
    omega_xy = math.sqrt(omega[0] * omega[0] + omega[1] * omega[1])
    h_init = h_st[hgt.H_INIT] != 0.0
    height_ok = h_init and t - h_st[hgt.H_T_INIT] >= ks[KS_SETTLE]
    n = supervisor_update(
        s_st,
        s_pp,
        tr,
        t,
        launched,
        a_st[att.A_INIT] != 0.0,
        tilt,
        omega_xy,
        height_ok,
        h_st[hgt.H_Z_DOT],
        vision_ready,
        vision_diverged,
        v_xy,
        manoeuvre,
    )
    for i in range(n):  # entry actions, in order, each after its stage event
        _event(S, ev, EV_STAGE, tr[i, 0], tr[i, 1], tr[i, 2], tr[i, 3], tr[i, 4])
        ev[int(S[S_N_EV]) - 1, 6] = tr[i, 5]
        t_i, new, old = tr[i, 0], tr[i, 1], tr[i, 2]
        if old >= 4 and new < 4:  # re-initialise vision while holding height
            S[S_P_REF], S[S_P_REF + 1], S[S_P_REF + 2], S[S_PSI_REF] = math.nan, math.nan, math.nan, math.nan
            _event(S, ev, EV_VISION_RESET, t_i, 0.0, 0.0, 0.0, 0.0)
        if new == 2:
            # Start the height filter on the next usable range reading. A filter that is
            # already running (a fall-back from stages 3–5: range and IMU do not depend on
            # vision) is kept: restarting it left 2 → 3 in the same tick on a reset filter,
            # with a NaN reference height (outdoor throw 0, 4 → 1 → 2 → 3).
            if h_st[hgt.H_INIT] != 0.0 and S[S_HEIGHT_PENDING] == 0.0:
                _event(S, ev, EV_HEIGHT_KEPT, t_i, 0.0, 0.0, 0.0, 0.0)
            else:
                hgt.height_reset(h_st)
                S[S_HEIGHT_PENDING] = 1.0
                _event(S, ev, EV_HEIGHT_WAITING, t_i, 0.0, 0.0, 0.0, 0.0)
        elif new == 3:  # the current height estimate becomes the reference, never NaN
            zh, floor = h_st[hgt.H_Z], ks[KS_MIN_REF_HEIGHT]
            S[S_Z_REF] = (floor if floor > zh else zh) if zh == zh else floor
            S[S_PSI_REF] = math.nan
            _event(S, ev, EV_REFERENCE_HEIGHT, t_i, S[S_Z_REF], 0.0, 0.0, 0.0)
        elif new == 5:  # lock the fused position and the heading of the attitude in use
            if p_vision_ok:
                px, py, pz = p_vision[0], p_vision[1], p_vision[2]
            else:  # cannot happen with a ready estimate; keep height control then
                px, py, pz = math.nan, math.nan, S[S_Z]
            psi = heading((S[S_Q], S[S_Q + 1], S[S_Q + 2], S[S_Q + 3]))
            S[S_P_REF], S[S_P_REF + 1], S[S_P_REF + 2], S[S_PSI_REF] = px, py, pz, psi
            _event(S, ev, EV_POSITION_LOCK, t_i, px, py, pz, psi)
    return int(s_st[SUP_STAGE]), c, tilt


@njit(cache=True)
def imu_sample_ok(S, t, gx, gy, gz, ax, ay, az):
    """Finite and later than the last accepted sample."""
    chk = gx + gy + gz + ax + ay + az + t
    t_last = S[S_T]
    return chk - chk == 0.0 and not (t_last == t_last and not t > t_last)


@njit(cache=True)
def drop_imu_sample(S, ev, t):
    """Count a dropped IMU sample; log the first one and every 500th (the last command stays)."""
    S[S_N_BAD_IMU] += 1.0
    n = S[S_N_BAD_IMU]
    if n == 1.0 or n % 500.0 == 0.0:
        _event(S, ev, EV_IMU_DROPPED, t if t == t else S[S_T], n, 0.0, 0.0, 0.0)


@njit(cache=True)
def nonfinite_event(S, ev, t):
    """Log the non-finite thrusts the law left in S (the caller keeps the last command)."""
    _event(S, ev, EV_NONFINITE, t, S[S_LAW], S[S_LAW + 1], S[S_LAW + 2], S[S_LAW + 3])


# what range_tick returns
RANGE_IGNORED, RANGE_STARTED, RANGE_UNUSABLE, RANGE_ACCEPTED, RANGE_REJECTED = range(5)


@njit(cache=True)
def range_tick(S, ks, h_st, h_pp, s_st, ev, t, distance):
    """A range reading along body −z (m, NaN = none) at time t: the height filter's update
    (28), or its start on the first usable reading after stage 2 was entered, with the
    vertical velocity dead-reckoned since the hand (``stack.height_init_velocity`` "imu")."""
    if s_st[SUP_STAGE] < 2:
        return RANGE_IGNORED  # the height filter starts at the 1→2 transition (Sec. III-B 1)
    qx, qy = S[S_Q + 1], S[S_Q + 2]  # the attitude in use (IMU in stages 1–3, vision in 4–5)
    if S[S_HEIGHT_PENDING] != 0.0:
        z = hgt.height_measurement(h_st, h_pp, distance, qx, qy)
        if z != z:
            return RANGE_UNUSABLE
        z_dot = S[S_VZ_DR] if ks[KS_VZ_STAND_IN] != 0.0 else 0.0
        hgt.height_initialize(h_st, z, t, z_dot if math.isfinite(z_dot) else 0.0)
        S[S_HEIGHT_PENDING] = 0.0
        _event(S, ev, EV_HEIGHT_INIT, t, h_st[hgt.H_Z], h_st[hgt.H_Z_DOT], 0.0, 0.0)
        return RANGE_STARTED
    if hgt.height_update(h_st, h_pp, distance, qx, qy):
        return RANGE_ACCEPTED
    S[S_N_BAD_RANGE] += 1.0
    return RANGE_REJECTED


@njit(cache=True)
def height_references(S, ks, h_st, stage):
    """The arguments of (8) from the height filter (stages 2–3, and height in 4–5).

    Returns (use (8), r_ref, r_hat, v_ref, v_hat, a_ref): without (8) (stage 1, or stage 2
    before the first usable range reading without a stand-in velocity) e_z,des = e_z^W."""
    nan = math.nan
    h_init = h_st[hgt.H_INIT] != 0.0
    use_pd = stage != 1 and (h_init or (stage == 2 and ks[KS_VZ_STAND_IN] != 0.0))
    if not use_pd:
        return False, (nan, nan, nan), (nan, nan, nan), (nan, nan, nan), (nan, nan, nan), (nan, nan, nan)
    # before the height filter's first reading (stage 2 only): the dead-reckoned velocity
    z_dot = h_st[hgt.H_Z_DOT] if h_init else S[S_VZ_DR]
    return (
        True,
        (nan, nan, S[S_Z_REF]),
        (nan, nan, h_st[hgt.H_Z]),
        (0.0, 0.0, 0.0),
        (nan, nan, z_dot),
        (0.0, 0.0, 0.0),
    )


@njit(cache=True)
def store_law(S, out):
    for i in range(17):
        S[S_LAW + i] = out[i]
    f = out[0] + out[1] + out[2] + out[3]
    return TICK_THRUSTS if f - f == 0.0 else TICK_NONFINITE


@njit(cache=True)
def stack_tick(
    S, ks, k, a_st, a_pp, l_st, l_buf, l_pp, h_st, h_pp, s_st, s_pp, tr, ev, t, gx, gy, gz, ax, ay, az
):
    """Steps 1, 3 and 5 of the module doc in one call (no vision, no flip in flight).

    Returns (TICK_IDLE: rotors at idle before launch | TICK_THRUSTS: thrusts in S[S_LAW:S_LAW+4] |
    TICK_NONFINITE: the law gave a non-finite thrust, keep the last command; rows of ev in use)."""
    nan = math.nan
    _, dt = tick_estimate(S, a_st, a_pp, l_st, l_buf, l_pp, ev, t, gx, gy, gz, ax, ay, az)
    q = (a_st[att.A_Q], a_st[att.A_Q + 1], a_st[att.A_Q + 2], a_st[att.A_Q + 3])
    b = att.A_B
    omega = (a_st[att.A_W] - a_st[b], a_st[att.A_W + 1] - a_st[b + 1], a_st[att.A_W + 2] - a_st[b + 2])
    stage, c, tilt = tick_supervise(
        S,
        ks,
        h_st,
        h_pp,
        s_st,
        s_pp,
        tr,
        ev,
        a_st,
        l_st,
        t,
        dt,
        q,
        omega,
        ax,
        ay,
        az,
        False,
        False,
        False,
        nan,
        (nan, nan, nan),
        False,
    )
    S[S_Q], S[S_Q + 1], S[S_Q + 2], S[S_Q + 3] = q
    if stage == 0:
        return TICK_IDLE, int(S[S_N_EV])
    use_pd, r_ref, r_hat, v_ref, v_hat, a_ref = height_references(S, ks, h_st, stage)
    if use_pd:
        S[S_Z], S[S_Z_DOT] = r_hat[2], v_hat[2]
    out = control_law(
        k,
        stage,
        PHASE_NONE,
        q,
        omega,
        c,
        tilt,
        S[S_VZ_DR],
        use_pd,
        r_ref,
        r_hat,
        v_ref,
        v_hat,
        a_ref,
        S[S_PSI_REF],
        (nan, nan, nan),
    )
    return store_law(S, out), int(S[S_N_EV])


assert TR_ROWS <= EV_ROWS  # a tick's stage entries fit in the event buffer
