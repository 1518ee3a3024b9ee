"""Ready-made plant models of the paper: the servomechanism (4.1) and the 2DOF helicopter (4.2)."""

from .helicopter import (
    HELICOPTER_DISCRETIZATIONS,
    HELICOPTER_PARAMETERS,
    HELICOPTER_VARIANTS,
    HelicopterParameters,
    helicopter,
    helicopter_continuous,
    helicopter_nonlinear,
)
from .servo import SERVO_PAPER, PaperDesign, servomechanism

__all__ = [
    "HELICOPTER_DISCRETIZATIONS",
    "HELICOPTER_PARAMETERS",
    "HELICOPTER_VARIANTS",
    "SERVO_PAPER",
    "HelicopterParameters",
    "PaperDesign",
    "helicopter",
    "helicopter_continuous",
    "helicopter_nonlinear",
    "servomechanism",
]
