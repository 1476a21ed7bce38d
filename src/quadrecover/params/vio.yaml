# Visual-inertial EKF (VO pose, IMU and range height), in the spirit of MSF [16] (Lynen et
# al., IROS 2013; Weiss et al., ICRA 2012). SI units, angles in rad. Each value names its
# source; "assumption" means no published figure for this exact system was found.
# Std = one standard deviation. Densities are continuous-time (per square root of a hertz);
# a random walk of density s gives std s * sqrt(T) after T seconds.
vio:
  # --- IMU process noise (propagation) ---
  # rad/s/sqrt(Hz). MPU-6000 datasheet: 0.005 deg/s/sqrt(Hz) = 8.7e-5. Inflated about 6x for
  # frame vibration and the chunked covariance step (assumption).
  gyro_noise_density: 5.0e-4
  # m/s^2/sqrt(Hz). MPU-6000 datasheet: 400 ug/sqrt(Hz) = 3.9e-3. Inflated 5x for rotor
  # vibration, which on a small quadrotor dominates the white noise (assumption).
  acc_noise_density: 2.0e-2
  # rad/s^2/sqrt(Hz), gyro bias random walk. Assumption: typical of consumer MEMS gyros
  # (1e-5 .. 1e-4); set at the upper end so the filter keeps tracking thermal drift.
  gyro_bias_random_walk: 1.0e-4
  # m/s^3/sqrt(Hz), accelerometer bias random walk. Assumption: consumer MEMS (1e-4 .. 1e-3).
  acc_bias_random_walk: 1.0e-3
  # 1/sqrt(s), relative random walk of the visual scale (VO scale drift). Assumption: SVO
  # drifts in scale by about 1 % over tens of seconds of hover.
  scale_random_walk: 2.0e-3
  # rad/sqrt(s), random walk of the vision-to-world rotation q_WV (VO rotation drift).
  # Assumption: below 1 deg per minute.
  alignment_rotation_random_walk: 1.0e-3
  # m/sqrt(s), random walk of the vision origin p_WV in the world (VO position drift).
  # Assumption: about 1 cm/sqrt(s), so that the range sensor keeps owning the height.
  alignment_position_random_walk: 1.0e-2

  # --- measurement noise ---
  # m (metric, multiplied by the scale into VO units). Assumption: SVO at 1 m height tracks
  # to about 1 cm frame to frame (Forster et al. ICRA 2014 report mm-to-cm errors).
  vision_position_std: 0.015
  # rad, VO rotation measurement (when the back-end gives one). Assumption: about 1 deg.
  vision_rotation_std: 0.02
  # m, range sensor along body -z. TeraRanger One: about 2 cm accuracy (TeraRanger One datasheet).
  range_std: 0.03

  # --- initial uncertainty at initialize() ---
  # m, horizontal position (the world origin is set by the caller; assumption).
  init_position_xy_std: 0.05
  # m, height from the range/IMU height filter (27)-(28). Assumption: a few cm.
  init_height_std: 0.05
  # m/s, horizontal velocity: unknown in stage 3 (stages 2-3 do not control it, Sec. III-B),
  # learnt from the VO. Simulated indoor throws still drift at up to about 3 m/s when vision
  # initialises; a std below the true speed lets the error leak into the scale (measured).
  init_velocity_xy_std: 3.0
  # m/s, vertical velocity from the height filter. Assumption.
  init_velocity_z_std: 0.1
  # rad, roll/pitch error of the IMU attitude estimator (22)-(26). Fig. 8 of the paper: a few deg.
  init_tilt_std: 0.05
  # rad, heading of the body relative to the VO frame. Assumption (the world heading itself is
  # the gauge, fixed by init_alignment_yaw_std).
  init_yaw_std: 0.1
  # rad/s, gyro bias. MPU-6000 datasheet: zero-rate output +-20 deg/s before calibration;
  # assumption: calibrated on the ground to about 1 deg/s.
  init_gyro_bias_std: 0.02
  # m/s^2, accelerometer bias. MPU-6000 datasheet: +-50 mg zero-g offset (x, y), about 0.5;
  # assumption: calibrated to about 0.15.
  init_acc_bias_std: 0.15
  # 1, relative std of the scale at initialisation. The front-end makes the VO metric from
  # the height filter (scale 1); assumption: good to about 10 % (a few cm at 1 m). Larger
  # values let the weakly observable scale wander more in hover (errors-in-variables).
  init_scale_rel_std: 0.1
  # rad, roll/pitch of the VO frame V relative to gravity. Assumption, as init_tilt_std.
  init_alignment_tilt_std: 0.05
  # rad, yaw of V in W. Gauge: the world heading is defined by the VO frame at
  # initialisation, so this stays tiny (assumption, not zero to keep P positive definite).
  init_alignment_yaw_std: 1.0e-3
  # m, position of the V origin in W. Gauge, as above (horizontal); vertical from the height.
  init_alignment_position_std: 1.0e-3

  # --- pose of the VO-measured frame S in the body (fixed, not estimated) ---
  # The front-end (onboard/vision/frontend.py) reports the body pose itself (it removes the
  # camera lever arm t_BC and rotation R_BC), so S = B. A VO reporting the camera pose would
  # put the camera mount here (params/camera.yaml t_BC and the R_BC of world/camera.py).
  sensor_position_B: [0.0, 0.0, 0.0]  # m, p_BS (frontend.py convention)
  sensor_rotation_BS: [1.0, 0.0, 0.0, 0.0]  # [w, x, y, z], q_BS (frontend.py convention)

  # --- gating (Mahalanobis distance squared against chi-square quantiles, p = 0.999) ---
  gate_chi2_position: 16.27  # 1, chi-square 3 dof, p = 0.999 (tables)
  gate_chi2_pose: 22.46  # 1, chi-square 6 dof, p = 0.999 (tables)
  gate_chi2_range: 10.83  # 1, chi-square 1 dof, p = 0.999 (tables)
  min_features: 20  # 1, VO measurements tracking fewer features are dropped (assumption)

  # --- range sensor ---
  range_min: 0.2  # m, TeraRanger One minimum distance (TeraRanger One datasheet: 0.2-14 m)
  range_max: 14.0  # m, TeraRanger One maximum distance (same datasheet)
  range_max_tilt: 0.5  # rad, no height update beyond this tilt (about 29 deg; assumption: beam leaves flat ground model)
  range_min_period: 0.05  # s, range samples closer than this in time are skipped (20 Hz height updates; assumption: the
  # range/IMU height filter (27)-(28) uses every sample, the EKF needs only the low-frequency height)

  # --- timing ---
  buffer_length: 256  # 1, IMU states kept for delayed updates (0.5 s at 500 Hz; assumption)
  covariance_steps: 10  # 1, IMU samples merged into one covariance step (20 ms at 500 Hz; assumption: first-order
  # transition with the exact rotation block and the mid-step attitude stays accurate at this length)
  fusion_lag: 0.06  # s, range updates wait this long for older camera frames (> camera latency; assumption)
  max_imu_dt: 0.05  # s, a larger gap between IMU samples is logged as an event (assumption)

  # --- divergence detection ---
  max_rejected_in_row: 10  # 1, consecutive gated-out VO measurements (0.2 s at 50 Hz; assumption)
  max_position_std: 1.0  # m, largest admissible position std on any axis (assumption; above the initial 0.05)
  max_velocity_std: 5.0  # m/s, largest admissible velocity std on any axis (assumption; above the initial 3.0)
  vision_timeout: 0.5  # s, no accepted VO measurement for this long means diverged (assumption)
  # m/s, `ready` once the velocity std given the scale (see VisualInertialEkf.converged) first
  # falls below this after initialisation (latched). The hover tests (test_vio.py) ask for velocity
  # errors below 0.1 m/s, and the tilt/bias transient after initialisation peaks while the
  # std is still near 0.1. Assumption, from the tests.
  ready_velocity_std: 0.08
  # true: the std above is the velocity std given the scale (ready while still moving fast, the
  # metric velocity then uncertain by |v| times the scale's relative std); false: the full std
  ready_given_scale: true
  scale_ratio_bound: 3.0
  # a VO measurement of a new front-end session (the VO re-initialised: new V frame, new
  # scale) re-aligns V and the scale, keeping p, v, q and the biases (design choice)
  auto_realign: true  # 1, the scale must stay within [1/r, r] times its initial value (assumption)
