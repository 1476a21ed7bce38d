"""The stack's control law on one tick, compiled: from the estimates to the rotor thrusts.

``control_law`` composes, per recovery stage, the laws of this package: the attitude
prediction of stages 1–2 (``attitude.predict_attitude``), the position controller (8) or the
stage-1 thrust, the collective (9) and its limit, the attitude controller (10)–(20), the
body-rate controller (21) and the rotor allocation (6)–(7). It is the part of
``OnboardStack._tick`` after the supervisor; the stack passes the references and estimates
(which may come from vision, in Python) and keeps the events. Compiled with numba (no
fast-math), so that one call replaces a dozen Python calls at 500 Hz.

The gains are one float vector (``law_params``, layout ``K_*``) built once per stack.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

from ...statevec import slots
from ...vehicle import G
from ._quat import cos_tilt as _cos_tilt
from .allocation import Mixer, allocate_k
from .attitude import attitude_rates_k, predict_attitude, prediction_horizon
from .params import ControlParams
from .position import GainMask, collective_thrust, desired_acceleration_k, limit_acceleration_k
from .rates import body_torque_k, spin_lead
from .thrust import STAGE1_MODES, stage1_thrust_k

# flight phase of a commanded flip (mission.Flip.update): none, "rotate", "climb", "done"
PHASE_NONE, PHASE_ROTATE, PHASE_CLIMB, PHASE_DONE = 0, 1, 2, 3
PHASES = {"": PHASE_NONE, "rotate": PHASE_ROTATE, "climb": PHASE_CLIMB, "done": PHASE_DONE}

# The attitude in use on a tick: q̂_WB (4), the bias-corrected body rates ω̂_B (rad/s, 3), and
# the cosine and angle (rad) of q̂'s tilt.
Attitude = namedtuple("Attitude", "q omega cos_tilt tilt")

# The arguments of (8): whether it runs (else e_z,des = e_z^W), then r_ref, r̂, v_ref, v̂, a_ref
# (3 floats each, world frame; NaN where a stage does not use them).
Refs = namedtuple("Refs", "use_pd r_ref r_hat v_ref v_hat a_ref")

# What one tick of the law gives: rotor thrusts f1..f4 (N), the collective the allocation
# applied and its roll/pitch and yaw torque scales (saturation), a_des of (8) (m/s², world),
# c_des of (9) (m/s²), ω_des of (10)–(20) (rad/s) and τ_des of (21) (N m).
LawOutput = namedtuple("LawOutput", "f c_applied rp_scale yaw_scale a_des c_des omega_des tau")
# ... and where the stack keeps it in its state vector (tick.S_LAW + these offsets)
LAW = slots("law output", f=4, c_applied=1, rp_scale=1, yaw_scale=1, a_des=3, c_des=1, omega_des=3, tau=3)

# layout of the gain vector
(
    K_T_PRED,  # s: stack.attitude_prediction_time
    K_PRED_TILT_MIN,  # rad: stack.attitude_prediction_tilt_min
    K_C_IDLE,  # m/s², idle collective
    K_C_MAX,  # m/s², collective limit in stages 3–5
    K_C_MAX_RECOVERY,  # m/s², collective limit in stages 1–2
    K_FLIP_THRUST,  # flip thrust factor
    K_S1_MODE,  # stage-1 thrust (thrust.py): mode, brake gain, tilt exponent
    K_S1_BRAKE_GAIN,
    K_S1_EXPONENT,
    K_POS,  # 9 gains of (8): p_xy, p_z, d_xy, d_z, 4 error clips, d_z_quadratic
    K_MASK,  # 6 stages × 4 mask flags (p_xy, p_z, d_xy, d_z), 1.0 = on
    K_A_Z_MIN,  # acceleration limits
    K_TILT_MAX,
    K_ATT,  # p_rp, p_yaw, omega_xy_max, omega_z_max
    K_LEAD,  # s, stack.spin_lead_time
    K_J,  # 3, kg m²
    K_P_PQ,  # (21)
    K_P_R,
    K_D_PQ,  # beyond (21): damping on ω̇ (rates.py)
    K_MIX,  # mass, inv_4a, inv_4k, f_min, f_max, pairwise (1.0 = on)
    K_SIZE,
) = slots(
    "law gains",
    t_pred=1,
    pred_tilt_min=1,
    c_idle=1,
    c_max=1,
    c_max_recovery=1,
    flip_thrust=1,
    s1_mode=1,
    s1_brake_gain=1,
    s1_exponent=1,
    pos=9,
    mask=6 * 4,
    a_z_min=1,
    tilt_max=1,
    att=4,
    lead=1,
    j=3,
    p_pq=1,
    p_r=1,
    d_pq=1,
    mix=6,
)


def law_params(
    ctl: ControlParams,
    mixer: Mixer,
    inertia,
    masks: list[GainMask | None],
    *,
    c_idle: float,
    prediction_time: float,
    prediction_tilt_min: float,
    spin_lead_time: float,
    flip_thrust: float,
) -> np.ndarray:
    """The gain vector ``control_law`` reads (``masks[k]``: the gain mask of stage k, None = none)."""
    k = np.zeros(K_SIZE)
    th, pos, att = ctl.thrust, ctl.position, ctl.attitude
    k[K_T_PRED], k[K_PRED_TILT_MIN] = prediction_time, prediction_tilt_min
    k[K_C_IDLE], k[K_C_MAX], k[K_C_MAX_RECOVERY], k[K_FLIP_THRUST] = (
        c_idle,
        th.c_max,
        th.c_max_recovery,
        flip_thrust,
    )
    k[K_S1_MODE] = STAGE1_MODES.index(th.stage1_thrust)
    k[K_S1_BRAKE_GAIN], k[K_S1_EXPONENT] = th.stage1_brake_gain, th.stage1_tilt_exponent
    k[K_POS : K_POS + 9] = (
        pos.p_xy,
        pos.p_z,
        pos.d_xy,
        pos.d_z,
        pos.max_position_error_xy,
        pos.max_position_error_z,
        pos.max_velocity_error_xy,
        pos.max_velocity_error_z,
        pos.d_z_quadratic,
    )
    for stage, m in enumerate(masks):
        if m is not None:
            k[K_MASK + 4 * stage : K_MASK + 4 * stage + 4] = (m.p_xy, m.p_z, m.d_xy, m.d_z)
    k[K_A_Z_MIN], k[K_TILT_MAX] = ctl.acceleration.a_z_min, ctl.acceleration.tilt_max
    k[K_ATT : K_ATT + 4] = (att.p_rp, att.p_yaw, att.omega_xy_max, att.omega_z_max)
    k[K_LEAD] = spin_lead_time
    k[K_J : K_J + 3] = inertia
    k[K_P_PQ], k[K_P_R], k[K_D_PQ] = ctl.rates.p_pq, ctl.rates.p_r, ctl.rates.d_pq
    k[K_MIX : K_MIX + 6] = (mixer.mass, mixer.inv_4a, mixer.inv_4k, mixer.f_min, mixer.f_max, mixer.pairwise)
    return k


@njit(cache=True)
def control_law(k, stage, phase, att, vz_dr, refs, psi_ref, omega_flip, thrust_gain, omega_dot):
    """Rotor thrusts of one tick in stages 1–5.

    ``att``: the attitude in use (``Attitude``); ``vz_dr``: m/s, dead-reckoned vertical velocity (stage-1
    "brake" law); ``refs``: the arguments of (8) (``Refs``; without ``use_pd``, e_z,des = e_z^W
    with the stage-1 thrust in stage 1 and (9) with a_des = −g in stage 2); ``psi_ref``: rad,
    heading to hold in stage 5 (NaN = free); ``omega_flip``: the flip's open-loop rates (read
    only in its "rotate" phase); ``thrust_gain``: η, the vehicle's acceleration per commanded
    collective (estimation/thrust_gain.py; 1 = the belief is exact): the collectives that are
    accelerations are divided by it, the flip's full and open-loop thrusts are not. Returns a
    ``LawOutput``.
    """
    q, omega, cos_tilt, tilt = att.q, att.omega, att.cos_tilt, att.tilt
    # stages 1–2 (beyond the paper): the laws act on the attitude the rotors will meet
    q_ctl, c_ctl = q, cos_tilt
    t_pred, tilt_min = k[K_T_PRED], k[K_PRED_TILT_MIN]
    if t_pred != 0.0 and stage <= 2 and phase == PHASE_NONE and tilt > tilt_min:
        q_ctl = predict_attitude(q, omega, prediction_horizon(tilt, t_pred, tilt_min))
        c_ctl = _cos_tilt(q_ctl)
    c_idle = k[K_C_IDLE]
    nan = math.nan
    # ---- high level: a_des (8) and c_des (9)
    if phase == PHASE_ROTATE:  # commanded flip (mission.py): open-loop rates, no thrust downwards
        a_des = (nan, nan, nan)
        c_des = max(c_idle, k[K_FLIP_THRUST] * max(0.0, cos_tilt))
    elif phase == PHASE_CLIMB:
        a_des = (0.0, 0.0, G)
        c_des = k[K_C_MAX]
    elif not refs.use_pd:  # stage 1, or stage 2 before the height filter has a reading: e_z,des = e_z^W
        a_des = (0.0, 0.0, G)
        if stage == 1:  # Sec. III-B 1 (vz_dr: "brake" only)
            c_des = stage1_thrust_k(
                c_ctl, k[K_S1_MODE], k[K_C_MAX_RECOVERY], k[K_S1_BRAKE_GAIN], k[K_S1_EXPONENT], c_idle, vz_dr
            )
        else:
            c_des = G * c_ctl  # (9) with a_des = −g
        c_des = c_des / thrust_gain  # an acceleration: the collective that gives it on this vehicle
    else:
        m = K_MASK + 4 * stage
        p = K_POS
        a_des = desired_acceleration_k(
            refs.r_ref,
            refs.r_hat,
            refs.v_ref,
            refs.v_hat,
            refs.a_ref,
            k[p],
            k[p + 1],
            k[p + 2],
            k[p + 3],
            k[p + 4],
            k[p + 5],
            k[p + 6],
            k[p + 7],
            k[p + 8],
            k[m] != 0.0,
            k[m + 1] != 0.0,
            k[m + 2] != 0.0,
            k[m + 3] != 0.0,
        )  # (8)
        a_des = limit_acceleration_k(a_des, k[K_A_Z_MIN], k[K_TILT_MAX])
        c_des = collective_thrust(a_des, q_ctl) / thrust_gain  # (9), on this vehicle
    c_lim = k[K_C_MAX_RECOVERY] if stage <= 2 else k[K_C_MAX]
    if c_des > c_lim:
        c_des = c_lim
    # ---- attitude (10)–(20), body rates (21), allocation (6)–(7)
    if phase == PHASE_ROTATE:
        omega_des = (omega_flip[0], omega_flip[1], omega_flip[2])
    else:
        a = K_ATT
        omega_des = attitude_rates_k(
            q_ctl, a_des, psi_ref if stage == 5 else nan, k[a], k[a + 1], k[a + 2], k[a + 3]
        )
        if k[K_LEAD] != 0.0:
            omega_des = spin_lead(omega_des, omega[2], k[K_LEAD])
    j = (k[K_J], k[K_J + 1], k[K_J + 2])
    tau = body_torque_k(omega_des, omega, j, k[K_P_PQ], k[K_P_R], omega_dot, k[K_D_PQ])
    x = K_MIX
    f1, f2, f3, f4, c_app, rp_scale, yaw_scale = allocate_k(
        c_des, tau, k[x], k[x + 1], k[x + 2], k[x + 3], k[x + 4], k[x + 5] != 0.0
    )
    return LawOutput((f1, f2, f3, f4), c_app, rp_scale, yaw_scale, a_des, c_des, omega_des, tau)
