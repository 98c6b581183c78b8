"""The UVMS model: immutable, built from validated parameters, with per-user scratch ``Data``.

Following pinocchio's Model/Data split: :class:`~uvms.params.ModelParams` is what the parameter
file says (parsed, typed, validated: ``uvms.params``); :class:`Model` is built from it once (the
packed arrays of the compiled kernels; the pinocchio model and the stiffness bounds of the
integrator at their first use) and never changes; every computation writes into a :class:`Data` that its caller
owns (``model.create_data()``), so each thread, simulation and scene passes its own. The
algorithms are free functions of (model, data, ...): ``uvms.kinematics`` and
``uvms.dynamics.total``.

Frames: F_0 inertial, z up; F_b on the vehicle at the manipulator base (pinocchio's free-flyer
joint); F_1..F_n by the DH convention, n = ``model.n_joints`` (the rows of ``[arm.dh]``); F_e = F_n.
State: ``xi`` (7 + n,) = [p_0b, Q_0b (scalar first), q] (``model.nq``) and ``zeta`` (6 + n,) =
[nu (body twist of F_b, linear first); q_dot] (``model.nv``), the thesis' q in R^n, zeta and tau
in R^(6+n).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from uvms.dynamics import bodies as body_columns
from uvms.dynamics.added_mass import at_origin
from uvms.errors import ModelError
from uvms.kinematics.dh import chain_from_dh, row_parts
from uvms.params import ModelParams, parse_params, read_toml
from uvms.urdf import export_model, parse_urdf_model

REFERENCE_PARAMS = "uvms_reference_params.toml"
# the models shipped in uvms/data, by name (``load_model(name)``); "reference" is the thesis' UVMS
SHIPPED_MODELS = {"reference": REFERENCE_PARAMS, "bluerov2-alpha5": "bluerov2_alpha5.toml"}


def reference_params_path() -> Path:
    """Path of the reference parameter file shipped inside the package."""
    return shipped_model_path("reference")


def shipped_model_path(name: str) -> Path:
    """Path of a shipped model's parameter file (:func:`list_models`).

    Raises:
        ModelError: no shipped model has that name (the message lists them).
    """
    if name not in SHIPPED_MODELS:
        raise ModelError(f"no shipped model {name!r}; shipped: {', '.join(list_models())}", loc=("model",))
    return Path(str(resources.files("uvms") / "data" / SHIPPED_MODELS[name]))


def list_models() -> list[str]:
    """The names of the models shipped with the package, for :func:`load_model` (the reference first)."""
    return list(SHIPPED_MODELS)


@dataclass
class Data:
    """Scratch buffers of one thread of computation (pinocchio ``Data`` plus numpy work arrays).

    Made by :meth:`Model.create_data`; every function that takes one writes into it, so two
    threads never share one. ``pin_data`` is made at its first use (the loop's period uses none).
    """

    model: Model
    q_pin: np.ndarray
    M_A: np.ndarray
    b: np.ndarray
    zeros: np.ndarray
    terms: tuple[np.ndarray, ...]

    @classmethod
    def sized(cls, model: Model) -> Data:
        """Buffers for the model's nq configuration and nv velocity coordinates (7 + n, 6 + n)."""
        nq, nv = model.nq, model.nv
        square = (nv, nv)
        terms = (np.zeros(square), np.zeros(square), np.zeros(square), np.zeros(nv), np.zeros(nv))
        return cls(model, np.zeros(nq), np.zeros(square), np.zeros(nv), np.zeros(nv), terms)

    @cached_property
    def pin_data(self) -> Any:
        """The pinocchio ``Data`` of the model's pinocchio model."""
        return self.model.pin_model.createData()


STIFFNESS_SAMPLES = 64  # joint configurations the stiffness bounds are sampled at


class Model:
    """Immutable UVMS description: 6-DOF vehicle + n-joint DH arm with hydrodynamics.

    Build it with :func:`load_model` (or ``Model(params)``); it holds no scratch memory: pass a
    :class:`Data` of your own (:meth:`create_data`) to the functions of ``uvms.kinematics`` and
    ``uvms.dynamics.total``. Arrays are flagged non-writeable and attributes cannot be rebound.

    Attributes:
        params: the :class:`~uvms.params.ModelParams` it was built from; ``name``, ``source``,
            ``dt``, ``duration``, ``gravity``, ``water_density``, ``dh_a``, ``dh_d``, ``dh_alpha``,
            ``q_min``, ``q_max``, ``bodies``, ``thrusters``, ``xi0`` and ``current0`` are its fields
            (``thrusters`` is None for a vehicle without them: tau[0:6] then acts on it directly,
            the thesis' ideal actuator).
        n_joints: n, the arm's joints (the rows of ``[arm.dh]``, or the URDF's revolute joints);
            nq = 7 + n, nv = 6 + n: the lengths of xi and of zeta (and tau).
        dh: DH table (n, 3), rows [a_i, d_i, alpha_i] [m, m, rad]; None for a URDF model.
        chain: the joints as the chain rows (n, 31) of ``uvms.kinematics.dh`` that the kernels walk.
        joint_names: the joints' names (``joint1`` ... for a DH file, the URDF's otherwise).
        body_array: the bodies packed for the kernels, (n + 1, 20), columns named in
            ``uvms.dynamics.bodies`` (``MASS`` ... ``DAMPING_QUADRATIC``).
        added_mass_origin, rigid_inertia_origin: M_A,i and M_RB,i at each body frame origin, (n + 1, 6, 6);
            inertia_origin their sum.
        env: [g, rho].
        pin_model: pinocchio model (gravity zero: restoring forces are computed per body), built
            at its first use (the loop's kernels need none: a process that only runs the loop
            never loads pinocchio).
        frame_ids: pinocchio frame ids of F_b, F_1..F_n; ee_frame_id: that of F_e = F_n.
        stiffness: (lambda_lin, lambda_quad) bounds for the integrator's substeps [1/s], computed
            at first use (it runs the plant's stage kernel: a process that only shows the model,
            or compiles other kernels first, does not wait for it).
    """

    def __init__(self, params: ModelParams) -> None:
        self.params = params
        self.name = params.name
        self.source = params.source
        self.dt = params.dt
        self.duration = params.duration
        self.gravity = params.gravity
        self.water_density = params.water_density
        self.dh_a, self.dh_d, self.dh_alpha = params.dh_a, params.dh_d, params.dh_alpha
        self.q_min, self.q_max = params.q_min, params.q_max
        self.bodies = params.bodies
        self.thrusters = params.thrusters
        self.xi0 = params.xi0
        self.current0 = params.current0
        self.n_joints = params.n_joints
        self.nq = 7 + self.n_joints
        self.nv = 6 + self.n_joints
        self.dh: np.ndarray | None = None
        if params.chain is not None:  # a URDF model (uvms.urdf)
            self.chain = params.chain
        elif self.dh_a is not None and self.dh_d is not None and self.dh_alpha is not None:
            self.dh = np.column_stack([self.dh_a, self.dh_d, self.dh_alpha])
            self.chain = chain_from_dh(self.dh)
        else:
            raise ModelError("arm: the model has neither a DH table nor a URDF chain")
        self.joint_names = params.joint_names or tuple(f"joint{i + 1}" for i in range(self.n_joints))
        self._build_arrays()
        self._frozen = True

    def __setattr__(self, name: str, value: Any) -> None:
        if getattr(self, "_frozen", False):
            raise AttributeError(f"Model is immutable: cannot set {name!r} (build a new one from its params)")
        super().__setattr__(name, value)

    @classmethod
    def from_table(cls, raw: dict[str, Any], source: str) -> Model:
        """Validate a parsed parameter TOML (:func:`uvms.params.parse_params`) and build the model from it."""
        return cls(parse_params(raw, source))

    def _build_arrays(self) -> None:
        """Pack the per-body parameters into the arrays of ``uvms.dynamics.bodies``."""
        n_bodies = self.n_joints + 1
        self.body_array = np.zeros((n_bodies, body_columns.BODY_COLUMNS))
        self.added_mass_origin = np.zeros((n_bodies, 6, 6))
        self.rigid_inertia_origin = np.zeros((n_bodies, 6, 6))
        col = body_columns
        for i, b in enumerate(self.bodies):
            row = self.body_array[i]
            row[col.MASS], row[col.VOLUME], row[col.R_CG], row[col.R_CB] = b.mass, b.volume, b.r_cg, b.r_cb
            row[col.DAMPING_LINEAR], row[col.DAMPING_QUADRATIC] = b.damping_linear, b.damping_quadratic
            self.added_mass_origin[i] = at_origin(b.added_mass_cg, b.r_cg)
            M_cg = np.zeros((6, 6))
            M_cg[0:3, 0:3] = b.mass * np.eye(3)
            M_cg[3:6, 3:6] = b.inertia_cg
            self.rigid_inertia_origin[i] = at_origin(M_cg, b.r_cg)
        self.inertia_origin = self.added_mass_origin + self.rigid_inertia_origin
        self.env = np.array([self.gravity, self.water_density])
        arrays = (self.dh, self.chain, self.body_array, self.added_mass_origin, self.rigid_inertia_origin)
        for arr in (*arrays, self.inertia_origin, self.env):
            if arr is not None:
                arr.flags.writeable = False

    @property
    def pin_model(self) -> Any:
        """The pinocchio model (:meth:`_pinocchio`)."""
        return self._pinocchio[0]

    @property
    def frame_ids(self) -> tuple[int, ...]:
        """Pinocchio frame ids of F_b, F_1..F_n."""
        return self._pinocchio[1]

    @property
    def ee_frame_id(self) -> int:
        """Pinocchio frame id of F_e = F_n."""
        return self._pinocchio[1][-1]

    @cached_property
    def _pinocchio(self) -> tuple[Any, tuple[int, ...]]:
        """Free-flyer root at F_b and n revolute joints from the chain rows, bodies with CG inertias.

        Joint i sits at T_post,i-1 T_pre,i in joint i-1's frame (F_b for i = 1) and turns about its
        axis; body i and frame F_i are T_post,i from it (``uvms.kinematics.dh``: for a DH row the
        joint turns F_{i-1} about its z axis and T_post is the fixed part of A_i).
        """
        import pinocchio as pin

        m = pin.Model()
        m.name = self.name
        m.gravity = pin.Motion.Zero()
        frame_ids = []
        vehicle = self.bodies[0]
        jid = m.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "vehicle")
        m.appendBodyToJoint(jid, pin.Inertia(vehicle.mass, vehicle.r_cg, vehicle.inertia_cg), pin.SE3.Identity())
        frame_ids.append(m.addFrame(pin.Frame("F_b", jid, pin.SE3.Identity(), pin.FrameType.OP_FRAME)))
        placement = pin.SE3.Identity()
        big = np.full(1, 1e6)
        for i in range(self.n_joints):
            pre, axis, post = row_parts(self.chain[i])
            z = np.array_equal(axis, [0.0, 0.0, 1.0])
            joint = pin.JointModelRZ() if z else pin.JointModelRevoluteUnaligned(axis)
            jid = m.addJoint(
                jid,
                joint,
                placement * pin.SE3(pre),
                self.joint_names[i],
                big,
                big,
                self.q_min[i : i + 1],
                self.q_max[i : i + 1],
            )
            fixed = pin.SE3(post)
            b = self.bodies[i + 1]
            m.appendBodyToJoint(jid, pin.Inertia(b.mass, b.r_cg, b.inertia_cg), fixed)
            frame_ids.append(m.addFrame(pin.Frame(f"F_{i + 1}", jid, fixed, pin.FrameType.OP_FRAME)))
            placement = fixed
        return m, tuple(frame_ids)

    @cached_property
    def urdf(self) -> str:
        """The model's URDF (:func:`uvms.urdf.urdf_text`), written once.

        A copy of the model pickled after its first use carries it: the server's loop process
        writes it once and hands it on (``server.views.ModelView``) without writing it again.
        """
        from uvms.urdf import urdf_text

        return urdf_text(self)

    @cached_property
    def stiffness(self) -> tuple[float, float]:
        """Bounds (lambda_lin, lambda_quad) of |eig(M^-1 D_lin)|, |eig(M^-1 D_quad,ang)| over the joint space [1/s].

        D_lin and D_quad,ang are eq. 2.122's damping matrix built from the linear coefficients
        and from the angular quadratic coefficients alone (|V| = 1); they set the RK4 substep of
        ``uvms.integrator``. Sampled at the initial configuration and at 64 joint configurations
        drawn uniformly inside the limits (fixed seed), with a 10 % margin.
        """
        # numpy's generator, not scipy.stats' Halton: importing scipy.stats took 1.2 s of every
        # start, and for the reference model the bound is the same to 1e-15 either way
        Q = np.random.default_rng(0).uniform(self.q_min, self.q_max, (STIFFNESS_SAMPLES, self.n_joints))
        xi = self.xi0.copy()
        bounds = []
        for column in (body_columns.DAMPING_LINEAR, body_columns.DAMPING_QUADRATIC_ANGULAR):
            only = self.body_array.copy()
            only[:, body_columns.DAMPING_LINEAR] = 0.0
            only[:, body_columns.DAMPING_QUADRATIC] = 0.0
            only[:, column] = self.body_array[:, column]
            worst = 0.0
            for q in (self.xi0[7:], *Q):
                xi[7:] = q
                M, D = _mass_and_unit_damping(self, only, xi)
                worst = max(worst, float(np.abs(np.linalg.eigvals(np.linalg.solve(M, D))).max()))
            bounds.append(1.1 * worst)
        return bounds[0], bounds[1]

    def export(self, out: str | Path) -> Path:
        """Write the model as ``out/<name>.urdf`` plus ``out/<name>.toml`` (:func:`uvms.urdf.export_model`)."""
        return export_model(self, out)

    def create_data(self) -> Data:
        """New scratch buffers for one thread of computation."""
        return Data.sized(self)

    def __repr__(self) -> str:
        return f"Model({self.name!r}, source={self.source!r})"


