"""One exception tree for the whole library.

Every error a user can cause (bad input, a malformed file, an impossible request) raises a subclass
of :class:`CbfincError` with a message that names the offending field and the valid choices. The
command line catches :class:`CbfincError` and prints its message on one line.
"""


class CbfincError(Exception):
    """Root of every error raised on purpose by cbfinc."""


class InvalidInputError(CbfincError, ValueError):
    """An argument or a file field is out of range, of the wrong shape, or not finite."""


class FileFormatError(CbfincError):
    """A file could not be read, or its content does not follow the documented format."""


class RobotModelError(CbfincError):
    """A robot description (URDF/SRDF) could not be loaded or uses unsupported features."""


class PlanningError(CbfincError):
    """A planning problem is ill-posed (start or goal in collision, outside limits...)."""
