# How a run is judged (DESIGN.md, "What recovered means") and the autopilot link.
sim:
  hold_window: 3.0        # s, hold after position lock (DESIGN.md default)
  lock_radius: 0.3        # m, true distance from the locked point during the hold window (DESIGN.md)
  min_height: 0.15        # m, true height during the hold window (DESIGN.md)
  height_tolerance: 0.1   # m, stage-3-only runs: |z_true - z_ref| (issue 3)
  settle_time: 1.0        # s, stage-3-only runs: after stage-3 entry before the bound applies (assumption: a settling time of the height loop)
  link_latency: 0.002     # s, Odroid -> PX4 UART command latency (assumption: one 500 Hz tick)
