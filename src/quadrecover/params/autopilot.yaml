# The flight controller between a companion computer and the motors (world/autopilot.py):
# what turns the stack's `rates_thrust` output (body-rate setpoint, normalised collective)
# into rotor thrusts, as a PX4 or ArduPilot autopilot does in offboard / GUIDED_NOGPS. It is
# part of the world: the firmware with the settings its user configured, not the stack.
# SI units.
autopilot:
  # Rate PID in angular acceleration, then times the configured inertia: a torque. PX4's
  # defaults (MC_ROLLRATE_P 0.15, _I 0.2, _D 0.003 in normalised torque per rad/s; PX4
  # v1.14 parameter reference) on this vehicle, whose full normalised roll torque is about
  # 4 x 0.124 m x (2.35 - 0.12) N / 2 = 0.55 N m over J_x = 2.5e-3 kg m^2, are about
  # P 33 1/s, I 44 1/s^2, D 0.66. P here is the stack's own rate gain (control.yaml p_pq,
  # 30 1/s, tuned with the 30 ms motor lag); the D and I terms as PX4's, scaled as above.
  p: [30.0, 30.0, 5.0]        # 1/s, roll, pitch, yaw (yaw: MC_YAWRATE_P 0.2 ~ the stack's 5 1/s)
  i: [44.0, 44.0, 10.0]       # 1/s^2
  d: [0.66, 0.66, 0.0]        # 1 (s · 1/s), on the measured rate, low-passed
  i_max: [30.0, 30.0, 10.0]   # rad/s^2, integrator limit (MC_RR_INT_LIM 0.3 normalised, scaled)
  d_cutoff_hz: 30.0           # Hz, low-pass of the D term's rate derivative (IMU_DGYRO_CUTOFF 30)
  # The vehicle as its user configured it (geometry and thrust range of the mixer): the
  # nominal params/vehicle.yaml values, not the world's truth.
  inertia: [2.5e-3, 2.8e-3, 4.6e-3]  # kg m^2
  arm_length: 0.175           # m
  kappa: 0.016                # m, yaw torque per thrust
  thrust_min: 0.12            # N per rotor at output 0 (armed idle)
  thrust_max: 2.35            # N per rotor at output 1 (linear thrust curve, THR_MDL_FAC = 0)
