"""The best flight found from a release: is a throw recoverable at all?

``analysis/limits.py`` bounds what *any* strategy can do, but it takes the torque and thrust
limits independently and so stays optimistic. This module looks from the other side: it
searches for one rotor-command sequence that keeps the vehicle off the ground, flown through
the simulator's own dynamics (``world/dynamics.physics_step``: (1)–(7) with motor lag, thrust
saturation, rotor drag and the ground). A sequence found is a constructive proof that the
throw was recoverable (in this model of the vehicle); none found proves nothing.

Search. Thrust commands are piecewise constant per rotor over ``segment`` s, for ``horizon``
s after release (rotors at idle for the first ``idle_time`` s: the variant "for a stack that
must first detect the release", e.g. with (29)'s measured latency; 0 = physics only). The
objective is the smooth minimum of the height over the horizon (−1/β log mean exp(−β z)),
flown far above the ground (so that a sequence that would touch it still has a gradient) and
maximised with L-BFGS-B within [f_min, f_max] from a few starting sequences; the result is
then re-flown exactly, ground included, and its true lowest height reported. The objective
also penalises (weight ``end_weight``, per unit of each guard) an end state outside 0.8 of
the paper's stage-3 guards, or below 1.25 of the height ``EndState`` asks for. A flight
counts as a recovery only if it never touches the ground and ends inside ``EndState``.

The world flown is the nominal one (calm, level ground), or a throw's own true world
(``world``: its vehicle, ground and wind, as ``best_flight_of_throw`` takes them from a
campaign): then the heights are above its possibly sloped ground, straight below.

Omitted: sensing (the commands know the release state exactly), and anything after the
horizon.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.optimize import minimize

from ..vehicle import G, VehicleParams
from ..world import dynamics as dyn
from ..world.world import WorldParams, load_world_params


@dataclass(frozen=True, slots=True)
class BestFlight:
    """The best command sequence found, and how it flies."""

    lowest_height: float  # m, true lowest centre-of-mass height over the horizon
    touches_ground: bool  # the centre of mass reached the ground's contact height
    recovered: bool  # no contact, and the end state meets ``EndState`` (the paper's stage-3 entry)
    final_height: float  # m, at the end of the horizon
    final_vz: float  # m/s, vertical velocity at the end of the horizon
    final_tilt: float  # rad, tilt at the end of the horizon
    final_rate_xy: float  # rad/s, |ω_xy| at the end of the horizon
    commands: np.ndarray  # N, (n_segments, 4) rotor commands after the idle time
    segment: float  # s, length of one command segment
    idle_time: float  # s, rotors at idle after release before the commands start


@dataclass(frozen=True, slots=True)
class EndState:
    """Where the found flight must be at the end of the horizon to count as a recovery: the
    paper's guards for stage 3 (Sec. III-B: tilt < 20°, roll/pitch rate < 10 rad/s,
    |ż| < 0.3 m/s), at a height the range sensor sees; from there stage 3 holds height."""

    tilt: float = math.radians(20.0)  # rad
    rate: float = 10.0  # rad/s, |ω_xy|
    speed: float = 0.3  # m/s, |ż|
    # m, centre-of-mass height: the range sensor's 0.2 m minimum above the 0.05 m contact
    # height, so that the stack's height filter can take over
    height: float = 0.25


def _end_state(s) -> tuple[float, float, float]:
    """(tilt rad, vertical velocity m/s, |ω_xy| rad/s) of a simulation vector."""
    qx, qy = float(s[dyn.S_X + 7]), float(s[dyn.S_X + 8])
    tilt = math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (qx * qx + qy * qy))))
    return tilt, float(s[dyn.S_X + 5]), math.hypot(float(s[dyn.S_X + 10]), float(s[dyn.S_X + 11]))


def _steps(horizon: float, segment: float, idle_time: float, dt: float) -> tuple[int, int, int]:
    """(physics steps per segment, idle steps, segments) of a search."""
    per = max(1, int(round(segment / dt)))
    n_idle = int(round(idle_time / dt))
    return per, n_idle, max(1, int(math.ceil((horizon - n_idle * dt) / (per * dt) - 1e-9)))


def n_segments(
    horizon: float, segment: float = 0.03, idle_time: float = 0.0, physics_rate_hz: float = 1000.0
) -> int:
    """Rows of a command sequence (a starting sequence must have this many) for these settings."""
    return _steps(horizon, segment, idle_time, 1.0 / physics_rate_hz)[2]


@njit(cache=True)
def _step(s, f, k, kg, n0, n, z_out):
    """World step n0 + n, as the world takes it (``dynamics.physics_steps``: a gust's wind set
    first; due at once, so exactly one step), then the height above the ground of ``kg`` into
    z_out[n]."""
    dyn.physics_steps(s, f, k, n0 + n, k[dyn.K_H], 0.0, math.inf)
    z_out[n] = dyn.height_above_ground(s[0], s[1], s[2], kg)


@njit(cache=True)
def _rollout(s0, commands, steps_per_segment, n_idle, idle, k, kg, n0, z_out):
    """Fly s0 (copied, at world step n0) with ``n_idle`` idle steps, then each command row for
    ``steps_per_segment`` steps; heights above the ground of ``kg`` after each step into z_out."""
    s = s0.copy()
    f = np.empty(4)
    n = 0
    for _i in range(n_idle):
        f[:] = idle
        _step(s, f, k, kg, n0, n, z_out)
        n += 1
    for j in range(commands.shape[0]):
        for _i in range(steps_per_segment):
            _step(s, commands[j], k, kg, n0, n, z_out)
            n += 1
    return s


def best_flight(
    release,
    vehicle: VehicleParams,
    *,
    horizon: float = 1.2,
    segment: float = 0.03,
    idle_time: float = 0.0,
    beta: float = 40.0,
    max_iter: int = 60,
    physics_rate_hz: float = 1000.0,
    starts: list[np.ndarray] | None = None,
    end: EndState = EndState(),
    end_weight: float = 1.0,
    world: WorldParams | None = None,
) -> BestFlight:
    """The best sequence found from ``release`` (a ``world.truth.TruthState``, e.g.
    ``World.release_truth``) for the true ``vehicle``. ``starts``: extra starting sequences
    (n_segments, 4) in N. ``world``: the ground and wind flown (None: the nominal ground, calm)."""
    dt = 1.0 / physics_rate_hz
    ground = (world or load_world_params()).ground
    wind = world.wind if world is not None else dyn.CALM
    coeffs = dyn.Coeffs.of(vehicle, dt, ground, wind)
    # the search flies far above the ground (the dynamics do not depend on height), so that
    # heights below it still have a gradient
    k_search = dyn.Coeffs.of(vehicle, dt, dyn.NO_GROUND, wind).vec
    lift = 1000.0  # m
    aim = 0.8  # the end-state terms aim inside the guards, so that the optimum is not on them
    t0 = float(release.t)  # s, world time of the release (a gust is timed in it)
    n0 = int(round(t0 / dt))  # the world step the release ends
    x = dyn.state_from_arrays(release.p_W, release.v_W, release.q_WB, release.omega_B)
    w0 = tuple(wind.at(t0)) if wind.gusty else wind.mean_W
    s0 = dyn.new_sim_vector(x, tuple(np.asarray(release.thrusts, float)), w0, w0, coeffs)
    per, n_idle, n_seg = _steps(horizon, segment, idle_time, dt)
    z = np.empty(n_idle + n_seg * per)
    lo, hi = vehicle.thrust_min, vehicle.thrust_max

    s_search = s0.copy()
    s_search[dyn.S_X + 2] += lift

    def fly(u, start, k):
        cmds = np.ascontiguousarray(np.asarray(u, float).reshape(n_seg, 4))
        return _rollout(start, cmds, per, n_idle, lo, k, coeffs.vec, n0, z)

    def height(s):  # m, above the ground straight below
        return float(dyn.height_above_ground(s[dyn.S_X], s[dyn.S_X + 1], s[dyn.S_X + 2], coeffs.vec))

    def cost(u):  # minus the smooth minimum of the heights, plus the end-state terms (module doc)
        s = fly(u, s_search, k_search)
        m = float(z.min()) - lift
        soft = m - math.log(float(np.mean(np.exp(-beta * (z - lift - m))))) / beta
        tilt, vz, rate = _end_state(s)
        over = (max(0.0, tilt - aim * end.tilt) / end.tilt) ** 2 + (
            max(0.0, abs(vz) - aim * end.speed) / end.speed
        ) ** 2
        over += (max(0.0, rate - aim * end.rate) / end.rate) ** 2
        over += (max(0.0, end.height / aim - (height(s) - lift)) / end.height) ** 2
        return -soft + end_weight * over

    guesses = [np.full((n_seg, 4), vehicle.hover_thrust), np.full((n_seg, 4), hi)]
    for g in starts or []:
        g = np.asarray(g, float)
        if g.shape != (n_seg, 4):
            raise ValueError(f"a starting sequence must have shape ({n_seg}, 4), got {g.shape}")
        guesses.append(g)
    best_u, best_c = None, math.inf
    for g in guesses:
        res = minimize(
            cost,
            np.clip(g, lo, hi).ravel(),
            method="L-BFGS-B",
            bounds=[(lo, hi)] * (4 * n_seg),
            options={"maxiter": max_iter, "eps": 1e-4},
        )
        if res.fun < best_c:
            best_c, best_u = float(res.fun), res.x
    s = fly(best_u, s0, coeffs.vec)  # the exact flight, ground included
    lowest = float(z.min())
    tilt, vz, rate = _end_state(s)
    touches = lowest <= ground.contact_height + 1e-9
    return BestFlight(
        lowest_height=lowest,
        touches_ground=bool(touches),
        recovered=bool(
            not touches
            and tilt < end.tilt
            and abs(vz) < end.speed
            and rate < end.rate
            and height(s) > end.height
        ),
        final_height=height(s),
        final_vz=vz,
        final_tilt=tilt,
        final_rate_xy=rate,
        commands=np.asarray(best_u).reshape(n_seg, 4),
        segment=per * dt,
        idle_time=n_idle * dt,
    )


def release_state(scenario, world_seed: int, vehicle: VehicleParams, spec=None):
    """The true state at release of ``scenario`` flown with world seed ``world_seed``: the
    same as in ``sim.run_throw`` (the hand's random draws come first from that seed). With
    ``spec`` (a ``world.spec.WorldSpec``) in that true world, built as ``sim.build_world``
    builds it (its hand, a rest on the ground first); ``vehicle`` is then ``spec.vehicle``."""
    from ..world.world import World

    rng = np.random.default_rng(world_seed)
    if spec is None:
        world = World(scenario, vehicle, [], rng)
    else:
        from ..sim import build_world

        world, _ = build_world(scenario, spec, rng, camera=False)
    idle = np.full(4, vehicle.thrust_min)
    while world.release_truth is None:
        world.step(idle)
    return world.release_truth


def stack_commands(
    log, t_release: float, idle_time: float, segment: float, n_seg: int, vehicle: VehicleParams
) -> np.ndarray:
    """The stack's rotor commands of a recorded run (``ThrowResult.log``), averaged per
    segment after release + ``idle_time``: a starting sequence for ``best_flight``."""
    t = log["t"].to_numpy() - t_release
    cmd = log[["est_f1", "est_f2", "est_f3", "est_f4"]].to_numpy(dtype=float)
    out = np.full((n_seg, 4), vehicle.hover_thrust)
    for j in range(n_seg):
        m = (t >= idle_time + j * segment) & (t < idle_time + (j + 1) * segment)
        if m.any() and np.isfinite(cmd[m]).all():
            out[j] = cmd[m].mean(axis=0)
    return np.clip(out, vehicle.thrust_min, vehicle.thrust_max)


def best_flight_of_throw(
    envelope: str,
    master_seed: int,
    index: int,
    *,
    detection: bool = True,
    horizons: tuple[float, ...] = (1.5, 1.2),
    segment: float = 0.03,
    max_iter: int = 60,
    campaign=None,
) -> dict:
    """``best_flight`` for throw ``index`` of a campaign (``sim.throw_seed``), started from the
    commands of the default stack (stages 1–3) on that throw; with ``detection`` the rotors
    idle for its measured launch latency first. Tries each horizon until one flight
    recovers. Returns a JSON-safe row (``stack_outcome``: that stages-1–3 flight's).

    ``campaign`` (a ``campaign.spec.CampaignSpec``; then it gives envelope and seed): the
    throw as that campaign flew it, in its true world (``campaign.flight.world_for``: the
    spread's vehicle, ground, wind and sensors), the stack with the campaign's ``--set``;
    the search flies the true vehicle. Without it: the nominal world and vehicle."""
    from ..sim import run_throw, throw_seed
    from ..vehicle import load_vehicle
    from ..world.scenario import throw_for_index

    world = overrides = None
    if campaign is None:
        scenario = throw_for_index(envelope, master_seed, index)
        vehicle = load_vehicle()
    else:
        from ..campaign.flight import scenario_for, world_for

        envelope, master_seed = campaign.envelope, campaign.seed
        scenario, world = scenario_for(campaign, index), world_for(campaign, index)
        vehicle, overrides = world.vehicle, dict(campaign.config_overrides) or None
    seed = throw_seed(master_seed, index)
    flown = run_throw(
        scenario,
        seed=seed,
        vo="none",
        duration=max(horizons) + 0.2,
        record=True,
        world=world,
        config_overrides=overrides,
    )
    latency = float(flown.metrics["launch_latency"])
    idle = latency if detection and math.isfinite(latency) else 0.0
    release = release_state(scenario, seed, vehicle, world)
    best = None
    for h in horizons:
        start = stack_commands(
            flown.log, flown.t_release, idle, segment, n_segments(h, segment, idle), vehicle
        )
        b = best_flight(
            release,
            vehicle,
            horizon=h,
            segment=segment,
            idle_time=idle,
            max_iter=max_iter,
            starts=[start],
            world=None if world is None else world.world,
        )
        if best is None or (b.recovered, b.lowest_height) > (best.recovered, best.lowest_height):
            best = b
        if b.recovered:
            break
    return {
        "index": index,
        "world": "nominal" if world is None else "campaign's true world",
        "thrust_to_weight": sum(vehicle.thrust_gain) * vehicle.thrust_max / (vehicle.mass * G),
        "stack_outcome": flown.outcome.value,
        "idle_time_s": float(best.idle_time),
        "best_flight_recovers": bool(best.recovered),
        "lowest_height_m": float(best.lowest_height),
        "touches_ground": bool(best.touches_ground),
        "final_height_m": float(best.final_height),
        "final_vz_mps": float(best.final_vz),
        "final_tilt_deg": math.degrees(best.final_tilt),
        "final_rate_xy_radps": float(best.final_rate_xy),
    }
