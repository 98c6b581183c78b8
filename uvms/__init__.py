"""uvms: underwater vehicle-manipulator system simulator (Andresen 2014).

The library half of the product: the model loaded from TOML (``ModelParams`` -> immutable
``Model`` -> per-user ``Data``), rotations (``uvms.geometry``), kinematics (``uvms.kinematics``)
and dynamics on pinocchio with compiled hydrodynamics, the integrator, and (in their own
modules) the controllers, the workspace and the scenario runner. It never imports the web stack.
"""

from typing import TYPE_CHECKING

from uvms import _numba_cache
from uvms._lazy import exports

_numba_cache.configure()

if TYPE_CHECKING:
    from uvms.control.config import ControlConfig
    from uvms.dynamics.total import DynamicsTerms
    from uvms.errors import CommandError, ConfigError, ModelError, SimulationDiverged, UVMSError, WorkspaceError
    from uvms.integrator import integrate
    from uvms.model import Data, Model, list_models, load_model
    from uvms.params import ModelParams
    from uvms.simulation import Simulation
    from uvms.simulation_batch import SimulationBatch
    from uvms.telemetry import Telemetry
    from uvms.urdf import export_model
    from uvms.workspace import Workspace, shipped_workspace
    from uvms.workspace.generation import DHArm, generate_dexterous_workspace, thesis_workspace

# imported on first use: ``import uvms.errors`` (the command line's first import) costs
# milliseconds, not the 1.2 s of numba, pinocchio and the kernels' modules, and W_s generation's
# trimesh and scipy (about 2 s more) are paid only by who generates
__getattr__ = exports(
    __name__,
    {
        "ControlConfig": "uvms.control.config",
        "DynamicsTerms": "uvms.dynamics.total",
        **dict.fromkeys(
            ("CommandError", "ConfigError", "ModelError", "SimulationDiverged", "UVMSError", "WorkspaceError"),
            "uvms.errors",
        ),
        "integrate": "uvms.integrator",
        **dict.fromkeys(("Data", "Model", "list_models", "load_model"), "uvms.model"),
        "ModelParams": "uvms.params",
        "Simulation": "uvms.simulation",
        "SimulationBatch": "uvms.simulation_batch",
        "Telemetry": "uvms.telemetry",
        "export_model": "uvms.urdf",
        **dict.fromkeys(("Workspace", "shipped_workspace"), "uvms.workspace"),
        **dict.fromkeys(("DHArm", "generate_dexterous_workspace", "thesis_workspace"), "uvms.workspace.generation"),
    },
)

__all__ = [
    "CommandError",
    "ConfigError",
    "ControlConfig",
    "DHArm",
    "Data",
    "DynamicsTerms",
    "Model",
    "ModelError",
    "ModelParams",
    "Simulation",
    "SimulationBatch",
    "SimulationDiverged",
    "Telemetry",
    "UVMSError",
    "Workspace",
    "WorkspaceError",
    "export_model",
    "generate_dexterous_workspace",
    "integrate",
    "list_models",
    "load_model",
    "shipped_workspace",
    "thesis_workspace",
]
