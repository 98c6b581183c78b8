"""W_s: exactness of the inside test against an independent ray-parity oracle, validation, generation."""

from __future__ import annotations

import argparse
import subprocess
import sys
from fractions import Fraction

import numpy as np
import pytest
import trimesh
from numba import njit

from server.workspace_cli import add_workspace_parser
from uvms.errors import WorkspaceError
from uvms.kinematics.dh import chain_from_dh, forward_kinematics
from uvms.model import load_model
from uvms.workspace import Workspace, shipped_mesh_path, shipped_workspace, sidecar_path
from uvms.workspace._predicates import edge_side, orient3d
from uvms.workspace.generation import (
    DexterityOptions,
    DHArm,
    compare_workspaces,
    generate_dexterous_workspace,
    thesis_workspace,
)

SHIPPED = ("thesis", "reference_arm", "pcl_poisson_14240")


@njit(cache=True)
def _parity(tri, P, d):
    """Moller-Trumbore crossing count of rays P + t d, t > 0, over every triangle (brute force)."""
    T = tri.shape[0]
    e1 = tri[:, 1] - tri[:, 0]
    e2 = tri[:, 2] - tri[:, 0]
    h = np.empty((T, 3))
    f = np.zeros(T)
    for t in range(T):
        h[t, 0] = d[1] * e2[t, 2] - d[2] * e2[t, 1]
        h[t, 1] = d[2] * e2[t, 0] - d[0] * e2[t, 2]
        h[t, 2] = d[0] * e2[t, 1] - d[1] * e2[t, 0]
        a = e1[t, 0] * h[t, 0] + e1[t, 1] * h[t, 1] + e1[t, 2] * h[t, 2]
        if a != 0.0:
            f[t] = 1.0 / a
    out = np.zeros(P.shape[0], dtype=np.bool_)
    for n in range(P.shape[0]):
        count = 0
        for t in range(T):
            sx, sy, sz = P[n, 0] - tri[t, 0, 0], P[n, 1] - tri[t, 0, 1], P[n, 2] - tri[t, 0, 2]
            u = f[t] * (sx * h[t, 0] + sy * h[t, 1] + sz * h[t, 2])
            if u < 0.0 or u > 1.0 or f[t] == 0.0:
                continue
            qx = sy * e1[t, 2] - sz * e1[t, 1]
            qy = sz * e1[t, 0] - sx * e1[t, 2]
            qz = sx * e1[t, 1] - sy * e1[t, 0]
            v = f[t] * (d[0] * qx + d[1] * qy + d[2] * qz)
            if v < 0.0 or u + v > 1.0:
                continue
            if f[t] * (e2[t, 0] * qx + e2[t, 1] * qy + e2[t, 2] * qz) > 0.0:
                count += 1
        out[n] = count % 2 == 1
    return out


