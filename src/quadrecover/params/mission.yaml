# Ground-station commands the on-board stack accepts (messages.FlipCommand, MoveCommand).
# Not in the paper, whose vehicle only recovers: a commanded aggressive flip that loses vision,
# and flying over a textureless patch, to make vision fail on purpose. SI units (m, s, rad).
flip:
  # s, full-thrust climb with the attitude held level before rotating, to gain the height the
  # flip loses. Assumption; ArduPilot's FLIP mode also climbs first (copter flip.cpp: "Start").
  climb_time: 0.3
  # rad/s, commanded rate about the flip axis. ArduPilot's FLIP mode rotates at 400 deg/s
  # (7 rad/s); "aggressive" here: 12 rad/s (690 deg/s), well inside the 2000 deg/s gyro range.
  rate: 12.0
  # rad, rotation after which the flip hands over to recovery stage 1 (2 pi - 0.5: the last
  # 30 degrees are stage 1's job). Assumption.
  angle: 5.783
  # m/s^2, collective while rotating, times max(0, cos tilt): no thrust towards the ground.
  # Assumption: g, what stage 1 flies with.
  thrust: 9.81
  # s, longest flip before handing over regardless of the angle reached. Assumption.
  max_duration: 1.5
move:
  max_distance: 20.0  # m, longest shift of the locked position one command may ask. Assumption.
  speed: 1.0  # m/s, speed of the sliding reference. Assumption: a gentle indoor speed.
