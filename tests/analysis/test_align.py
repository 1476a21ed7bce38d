"""analysis.plots.align_vision_to_truth: one single-point alignment per vision session."""

import math

import numpy as np
import pandas as pd

from quadrecover.analysis.plots import align_vision_to_truth
from quadrecover.geometry import q_from_rpy


def _log():
    n = 300
    t = np.arange(n) * 0.01
    x, y = 0.5 * t, 0.2 * t * t  # true path
    yaw_true = 0.3
    stage = np.full(n, 5.0)
    stage[100:150] = 3.0  # fall-back: vision lost, then a new session from row 150
    rows = []
    for k in range(n):
        # session 1 (rows 0-99): the estimate's frame is rotated by -1.0 rad and shifted;
        # session 2 (rows 150-): rotated by +0.5 rad, shifted elsewhere; none in between
        if k < 100:
            dpsi, off = -1.0, np.array([3.0, -2.0])
        elif k >= 150:
            dpsi, off = 0.5, np.array([-1.0, 4.0])
        else:
            dpsi, off = None, None
        q = q_from_rpy(0.0, 0.0, yaw_true)
        row = {
            "t": t[k],
            "x": x[k],
            "y": y[k],
            "z": 1.0,
            "qw": q[0],
            "qx": q[1],
            "qy": q[2],
            "qz": q[3],
            "est_stage": stage[k],
        }
        if dpsi is None:
            row.update(
                {f"est_vis_p_{a}": math.nan for a in "xyz"} | {f"est_vis_v_{a}": math.nan for a in "xyz"}
            )
            qe = q
        else:
            c, s = math.cos(dpsi), math.sin(dpsi)
            px, py = c * x[k] - s * y[k] + off[0], s * x[k] + c * y[k] + off[1]
            vx, vy = c * 0.5 - s * 0.4 * t[k], s * 0.5 + c * 0.4 * t[k]
            row.update(
                {
                    "est_vis_p_x": px,
                    "est_vis_p_y": py,
                    "est_vis_p_z": 1.0,
                    "est_vis_v_x": vx,
                    "est_vis_v_y": vy,
                    "est_vis_v_z": 0.0,
                }
            )
            qe = q_from_rpy(0.0, 0.0, yaw_true + dpsi)
        row.update({"est_q_w": qe[0], "est_q_x": qe[1], "est_q_y": qe[2], "est_q_z": qe[3]})
        rows.append(row)
    return pd.DataFrame(rows)


def test_each_vision_session_is_aligned_on_its_own_first_locked_sample():
    log = _log()
    out = align_vision_to_truth(log)
    for rows in (slice(0, 100), slice(150, 300)):
        seg = out.iloc[rows]
        np.testing.assert_allclose(seg.est_vis_p_x, seg.x, atol=1e-9)
        np.testing.assert_allclose(seg.est_vis_p_y, seg.y, atol=1e-9)
        np.testing.assert_allclose(seg.est_vis_v_x, 0.5, atol=1e-9)
        np.testing.assert_allclose(seg.est_q_z, seg.qz, atol=1e-9)
    assert out.est_vis_p_x.iloc[100:150].isna().all()
    assert np.allclose(out.est_vis_p_x.iloc[:100], log.est_vis_p_x.iloc[:100]) is False  # it did move
