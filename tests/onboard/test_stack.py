"""The on-board stack: idle before launch, stage sequence on synthetic sensors, NaN safety,
sources per stage and the vision plug-in (a fake VisionEstimate)."""

import math

import numpy as np
import pytest

from quadrecover.config import ConfigError
from quadrecover.messages import ImageFrame, ImuSample, RangeSample, RotorCommand
from quadrecover.onboard.recovery.supervisor import Stage
from quadrecover.onboard.stack import OnboardConfig, OnboardStack, VisionEstimate
from quadrecover.vehicle import G, load_vehicle

DT = 0.002  # s, 500 Hz IMU
V = load_vehicle()


class Feeder:
    """Synthetic IMU and range messages on one clock."""

    def __init__(self, stack, seed=0):
        self.stack = stack
        self.t = 0.0
        self.rng = np.random.default_rng(seed)
        self.cmds = []

    def imu(self, n, gyro=(0, 0, 0), acc=(0, 0, G), noise=0.02, range_m=None):
        for k in range(n):
            self.t += DT
            s = ImuSample(
                self.t,
                np.asarray(gyro, float) + self.rng.normal(0, 1e-3, 3),
                np.asarray(acc, float) + self.rng.normal(0, noise, 3),
            )
            self.cmds.append(self.stack.update_imu(s))
            if range_m is not None and k % 2 == 0:
                self.stack.update_range(RangeSample(self.t, range_m))

    def held(self, n=300):
        self.imu(n)

    def launch(self, n=40, gyro=(0.0, 0.0, 0.0)):
        self.imu(n, gyro=gyro, acc=(0, 0, 0.5))


# The Feeder's accelerometer does not answer the commands: the thrust adaptation would learn
# that as a vehicle without thrust (η at its lower bound) wherever it learns. These tests are
# about other laws, so it learns from stage 3 on, which most feeds never reach.
FEED_ADAPTATION = {"control.thrust_adaptation.from_stage": 3}


def new_stack(vision=None, **overrides):
    return OnboardStack(V, OnboardConfig.load(overrides={**FEED_ADAPTATION, **overrides}), vision=vision)


def test_config_loads_both_files_and_overrides_are_validated():
    cfg = OnboardConfig.load()
    assert cfg.supervisor.tilt_threshold == pytest.approx(math.radians(20))
    assert cfg.control.thrust.stage1_thrust == "brake"
    cfg = OnboardConfig.load(
        overrides={"control.thrust.stage1_thrust": "tilt_shaped", "control": {"rates": {"p_pq": 25.0}}}
    )
    assert cfg.control.thrust.stage1_thrust == "tilt_shaped" and cfg.control.rates.p_pq == 25.0
    with pytest.raises(ConfigError, match="stage1_thrust"):
        OnboardConfig.load(overrides={"control.thrust.stage1_thrust": "fast"})
    with pytest.raises(ConfigError, match="unknown key"):
        OnboardConfig.load(overrides={"control.rates.p_qq": 1.0})
    with pytest.raises(ConfigError, match="p_rp"):
        OnboardConfig.load(overrides={"control.attitude.p_rp": -1.0})


def test_missing_key_in_control_yaml_is_an_error(tmp_path):
    from quadrecover.onboard.control.params import CONTROL_YAML

    text = CONTROL_YAML.read_text().replace("    p_yaw: 5.0", "")
    bad = tmp_path / "control.yaml"
    bad.write_text(text)
    with pytest.raises(ConfigError, match="p_yaw"):
        OnboardConfig.load(control_path=bad)


def test_idle_thrust_before_launch_and_while_held():
    st = new_stack()
    f = Feeder(st)
    f.held(500)
    assert st.stage == Stage.IDLE
    for cmd in f.cmds:
        assert isinstance(cmd, RotorCommand)
        np.testing.assert_array_equal(cmd.thrusts, np.full(4, V.thrust_min))


