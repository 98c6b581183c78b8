"""The acceptable workspace W_s and the preferred workspace W_i of the end effector (thesis 3.2.2).

W_s is a closed set fixed in the vehicle frame F_b, bounded by a watertight triangle mesh; its
centre O_s is the origin of F_s, which has the orientation of F_b. W_i is the open ball of
radius r about O_s, entirely inside W_s (3.2.2.1). The event-based vehicle controller
(Algorithm 1) asks at every control period whether the end-effector origin is inside W_s; the
thesis answers by counting the triangles a ray from the point crosses (3.2.2.2), 9 ms per query
on its 14,239-triangle mesh.

:class:`Workspace` gives the same answer, exactly, in about a microsecond: a grid of cubic
cells over the mesh is classified once (with validation, 0.3-0.5 s for the shipped meshes) into cells proven
outside, proven inside, or touched by the surface; only a point in a touched cell runs the exact
ray-parity test (``uvms.workspace._grid``), on the few triangles of its cell's column. The ray
test uses exact orientation predicates and simulation of simplicity, so a ray through an edge or
a vertex is counted once, never twice or zero times. A point exactly on the surface is reported
inside (W_s is closed) whenever the face under it is not parallel to x; on the measure-zero rest
of the boundary the answer may be either.

Shipped meshes (:func:`shipped_workspace`):

* ``"thesis"`` (the default): the thesis' W_s, 736 triangles, in F_b, with O_s = [1.35, 0, -0.2]
  and r = 0.13 (the original simulator's values); :func:`uvms.workspace.generation.thesis_workspace`
  rebuilds it from the thesis' recipe.
* ``"reference_arm"``: W_s generated for the reference arm by
  :func:`uvms.workspace.generation.generate_dexterous_workspace` (see that module for the measure).
* ``"pcl_poisson_14240"``: the 14,240-triangle Poisson surface of the thesis' timing experiment.
  It is not a W_s of this arm: it is centred on its own origin and spans 3 x 6 x 3 m, more than
  the arm reaches, so it is given O_s = 0 and serves as the benchmark mesh. It is already
  watertight, consistently wound and free of self-intersections, so it ships unrepaired.
"""

from __future__ import annotations

import copy
import hashlib
import json
import logging
import math
import os
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from uvms.errors import WorkspaceError
from uvms.workspace import _bvh, _grid, _intersection, _predicates
from uvms.workspace._bvh import build_bvh, unsigned_distance_many
from uvms.workspace._grid import BOUNDARY, INSIDE, build_grid, contains_many, contains_one
from uvms.workspace._intersection import first_self_intersection

if TYPE_CHECKING:
    import trimesh  # imported where a mesh is read or checked: a start from the structures file needs none

log = logging.getLogger(__name__)

#: Number of grid cells the classification aims at: 1 MB of int8, a few percent of them touched.
GRID_CELLS = 1 << 20
_BVH_LEAF = 4


@dataclass(frozen=True)
class ShippedMesh:
    """A workspace mesh shipped in ``uvms/data``: package-relative path, O_s in F_b [m], r [m].

    ``center`` and ``wi_radius`` are None when the mesh's sidecar JSON holds them.
    """

    path: str
    center: tuple[float, float, float] | None
    wi_radius: float | None
    description: str


SHIPPED: dict[str, ShippedMesh] = {
    "thesis": ShippedMesh("ws_reference_736.ply", (1.35, 0.0, -0.2), 0.13, "the thesis' W_s (736 triangles, F_b)"),
    "reference_arm": ShippedMesh(
        "workspace/reference_arm_dexterous.ply",
        None,
        None,
        "W_s generated for the reference arm by `uvms workspace build` with default options",
    ),
    "bluerov2_alpha5": ShippedMesh(
        "workspace/bluerov2_alpha5_dexterous.ply",
        None,
        None,
        "W_s of the Reach Alpha 5 on the BlueROV2 Heavy, `uvms workspace build --model bluerov2-alpha5` "
        "(options in its sidecar and docs/results.md)",
    ),
    "pcl_poisson_14240": ShippedMesh(
        "ws_pcl_poisson_14240.ply",
        (0.0, 0.0, 0.0),
        0.5,
        "the thesis' 14,240-triangle Poisson benchmark mesh (own frame, not a W_s of this arm)",
    ),
}


