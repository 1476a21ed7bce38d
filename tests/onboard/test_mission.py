"""Ground-station commands (onboard/mission.py): the commanded flip and the move of the
locked position, through the stack on synthetic sensors."""

import math

import numpy as np
import pytest
from test_stack import DT, FakeVision, Feeder, V, new_stack

from quadrecover.config import ConfigError
from quadrecover.messages import FlipCommand, MoveCommand
from quadrecover.onboard.mission import Flip, MissionParams, load_mission_data, mission_params
from quadrecover.onboard.recovery.supervisor import Observation, Stage, Supervisor
from quadrecover.onboard.stack import OnboardConfig
from quadrecover.vehicle import G

FLIP = OnboardConfig.load().mission.flip


def in_stage3(vision=None):
    """A stack thrown level and hovering on a 1.2 m range reading: stage 3."""
    st = new_stack(vision=vision)
    f = Feeder(st)
    f.held()
    f.launch()
    f.imu(300, range_m=1.2)
    assert st.stage == Stage.HEIGHT
    return st, f


def test_flip_phases_climb_rotate_done_on_the_integrated_gyro():
    fl = Flip(FLIP, 1.0, "pitch", -1)
    assert fl.update(1.0 + FLIP.climb_time / 2, DT, (0.0, -12.0, 0.0)) == "climb"
    assert fl.turned == 0.0  # the climb does not count
    t = 1.0 + FLIP.climb_time
    n = 0
    while fl.update(t, DT, (0.0, -12.0, 0.0)) == "rotate":
        t += DT
        n += 1
    assert fl.done and fl.turned >= FLIP.angle
    assert n == pytest.approx(FLIP.angle / (12.0 * DT), abs=2)
    assert fl.rate_command() == (0.0, -FLIP.rate, 0.0)


def test_flip_that_does_not_turn_hands_over_after_max_duration():
    fl = Flip(FLIP, 0.0, "roll", 1)
    t = FLIP.climb_time
    while fl.update(t, DT, (0.0, 0.0, 0.0)) != "done":
        t += DT
    assert t - FLIP.climb_time == pytest.approx(FLIP.max_duration, abs=2 * DT)
    assert "timeout" in fl.why


def test_flip_axis_and_direction_are_checked():
    with pytest.raises(ConfigError, match="axis"):
        Flip(FLIP, 0.0, "yaw", 1)
    with pytest.raises(ConfigError, match="direction"):
        Flip(FLIP, 0.0, "roll", 2)


def test_mission_params_are_validated():
    data = load_mission_data()
    assert isinstance(mission_params(data), MissionParams)
    data["flip"]["rate"] = 50.0  # beyond the gyro range
    with pytest.raises(ConfigError, match="flip.rate"):
        mission_params(data)
    data = load_mission_data()
    del data["move"]["speed"]
    with pytest.raises(ConfigError, match="speed"):
        mission_params(data)


def test_supervisor_holds_stage1_while_a_manoeuvre_flies():
    from quadrecover.onboard.stack import OnboardConfig

    sup = Supervisor(OnboardConfig.load().supervisor)
    obs = Observation(
        t=0.0, launched=True, attitude_ok=True, tilt=0.0, omega_xy=0.0, height_ok=True, z_dot=0.0
    )
    sup.update(obs)
    assert sup.stage == Stage.HEIGHT
    obs.manoeuvre = True
    obs.t = 0.1
    sup.update(obs)  # level and slow, but the flip is flying
    assert sup.stage == Stage.ATTITUDE and "commanded manoeuvre" in sup.events[-1][2]
    obs.t = 0.2
    sup.update(obs)
    assert sup.stage == Stage.ATTITUDE
    obs.manoeuvre = False
    obs.t = 0.3
    sup.update(obs)
    assert sup.stage == Stage.HEIGHT  # the normal guards climb again


def test_commanded_flip_climbs_rotates_open_loop_then_recovers_through_the_stages():
    st, f = in_stage3()
    assert st.command(FlipCommand(f.t, "roll", 1))
    f.imu(1)
    assert st.stage == Stage.ATTITUDE
    assert [e for e in st.events if e[1] == "flip_start"]
    f.imu(int(FLIP.climb_time / DT) - 5, acc=(0, 0, 2 * G))
    tel = st.telemetry()
    assert tel["c_des"] == pytest.approx(OnboardConfig.load().control.thrust.c_max)  # full-thrust climb
    assert st.stage == Stage.ATTITUDE
    f.imu(6, acc=(0, 0, 2 * G))  # to the end of the climb
    inverted_c = []
    for _ in range(int(FLIP.angle / (FLIP.rate * DT)) + 20):
        f.imu(1, gyro=(FLIP.rate, 0.0, 0.0), acc=(0, 0, 0.5))
        tel = st.telemetry()
        if any(e[1] == "flip_done" for e in st.events):
            break
        assert st.stage == Stage.ATTITUDE
        assert tel["omega_des_x"] == FLIP.rate and tel["omega_des_y"] == 0.0
        if tel["q_w"] ** 2 + tel["q_z"] ** 2 < 0.5:  # thrust axis below the horizon
            inverted_c.append(tel["c_des"])
    assert any(e[1] == "flip_done" for e in st.events)
    assert inverted_c and max(inverted_c) == pytest.approx(V.c_idle)  # never thrust towards the ground
    # the gyro says it turned ~331 deg: the last ~29 deg are stage 1's (here: the vehicle
    # keeps rolling at 2 rad/s until level); then stages 2 and 3
    tel = st.telemetry()
    tilt = math.acos(1.0 - 2.0 * (tel["q_x"] ** 2 + tel["q_y"] ** 2))
    assert math.radians(20) < tilt < math.radians(40)
    f.imu(int(tilt / (2.0 * DT)), gyro=(2.0, 0.0, 0.0), acc=(0, 0, G))
    f.imu(400, range_m=1.0)
    assert st.stage == Stage.HEIGHT
    names = [e[1] for e in st.events]
    assert names.index("flip_done") < len(names) - 1 - names[::-1].index("stage 3")


