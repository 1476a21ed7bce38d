"""The five-stage recovery supervisor, paper Sec. III-B (and its re-initialisation, issue 4).

Stages (``Stage``) and the guard that leaves each one, with the paper's thresholds:

    0 IDLE               waiting for launch (29); rotors at idle
    1 ATTITUDE           attitude control, c = g         → 2 when tilt < 20° and |ω_xy| < 10 rad/s
    2 VERTICAL_VELOCITY  + vertical velocity control     → 3 when |ż| < 0.3 m/s
    3 HEIGHT             + height control, drifting      → 4 when vision is initialised
    4 VELOCITY           + horizontal velocity control   → 5 when |v_xy| < 0.2 m/s
    5 POSITION           position and heading lock

A stage whose exit condition already holds is left in the same tick ("stages 1, 2 and 4 might
be skipped entirely"), so one ``update`` can enter several stages; every entry is an event.

Entry actions (explicit, in ``_ENTRY``; the stack implements them through ``StageActions``):
entering 2 initialises the height filter; entering 3 takes the current height as reference;
entering 5 locks position and heading; leaving 4–5 downwards resets vision so that it
re-initialises.

Fallbacks (not in the paper, which ends at stage 5; issue 4 asks for them):
- in stages 2–5, a tilt above ``fallback_tilt`` (range sensor no longer on the ground,
  e.g. after a commanded flip) drops to stage 1;
- in stages 4–5, vision not ready (tracking lost) or diverged drops to stage 3, or to stage 1
  if the attitude is not level by the 1→2 guard; the normal guards then climb again;
- a commanded open-loop manoeuvre (a flip, issue 4) holds stage 1 while it flies: the
  stack flies it, and when it ends stage 1 recovers as from a throw.

Gain masks of (8) per stage, exactly as Sec. III-B: stage 2 P_pos = 0 and d_xy = 0 (vertical
velocity only); stage 3 p_xy = d_xy = 0; stage 4 p_xy = 0; stage 5 all gains.

The guards are pure predicates; ``Supervisor`` only remembers the stage, its entry time and
the event log. Time is the simulated clock of the observations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from typing import Protocol

from ...config import check_positive, check_range, check_nonnegative
from ..control.position import FULL_MASK, GainMask


class Stage(IntEnum):
    """Recovery stages of Sec. III-B; IDLE is the time before launch."""

    IDLE = 0
    ATTITUDE = 1
    VERTICAL_VELOCITY = 2
    HEIGHT = 3
    VELOCITY = 4
    POSITION = 5


# Terms of (8) active per stage (Sec. III-B). None: no position controller (c fixed, stage 1).
STAGE_GAIN_MASKS: dict[Stage, GainMask | None] = {
    Stage.IDLE: None,
    Stage.ATTITUDE: None,
    Stage.VERTICAL_VELOCITY: GainMask(p_xy=False, p_z=False, d_xy=False, d_z=True),
    Stage.HEIGHT: GainMask(p_xy=False, p_z=True, d_xy=False, d_z=True),
    Stage.VELOCITY: GainMask(p_xy=False, p_z=True, d_xy=True, d_z=True),
    Stage.POSITION: FULL_MASK,
}


@dataclass(frozen=True, slots=True)
class SupervisorParams:
    """Stage thresholds (source: control.yaml, section ``supervisor``)."""

    tilt_threshold: float  # rad, 1→2: tilt below this (paper: 20°)
    rate_xy_threshold: float  # rad/s, 1→2: |[p, q]| below this (paper: 10 rad/s)
    z_dot_threshold: float  # m/s, 2→3: |ż| below this (paper: 0.3 m/s)
    v_xy_threshold: float  # m/s, 4→5: |v_xy| below this (paper: 0.2 m/s)
    height_settle_time: float  # s, 2→3 only once the height filter has run this long since init
    fallback_tilt: float  # rad, stages 2–5: tilt above this drops to stage 1

    def __post_init__(self) -> None:
        check_range("tilt_threshold", self.tilt_threshold, 0.0, math.pi)
        check_positive("rate_xy_threshold", self.rate_xy_threshold)
        check_positive("z_dot_threshold", self.z_dot_threshold)
        check_positive("v_xy_threshold", self.v_xy_threshold)
        check_nonnegative("height_settle_time", self.height_settle_time)
        check_range("fallback_tilt", self.fallback_tilt, self.tilt_threshold, math.pi)


@dataclass(slots=True)
class Observation:
    """What the guards look at, from on-board estimates only (the stack fills one per tick)."""

    t: float = 0.0  # s
    launched: bool = False  # launch detector (29) has fired
    attitude_ok: bool = False  # IMU attitude estimator initialised (gravity direction known)
    tilt: float = math.nan  # rad, angle between ê_z^B and e_z^W of the attitude in use
    omega_xy: float = math.nan  # rad/s, |[p, q]| measured
    height_ok: bool = False  # height filter initialised and settled
    z_dot: float = math.nan  # m/s, vertical velocity estimate in use
    vision_ready: bool = False  # visual-inertial estimate initialised and healthy
    vision_diverged: bool = False  # visual-inertial estimate reports divergence
    v_xy: float = math.nan  # m/s, |v_xy| from the visual-inertial estimate
    manoeuvre: bool = False  # a commanded open-loop manoeuvre (flip) is flying: hold stage 1


# ---- guards: pure predicates named after the paper's thresholds --------------------------


def attitude_is_level(tilt: float, omega_xy: float, p: SupervisorParams) -> bool:
    """1→2 (Sec. III-B 1): tilt < 20° and |ω_xy| < 10 rad/s: the range sensor sees the ground."""
    return tilt < p.tilt_threshold and omega_xy < p.rate_xy_threshold


def vertical_velocity_is_small(z_dot: float, height_ok: bool, p: SupervisorParams) -> bool:
    """2→3 (Sec. III-B 2): |ż| < 0.3 m/s, from a settled height filter."""
    return height_ok and abs(z_dot) < p.z_dot_threshold


def vision_is_initialised(vision_ready: bool, vision_diverged: bool) -> bool:
    """3→4 (Sec. III-B 3): the visual-inertial estimate is initialised (and not diverged)."""
    return vision_ready and not vision_diverged


def horizontal_velocity_is_small(v_xy: float, p: SupervisorParams) -> bool:
    """4→5 (Sec. III-B 4): |v_xy| < 0.2 m/s."""
    return v_xy < p.v_xy_threshold


def attitude_is_lost(tilt: float, p: SupervisorParams) -> bool:
    """Fallback in stages 2–5: tilted beyond ``fallback_tilt`` (or no attitude at all)."""
    return not tilt <= p.fallback_tilt  # NaN counts as lost


class StageActions(Protocol):
    """Entry actions the supervisor asks for; the on-board stack implements them."""

    def init_height_filter(self, t: float) -> None: ...  # entering stage 2

    def set_reference_height(self, t: float) -> None: ...  # entering stage 3

    def lock_position_and_heading(self, t: float) -> None: ...  # entering stage 5

    def reset_vision(self, t: float) -> None: ...  # leaving stages 4–5 downwards


class _NoActions:
    def init_height_filter(self, t: float) -> None:
        pass

    def set_reference_height(self, t: float) -> None:
        pass

    def lock_position_and_heading(self, t: float) -> None:
        pass

    def reset_vision(self, t: float) -> None:
        pass


Event = tuple[float, str, str]  # (t in s, name, detail)


class Supervisor:
    """Stage machine of Sec. III-B. ``update(obs)`` once per control tick."""

    def __init__(self, params: SupervisorParams, actions: StageActions | None = None) -> None:
        self.params = params
        self.actions: StageActions = actions if actions is not None else _NoActions()
        # the event log, in time order; stage entries are named "stage N" (N = 0..5), and
        # the owner (the on-board stack) appends its own events here too
        self.events: list[Event] = []
        self.entries: list[tuple[float, Stage]] = []  # (t, stage entered), in order
        self.reset()

    def reset(self) -> None:
        self.stage = Stage.IDLE
        self._s = 0  # int copy of the stage: IntEnum comparisons are slow on the 500 Hz path
        self.t_entry = math.nan
        self.events.clear()
        self.entries.clear()

    def time_in_stage(self, t: float) -> float:
        """Simulated seconds since the current stage was entered (NaN before launch)."""
        return t - self.t_entry

    # ---- transitions ---------------------------------------------------------------------

    def _enter(self, new: Stage, t: float, why: str) -> None:
        old = self.stage
        self.stage = new
        self._s = int(new)
        self.t_entry = t
        self.entries.append((t, new))
        self.events.append((t, f"stage {int(new)}", f"{new.name} <- {int(old)} {old.name}: {why}"))
        a = self.actions
        if old >= Stage.VELOCITY and new < Stage.VELOCITY:
            a.reset_vision(t)
        if new == Stage.VERTICAL_VELOCITY:
            a.init_height_filter(t)
        elif new == Stage.HEIGHT:
            a.set_reference_height(t)
        elif new == Stage.POSITION:
            a.lock_position_and_heading(t)

    def update(self, obs: Observation) -> Stage:
        """Advance the stage machine on one observation; returns the stage now active."""
        p = self.params
        t = obs.t
        if self._s == 0:  # IDLE
            if not (obs.launched and obs.attitude_ok):
                return self.stage
            self._enter(Stage.ATTITUDE, t, "launch detected")
        if obs.manoeuvre:
            if self._s != 1:
                self._enter(Stage.ATTITUDE, t, "commanded manoeuvre")
            return self.stage
        # fallbacks
        if self._s >= 2 and attitude_is_lost(obs.tilt, p):
            self._enter(Stage.ATTITUDE, t, f"attitude lost: tilt {math.degrees(obs.tilt):.1f} deg")
        elif self._s >= 4 and not vision_is_initialised(obs.vision_ready, obs.vision_diverged):
            why = "vision diverged" if obs.vision_diverged else "vision lost"
            if attitude_is_level(obs.tilt, obs.omega_xy, p):
                self._enter(Stage.HEIGHT, t, why)
            else:
                self._enter(Stage.ATTITUDE, t, why + " and attitude not level")
        # normal progression; a stage whose exit condition already holds is skipped
        while True:
            s = self._s
            if s == 1 and attitude_is_level(obs.tilt, obs.omega_xy, p):
                self._enter(
                    Stage.VERTICAL_VELOCITY,
                    t,
                    f"tilt {math.degrees(obs.tilt):.1f} deg, |omega_xy| {obs.omega_xy:.2f} rad/s",
                )
            elif s == 2 and vertical_velocity_is_small(obs.z_dot, obs.height_ok, p):
                self._enter(Stage.HEIGHT, t, f"|z_dot| {abs(obs.z_dot):.3f} m/s")
            elif s == 3 and vision_is_initialised(obs.vision_ready, obs.vision_diverged):
                self._enter(Stage.VELOCITY, t, "vision initialised")
            elif s == 4 and horizontal_velocity_is_small(obs.v_xy, p):
                self._enter(Stage.POSITION, t, f"|v_xy| {obs.v_xy:.3f} m/s")
            else:
                return self.stage
