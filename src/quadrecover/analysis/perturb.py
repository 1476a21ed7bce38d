"""Synthetic perturbations of a real IMU log: rotor vibration and taps (issue 16).

Each function returns a perturbed copy of a ``RealLog`` (``replay.load_log``): only the gyro
(rad/s) and accelerometer (m/s², body FLU) columns change; time stamps, ground truth, motors,
range and sidecars are copied unchanged, and ``meta["perturbations"]`` records the call.
The perturbation is evaluated at the log's own time stamps, like a sampled IMU without an
anti-alias filter. All randomness comes from the explicit ``seed`` (an int or a
``numpy.random.Generator``), so the same seed gives the same copy.

For scale: LOG00231 in hover (motors at ~27 %) reads 10.8 m/s² RMS (5.7 / 5.7 / 7.2 per axis)
of accelerometer content above 30 Hz, peaked at ~196 Hz, and 0.04 rad/s on the gyro.
"""

from __future__ import annotations

import copy
import math
from dataclasses import replace
from numbers import Integral, Real
from typing import Any

import numpy as np

from ..config import check_nonnegative, check_positive, check_range
from .replay import RealLog

# Vibration direction: the rotors' imbalance shakes the frame mostly in the rotor plane; the
# unit direction's z component is drawn uniformly in ±this (at most 30° out of the x-y plane).
VIBRATION_Z_MAX = 0.5


def _rng(seed: int | np.random.Generator) -> np.random.Generator:
    if isinstance(seed, np.random.Generator):
        return seed
    if isinstance(seed, Integral) and not isinstance(seed, bool) and seed >= 0:
        return np.random.default_rng(int(seed))
    raise ValueError(f"seed must be a non-negative int or a numpy.random.Generator, got {seed!r}")


def _check(name: str, value: Any, *, positive: bool = False, upper: float | None = None) -> float:
    """``value`` as a float; a ValueError naming ``name`` if not a finite number, negative (or <= 0),
    or above ``upper`` (the project's ``config.check_*``; their ``ConfigError`` is a ValueError)."""
    if isinstance(value, bool) or not isinstance(value, Real):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    v = float(value)
    (check_positive if positive else check_nonnegative)(name, v)
    if upper is not None:
        check_range(name, v, 0.0, upper)
    return v


def _with_imu(log: RealLog, d_gyro: np.ndarray, d_acc: np.ndarray, record: dict[str, Any]) -> RealLog:
    """A copy of ``log`` with the IMU columns offset and everything else copied (not shared)."""
    meta = copy.deepcopy(log.meta) if log.meta is not None else {}
    meta["perturbations"] = [*meta.get("perturbations", []), record]
    return replace(
        log,
        t=log.t.copy(),
        gyro_B=log.gyro_B + d_gyro,
        acc_B=log.acc_B + d_acc,
        gt_valid=log.gt_valid.copy(),
        gt_q_WB=log.gt_q_WB.copy(),
        motors=None if log.motors is None else log.motors.copy(),
        range_m=None if log.range_m is None else log.range_m.copy(),
        events=copy.deepcopy(log.events),
        meta=meta,
    )


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _random_direction(rng: np.random.Generator, z_max: float) -> np.ndarray:
    """Unit vector with uniform azimuth and z component uniform in ±z_max."""
    z = rng.uniform(-z_max, z_max)
    psi = rng.uniform(0.0, 2.0 * math.pi)
    r = math.sqrt(1.0 - z * z)
    return np.array([r * math.cos(psi), r * math.sin(psi), z])


def _wander(t: np.ndarray, rel_std: float, tau_s: float, rng: np.random.Generator) -> np.ndarray:
    """Zero-mean Ornstein-Uhlenbeck process on the time stamps ``t`` (s): stationary std
    ``rel_std`` (1), time constant ``tau_s`` (s); it changes by about rel_std·√(2/τ·1 s) per second."""
    x = np.empty(len(t))
    x[0] = rel_std * rng.standard_normal()
    a = np.exp(-np.diff(t) / tau_s)
    w = rel_std * np.sqrt(1.0 - a * a) * rng.standard_normal(len(a))
    for k in range(1, len(t)):  # exact discretisation, also for uneven time stamps
        x[k] = a[k - 1] * x[k - 1] + w[k - 1]
    return x


