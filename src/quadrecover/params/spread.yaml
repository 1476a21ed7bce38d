# How far a real vehicle and its sensors are from the nominal ones (params/vehicle.yaml,
# sensors.yaml, world.yaml, sim.yaml): `--vehicle-spread realistic` draws, per throw and
# deterministically from the throw's seed, a true world from these lines. The on-board stack
# never sees a draw: it keeps its belief (params/ and its --set overrides).
#
# Each line: key (a dotted key of the world's parameters, as --world-set takes them), how
# the draw is applied (scale: nominal times the draw; set: the draw; add: nominal plus the
# draw; horizontal: a horizontal vector of the drawn size at a uniform random azimuth),
# dist ([uniform, lo, hi] or [normal, mean, std]), per_axis (vectors: one draw per entry, or
# one for all), envelopes (where it applies; default both) and why.
realistic:
  - key: vehicle.mass
    how: scale
    dist: [uniform, 0.8, 1.2]
    why: "payload (a camera or a guard more or less) and battery variants of the same frame"
  - key: vehicle.inertia
    how: scale
    dist: [uniform, 0.7, 1.3]
    per_axis: true
    why: "inertias of small quadrotors are rarely identified better than 30 % (bifilar pendulum or CAD)"
  - key: vehicle.com_offset
    how: set
    dist: [uniform, -0.015, 0.015]
    per_axis: true
    why: "battery and payload placement move the centre of mass by a centimetre or so (z is drawn too but only x, y act)"
  - key: vehicle.thrust_gain
    how: scale
    dist: [uniform, 0.8, 1.1]
    why: "battery state of charge, collective; thrust is roughly proportional to the voltage squared, a cell from 4.2 V to 3.7 V gives about 0.78"
  - key: vehicle.thrust_gain
    how: scale
    dist: [normal, 1.0, 0.03]
    per_axis: true
    why: "rotor-to-rotor spread of motors and propellers of one type, a few per cent"
  - key: vehicle.kappa
    how: scale
    dist: [uniform, 0.8, 1.2]
    why: "the yaw-torque coefficient depends on the propeller and is seldom measured"
  - key: vehicle.motor_time_constant
    how: set
    dist: [uniform, 0.015, 0.06]
    why: "s, small brushless motors with their ESCs, 15 to 60 ms (geared ones are slower)"
  - key: vehicle.rotor_drag
    how: scale
    dist: [uniform, 0.5, 2.0]
    why: "rotor drag coefficients identified for small quadrotors differ by a factor of two"
  - key: imu.gyro_bias
    how: set
    dist: [uniform, -0.05, 0.05]
    per_axis: true
    why: "rad/s at switch-on, about 3 deg/s; the MPU-6000 datasheet allows +-20 deg/s before calibration"
  - key: imu.acc_bias
    how: set
    dist: [uniform, -0.2, 0.2]
    per_axis: true
    why: "m/s^2; the MPU-6000 datasheet's zero-g offset is +-50 mg (x, y) and +-80 mg (z) before calibration"
  - key: imu.lever_arm_B
    how: add
    dist: [uniform, -0.01, 0.01]
    per_axis: true
    why: "m around the calibrated lever arm (estimation.yaml keeps the calibrated one)"
  - key: rangefinder.offset_B
    how: add
    dist: [uniform, -0.02, 0.02]
    per_axis: true
    why: "m, mounting of the range sensor"
  - key: link.latency
    how: set
    dist: [uniform, 0.001, 0.010]
    why: "s, UART link and the autopilot's loop between the command and the motors"
  - key: wind.mean_W
    how: horizontal
    dist: [uniform, 0.0, 3.0]
    envelopes: [outdoor]
    why: "m/s, a steady breeze outdoors (indoor: none)"
  - key: wind.gust_W
    how: horizontal
    dist: [uniform, 0.0, 2.0]
    envelopes: [outdoor]
    why: "m/s, peak of a (1 - cos) gust on top of it"
  - key: wind.gust_start
    how: set
    dist: [uniform, 0.0, 6.0]
    envelopes: [outdoor]
    why: "s after the start of the run (the release is at 1-2 s)"
  - key: wind.gust_duration
    how: set
    dist: [uniform, 0.5, 3.0]
    envelopes: [outdoor]
    why: "s, length of the gust"
  # (lines below were added after the ones above: appended, so that every earlier draw of a
  # throw stays what it was)
  - key: imu.gyro_scale
    how: set
    dist: [uniform, 0.98, 1.02]
    per_axis: true
    why: "1, per axis; the MPU-6000 datasheet's sensitivity tolerance is +-3 % before calibration"
  - key: imu.acc_scale
    how: set
    dist: [uniform, 0.98, 1.02]
    per_axis: true
    why: "1, per axis; the datasheet's initial calibration tolerance is +-3 %"
  - key: imu.misalignment
    how: set
    dist: [uniform, -0.02, 0.02]
    per_axis: true
    why: "rad, IMU-to-body rotation vector: a board mounted 1 deg or so off, and the chip's cross-axis sensitivity (+-2 %); up to 2 deg in all"
  - key: rangefinder.mount_tilt
    how: set
    dist: [uniform, -0.025, 0.025]
    per_axis: true
    why: "rad, the range sensor's beam off body -z about x and y: up to 2 deg"
  - key: camera.mount_rotation
    how: set
    dist: [uniform, -0.02, 0.02]
    per_axis: true
    why: "rad, rotation vector of the camera's true mount from its calibrated one, camera axes: up to 2 deg (an extrinsic calibration off, or a bent mount)"
  - key: camera.t_BC
    how: add
    dist: [uniform, -0.01, 0.01]
    per_axis: true
    why: "m around the calibrated optical centre (vision.yaml keeps the calibrated one)"
  - key: camera.fx
    how: scale
    dist: [uniform, 0.99, 1.01]
    why: "focal length within 1 % of its calibration (a typical intrinsic calibration's residual)"
  - key: camera.fy
    how: scale
    dist: [uniform, 0.99, 1.01]
    why: "the same, for fy"
  - key: camera.cx
    how: add
    dist: [uniform, -3.0, 3.0]
    why: "px, principal point within 3 px of its calibration"
  - key: camera.cy
    how: add
    dist: [uniform, -3.0, 3.0]
    why: "px, the same, for cy"
  - key: ground.slope_deg
    how: set
    dist: [uniform, 0.0, 5.0]
    envelopes: [outdoor]
    why: "deg, a field or a lawn is rarely level; up to 5 deg (an assumption of issue 15; indoor: a level floor)"
  - key: ground.slope_azimuth_deg
    how: set
    dist: [uniform, -180.0, 180.0]
    envelopes: [outdoor]
    why: "deg, the direction it falls towards"
  - key: hand.ground_rest
    how: set
    dist: [uniform, 1.0, 3.0]
    why: "s on the ground where it was switched on before the hand picks it up (real vehicles are switched on on the ground, and their autopilots calibrate the gyro then; LOG00231 rests 5.5 s). Short rests are the hard case for the bias estimate"
