"""The simulated world the on-board stack is thrown into (paper Sec. II-B).

- ``world.py``: ``World`` — one clock for dynamics, hand and sensors; ``step(thrust_cmd_N)``.
- ``dynamics.py``: (1)–(7) with motor lag, rotor drag, wind, ground; fixed-step RK4.
- ``scenario.py``: the hand (hold, push, release), throw sampler and envelopes, handling.
- ``sensor.py``: the sensor plug-in interface; ``imu.py``, ``rangefinder.py``, ``camera.py``.
- ``truth.py``: ``TruthState``, what sensors sample and logs record (never the on-board stack).
- ``bench.py``: step timing for ``quadrecover bench``.
"""
