"""Shared fixtures: the note's arm and plants."""

from __future__ import annotations

import numpy as np
import pytest

from flexarm import FlexibleJointArm, LinearJoints, load_arm, shipped_urdf


@pytest.fixture(scope="session")
def arm():
    """The note's arm (point masses at the distal link ends)."""
    return load_arm()


@pytest.fixture(scope="session")
def rod_arm():
    """The uniform-rod variant."""
    return load_arm(shipped_urdf("two_link_planar_rod.urdf"))


@pytest.fixture(scope="session")
def nominal(arm):
    """The note's nominal plant, k = 500 N·m/rad, J_m = 1 kg·m²."""
    return FlexibleJointArm(arm, LinearJoints(500.0, 1.0))


@pytest.fixture
def rng():
    return np.random.default_rng(20261214)
