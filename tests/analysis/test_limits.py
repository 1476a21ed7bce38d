"""Physical limit: bang-bang lower bounds on levelling and stopping, and unrecoverability."""

import dataclasses
import math

import numpy as np
import pytest

from quadrecover.analysis.limits import (
    IDEAL,
    MOTOR_LAG,
    LimitParams,
    ReleaseState,
    alpha_max,
    detect_29,
    physically_unrecoverable,
    recovery_bound,
    time_to_level,
)
from quadrecover.geometry import q_from_axis_angle
from quadrecover.vehicle import G, load_vehicle
from quadrecover.world.scenario import ThrowScenario

VEHICLE = load_vehicle()
ALPHA = alpha_max(VEHICLE)
LEVEL = (1.0, 0.0, 0.0, 0.0)
UPSIDE_DOWN = (0.0, 1.0, 0.0, 0.0)


def state(q=LEVEL, omega=(0.0, 0.0, 0.0), vz=0.0, height=1.5):
    return ReleaseState(height, (0.0, 0.0, vz), q, omega)


def test_eq7_alpha_max_is_the_allocations_largest_roll_torque_over_inertia():
    f_min, f_max = VEHICLE.thrust_min, VEHICLE.thrust_max
    tau = VEHICLE.allocation.A @ np.array([f_max, f_min, f_min, f_max])  # rotors 1, 4 full: +τ_x
    assert ALPHA == pytest.approx(tau[1] / min(VEHICLE.inertia[:2]), rel=1e-12)
    # no vertex of the thrust box gives more roll/pitch torque
    for bits in range(16):
        f = np.array([f_max if bits >> i & 1 else f_min for i in range(4)])
        t = VEHICLE.allocation.A @ f
        assert abs(t[1]) + abs(t[2]) <= tau[1] + 1e-12


def test_level_and_at_rest_bound_is_zero():
    b = recovery_bound(state(), VEHICLE)
    assert b.t_level == 0.0 and b.t_stage2 == 0.0
    assert b.t_stop == 0.0 and not b.unrecoverable


def test_bigger_rate_takes_longer_to_stop_when_level():
    times = [recovery_bound(state(omega=(w, 0.0, 0.0)), VEHICLE).t_level for w in (0.0, 5.0, 10.0, 14.0)]
    assert times == sorted(times) and times[0] == 0.0
    assert times[-1] == pytest.approx(14.0 / ALPHA)  # just braking the rotation at α_max


def test_yaw_rate_alone_needs_no_levelling():
    assert recovery_bound(state(omega=(0.0, 0.0, 14.0)), VEHICLE).t_level == 0.0


def test_upside_down_at_rest_is_a_pi_rotation_under_max_torque():
    b = recovery_bound(state(q=UPSIDE_DOWN), VEHICLE)
    assert b.t_level == pytest.approx(2.0 * math.sqrt(math.pi / ALPHA), rel=1e-12)
    for axis in ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.6, 0.8, 0.0)):  # any upside-down attitude
        q = tuple(q_from_axis_angle(np.array(axis), math.pi))
        assert recovery_bound(state(q=q), VEHICLE).t_level >= 2.0 * math.sqrt(math.pi / ALPHA) - 1e-9


def test_time_to_level_general_case_agrees_with_closed_form():
    for tilt, rate in [(math.pi, 0.0), (2.0, 5.0), (1.0, 30.0), (0.3, 0.0)]:
        closed = time_to_level(tilt, rate, ALPHA)
        general = time_to_level(tilt, rate, ALPHA, 0.0, 1e-12)  # takes the bisection path
        assert general == pytest.approx(closed, rel=1e-6, abs=1e-9)


def test_looser_targets_give_shorter_bounds():
    assert time_to_level(math.pi, 3.0, ALPHA, math.radians(20), 10.0) < time_to_level(math.pi, 3.0, ALPHA)


def test_falling_level_vehicle_without_drag_matches_closed_form():
    no_drag = dataclasses.replace(VEHICLE, rotor_drag=(0.0, 0.0), vertical_drag=0.0)
    a_up = 4.0 * VEHICLE.thrust_max / VEHICLE.mass - G
    v = -5.0
    b = recovery_bound(state(vz=v, height=3.0), no_drag, LimitParams(dt=1e-4))
    assert b.z_min_upper == pytest.approx(3.0 - v * v / (2.0 * a_up), abs=2e-3)
    assert b.t_z_min == pytest.approx(-v / a_up, abs=1e-3)
    assert not b.unrecoverable


