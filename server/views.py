"""What the server's process knows of the loop's model and W_s: plain data, no kernels.

The loop process holds the :class:`uvms.Model` and the :class:`uvms.workspace.Workspace`; the
server's process draws them and describes them, and for that a view is enough. A view unpickles
without the library's kernel modules, so the server's process never imports numba or pinocchio
(130 MB of LLVM and numba, 45 MB of pinocchio, and a second of its CPU at every start, when it
held a copy of each) unless a feature that needs the whole model asks for it (:meth:`ModelView.model`).
"""

from __future__ import annotations

import pickle
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from uvms import Model


@dataclass(frozen=True)
class ModelView:
    """The loop's model as the server's process sees it.

    Attributes:
        name: the model's name.
        n_joints: the arm's joints n.
        urdf: its URDF text (``uvms.Model.urdf``).
        urdf_file: the URDF file it was read from (its meshes beside it), None for a DH model.
        vehicle_box: the hull's size [m] (3,), None where the model gives none.
        reach: the arm's length [m]: the sum of its links' offsets (DH a and d).
    """

    name: str
    n_joints: int
    urdf: str
    urdf_file: str | None
    vehicle_box: tuple[float, float, float] | None
    reach: float
    _pickled: bytes = field(repr=False)

    @classmethod
    def of(cls, model: Model) -> ModelView:
        """The view of ``model`` (in the loop's process, which has the library loaded)."""
        from uvms.kinematics.dh import row_parts

        parts = [row_parts(r) for r in model.chain]
        reach = sum(float(np.linalg.norm(pre[0:3, 3]) + np.linalg.norm(post[0:3, 3])) for pre, _, post in parts)
        box = model.params.vehicle_box
        return cls(
            name=model.name, n_joints=model.n_joints, urdf=model.urdf,
            urdf_file=None if model.params.urdf is None else str(model.params.urdf),
            vehicle_box=None if box is None else tuple(float(x) for x in box),  # type: ignore[arg-type]
            reach=reach, _pickled=pickle.dumps(model),
        )  # fmt: skip

    def model(self) -> Model:
        """The whole model (imports the library's kernels into this process: the Foxglove bridge's)."""
        model: Model = pickle.loads(self._pickled)
        return model


@dataclass(frozen=True)
class WorkspaceView:
    """The W_s in use as the server's process draws it: its mesh and W_i, in F_b [m].

    Attributes:
        vertices: (V, 3).
        faces: (F, 3) vertex indices.
        center: O_s (3,).
        wi_radius: the radius of W_i.
    """

    vertices: np.ndarray
    faces: np.ndarray
    center: np.ndarray
    wi_radius: float

    @classmethod
    def of(cls, workspace: Any) -> WorkspaceView:
        """The view of a :class:`uvms.workspace.Workspace`."""
        return cls(
            np.asarray(workspace.vertices), np.asarray(workspace.faces), np.asarray(workspace.center),
            float(workspace.wi_radius),
        )  # fmt: skip
