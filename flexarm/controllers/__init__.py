"""Controllers: a small base class (:mod:`.base`) and one file per control law.

The joint-space baselines (Tomei's PD, Spong's composite law) share the desired joint
trajectory of :mod:`.joint_reference`.
"""

from flexarm.controllers.base import Controller, Observation
from flexarm.controllers.fuzzy import FuzzyAdaptiveController
from flexarm.controllers.joint_reference import JointReference, JointSpaceController
from flexarm.controllers.passive import PassiveController
from flexarm.controllers.pd import PDController
from flexarm.controllers.spong import SlotineLiRegressor, SpongController

__all__ = [
    "Controller",
    "FuzzyAdaptiveController",
    "JointReference",
    "JointSpaceController",
    "Observation",
    "PDController",
    "PassiveController",
    "SlotineLiRegressor",
    "SpongController",
]
