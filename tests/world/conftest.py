"""Shared helpers of the world tests."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from quadrecover.vehicle import load_vehicle
from quadrecover.world.truth import TruthState

KDT = 1e-3  # s, the default physics step (1 kHz)


@pytest.fixture
def vehicle():
    return load_vehicle()


@pytest.fixture
def bare_vehicle():
    """Motors off (idle thrust 0) and no drag: a plain rigid body."""
    return dataclasses.replace(load_vehicle(), thrust_min=0.0, rotor_drag=(0.0, 0.0), vertical_drag=0.0)


def truth(
    p=(0.0, 0.0, 10.0), v=(0.0, 0.0, 0.0), q=(1.0, 0.0, 0.0, 0.0), w=(0.0, 0.0, 0.0), f=(0.0,) * 4, t=0.0
):
    q = np.asarray(q, float)
    return TruthState(
        t,
        np.array(p, float),
        np.array(v, float),
        q / np.linalg.norm(q),
        np.array(w, float),
        np.zeros(3),
        np.zeros(3),
        np.array(f, float),
    )
