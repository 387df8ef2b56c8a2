"""Elastic joints: the motors and springs that Eqs. (1)-(2) add to the rigid links.

:mod:`.base` holds the interface every joint model implements; one file per model.
"""

from flexarm.joints.base import JointModel
from flexarm.joints.linear import LinearJoints
from flexarm.joints.nonlinear import NonlinearJoints

__all__ = ["JointModel", "LinearJoints", "NonlinearJoints"]
