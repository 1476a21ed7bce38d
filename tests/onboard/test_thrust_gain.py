"""The thrust per command learned in flight (onboard/estimation/thrust_gain.py).

Tuned on outdoor seeds 0 and 1 (README); the flights here use seed 10."""

import math

import numpy as np
import pytest

from quadrecover.config import ConfigError
from quadrecover.onboard.estimation.thrust_gain import (
    T_ETA,
    T_VAR,
    TP_FROM_STAGE,
    TP_ON,
    ThrustGainParams,
    new_thrust_gain_state,
    thrust_gain_params,
    thrust_gain_update,
)
from quadrecover.onboard.stack import OnboardConfig

PARAMS = OnboardConfig.load().control.thrust_adaptation


def _fly(pp, eta_true, n, stage=3, c=9.81, noise=1.0, seed=0):
    st = new_thrust_gain_state(pp)
    rng = np.random.default_rng(seed)
    for _ in range(n):
        thrust_gain_update(st, pp, 0.002, stage, eta_true * c + noise * rng.standard_normal(), c)
    return st


@pytest.mark.parametrize("eta_true", [0.7, 0.833, 1.0, 1.25])
def test_the_gain_converges_within_half_a_second_of_hover(eta_true):
    pp = thrust_gain_params(PARAMS, 0.03)
    st = _fly(pp, eta_true, 250)  # 0.5 s at 500 Hz
    assert st[T_ETA] == pytest.approx(eta_true, rel=0.01)
    assert st[T_VAR] < PARAMS.initial_std**2 / 100


def test_the_motors_lag_delays_what_the_accelerometer_sees():
    """A step of the command: the rotors' collective follows it with the motors' time
    constant, so a vehicle with η = 1 keeps η = 1 when its acceleration follows the lag."""
    pp = thrust_gain_params(PARAMS, 0.03)
    st = new_thrust_gain_state(pp)
    c_rotors, dt = 9.81, 0.002
    for i in range(500):
        c_cmd = 9.81 if i < 100 else 14.0
        thrust_gain_update(st, pp, dt, 3, c_rotors, c_cmd)  # the true rotors, before this step
        c_rotors += (1.0 - math.exp(-dt / 0.03)) * (c_cmd - c_rotors)
    assert st[T_ETA] == pytest.approx(1.0, abs=0.01)


def test_stages_before_the_hold_and_the_paper_setting_never_change_it():
    pp = thrust_gain_params(PARAMS, 0.03)
    assert _fly(pp, 0.8, 500, stage=pp[TP_FROM_STAGE] - 1)[T_ETA] == 1.0
    assert _fly(pp, 0.8, 500, c=1.0)[T_ETA] == 1.0  # near idle: nothing to learn
    off = pp.copy()
    off[TP_ON] = 0.0
    assert _fly(off, 0.8, 500)[T_ETA] == 1.0
    assert _fly(pp, 0.1, 2000, noise=0.0)[T_ETA] == PARAMS.min_gain  # clipped to its bounds


def test_bad_parameters_are_refused_by_name():
    base = dict(
        enabled=True,
        initial_std=0.2,
        drift_std=0.01,
        measurement_std=1.0,
        min_gain=0.5,
        max_gain=2.0,
        min_collective=3.0,
        from_stage=3,
    )
    for key, bad in (
        ("initial_std", 0.0),
        ("measurement_std", math.nan),
        ("min_gain", 1.5),
        ("from_stage", 1),
    ):
        with pytest.raises(ConfigError, match=key if key != "min_gain" else "min_gain"):
            ThrustGainParams(**{**base, key: bad})


@pytest.mark.parametrize("mass_factor", [0.8, 1.2])
def test_a_vehicle_heavier_or_lighter_than_believed_holds_its_height(mass_factor):
    """Outdoor seed 10 (not a tuning seed): the world's vehicle ±20 % in mass. The stack's
    belief is unchanged; its η reaches 1/mass_factor within 0.5 s of stage 3 and the hold
    stays within its 0.1 m; with the paper's setting (no adaptation, no vertical integral) it
    does not, and the vertical integral alone removes the PD hold's offset too."""
    from quadrecover.sim import run_throw, throw_seed
    from quadrecover.world.scenario import throw_for_index
    from quadrecover.world.spec import world_spec

    world = world_spec({"vehicle.mass": 0.43 * mass_factor})
    for index in (0, 1):
        scenario = throw_for_index("outdoor", 10, index)
        r = run_throw(scenario, seed=throw_seed(10, index), duration=6.0, record=True, world=world)
        assert r.outcome.value == "recovered", (index, r.failure_class)
        t3 = r.t_release + r.metrics["t_stage3"]
        eta = r.log.loc[r.log.t >= t3 + 0.5, "est_thrust_gain"].iloc[0]
        assert eta == pytest.approx(1.0 / mass_factor, rel=0.03), index
        assert r.metrics["hold_height_err_max"] < 0.05

    def without_adaptation(**more):
        overrides = {"control.thrust_adaptation.enabled": False, **more}
        sc = throw_for_index("outdoor", 10, 0)
        return run_throw(sc, seed=throw_seed(10, 0), duration=6.0, world=world, config_overrides=overrides)

    paper = without_adaptation(**{"control.position.i_z": 0.0})
    assert paper.outcome.value != "recovered" and paper.metrics["hold_height_err_max"] > 0.1
    integral = without_adaptation()
    assert integral.outcome.value == "recovered" and integral.metrics["hold_height_err_max"] < 0.1
