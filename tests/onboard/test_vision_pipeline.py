"""The vision pipeline's hand-over from the on-board estimators to the EKF."""

from dataclasses import replace
from types import SimpleNamespace

import numpy as np

from quadrecover.messages import ImuSample
from quadrecover.onboard.estimation.attitude import AttitudeEstimator
from quadrecover.onboard.estimation.params import load_estimation_params
from quadrecover.onboard.estimation.vio import VisualInertialEkf, load_vio_params, vision_prediction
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


def test_to_vo_and_from_vo_are_the_ekfs_position_model_and_its_inverse():
    ekf = VisualInertialEkf(load_vio_params())
    pipe = VisionPipeline(_Frontend(), ekf)
    assert pipe.to_vo((1.0, 2.0, 3.0)) is None and pipe.from_vo((1.0, 2.0, 3.0)) is None  # not initialised
    for k in range(20):
        ekf.update_imu(ImuSample(k * 0.002, np.zeros(3), np.array([0.0, 0.0, G])))
    q_WV = np.array([np.cos(0.15), 0.0, 0.0, np.sin(0.15)])  # the VO frame yawed by 0.3 rad
    meas = VisualMeasurement(0.038, np.array([0.2, -0.1, 0.0]), None, 80, 0.9)
    assert ekf.initialize(0.038, np.array([1.0, 0.0, 0.0, 0.0]), 1.0, 0.0, meas, 1.25, q_WV=q_WV)
    p_W = np.array([1.0, 2.0, 3.0])
    p_V = np.asarray(pipe.to_vo(p_W))
    # the filter's own model of a VO position, for a sensor at the body origin
    expected = vision_prediction(
        p_W, ekf.q_WB, ekf.scale, ekf.q_WV, ekf.p_WV, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])
    )[0]
    np.testing.assert_allclose(p_V, expected, rtol=1e-12)
    assert ekf.scale == 1.25 and abs(ekf.q_WV[3]) > 0.1 and np.abs(ekf.p_WV).max() > 0.1  # not trivial
    np.testing.assert_allclose(pipe.from_vo(p_V), p_W, rtol=1e-12)
