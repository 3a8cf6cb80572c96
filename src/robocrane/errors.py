"""One exception tree for robocrane.

Every error a user can cause derives from :class:`RobocraneError`. Errors carry
their data as attributes and a message that says what to change.
"""

from __future__ import annotations


class RobocraneError(Exception):
    """Root of every exception robocrane raises on purpose."""


class ConfigError(RobocraneError):
    """A configuration file (model, hardware profile, solver profile, study) is wrong.

    Attributes:
        file: the file that was read (or ``"<string>"``).
        field: the dotted path of the offending field (``"cables.t_min_n"``), or ``""``.
        problem: what is wrong and, where possible, how to fix it.
    """

    def __init__(self, file: str, field: str, problem: str) -> None:
        self.file = str(file)
        self.field = field
        self.problem = problem
        where = f"{self.file}: {field}" if field else self.file
        super().__init__(f"{where}: {problem}")


class ModelError(ConfigError):
    """A crane or joystick model file is malformed or physically impossible."""


class KinematicsError(RobocraneError):
    """A kinematic computation could not produce a valid answer."""


class ForwardKinematicsError(KinematicsError):
    """Forward kinematics did not converge.

    Attributes:
        residual: the largest cable-length error left [m].
        iterations: Newton iterations spent.
    """

    def __init__(self, residual: float, iterations: int, reason: str = "") -> None:
        self.residual = float(residual)
        self.iterations = int(iterations)
        msg = (
            f"forward kinematics did not converge after {iterations} iterations "
            f"(max cable-length residual {residual:.3e} m)"
        )
        if reason:
            msg += f": {reason}"
        msg += "; check that the lengths belong to a reachable pose or give a closer guess"
        super().__init__(msg)


class SingularConfigurationError(KinematicsError):
    """The structure matrix is singular (or nearly so) at the requested pose.

    Attributes:
        condition: the condition number of W at that pose.
    """

    def __init__(self, condition: float) -> None:
        self.condition = float(condition)
        super().__init__(
            f"structure matrix is singular at this pose (condition number {condition:.3e}); "
            "the cables cannot hold the platform here"
        )