def _mass_and_unit_damping(model: Model, body_array: np.ndarray, xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """M and D of eq. 2.122 at rest with the damping coefficients of ``body_array`` and |V| = 1.

    Both from the plant's own stage (``uvms.integrator.mass_and_bias``): with the quadratic
    coefficients moved into the linear ones, the bias is N + D zeta plus terms quadratic in zeta
    (the Coriolis and added-mass ones), so D e_k is its odd part (bias(e_k) - bias(-e_k)) / 2.
    """
    from uvms.integrator import mass_and_bias

    unit = body_array.copy()
    unit[:, body_columns.DAMPING_LINEAR] += unit[:, body_columns.DAMPING_QUADRATIC]
    unit[:, body_columns.DAMPING_QUADRATIC] = 0.0
    unit.flags.writeable = False  # as the model's own body_array: one compiled signature of the stage
    # zeta = 0 for M, then +e_k and -e_k
    unit_twists = np.eye(model.nv)
    M, bias = mass_and_bias(model, xi, np.concatenate([np.zeros((1, model.nv)), unit_twists, -unit_twists]), unit)
    D = 0.5 * (bias[1 : model.nv + 1] - bias[model.nv + 1 :]).T
    return M, D


def load_model(path: str | Path | None = None) -> Model:
    """Load a UVMS model: a shipped one by name (:func:`list_models`), a parameter TOML, or the reference.

    Args:
        path: a shipped model's name (``"bluerov2-alpha5"``), the path of a parameter TOML, or
            None for the reference model (the thesis' UVMS, also ``"reference"``).

    The TOML is either a DH parameter file (``[arm.dh]``, ``[[body]]``: ``uvms.params``) or points
    at a URDF (``[robot] urdf = ...`` and ``[link.<name>]`` hydrodynamics: ``uvms.urdf``).

    Raises:
        ModelError: the file is missing, is not TOML, or a field is missing or invalid; the
            message names the field (``body[3] (link3).mass: expected a number > 0.0, got -1.0``,
            ``link.link2.added_mass: expected 6 numbers, got 5``).
    """
    if path is None or (isinstance(path, str) and path in SHIPPED_MODELS):
        p = shipped_model_path("reference" if path is None else path)
    else:
        p = Path(path)
        if p.suffix != ".toml" and not p.exists():
            raise ModelError(
                f"{path}: neither a shipped model ({', '.join(list_models())}) nor a parameter file", loc=("model",)
            )
    raw = read_toml(p)
    if "robot" in raw or "link" in raw:  # [link.<name>] blocks without [robot]: say that [robot] is missing
        return Model(parse_urdf_model(raw, str(p)))
    return Model.from_table(raw, str(p))
