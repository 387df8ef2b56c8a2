"""The passive controller: zero motor torque (free response of the plant)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from flexarm.controllers.base import CONTROLLERS, Controller, Observation


@CONTROLLERS.register
@dataclass(frozen=True)
class PassiveController(Controller):
    """τ = 0: the unforced plant, for free responses and energy checks."""

    name: ClassVar[str] = "passive"
    reads_dynamics: ClassVar[bool] = False

    def torque(self, obs: Observation, z: np.ndarray) -> np.ndarray:
        """Zero torque [N·m]."""
        return np.zeros_like(obs.q)
