"""uvms: underwater vehicle-manipulator system simulator (Andresen 2014).

The library half of the product: the model loaded from TOML, kinematics and dynamics on
pinocchio with compiled hydrodynamics, the integrator, and (in their own modules) the
controllers, the workspace and the scenario runner. It never imports the web stack.
"""

from uvms.dynamics.total import DynamicsTerms
from uvms.errors import (
    CommandError,
    ConfigError,
    ModelError,
    SimulationDiverged,
    UVMSError,
    WorkspaceError,
)
from uvms.integrator import integrate
from uvms.model import Data, Model, load_model

__all__ = [
    "CommandError",
    "ConfigError",
    "Data",
    "DynamicsTerms",
    "Model",
    "ModelError",
    "SimulationDiverged",
    "UVMSError",
    "WorkspaceError",
    "integrate",
    "load_model",
]
