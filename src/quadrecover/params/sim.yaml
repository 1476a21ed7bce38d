# How a run is judged (README, 'What "recovered" means') and the autopilot link.
sim:
  hold_window: 3.0        # s, hold after position lock (README's success definition: 3 s)
  lock_radius: 0.3        # m, true distance from the locked point during the hold window (README's success definition)
  min_height: 0.15        # m, true height during the hold window (README's success definition)
  height_tolerance: 0.1   # m, stage-3-only runs: |z_true - z_ref| (README's success definition without vision)
  settle_time: 1.0        # s, stage-3-only runs: after stage-3 entry before the bound applies (assumption: a settling time of the height loop)
  link_latency: 0.002     # s, Odroid -> PX4 UART command latency (assumption: one 500 Hz tick)
