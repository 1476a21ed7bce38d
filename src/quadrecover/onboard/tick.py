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
from collections import namedtuple

import numpy as np
from numba import njit

from ..statevec import slot_view, slots
from ..vehicle import G
from .control._quat import heading
from .control.law import K_C_MAX, K_SIZE, LAW, PHASE_NONE, PHASE_ROTATE, Attitude, Refs, control_law
from .estimation import attitude as att
from .estimation import height as hgt
from .estimation import rotor_health as rh
from .estimation import thrust_gain as tg
from .recovery import launch as lch
from .recovery.supervisor import SP_SIZE, SUP_SIZE, SUP_STAGE, TR_ROWS, TR_SIZE, supervisor_update

# ---- the stack's state vector (its slots are added here only; docs/ARCHITECTURE.md)
(
    S_T,  # s, last accepted IMU sample (NaN before the first)
    S_T_LAUNCH,  # s, launch detected at (NaN before)
    S_HEIGHT_PENDING,  # stage 2 entered, the height filter waits for a usable range reading
    S_VZ_DR,  # m/s, vertical velocity dead-reckoned from the IMU (height-filter start)
    S_Z_REF,  # m, reference height (stage 3 on)
    S_P_REF,  # 3: m, locked position (stage 5)
    S_PSI_REF,  # rad, locked heading (stage 5); NaN = heading free
    S_Q,  # 4: the attitude the controllers used on the last tick
    S_Z,  # m: the height estimate (8) used on the last tick
    S_Z_DOT,  # m/s: the vertical velocity estimate (8) used on the last tick
    S_LAW,  # control_law's last result (layout control.law.LAW)
    S_N_EV,  # rows of ev in use
    S_N_BAD_RANGE,  # range readings the height filter rejected
    S_N_BAD_IMU,  # IMU samples dropped (non-finite, beyond full scale, or off the timeline)
    S_I_XY,  # 2: m/s², the horizontal integral of stages 4–5 (_integrate)
    S_I_Z,  # m/s², the vertical integral of stages 3–5 (_integrate)
    S_W_PREV,  # 3: rad/s, the body rates of the last tick (_omega_dot)
    S_W_DOT,  # 3: rad/s², their low-passed rate of change (_omega_dot)
    S_T_CTRL,  # s, the last tick the law ran (NaN before)
    S_T_OFFSET,  # s, added to every IMU stamp since the last confirmed clock jump (_gate)
    S_T_HELD,  # s, raw stamp of the sample held off the timeline (NaN = none)
    S_DT_LAST,  # s, the last accepted step
    S_N_GATE,  # 5: counts per gate kind (IMU_*)
    S_T_LOGGED,  # 5: s, when each kind was last logged (NaN = never)
    S_SIZE,
) = slots(
    "stack state",
    t=1,
    t_launch=1,
    height_pending=1,
    vz_dr=1,
    z_ref=1,
    p_ref=3,
    psi_ref=1,
    q=4,
    z=1,
    z_dot=1,
    law=LAW.size,
    n_ev=1,
    n_bad_range=1,
    n_bad_imu=1,
    i_xy=2,
    i_z=1,
    w_prev=3,
    w_dot=3,
    t_ctrl=1,
    t_offset=1,
    t_held=1,
    dt_last=1,
    n_gate=5,
    t_logged=5,
)
# kinds of the IMU gate (_gate): dropped (the first three) or accepted and logged (the last two)
IMU_NONFINITE, IMU_FULL_SCALE, IMU_GLITCH, IMU_CLOCK_JUMP, IMU_GAP = range(5)
IMU_GATE_KINDS = ("non-finite", "beyond full scale", "time-stamp glitch", "clock jump", "gap")

