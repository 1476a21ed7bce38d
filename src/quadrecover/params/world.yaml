# The simulated world around the vehicle (src/quadrecover/world/): ground, wind, the hand.
# SI units. Each value says where it comes from; "assumption" where nothing was published.
ground:
  # m, height of the centre of mass above the floor when the vehicle stands on it.
  # Assumption: AR.Drone-like frame with short legs.
  contact_height: 0.05
  # 1/s, decay rate of horizontal velocity while touching the ground. Assumption: stops
  # a sliding vehicle within about 0.2 s.
  friction_rate: 20.0
  # 1/s, decay rate of body rates while touching the ground. Assumption, as above.
  spin_damping_rate: 20.0
  # deg, the ground's angle from level (a plane through the world origin; the camera, the
  # range sensor and the contact all see it), in [0, 30]. Level by default, like the paper's
  # experiments; the realistic spread draws up to 5 deg outdoors (spread.yaml).
  slope_deg: 0.0
  # deg, the direction the ground falls towards, from world x towards y.
  slope_azimuth_deg: 0.0

wind:
  # m/s, constant wind in world axes. Assumption: calm by default.
  mean_W: [0.0, 0.0, 0.0]
  # m/s, peak of a (1 - cos) gust added to the mean. Assumption: none by default.
  gust_W: [0.0, 0.0, 0.0]
  # s, when the gust starts, and how long it lasts.
  gust_start: 0.0
  gust_duration: 1.0

hand:
  # Physiological hand tremor (8-12 Hz band) while the vehicle is held. Assumption, checked
  # against the real hand-throw log (shared/data/real/LOG00231.csv, held 5.6-7.0 s): there the
  # accelerometer norm varies with std 0.8-0.9 m/s^2; these values give 0.76 m/s^2 with
  # body rates of 0.15 rad/s on average (the log's hand also moved: 0.8-1.3 rad/s; kept lower
  # here so that the attitude estimator's 0.5 rad/s gate of Sec. II-E opens while held).
  tremor_freqs: [8.3, 9.7, 11.9]  # Hz, one sinusoid each, random phase per axis
  tremor_pos_amp: 1.5e-4  # m, amplitude of each sinusoid per axis
  tremor_rot_amp: 1.0e-3  # rad, amplitude of each sinusoid per axis
  # Slow sway of the arm while held (about 0.3-1.5 Hz). Assumption.
  sway_freqs: [0.37, 0.83, 1.41]  # Hz
  sway_pos_amp: 2.0e-3  # m
  sway_rot_amp: 5.0e-3  # rad
  # s, tremor and sway fade out (smoothly, zero slope) before the push starts.
  fade_duration: 0.1
  # Walking while carrying (handling scenario). Assumption: typical gait.
  step_freq: 1.8  # Hz, vertical bob at step frequency
  bob_amp: 0.015  # m, vertical bob amplitude
  # s, a throw first rests on the ground where it was switched on, then the hand picks it up
  # (0: the throw starts held, as in the paper's description). Real vehicles are switched on
  # on the ground and their autopilots calibrate the gyro then (both real logs of
  # shared/data/real rest on the floor first, LOG00231 for 5.5 s); the realistic spread
  # draws it (spread.yaml).
  ground_rest: 0.0
  # s, the pickup from the ground to the hold pose (min-jerk). Assumption: a lift of about
  # 1.5 m in 2 s peaks at 5.8 x 1.5 / 2^2 = 2.2 m/s^2, what a person does carrying something.
  pickup_duration: 2.0
