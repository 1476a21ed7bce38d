"""The stack's IMU sample gate (onboard/tick.py ``_gate``): bad samples cannot take it down."""

import math

import numpy as np
import pytest

from quadrecover.messages import ImuSample
from quadrecover.onboard import tick as tk
from quadrecover.onboard.stack import OnboardConfig, OnboardStack
from quadrecover.vehicle import load_vehicle

G = 9.81
DT = 0.002
V = load_vehicle()


def stack(compiled=True):
    st = OnboardStack(V, OnboardConfig.load())
    st.compiled_tick = compiled
    return st


def feed(st, t0, n, gyro=(0.0, 0.0, 0.0), acc=(0.0, 0.0, G), rng=None):
    rng = rng or np.random.default_rng(0)
    for k in range(n):
        st.update_imu(ImuSample(t0 + k * DT, np.asarray(gyro) + rng.normal(0, 1e-3, 3), np.asarray(acc)))
    return t0 + n * DT


def counts(st):
    S = st._S
    return {name: int(S[tk.S_N_GATE + k]) for k, name in enumerate(tk.IMU_GATE_KINDS)}


def events(st, name):
    return [e for e in st.events if e[1] == name]


@pytest.mark.parametrize("compiled", [True, False])
def test_one_stamp_100_s_ahead_is_dropped_alone_and_the_stack_goes_on(compiled):
    """Issue 17, 1: it used to freeze the stack for good (every later sample out of order)."""
    st = stack(compiled)
    t = feed(st, 0.0, 200)
    st.update_imu(ImuSample(t + 100.0, np.zeros(3), np.array([0.0, 0.0, G])))
    t = feed(st, t, 300)
    assert st._S[tk.S_T] == pytest.approx(t - DT)  # every later sample was accepted
    c = counts(st)
    assert c["time-stamp glitch"] == 1 and c["clock jump"] == 0
    assert st.telemetry()["n_imu_dropped"] == 1
    assert len(events(st, "imu_sample_dropped")) == 1


def test_a_confirmed_clock_jump_is_accepted_on_the_stacks_own_timeline():
    st = stack()
    t = feed(st, 0.0, 200)
    t_last = t - DT
    feed(st, t + 50.0, 100)  # the clock jumped 50 s and stays there
    c = counts(st)
    assert c["clock jump"] == 1 and c["time-stamp glitch"] == 0
    assert len(events(st, "imu_clock_jump")) == 1
    # the held sample is not ticked; the next one lands two steps after the last accepted one
    assert st._S[tk.S_T] == pytest.approx(t_last + 2 * DT + 98 * DT)
    assert st.attitude.n_gaps == 0  # the estimators never integrated across the jump


def test_a_backward_clock_jump_is_also_accepted():
    st = stack()
    t = feed(st, 5.0, 200)
    feed(st, 1.0, 100)
    assert counts(st)["clock jump"] == 1
    assert st._S[tk.S_T] == pytest.approx(t - DT + 100 * DT)


@pytest.mark.parametrize("axis", ["gyro", "acc"])
def test_a_sample_beyond_full_scale_is_dropped_and_the_attitude_is_untouched(axis):
    """Issue 17, 2 and 3: one 1e6 (or 1e300) sample gave 112 deg of attitude error or NaN."""
    st = stack()
    t = feed(st, 0.0, 300)
    q = st.attitude.q_WB
    for big in (1e6, 1e300):
        gyro, acc = np.zeros(3), np.array([0.0, 0.0, G])
        (gyro if axis == "gyro" else acc)[0] = big
        st.update_imu(ImuSample(t, gyro, acc))
        t += DT
    np.testing.assert_allclose(st.attitude.q_WB, q, atol=1e-9)
    assert counts(st)["beyond full scale"] == 2
    assert np.all(np.isfinite(st.attitude.q_WB))


