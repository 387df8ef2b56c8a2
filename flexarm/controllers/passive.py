"""The passive controller: zero motor torque (free response of the plant)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from flexarm.controllers.base import CONTROLLERS, Controller, Observation, Outputs


@CONTROLLERS.register
@dataclass(frozen=True)
class PassiveController(Controller):
    """τ = 0: the unforced plant, for free responses and energy checks."""

    name: ClassVar[str] = "passive"
    reads_dynamics: ClassVar[bool] = False

    def law(self, obs: Observation, z: np.ndarray) -> Outputs:
        """Zero torque [N·m] on every row; no state, no logs."""
        return np.zeros_like(obs.q), np.zeros((len(z), 0)), np.zeros((len(z), 0))
