"""The five-stage recovery supervisor, paper Sec. III-B (and its re-initialisation of vision in flight).

Stages (``Stage``) and the guard that leaves each one, with the paper's thresholds:

    0 IDLE               waiting for launch (29); rotors at idle
    1 ATTITUDE           attitude control, c = g         → 2 when tilt < 20° and |ω_xy| < 10 rad/s
    2 VERTICAL_VELOCITY  + vertical velocity control     → 3 when |ż| < 0.3 m/s
    3 HEIGHT             + height control, drifting      → 4 when vision is initialised
    4 VELOCITY           + horizontal velocity control   → 5 when |v_xy| < 0.2 m/s
    5 POSITION           position and heading lock

A stage whose exit condition already holds is left in the same tick ("stages 1, 2 and 4 might
be skipped entirely"), so one ``update`` can enter several stages; every entry is an event.

Entry actions (the on-board stack's compiled tick, ``onboard/tick.py``, applies them after
each entry; this module is the stage machine only): entering 2 initialises the height filter;
entering 3 takes the current height as reference; entering 5 locks position and heading;
leaving 4–5 downwards resets vision so that it re-initialises.

Fallbacks (not in the paper, which ends at stage 5):
- in stages 2–5, a tilt above ``fallback_tilt`` (range sensor no longer on the ground,
  e.g. after a commanded flip) drops to stage 1;
- in stages 4–5, vision not ready (tracking lost) or diverged drops to stage 3, or to stage 1
  if the attitude is not level by the 1→2 guard; the normal guards then climb again;
- a commanded open-loop manoeuvre (a flip, onboard/mission.py) holds stage 1 while it flies: the
  stack flies it, and when it ends stage 1 recovers as from a throw.

Gain masks of (8) per stage, exactly as Sec. III-B: stage 2 P_pos = 0 and d_xy = 0 (vertical
velocity only); stage 3 p_xy = d_xy = 0; stage 4 p_xy = 0; stage 5 all gains.

The guards are pure predicates; the stage machine is one compiled kernel
(``supervisor_update``, numba) on a two-float state (stage, entry time) that writes the
transitions of a tick into a small buffer, so that the stack's compiled tick runs the same
code. ``Supervisor`` is its Python face: it keeps the event log and calls the entry actions.
Time is the simulated clock of the observations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numba import njit

from ...config import check_nonnegative, check_positive, check_range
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
# (each a compiled kernel on floats, ``*_k``, which the stage machine calls, and a wrapper
# that takes the parameters)


@njit(cache=True)
def attitude_is_level_k(tilt, omega_xy, tilt_threshold, rate_xy_threshold):
    return tilt < tilt_threshold and omega_xy < rate_xy_threshold


@njit(cache=True)
def vertical_velocity_is_small_k(z_dot, height_ok, z_dot_threshold):
    return height_ok and abs(z_dot) < z_dot_threshold


@njit(cache=True)
def vision_is_initialised(vision_ready: bool, vision_diverged: bool) -> bool:
    """3→4 (Sec. III-B 3): the visual-inertial estimate is initialised (and not diverged)."""
    return vision_ready and not vision_diverged


def attitude_is_level(tilt: float, omega_xy: float, p: SupervisorParams) -> bool:
    """1→2 (Sec. III-B 1): tilt < 20° and |ω_xy| < 10 rad/s: the range sensor sees the ground."""
    return attitude_is_level_k(tilt, omega_xy, p.tilt_threshold, p.rate_xy_threshold)


def vertical_velocity_is_small(z_dot: float, height_ok: bool, p: SupervisorParams) -> bool:
    """2→3 (Sec. III-B 2): |ż| < 0.3 m/s, from a settled height filter."""
    return vertical_velocity_is_small_k(z_dot, height_ok, p.z_dot_threshold)


@njit(cache=True)
def horizontal_velocity_is_small_k(v_xy, v_xy_threshold):
    return v_xy < v_xy_threshold


@njit(cache=True)
def attitude_is_lost_k(tilt, fallback_tilt):
    return not tilt <= fallback_tilt  # NaN counts as lost


def horizontal_velocity_is_small(v_xy: float, p: SupervisorParams) -> bool:
    """4→5 (Sec. III-B 4): |v_xy| < 0.2 m/s."""
    return horizontal_velocity_is_small_k(v_xy, p.v_xy_threshold)


def attitude_is_lost(tilt: float, p: SupervisorParams) -> bool:
    """Fallback in stages 2–5: tilted beyond ``fallback_tilt`` (or no attitude at all)."""
    return attitude_is_lost_k(tilt, p.fallback_tilt)


# ---- the stage machine, compiled --------------------------------------------------------

# Why a stage was entered (column TR_REASON of the transitions buffer); the text is in _why.
(
    R_LAUNCH,
    R_MANOEUVRE,
    R_ATTITUDE_LOST,
    R_VISION_LOST,
    R_VISION_LOST_NOT_LEVEL,
    R_LEVEL,
    R_VERTICAL_VELOCITY,
    R_VISION_INITIALISED,
    R_HORIZONTAL_VELOCITY,
) = range(9)
# Transitions buffer: one row per stage entry of a tick (a tick enters at most 7 stages).
TR_T, TR_NEW, TR_OLD, TR_REASON, TR_V1, TR_V2 = range(6)
TR_SIZE = 6
TR_ROWS = 8
# State: the stage (0..5) and the time it was entered.
SUP_STAGE, SUP_T_ENTRY = 0, 1
SUP_SIZE = 2
# Parameters.
SP_TILT, SP_RATE_XY, SP_Z_DOT, SP_V_XY, SP_FALLBACK_TILT = range(5)
SP_SIZE = 5


def supervisor_param_vector(p: SupervisorParams) -> np.ndarray:
    return np.array(
        [p.tilt_threshold, p.rate_xy_threshold, p.z_dot_threshold, p.v_xy_threshold, p.fallback_tilt]
    )


@njit(cache=True)
def _enter(st, tr, n, new, t, reason, v1, v2):
    tr[n, TR_T], tr[n, TR_NEW], tr[n, TR_OLD] = t, new, st[SUP_STAGE]
    tr[n, TR_REASON], tr[n, TR_V1], tr[n, TR_V2] = reason, v1, v2
    st[SUP_STAGE] = new
    st[SUP_T_ENTRY] = t
    return n + 1


@njit(cache=True)
def supervisor_update(
    st,
    pp,
    tr,
    t,
    launched,
    attitude_ok,
    tilt,
    omega_xy,
    height_ok,
    z_dot,
    vision_ready,
    vision_diverged,
    v_xy,
    manoeuvre,
):
    """Advance the stage machine on one observation (the fields of ``Observation``); writes
    the stage entries into the rows of ``tr`` and returns how many there were."""
    n = 0
    if st[SUP_STAGE] == 0:  # IDLE
        if not (launched and attitude_ok):
            return 0
        n = _enter(st, tr, n, 1, t, R_LAUNCH, 0.0, 0.0)
    if manoeuvre:
        if st[SUP_STAGE] != 1:
            n = _enter(st, tr, n, 1, t, R_MANOEUVRE, 0.0, 0.0)
        return n
    level = attitude_is_level_k(tilt, omega_xy, pp[SP_TILT], pp[SP_RATE_XY])
    # fallbacks
    s = st[SUP_STAGE]
    if s >= 2 and attitude_is_lost_k(tilt, pp[SP_FALLBACK_TILT]):
        n = _enter(st, tr, n, 1, t, R_ATTITUDE_LOST, tilt, 0.0)
    elif s >= 4 and not vision_is_initialised(vision_ready, vision_diverged):
        d = 1.0 if vision_diverged else 0.0
        if level:
            n = _enter(st, tr, n, 3, t, R_VISION_LOST, d, 0.0)
        else:
            n = _enter(st, tr, n, 1, t, R_VISION_LOST_NOT_LEVEL, d, 0.0)
    # normal progression; a stage whose exit condition already holds is skipped
    while True:
        s = st[SUP_STAGE]
        if s == 1 and level:
            n = _enter(st, tr, n, 2, t, R_LEVEL, tilt, omega_xy)
        elif s == 2 and vertical_velocity_is_small_k(z_dot, height_ok, pp[SP_Z_DOT]):
            n = _enter(st, tr, n, 3, t, R_VERTICAL_VELOCITY, z_dot, 0.0)
        elif s == 3 and vision_is_initialised(vision_ready, vision_diverged):
            n = _enter(st, tr, n, 4, t, R_VISION_INITIALISED, 0.0, 0.0)
        elif s == 4 and horizontal_velocity_is_small_k(v_xy, pp[SP_V_XY]):
            n = _enter(st, tr, n, 5, t, R_HORIZONTAL_VELOCITY, v_xy, 0.0)
        else:
            return n


def _why(reason: int, v1: float, v2: float) -> str:
    if reason == R_LAUNCH:
        return "launch detected"
    if reason == R_MANOEUVRE:
        return "commanded manoeuvre"
    if reason == R_ATTITUDE_LOST:
        return f"attitude lost: tilt {math.degrees(v1):.1f} deg"
    if reason in (R_VISION_LOST, R_VISION_LOST_NOT_LEVEL):
        why = "vision diverged" if v1 else "vision lost"
        return why if reason == R_VISION_LOST else why + " and attitude not level"
    if reason == R_LEVEL:
        return f"tilt {math.degrees(v1):.1f} deg, |omega_xy| {v2:.2f} rad/s"
    if reason == R_VERTICAL_VELOCITY:
        return f"|z_dot| {abs(v1):.3f} m/s"
    if reason == R_VISION_INITIALISED:
        return "vision initialised"
    return f"|v_xy| {v1:.3f} m/s"


def stage_event(row) -> tuple[float, Stage, Stage, tuple[float, str, str]]:
    """(t, new stage, old stage, log event) of one row of the transitions buffer."""
    t, new, old = float(row[TR_T]), Stage(int(row[TR_NEW])), Stage(int(row[TR_OLD]))
    why = _why(int(row[TR_REASON]), float(row[TR_V1]), float(row[TR_V2]))
    return t, new, old, (t, f"stage {int(new)}", f"{new.name} <- {int(old)} {old.name}: {why}")


Event = tuple[float, str, str]  # (t in s, name, detail)


class Supervisor:
    """Stage machine of Sec. III-B. ``update(obs)`` once per control tick."""

    def __init__(self, params: SupervisorParams) -> None:
        self.params = params
        self.pp = supervisor_param_vector(params)
        # the event log, in time order; stage entries are named "stage N" (N = 0..5), and
        # the owner (the on-board stack) appends its own events here too
        self.events: list[Event] = []
        self.entries: list[tuple[float, Stage]] = []  # (t, stage entered), in order
        self.st = np.zeros(SUP_SIZE)  # SUP_STAGE, SUP_T_ENTRY
        self.tr = np.zeros((TR_ROWS, TR_SIZE))  # the transitions of the last update
        self.reset()

    def reset(self) -> None:
        self.st[SUP_STAGE] = 0.0
        self.st[SUP_T_ENTRY] = math.nan
        self.events.clear()
        self.entries.clear()

    @property
    def stage(self) -> Stage:
        return Stage(int(self.st[SUP_STAGE]))

    @property
    def stage_index(self) -> int:
        """The stage as an int (IntEnum comparisons are slow on the 500 Hz path)."""
        return int(self.st[SUP_STAGE])

    @property
    def t_entry(self) -> float:
        """s, when the current stage was entered (NaN before launch)."""
        return float(self.st[SUP_T_ENTRY])

    def time_in_stage(self, t: float) -> float:
        """Simulated seconds since the current stage was entered (NaN before launch)."""
        return t - self.t_entry

    def record(self, row) -> tuple[float, Stage, Stage]:
        """Log one row of the transitions buffer (event and entry); returns (t, new, old)."""
        t, new, old, event = stage_event(row)
        self.entries.append((t, new))
        self.events.append(event)
        return t, new, old

    def update(self, obs: Observation) -> Stage:
        """Advance the stage machine on one observation; returns the stage now active."""
        n = supervisor_update(
            self.st,
            self.pp,
            self.tr,
            float(obs.t),
            bool(obs.launched),
            bool(obs.attitude_ok),
            float(obs.tilt),
            float(obs.omega_xy),
            bool(obs.height_ok),
            float(obs.z_dot),
            bool(obs.vision_ready),
            bool(obs.vision_diverged),
            float(obs.v_xy),
            bool(obs.manoeuvre),
        )
        for i in range(n):
            self.record(self.tr[i])
        return self.stage