def oracle_contains(ws: Workspace, P: np.ndarray, seed: int = 7) -> np.ndarray:
    """Majority of three random-direction parity counts (the third only where two disagree)."""
    rng = np.random.default_rng(seed)
    dirs = rng.normal(size=(3, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    tri = ws.vertices[ws.faces]
    a = _parity(tri, P, dirs[0])
    b = _parity(tri, P, dirs[1])
    out = a.copy()
    split = np.flatnonzero(a != b)
    if split.size:
        out[split] = _parity(tri, P[split], dirs[2])
    return out


@pytest.fixture(scope="module", params=SHIPPED)
def ws(request) -> Workspace:
    return shipped_workspace(request.param)


def _box(lo=(0.0, 0.0, 0.0), size=1.0) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=(size,) * 3).apply_translation(np.asarray(lo) + size / 2)


def test_contains_matches_ray_parity_oracle_on_100k_points(ws):
    rng = np.random.default_rng(1)
    lo, hi = ws.bounds
    P = rng.uniform(lo, hi, size=(100_000, 3))
    got = ws.contains_many(P)
    want = oracle_contains(ws, P)
    bad = np.flatnonzero(got != want)
    if bad.size:
        dist = np.abs(trimesh.proximity.signed_distance(ws.mesh, P[bad]))
        assert (dist < 1e-9).all(), f"{bad.size} disagreements, e.g. {P[bad[np.argmax(dist)]]}"
    assert 0.05 < got.mean() < 0.95  # both classes are exercised
    single = np.array([ws.contains(p) for p in P[:3000]])
    np.testing.assert_array_equal(single, got[:3000])


def test_contains_is_exact_when_the_ray_grazes_vertices_and_edges(ws):
    rng = np.random.default_rng(2)
    V, F = ws.vertices, ws.faces
    lo, hi = ws.bounds
    # The +x ray of the implementation passes exactly through a vertex or an edge midpoint.
    at_vertex = V[rng.integers(0, len(V), 1500)].copy()
    e = F[rng.integers(0, len(F), 1500)]
    on_edge = 0.5 * (V[e[:, 0]] + V[e[:, 1]])
    P = np.vstack([at_vertex, on_edge])
    P[:, 0] = rng.uniform(lo[0] - 0.1, hi[0] + 0.1, len(P))
    got = ws.contains_many(P)
    want = oracle_contains(ws, P)
    bad = np.flatnonzero(got != want)
    if bad.size:
        dist = np.abs(trimesh.proximity.signed_distance(ws.mesh, P[bad]))
        assert (dist < 1e-9).all(), f"{bad.size} disagreements, e.g. {P[bad[np.argmax(dist)]]}"
    np.testing.assert_array_equal([ws.contains(p) for p in P[:500]], got[:500])


@pytest.mark.parametrize("name", ["thesis", "reference_arm"])
def test_vehicle_side_and_far_points_are_rejected(name):
    w = shipped_workspace(name)
    rng = np.random.default_rng(3)
    # The vehicle box (x in [-2.15, 0.15]) and the arm base.
    vehicle = rng.uniform((-2.15, -1.0, -0.2), (0.15, 1.0, 0.8), size=(5000, 3))
    assert not w.contains_many(vehicle).any()
    assert not w.contains((0.0, 0.0, 0.0))
    far = rng.normal(size=(2000, 3))
    far *= 50.0 / np.linalg.norm(far, axis=1, keepdims=True)
    assert not w.contains_many(far).any()
    assert not any(w.contains(p) for p in far[:200])
    assert w.contains(w.center) and w.in_preferred(w.center)


def test_far_points_are_rejected_by_the_benchmark_mesh():
    w = shipped_workspace("pcl_poisson_14240")
    far = np.array([[10.0, 0.0, 0.0], [0.0, -10.0, 0.0], [0.0, 0.0, 1e6], [1.6, 0.0, 0.0]])
    assert not w.contains_many(far).any()
    assert w.contains((0.0, 0.0, 0.0)) and w.contains((1.4, 0.0, 0.0))


def test_signed_distance_agrees_with_trimesh(ws):
    rng = np.random.default_rng(4)
    lo, hi = ws.bounds
    P = rng.uniform(lo - 0.3, hi + 0.3, size=(300, 3))
    want = trimesh.proximity.signed_distance(ws.mesh, P)
    np.testing.assert_allclose(ws.signed_distance_many(P), want, atol=1e-6, rtol=0)
    np.testing.assert_allclose([ws.signed_distance(p) for p in P[:50]], want[:50], atol=1e-6, rtol=0)


def _triangle_dist2_vectors(p, a, b, c):
    """Ericson 5.1.5 in numpy 3-vectors: the form the BVH's scalar kernel replaced (its bits to keep)."""
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = ab @ ap, ac @ ap
    if d1 <= 0.0 and d2 <= 0.0:
        return (p - a) @ (p - a)
    bp, cp = p - b, p - c
    d3, d4, d5, d6 = ab @ bp, ac @ bp, ab @ cp, ac @ cp
    vc, vb, va = d1 * d4 - d3 * d2, d5 * d2 - d1 * d6, d3 * d6 - d5 * d4
    if d3 >= 0.0 and d4 <= d3:
        q = b
    elif vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        q = a + d1 / (d1 - d3) * ab
    elif d6 >= 0.0 and d5 <= d6:
        q = c
    elif vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        q = a + d2 / (d2 - d6) * ac
    elif va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        q = b + (d4 - d3) / ((d4 - d3) + (d5 - d6)) * (c - b)
    else:
        denom = 1.0 / (va + vb + vc)
        q = a + ab * (vb * denom) + ac * (vc * denom)
    return (p - q) @ (p - q)


def test_the_distance_is_the_nearest_triangle_s_to_the_bit(ws):
    """The BVH's distance is the least point-triangle distance over all triangles, as numpy vectors compute it."""
    from uvms.workspace._bvh import unsigned_distance_many

    rng = np.random.default_rng(11)
    lo, hi = ws.bounds
    P = rng.uniform(lo - 0.2, hi + 0.2, size=(40, 3))
    V, F = ws.vertices, ws.faces
    want = [np.sqrt(min(_triangle_dist2_vectors(p, *V[f]) for f in F)) for p in P]
    np.testing.assert_array_equal(unsigned_distance_many(P, V, F, *ws._bvh), want)


def test_closer_than_answers_as_the_distance_below_r(ws):
    """closer_than_many(P, r) is unsigned_distance_many(P) < r: any r, at and one step above the distance."""
    from uvms.workspace._bvh import closer_than_many, unsigned_distance_many

    rng = np.random.default_rng(12)
    lo, hi = ws.bounds
    P = rng.uniform(lo - 0.3, hi + 0.3, size=(400, 3))
    arrays = (ws.vertices, ws.faces, *ws._bvh)
    d = unsigned_distance_many(P, *arrays)
    for r in (0.0, 1e-4, 0.01, 0.05, 0.2, 1.0, np.inf):
        np.testing.assert_array_equal(closer_than_many(P, r, *arrays), d < r, err_msg=f"r = {r}")
    for k in range(0, len(P), 7):
        p = P[k : k + 1]
        assert not closer_than_many(p, d[k], *arrays)[0]
        assert closer_than_many(p, np.nextafter(d[k], np.inf), *arrays)[0]


def test_preferred_ball_is_open_and_centred_on_o_s():
    w = Workspace.default()
    np.testing.assert_array_equal(w.center, [1.35, 0.0, -0.2])
    assert w.wi_radius == 0.13
    assert w.in_preferred(w.center + np.array([0.0, 0.0, 0.1299]))
    assert not w.in_preferred(w.center + np.array([0.0, 0.13, 0.0]))
    np.testing.assert_allclose(w.p_se([1.35, 0.1, 0.0]), [0.0, 0.1, 0.2])


def test_bad_query_input_raises():
    w = Workspace.default()
    for bad in ([np.nan, 0.0, 0.0], [1.0, 2.0], "abc", np.zeros((2, 3)), [np.inf, 0, 0]):
        with pytest.raises(WorkspaceError):
            w.contains(bad)
        with pytest.raises(WorkspaceError):
            w.in_preferred(bad)
    with pytest.raises(WorkspaceError):
        w.contains_many(np.zeros((4, 2)))
    with pytest.raises(WorkspaceError):
        w.contains_many([[0.0, np.nan, 0.0]])
    with pytest.raises(WorkspaceError):
        w.signed_distance([0.0, 0.0])


def test_exact_predicates_against_rational_arithmetic():
    rng = np.random.default_rng(5)
    for _ in range(300):
        a, b, c = rng.normal(size=(3, 3))
        # p on the plane of abc up to rounding: the floating-point filter must fall back.
        u, v = rng.random(2)
        p = a + u * (b - a) + v * (c - a) + rng.choice([0.0, 1e-17, -1e-16]) * rng.normal(size=3)
        V = np.array([a, b, c])
        M = [[Fraction(V[r, i]) - Fraction(p[i]) for i in range(3)] for r in range(3)]
        det = (
            M[0][0] * (M[1][1] * M[2][2] - M[1][2] * M[2][1])
            - M[0][1] * (M[1][0] * M[2][2] - M[1][2] * M[2][0])
            + M[0][2] * (M[1][0] * M[2][1] - M[1][1] * M[2][0])
        )
        assert orient3d(V, 0, 1, 2, p) == (det > 0) - (det < 0)
        ay, az, by, bz, py, pz = a[1], a[2], b[1], b[2], p[1], p[2]
        d2 = (Fraction(ay) - Fraction(py)) * (Fraction(bz) - Fraction(pz)) - (Fraction(az) - Fraction(pz)) * (
            Fraction(by) - Fraction(py)
        )
        s = edge_side(ay, az, by, bz, py, pz)
        if d2 != 0:
            assert s == (d2 > 0) - (d2 < 0)
        assert edge_side(by, bz, ay, az, py, pz) == -s


def test_save_and_load_round_trip(tmp_path):
    w = Workspace.default()
    path = w.save(tmp_path / "ws.ply")
    assert sidecar_path(path).exists()
    back = Workspace.load(path)
    np.testing.assert_array_equal(back.center, w.center)
    assert back.wi_radius == w.wi_radius
    assert back.volume == pytest.approx(w.volume, rel=1e-12)
    w.mesh.export(tmp_path / "ws.stl")  # STL repeats vertices per face: load must merge them
    stl = Workspace.load(tmp_path / "ws.stl", center=w.center, wi_radius=0.1)
    P = np.random.default_rng(6).uniform(*w.bounds, size=(5000, 3))
    np.testing.assert_array_equal(stl.contains_many(P), w.contains_many(P))
    with pytest.raises(WorkspaceError, match="give center"):
        Workspace.load(tmp_path / "ws.stl")
    with pytest.raises(WorkspaceError, match="no such file"):
        Workspace.load(tmp_path / "missing.ply", center=(0, 0, 0), wi_radius=0.1)


def test_bad_meshes_are_rejected(tmp_path):
    box = _box()
    inside = (0.5, 0.5, 0.5)
    Workspace(box, inside, 0.1)  # the good one passes

    open_box = box.copy()
    open_box.update_faces(np.arange(len(box.faces)) != 0)
    inverted = box.copy()
    inverted.invert()
    spiked = trimesh.creation.icosphere(subdivisions=2)
    spiked.vertices[0] *= -1.6  # pulled through the opposite side: one piece, but it crosses itself
    spiked.apply_translation(np.asarray(inside) - (0.0, 0.3, 0.0))
    two_pieces = trimesh.util.concatenate([box, _box(lo=(3.0, 0.0, 0.0))])
    cases = {
        "watertight": open_box,
        "positive volume": inverted,
        "no self-intersection": spiked,
        "one piece": two_pieces,
        "not empty": trimesh.Trimesh(),
    }
    for check, mesh in cases.items():
        with pytest.raises(WorkspaceError, match=check):
            Workspace(mesh, inside, 0.1)
    flipped = box.copy()
    flipped.faces[0] = flipped.faces[0, ::-1]
    with pytest.raises(WorkspaceError, match="consistent winding"):
        Workspace(flipped, inside, 0.1)
    torus = trimesh.creation.torus(major_radius=1.0, minor_radius=0.3)
    with pytest.raises(WorkspaceError, match="sphere topology"):
        Workspace(torus, (1.0, 0.0, 0.0), 0.1)
    with pytest.raises(WorkspaceError, match="not inside W_s"):
        Workspace(box, inside, 0.6)
    with pytest.raises(WorkspaceError, match="radius"):
        Workspace(box, inside, -1.0)
    (tmp_path / "empty.ply").write_text("")
    with pytest.raises(WorkspaceError):
        Workspace.load(tmp_path / "empty.ply", center=inside, wi_radius=0.1)


def test_thesis_recipe_reproduces_the_shipped_mesh():
    model = load_model()
    arm = DHArm.from_model(model)
    # The shipped mesh's arm samples sit 0.1 m closer to the base than Table B.1 gives in the
    # recipe's posture (q5 = pi/2 folds the tool back along the forearm): a 0.35 m tool does it.
    d = arm.d.copy()
    d[5] = 0.35
    shorter = DHArm(arm.a, d, arm.alpha, arm.q_min, arm.q_max)
    rebuilt = thesis_workspace(shorter)
    ref = shipped_workspace("thesis")
    assert len(rebuilt.faces) == len(ref.faces) == 736
    cmp = compare_workspaces(rebuilt, ref, samples=5000)
    assert cmp.hausdorff < 1e-6  # the PLY stores float32
    assert cmp.volume_a == pytest.approx(ref.volume, rel=1e-6)
    table = compare_workspaces(thesis_workspace(arm), ref, samples=5000)
    assert table.hausdorff == pytest.approx(0.1, abs=1e-3)


def _dls(arm: DHArm, targets: np.ndarray, q: np.ndarray, iterations: int = 60) -> np.ndarray:
    """Position IK by damped least squares, clipped to the joint limits; returns |p(q) - target|."""
    for _ in range(iterations):
        p = forward_kinematics(chain_from_dh(arm.dh), q)[:, :3, 3]
        J = np.empty((len(q), 3, 6))
        for j in range(6):
            dq = q.copy()
            dq[:, j] += 1e-7
            J[:, :, j] = (forward_kinematics(chain_from_dh(arm.dh), dq)[:, :3, 3] - p) / 1e-7
        JJt = J @ J.transpose(0, 2, 1) + 1e-6 * np.eye(3)
        step = np.einsum("nji,nj->ni", J, np.linalg.solve(JJt, (targets - p)[:, :, None])[..., 0])
        q = np.clip(q + step, arm.q_min, arm.q_max)
    return np.linalg.norm(targets - forward_kinematics(chain_from_dh(arm.dh), q)[:, :3, 3], axis=1)


def _inverse_kinematics_residual(arm: DHArm, targets: np.ndarray) -> np.ndarray:
    """Best position-IK residual per target [m], seeded by the nearest random configurations."""
    from scipy.spatial import cKDTree

    seeds = np.random.default_rng(9).uniform(arm.q_min, arm.q_max, size=(100_000, 6))
    tree = cKDTree(forward_kinematics(chain_from_dh(arm.dh), seeds)[:, :3, 3])
    _, idx = tree.query(targets)
    res = _dls(arm, targets, seeds[idx])
    retry = np.flatnonzero(res > 1e-9)
    if retry.size:
        _, many = tree.query(targets[retry], k=16)
        again = _dls(arm, np.repeat(targets[retry], 16, axis=0), seeds[many.ravel()], 100)
        res[retry] = np.minimum(res[retry], again.reshape(-1, 16).min(axis=1))
    return res


def test_dexterous_generation_is_watertight_reachable_and_holds_its_samples():
    model = load_model()
    arm = DHArm.from_model(model)
    result = generate_dexterous_workspace(arm, DexterityOptions(n_samples=300_000, voxel=0.2))
    w = result.workspace
    mesh = w.mesh
    assert mesh.is_watertight and mesh.is_winding_consistent and w.volume > 1.0
    assert _inverse_kinematics_residual(arm, w.vertices).max() < 1e-6
    assert len(result.dexterous_points) > 100
    assert w.contains_many(result.dexterous_points).all()
    assert (result.coverage >= 0.75).all()
    # Kept clear of the vehicle and the base, in front of the vehicle.
    assert w.vertices[:, 0].min() >= 0.45 - 0.2
    assert np.linalg.norm(w.vertices, axis=1).min() >= 0.6 - 0.2
    assert w.contains(w.center) and w.signed_distance(w.center) >= w.wi_radius


def test_shipped_reference_arm_mesh_is_reachable():
    w = shipped_workspace("reference_arm")
    arm = DHArm.from_model(load_model())
    assert w.metadata["recipe"] == "dexterous"
    assert _inverse_kinematics_residual(arm, w.vertices[::4]).max() < 1e-6


def test_cli_builds_the_thesis_recipe(tmp_path, capsys):
    parser = argparse.ArgumentParser()
    add_workspace_parser(parser.add_subparsers(dest="command"))
    out = tmp_path / "thesis.ply"
    args = parser.parse_args(["workspace", "build", "--recipe", "thesis", "--out", str(out), "--compare-reference"])
    assert args.func(args) == 0
    text = capsys.readouterr().out
    assert "Hausdorff" in text and "volume" in text
    assert Workspace.load(out).volume == pytest.approx(thesis_workspace(DHArm.from_model(load_model())).volume)
    bad = parser.parse_args(["workspace", "build", "--model", str(tmp_path / "nope.toml"), "--out", str(out)])
    assert bad.func(bad) == 1


def test_shipped_paths_resolve_inside_the_package():
    for name in SHIPPED:
        assert shipped_mesh_path(name).is_file()
    with pytest.raises(WorkspaceError, match="unknown"):
        shipped_mesh_path("nope")


# -- the structures file (<mesh>.npz): a start without checking the mesh or compiling its builders --


def _same_workspace(a: Workspace, b: Workspace) -> None:
    """Every array the queries read, and the queries' answers, are the same."""
    for name in ("vertices", "faces", "_cells", "_col_start", "_col_tris", "_lo"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    for x, y in zip(a._bvh, b._bvh, strict=True):
        np.testing.assert_array_equal(x, y)
    assert (a.volume, a.cell_size, a.grid_shape, a.hash) == (b.volume, b.cell_size, b.grid_shape, b.hash)
    P = np.random.default_rng(7).uniform(*a.bounds, size=(2000, 3))
    np.testing.assert_array_equal(a.contains_many(P), b.contains_many(P))
    np.testing.assert_array_equal(a.signed_distance_many(P), b.signed_distance_many(P))


@pytest.mark.parametrize("name", ["thesis", "reference_arm", "bluerov2_alpha5"])
def test_the_shipped_structures_files_are_fresh_and_equal_a_build(name):
    from uvms.workspace.query import structures_key, structures_path

    path = shipped_mesh_path(name)
    with np.load(structures_path(path)) as z:
        shipped_key = str(z["key"])
    assert shipped_key == structures_key(path.read_bytes()), (
        f"{structures_path(path).name} is stale (the mesh or the code that checks it and builds its grid and "
        "BVH changed): run `uv run uvms workspace structures`"
    )
    _same_workspace(shipped_workspace(name), Workspace.load(path, *SHIPPED_CENTER[name], structures=False))


SHIPPED_CENTER = {"thesis": ((1.35, 0.0, -0.2), 0.13), "reference_arm": (None, None), "bluerov2_alpha5": (None, None)}


def test_a_stale_structures_file_is_not_used(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    box = trimesh.creation.box()
    path = Workspace(box, (0.0, 0.0, 0.0), 0.1).save(tmp_path / "box.ply")
    assert (tmp_path / "box.ply.npz").exists()  # save() writes the structures beside the mesh
    assert Workspace.load(path).volume == pytest.approx(1.0)
    # another mesh under the same name: the old structures must not answer for it
    trimesh.creation.box(extents=(2.0, 1.0, 1.0)).export(path)
    bigger = Workspace.load(path)
    assert bigger.volume == pytest.approx(2.0)
    assert bigger.contains((0.9, 0.0, 0.0)) and not Workspace.load(path, structures=False).contains((1.1, 0, 0))
    # the rebuilt structures went to the user's cache (the one beside the mesh stays as it was)
    cached = list((tmp_path / "cache" / "uvms" / "workspace").glob("*.npz"))
    assert len(cached) == 1
    (tmp_path / "box.ply.npz").unlink()
    _same_workspace(Workspace.load(path), Workspace.load(path, structures=False))


def test_an_unreadable_structures_file_is_rebuilt(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    path = Workspace(trimesh.creation.box(), (0.0, 0.0, 0.0), 0.1).save(tmp_path / "box.ply")
    (tmp_path / "box.ply.npz").write_bytes(b"not an npz")
    assert Workspace.load(path).volume == pytest.approx(1.0)


def test_loading_the_shipped_workspace_imports_no_trimesh():
    # trimesh (with scipy.ndimage, used only with it) costs about 1.5 s of every start; the shipped
    # structures make it unnecessary
    code = (
        "import sys, uvms, server.app; uvms.shipped_workspace(); "
        "print(sorted(m for m in ('trimesh', 'scipy.ndimage') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]", out