def test_fast_fall_close_to_the_ground_is_unrecoverable():
    bad, detail = physically_unrecoverable(state(vz=-8.0, height=1.0), VEHICLE)
    assert bad and detail["best-case lowest height (m)"] < 0.0
    ok, _ = physically_unrecoverable(state(vz=-1.0, height=1.5), VEHICLE)
    assert not ok


def test_upside_down_is_worse_than_level_for_the_same_fall():
    level = recovery_bound(state(vz=-3.0, height=1.2), VEHICLE)
    flipped = recovery_bound(state(q=UPSIDE_DOWN, vz=-3.0, height=1.2), VEHICLE)
    assert flipped.z_min_upper < level.z_min_upper
    assert flipped.t_stop > level.t_stop


def test_physically_unrecoverable_takes_a_throw_scenario():
    sc = ThrowScenario.build(1.0, UPSIDE_DOWN, (0.0, 0.0, 0.0), (0.0, 0.0, -6.0))
    bad, detail = physically_unrecoverable(sc, VEHICLE)
    assert bad and detail["release height (m)"] == 1.0


# ---- motor lag and the (29) detection-delay variant ----------------------------------------

TAU = VEHICLE.motor_time_constant
NO_DRAG = dataclasses.replace(VEHICLE, rotor_drag=(0.0, 0.0), vertical_drag=0.0)


def lag_integral(t):  # Λ(t) = ∫ (1 − e^{−u/τ}) du
    return t - TAU * (1.0 - math.exp(-t / TAU))


def lag_double_integral(t):  # ∫ Λ
    return 0.5 * t * t - TAU * t + TAU * TAU * (1.0 - math.exp(-t / TAU))


def test_motor_lag_rotation_from_rest_matches_closed_form():
    # GIVEN rest, no final-rate limit WHEN the rotors lag from idle THEN the angle covered by
    # T is α ∫Λ(T) (the speed grows as α Λ(t)); the bound T solves α ∫Λ(T) = D
    for D in (0.3, 1.0, math.pi):
        T = time_to_level(D, 0.0, ALPHA, 0.0, 1e9, tau=TAU)
        assert ALPHA * lag_double_integral(T) == pytest.approx(D, rel=1e-3)
        assert T > math.sqrt(2.0 * D / ALPHA)  # slower than instantaneous motors


def test_motor_lag_bound_tends_to_the_ideal_one():
    for tilt, rate in [(math.pi, 0.0), (2.0, 5.0), (1.0, 30.0)]:
        ideal = time_to_level(tilt, rate, ALPHA)
        assert time_to_level(tilt, rate, ALPHA, tau=1e-6) == pytest.approx(ideal, rel=1e-3, abs=1e-5)
        assert time_to_level(tilt, rate, ALPHA, tau=TAU) > ideal


def test_motor_lag_braking_a_level_fall_matches_closed_form():
    # GIVEN a level vehicle falling at 5 m/s, no drag, rotors at idle at release: the best
    # vertical acceleration is c_min − g + (c_max − c_min)(1 − e^{−t/τ}), so
    # v(t) = v0 + (c_min − g) t + (c_max − c_min) Λ(t) and z = z0 + v0 t + (c_min − g) t²/2 + (c_max − c_min) ∫Λ
    c_min = 4.0 * VEHICLE.thrust_min / VEHICLE.mass
    c_max = 4.0 * VEHICLE.thrust_max / VEHICLE.mass
    v0, z0 = -5.0, 3.0

    def v(t):
        return v0 + (c_min - G) * t + (c_max - c_min) * lag_integral(t)

    lo, hi = 0.0, 2.0
    for _ in range(100):  # v increases after its minimum; v(0) < 0 < v(2)
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if v(mid) < 0.0 else (lo, mid)
    t_stop = hi
    z_stop = z0 + v0 * t_stop + 0.5 * (c_min - G) * t_stop**2 + (c_max - c_min) * lag_double_integral(t_stop)
    b = recovery_bound(state(vz=v0, height=z0), NO_DRAG, LimitParams(dt=1e-4, motor_lag=True))
    assert b.z_min_upper == pytest.approx(z_stop, abs=2e-3)
    assert b.t_z_min == pytest.approx(t_stop, abs=1e-3)
    ideal = recovery_bound(state(vz=v0, height=z0), NO_DRAG, LimitParams(dt=1e-4))
    assert b.z_min_upper < ideal.z_min_upper