# ---- its parameters (besides the law's gain vector)
(
    KS_SETTLE,
    KS_VZ_STAND_IN,
    KS_MIN_REF_HEIGHT,
    KS_IDLE,
    KS_I_XY,
    KS_I_MAX,
    KS_I_Z,  # 1/s, gain of the vertical integral (0: none)
    KS_I_Z_MAX,  # m/s², its clip
    KS_W_DOT_TAU,  # s, time constant of the angular acceleration's low-pass (control.rates.d_filter)
    KS_GYRO_MAX,  # rad/s, a gyro axis beyond this is rejected (full scale × margin)
    KS_ACC_MAX,  # m/s², the same for the accelerometer
    KS_JUMP,  # s, a step longer than this (or not forward) is held until the next sample
    KS_GAP,  # s, an accepted step longer than this is logged as a gap
    KS_LOG_PERIOD,  # s, each gate kind is logged at most once per this (counted always)
    KS_SIZE,
) = slots(
    "stack parameters",
    settle=1,
    vz_stand_in=1,
    min_ref_height=1,
    idle=1,
    i_xy=1,
    i_max=1,
    i_z=1,
    i_z_max=1,
    w_dot_tau=1,
    gyro_max=1,
    acc_max=1,
    jump=1,
    gap=1,
    log_period=1,
)

# ---- the event buffer: rows [code, t, a, b, c, d, e, f]
EV_STAGE = 1  # columns 1..6: a row of the supervisor's transitions buffer (TR_*)
EV_LAUNCH = 2  # a: fired by (launch.FIRED_BY), b: (29)'s mean, c: the fast window's mean
EV_HEIGHT_KEPT = 3  # stage 2 entered with the height filter already running
EV_HEIGHT_WAITING = 4  # stage 2 entered: the filter starts on the next usable range reading
EV_REFERENCE_HEIGHT = 5  # a: z_ref (m)
EV_POSITION_LOCK = 6  # a, b, c: p_ref (m), d: psi_ref (rad)
EV_VISION_RESET = 7  # fell back from stages 4–5: forget the lock, re-initialise vision
EV_HEIGHT_INIT = 8  # the height filter started on a range reading: a z (m), b ż (m/s)
EV_IMU_GATE = 9  # the IMU gate (_gate): a kind (IMU_*), b its count so far, c the value (s or rad/s, m/s²)
EV_NONFINITE = 10  # the law gave non-finite thrusts (a..d), the last command is kept
EV_ROTOR_FAILED = 11  # a rotor stopped (rotor_health): a the rotor (0-3), b its lost thrust (N)
EV_ROWS = 32

# what stack_tick returns
TICK_IDLE, TICK_THRUSTS, TICK_NONFINITE = 0, 1, 2

# The stack's compiled state, one float vector (``OnboardStack.kernel``, layout ``STACK``):
# its state vector S (S_*), its parameters ks (KS_*) and the law's gains k (control.law.K_*),
# each estimator's state and parameter vectors (attitude, launch with its ring buffers,
# height, supervisor with its transitions buffer), the event buffer ev (EV_*) and the rotor
# command now (N, 4). The kernels below take the vector; ``stack_parts`` gives its slots.
STACK = slots(
    "stack kernel",
    S=S_SIZE,
    ks=KS_SIZE,
    k=K_SIZE,
    att=att.A_SIZE,
    att_p=att.P_SIZE,
    lau=lch.L_SIZE,
    lau_buf=(lch.BUF_ROWS, lch.BUFFER),
    lau_p=lch.P_SIZE,
    hgt=hgt.H_SIZE,
    hgt_p=hgt.P_SIZE,
    sup=SUP_SIZE,
    sup_p=SP_SIZE,
    thr=tg.T_SIZE,
    thr_p=tg.TP_SIZE,
    rot=rh.R_SIZE,
    rot_p=rh.RP_SIZE,
    tr=(TR_ROWS, TR_SIZE),
    ev=(EV_ROWS, 8),
    cmd=4,
)
StackKernel = namedtuple("StackKernel", [f for f in STACK._fields if f != "size"])