@pytest.mark.parametrize(
    "fast_window, fired_by, latency_ms", [(0.0, "eq29", (30, 50)), (0.025, "fast_window", (15, 25))]
)
def test_launch_event_names_the_test_that_fired(fast_window, fired_by, latency_ms):
    st = new_stack(**{"launch.fast_window": fast_window})
    f = Feeder(st)
    f.held()
    t_free = (
        f.t
    )  # free fall at 0.5 m/s² from here: (29) needs ~72 % of its 50 ms, the fast window ~80 % of 25 ms
    f.launch()
    detail = next(d for _, name, d in st.events if name == "launch_detected")
    assert detail.startswith(fired_by + ";")
    assert latency_ms[0] < (st.t_launch - t_free) * 1e3 <= latency_ms[1]
    assert st.stage >= Stage.ATTITUDE


def test_throw_level_then_hover_reaches_stage3_with_events_and_reference():
    st = new_stack()
    f = Feeder(st)
    f.held()
    f.launch()
    assert st.stage >= Stage.ATTITUDE
    assert st.t_launch is not None
    # level and slow: stage 1 is skipped straight into 2; hover on a 1.2 m range
    f.imu(300, range_m=1.2)
    assert st.stage == Stage.HEIGHT
    names = [e[1] for e in st.events]
    assert (
        names.index("launch_detected")
        < names.index("stage 1")
        < names.index("stage 2")
        < names.index("stage 3")
    )
    assert "reference_height" in names
    tel = st.telemetry()
    assert tel["stage"] == 3.0
    assert tel["z_ref"] == pytest.approx(1.2, abs=0.05)
    assert all(isinstance(v, float) for v in tel.values())
    assert tel["c_des"] > 0 and all(V.thrust_min <= tel[k] <= V.thrust_max for k in ("f1", "f2", "f3", "f4"))


def test_height_filter_starts_with_the_imu_dead_reckoned_vertical_velocity():
    st = new_stack()
    f = Feeder(st)
    f.held()
    f.launch(n=100)  # 0.2 s of free fall at ~ -0.5 + ... m/s^2 net: about -1.9 m/s
    assert st.stage == Stage.VERTICAL_VELOCITY
    st.update_range(RangeSample(f.t, 3.0))
    init = [e for e in st.events if e[1] == "height_filter" and "initialised" in e[2]]
    assert init
    expected = -(G - 0.5) * 100 * DT
    assert st.height.z_dot == pytest.approx(expected, rel=0.15)
    st0 = new_stack(**{"stack.height_init_velocity": "zero"})
    f0 = Feeder(st0)
    f0.held()
    f0.launch(n=100)
    st0.update_range(RangeSample(f0.t, 3.0))
    assert st0.height.z_dot == 0.0


def test_stage2_brakes_on_the_dead_reckoned_velocity_before_the_first_range_reading():
    # falling level with no usable range reading (below the sensor's 0.2 m minimum, say):
    # the dead-reckoned fall is braked at once; "zero" keeps the hover thrust g cos(tilt)
    st = new_stack()
    f = Feeder(st)
    f.held()
    f.launch(n=100)  # about -1.9 m/s
    assert st.stage == Stage.VERTICAL_VELOCITY and not st.height.initialized
    f.imu(1, acc=(0, 0, G))
    tel = st.telemetry()
    assert tel["vz_dead_reckoned"] < -1.5
    assert tel["c_des"] > G + 5.0
    st0 = new_stack(**{"stack.height_init_velocity": "zero"})
    f0 = Feeder(st0)
    f0.held()
    f0.launch(n=100)
    f0.imu(1, acc=(0, 0, G))
    assert st0.telemetry()["c_des"] == pytest.approx(G, rel=0.01)


