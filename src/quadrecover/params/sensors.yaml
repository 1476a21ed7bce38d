# Sensor models of the simulated world (src/quadrecover/world/imu.py, rangefinder.py). SI units.
# Each value says where it comes from; "assumption" means no published figure was used.
imu:
  # Hz. The paper runs its IMU attitude estimator at 500 Hz (Sec. II-E); MPU-6000 output
  # rate is configurable up to 8 kHz (gyro) / 1 kHz (accelerometer) (InvenSense MPU-6000
  # datasheet PS-MPU-6000A-00 rev 3.4, Sec. 6.1-6.2).
  rate_hz: 500.0
  # rad/s/sqrt(Hz). Datasheet: gyro rate noise spectral density 0.005 deg/s/sqrt(Hz).
  # White noise per sample: density * sqrt(noise_bandwidth).
  gyro_noise_density: 8.7266e-5
  # rad/s, 1-sigma per axis of the gyro bias at start. Assumption: residual after the
  # autopilot's start-up gyro calibration (datasheet's raw ZRO tolerance is +-20 deg/s),
  # about 0.1 deg/s.
  gyro_bias_std: 1.7e-3
  # rad/s^2/sqrt(Hz), gyro bias random walk. Assumption: typical consumer MEMS gyro.
  gyro_bias_random_walk: 2.0e-5
  # rad/s, full scale. Datasheet: +-2000 deg/s range.
  gyro_range: 34.9066
  # m/s^2/sqrt(Hz). Datasheet: accelerometer noise power spectral density 400 ug/sqrt(Hz)
  # (400e-6 * 9.80665).
  acc_noise_density: 3.9227e-3
  # m/s^2, 1-sigma per axis of the accelerometer bias at start. Assumption: residual after
  # calibration, about 5 mg (datasheet's raw zero-g offset is +-50 mg x/y, +-80 mg z).
  acc_bias_std: 0.05
  # m/s^3/sqrt(Hz), accelerometer bias random walk. Assumption: typical consumer MEMS.
  acc_bias_random_walk: 1.0e-4
  # m/s^2, full scale. Datasheet: +-16 g range (16 * 9.80665).
  acc_range: 156.906
  # rad/s and m/s^2, a fixed part of the biases at switch-on, added to the drawn one (the
  # world's truth only: 0 for a calibrated IMU; params/spread.yaml draws it).
  gyro_bias: [0.0, 0.0, 0.0]
  acc_bias: [0.0, 0.0, 0.0]
  # 1, scale factor per axis, and rad, the sensor axes' rotation from the body axes (rotation
  # vector): the world's truth only (1 and 0: a calibrated, aligned IMU; params/spread.yaml
  # draws them). Datasheet: sensitivity tolerance +-3 %, cross-axis sensitivity +-2 %.
  gyro_scale: [1.0, 1.0, 1.0]
  acc_scale: [1.0, 1.0, 1.0]
  misalignment: [0.0, 0.0, 0.0]
  # m, IMU position r from the centre of mass, body axes. From the real logs
  # (shared/data/real/README.md): a spinning vehicle's IMU reads 2-4 m/s^2 in free fall,
  # which a lever arm of a few cm explains. The README's (-0.01, -0.01, 0.015) is in the
  # source's FRD body frame, i.e. (-0.01, +0.01, -0.015) in our FLU body frame; a least-squares
  # fit on the ballistic phases of LOG00231/LOG00257 confirms that reading (analysis/replay.py).
  # The on-board launch detector's lever arm (estimation.yaml) is the calibrated copy of this.
  lever_arm_B: [-0.01, 0.01, -0.015]
  # Hz, bandwidth B of the white noise, per-sample sigma = density * sqrt(B). The datasheet
  # relates them so: 0.005 deg/s/sqrt(Hz) * sqrt(100 Hz) = its 0.05 deg/s rms "total RMS
  # noise" at 100 Hz bandwidth. Assumption: unfiltered, B = Nyquist = rate_hz / 2, giving
  # sigma = 0.079 deg/s (gyro) and 0.062 m/s^2 (accelerometer) per sample. (The newer IMU of
  # the real logs reads about 0.01 m/s^2 at rest: a quieter chip, not this one.)
  noise_bandwidth: 250.0

rangefinder:
  # Hz. TeraRanger One: up to 1 kHz (TeraRanger One specification sheet). 200 Hz chosen:
  # assumption, enough for the height filter (27)-(28) and cheap to simulate; any rate
  # that divides the physics rate is sampled exactly on time.
  rate_hz: 200.0
  # m. TeraRanger One specification: range 0.2 m to 14 m.
  min_range: 0.2
  max_range: 14.0
  # m, 1-sigma of the distance noise. TeraRanger One specification: accuracy +-2 cm
  # (taken as 1 sigma: conservative).
  noise_std: 0.02
  # m, output resolution. TeraRanger One specification: 0.5 cm.
  resolution: 0.005
  # rad, largest angle between the beam and the ground normal that still returns a
  # reading. Assumption (a narrow beam glancing off the floor returns nothing): 70 deg.
  max_incidence: 1.2217
  # probability per sample of an outlier (uniform in [min_range, max_range]), e.g. sunlight.
  # Assumption: 0 by default; fault scenarios raise it.
  outlier_prob: 0.0
  # probability per sample of a dropout (no reading). Assumption: 0 by default.
  dropout_prob: 0.0
  # m, sensor position from the centre of mass, body axes. Assumption: at the centre of
  # mass (the real one sits a few cm below; the height filter's offset is then zero).
  offset_B: [0.0, 0.0, 0.0]
  # rad, the beam's tilt from body -z as a rotation vector about body x and y: the world's
  # truth only (0: mounted straight; params/spread.yaml draws it).
  mount_tilt: [0.0, 0.0]
