"""Ready-made plant models of the paper: the servomechanism (4.1) and the 2DOF helicopter (4.2);
many variants at once (:func:`servo_variants`, :func:`helicopter_variants`: one stacked
zero-order hold)."""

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
from .variants import ModelVariants, helicopter_variants, servo_variants, zero_order_hold

__all__ = [
    "HELICOPTER_DISCRETIZATIONS",
    "HELICOPTER_PARAMETERS",
    "HELICOPTER_VARIANTS",
    "SERVO_PAPER",
    "HelicopterParameters",
    "ModelVariants",
    "PaperDesign",
    "helicopter",
    "helicopter_continuous",
    "helicopter_nonlinear",
    "helicopter_variants",
    "servo_variants",
    "servomechanism",
    "zero_order_hold",
]
