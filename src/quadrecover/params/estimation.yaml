# On-board estimators (paper Sec. II-E, II-F) and launch detection (Sec. III-A).
# SI units (rad, s, m). Each value names its source; "assumption" means the paper gives none.
attitude:
  # 1, fraction of the tilt error beta corrected per gated accelerometer sample, (25).
  # Assumption (the paper only says k_corr < 1), chosen on the real logs of data/real
  # (quadrecover replay): at 500 Hz, 0.003 is a time constant of about 0.7 s of gated
  # samples. Larger gains follow the accelerations that pass the gate (hand motion,
  # horizontal translation: | |a| - g | < 1 holds for horizontal accelerations up to
  # 4.5 m/s^2, 25 deg off vertical); smaller ones let the gyro drift. Tilt RMSE (deg) on
  # LOG00231 / BROAD 02 / BROAD 07 with the other defaults below: k 0.01: 2.2 / 0.8 / 1.3,
  # k 0.003: 1.2 / 0.9 / 0.8. The first gated sample levels the estimate fully (k = 1).
  k_corr: 0.003
  # 1, k_corr after launch (beyond the paper; equal to k_corr gives the paper's filter). In
  # free flight the accelerometer reads thrust plus rotor drag: a vehicle drifting at a few
  # m/s in stage 3 reads its drag as tilt, which passes the gate (| |a| - g | < 1) and pulls
  # the estimate off by up to 15 deg (outdoor throws, measured: README). The paper relies on
  # near-hover, where this is small. Assumption: a tenth of k_corr (time constant ~7 s),
  # enough against gyro drift of the 0.1 deg/s residual bias over a flight of seconds.
  k_corr_flight: 0.0003
  # rad/s, correct only when |omega| is below this. Paper, Sec. II-E.
  omega_max: 0.5
  # m/s^2, correct only when | |a| - g | is below this. Paper, Sec. II-E.
  acc_tolerance: 1.0
  # m/s^2. Paper, Sec. II-B.
  g: 9.81
  # Hold the mean of the two gyro samples bounding a step in (22) (each sample is the rate
  # at its own time stamp; exact for a constant rate either way). Assumption; false uses the
  # current sample only, as (22) is written.
  gyro_interval_mean: true
  # s, steps longer than this are counted as data gaps (still integrated). Assumption:
  # 10 periods at 500 Hz.
  dt_max: 0.02
  # 1, per-sample gain of the rest gyro-bias estimate (beyond the paper; 0 = off, the
  # paper's filter). The real gyros have uncorrected biases of 1-8 mrad/s (data/real
  # README); uncorrected they drift the tilt by up to 0.5 deg/s whenever the gate is shut.
  # Assumption: 0.002 per sample, a time constant of 1 s at 500 Hz of rest samples.
  bias_gain: 0.002
  # rad/s per rad, the bias learned from the corrections while handled (beyond the paper; 0 =
  # off): each gated correction before launch moves it by -bias_gain_motion x beta x h
  # (Mahony's integral term). Why: motor vibration shuts the steady rest gate, and the bias is
  # then never learned. Tuned on the real logs of data/real with 120 Hz vibration of 3 m/s^2
  # and 0.05 rad/s added over the whole log (analysis/perturb.py, seed 0; tilt RMSE in deg,
  # BROAD 02 / 07 movement, LOG00231 after release): 0 gives 3.57 / 7.17 / 1.19, 1e-4 gives
  # 0.99 / 1.14 / 1.20 (VQF 0.46 / 0.87 / 1.44); unmodified logs 0.95 / 0.83 / 1.20 ->
  # 0.61 / 0.91 / 1.23. 3e-5 is too slow (1.52 / 3.87), 3e-4 too nervous (unmodified 07: 1.67).
  # Seeds 1-4 of the vibration check it (tests/replay/test_vibration_taps.py). With k_corr
  # 0.003 the loop's slow pole is ~30 s at 500 Hz: it learns over a minute of handling.
  bias_gain_motion: 1.0e-4
  # rad/s and m/s^2, rest gates of the bias estimate: raw |w| below 0.02 rad/s (about 14
  # sigma of the MPU-6000 gyro noise at 500 Hz: 0.005 deg/s/sqrt(Hz) x sqrt(250 Hz)) and
  # | |a| - g | below 2 % of g. Assumption; a slow rotation below 0.02 rad/s leaks into
  # the bias, so the gate is kept tight.
  rest_omega_max: 0.02
  rest_acc_tolerance: 0.2
  # What "at rest" means for the bias estimate (beyond the paper). "raw": the raw rate below
  # rest_omega_max, which a switch-on bias larger than 0.02 rad/s never passes (a real log
  # with 0.05 rad/s added to each axis never learned its bias). "steady": each raw rate within
  # rest_omega_max of its own low-pass, and the low-passed accelerometer steady (below) with
  # its norm within acc_tolerance of g (rest_acc_tolerance, 0.2, is tighter than the
  # realistic spread's uncalibrated accelerometer: up to 0.35 m/s^2 off at rest), for
  # rest_samples samples in a row; the first such rest sets the bias to the rate's low-pass. PX4 and ArduPilot calibrate the
  # gyro at boot in the same sense: still, whatever the offset.
  rest_gate: steady
  # s, time constants of the steady gate's low-passes: rest_tau for the gyro's mean and the
  # accelerometer's, rest_tau_fast for a faster accelerometer low-pass. Assumption.
  rest_tau: 0.5
  rest_tau_fast: 0.1
  # m/s^2: the two accelerometer low-passes within this of each other. A rotation that tilts
  # the vehicle at w separates them by g w (rest_tau - rest_tau_fast) = 3.9 w, by 2.1 w at
  # the end of the first rest_samples: rotations above about 0.025 rad/s fail the gate.
  # Assumption: 0.05 m/s^2, 4.5 sigma of the norm of the 0.1 s low-passed MPU-6000 noise
  # (0.004 m/s^2/sqrt(Hz) over 2.5 Hz: 0.0062 per axis).
  rest_acc_steadiness: 0.05
  # rad/s, largest plausible switch-on bias: the MPU-6000 datasheet's zero-rate output
  # tolerance, +-20 deg/s.
  rest_bias_max: 0.35
  # consecutive steady samples before the bias is learned: 0.5 s at 500 Hz (one rest_tau,
  # so that the low-passes have settled). Assumption.
  rest_samples: 250
  # Hz, first-order low-pass of the accelerometer before the gate and (23)-(26); 0 = off.
  # The paper's PX4FMU read an MPU-6000 whose driver low-passes the accelerometer (digital
  # low-pass filter of the chip plus a software filter, a few tens of Hz); raw samples with
  # motor vibration (5-7 m/s^2 per axis in the real logs) would pass the norm gate on
  # random directions. Assumption: 20 Hz (lag 8 ms, 0.2 deg at the 0.5 rad/s gate).
  acc_lowpass_hz: 20.0
  # rad (20 deg): once initialised, a gated sample whose direction is further than this from
  # the estimate is an outlier and not used (beyond the paper). A violently shaken IMU (BROAD
  # trial 15, 53 m/s^2) passes the norm gate on wild directions; a real attitude error of
  # the estimate shows on every gated sample. Assumption: 20 deg is 10x the tilt error the
  # estimator keeps on the real logs.
  outlier_angle: 0.349
  # consecutive outliers after which the estimate is re-levelled on the accelerometer
  # (k = 1): 0.2 s of gated samples at 500 Hz. Assumption.
  outlier_reinit_samples: 100
