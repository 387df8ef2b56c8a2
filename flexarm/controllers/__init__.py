"""Controllers: a small base class (:mod:`.base`) and one file per control law.

Each law registers itself in :data:`CONTROLLERS` by its name; every module of this
package is imported here, so adding a controller is one new file. The task-space laws
share Eq. (11) (:mod:`.composite`); the joint-space baselines (Tomei's PD, Spong's
composite law) share the desired joint trajectory of :mod:`.joint_reference`.
"""

import sys

from flexarm.controllers.base import (
    CONTROLLERS,
    Controller,
    InstantController,
    Observation,
    check_contract,
)
from flexarm.controllers.composite import CompositeController, TaskComposite
from flexarm.controllers.fuzzy import FuzzyAdaptiveController
from flexarm.controllers.joint_reference import JointReference, JointSpaceController
from flexarm.controllers.msac import MSACController
from flexarm.controllers.passive import PassiveController
from flexarm.controllers.pd import PDController
from flexarm.controllers.spong import SlotineLiRegressor, SpongController
from flexarm.registry import import_submodules

import_submodules(sys.modules[__name__])

__all__ = [
    "CONTROLLERS",
    "CompositeController",
    "Controller",
    "FuzzyAdaptiveController",
    "InstantController",
    "JointReference",
    "JointSpaceController",
    "MSACController",
    "Observation",
    "PDController",
    "PassiveController",
    "SlotineLiRegressor",
    "SpongController",
    "TaskComposite",
    "check_contract",
]