def add_vibration(
    log: RealLog,
    acc_amplitude: float,
    gyro_amplitude: float,
    frequency_hz: float,
    seed: int | np.random.Generator,
    *,
    broadband_fraction: float = 0.3,
    amplitude_wander: float = 0.05,
    frequency_wander: float = 0.02,
    wander_tau_s: float = 1.0,
    t_start_s: float | None = None,
) -> RealLog:
    """Rotor vibration: RMS acc_amplitude (m/s²) and gyro_amplitude (rad/s), tone at frequency_hz (Hz).

    The amplitudes are the RMS over the log of the norm of the added vector (tone plus noise);
    from ``t_start_s`` on only (s, the log's clock; None = the whole log), e.g. motors that
    spin up after the rest on which the gyro bias is learned.

    Each sensor gets a tone along its own random unit direction (mostly in the rotor plane,
    z component within ±``VIBRATION_Z_MAX``) plus isotropic white noise at the sample rate;
    ``broadband_fraction`` (1) of the power is the noise. The tone has a random phase (the
    gyro's offset from the accelerometer's) and an amplitude and frequency that wander
    slowly, as Ornstein-Uhlenbeck processes with relative std ``amplitude_wander`` and
    ``frequency_wander`` (1) and time constant ``wander_tau_s`` (s): with the defaults a few %
    per second, so it is not a pure tone. The tone is evaluated at the log's time stamps
    with no anti-alias filter, so above half the sample rate it aliases as on a real IMU
    (120 Hz at BROAD's 285.7 Hz is below it; LOG00231's 196 Hz vibration at 504 Hz too).
    """
    a_acc = _check("acc_amplitude", acc_amplitude)
    a_gyro = _check("gyro_amplitude", gyro_amplitude)
    f0 = _check("frequency_hz", frequency_hz, positive=True)
    p = _check("broadband_fraction", broadband_fraction, upper=1.0)
    aw = _check("amplitude_wander", amplitude_wander, upper=0.5)
    fw = _check("frequency_wander", frequency_wander, upper=0.5)
    tau = _check("wander_tau_s", wander_tau_s, positive=True)
    if t_start_s is not None and (
        isinstance(t_start_s, bool) or not isinstance(t_start_s, Real) or not math.isfinite(t_start_s)
    ):
        raise ValueError(f"t_start_s must be a finite number of seconds or None, got {t_start_s!r}")
    rng = _rng(seed)
    t = log.t
    n = len(t)
    freq = f0 * (1.0 + _wander(t, fw, tau, rng))  # Hz
    # phase: trapezoidal integral of the instantaneous frequency over the time stamps
    phase = np.concatenate([[0.0], np.cumsum(np.pi * (freq[1:] + freq[:-1]) * np.diff(t))])
    gain = math.sqrt(2.0) * (1.0 + _wander(t, aw, tau, rng))  # √2: the tone has unit RMS
    tone = {}
    for sensor in ("acc", "gyro"):
        tone[sensor] = gain * np.sin(phase + rng.uniform(0.0, 2.0 * math.pi))
    out = {}
    for sensor, amp in (("acc", a_acc), ("gyro", a_gyro)):
        d = _random_direction(rng, VIBRATION_Z_MAX)
        noise = rng.standard_normal((n, 3)) * math.sqrt(p / 3.0)  # per axis: the vector has RMS √p
        out[sensor] = amp * (math.sqrt(1.0 - p) * tone[sensor][:, None] * d + noise)
        if t_start_s is not None:  # drawn for the whole log first: the same seed, the same vibration
            out[sensor][t < t_start_s] = 0.0
    record = {
        "kind": "vibration",
        "acc_amplitude_mps2": a_acc,
        "gyro_amplitude_rad_s": a_gyro,
        "frequency_hz": f0,
        "broadband_fraction": p,
        "amplitude_wander": aw,
        "frequency_wander": fw,
        "wander_tau_s": tau,
        "t_start_s": None if t_start_s is None else float(t_start_s),
    }
    return _with_imu(log, out["gyro"], out["acc"], record)


def add_taps(
    log: RealLog,
    n_per_minute: float,
    peak_acc: float,
    duration_s: float,
    seed: int | np.random.Generator,
    *,
    gyro_peak: float = 0.5,
) -> RealLog:
    """Taps: n_per_minute (1/min) half-sine spikes, peak_acc (m/s²) for duration_s (s), gyro_peak (rad/s) jolt.

    round(n_per_minute · log duration / 60 s) taps start at independent uniform random times
    inside the log, each along its own uniformly random unit direction. The gyro jolt is one
    full sine period of the same duration along another random direction, less its mean over
    the tap's samples: it integrates to no net rotation, so the untouched ground truth stays
    consistent with the gyro. Sampled at the log's time stamps: a 5-10 ms tap covers only 1-3
    samples at BROAD's 3.5 ms period and its sampled peak is below ``peak_acc``; one shorter
    than a period may fall between samples, as on a real IMU without an anti-alias filter.
    """
    rate = _check("n_per_minute", n_per_minute)
    peak = _check("peak_acc", peak_acc)
    dur = _check("duration_s", duration_s, positive=True)
    g_peak = _check("gyro_peak", gyro_peak)
    if dur >= log.duration_s:
        raise ValueError(
            f"duration_s must be shorter than the log ({log.duration_s:.3f} s), got {duration_s!r}"
        )
    rng = _rng(seed)
    t = log.t
    n_taps = int(round(rate * log.duration_s / 60.0))
    starts = np.sort(rng.uniform(t[0], t[-1] - dur, n_taps))
    acc_dirs = rng.standard_normal((n_taps, 3))
    gyro_dirs = rng.standard_normal((n_taps, 3))
    d_acc = np.zeros((len(t), 3))
    d_gyro = np.zeros((len(t), 3))
    for t0, da, dg in zip(starts, acc_dirs, gyro_dirs):
        i, j = np.searchsorted(t, [t0, t0 + dur])
        if j == i:  # between two samples: the IMU never sees it
            continue
        x = (t[i:j] - t0) / dur  # 0..1 through the tap
        d_acc[i:j] += peak * np.sin(np.pi * x)[:, None] * _unit(da)
        jolt = np.sin(2.0 * np.pi * x)
        jolt -= jolt.mean()  # the samples sum to zero: no net rotation for the integrator
        d_gyro[i:j] += g_peak * jolt[:, None] * _unit(dg)
    record = {
        "kind": "taps",
        "n_per_minute": rate,
        "n_taps": n_taps,
        "tap_start_times_s": starts.tolist(),
        "peak_acc_mps2": peak,
        "duration_s": dur,
        "gyro_peak_rad_s": g_peak,
    }
    return _with_imu(log, d_gyro, d_acc, record)