height:
  # m/s^2, sigma_a of the vertical-acceleration error the fixed gain is designed for
  # (vibration, tilt error, drag not modelled). Assumption.
  acc_noise_std: 1.0
  # m, sigma_r of the range reading. TeraRanger One: about 2 cm accuracy (TeraRanger One datasheet).
  range_noise_std: 0.02
  # s, period of the range updates: 200 Hz, the simulated range sensor's default rate
  # (world/sensor.py). The TeraRanger One runs up to 1 kHz.
  range_period: 0.005
  # m, TeraRanger One range 0.2-14 m (datasheet).
  range_min: 0.2
  range_max: 14.0
  # rad (30 deg), readings at larger tilt are not used. Assumption: the narrow beam then
  # hits the ground far from below the vehicle, and at the 20 deg stage-1 exit it is usable.
  max_tilt: 0.5236
  # m, a reading further than this from the prediction is an outlier. Assumption: 25 sigma
  # of the steady-state innovation; a 6 m/s throw moves 3 cm in one 5 ms range period.
  innovation_gate: 0.5
  # outliers in a row before the height is re-initialised on the reading (the ground
  # moved, e.g. off a table): 0.1 s at 200 Hz. Assumption.
  max_consecutive_rejections: 20
  # s, longest prediction step, longer steps are clamped. Assumption: 10 IMU periods.
  dt_max: 0.02
