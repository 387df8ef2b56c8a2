"""flexarm: flexible-joint robot arms on Pinocchio, and the note's fuzzy adaptive control.

The package follows the data flow of the note's Fig. 1: an arm from URDF (:mod:`.arm`),
elastic joints (:mod:`.joints`) forming the plant (:mod:`.plant`), a desired trajectory
(:mod:`.trajectory`) through the reference model (:mod:`.reference`), the fuzzy
adaptation (:mod:`.fuzzy`) inside the controllers (:mod:`.controllers`), integrated by
the simulator (:mod:`.simulate`) and judged by the metrics (:mod:`.metrics`).
"""

#: The package version, written only here (pyproject.toml reads it; CHANGELOG.md's newest
#: release names it).
__version__ = "0.2.0"

from typing import TYPE_CHECKING, Any

from flexarm.arm import Arm
from flexarm.batch import simulate_many
from flexarm.controllers import (
    CompositeController,
    Controller,
    FuzzyAdaptiveController,
    InstantController,
    Observation,
    PassiveController,
    PDController,
    SpongController,
)
from flexarm.errors import FlexarmError
from flexarm.ik import check_reachable
from flexarm.joints import JointModel, LinearJoints, NonlinearJoints
from flexarm.load import load_arm, shipped_urdf
from flexarm.plant import FlexibleJointArm
from flexarm.reference import ReferenceModel
from flexarm.result import SimulationResult
from flexarm.robots import load_example_arm
from flexarm.settings import SimulationSettings
from flexarm.simulate import Outcome, Run, simulate
from flexarm.trajectory import Circle, Plane, Polyline, Trajectory, square

if TYPE_CHECKING:
    from flexarm.output.figures import plot
    from flexarm.output.notebook import show, to_pandas
    from flexarm.tuning import tune

#: Names imported on first use (PEP 562): the tuner is a whole subsystem (it brings the
#: sweep's Dask worker), and the outputs bring matplotlib and meshcat, which a single
#: run, and every command but the one that uses them, need not import. ``plot``,
#: ``show`` and ``to_pandas`` take a result.
_LAZY = {"tune": "flexarm.tuning", "plot": "flexarm.output.figures",
         "show": "flexarm.output.notebook", "to_pandas": "flexarm.output.notebook"}


def _notebook_display() -> None:
    """In IPython, a result displays as its summary table and animation.

    Registered with IPython's HTML formatter by the class's name, so that nothing is
    imported until a result is displayed (:func:`flexarm.output.notebook.result_html`).
    """
    import sys

    ipython = sys.modules.get("IPython")
    shell = ipython.get_ipython() if ipython is not None else None
    if shell is None:
        return

    def html(result: Any) -> str:
        import importlib

        return str(importlib.import_module("flexarm.output.notebook").result_html(result))

    shell.display_formatter.formatters["text/html"].for_type_by_name(
        "flexarm.result", "SimulationResult", html)


_notebook_display()


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module 'flexarm' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(_LAZY[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))

__all__ = [
    "__version__",
    "Arm",
    "Circle",
    "CompositeController",
    "Controller",
    "FlexarmError",
    "FlexibleJointArm",
    "FuzzyAdaptiveController",
    "InstantController",
    "JointModel",
    "LinearJoints",
    "NonlinearJoints",
    "Observation",
    "Outcome",
    "Plane",
    "PDController",
    "PassiveController",
    "Polyline",
    "ReferenceModel",
    "Run",
    "SimulationResult",
    "SimulationSettings",
    "SpongController",
    "Trajectory",
    "check_reachable",
    "load_arm",
    "load_example_arm",
    "plot",
    "shipped_urdf",
    "show",
    "simulate",
    "simulate_many",
    "square",
    "to_pandas",
    "tune",
]