def test_stages_1_2_may_use_the_full_collective_above_c_max():
    # falling fast, level, no range reading: stage 2 brakes with all the thrust the
    # recovery limit allows, not the c_max kept for stages 3-5
    cfg = OnboardConfig.load()
    assert cfg.control.thrust.c_max_recovery > cfg.control.thrust.c_max
    st = new_stack()
    f = Feeder(st)
    f.held()
    f.launch(n=150)  # about -2.9 m/s
    f.imu(1, acc=(0, 0, G))
    assert st.stage == Stage.VERTICAL_VELOCITY
    assert st.telemetry()["c_des"] == pytest.approx(cfg.control.thrust.c_max_recovery)


@pytest.mark.parametrize("horizon", [0.0, 0.05])
def test_stage1_thrust_rises_before_the_thrust_axis_turns_up_with_attitude_prediction(horizon):
    # GIVEN a falling vehicle rolled to about 97 deg and turning back towards level at 10 rad/s
    st = new_stack(**{"stack.attitude_prediction_time": horizon})
    f = Feeder(st)
    f.held()
    f.imu(int(math.radians(100.0) / (5.0 * DT)), gyro=(5.0, 0.0, 0.0), acc=(0.0, 0.0, 0.0))
    f.imu(3, gyro=(-10.0, 0.0, 0.0), acc=(0.0, 0.0, 0.0))
    tel = st.telemetry()
    assert st.stage == Stage.ATTITUDE
    assert math.degrees(st.attitude.tilt()) > 95.0
    if horizon == 0.0:  # the thrust axis points down: idle
        assert tel["c_des"] == pytest.approx(V.c_idle)
    else:  # 0.05 s ahead it points 68 deg from up: the brake law asks for thrust already
        assert tel["c_des"] > G


def test_stage1_commands_upright_from_upside_down():
    st = new_stack(**{"control.thrust.stage1_thrust": "paper"})
    f = Feeder(st)
    f.held()
    # pretend the estimator sees the vehicle upside down (it rotated in the hand)
    f.imu(int(math.pi / (5.0 * DT)), gyro=(5.0, 0.0, 0.0), acc=(0.0, 0.0, 0.0))
    assert st.stage == Stage.ATTITUDE
    tel = st.telemetry()
    assert abs(tel["omega_des_x"]) + abs(tel["omega_des_y"]) > 5.0  # turning back hard
    assert tel["c_des"] == pytest.approx(G)  # the paper's stage-1 thrust


def test_tilt_shaped_stage1_thrust_is_idle_while_upside_down():
    st = new_stack(**{"control.thrust.stage1_thrust": "tilt_shaped"})
    f = Feeder(st)
    f.held()
    f.imu(int(math.pi / (5.0 * DT)), gyro=(5.0, 0.0, 0.0), acc=(0.0, 0.0, 0.0))
    tel = st.telemetry()
    assert tel["c_des"] == pytest.approx(V.c_idle)
    assert tel["c_applied"] >= V.c_idle  # the allocation may raise it for the torque


@pytest.mark.parametrize("bad", ["gyro_nan", "acc_inf", "t_nan", "t_back", "wrong_shape"])
def test_stack_does_not_crash_on_nan(bad):
    st = new_stack()
    f = Feeder(st)
    f.held()
    f.launch()
    f.imu(100, range_m=1.0)
    prev = f.cmds[-1]
    t = f.t + DT
    gyro, acc = np.zeros(3), np.array([0, 0, G])
    if bad == "gyro_nan":
        gyro = np.array([np.nan, 0, 0])
    elif bad == "acc_inf":
        acc = np.array([0, np.inf, G])
    elif bad == "t_nan":
        t = math.nan
    elif bad == "t_back":
        t = f.t - 0.5
    elif bad == "wrong_shape":
        gyro = np.zeros(2)
    cmd = st.update_imu(ImuSample(t, gyro, acc))
    np.testing.assert_array_equal(cmd.thrusts, prev.thrusts)  # previous command kept
    st.update_range(RangeSample(f.t, math.nan))  # a missing reading is fine too
    f.imu(50, range_m=1.0)
    # a stamp off the timeline is held until the next sample refutes it, then dropped
    assert any(e[1] == "imu_sample_dropped" for e in st.events)
    assert np.all(np.isfinite(f.cmds[-1].thrusts))
    assert not any(e[1] == "internal_error" for e in st.events)
    assert all(math.isfinite(v) or math.isnan(v) for v in st.telemetry().values())


