# The ArduPilot Throw-mode baseline (onboard/baselines/ardupilot_throw.py). Values follow
# ArduCopter's mode_throw.cpp (ArduPilot master, read 2026) unless marked "assumption".
ardupilot_throw:
  # "upward" (THROW_TYPE = 0, the default) or "drop" (THROW_TYPE = 1): which sign of vertical
  # velocity counts as "changing height".
  throw_type: upward
  # m/s, THROW_HIGH_SPEED: 500 cm/s counts as "high speed".
  high_speed: 5.0
  # m/s, THROW_VERTICAL_SPEED: 50 cm/s up (upward throw) or down (drop) is "changing height".
  vertical_speed: 0.5
  # fraction of g: earth-frame specific force along up below 0.25 g counts as free fall.
  free_fall_acc: 0.25
  # fraction of g: |accelerometer| below 1 g means the throw action is over.
  no_throw_acc: 1.0
  # s, window after a possible throw in which the fall must be confirmed (500 ms in the source).
  confirm_window: 0.5
  # m/s, vertical-velocity drop that confirms the throw within the window (250 cm/s).
  confirm_delta_v: 2.5
  # s, spool-up from ground idle to unlimited throttle: ArduPilot's MOT_SPOOL_TIME default 0.5 s.
  spool_time: 0.5
  # fraction of the maximum collective thrust 4 f_max / m during uprighting (50 % throttle,
  # no angle boost, "to maximise righting moment").
  upright_throttle: 0.5
  # rad, uprighted when the tilt is below 30 deg (rotation matrix c.z > 0.866).
  upright_tilt: 0.5235987755982988
  # m/s^2, deceleration of the height target's climb rate to zero in HgtStabilise/PosHold
  # (set_pos_target_U_from_climb_rate(0) with the mode's BRAKE_MODE_DECEL_RATE, 750 cm/s/s).
  # THROW_ALT_ASCEND/DESCEND (extra height) are not modelled: 0, hold where the fall is stopped.
  brake_decel: 7.5
  # m, "height achieved" when within 50 cm of the demanded height.
  height_window: 0.5
  # Velocity estimate for detection (ArduPilot uses its EKF with GPS; none here): the IMU's
  # world-frame acceleration is integrated and, while the IMU looks still (|‖a‖ − g| below
  # zupt_acc and |ω| below zupt_rate), pulled to zero with rate zupt_gain. Assumption.
  zupt_acc: 0.5  # m/s^2
  zupt_rate: 0.5  # rad/s
  zupt_gain: 20.0  # 1/s