def shipped_mesh_path(name: str) -> Path:
    """Filesystem path of a mesh shipped in the package (a key of :data:`SHIPPED`)."""
    if name not in SHIPPED:
        raise WorkspaceError(f"unknown shipped workspace {name!r}: expected one of {sorted(SHIPPED)}")
    return Path(str(resources.files("uvms") / "data" / SHIPPED[name].path))


def shipped_workspace(name: str = "thesis") -> Workspace:
    """Load a shipped workspace by its name in :data:`SHIPPED` (default ``"thesis"``)."""
    path = shipped_mesh_path(name)
    entry = SHIPPED[name]
    return Workspace.load(path, center=entry.center, wi_radius=entry.wi_radius)


def sidecar_path(mesh_path: str | Path) -> Path:
    """Path of the JSON sidecar holding O_s, r and the provenance of a saved mesh (``<mesh>.json``)."""
    p = Path(mesh_path)
    return p.with_name(p.name + ".json")


def structures_path(mesh_path: str | Path) -> Path:
    """Path of the file holding a mesh's checked arrays, BVH and grid (``<mesh>.npz``)."""
    p = Path(mesh_path)
    return p.with_name(p.name + ".npz")


# Bump when the structures file's layout changes; the key also covers the code that builds them.
STRUCTURES_VERSION = 1


def structures_key(mesh_file: bytes) -> str:
    """What a structures file must match to be used for a mesh file: its bytes and the builders' code.

    SHA-256 of the layout version, the grid and BVH sizes, the mesh file's bytes and the sources
    of what checks the mesh and builds the structures (the kernel modules, and this module's
    reader, checks and builders; not its queries), so an edit to any of them makes the file
    stale (it is then rebuilt, never trusted).
    """
    import inspect

    h = hashlib.sha256(f"uvms-workspace-structures-{STRUCTURES_VERSION}-{GRID_CELLS}-{_BVH_LEAF}".encode())
    h.update(hashlib.sha256(mesh_file).digest())
    for module in (_bvh, _grid, _intersection, _predicates):
        h.update(Path(module.__file__ or "").read_bytes())
    for builder in (_read_mesh, validate_mesh, _grid_arrays, Workspace._build, Workspace._adopt, Workspace._set_grid):
        h.update(inspect.getsource(builder).encode())
    return h.hexdigest()


def _cache_folder() -> Path:
    """Where loads leave the structures they built: ``$XDG_CACHE_HOME/uvms/workspace``."""
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "uvms" / "workspace"


