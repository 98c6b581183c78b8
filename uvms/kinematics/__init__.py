"""Forward kinematics of the UVMS, one family in two implementations checked against each other.

- ``uvms.kinematics.pinocchio``: poses and body Jacobians on the pinocchio model, free functions
  of (model, data, xi) (eqs. 2.29-2.50); the reference implementation.
- ``uvms.kinematics.dh``: the same chain compiled (numba) for the per-step kernels and the
  workspace generation, and the DH transform A_i the pinocchio model is built from.

The pinocchio functions are imported on first use: the loop's kernels import ``dh`` alone, and a
process that only runs the loop never loads pinocchio (about 45 MB of its memory).
"""

from typing import TYPE_CHECKING

from uvms._lazy import exports
from uvms.kinematics import dh

if TYPE_CHECKING:
    from uvms.kinematics.pinocchio import (
        analytic_jacobian,
        body_jacobians,
        body_poses,
        ee_jacobian,
        ee_pose,
        ee_pose_in_vehicle,
    )

__all__ = [
    "analytic_jacobian",
    "body_jacobians",
    "body_poses",
    "dh",
    "ee_jacobian",
    "ee_pose",
    "ee_pose_in_vehicle",
]

__getattr__ = exports(__name__, dict.fromkeys([name for name in __all__ if name != "dh"], "uvms.kinematics.pinocchio"))