@njit(cache=True, inline="always")
def stack_parts(b):
    """The slots of a stack vector as arrays (layout ``STACK``), for compiled code only
    (``statevec.slot_view``)."""
    L = STACK
    return StackKernel(
        slot_view(b, L.S, S_SIZE),
        slot_view(b, L.ks, KS_SIZE),
        slot_view(b, L.k, K_SIZE),
        slot_view(b, L.att, att.A_SIZE),
        slot_view(b, L.att_p, att.P_SIZE),
        slot_view(b, L.lau, lch.L_SIZE),
        slot_view(b, L.lau_buf, (lch.BUF_ROWS, lch.BUFFER)),
        slot_view(b, L.lau_p, lch.P_SIZE),
        slot_view(b, L.hgt, hgt.H_SIZE),
        slot_view(b, L.hgt_p, hgt.P_SIZE),
        slot_view(b, L.sup, SUP_SIZE),
        slot_view(b, L.sup_p, SP_SIZE),
        slot_view(b, L.thr, tg.T_SIZE),
        slot_view(b, L.thr_p, tg.TP_SIZE),
        slot_view(b, L.rot, rh.R_SIZE),
        slot_view(b, L.rot_p, rh.RP_SIZE),
        slot_view(b, L.tr, (TR_ROWS, TR_SIZE)),
        slot_view(b, L.ev, (EV_ROWS, 8)),
        slot_view(b, L.cmd, 4),
    )


# What the supervisor needs from outside the estimators on a tick: a commanded flip is flying,
# and the vision readings of ``recovery.supervisor.Observation`` (p: the fused position a 4→5
# lock takes, if p_ok).
Readings = namedtuple("Readings", "manoeuvre vision_ready vision_diverged v_xy p p_ok")


def new_stack_state() -> np.ndarray:
    s = np.full(S_SIZE, math.nan)
    s[S_HEIGHT_PENDING] = 0.0
    s[S_VZ_DR] = 0.0
    s[S_Q : S_Q + 4] = (1.0, 0.0, 0.0, 0.0)
    s[S_N_EV] = 0.0
    s[S_N_BAD_RANGE] = 0.0
    s[S_N_BAD_IMU] = 0.0
    s[S_I_XY], s[S_I_XY + 1] = 0.0, 0.0
    s[S_I_Z] = 0.0
    s[S_W_DOT : S_W_DOT + 3] = 0.0
    s[S_T_OFFSET] = 0.0
    s[S_DT_LAST] = 0.0
    s[S_N_GATE : S_N_GATE + 5] = 0.0
    return s


def new_event_buffer() -> np.ndarray:
    return np.zeros((EV_ROWS, 8))


@njit(cache=True, inline="always")
def _event(S, ev, code, t, a, b, c, d):
    i = int(S[S_N_EV])
    if i >= ev.shape[0]:  # cannot happen (a tick logs at most ~20 events); drop, never crash
        return
    ev[i, 0], ev[i, 1], ev[i, 2], ev[i, 3], ev[i, 4], ev[i, 5] = code, t, a, b, c, d
    S[S_N_EV] = i + 1


@njit(cache=True, inline="always")
def _estimate(sk, t, gx, gy, gz, ax, ay, az):
    """Step 1: (22)–(26), then (29) until launch. Returns (launched on this tick, Δt since the
    last tick, the IMU estimator's q̂_WB and ω̂_B: its bias-corrected body rates)."""
    S, a_st, l_st = sk.S, sk.att, sk.lau
    t_prev = S[S_T]
    dt = t - t_prev if t_prev == t_prev else 0.0
    S[S_T] = t
    att.attitude_update(a_st, sk.att_p, t, gx, gy, gz, ax, ay, az)
    # the thrust per command, on the stage and the command of the last tick
    tg.thrust_gain_update(sk.thr, sk.thr_p, dt, sk.sup[SUP_STAGE], az, S[S_LAW + LAW.c_applied])
    if l_st[lch.L_LAUNCHED] == 0.0 and lch.launch_update(
        l_st, sk.lau_buf, sk.lau_p, t, gx, gy, gz, ax, ay, az
    ):
        a_st[att.A_IN_FLIGHT] = 1.0
        S[S_T_LAUNCH] = t
        fired, mean, fast = l_st[lch.L_FIRED_BY], l_st[lch.L_LAST_MEAN], l_st[lch.L_LAST_FAST_MEAN]
        _event(S, sk.ev, EV_LAUNCH, t, fired, mean, fast, 0.0)
        launched = True
    else:
        launched = False
    a, q, w, b = a_st, att.A_Q, att.A_W, att.A_B
    q_hat = (a[q], a[q + 1], a[q + 2], a[q + 3])
    omega = (a[w] - a[b], a[w + 1] - a[b + 1], a[w + 2] - a[b + 2])
    # a stopped rotor, from the rates and the command in effect since the last tick
    r_st = sk.rot
    if rh.rotor_health_update(r_st, sk.rot_p, t, dt, sk.sup[SUP_STAGE], *omega, sk.thr[tg.T_ETA], sk.cmd):
        _event(S, sk.ev, EV_ROTOR_FAILED, t, r_st[rh.R_FAILED], r_st[rh.R_LOST], 0.0, 0.0)
    return launched, dt, q_hat, omega


