# On-board controllers (paper Sec. II-C, II-D) and the recovery supervisor (Sec. III-B).
# SI units (m, s, rad). Each value names its source. The paper gives the stage thresholds but
# no gains; gains start from rpg_quadrotor_control's defaults (uzh-rpg, the paper's lab:
# position_controller/parameters/default.yaml) and were checked in closed loop on this
# vehicle (params/vehicle.yaml: 0.43 kg, thrust/weight 2.2, 30 ms motor lag) -- "tuned".
control:
  position:                # (8) a_des = P_pos (r_ref - r) + D_pos (v_ref - v) + a_ref - g
    p_xy: 10.0             # 1/s^2, p_xy. rpg_quadrotor_control kpxy = 10.
    p_z: 15.0              # 1/s^2, p_z. rpg_quadrotor_control kpz = 15.
    d_xy: 4.0              # 1/s, d_xy. rpg_quadrotor_control kdxy = 4.
    d_z: 6.0               # 1/s, d_z. rpg_quadrotor_control kdz = 6.
    max_position_error_xy: 0.6   # m. rpg_quadrotor_control pxy_error_max = 0.6.
    max_position_error_z: 0.3    # m. rpg_quadrotor_control pz_error_max = 0.3.
    max_velocity_error_xy: 1.0   # m/s. rpg_quadrotor_control vxy_error_max = 1.0.
    # m/s. rpg uses 0.75 (4.5 m/s^2 of correction at d_z = 6), made for gentle flight. After
    # a throw stage 2 must brake several m/s with the thrust the vehicle has: 3 m/s allows
    # 18 m/s^2, about the vehicle's full collective. Assumption (recovery needs full braking).
    max_velocity_error_z: 3.0
    # 1/m, k_q: in stage 2 the vertical velocity term is d_z e + k_q e|e| (control/position.py),
    # so that braking stays near full thrust down to ~1 m/s instead of fading with time
    # constant 1/d_z (stopping distance v/d_z). 0 = the paper's (8). Assumption, tuned on the
    # seeded outdoor throws (stages 1-3 campaign without vision, seed 0; 3, 6 and 12 measured alike).
    d_z_quadratic: 6.0
    # 1/s, stages 4-5 (beyond the paper): a horizontal integral i, di/dt = i_xy (a_des - i)
    # on the horizontal a_des it is part of, added to (8) as a_ref. It drives the PD part of
    # (8) to zero under a steady force (wind, a centre-of-mass offset): without it, stage 4
    # settles at the velocity where D_pos balances the drag, about 0.2 m/s in 3 m/s of wind,
    # the 4->5 threshold (issue 16). The tilt limit on a_des also limits what it integrates
    # (anti-windup). Reset when the stack falls back below stage 4. 0 = the paper's (8).
    # Assumption: 1/s, a quarter of d_xy, slow beside the PD loop.
    i_xy: 1.0
    # m/s^2, the integral's clip: 3 m/s^2 (17 deg of tilt) is the drag of about 10 m/s of
    # wind on this vehicle. Assumption.
    max_integral_xy: 3.0
    # 1/s, stages 3-5 (beyond the paper): the same integral vertically, di/dt = i_z (a_des,z -
    # g - i), stopped while the collective saturates. The thrust adaptation learns eta from the
    # accelerometer, whose bias and scale (up to 0.2 m/s^2 and 2 % in the realistic spread) and
    # the rotor drag leave eta a few per cent off; the PD hold then settles g d_eta / p_z off,
    # 0.03-0.07 m on seed 10's spread (throw 43: 0.065 m). With p_z 15, d_z 6 the loop is
    # s^3 + d_z s^2 + (p_z + i_z d_z) s + i_z p_z: i_z 2 decays an offset at about 1.3/s.
    # Reset below stage 3 (stage 2 brakes saturated). 0 = the paper's (8). Tuned on seeds 0-2.
    i_z: 2.0
    # m/s^2, its clip: 2 m/s^2 is 20 % of the hover thrust, the mass spread. Assumption.
    max_integral_z: 2.0
  acceleration:            # bounds on a_des before (9)-(10)
    # m/s^2, smallest vertical a_des: braking a climb never asks for a downward thrust axis.
    # Assumption: 0.2 g.
    a_z_min: 2.0
    # rad (35 deg), largest tilt of a_des from the vertical. Assumption: room for stage 4-5
    # braking without losing height at this thrust/weight.
    tilt_max: 0.6109
  attitude:                # (15) and the yaw law after (20)
    # 1/s, p_rp. rpg_quadrotor_control krp = 12; tuned down to 9 on seeded outdoor throws
    # (12 overshoots after a saturated uprighting with this 30 ms motor lag).
    p_rp: 9.0
    p_yaw: 5.0             # 1/s, p_yaw. rpg_quadrotor_control kyaw = 5.
    # rad/s, |[p, q]_des| limit. Assumption: above the 2 p_rp = 18 rad/s the law itself asks
    # for, so it only bounds the sum with a spin lead; 25 rad/s is well inside the gyro range.
    omega_xy_max: 25.0
    omega_z_max: 3.0       # rad/s, |r_des| limit. Assumption: yaw authority is weak (kappa).
  rates:                   # (21) tau = J P_att (omega_des - omega) + omega x J omega
    # 1/s, p_pq. Tuned: with the 30 ms motor lag of vehicle.yaml, 30/s gave a rate-loop
    # damping of about 0.53 (s^2 tau_m + s + p_pq = 0) without d_pq; 20/s was too slow to close
    # the tilt of a spinning vehicle, 35/s with p_rp = 12 overshot. With d_pq = 1 (below) the
    # loop is tau_m s^2 + 2 s + p_pq: 45/s gives damping 0.86 at 30 ms and 0.61 at 60 ms.
    p_pq: 45.0
    p_r: 5.0               # 1/s, p_r. Assumption: yaw-rate damping only; yaw torque is small.
    # 1, beyond the paper: roll/pitch damping - J d_pq w_dot on the measured angular
    # acceleration (control/rates.py). The rate loop with motors of time constant T is
    # T s^2 + (1 + d_pq) s + p_pq; the attitude loop's damping falls from 0.39 at the believed
    # 30 ms to 0.15 at 60 ms, the slow end of the realistic spread, where seeds 0-2 lose most
    # of their throws (limit cycles of +-0.8 rad in stage 3). 0 = the paper's (21). Tuned on
    # seeds 0-2 (outdoor, --vo none, --vehicle-spread realistic, 100 throws each) with p_pq:
    # d_pq 0 / p_pq 30: 86 / 88 / 88; d_pq 1 / p_pq 45: 92 / 92 / 91, no throw lost; d_pq 1 /
    # p_pq 60: 91 (seed 0); d_pq 2 / p_pq 60: 91; p_rp 7 without it: 90.
    d_pq: 1.0
    # s, the angular acceleration's low-pass (a D-term filter, as PX4's). Assumption: 10 ms,
    # short beside the 30-60 ms motors.
    d_filter: 0.01
  thrust:
    # m/s^2, upper limit of c_des in stages 3-5. Vehicle: 4 x 2.35 N / 0.43 kg = 21.9;
    # assumption: 20 leaves rotor headroom for attitude torque in normal flight.
    c_max: 20.0
    # m/s^2, the limit of c_des in stages 1-2, where braking a fall needs every bit of thrust;
    # the allocation still keeps roll/pitch torque first when the rotors saturate. Vehicle:
    # 21.9. Measured together with stack.attitude_prediction_time (see that entry).
    c_max_recovery: 21.8
    # "paper": c = g in stage 1 (Sec. III-B 1). "tilt_shaped": c = max(c_idle, g max(0, cos tilt)^k),
    # idle while the thrust axis points down (control/thrust.py). "brake": idle while the thrust
    # axis points down, stage 2's braking law (g - k_b vz) / cos tilt (up to c_max_recovery) as
    # soon as it points up; vz is the IMU dead-reckoned vertical velocity the stack passes
    # (c_max_recovery if it passes none). Default "brake", by measurement (outdoor, vo none, 100
    # throws of seed 0 and 300 each of seeds 1 and 2, before attitude_prediction_time): "brake"
    # 96/100, 294/300, 290/300; "paper" 94/100, 292/300, 286/300; brake's failures are a subset
    # of the paper's on all three (README, Results).
    stage1_thrust: brake
    # 1, k of the tilt-shaped law (control/thrust.py): 0 = the paper's g above the horizon and
    # idle below it, the smallest change to the paper. Assumption (k = -1, g / cos tilt, did not
    # save the two throws it was tried on; k = 1 was not measured).
    stage1_tilt_exponent: 0.0
    # 1/s, k_b of the "brake" stage-1 law c = clip((g - k_b vz) / cos tilt, c_idle,
    # c_max_recovery) while the thrust axis points up (idle while it points down;
    # control/thrust.py). Assumption: d_z, the stage-2 gain, so the braking starts with
    # stage 2's law.
    stage1_brake_gain: 6.0
  thrust_adaptation:       # beyond the paper: the thrust per command, learned in flight (estimation/thrust_gain.py)
    # true: a one-state Kalman filter estimates eta, the vehicle's acceleration per commanded
    # collective (1 when the stack's mass and thrust curve are right), from the accelerometer's
    # z, and the law divides its collective by it. false: eta = 1, the paper. Without it, a
    # vehicle 20 % heavier or lighter than believed holds its height 0.13 m off (PD law) and
    # no throw counts as recovered (issue 16's table).
    enabled: true
    # 1, prior standard deviation of eta. Assumption: mass +-20 % and battery 0.8-1.1 (the
    # realistic spread, params/spread.yaml) give eta in about 0.65-1.4.
    initial_std: 0.2
    # 1/sqrt(s), random walk of eta: a battery's thrust falls by ~20 % over a 10-min flight.
    # Assumption: 0.01, several times that, so that the filter keeps following.
    drift_std: 0.01
    # m/s^2, accelerometer z noise per sample the update assumes, including motor vibration
    # and what the first-order motor model misses in transients. Assumption: 1.0 (the sensor's
    # white noise is 0.03; vibration on the real logs 5-7 m/s^2 per axis is mostly horizontal
    # and filtered out by the averaging: 250 samples in 0.5 s give a 0.4 % standard error).
    measurement_std: 1.0
    # bounds of eta. Assumption: thrust/weight of small quadrotors stays within a factor of 2.
    min_gain: 0.5
    max_gain: 2.0
    # m/s^2, no update while the rotors' collective is below this (near idle, nothing to learn).
    min_collective: 3.0
    # the first stage that updates eta: 2 (vertical velocity). The update compares the
    # accelerometer's z with the collective the rotors give (the applied, saturated command
    # through the motor lag), so saturation does not bias it; stage 1 (fast rates, lever-arm
    # accelerations) uses the estimate but never changes it. From stage 3 (the earlier
    # default) a vehicle with thrust/weight 1.6 descends through stage 2 at 0.5 m/s, never
    # reaches its |z_dot| < 0.3 m/s exit, and touches the ground (outdoor seed 0, realistic
    # spread, throws 0-199 without gyro bias: 175 recovered against 164 from stage 3).
    from_stage: 2
  allocation:              # saturation of (6)-(7) (control/allocation.py); the paper does not say
    # true: when the collective does not fit, shift the diagonal rotor pairs (1,3) and (2,4)
    # separately (their difference is yaw torque): the collective comes before yaw, and more of
    # it is reachable with a given roll/pitch torque (e.g. near full thrust while levelling).
    # false: one common shift of all four rotors, yaw scaled (the earlier behaviour).
    # Assumption (yaw is the least important axis in recovery); measured on the outdoor throws.
    collective_from_yaw: true
  rotor_failure:           # beyond the paper: a stopped rotor, detected from the gyro (estimation/rotor_health.py)
    # true: a momentum observer compares the torque the rates show with the torque (7) of the
    # commands (through the motor lag, times eta); a residual that fits one rotor's loss is
    # logged as that rotor's failure (issue 17: within 0.1 s). Control is unchanged.
    enabled: true
    # 1/s, K of the observer: the residual follows an unexplained torque with time constant
    # 1/K = 20 ms (a 0.1 s budget leaves room for the confirmation). Assumption.
    observer_gain: 50.0
    # s, the motor time constant the stack allows its vehicle (belief 0.03, vehicle.yaml): the
    # residual is computed at both ends, and a rotor is blamed only if it is at both. 15-60 ms
    # is the realistic spread's range (params/spread.yaml); 70 ms adds a link latency of up to
    # 10 ms. Assumption.
    motor_time_constant_range: [0.015, 0.07]
    # 1, the factor on the believed inertia the stack allows, handled as the lag: +-30 %, the
    # realistic spread's range. Assumption.
    inertia_scale_range: [0.7, 1.3]
    # m, the largest horizontal centre-of-mass offset the stack allows: its torque (offset x
    # collective) raises the loss a rotor must show. 15 mm: the spread's bound per axis
    # (21 mm, its diagonal, delayed detection at hover from 80 to 95 ms; outdoor seed 0).
    com_offset_max: 0.015
    # 1, cos of the largest angle (in the roll/pitch plane) between the residual and the
    # rotor's diagonal: 0.9 is 26 deg; an axis-aligned residual (a roll or pitch inertia
    # error) is 45 deg off every diagonal. Tuned on seed 0 (outdoor and indoor, vo none,
    # realistic spread, 200 throws each, and 40 stopped-rotor throws).
    cos_min: 0.9
    # N, the smallest loss each corner must show, and the margin the mean loss must have
    # beyond what the centre-of-mass offset could give (0.5 N at hover): per-rotor thrust
    # differences (3 %) and noise. Tuned as above.
    min_lost_thrust: 0.2
    # 1, smallest fraction of the rotor's own thrust the mean loss must reach: a 30 %
    # degradation is not a failure; a stopped rotor's mean loss is about its whole thrust.
    min_lost_fraction: 0.5
    # s, how long the residual must fit the same rotor. Tuned as above.
    confirm_time: 0.02
    # the first stage that detects: 3. In stages 1-2 the rotors saturate and switch within
    # tens of ms, and an unknown motor lag or inertia gives residuals like a stopped rotor's
    # (from stage 1, in a first version with one believed model: 49 of 200 realistic-spread
    # outdoor throws blamed a rotor, seed 0).
    from_stage: 3
