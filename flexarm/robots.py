"""Real arms of the ``example-robot-data`` package (the optional extra ``examples``).

:func:`load_example_arm` loads the UR5 (6 revolute joints) or the Panda (7, its fingers
locked) through :func:`flexarm.load.load_arm`, with the package's meshes allowed.
"""

from __future__ import annotations

import importlib.metadata
from collections.abc import Sequence
from pathlib import Path

from flexarm.arm import Arm
from flexarm.errors import UrdfError
from flexarm.load import load_arm

#: Arms of the ``example-robot-data`` package (optional extra ``examples``) that
#: :func:`load_example_arm` loads: name -> (URDF under ``robots/``, end effector,
#: joints locked). The Panda's two fingers are prismatic: they are locked (closed, 0 m).
EXAMPLE_ARMS: dict[str, tuple[str, str, tuple[str, ...]]] = {
    "ur5": ("ur_description/urdf/ur5_robot.urdf", "tool0", ()),
    "panda": (
        "panda_description/urdf/panda.urdf",
        "panda_hand_tcp",
        ("panda_finger_joint1", "panda_finger_joint2"),
    ),
}


def example_robot_data_dir() -> Path:
    """The package directory of ``example-robot-data`` (it holds ``example-robot-data/``).

    Its URDFs name meshes ``package://example-robot-data/robots/...``, so this is the
    ``package_dirs`` entry they need. The PyPI wheel (6.x) installs the data under
    ``site-packages/cmeel.prefix/share``.

    Raises:
        UrdfError: the package is not installed (``pip install flexarm[examples]``).
    """
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        raise UrdfError(
            "example-robot-data is not installed; pip install flexarm[examples] "
            "(or pip install example-robot-data)"
        ) from None
    share = Path(str(dist.locate_file("cmeel.prefix/share")))
    if not (share / "example-robot-data" / "robots").is_dir():
        raise UrdfError(
            f"example-robot-data {dist.version} is installed but its robots are not in "
            f"{share}; flexarm knows the layout of the PyPI wheel (cmeel.prefix/share)"
        )
    return share


def load_example_arm(
    name: str = "ur5", *, gravity: bool | Sequence[float] = True, end_effector: str | None = None
) -> Arm:
    """A real arm of ``example-robot-data``: ``"ur5"`` (6 revolute joints) or ``"panda"`` (7).

    Args:
        name: a key of :data:`EXAMPLE_ARMS`.
        gravity: as for :func:`load_arm`; default on (these are arms on the ground).
        end_effector: default the tool frame of :data:`EXAMPLE_ARMS`.

    Raises:
        UrdfError: unknown name, or example-robot-data is not installed.
    """
    if name not in EXAMPLE_ARMS:
        raise UrdfError(f"no example arm named {name!r}; choose one of {', '.join(EXAMPLE_ARMS)}")
    relative, tool, locked = EXAMPLE_ARMS[name]
    share = example_robot_data_dir()
    return load_arm(
        share / "example-robot-data" / "robots" / relative,
        tool if end_effector is None else end_effector,
        gravity=gravity,
        package_dirs=[share],
        locked_joints=locked or None,
    )