class FakeVision:
    """A VisionEstimate whose health the test switches."""

    def __init__(self):
        self.ready = False
        self.diverged = False
        self.p_W = np.array([1.0, 2.0, 1.2])
        self.v_W = np.array([0.5, 0.0, 0.0])
        self.q_WB = np.array([1.0, 0.0, 0.0, 0.0])
        self.n_imu = 0
        self.images = []
        self.resets = 0

    def update_imu(self, sample):
        self.n_imu += 1

    def update_image(self, frame, height_hint):
        self.images.append(height_hint)

    def reset(self):
        self.resets += 1
        self.ready = False
        self.diverged = False


def test_vision_plugs_in_for_stages_4_and_5_and_falls_back_to_3_when_lost():
    vis = FakeVision()
    assert isinstance(vis, VisionEstimate)
    st = new_stack(vision=vis)
    f = Feeder(st)
    f.held()
    f.launch()
    img = ImageFrame(f.t, np.zeros((4, 4), np.uint8))
    st.update_image(img)
    assert vis.images == []  # no images before stage 3
    f.imu(300, range_m=1.2)
    assert st.stage == Stage.HEIGHT
    st.update_image(ImageFrame(f.t, np.zeros((4, 4), np.uint8)))
    assert vis.images and vis.images[-1] == pytest.approx(1.2, abs=0.05)  # height hint
    vis.ready = True
    f.imu(1, range_m=1.2)
    assert st.stage == Stage.VELOCITY  # 3 -> 4: v_xy = 0.5 m/s is not small yet
    tel = st.telemetry()
    assert tel["zdot_ctrl"] == pytest.approx(0.0)  # vision's vertical velocity in stage 4
    assert tel["a_des_x"] < 0  # braking the 0.5 m/s drift (d_xy on, p_xy off)
    vis.v_W = np.array([0.05, 0.0, 0.0])
    f.imu(1, range_m=1.2)
    assert st.stage == Stage.POSITION
    tel = st.telemetry()
    assert (tel["p_ref_x"], tel["p_ref_y"], tel["p_ref_z"]) == (1.0, 2.0, 1.2)
    assert math.isfinite(tel["psi_ref"])
    resets = vis.resets
    vis.ready = False  # tracking lost
    f.imu(1, range_m=1.2)
    assert st.stage == Stage.HEIGHT
    assert vis.resets == resets + 1
    assert any(e[1] == "vision_reset" for e in st.events)
    assert vis.n_imu == len(f.cmds)  # every valid IMU sample reached vision


class ScaledVision(FakeVision):
    """A FakeVision with a VO frame: p_V = scale (p_W - origin), its scale set by the test."""

    def __init__(self):
        super().__init__()
        self.scale, self.origin, self.vo_session = 1.0, np.array([0.5, -0.5, 0.0]), 0

    def to_vo(self, p):
        return tuple((self.scale * (np.asarray(p) - self.origin)).tolist())

    def from_vo(self, p_V):
        return tuple((np.asarray(p_V) / self.scale + self.origin).tolist())


def _locked(lock_frame):
    vis = ScaledVision()
    st = new_stack(vision=vis, **{"stack.lock_frame": lock_frame})
    f = Feeder(st)
    f.held()
    f.launch()
    f.imu(300, range_m=1.2)
    vis.ready, vis.v_W = True, np.array([0.05, 0.0, 0.0])
    f.imu(2, range_m=1.2)
    assert st.stage == Stage.POSITION
    return st, f, vis