def test_detection_delay_spins_torque_free_then_bounds_from_there():
    # GIVEN a level release spinning about the body x axis (a principal axis: the torque-free
    # motion is a constant rotation) WHEN the rotors idle for t_d THEN the tilt at t_d is
    # p0 t_d with rate p0, and the bound continues from that state (rotor lag from t_d)
    p0, t_d = 8.0, 0.04
    b = recovery_bound(state(omega=(p0, 0.0, 0.0)), VEHICLE, detect_29(t_d))
    expected = t_d + time_to_level(p0 * t_d, p0, ALPHA, tau=TAU)
    assert b.t_level == pytest.approx(expected, rel=1e-6)
    assert b.tilt0 == 0.0 and b.rate_xy0 == pytest.approx(p0)  # release values are reported


def test_detection_delay_free_fall_matches_closed_form_while_idle():
    # GIVEN level, at rest, no drag, a long delay WHEN idle THEN z falls as (c_min − g) t²/2
    c_min = 4.0 * VEHICLE.thrust_min / VEHICLE.mass
    t_d = 0.3
    b = recovery_bound(state(height=5.0), NO_DRAG, LimitParams(dt=1e-4, detection_delay=t_d))
    a = G - c_min
    # afterwards the instantaneous-motor bound stops the fall at full thrust
    a_up = 4.0 * VEHICLE.thrust_max / VEHICLE.mass - G
    v_d = a * t_d
    assert b.z_min_upper == pytest.approx(5.0 - 0.5 * a * t_d**2 - v_d**2 / (2.0 * a_up), abs=2e-3)


def test_variants_only_tighten():
    rng = np.random.default_rng(7)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        st = ReleaseState(
            rng.uniform(1.0, 2.0),
            (0.0, 0.0, rng.uniform(-3.0, 1.0)),
            tuple(q),
            tuple(rng.normal(size=3) * 6.0),
        )
        ideal = recovery_bound(st, VEHICLE, IDEAL)
        lag = recovery_bound(st, VEHICLE, MOTOR_LAG)
        det = recovery_bound(st, VEHICLE, detect_29(0.04))
        assert lag.t_stage2 >= ideal.t_stage2 - 1e-9 and lag.z_min_upper <= ideal.z_min_upper + 1e-9
        assert det.z_min_upper <= lag.z_min_upper + 1e-9
    assert recovery_bound(st, VEHICLE, detect_29(0.0)) == lag


def test_limit_params_reject_negative_delay():
    with pytest.raises(ValueError):
        LimitParams(detection_delay=-0.01)


def test_physically_unrecoverable_names_its_variant():
    _, ideal = physically_unrecoverable(state(), VEHICLE)
    _, det = physically_unrecoverable(state(), VEHICLE, detect_29(0.042))
    assert ideal["variant"] == "physics, instantaneous rotors"
    assert "(29)" in det["variant"] and "42.0 ms" in det["variant"]


def test_rate_pointing_away_from_level_tightens_the_bound_but_stays_below_bang_bang():
    # GIVEN 90 deg tilt about body x, rolling at 8 rad/s away from level or towards it
    s0 = 8.0
    q = tuple(q_from_axis_angle(np.array([1.0, 0.0, 0.0]), math.pi / 2))
    away = recovery_bound(state(q=q, omega=(s0, 0.0, 0.0)), VEHICLE)
    toward = recovery_bound(state(q=q, omega=(-s0, 0.0, 0.0)), VEHICLE)
    # THEN turning around costs time and height the speed bound alone did not see
    assert away.t_stage2 > toward.t_stage2 + 0.003
    assert away.z_min_upper < toward.z_min_upper
    # AND it is still a lower bound: the planar bang-bang (stop the roll at α_max, then level)
    over = math.pi / 2 + s0 * s0 / (2.0 * ALPHA)
    planar = s0 / ALPHA + time_to_level(over, 0.0, ALPHA, math.radians(20.0), 10.0)
    assert away.t_stage2 <= planar


