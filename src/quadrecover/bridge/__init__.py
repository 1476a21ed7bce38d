"""The stack on a real autopilot: MAVLink between a companion computer running the stack and a
flight controller (issue 18). ``mavlink.py`` the wire format (frames, units, the telemetry
layout), ``companion.py`` the stack as a companion process, ``frames.py`` camera frames over loopback
TCP (a stand-in for the camera driver), ``vehicle.py`` the simulated world as
a MAVLink vehicle (a stand-in for the stack in ``sim.run_throw`` that talks to a companion)."""
