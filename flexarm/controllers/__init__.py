"""Controllers: a small base class (:mod:`.base`) and one file per control law."""

from flexarm.controllers.base import Controller, Observation
from flexarm.controllers.fuzzy import FuzzyAdaptiveController
from flexarm.controllers.passive import PassiveController

__all__ = ["Controller", "FuzzyAdaptiveController", "Observation", "PassiveController"]
