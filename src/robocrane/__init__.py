"""robocrane: teleoperation controller, simulator and analysis toolkit for
cable-suspended Stewart-platform cranes (the NIST Robot Crane).

Conventions (frames, units, signs) are in the README's "Conventions" section.
"""

from typing import TYPE_CHECKING

import robocrane._numba_cache  # noqa: F401  (first: keys numba's cache by a stamp of the sources)
from robocrane.crane import Crane, StewartJoystick
from robocrane.errors import (
    ConfigError,
    ForwardKinematicsError,
    KinematicsError,
    ModelError,
    RobocraneError,
    SingularConfigurationError,
)
from robocrane.kinematics import ForwardKinematicsResult, SixLegMechanism
from robocrane.model import load_crane, load_joystick, load_model
from robocrane.poses import (
    compose_increment,
    integrate_twist,
    pose_from_xyzrpy,
    poses_from_xyzrpy,
    xyzrpy_from_pose,
)
from robocrane.statics import FeasibilityReport

__version__ = "0.1.0"

__all__ = [
    "ConfigError",
    "Crane",
    "FeasibilityReport",
    "ForwardKinematicsError",
    "ForwardKinematicsResult",
    "KinematicsError",
    "ModelError",
    "RobocraneError",
    "SingularConfigurationError",
    "SixLegMechanism",
    "StewartJoystick",
    "__version__",
    "compose_increment",
    "integrate_twist",
    "load_crane",
    "load_joystick",
    "load_model",
    "pose_from_xyzrpy",
    "poses_from_xyzrpy",
    "xyzrpy_from_pose",
]


if TYPE_CHECKING:
    from robocrane.apps.simulate import simulate
else:

    def simulate(*args, **kwargs):
        """Run the controller on the simulated crane (:func:`robocrane.apps.simulate.simulate`;
        imported on first use so ``import robocrane`` stays light)."""
        from robocrane.apps.simulate import simulate as _simulate

        return _simulate(*args, **kwargs)


__all__ += ["simulate"]
