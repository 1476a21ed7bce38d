"""Measure both VO back-ends on rendered flights to choose the default (``frontend.backend``).

Run from the repository root:  python -m tests.vision.compare_backends [--binning 2] [--backends own]
(``--binning``: the camera's on-sensor binning, on the rendering camera and the VO's calibration).
Not a test (no assertions): it prints one table row per scenario and back-end with the
initialisation time, the share of frames with a measurement after initialisation, the
largest position error of the first session relative to the distance travelled (scale from
the height hint, no alignment fitted), recovery after faults, and the median time per frame.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from quadrecover.geometry import q_from_rpy
from quadrecover.onboard.vision.frontend import TrackingState, VisualFrontend, load_vision_config
from quadrecover.world.camera import CameraFaults

from ._sequences import render_sequence


def drift(height=1.5, v=(0.7, 0.3), wobble=0.03, x0=(0.0, 0.0)):
    def pose(t):
        p = np.array([x0[0] + v[0] * t, x0[1] + v[1] * t, height + 0.02 * math.sin(2.0 * t)])
        q = q_from_rpy(wobble * math.sin(3.1 * t), wobble * math.sin(2.3 * t + 1.0), 0.2 + 0.05 * math.sin(t))
        return p, q

    return pose


SCENARIOS = {
    "drift 1.5 m, 0.76 m/s": dict(pose=drift()),
    "drift, other ground": dict(pose=drift(x0=(-4.0, 2.5)), seed=3),
    "low 0.6 m": dict(pose=drift(height=0.6)),
    "high 3.0 m": dict(pose=drift(height=3.0)),
    "slow 0.2 m/s": dict(pose=drift(v=(0.2, 0.05))),
    "fast 2.0 m/s": dict(pose=drift(v=(1.8, 0.8))),
    "wobble 0.12 rad": dict(pose=drift(wobble=0.12)),
    "blackout 1.5-2.0 s": dict(pose=drift(), faults=CameraFaults(blackout=(1.5, 2.0))),
    "dark-to-bright 1.5-2.5 s": dict(pose=drift(), faults=CameraFaults(gain_ramp=(1.5, 2.5, 0.35, 1.6))),
    "textureless from x=2 m": dict(
        pose=drift(v=(1.0, 0.0), wobble=0.0), faults=CameraFaults(textureless_patch=(2.0, -5.0, 5.9, 5.0))
    ),
}


def evaluate(backend: str, seq, binning: int = 1) -> dict:
    fe = VisualFrontend(load_vision_config().binned(binning), backend=backend)
    times, meas, states = [], [], []
    t_kf1 = math.nan  # time of session 1's first keyframe (V of session 1)
    for i, frame in enumerate(seq.frames):
        t0 = time.perf_counter()
        m = fe.update(frame, float(seq.p_W[i, 2]), seq.q_WB[i])
        times.append(time.perf_counter() - t0)
        meas.append(m)
        states.append(fe.state)
        if fe.session == 1 and math.isnan(t_kf1):
            t_kf1 = fe.t_session_keyframe
    idx = [i for i, m in enumerate(meas) if m is not None]
    out = {
        "init_s": math.nan,
        "coverage": 0.0,
        "err_pct": math.nan,
        "sessions": fe.session,
        "ms": 1e3 * float(np.median(times)),
    }
    if not idx:
        return out
    out["init_s"] = float(seq.t[idx[0]])
    out["coverage"] = len(idx) / (len(seq.t) - idx[0])
    s1 = [i for i in idx if meas[i].session == 1]
    i0 = int(np.argmin(np.abs(seq.t - t_kf1)))
    p_true, _ = seq.truth_in_first_body_frame(i0)
    err = max(np.linalg.norm(meas[i].p_V - p_true[i]) for i in s1)
    dist = float(np.sum(np.linalg.norm(np.diff(seq.p_W[s1[0] : s1[-1] + 1], axis=0), axis=1)))
    out["err_pct"] = 100.0 * err / max(dist, 1e-9)
    lost = [i for i, s in enumerate(states) if s is TrackingState.LOST]
    out["lost_frames"] = len(lost)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--binning", type=int, choices=(1, 2, 4), default=1)
    parser.add_argument("--backends", nargs="+", choices=("own", "svo"), default=("own", "svo"))
    args = parser.parse_args()
    rows = []
    for name, spec in SCENARIOS.items():
        seq = render_sequence(
            5.0, spec.get("faults"), seed=spec.get("seed", 0), pose=spec["pose"], binning=args.binning
        )
        for backend in args.backends:
            r = evaluate(backend, seq, args.binning)
            rows.append((name, backend, r))
            print(
                f"{name:26s} {backend:4s} init {r['init_s']:5.2f} s  coverage {100 * r['coverage']:5.1f} %  "
                f"err {r['err_pct']:6.2f} % of path  sessions {r['sessions']}  lost frames {r.get('lost_frames', 0):3d}  "
                f"{r['ms']:5.2f} ms/frame",
                flush=True,
            )


if __name__ == "__main__":
    main()