def test_a_reading_at_full_scale_is_kept():
    """The world's IMU saturates at full scale: a saturated reading is real data."""
    st = stack()
    t = feed(st, 0.0, 10)
    full = st.config.stack.imu_gyro_full_scale
    st.update_imu(ImuSample(t, np.array([full, 0.0, 0.0]), np.array([0.0, 0.0, G])))
    assert counts(st)["beyond full scale"] == 0 and st._S[tk.S_T] == pytest.approx(t)


def test_counts_are_complete_and_the_text_is_rate_limited():
    st = stack()
    t = 0.0
    for _ in range(600):  # 600 non-finite samples among good ones over 2.4 s
        t = feed(st, t, 1)
        st.update_imu(ImuSample(t, np.array([math.nan, 0.0, 0.0]), np.array([0.0, 0.0, G])))
        t = feed(st, t, 1)
    assert counts(st)["non-finite"] == 600
    logged = events(st, "imu_sample_dropped")
    assert 2 <= len(logged) <= 3  # once per second of stack time
    so_far = [int(e[2].split("(")[1].split()[0]) for e in logged]
    assert so_far[0] == 1 and so_far == sorted(so_far) and so_far[-1] > 250


def test_a_gap_is_accepted_and_logged():
    st = stack()
    t = feed(st, 0.0, 100)
    feed(st, t + 0.05, 10)  # 50 ms without samples: integrated, logged
    assert counts(st)["gap"] == 1 and counts(st)["time-stamp glitch"] == 0
    assert "ms between samples" in events(st, "imu_gap")[0][2]


@pytest.mark.parametrize("sensor", ["range", "image"])
def test_range_and_frame_stamps_that_are_not_finite_or_go_back_are_dropped(sensor):
    from types import SimpleNamespace

    from quadrecover.messages import RangeSample

    st = stack()
    feed(st, 0.0, 10)
    send = st.update_range if sensor == "range" else st.update_image

    def sample(t):
        return RangeSample(t, 1.0) if sensor == "range" else SimpleNamespace(t=t, image=None)

    for t in (0.01, 0.02, 0.015, math.nan, 0.02, 0.03):  # three bad: back, NaN, repeated
        send(sample(t))
    key = "n_range_stamp_dropped" if sensor == "range" else "n_frame_stamp_dropped"
    assert st.telemetry()[key] == 3
    logged = events(st, f"{sensor}_dropped")
    assert len(logged) == 1 and "3 so far" not in logged[0][2]  # text once per period, counts complete


def test_a_range_clock_set_back_is_accepted_from_its_second_sample():
    from quadrecover.messages import RangeSample

    st = stack()
    feed(st, 0.0, 10)
    for t in (5.0, 5.005, 1.0, 1.005, 1.010, 1.015):  # the range clock jumps back 4 s and stays
        st.update_range(RangeSample(t, 1.0))
    assert st.telemetry()["n_range_stamp_dropped"] == 1  # 1.0; 1.005 follows it and re-bases
    assert len(events(st, "range_clock_reset")) == 1


def test_a_range_stamp_far_ahead_is_dropped_alone_and_a_real_jump_is_followed():
    """One reading stamped 100 s ahead: dropped, the readings after it accepted (before, it
    became the last stamp and every real reading after it was dropped). A clock that moves 10 s
    ahead and stays: followed from its second reading."""
    from quadrecover.messages import RangeSample

    st = stack()
    feed(st, 0.0, 10)
    for t in (0.010, 0.015, 100.0, 0.020, 0.025):
        st.update_range(RangeSample(t, 1.0))
    assert st.telemetry()["n_range_stamp_dropped"] == 1
    for t in (10.0, 10.005, 10.010, 10.015):
        st.update_range(RangeSample(t, 1.0))
    assert st.telemetry()["n_range_stamp_dropped"] == 2  # 10.0; 10.005 follows it and re-bases
    assert len(events(st, "range_clock_reset")) == 1