# ---- drag: the horizontal-to-vertical coupling and the wind --------------------------------

STRONG_DRAG = dataclasses.replace(VEHICLE, rotor_drag=(1.0, 1.0), vertical_drag=0.0)  # kg/s


def lowest_height_flown(vehicle, q, v0, height, wind=(0.0, 0.0, 0.0), duration=1.5, h=1e-4):
    """Lowest height of a flight at full thrust and a fixed attitude, through the world's
    ``body_derivative`` (its rotor drag on the air-relative velocity): one strategy, which
    every bound must allow."""
    from quadrecover.world.dynamics import Coeffs, body_derivative

    k = Coeffs.of(vehicle, h).vec
    c = 4.0 * vehicle.thrust_max / vehicle.mass
    v, z, lowest = list(v0), height, height
    for _ in range(int(duration / h)):
        a = body_derivative(*v, *q, 0.0, 0.0, 0.0, c, 0.0, 0.0, 0.0, *wind, k, True)[:3]
        z += h * (v[2] + 0.5 * h * a[2])
        v = [v[i] + h * a[i] for i in range(3)]
        lowest = min(lowest, z)
    return lowest


def test_drag_pushes_up_by_up_to_0_84_m_s2_at_6_m_s():
    # GIVEN the world's drag −R D Rᵀ u / m WHEN the air flows horizontally at 6 m/s THEN its
    # vertical part is at most (d_max − d_min)/(2m) · 6 over every attitude, reached at 45° tilt
    from quadrecover.world.dynamics import Coeffs, body_derivative

    k = Coeffs.of(VEHICLE, 1e-3).vec
    drags = (*VEHICLE.rotor_drag, VEHICLE.vertical_drag)
    bound = 0.5 * (max(drags) - min(drags)) / VEHICLE.mass * 6.0
    rng = np.random.default_rng(3)
    pushes = []
    for q in [*(rng.normal(size=(500, 4))), q_from_axis_angle(np.array([0.0, 1.0, 0.0]), math.pi / 4)]:
        q = tuple(np.asarray(q) / np.linalg.norm(q))
        az = body_derivative(6.0, 0.0, 0.0, *q, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, k, True)[2]
        pushes.append(az + G)
    assert max(pushes) <= bound + 1e-12 and max(pushes) == pytest.approx(bound, rel=1e-9)
    assert bound == pytest.approx(0.837, abs=1e-3)


def test_bound_allows_the_drags_upward_push_at_speed():
    # GIVEN a release tilted 45° towards its 10 m/s horizontal speed (the drag then pushes
    # up), strong rotor drag WHEN it flies at full thrust and a fixed attitude THEN it stays
    # above the lowest point of the bound's best case (0.61 m flown; the bound without the
    # coupling gave 0.50 m, so it was not a bound)
    q = tuple(q_from_axis_angle(np.array([0.0, 1.0, 0.0]), math.pi / 4))
    st = ReleaseState(1.0, (10.0, 0.0, -4.0), q, (0.0, 0.0, 0.0))
    flown = lowest_height_flown(STRONG_DRAG, q, st.v_W, st.height)
    assert flown == pytest.approx(0.607, abs=0.01)
    assert flown <= recovery_bound(st, STRONG_DRAG).z_min_upper


def test_bound_in_wind_allows_the_winds_push():
    # GIVEN still air the bound is below what a flight in a 10 m/s wind reaches; with
    # wind_speed = 10 the bound allows it
    q = tuple(q_from_axis_angle(np.array([0.0, 1.0, 0.0]), math.pi / 4))
    st = ReleaseState(1.0, (0.0, 0.0, -4.0), q, (0.0, 0.0, 0.0))
    flown = lowest_height_flown(STRONG_DRAG, q, st.v_W, st.height, wind=(-10.0, 0.0, 0.0))
    assert recovery_bound(st, STRONG_DRAG).z_min_upper < flown
    assert flown <= recovery_bound(st, STRONG_DRAG, LimitParams(wind_speed=10.0)).z_min_upper


def test_limit_params_reject_negative_wind():
    with pytest.raises(ValueError):
        LimitParams(wind_speed=-1.0)