@njit(cache=True, inline="always")
def _supervise(sk, t, dt, q, omega, acc, rd):
    """Step 3: (27) (or dead reckoning), the supervisor and the entry actions.

    ``q``: the attitude in use (the IMU estimator's, or vision's in stages 4–5); ``omega``:
    the bias-corrected body rates; ``acc``: the accelerometer sample; ``rd``: ``Readings``.
    Returns (stage, cos tilt, tilt) of ``q``."""
    S, ks, h_st, s_st, tr, ev = sk.S, sk.ks, sk.hgt, sk.sup, sk.tr, sk.ev
    launched = sk.lau[lch.L_LAUNCHED] != 0.0
    a_z = hgt.vertical_acceleration(q, acc[0], acc[1], acc[2], G)  # z̃_imu of (27)
    if h_st[hgt.H_INIT] != 0.0:
        hgt.height_predict(h_st, sk.hgt_p, a_z, dt)  # (27)
        S[S_VZ_DR] = h_st[hgt.H_Z_DOT]
    elif not launched and sk.att[att.A_LAST_CORRECTED] != 0.0:
        S[S_VZ_DR] = 0.0  # still in the hand (the estimator's rest gate passed)
    else:
        S[S_VZ_DR] += a_z * dt  # dead reckoning through the push and stage 1

    # ---- supervisor (Sec. III-B)
    x, y = q[1], q[2]
    c = 1.0 - 2.0 * (x * x + y * y)  # cos tilt
    tilt = math.acos(1.0 if c > 1.0 else (-1.0 if c < -1.0 else c))
    omega_xy = math.sqrt(omega[0] * omega[0] + omega[1] * omega[1])
    h_init = h_st[hgt.H_INIT] != 0.0
    height_ok = h_init and t - h_st[hgt.H_T_INIT] >= ks[KS_SETTLE]
    n = supervisor_update(
        s_st,
        sk.sup_p,
        tr,
        t,
        launched,
        sk.att[att.A_INIT] != 0.0,
        tilt,
        omega_xy,
        height_ok,
        h_st[hgt.H_Z_DOT],
        rd.vision_ready,
        rd.vision_diverged,
        rd.v_xy,
        rd.manoeuvre,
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
            if rd.p_ok:
                px, py, pz = rd.p[0], rd.p[1], rd.p[2]
            else:  # cannot happen with a ready estimate; keep height control then
                px, py, pz = math.nan, math.nan, S[S_Z]
            psi = heading((S[S_Q], S[S_Q + 1], S[S_Q + 2], S[S_Q + 3]))
            S[S_P_REF], S[S_P_REF + 1], S[S_P_REF + 2], S[S_PSI_REF] = px, py, pz, psi
            _event(S, ev, EV_POSITION_LOCK, t_i, px, py, pz, psi)
    return int(s_st[SUP_STAGE]), c, tilt


# what _gate returns with the stamp to use
GATE_TICK, GATE_DROPPED, GATE_HELD = range(3)


@njit(cache=True, inline="always")
def _gate_log(sk, kind, t, value):
    """Count a gate event of ``kind``; log it the first time and then at most once per
    ``KS_LOG_PERIOD`` (the text is rate-limited, the counts are complete)."""
    S = sk.S
    S[S_N_GATE + kind] += 1.0
    if kind <= IMU_GLITCH:
        S[S_N_BAD_IMU] += 1.0
    t_log = S[S_T_LOGGED + kind]
    if not t_log == t_log or not t - t_log < sk.ks[KS_LOG_PERIOD]:
        S[S_T_LOGGED + kind] = t
        _event(S, sk.ev, EV_IMU_GATE, t, float(kind), S[S_N_GATE + kind], value, 0.0)


@njit(cache=True, inline="always")
def _gate(sk, t, gx, gy, gz, ax, ay, az):
    """The IMU sample gate: (GATE_*, the stamp on the stack's timeline).

    Dropped: a non-finite value or stamp; an axis beyond the sensor's full scale × margin.
    A stamp off the timeline (not after the last accepted one, or more than ``KS_JUMP``
    after it) is held until the next sample: if that one continues the old timeline the held
    one was a glitch and is dropped alone; if it continues from the held one the clock
    jumped, and from then on every stamp is shifted (``S_T_OFFSET``) so that the held
    sample would have come one step after the last accepted one: the estimators never
    integrate across the jump. Accepted steps longer than ``KS_GAP`` are logged as gaps."""
    S, ks = sk.S, sk.ks
    t_last = S[S_T]
    chk = gx + gy + gz + ax + ay + az + t
    if not chk - chk == 0.0:  # logged at the last good stamp: t itself may be unusable
        _gate_log(sk, IMU_NONFINITE, t_last if t_last == t_last else 0.0, t)
        return GATE_DROPPED, t
    gm, am = ks[KS_GYRO_MAX], ks[KS_ACC_MAX]
    worst_g = max(abs(gx), abs(gy), abs(gz))
    worst_a = max(abs(ax), abs(ay), abs(az))
    if worst_g > gm or worst_a > am:
        _gate_log(
            sk, IMU_FULL_SCALE, t_last if t_last == t_last else 0.0, worst_g if worst_g > gm else worst_a
        )
        return GATE_DROPPED, t
    tm = t + S[S_T_OFFSET]
    if not t_last == t_last:  # the first sample
        return GATE_TICK, tm
    jump = ks[KS_JUMP]
    on_line = tm > t_last and tm - t_last <= jump
    held = S[S_T_HELD]
    if held == held:
        if on_line:  # the old timeline goes on: the held sample was a glitch
            S[S_T_HELD] = math.nan
            _gate_log(sk, IMU_GLITCH, t_last, held + S[S_T_OFFSET] - t_last)
        elif t > held and t - held <= jump:  # it goes on from the held one: the clock jumped
            size = held + S[S_T_OFFSET] - t_last
            S[S_T_OFFSET] = t_last + S[S_DT_LAST] - held
            S[S_T_HELD] = math.nan
            tm = t + S[S_T_OFFSET]
            _gate_log(sk, IMU_CLOCK_JUMP, t_last, size)
            on_line = True
        else:  # neither: the held one was a glitch, and this one is held in its place
            _gate_log(sk, IMU_GLITCH, t_last, held + S[S_T_OFFSET] - t_last)
            S[S_T_HELD] = t
            return GATE_HELD, tm
    if not on_line:
        S[S_T_HELD] = t
        return GATE_HELD, tm
    dt = tm - t_last
    if dt > ks[KS_GAP]:
        _gate_log(sk, IMU_GAP, tm, dt)
    S[S_DT_LAST] = dt
    return GATE_TICK, tm


# what range_tick returns
RANGE_IGNORED, RANGE_STARTED, RANGE_UNUSABLE, RANGE_ACCEPTED, RANGE_REJECTED = range(5)


@njit(cache=True, inline="always")
def range_step(sk, t, distance):
    """A range reading along body −z (m, NaN = none) at time t: the height filter's update
    (28), or its start on the first usable reading after stage 2 was entered, with the
    vertical velocity dead-reckoned since the hand (``stack.height_init_velocity`` "imu")."""
    S, h_st, h_pp = sk.S, sk.hgt, sk.hgt_p
    if sk.sup[SUP_STAGE] < 2:
        return RANGE_IGNORED  # the height filter starts at the 1→2 transition (Sec. III-B 1)
    qx, qy = S[S_Q + 1], S[S_Q + 2]  # the attitude in use (IMU in stages 1–3, vision in 4–5)
    if S[S_HEIGHT_PENDING] != 0.0:
        z = hgt.height_measurement(h_st, h_pp, distance, qx, qy)
        if z != z:
            return RANGE_UNUSABLE
        z_dot = S[S_VZ_DR] if sk.ks[KS_VZ_STAND_IN] != 0.0 else 0.0
        hgt.height_initialize(h_st, z, t, z_dot if math.isfinite(z_dot) else 0.0)
        S[S_HEIGHT_PENDING] = 0.0
        _event(S, sk.ev, EV_HEIGHT_INIT, t, h_st[hgt.H_Z], h_st[hgt.H_Z_DOT], 0.0, 0.0)
        return RANGE_STARTED
    if hgt.height_update(h_st, h_pp, distance, qx, qy):
        return RANGE_ACCEPTED
    S[S_N_BAD_RANGE] += 1.0
    return RANGE_REJECTED


@njit(cache=True, inline="always")
def _refs(sk, stage):
    """The arguments of (8) from the height filter (stages 2–3, and height in 4–5), as
    ``Refs``: without (8) (stage 1, or stage 2 before the first usable range reading without
    a stand-in velocity) ``use_pd`` is False and e_z,des = e_z^W."""
    S, h_st = sk.S, sk.hgt
    nan = math.nan
    h_init = h_st[hgt.H_INIT] != 0.0
    use_pd = stage != 1 and (h_init or (stage == 2 and sk.ks[KS_VZ_STAND_IN] != 0.0))
    if not use_pd:
        none = (nan, nan, nan)
        return Refs(False, none, none, none, none, none)
    # before the height filter's first reading (stage 2 only): the dead-reckoned velocity
    z_dot = h_st[hgt.H_Z_DOT] if h_init else S[S_VZ_DR]
    zero = (0.0, 0.0, 0.0)
    return Refs(True, (nan, nan, S[S_Z_REF]), (nan, nan, h_st[hgt.H_Z]), zero, (nan, nan, z_dot), zero)


@njit(cache=True)
def store_law(S, out):
    """Keep the law's result in S (layout ``control.law.LAW``); TICK_THRUSTS if its thrusts are finite."""
    o = S_LAW
    for i in range(4):
        S[o + LAW.f + i] = out.f[i]
    S[o + LAW.c_applied], S[o + LAW.rp_scale], S[o + LAW.yaw_scale] = (
        out.c_applied,
        out.rp_scale,
        out.yaw_scale,
    )
    for i in range(3):
        S[o + LAW.a_des + i] = out.a_des[i]
        S[o + LAW.omega_des + i] = out.omega_des[i]
        S[o + LAW.tau + i] = out.tau[i]
    S[o + LAW.c_des] = out.c_des
    f = out.f[0] + out.f[1] + out.f[2] + out.f[3]
    return TICK_THRUSTS if f - f == 0.0 else TICK_NONFINITE


@njit(cache=True, inline="always")
def _command(sk, t, code):
    """The rotor command after a tick: the law's thrusts, idle before launch, or (non-finite
    thrusts) the last command kept and the event logged."""
    S = sk.S
    if code == TICK_THRUSTS:
        for i in range(4):
            sk.cmd[i] = S[S_LAW + LAW.f + i]
    elif code == TICK_IDLE:
        sk.cmd[:] = sk.ks[KS_IDLE]
    else:
        o = S_LAW + LAW.f
        _event(S, sk.ev, EV_NONFINITE, t, S[o], S[o + 1], S[o + 2], S[o + 3])


NO_READINGS = Readings(False, False, False, math.nan, (math.nan, math.nan, math.nan), False)
NO_FLIP = (math.nan, math.nan, math.nan)  # the flip's rates, read only while it rotates


@njit(cache=True, inline="always")
def _tick(sk, t, gx, gy, gz, ax, ay, az):
    """Steps 1, 3 and 5 of the module doc in one call (no vision, no flip in flight).

    Returns TICK_IDLE (rotors at idle before launch), TICK_THRUSTS (thrusts in the law's slots
    of S) or TICK_NONFINITE (the law gave a non-finite thrust: keep the last command)."""
    _, dt, q, omega = _estimate(sk, t, gx, gy, gz, ax, ay, az)
    stage, c, tilt = _supervise(sk, t, dt, q, omega, (ax, ay, az), NO_READINGS)
    refs = _refs(sk, stage)
    return _control(sk, t, stage, PHASE_NONE, Attitude(q, omega, c, tilt), refs, NO_FLIP)


@njit(cache=True, inline="always")
def _control(sk, t, stage, phase, att, refs, omega_flip):
    """Step 5: the law (8)–(21) and the allocation (6)–(7) on the attitude in use ``att``
    (``Attitude``) and the references ``refs`` (``Refs``), then the rotor command (``_command``);
    idle in stage 0.
    Returns TICK_IDLE, TICK_THRUSTS or TICK_NONFINITE (as ``stack_tick``)."""
    S = sk.S
    S[S_Q], S[S_Q + 1], S[S_Q + 2], S[S_Q + 3] = att.q
    omega_dot = _omega_dot(sk, t, att.omega)
    if phase == PHASE_ROTATE:  # a flip's open-loop rates are not damped
        omega_dot = (0.0, 0.0, 0.0)
    if stage == 0:
        code = TICK_IDLE
    else:
        if refs.use_pd:
            S[S_Z], S[S_Z_DOT] = refs.r_hat[2], refs.v_hat[2]
        in_xy = stage >= 4 and refs.use_pd and sk.ks[KS_I_XY] > 0.0
        in_z = stage >= 3 and refs.use_pd and sk.ks[KS_I_Z] > 0.0
        if not in_xy:
            S[S_I_XY], S[S_I_XY + 1] = 0.0, 0.0
        if not in_z:
            S[S_I_Z] = 0.0
        if in_xy or in_z:  # the integrals enter (8) as feed-forward acceleration
            a = refs.a_ref
            ix, iy, iz = S[S_I_XY], S[S_I_XY + 1], S[S_I_Z]
            refs = Refs(
                True, refs.r_ref, refs.r_hat, refs.v_ref, refs.v_hat, (a[0] + ix, a[1] + iy, a[2] + iz)
            )
        eta = sk.thr[tg.T_ETA]
        out = control_law(sk.k, stage, phase, att, S[S_VZ_DR], refs, S[S_PSI_REF], omega_flip, eta, omega_dot)
        code = store_law(S, out)
        if (in_xy or in_z) and code == TICK_THRUSTS:
            _integrate(sk, t, out, in_xy, in_z)
    S[S_T_CTRL] = t
    _command(sk, t, code)
    return code


@njit(cache=True, inline="always")
def _since_last_tick(S, t):
    """s since the law's last tick (S_T_CTRL); 0 on the first tick of a run or after a gap of
    0.1 s or more, where the filters and integrals of the law take no step."""
    dt = t - S[S_T_CTRL]
    return dt if dt > 0.0 and dt < 0.1 else 0.0


@njit(cache=True, inline="always")
def _omega_dot(sk, t, omega):
    """rad/s², the body rates' rate of change since the last tick, low-passed with time
    constant w_dot_tau (the rate loop's damping term, control/rates.py); 0 after a gap."""
    S = sk.S
    dt = _since_last_tick(S, t)
    o = S_W_DOT
    if dt > 0.0:
        a = dt / (sk.ks[KS_W_DOT_TAU] + dt)
        for i in range(3):
            S[o + i] += a * ((omega[i] - S[S_W_PREV + i]) / dt - S[o + i])
    else:  # the first tick of a run, or a gap
        S[o], S[o + 1], S[o + 2] = 0.0, 0.0, 0.0
    S[S_W_PREV], S[S_W_PREV + 1], S[S_W_PREV + 2] = omega[0], omega[1], omega[2]
    return (S[o], S[o + 1], S[o + 2])


@njit(cache=True, inline="always")
def _integrate(sk, t, out, in_xy, in_z):
    """di/dt = k (a_des − i) on the PD part of (8), a_des − i (− g vertically), as the limits
    left it: horizontally in stages 4–5 (k = i_xy, |i| ≤ i_max), vertically in stages 3–5
    (k = i_z, |i_z| ≤ i_z_max; control.yaml position). In steady state the PD part is zero,
    whatever steady force acts (wind, a centre-of-mass offset, a thrust per command the
    adaptation has not matched). The vertical one stops while the collective saturates
    or reaches c_max (anti-windup: the law did not get what it asked)."""
    S, ks = sk.S, sk.ks
    dt = _since_last_tick(S, t)
    if dt == 0.0:
        return
    a_des = out.a_des
    if in_xy:
        ix, iy = S[S_I_XY], S[S_I_XY + 1]
        k = ks[KS_I_XY] * dt
        ix += k * (a_des[0] - ix)
        iy += k * (a_des[1] - iy)
        n, m = math.sqrt(ix * ix + iy * iy), ks[KS_I_MAX]
        if n > m:
            ix, iy = ix * m / n, iy * m / n
        S[S_I_XY], S[S_I_XY + 1] = ix, iy
    if in_z and out.c_applied >= out.c_des * (1.0 - 1e-6) and out.c_des < sk.k[K_C_MAX]:
        iz = S[S_I_Z]
        iz += ks[KS_I_Z] * dt * (a_des[2] - G - iz)
        m = ks[KS_I_Z_MAX]
        S[S_I_Z] = min(max(iz, -m), m)


@njit(cache=True, inline="always")
def stack_step(sk, t, gx, gy, gz, ax, ay, az):
    """One IMU sample through the compiled stack (no vision, no flip in flight): a sample the
    gate accepts ticks it and sets its rotor command (``_gate``: others are dropped or held,
    counted and logged; the last command stays)."""
    code, tm = _gate(sk, t, gx, gy, gz, ax, ay, az)
    if code == GATE_TICK:
        _tick(sk, tm, gx, gy, gz, ax, ay, az)


# ---- the kernels the stack's Python face and the compiled flight loop call, on the stack vector


@njit(cache=True)
def stack_tick(b, t, gx, gy, gz, ax, ay, az):
    """Steps 1, 3 and 5 in one call on an accepted sample (``_tick``); returns TICK_*."""
    return _tick(stack_parts(b), t, gx, gy, gz, ax, ay, az)


@njit(cache=True)
def tick_estimate(b, t, gx, gy, gz, ax, ay, az):
    """Step 1 (``_estimate``): (launched now, Δt, q̂_WB, ω̂_B)."""
    return _estimate(stack_parts(b), t, gx, gy, gz, ax, ay, az)


@njit(cache=True)
def tick_supervise(b, t, dt, q, omega, acc, readings):
    """Step 3 (``_supervise``): (stage, cos tilt, tilt)."""
    return _supervise(stack_parts(b), t, dt, q, omega, acc, readings)


@njit(cache=True)
def height_references(b, stage):
    """The height filter's arguments of (8) (``_refs``), as ``Refs``."""
    return _refs(stack_parts(b), stage)


@njit(cache=True)
def tick_control(b, t, stage, phase, att, refs, omega_flip):
    """Step 5 and the rotor command (``_control``); returns TICK_*."""
    return _control(stack_parts(b), t, stage, phase, att, refs, omega_flip)


@njit(cache=True)
def range_tick(b, t, distance):
    """A range reading (``range_step``); returns RANGE_*."""
    return range_step(stack_parts(b), t, distance)


@njit(cache=True)
def gate_imu_sample(b, t, gx, gy, gz, ax, ay, az):
    """The IMU gate (``_gate``): (GATE_*, the stamp on the stack's timeline)."""
    return _gate(stack_parts(b), t, gx, gy, gz, ax, ay, az)


assert TR_ROWS <= EV_ROWS  # a tick's stage entries fit in the event buffer
