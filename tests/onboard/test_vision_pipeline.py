"""The vision pipeline's hand-over from the on-board estimators to the EKF."""

from dataclasses import replace
from types import SimpleNamespace

import numpy as np

from quadrecover.messages import ImuSample
from quadrecover.onboard.estimation.attitude import AttitudeEstimator
from quadrecover.onboard.estimation.params import load_estimation_params
from quadrecover.onboard.estimation.vio import VisualInertialEkf, load_vio_params
from quadrecover.onboard.vision.frontend import VisualMeasurement
from quadrecover.onboard.vision_pipeline import VisionPipeline

G = 9.81


class _Frontend:
    """Stands in for the VO: one pose at the body origin, level, every frame."""

    q_WB_session = None

    def update(self, frame, height_hint, q_hint):
        return VisualMeasurement(frame.t, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), 80, 0.9)


def test_ekf_gyro_bias_starts_from_the_attitude_estimators_rest_estimate():
    bias = np.array([0.004, -0.003, 0.006])  # rad/s, what the rest estimate learns
    att = AttitudeEstimator(load_estimation_params().attitude)
    att.set_state(replace(att.get_state(), bias_B=tuple(bias)))
    ekf = VisualInertialEkf(load_vio_params())
    pipe = VisionPipeline(_Frontend(), ekf)
    pipe.bind(att, SimpleNamespace(initialized=True, z=1.0, z_dot=0.0))
    for k in range(20):  # rest samples: the attitude estimator levels itself, the EKF buffers them
        s = ImuSample(k * 0.002, bias.copy(), np.array([0.0, 0.0, G]))
        att.update_imu(s)
        pipe.update_imu(s)
    pipe.update_image(SimpleNamespace(t=0.038), 1.0)
    assert ekf.initialized
    np.testing.assert_allclose(ekf.b_g, att.bias_B, atol=1e-12)
    assert np.abs(ekf.b_g).max() > 0.001  # not the zeros it used to start from