def mesh_hash(vertices: np.ndarray, faces: np.ndarray) -> str:
    """SHA-256 of the float64 vertices and int64 faces: identifies a mesh independently of its file."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(faces, dtype=np.int64).tobytes())
    return h.hexdigest()


def validate_mesh(mesh: trimesh.Trimesh) -> None:
    """Check that a mesh bounds a solid W_s usable by the parity test (thesis 3.2.2.1-3.2.2.2).

    Checks, in order: not empty; finite vertices; no zero-area face; watertight (every edge in
    exactly two faces); consistent winding (each edge traversed once in each direction); one
    connected piece with Euler characteristic 2 (homeomorphic to a sphere, 3.2.2.1); positive
    enclosed volume (outward normals); no two faces properly crossing each other (proper
    crossings of edges through faces; coplanar overlaps are not looked for).

    Raises:
        WorkspaceError: naming the first check that failed.
    """
    # read-only C arrays, as Workspace holds them: the kernels are compiled for one signature only
    V = np.array(mesh.vertices, dtype=np.float64, order="C")
    F = np.array(mesh.faces, dtype=np.int64, order="C")
    V.flags.writeable = False
    F.flags.writeable = False
    if F.shape[0] == 0 or V.shape[0] == 0:
        raise WorkspaceError("mesh check 'not empty' failed: the mesh has no faces")
    if not np.isfinite(V).all():
        raise WorkspaceError("mesh check 'finite vertices' failed: a vertex has a NaN or infinite coordinate")
    tiny = 1e-14 * float(np.ptp(V, axis=0).max()) ** 2
    bad = np.flatnonzero(mesh.area_faces <= tiny)
    if bad.size:
        raise WorkspaceError(f"mesh check 'no degenerate face' failed: face {int(bad[0])} has zero area")
    if not mesh.is_watertight:
        raise WorkspaceError(
            "mesh check 'watertight' failed: some edges do not belong to exactly two faces (holes or "
            "non-manifold edges)"
        )
    if not mesh.is_winding_consistent:
        raise WorkspaceError(
            "mesh check 'consistent winding' failed: neighbouring faces traverse a shared edge in the same direction"
        )
    import trimesh

    pieces = trimesh.graph.connected_components(mesh.face_adjacency, nodes=np.arange(len(F)))
    if len(pieces) != 1:
        raise WorkspaceError(f"mesh check 'one piece' failed: the mesh has {len(pieces)} separate pieces")
    if mesh.euler_number != 2:
        raise WorkspaceError(
            f"mesh check 'sphere topology' failed: Euler characteristic {mesh.euler_number}, expected 2 "
            "(W_s must be homeomorphic to a sphere, thesis 3.2.2.1)"
        )
    if not mesh.volume > 0.0:
        raise WorkspaceError(
            f"mesh check 'positive volume' failed: enclosed volume {mesh.volume:.6g} m^3 (inverted faces?)"
        )
    boxes, nodes, order = build_bvh(V, F, _BVH_LEAF)
    t, u = first_self_intersection(V, F, boxes, nodes, order)
    if t >= 0:
        raise WorkspaceError(f"mesh check 'no self-intersection' failed: faces {t} and {u} cross")


def _as_point(p: Any, what: str) -> np.ndarray:
    try:
        a = np.asarray(p, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise WorkspaceError(f"{what}: expected a point (3,) of numbers, got {p!r}") from exc
    if a.shape != (3,):
        raise WorkspaceError(f"{what}: expected shape (3,), got {a.shape}")
    if not np.isfinite(a).all():
        raise WorkspaceError(f"{what}: expected finite coordinates, got {a}")
    return a


def _as_points(P: Any, what: str) -> np.ndarray:
    # always a new writeable C array: the one type the compiled queries see from here and from the
    # loop's kernels (a read-only or strided one made numba compile W_s's distance three times)
    try:
        a = np.array(P, dtype=np.float64, order="C")
    except (TypeError, ValueError) as exc:
        raise WorkspaceError(f"{what}: expected points (N, 3) of numbers") from exc
    if a.ndim != 2 or a.shape[1] != 3:
        raise WorkspaceError(f"{what}: expected shape (N, 3), got {a.shape}")
    if not np.isfinite(a).all():
        raise WorkspaceError(f"{what}: expected finite coordinates (row {int(np.argmin(np.isfinite(a).all(1)))})")
    return a


def _read_mesh(p: Path) -> trimesh.Trimesh:
    """The one triangle mesh in a file trimesh reads (duplicate vertices merged)."""
    import trimesh

    try:
        loaded = trimesh.load(p, force="mesh", process=True)
    except Exception as exc:
        raise WorkspaceError(f"workspace mesh {str(p)!r}: cannot be read as a mesh ({exc})") from exc
    if not isinstance(loaded, trimesh.Trimesh):
        raise WorkspaceError(
            f"mesh check 'not empty' failed: {str(p)!r} holds no triangle mesh ({type(loaded).__name__})"
        )
    return loaded


def _read_sidecar(p: Path, center: Any, wi_radius: float | None) -> tuple[dict[str, Any], Any, float]:
    """(metadata, O_s, r) of a mesh file: the arguments where given, else its JSON sidecar's."""
    metadata: dict[str, Any] = {}
    side = sidecar_path(p)
    if side.exists():
        try:
            meta = json.loads(side.read_text())
        except (OSError, ValueError) as exc:
            raise WorkspaceError(f"workspace sidecar {str(side)!r}: not valid JSON ({exc})") from exc
        center = meta.get("center") if center is None else center
        wi_radius = meta.get("wi_radius") if wi_radius is None else wi_radius
        metadata = dict(meta.get("metadata", {}))
    if center is None or wi_radius is None:
        raise WorkspaceError(f"workspace mesh {str(p)!r}: give center= and wi_radius= (no sidecar {side.name} found)")
    metadata.setdefault("source", str(p))
    return metadata, center, wi_radius