supervisor:                # stage thresholds, Sec. III-B
  tilt_threshold: 0.3490658503988659   # rad (20 deg), 1->2. Paper, Sec. III-B 1.
  rate_xy_threshold: 10.0              # rad/s, 1->2 |omega_xy|. Paper, Sec. III-B 1.
  z_dot_threshold: 0.3                 # m/s, 2->3 |z_dot|. Paper, Sec. III-B 2.
  v_xy_threshold: 0.2                  # m/s, 4->5 |v_xy|. Paper, Sec. III-B 4.
  # s, 2->3 only after the height filter has run this long since its initialisation: it
  # starts with z_dot = 0, and its fixed gain (estimation.yaml) settles a velocity error with
  # a time constant of about 0.2 s. Assumption (the paper does not say).
  height_settle_time: 0.3
  # rad (60 deg), in stages 2-5 a larger tilt drops back to stage 1 (e.g. after a commanded
  # flip the range sensor no longer sees the ground). Assumption (a fallback beyond the paper).
  fallback_tilt: 1.0472
stack:                     # how the stack glues estimators and controllers (onboard/stack.py)
  # Initial z_dot of the height filter at the 1->2 transition. "zero": z_dot = 0; the fixed
  # gain of (28) then needs about 0.5 s to find a 3 m/s fall, and stage 2 brakes late.
  # "imu": the vertical velocity dead-reckoned from the IMU (attitude estimate x specific
  # force - g) since the vehicle was last still in the hand; it also stands in for z_dot in
  # stage 2 until the first usable range reading (e.g. below the 0.2 m minimum range), where
  # "zero" holds the hover thrust g cos(tilt) instead of braking. Assumption (the paper does
  # not say how z_dot starts); measured in closed loop.
  height_init_velocity: imu
  # m, the stage-3 reference height is at least this. The paper takes the current height;
  # a throw that stops just above the floor would then hold below the range sensor's 0.2 m
  # minimum. Assumption: 0.5 m.
  min_reference_height: 0.5
  # s, lead of the desired roll/pitch rates against the yaw spin (control/rates.py spin_lead):
  # after a throw the vehicle may spin about z at 10 rad/s for a second (weak yaw authority),
  # and the lagging rate loop then turns the tilt correction around instead of closing it.
  # About the rate-loop plus motor lag, 1/p_pq + tau_motor. 0 = the paper's cascade. Tuned.
  spin_lead_time: 0.05
  # s, T: in stages 1-2 the attitude and thrust laws act on the attitude T ahead at the
  # current body rates (control/attitude.py predict_attitude). A tumbling vehicle then keeps
  # the momentum that carries it past the inverted pole instead of braking it, and starts
  # thrust as the thrust axis is about to point up. About 1/p_pq + tau_motor, like
  # spin_lead_time. 0 = paper. The horizon is T while the thrust axis is at or below the
  # horizon (tilt >= 90 deg) and fades linearly to 0 at attitude_prediction_tilt_min (rad):
  # near level the prediction only damps the turn, which slows levelling and spends collective.
  # Measured with c_max_recovery 21.8 (outdoor, vo none, 6 s; seed 0 500 throws / seed 1 300 /
  # seed 2 300): T = 0 (and c_max 20): 484 / 294 / 290; T = 0.05 at every tilt: 488 / 296 /
  # 291 (0.04: 487, 0.06: 486 on seed 0); faded from 20 deg to 90 deg: 489 / 296 / 292, and
  # every throw lost then was lost at every tilt too; faded from 40 deg: 489 / 295 / 293.
  attitude_prediction_time: 0.05
  attitude_prediction_tilt_min: 0.3491
  # Vision re-initialisation needs parallax: the paper's stage 3 uses the drift a throw
  # leaves, but after a commanded flip, or when drift stops over a textureless patch, the
  # vehicle may hover still and monocular VO never initialises (30 indoor throws, seed 0:
  # re-locked within 5 s of a flip 21 without, 29 with; within 9 s of crossing a textureless
  # patch 25 without, 28 with). When vision is plugged in and not initialised after parallax_delay s in
  # stage 3, the stack accelerates along its heading at parallax_accel for parallax_time s,
  # then coasts level, and repeats every parallax_period s. parallax_accel 0 = the paper.
  # Assumption: 0.5 m/s^2 x 1 s gives about 0.5 m/s, which drag (0.35 1/s) stops in ~3 s.
  parallax_delay: 1.0
  parallax_accel: 0.5
  parallax_time: 1.0
  parallax_period: 4.0
  # The IMU sample gate (tick.py _gate). rad/s and m/s^2, the IMU's full scale: MPU-6000
  # datasheet, +-2000 deg/s and +-16 g (the paper's PX4FMU IMU). A reading beyond full scale
  # times the margin cannot come from the sensor (it saturates at full scale) and is dropped.
  imu_gyro_full_scale: 34.9066
  imu_acc_full_scale: 156.906
  imu_full_scale_margin: 1.1
  # s, a sample stamped more than this after the last one, or not after it, is held until
  # the next sample says whether it was a glitch (dropped) or the clock jumped (accepted,
  # later stamps shifted). Assumption: 0.5 s, longer than any IMU dropout the stack can fly
  # through (the attitude estimator integrates shorter gaps with the mean rate).
  imu_jump_max: 0.5
  # s, each kind of gate event is logged at most once per this; counts are complete.
  gate_log_period: 1.0
  # What the stack outputs. "rotors": the four rotor thrusts of (6)-(7) (the paper, which
  # flew its own flight controller). "rates_thrust": the body-rate setpoint of (10)-(20) and
  # the collective of (9) normalised to [0, 1] on the stack's belief of its thrust range
  # (vehicle.yaml), for an autopilot that owns the rate loop and the mixer (PX4 offboard,
  # ArduPilot GUIDED_NOGPS; in simulation world/autopilot.py). Stages 1-5 are the same.
  output: rotors
  # Where stage 5 keeps its locked point. "world": the metric position p_ref of the lock (the
  # paper). "vo": the point in the VO frame, mapped to W each tick with the estimate's scale
  # and alignment, so that the vehicle holds over the ground it locked over while the scale
  # estimate still converges (outdoor seed 0, realistic spread, throw 24: the scale went from
  # 1.10 at the lock to 0.96 1.5 s later, and the "world" hold moved 0.25 m over the ground).
  # "vo" by measurement on the tuning seeds (outdoor, --vo own, --vehicle-spread realistic,
  # throws 0-99 of seeds 0, 1, 2): world 91 / 94 / 88, vo 93 / 96 / 90 (7 throws gained, 2 lost,
  # all within a few mm of the 0.3 m hold radius).
  lock_frame: vo
  # 1, the smallest normalised collective sent after launch: 0 means "armed idle, no torque"
  # to the autopilot (world/autopilot.py), and recovery needs torque at idle thrust.
  rates_thrust_min: 0.02