launch:
  # s, averaging window of ||a||_mean. Paper, Sec. III-A (50 ms).
  window: 0.05
  # m/s^2, t_launch. Paper, Sec. III-A.
  t_launch: 2.0
  # m/s^2, mass-normalised idle thrust |c_idle| of (29). The on-board stack replaces this with
  # its vehicle's own value (VehicleParams.c_idle); this default is that value for
  # 4 x thrust_min / mass of
  # params/vehicle.yaml = 4 x 0.12 N / 0.43 kg. The real logs of data/real use 0 (motors
  # off at release); `quadrecover replay` sets it with --c-idle.
  c_idle: 1.116
  # 1, the valid samples must span this fraction of the window before the detector may
  # fire (start-up, data gaps). Assumption.
  min_coverage: 0.9
  # Subtract the IMU lever-arm term w_dot x r + w x (w x r) before the norm (beyond the
  # paper, found by replaying the real logs of data/real). The paper's (29) as written is false.
  lever_arm_compensation: true
  # m, IMU position from the centre of mass, body FLU. The real INDIflight quadrotor of
  # data/real: the source repository's analysis uses (-0.01, -0.01, 0.015) in its FRD body
  # frame, i.e. (-0.01, +0.01, -0.015) in FLU. A least-squares fit on the ballistic phase of
  # LOG00231 gives (-0.004, 0.018, -0.017) and of LOG00257 (-0.017, 0.014, -0.016), which
  # confirms the FRD reading (analysis/replay.py, estimate_lever_arm). Assumption for the
  # simulated vehicle: the same 2 cm offset.
  lever_arm: [-0.01, 0.01, -0.015]
  # s, a step longer than this resets the gyro finite difference. Assumption: 10 periods.
  dt_max: 0.02
  # s and m/s^2: a second window, fast_window, fires when its mean is below |c_idle| +
  # fast_t_launch, whichever of it and (29) comes first (beyond the paper; fast_window 0 = the
  # paper). (29) fires ~45 ms after release, and in the tightest throws the rotors are needed
  # sooner. The threshold keeps the margin (29) has on the real hand-held logs of data/real:
  # the lowest window mean of BROAD trial 07 (fast hand rotations, up to 25 rad/s) is 2.52 /
  # 2.36 m/s^2 over 50 ms (as written / compensated: 0.52 / 0.36 above t_launch) and 1.56 /
  # 1.60 over 25 ms (0.31 / 0.35 above fast_t_launch). BROAD 15 (hand shaken at up to 53
  # m/s^2) reaches 0.4 m/s^2: neither test can tell that from a throw. LOG00231's handling
  # stays above 7.1 m/s^2. Simulated (outdoor, vo none, 6 s; seed 0 500 / seed 1 300 / seed 2
  # 300 throws): detected 20-27 ms after release instead of 38-46 ms; recovered 493 / 297 /
  # 294 against 489 / 296 / 292 with (29) alone, and every throw lost with the short window
  # was lost without it; throws 0-99 of seeds 3-9: 695 against 695 (seed 4 loses one, saves
  # one). 20 ms / 1.5 also gave 493 on seed 0 but fires on BROAD 07. Tuned.
  fast_window: 0.025
  fast_t_launch: 1.25
  # m, m/s^2 and rad/s^2: the tumbling test (beyond the paper; lever_arm_uncertainty 0 = off).
  # (29)'s window mean may also fire below its threshold widened by
  # min(lever_arm_uncertainty x mean |w|^2, tumble_widen_max) while the mean of
  # |w_dot - w_dot_Euler| (torque-free (4) on the believed inertia) stays below
  # tumble_torque_free_max. Why: the compensation above is only as good as r, and the centre of
  # mass (+-15 mm, battery placement) and the IMU mounting (+-10 mm) are not known better; in a
  # 13 rad/s tumble 2 cm of error leave 3-4 m/s^2. 0.025 m is that error across two axes.
  # Tuned on the re-flown first 0.6 s of outdoor throws 0-99 of seeds 0, 1 and 2 with
  # --vehicle-spread realistic (300 throws): never detected 13 -> 3, detected more than 100 ms
  # after release 27 -> 4, none fired before release; 40 rad/s^2 gave 2 and 2. Margin on the
  # real hand-held logs of data/real: in BROAD 07 (hand rotations up to 25 rad/s) every
  # window the widening would let through has a mean |w_dot - w_dot_Euler| of 40.5 rad/s^2 or
  # more (this test never fires there; 30 leaves 26 %); BROAD 02 and LOG00231's handling stay
  # 5.2 m/s^2 or more above the widened threshold. Tuned.
  lever_arm_uncertainty: 0.025
  tumble_widen_max: 3.0
  tumble_torque_free_max: 30.0