def _grid_arrays(
    V: np.ndarray, F: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, tuple[int, int, int]]:
    """(cells, col_start, col_tris, lo, h, dims): the classification grid of about GRID_CELLS cubes of side h."""
    lo_mesh = V.min(axis=0)
    extent = V.max(axis=0) - lo_mesh
    h = float(np.cbrt(np.prod(np.maximum(extent, 1e-12)) / GRID_CELLS))
    h = max(h, float(extent.max()) / 1024.0)
    dims = np.ceil(extent / h).astype(np.int64) + 2
    lo = lo_mesh - h
    nx, ny, nz = int(dims[0]), int(dims[1]), int(dims[2])
    cells, col_start, col_tris = build_grid(V, F, lo, h, nx, ny, nz)
    return cells, col_start, col_tris, lo, h, (nx, ny, nz)


class Workspace:
    """W_s (a watertight mesh in F_b), its centre O_s and the preferred ball W_i (thesis 3.2.2.1).

    Construction validates the mesh (:func:`validate_mesh`) and that W_i lies inside W_s, then
    builds the acceleration structures. Instances are immutable.

    Args:
        mesh: the boundary of W_s, vertices in F_b [m].
        center: O_s, the origin of F_s, in F_b [m], shape (3,).
        wi_radius: radius r of W_i [m], > 0.
        metadata: free-form provenance (recipe, parameters), saved in the sidecar JSON.

    Attributes:
        vertices: (V, 3) float64, F_b [m] (read-only).
        faces: (F, 3) int64, counter-clockwise seen from outside (read-only).
        center: O_s in F_b [m], (3,).
        wi_radius: r [m].
        volume: enclosed volume [m^3].
        hash: SHA-256 of the mesh (:func:`mesh_hash`).
        grid_shape: cells of the classification grid per axis; cell_size: their side [m].
        boundary_fraction: share of grid cells touched by the surface (where the exact test runs).

    Raises:
        WorkspaceError: the mesh fails a check (the message names it), O_s is not finite, r <= 0,
            or W_i is not inside W_s.
    """

    def __init__(
        self,
        mesh: trimesh.Trimesh,
        center: Any,
        wi_radius: float,
        metadata: dict[str, Any] | None = None,
    ) -> None:
        self._build(mesh, metadata)
        self._set_center(center, wi_radius)

    def _build(self, mesh: trimesh.Trimesh, metadata: dict[str, Any] | None) -> None:
        """Check the mesh and build its structures."""
        validate_mesh(mesh)
        V = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
        F = np.ascontiguousarray(mesh.faces, dtype=np.int64)
        self._adopt(V, F, float(mesh.volume), build_bvh(V, F, _BVH_LEAF), _grid_arrays(V, F), metadata)

    def _adopt(
        self,
        V: np.ndarray,
        F: np.ndarray,
        volume: float,
        bvh: tuple[np.ndarray, np.ndarray, np.ndarray],
        grid: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, tuple[int, int, int]],
        metadata: dict[str, Any] | None,
    ) -> None:
        """Take the checked mesh and its structures (built now, or read from the structures file)."""
        # read-only C arrays: the kernels are compiled for one signature only
        for a in (V, F, *bvh, *grid[:4]):
            a.flags.writeable = False
        self.vertices = V
        self.faces = F
        self.volume = volume
        self.hash = mesh_hash(V, F)
        self.metadata: dict[str, Any] = dict(metadata or {})
        self._bvh = bvh
        self._set_grid(*grid)

    def _set_center(self, center: Any, wi_radius: float) -> None:
        """Set O_s and r, checking that W_i lies inside W_s."""
        self.center = _as_point(center, "workspace centre O_s")
        self.center.flags.writeable = False
        if not (isinstance(wi_radius, int | float) and math.isfinite(wi_radius) and wi_radius > 0.0):
            raise WorkspaceError(f"W_i radius: expected a finite number > 0, got {wi_radius!r}")
        self.wi_radius = float(wi_radius)
        self._c = tuple(self.center.tolist())
        self._r2 = self.wi_radius**2
        depth = self.signed_distance(self.center)
        if depth < self.wi_radius:
            raise WorkspaceError(
                f"W_i (centre {self.center.tolist()}, radius {self.wi_radius}) is not inside W_s: the "
                f"centre is {depth:.4g} m from the boundary (thesis 3.2.2.1 requires W_i within W_s)"
            )

    def with_center(self, center: Any, wi_radius: float) -> Workspace:
        """The same W_s with another O_s and W_i radius (the acceleration structures are shared).

        Raises:
            WorkspaceError: O_s is not finite, r <= 0, or W_i is not inside W_s.
        """
        other = copy.copy(self)
        other.metadata = dict(self.metadata)
        other._set_center(center, wi_radius)
        return other

    def _set_grid(
        self,
        cells: np.ndarray,
        col_start: np.ndarray,
        col_tris: np.ndarray,
        lo: np.ndarray,
        h: float,
        dims: tuple[int, int, int],
    ) -> None:
        V, F = self.vertices, self.faces
        self.grid_shape = dims
        self.cell_size = h
        self.boundary_fraction = float(np.mean(cells == BOUNDARY))
        self._cells = cells
        self._lo = lo
        self._inv_h = 1.0 / h
        self._col_start = col_start
        self._col_tris = col_tris
        # The single-point query reads these from one tuple: attribute look-ups cost as much as
        # the test itself on untouched cells.
        self._fast = (
            float(lo[0]),
            float(lo[1]),
            float(lo[2]),
            self._inv_h,
            self.grid_shape[0],
            self.grid_shape[1],
            self.grid_shape[2],
            cells.tobytes(),
            V,
            F,
            col_start,
            col_tris,
        )

    # -- construction -------------------------------------------------------------------------

    @classmethod
    def load(
        cls,
        path: str | Path,
        center: Any = None,
        wi_radius: float | None = None,
        structures: bool = True,
    ) -> Workspace:
        """Load W_s from any mesh file trimesh reads (PLY, STL, OBJ, OFF, GLB...), vertices in F_b [m].

        Duplicate vertices are merged (STL files repeat them per face). ``center`` and
        ``wi_radius`` default to those of the sidecar ``<path>.json`` written by :meth:`save`.

        Checking the mesh and building its grid and BVH needs trimesh and compiled kernels (the
        better part of a first start). With ``structures``, their result is taken from a
        structures file instead when one matches the mesh file and this code
        (:func:`structures_key`): ``<path>.npz`` beside the mesh (the shipped meshes have one,
        :meth:`save` writes one), else the user's cache (``~/.cache/uvms/workspace``), where a
        load that had to build them leaves them.

        Raises:
            WorkspaceError: the file cannot be read as one triangle mesh, O_s / r are neither
                given nor in a sidecar, or a validation check fails.
        """
        p = Path(path)
        if not p.is_file():
            raise WorkspaceError(f"workspace mesh {str(p)!r}: no such file")
        metadata, center, wi_radius = _read_sidecar(p, center, wi_radius)
        if not structures:
            return cls(_read_mesh(p), center, wi_radius, metadata)
        key = structures_key(p.read_bytes())
        beside, cached = structures_path(p), _cache_folder() / f"{key}.npz"
        for candidate in (beside, cached):
            ws = cls._from_structures(candidate, key, center, wi_radius, metadata)
            if ws is not None:
                return ws
        ws = cls(_read_mesh(p), center, wi_radius, metadata)
        ws._write_structures(cached, key)
        return ws

    @classmethod
    def _from_structures(
        cls, path: Path, key: str, center: Any, wi_radius: float, metadata: dict[str, Any]
    ) -> Workspace | None:
        """The workspace from a structures file if it matches ``key``, else None (absent, stale, unreadable)."""
        if not path.is_file():
            return None
        try:
            with np.load(path, allow_pickle=False) as z:
                if str(z["key"]) != key:
                    log.info("workspace structures %s are stale: not used", path)
                    return None
                a = {name: z[name] for name in z.files}
        except (OSError, ValueError, KeyError) as exc:
            log.warning("workspace structures %s unreadable (%s): not used", path, exc)
            return None
        ws = cls.__new__(cls)
        n = a["dims"].tolist()
        ws._adopt(
            a["vertices"], a["faces"], float(a["volume"]), (a["boxes"], a["nodes"], a["order"]),
            (a["cells"], a["col_start"], a["col_tris"], a["lo"], float(a["h"]), (n[0], n[1], n[2])),
            metadata,
        )  # fmt: skip
        ws._set_center(center, wi_radius)
        return ws

    def _write_structures(self, path: Path, key: str) -> None:
        """Save the checked mesh and its structures for the next load (skipped where it cannot be written)."""
        boxes, nodes, order = self._bvh
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
            with tmp.open("wb") as f:
                np.savez_compressed(
                    f, key=np.array(key), vertices=self.vertices, faces=self.faces, volume=self.volume,
                    boxes=boxes, nodes=nodes, order=order, cells=self._cells, col_start=self._col_start,
                    col_tris=self._col_tris, lo=self._lo, h=self.cell_size, dims=np.array(self.grid_shape),
                )  # fmt: skip
            tmp.replace(path)  # atomic: a process loading at the same time never reads half a file
        except OSError as exc:  # a read-only cache: every load then builds them (about a second)
            log.info("cannot save the workspace structures %s: %s", path, exc)

    @classmethod
    def default(cls) -> Workspace:
        """The thesis' W_s with O_s = [1.35, 0, -0.2] m and r = 0.13 m in F_b."""
        return shipped_workspace("thesis")

    def save(self, path: str | Path) -> Path:
        """Write the mesh (format from the suffix, e.g. ``.ply``), its sidecar ``.json`` and its structures ``.npz``.

        The structures are those of the mesh as :meth:`load` reads it back from the file (so a
        later load uses them instead of checking the mesh and building them again).

        Returns:
            The path of the mesh file.
        """
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        self.mesh.export(p)
        sidecar_path(p).write_text(
            json.dumps(
                {
                    "frame": "F_b",
                    "units": "m",
                    "center": self.center.tolist(),
                    "wi_radius": self.wi_radius,
                    "volume": self.volume,
                    "faces": int(self.faces.shape[0]),
                    "hash": self.hash,
                    "metadata": self.metadata,
                },
                indent=2,
            )
            + "\n"
        )
        self.write_structures(p)
        return p

    @classmethod
    def write_structures(cls, mesh_path: str | Path) -> Path:
        """Check the mesh file as :meth:`load` reads it, and write its structures beside it (``<mesh>.npz``)."""
        p = Path(mesh_path)
        ws = cls.__new__(cls)  # no O_s or W_i: the structures do not depend on them
        ws._build(_read_mesh(p), None)
        ws._write_structures(structures_path(p), structures_key(p.read_bytes()))
        return structures_path(p)

    @property
    def mesh(self) -> trimesh.Trimesh:
        """A fresh trimesh of W_s's boundary (F_b, m); changing it does not change the workspace."""
        import trimesh

        return trimesh.Trimesh(self.vertices.copy(), self.faces.copy(), process=False)

    @property
    def bounds(self) -> np.ndarray:
        """Axis-aligned bounding box of W_s in F_b [m], (2, 3): lower then upper corner."""
        return np.array([self.vertices.min(axis=0), self.vertices.max(axis=0)])

    def __repr__(self) -> str:
        return (
            f"Workspace({self.faces.shape[0]} faces, volume {self.volume:.4g} m^3, "
            f"O_s={self.center.tolist()}, r={self.wi_radius})"
        )

    # -- queries ------------------------------------------------------------------------------

    def contains(self, p: Any) -> bool:
        """Whether the point p (3,) in F_b [m] is inside W_s: the exact ray-parity answer (3.2.2.2).

        Raises:
            WorkspaceError: p is not three finite numbers.
        """
        lx, ly, lz, ih, nx, ny, nz, cells, V, F, col_start, col_tris = self._fast
        try:
            x, y, z = p.tolist() if type(p) is np.ndarray else p
            fx = (x - lx) * ih
            fy = (y - ly) * ih
            fz = (z - lz) * ih
            if 0.0 <= fx < nx and 0.0 <= fy < ny and 0.0 <= fz < nz:
                j = int(fy)
                kk = int(fz)
                s = cells[(int(fx) * ny + j) * nz + kk]
                if s == BOUNDARY:
                    return bool(contains_one(V, F, col_start, col_tris, j * nz + kk, x, y, z))
                return s == INSIDE
            finite = math.isfinite(x) and math.isfinite(y) and math.isfinite(z)
        except (TypeError, ValueError) as exc:
            raise WorkspaceError(f"contains: expected a point (3,) of finite numbers, got {p!r}") from exc
        if not finite:
            raise WorkspaceError(f"contains: expected finite coordinates, got {p!r}")
        return False

    @property
    def query_arrays(self) -> tuple[Any, ...]:
        """What compiled code needs to query W_s, in the argument order of ``_grid.contains_many``.

        (vertices, faces, the grid's cells, column starts, column triangles, corner lo [m],
        1 / cell size [1/m], then the BVH's boxes, nodes and order of ``_bvh.unsigned_distance_many``).
        """
        return (
            self.vertices, self.faces, self._cells, self._col_start, self._col_tris, self._lo, self._inv_h,
            *self._bvh,
        )  # fmt: skip

    def contains_many(self, P: Any) -> np.ndarray:
        """Inside test of many points, (N, 3) in F_b [m] -> (N,) bool.

        Raises:
            WorkspaceError: P is not (N, 3) finite numbers.
        """
        A = _as_points(P, "contains_many")
        return contains_many(
            A, self.vertices, self.faces, self._cells, self._col_start, self._col_tris, self._lo, self._inv_h
        )

    def distance_to_boundary_many(self, P: Any) -> np.ndarray:
        """Unsigned distance from each point (N, 3) in F_b to the boundary of W_s [m], (N,)."""
        A = _as_points(P, "distance_to_boundary_many")
        return unsigned_distance_many(A, self.vertices, self.faces, *self._bvh)

    def distance_to_boundary(self, p: Any) -> float:
        """Unsigned distance from p (3,) in F_b to the boundary of W_s [m]."""
        A = _as_point(p, "distance_to_boundary")[None, :].copy()  # a writeable C array, as _as_points gives
        return float(unsigned_distance_many(A, self.vertices, self.faces, *self._bvh)[0])

    def signed_distance_many(self, P: Any) -> np.ndarray:
        """Signed distance to the boundary of W_s [m], positive inside, (N, 3) -> (N,)."""
        A = _as_points(P, "signed_distance_many")
        d = unsigned_distance_many(A, self.vertices, self.faces, *self._bvh)
        return np.where(self.contains_many(A), d, -d)

    def signed_distance(self, p: Any) -> float:
        """Signed distance from p (3,) in F_b to the boundary of W_s [m], positive inside.

        The pilot's display shows it: how far the end effector may move before the vehicle
        starts to follow (Algorithm 1).
        """
        d = self.distance_to_boundary(p)
        return d if self.contains(p) else -d

    def p_se(self, p: Any) -> np.ndarray:
        """p_se: the end-effector position p (3,) in F_b relative to O_s, in F_s = F_b axes [m] (3.2.2.1)."""
        return _as_point(p, "p_se") - self.center

    def in_preferred(self, p: Any) -> bool:
        """Whether p (3,) in F_b [m] is inside W_i = {||p_se|| < r} (open ball, thesis 3.2.2.1).

        Raises:
            WorkspaceError: p is not three finite numbers.
        """
        cx, cy, cz = self._c
        try:
            x, y, z = p.tolist() if type(p) is np.ndarray else p
            d2 = (x - cx) ** 2 + (y - cy) ** 2 + (z - cz) ** 2
        except (TypeError, ValueError) as exc:
            raise WorkspaceError(f"in_preferred: expected a point (3,) of numbers, got {p!r}") from exc
        if not math.isfinite(d2):
            raise WorkspaceError(f"in_preferred: expected finite coordinates, got {p!r}")
        return bool(d2 < self._r2)
