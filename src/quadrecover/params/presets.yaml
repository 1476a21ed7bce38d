# Named sets of on-board configuration overrides (dotted keys of estimation.yaml, control.yaml
# and mission.yaml, as --set takes them). `--preset NAME` applies one before any --set.
#
# paper: Faessler et al. 2015 exactly as written: every behaviour beyond the paper (README,
# "Beyond the paper") switched back. Values the paper does not give (gains, noise levels,
# thresholds of sensor validity) stay the defaults.
paper:
  attitude.k_corr_flight: 0.003            # the same k_corr in flight as in the hand, (25)
  attitude.bias_gain: 0.0                  # no gyro-bias estimate: (22) integrates the raw rate
  attitude.bias_gain_motion: 0.0           # nor one learned from the corrections
  attitude.gyro_interval_mean: false       # (22) with the current sample
  attitude.acc_lowpass_hz: 0.0             # the raw accelerometer in (23)-(26)
  attitude.outlier_angle: 3.141592653589793  # every gated sample corrects, none is an outlier
  launch.lever_arm_compensation: false     # (29) on the raw specific force
  launch.fast_window: 0.0                  # (29) alone, its 50 ms window
  launch.lever_arm_uncertainty: 0.0        # no tumbling test
  control.position.d_z_quadratic: 0.0      # (8) without the stage-2 braking term
  control.position.i_xy: 0.0               # (8) without the stage 4-5 integral
  control.position.i_z: 0.0                # (8) without the stage 3-5 height integral
  control.rates.d_pq: 0.0                  # (21) without the damping on the angular acceleration
  control.rates.p_pq: 30.0                 # and its gain as tuned without it
  control.thrust.stage1_thrust: paper      # c = g in stage 1 (Sec. III-B 1)
  control.thrust.c_max_recovery: 20.0      # the same collective limit in every stage (c_max)
  control.thrust_adaptation.enabled: false # the collective from the believed mass
  control.allocation.collective_from_yaw: false  # one common shift of the rotors on saturation
  supervisor.height_settle_time: 0.0       # 2->3 on |z_dot| alone (Sec. III-B 2)
  supervisor.fallback_tilt: 3.141592653589793  # no tilt fall-back from stages 2-5
  stack.height_init_velocity: zero         # the height filter starts with z_dot = 0
  stack.min_reference_height: 0.0          # the stage-3 reference is the current height
  stack.spin_lead_time: 0.0                # the cascade of (10)-(21) without the rate lead
  stack.attitude_prediction_time: 0.0      # the laws act on the current attitude
  stack.parallax_accel: 0.0                # stage 3 relies on the throw's drift for parallax
  stack.lock_frame: world                  # stage 5 holds the metric position of the lock
