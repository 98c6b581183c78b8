"""Actuation of the vehicle: thrusters (geometry, limits, lag) and the allocation of tau_v to them."""

from typing import TYPE_CHECKING

from uvms._lazy import exports

if TYPE_CHECKING:
    from uvms.actuation.allocation import Allocation, allocate
    from uvms.actuation.thrusters import ThrusterSet

# the parameter files' parser needs ThrusterSet, not the compiled allocation (numba)
__getattr__ = exports(
    __name__,
    {"Allocation": "uvms.actuation.allocation", "allocate": "uvms.actuation.allocation",
     "ThrusterSet": "uvms.actuation.thrusters"},
)  # fmt: skip

__all__ = ["Allocation", "ThrusterSet", "allocate"]
