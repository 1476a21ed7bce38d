# The vehicle: a quadrotor like the paper's (Sec. IV-A): Parrot AR.Drone 2.0 frame, motors,
# gears and propellers, PX4FMU autopilot, Odroid-U3, mvBlueFOX camera, TeraRanger One,
# 1350 mAh LiPo, about 10 min flight. SI units. Each value says where it comes from;
# "assumption" means no published figure for this exact vehicle was found.
vehicle:
  # kg. Parrot's specification: AR.Drone 2.0 weighs 380 g (outdoor hull) / 420 g (indoor
  # hull). The paper's build swaps the electronics and adds Odroid, camera and range
  # sensor; the project requires below 450 g. 0.43 kg is an assumption within that bound.
  mass: 0.43
  # kg m². Assumption: order of magnitude of identified AR.Drone inertias in the literature
  # (a few 1e-3 on x/y, about twice that on z); z > x + y would be unphysical, and it is not.
  inertia: [2.5e-3, 2.8e-3, 4.6e-3]
  # m, centre of mass to rotor axis. Assumption: AR.Drone 2.0 motor-to-motor diagonal is
  # about 0.35 m, so about 0.175 m.
  arm_length: 0.175
  # m, rotor drag torque per unit thrust. Assumption: typical of small fixed-pitch
  # propellers (0.01-0.02 m).
  kappa: 0.016
  # N per rotor. Assumption: idle thrust that keeps the rotors spinning, about 6 % of max.
  thrust_min: 0.12
  # N per rotor. Assumption: thrust-to-weight about 2.2 (4 x 2.35 N against 4.22 N weight),
  # enough for the paper's outdoor throws; the AR.Drone's geared motors are not strong.
  thrust_max: 2.35
  # s, first-order motor lag. Assumption: geared brushless motors of this size, 20-50 ms.
  motor_time_constant: 0.03
  # kg/s, linear rotor drag on the in-plane body velocity. Assumption: mass-normalised
  # about 0.3-0.4 1/s, the range identified for small quadrotors with rotor drag.
  rotor_drag: [0.15, 0.15]
  # kg/s, drag along body z. Assumption: small.
  vertical_drag: 0.03
  # The world's truth only; the stack's belief (its allocation) assumes these nominal values.
  # Thrust per command of each rotor, as a factor of the commanded thrust (1 = as built):
  # battery state of charge (thrust roughly as voltage squared) and rotor wear change it;
  # params/spread.yaml draws it.
  thrust_gain: [1.0, 1.0, 1.0, 1.0]
  # m, centre of mass relative to the rotors' centre, body axes (0 = symmetric build). Its
  # x and y give the thrust a moment about the centre of mass; z is not modelled further.
  com_offset: [0.0, 0.0, 0.0]