@pytest.mark.parametrize("lock_frame", ["world", "vo"])
def test_stage5_keeps_its_locked_point_in_the_vo_frame_when_asked(lock_frame):
    st, f, vis = _locked(lock_frame)
    p_lock = np.array([st.telemetry()[f"p_ref_{a}"] for a in "xyz"])
    np.testing.assert_allclose(p_lock, [1.0, 2.0, 1.2])
    vis.scale = 1.1  # the scale estimate moves by 10 % after the lock
    f.imu(1, range_m=1.2)
    p_ref = np.array([st.telemetry()[f"p_ref_{a}"] for a in "xyz"])
    if lock_frame == "world":
        np.testing.assert_array_equal(p_ref, p_lock)
    else:  # the same VO-frame point: origin + (p_lock - origin) / 1.1
        np.testing.assert_allclose(p_ref, vis.origin + (p_lock - vis.origin) / 1.1, rtol=1e-12)
    # a new VO session (re-aligned estimate) starts from the point as it is then
    vis.vo_session, vis.scale = 1, 2.0
    f.imu(1, range_m=1.2)
    np.testing.assert_array_equal([st.telemetry()[f"p_ref_{a}"] for a in "xyz"], p_ref)


def test_lock_frame_is_checked():
    with pytest.raises(ConfigError, match="lock_frame"):
        new_stack(**{"stack.lock_frame": "camera"})


def test_without_vision_the_stack_stays_in_stage3():
    st = new_stack()
    f = Feeder(st)
    f.held()
    f.launch()
    f.imu(1000, range_m=1.2)
    assert st.stage == Stage.HEIGHT
    assert st.update_image(ImageFrame(f.t, np.zeros((4, 4), np.uint8))) is None


def test_reset_returns_to_idle():
    st = new_stack()
    f = Feeder(st)
    f.held()
    f.launch()
    st.reset()
    assert st.stage == Stage.IDLE and st.events == [] and st.t_launch is None


def test_fallback_from_stage5_to_stage1_keeps_the_height_filter_and_a_finite_reference():
    """Regression (outdoor throw 0, seed 0): vision diverged while braking at 20+ deg tilt,
    the supervisor went 4 -> 1 -> 2 -> 3 in one tick, and a restarted height filter gave a
    NaN reference height, NaN thrusts and a crash."""
    vis = FakeVision()
    st = new_stack(vision=vis)
    f = Feeder(st)
    f.held()
    f.launch()
    f.imu(300, range_m=1.2)
    vis.ready = True
    vis.v_W = np.array([0.05, 0.0, 0.0])
    f.imu(2, range_m=1.2)
    assert st.stage == Stage.POSITION
    n_events = len(st.events)
    vis.diverged = True
    vis.q_WB = np.array([math.cos(0.25), math.sin(0.25), 0.0, 0.0])  # 28.6 deg: not level
    f.imu(20, range_m=1.2)
    new = [e[1] for e in st.events[n_events:]]
    assert "stage 1" in new
    assert "internal_error" not in new
    assert st.height.initialized
    tel = st.telemetry()
    assert math.isfinite(tel["z_ref"]) and tel["z_ref"] == pytest.approx(1.2, abs=0.1)
    assert all(np.all(np.isfinite(c.thrusts)) for c in f.cmds)


@pytest.mark.parametrize("index", [0, 3])
def test_compiled_tick_flies_as_the_steps_one_by_one(monkeypatch, index):
    """Without vision the stack runs tick.stack_tick (steps 1, 3, 5 in one call); with vision
    or a flip it runs the same kernels one by one with Python in between. Both must fly the
    same throw bit for bit: rotor commands, telemetry and events."""
    from quadrecover.sim import run_throw
    from quadrecover.world.scenario import throw_for_index

    scenario = throw_for_index("outdoor", 0, index)
    fast = run_throw(scenario, seed=index, duration=2.5, record=True)
    monkeypatch.setattr(OnboardStack, "compiled_tick", False)
    steps = run_throw(scenario, seed=index, duration=2.5, record=True)
    assert 3 in fast.t_stage  # the comparison covers stages 0-3 and their transitions
    assert fast.events == steps.events
    assert fast.log.equals(steps.log)