def test_flip_is_rejected_before_stage3_and_while_one_is_flying():
    st = new_stack()
    f = Feeder(st)
    f.held()
    assert not st.command(FlipCommand(f.t))
    assert st.events[-1][1] == "command_rejected"
    st, f = in_stage3()
    assert not st.command(FlipCommand(f.t, axis="yaw"))  # rejected with its reason, no exception
    assert "axis" in st.events[-1][2]
    assert st.command(FlipCommand(f.t))
    assert not st.command(FlipCommand(f.t))
    assert "in progress" in st.events[-1][2]


def locked(st, f, vis):
    vis.ready = True
    vis.v_W = np.zeros(3)
    vis.p_W = np.array([1.0, 2.0, 1.2])
    f.imu(50, range_m=1.2)
    assert st.stage == Stage.POSITION


def test_move_slides_the_reference_along_the_locked_heading_at_the_set_speed():
    vis = FakeVision()
    st, f = in_stage3(vis)
    locked(st, f, vis)
    psi = st.telemetry()["psi_ref"]
    p0 = np.array([st.telemetry()[k] for k in ("p_ref_x", "p_ref_y", "p_ref_z")])
    speed = OnboardConfig.load().mission.move.speed
    assert st.command(MoveCommand(f.t, forward=2.0, left=0.0))
    f.imu(250, range_m=1.2)  # 0.5 s
    r_ref, v_ref = st._move_reference(f.t)
    along = np.array([math.cos(psi), math.sin(psi)])
    assert np.dot(np.array(r_ref[:2]) - p0[:2], along) == pytest.approx(0.5 * speed, abs=0.01)
    assert np.array(v_ref[:2]) == pytest.approx(speed * along)
    assert st.telemetry()["a_des_x"] * along[0] + st.telemetry()["a_des_y"] * along[1] > 0  # pulled forward
    f.imu(int(2.0 / speed / DT), range_m=1.2)
    done = [e for e in st.events if e[1] == "move_done"]
    assert done
    end = np.array([st.telemetry()[k] for k in ("p_ref_x", "p_ref_y")])
    assert end == pytest.approx(p0[:2] + 2.0 * along, abs=1e-6)


def test_move_is_rejected_unless_locked_and_within_the_distance_limit():
    vis = FakeVision()
    st, f = in_stage3(vis)
    assert not st.command(MoveCommand(f.t, 1.0))  # stage 3: nothing locked
    locked(st, f, vis)
    limit = OnboardConfig.load().mission.move.max_distance
    assert not st.command(MoveCommand(f.t, limit + 1.0))
    assert not st.command(MoveCommand(f.t, math.nan))
    assert not st.command("land")  # unknown command
    assert [e[1] for e in st.events[-3:]] == ["command_rejected"] * 3
    assert st.command(MoveCommand(f.t, 0.5, left=0.5))


def test_stage3_without_vision_initialised_pushes_along_the_heading_for_parallax():
    p = OnboardConfig.load().stack
    vis = FakeVision()  # never ready
    st = new_stack(vision=vis)
    f = Feeder(st)
    f.held()
    f.launch()
    f.imu(10, range_m=1.2)
    f.imu(150, range_m=1.2)
    assert st.stage == Stage.HEIGHT
    t3 = st.supervisor.t_entry
    axy = []
    while f.t < t3 + p.parallax_delay + p.parallax_period + p.parallax_time + 0.1:
        f.imu(1, range_m=1.2)
        tel = st.telemetry()
        axy.append(
            (
                f.t - t3,
                math.hypot(tel["a_des_x"], tel["a_des_y"]),
                tel["a_des_x"],
                tel["a_des_y"],
                tel["q_z"],
                tel["q_w"],
            )
        )
    pushing = [a for a in axy if a[1] > 1e-9]
    assert pushing and min(a[0] for a in pushing) == pytest.approx(p.parallax_delay, abs=2 * DT)
    assert all(a[1] == pytest.approx(p.parallax_accel) for a in pushing)
    in_first = [a for a in pushing if a[0] < p.parallax_delay + p.parallax_period]
    assert len(in_first) == pytest.approx(p.parallax_time / DT, abs=2)
    _, _, ax, ay, qz, qw = pushing[0]
    psi = 2.0 * math.atan2(qz, qw)  # level: heading from the yaw quaternion
    assert math.atan2(ay, ax) == pytest.approx(psi, abs=1e-6)
    assert sum(e[1] == "parallax_push" for e in st.events) == 2
    # the paper's stage 3: no push; and no push without a vision estimate to initialise
    for stack in (new_stack(vision=FakeVision(), **{"stack.parallax_accel": 0.0}), new_stack()):
        g = Feeder(stack)
        g.held()
        g.launch()
        g.imu(10 + 150 + int((p.parallax_delay + 0.5) / DT), range_m=1.2)
        tel = stack.telemetry()
        assert stack.stage == Stage.HEIGHT and tel["a_des_x"] == 0.0 and tel["a_des_y"] == 0.0