def _stage4_refs(vx):
    """(8)'s arguments in stage 4: hold the height, brake to v = 0 from a measured vx."""
    from quadrecover.onboard.control.law import Refs

    nan = math.nan
    return Refs(True, (nan, nan, 1.0), (nan, nan, 1.0), (0.0, 0.0, 0.0), (vx, 0.0, 0.0), (0.0, 0.0, 0.0))


def test_stages_4_5_integrate_a_steady_velocity_error_and_reset_below_stage_4():
    """control.position.i_xy: di/dt = i_xy × (the PD part of (8)), clipped to max_integral_xy;
    zero below stage 4; i_xy = 0 is the paper's (8)."""
    from quadrecover.onboard import tick as tk
    from quadrecover.onboard.control.law import PHASE_NONE, Attitude

    st = new_stack()
    pos = st.config.control.position
    att = Attitude((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 1.0, 0.0)
    refs = _stage4_refs(0.2)  # drifting at 0.2 m/s: the PD part is -d_xy 0.2 m/s²
    dt = 0.002
    for i in range(501):  # 1 s
        tk.tick_control(st.kernel, 10.0 + i * dt, 4, PHASE_NONE, att, refs, tk.NO_FLIP)
    ix = st.kernel[tk.STACK.S + tk.S_I_XY]
    assert ix == pytest.approx(-pos.i_xy * pos.d_xy * 0.2 * 1.0, rel=0.02)
    assert st.telemetry()["a_des_x"] == pytest.approx(-pos.d_xy * 0.2 + ix, rel=0.01)  # PD + the integral
    for i in range(5000):  # 10 s more: clipped
        tk.tick_control(st.kernel, 11.0 + i * dt, 4, PHASE_NONE, att, refs, tk.NO_FLIP)
    assert st.kernel[tk.STACK.S + tk.S_I_XY] == pytest.approx(-pos.max_integral_xy)
    tk.tick_control(st.kernel, 30.0, 3, PHASE_NONE, att, refs, tk.NO_FLIP)
    assert st.kernel[tk.STACK.S + tk.S_I_XY] == 0.0  # fell back: forgotten
    paper = new_stack(**{"control.position.i_xy": 0.0})
    for i in range(100):
        tk.tick_control(paper.kernel, 10.0 + i * dt, 4, PHASE_NONE, att, refs, tk.NO_FLIP)
    assert paper.kernel[tk.STACK.S + tk.S_I_XY] == 0.0


def test_stages_3_5_integrate_a_steady_height_error_stop_while_saturated_and_reset_below_stage_3():
    """control.position.i_z: di/dt = i_z × (the vertical PD part of (8)), clipped to
    max_integral_z; frozen while the collective is at c_max; zero below stage 3."""
    from quadrecover.onboard import tick as tk
    from quadrecover.onboard.control.law import PHASE_NONE, Attitude, Refs

    st = new_stack()
    pos = st.config.control.position
    att = Attitude((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 1.0, 0.0)
    nan, zero = math.nan, (0.0, 0.0, 0.0)
    below = Refs(True, (nan, nan, 1.0), (nan, nan, 0.98), zero, zero, zero)  # 2 cm low, at rest
    dt = 0.002
    for i in range(251):  # 0.5 s
        tk.tick_control(st.kernel, 10.0 + i * dt, 3, PHASE_NONE, att, below, tk.NO_FLIP)
    iz = st.kernel[tk.STACK.S + tk.S_I_Z]
    assert iz == pytest.approx(pos.i_z * pos.p_z * 0.02 * 0.5, rel=0.05)  # integrates the P part upwards
    assert st.telemetry()["a_des_z"] == pytest.approx(9.81 + pos.p_z * 0.02 + iz, rel=1e-3)
    for i in range(5000):  # 10 s more: clipped
        tk.tick_control(st.kernel, 11.0 + i * dt, 3, PHASE_NONE, att, below, tk.NO_FLIP)
    assert st.kernel[tk.STACK.S + tk.S_I_Z] == pytest.approx(pos.max_integral_z)
    # a height error so large that the collective hits c_max: the integral does not grow
    low = new_stack(**{"control.position.max_position_error_z": 10.0})
    far = Refs(True, (nan, nan, 5.0), (nan, nan, 0.5), zero, zero, zero)
    for i in range(100):
        tk.tick_control(low.kernel, 10.0 + i * dt, 3, PHASE_NONE, att, far, tk.NO_FLIP)
    assert low.telemetry()["c_des"] == pytest.approx(low.config.control.thrust.c_max)
    assert low.kernel[tk.STACK.S + tk.S_I_Z] == 0.0
    tk.tick_control(st.kernel, 30.0, 2, PHASE_NONE, att, below, tk.NO_FLIP)
    assert st.kernel[tk.STACK.S + tk.S_I_Z] == 0.0  # fell back to braking: forgotten
    paper = new_stack(**{"control.position.i_z": 0.0})
    for i in range(100):
        tk.tick_control(paper.kernel, 10.0 + i * dt, 3, PHASE_NONE, att, below, tk.NO_FLIP)
    assert paper.kernel[tk.STACK.S + tk.S_I_Z] == 0.0


def test_rates_thrust_output_is_the_laws_rates_and_collective_on_the_stacks_thrust_range():
    from quadrecover.messages import RatesThrustCommand

    st = new_stack(**{"stack.output": "rates_thrust"})
    f = Feeder(st)
    f.held()
    # before launch: armed idle (thrust 0, no rates) for the autopilot
    held = f.cmds[-1]
    assert isinstance(held, RatesThrustCommand) and held.thrust == 0.0 and not held.omega_B.any()
    # in flight: ω_des of (10)–(20) and c_des of (9) as the normalised collective
    f.launch()
    f.imu(300, range_m=1.2)
    out, tel = f.cmds[-1], st.telemetry()
    assert st.stage == Stage.HEIGHT
    np.testing.assert_array_equal(out.omega_B, [tel["omega_des_x"], tel["omega_des_y"], tel["omega_des_z"]])
    per_rotor = V.mass * tel["c_des"] / 4.0
    assert out.thrust == pytest.approx((per_rotor - V.thrust_min) / (V.thrust_max - V.thrust_min))
    assert 0.1 < out.thrust < 0.6  # about hover
    # never the idle setpoint after launch, even at idle collective
    assert min(c.thrust for c in f.cmds if c.t > st.t_launch) >= st.config.stack.rates_thrust_min
    with pytest.raises(ConfigError, match="output must be one of"):
        new_stack(**{"stack.output": "thrusts"})


def test_the_rate_loops_angular_acceleration_is_the_low_passed_change_of_the_rates_and_resets_after_a_gap():
    from quadrecover.onboard import tick as tk
    from quadrecover.onboard.control.law import PHASE_NONE, Attitude

    st = new_stack()
    refs = _stage4_refs(0.0)
    dt = 0.002
    for i in range(200):  # 0.4 s of a roll rate growing at 10 rad/s^2, 40 filter time constants
        w = 10.0 * i * dt
        tk.tick_control(
            st.kernel,
            10.0 + i * dt,
            3,
            PHASE_NONE,
            Attitude((1.0, 0.0, 0.0, 0.0), (w, 0.0, 0.0), 1.0, 0.0),
            refs,
            tk.NO_FLIP,
        )
    w_dot = st.kernel[tk.STACK.S + tk.S_W_DOT : tk.STACK.S + tk.S_W_DOT + 3]
    np.testing.assert_allclose(w_dot, [10.0, 0.0, 0.0], atol=1e-6)
    att = Attitude((1.0, 0.0, 0.0, 0.0), (5.0, 0.0, 0.0), 1.0, 0.0)
    tk.tick_control(st.kernel, 11.0, 3, PHASE_NONE, att, refs, tk.NO_FLIP)  # 0.6 s later: a gap
    assert st.kernel[tk.STACK.S + tk.S_W_DOT] == 0.0
