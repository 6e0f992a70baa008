"""Exact signed distance, normal and contact stiffness at faces, edges and vertices of rigid
surfaces (issue 13: the face normal of the closest triangle gave wrong gaps at edges and
vertices, e.g. contact 1 mm outside the pile's apex).

* the gap and normal against the analytic answer: around a box's edges and vertices (inside
  and outside), near the pile's apex, inside the reflex edge and vertex of a cube with one
  octant removed;
* the sign against the generalised winding number (no force on any point outside) for a cube,
  the sphere and the pile, points near edges and vertices included, and no jumps (the signed
  distance is 1-Lipschitz; the face-normal gap of main jumped by up to 333 |dx| on the pile);
* the compiled exhaustive search, its numpy fallback and the BVH (compiled and its numpy twin)
  give the same answer;
* the corner stiffness (normal and frictional) against finite differences at face, edge and
  vertex features, and the assembled Newton matrix with corners at a reflex edge.
"""
import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from mpmx import compiled
from mpmx.contact import rigid
from mpmx.contact.features import EDGE, FACE, VERTEX
from mpmx.contact.penalty import ContactCorners, corner_contact
from mpmx.contact.rigid import RigidBody

MESHES = Path(__file__).resolve().parents[1] / "meshes"


# ----------------------------------------------------------------------------------- helpers
def voxel_surface(filled: np.ndarray, h: float) -> trimesh.Trimesh:
    """The closed surface of the union of the voxels ``filled`` (nx, ny, nz) of size ``h``: two
    triangles per voxel face between a filled and an empty voxel, outward."""
    quads = []
    pad = np.pad(filled, 1)
    for a in range(3):
        b, c = (a + 1) % 3, (a + 2) % 3  # e_b x e_c = e_a
        for side in (1, -1):
            nb = np.roll(pad, -side, axis=a)
            for ijk in np.argwhere(pad & ~nb):
                base = ijk - 1 + (side > 0) * np.eye(3, dtype=int)[a]
                corners = [base + u * np.eye(3, dtype=int)[b] + v * np.eye(3, dtype=int)[c]
                           for u, v in ((0, 0), (1, 0), (1, 1), (0, 1))]
                quads.append(corners if side > 0 else corners[::-1])
    quads = h * np.array(quads, dtype=float)  # (nq, 4, 3)
    tris = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    mesh = trimesh.Trimesh(tris.reshape(-1, 3), np.arange(3 * len(tris)).reshape(-1, 3))
    mesh.merge_vertices()
    assert mesh.is_watertight and mesh.volume == pytest.approx(h**3 * filled.sum(), rel=1e-12)
    return mesh


def notched_cube(n: int = 2) -> trimesh.Trimesh:
    """[0, 1]^3 without the octant [0.5, 1]^3 (a reflex vertex at (0.5, 0.5, 0.5) and three
    reflex edges), n voxels per unit: 48 triangles for n = 2, 192 for 4."""
    filled = np.ones((n, n, n), dtype=bool)
    filled[n // 2:, n // 2:, n // 2:] = False
    return voxel_surface(filled, 1.0 / n)


def box_distance(p, lo, hi):
    """Exact signed distance (n,) and outward normal (n, 3) of the box [lo, hi]."""
    c, e = 0.5 * (lo + hi), 0.5 * (hi - lo)
    q = np.abs(p - c) - e
    out = np.maximum(q, 0.0)
    d_out = np.linalg.norm(out, axis=1)
    inside = np.all(q < 0.0, axis=1)
    k = np.argmax(q, axis=1)
    n_in = np.zeros_like(p)
    n_in[np.arange(len(p)), k] = np.sign(p - c)[np.arange(len(p)), k]
    n_out = out * np.sign(p - c) / np.where(d_out > 0, d_out, 1.0)[:, None]
    return np.where(inside, q.max(axis=1), d_out), np.where(inside[:, None], n_in, n_out)


def winding_number(mesh, points, chunk=256):
    """Generalised winding number (n,) of a closed surface: 1 inside, 0 outside (exact up to
    rounding away from the surface; van Oosterom and Strackee's solid angle)."""
    tris = mesh.triangles.view(np.ndarray)
    out = np.empty(len(points))
    for lo in range(0, len(points), chunk):
        r = tris[None] - points[lo:lo + chunk, None, None, :]  # (p, f, 3, 3)
        a, b, c = r[:, :, 0], r[:, :, 1], r[:, :, 2]
        la, lb, lc = (np.linalg.norm(v, axis=-1) for v in (a, b, c))
        det = np.einsum("pfi,pfi->pf", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("pfi,pfi->pf", a, b) * lc + np.einsum("pfi,pfi->pf", b, c) * la
               + np.einsum("pfi,pfi->pf", c, a) * lb)
        out[lo:lo + chunk] = np.arctan2(det, den).sum(axis=1) / (2.0 * math.pi)
    return out


def near_surface_points(mesh, rng, n, scale):
    """Points around a surface: on faces, edges and vertices, moved by up to ``scale`` in random
    directions (inside and outside)."""
    tris = mesh.triangles.view(np.ndarray)
    f = rng.integers(len(tris), size=n)
    w = rng.dirichlet((1.0, 1.0, 1.0), size=n)
    w[: n // 3, 2] = 0.0  # on edges
    w[n // 3: 2 * n // 3] = np.eye(3)[rng.integers(3, size=2 * n // 3 - n // 3)]  # on vertices
    w /= w.sum(axis=1, keepdims=True)
    base = np.einsum("nk,nki->ni", w, tris[f])
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return base + d * scale * rng.uniform(1e-3, 1.0, size=(n, 1))


def corners_at(points, body_index=0, eps_N=1e6, eps_T=5e5, mu=0.0, f_T_old=None, X=None, db=None):
    """ContactCorners of bare points (no grid: the contact laws only)."""
    nc = len(points)
    full = lambda v: np.full(nc, float(v))  # noqa: E731
    return ContactCorners(owner=np.arange(nc), key=np.arange(nc), body=np.full(nc, body_index),
                          X=points.copy() if X is None else X, cell=np.zeros(nc, dtype=np.int64),
                          nodes=np.zeros((nc, 8), dtype=np.int64), N=np.zeros((nc, 8)),
                          eps_N=full(eps_N), eps_T=full(eps_T), mu=full(mu),
                          f_T_old=np.zeros((nc, 3)) if f_T_old is None else f_T_old,
                          slipped=np.zeros(nc, dtype=bool), db=np.zeros((nc, 3)) if db is None else db)


@pytest.fixture(params=["compiled", "numpy", "bvh", "bvh numpy"])
def search(request, monkeypatch):
    """The four searches: the compiled exhaustive one, its numpy fallback, the BVH (compiled) and
    its numpy twin, on every surface."""
    if request.param in ("numpy", "bvh numpy"):
        monkeypatch.setattr(compiled, "AVAILABLE", False)
    if request.param.startswith("bvh"):
        monkeypatch.setattr(rigid, "BRUTE_FORCE_FACES", 0)
    elif compiled.AVAILABLE or request.param == "numpy":
        monkeypatch.setattr(rigid, "BRUTE_FORCE_FACES", 10**6)
    return request.param


# ------------------------------------------------------------------ exact distance and normal
@pytest.mark.parametrize("surface", ["cube.stl", "subdivided box"])
def test_box_distance_and_normal_are_exact(surface, search):
    if surface == "cube.stl":
        mesh = trimesh.load(MESHES / "cube.stl", force="mesh")  # 12 triangles, float32 corners
    else:
        mesh = trimesh.creation.box(extents=(1.0, 0.6, 0.3)).subdivide().subdivide()  # 192
    body = RigidBody(mesh)
    lo, hi = mesh.bounds
    rng = np.random.default_rng(1)
    L = hi - lo
    # near the 8 vertices and 12 edges (inside and outside) and anywhere around the box
    vertex = lo + L * rng.integers(2, size=(3000, 3))
    p = np.concatenate([vertex + 0.05 * L.min() * rng.normal(size=(3000, 3)),
                        rng.uniform(lo - 0.3 * L, hi + 0.3 * L, size=(3000, 3))])
    edge = vertex.copy()
    axis = rng.integers(3, size=3000)
    edge[np.arange(3000), axis] = rng.uniform(lo, hi, size=(3000, 3))[np.arange(3000), axis]
    p = np.concatenate([p, edge + 0.05 * L.min() * rng.normal(size=(3000, 3))])
    gap, normal = box_distance(p, lo, hi)
    # inside, the normal is that of the nearest face: leave out points almost equidistant
    q = np.sort(np.abs(p - 0.5 * (lo + hi)) - 0.5 * L, axis=1)
    unique = (gap > 0) | (q[:, 2] - q[:, 1] > 1e-9)
    sd = body.signed_distance(p)
    err_gap = np.abs(sd.gap - gap).max()
    err_n = np.abs(sd.normal - normal)[unique].max()
    print(f"{surface} ({search}): |gap error| {err_gap:.1e} m, |normal error| {err_n:.1e}")
    assert err_gap <= 1e-12 and err_n <= 1e-12
    outside = gap > 0
    assert np.all(sd.gap[outside] > 0) and np.all(sd.gap[~outside] < 0)
    # outside near the edges and vertices the closest feature is an edge or a vertex
    corner_region = np.sum(np.abs(p - np.clip(p, lo, hi)) > 0, axis=1)
    assert np.all(sd.turning[corner_region >= 2]) and (corner_region == 3).sum() > 300
    vertex_region = corner_region == 3
    assert np.all((sd.feature[vertex_region] >= VERTEX) & (sd.feature[vertex_region] < EDGE))
    # no force anywhere outside, the force of a penetrating corner is -eps_N (x - x_bar)
    state = corner_contact(corners_at(p), p, [body])
    assert np.all(state.force[outside] == 0.0) and state.active.sum() == (~outside).sum()
    assert np.allclose(state.force, np.where(state.active[:, None], -1e6 * (p - sd.closest), 0.0),
                       rtol=1e-12, atol=1e-6)


def test_pile_apex_gap_is_the_distance(search):
    """The issue's example: 1 mm outside the apex of meshes/pile.stl in direction
    (0, 0.89, -0.45) the gap is +1 mm and there is no force (the face normal gave -0.38 mm)."""
    body = RigidBody.from_stl(MESHES / "pile.stl")  # 2014 triangles
    m = body.surface
    i = int(np.argmin(m.vertices[:, 2]))
    apex = m.vertices[i]
    assert np.allclose(apex, [0.5, 0.5, 0.0])
    d = np.array([0.0, 0.89, -0.45]) / np.linalg.norm([0.0, 0.89, -0.45])
    x = apex + 1e-3 * d
    sd = body.signed_distance(x[None])
    assert sd.gap[0] == pytest.approx(1e-3, rel=1e-12)
    assert np.allclose(sd.normal[0], d, atol=1e-12) and sd.feature[0] in (VERTEX, VERTEX + 1, VERTEX + 2)
    state = corner_contact(corners_at(x[None]), x[None], [body])
    assert not state.active[0] and np.all(state.force == 0.0)
    # the 4 faces at the apex: a convex pyramid within 1 mm of it
    fan = np.flatnonzero((m.faces == i).any(axis=1))
    assert len(fan) == 4
    fn = m.face_normals[fan]
    rng = np.random.default_rng(2)
    # outside: any direction of the apex's normal cone (positive sums of the 4 face normals)
    dirs = rng.exponential(size=(500, 4)) @ fn
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    dist = 1e-3 * rng.uniform(1e-3, 1.0, size=500)
    x = apex + dist[:, None] * dirs
    dist = np.linalg.norm(x - apex, axis=1)  # of the points as rounded
    sd = body.signed_distance(x)
    assert np.abs(sd.gap - dist).max() <= 1e-17
    assert np.abs(sd.normal - (x - apex) / dist[:, None]).max() <= 1e-15
    assert np.abs(sd.normal - dirs).max() <= 1e-16 / dist.min()
    # inside: the signed distance is the largest of the 4 plane distances, n that face normal
    x = apex + 1e-3 * rng.uniform(-1, 1, size=(4000, 3)) + [0, 0, 1e-3]
    planes = (x - apex) @ fn.T
    x, planes = x[planes.max(axis=1) < 0], planes[planes.max(axis=1) < 0]
    top2 = np.sort(planes, axis=1)[:, -2:]
    x, planes = x[top2[:, 1] - top2[:, 0] > 1e-9], planes[top2[:, 1] - top2[:, 0] > 1e-9]
    assert len(x) > 500
    sd = body.signed_distance(x)
    err = np.abs(sd.gap - planes.max(axis=1)).max()
    print(f"pile apex ({search}): inside gap error {err:.1e} m")
    assert err <= 1e-15 and np.abs(sd.normal - fn[planes.argmax(axis=1)]).max() <= 1e-12


def test_reflex_edge_and_vertex_inside(search):
    """Inside [0, 1]^3 minus [0.5, 1]^3 the signed distance is -min(distance to the cube's faces,
    distance to the removed octant): near the reflex vertex and edges x_bar is the vertex or a
    point of an edge, n points from x to it."""
    mesh = notched_cube(4 if search.startswith("bvh") else 2)
    body = RigidBody(mesh)
    rng = np.random.default_rng(3)
    x = 0.5 + 0.1 * rng.uniform(-1, 1, size=(6000, 3))
    lo, hi = np.full(3, 0.5), np.ones(3)
    inside = ~np.all(x > 0.5, axis=1)
    x = x[inside]
    q = np.clip(x, lo, hi)
    d_octant = np.linalg.norm(q - x, axis=1)
    d_faces = np.minimum(x, 1 - x).min(axis=1)
    assert np.all(d_octant < d_faces)  # here the octant is nearer
    sd = body.signed_distance(x)
    n = (q - x) / d_octant[:, None]
    corner = np.sum(x < 0.5, axis=1)  # 3: the vertex is closest, 2: an edge, 1: a face
    err_gap = np.abs(sd.gap + d_octant).max()
    ok = (corner > 1) | (d_octant > 1e-9)
    err_n = np.abs(sd.normal - n)[ok].max()
    print(f"notched cube ({search}): gap error {err_gap:.1e} m, normal error {err_n:.1e}")
    assert err_gap <= 1e-15 and err_n <= 1e-12
    assert np.all(sd.turning[corner > 1]) and not np.any(sd.turning[corner == 1])
    assert np.all(sd.feature[corner == 3] < EDGE) and np.all(sd.feature[corner == 2] >= EDGE)
    assert np.all(np.abs(np.einsum("ni,ni->n", sd.edge[corner == 2], n[corner == 2])) < 1e-12)


@pytest.mark.parametrize("name", ["cube", "sphere", "pile"])
def test_no_force_outside(name):
    """Random points around the surface and points within 1 mm of its faces, edges and vertices:
    the sign of the gap is the winding number's (outside: no force), its size the distance."""
    mesh = trimesh.load(MESHES / f"{name}.stl", force="mesh")
    body = RigidBody.from_stl(MESHES / f"{name}.stl")
    rng = np.random.default_rng(4)
    lo, hi = mesh.bounds
    size = np.linalg.norm(hi - lo)
    p = np.concatenate([rng.uniform(lo - 0.1 * size, hi + 0.1 * size, size=(1000, 3)),
                        near_surface_points(mesh, rng, 3000, 1e-3)])
    w = winding_number(mesh, p)
    assert np.all(np.minimum(np.abs(w), np.abs(w - 1)) < 1e-6)
    outside = w < 0.5
    sd = body.signed_distance(p)
    assert np.array_equal(sd.gap > 0, outside)
    # trimesh's unsigned distance: its candidates and point-triangle routine (not its
    # closest_point, which swaps near-ties for the triangle facing the point)
    cand = trimesh.proximity.nearby_faces(mesh, p)
    owner = np.repeat(np.arange(len(p)), [len(c) for c in cand])
    q = trimesh.triangles.closest_point(mesh.triangles[np.concatenate(cand)], p[owner])
    dist = np.full(len(p), np.inf)
    np.minimum.at(dist, owner, np.linalg.norm(q - p[owner], axis=1))
    assert np.abs(np.abs(sd.gap) - dist).max() <= 1e-15
    state = corner_contact(corners_at(p), p, [body])
    assert np.all(state.force[outside] == 0.0) and np.all(state.active == ~outside)
    print(f"{name}: {outside.sum()} outside, {(~outside).sum()} inside, "
          f"{sd.turning.sum()} at edges or vertices")
    assert sd.turning[outside].sum() > 300  # near edges and vertices, outside
    # no jumps where the closest triangle changes: the signed distance is 1-Lipschitz
    step = 1e-4 * rng.normal(size=p.shape)
    jump = np.abs(body.signed_distance(p + step).gap - sd.gap) / np.linalg.norm(step, axis=1)
    assert jump.max() <= 1.0 + 1e-9


@pytest.mark.parametrize("name", ["sphere", "pile"])
def test_search_paths_agree(name, monkeypatch):
    """The BVH path (> BRUTE_FORCE_FACES triangles, compiled and numpy) and the exhaustive search
    over every triangle (compiled and numpy) give the same closest points, gaps, normals and
    features."""
    body = RigidBody.from_stl(MESHES / f"{name}.stl")
    available = compiled.AVAILABLE
    rng = np.random.default_rng(5)
    p = near_surface_points(body.surface, rng, 1000, 3e-3)
    assert len(body.faces) > rigid.BRUTE_FORCE_FACES
    results = {"bvh": body.signed_distance(p)}
    monkeypatch.setattr(compiled, "AVAILABLE", False)
    results["bvh numpy"] = body.signed_distance(p)
    monkeypatch.setattr(rigid, "BRUTE_FORCE_FACES", 10**6)
    results["numpy"] = body.signed_distance(p[:300])
    monkeypatch.setattr(compiled, "AVAILABLE", available)
    results["compiled"] = body.signed_distance(p)
    ref = results["bvh"]
    for key, res in results.items():
        k = len(res.gap)
        assert np.abs(res.gap - ref.gap[:k]).max() <= 1e-15, key
        assert np.abs(res.closest - ref.closest[:k]).max() <= 1e-15, key
        assert np.abs(res.normal - ref.normal[:k]).max() <= 1e-11, key
        assert np.array_equal(res.turning, ref.turning[:k]), key
    # the surface moved after a query (as place_on_top does): the BVH follows it
    monkeypatch.undo()
    body.surface.apply_translation((0.3, 0.0, -0.2))
    moved = body.signed_distance(p + (0.3, 0.0, -0.2))
    assert np.abs(moved.gap - ref.gap).max() <= 1e-14


# ------------------------------------------------------------------------------ stiffness
def fd_stiffness(corners, x, bodies, h=1e-7):
    """-d force / dx by central differences, (nc, 3, 3)."""
    K = np.empty((len(x), 3, 3))
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        K[:, :, k] = -(corner_contact(corners, x + e, bodies).force
                       - corner_contact(corners, x - e, bodies).force) / (2 * h)
    return K


def reflex_points(rng, n=200):
    """Points inside the notched cube whose closest feature is its reflex vertex, a reflex edge
    or a face of the removed octant (n each), 1-20 mm from it."""
    r = 1e-3 * rng.uniform(1, 20, size=(3 * n, 1))
    d = np.abs(rng.normal(size=(3 * n, 3)))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    x = 0.5 - r * d  # the opposite octant: the vertex
    x[n:2 * n, 2] = rng.uniform(0.55, 0.95, size=n)  # beside the z edge: the edge
    x[2 * n:, :2] = rng.uniform(0.55, 0.95, size=(n, 2))  # below the octant: a face
    return x


@pytest.mark.parametrize("mu", [0.0, 0.3])
def test_corner_stiffness_matches_finite_difference(mu, monkeypatch):
    """Inside the notched cube at its reflex vertex (K_N = eps_N I), a reflex edge
    (eps_N (I - t t^T)) and a face (eps_N n n^T), with friction (old tangential forces, the
    normal turning at the edge and the vertex): K_c is -d force / dx."""
    body = RigidBody(notched_cube())
    rng = np.random.default_rng(6)
    x = reflex_points(rng)
    n = len(x) // 3
    kind = np.repeat(["vertex", "edge", "face"], n)
    f_old = 3e3 * rng.normal(size=(len(x), 3))
    X = x - 2e-3 * rng.normal(size=(len(x), 3))
    corners = corners_at(X, mu=mu, f_T_old=f_old, X=X, db=1e-3 * rng.normal(size=(len(x), 3)))
    state = corner_contact(corners, x, [body])
    assert state.active.all()
    sd = body.signed_distance(x)
    assert np.all(sd.feature[kind == "face"] == FACE) and np.all(sd.feature[kind == "edge"] >= EDGE)
    assert np.all((sd.feature[kind == "vertex"] >= VERTEX) & (sd.feature[kind == "vertex"] < EDGE))
    K = state.stiffness
    if mu == 0.0:  # the three closed forms
        t = sd.edge[kind == "edge"]
        assert np.allclose(K[kind == "vertex"], 1e6 * np.eye(3), rtol=0, atol=1e-9)
        assert np.allclose(K[kind == "edge"], 1e6 * (np.eye(3) - t[:, :, None] * t[:, None, :]), rtol=0, atol=1e-9)
        assert np.allclose(K[kind == "face"], 1e6 * np.diag([0.0, 0.0, 1.0]), rtol=0, atol=1e-9)
    else:
        for k in ("vertex", "edge"):
            s = kind == k
            assert 20 < state.slip[s].sum() < s.sum() - 20  # stick and slip at both features
        # off the cone's edge, where the slip state is the same at x +/- h
        norm = np.linalg.norm(state.f_T, axis=1)
        f_N = -1e6 * state.gap
        keep = np.abs(norm - mu * f_N) > 1e-3 * mu * f_N
        x, K, kind = x[keep], K[keep], kind[keep]
        corners = corners_at(X[keep], mu=mu, f_T_old=f_old[keep], X=X[keep], db=corners.db[keep])
    fd = fd_stiffness(corners, x, [body])
    for k in ("vertex", "edge", "face"):
        s = kind == k
        err = np.abs(fd[s] - K[s]).max() / np.abs(K[s]).max()
        print(f"mu = {mu}, {k}: corner stiffness vs finite difference {err:.1e}")
        assert err < 1e-7, (k, err)
    if mu > 0:  # the turning-normal term G matters: without it the tangent is off
        from mpmx.contact import penalty

        plain = penalty.coulomb
        monkeypatch.setattr(penalty, "coulomb", lambda *a: plain(*a[:7]))
        K_flat = corner_contact(corners, x, [body]).stiffness
        for k in ("vertex", "edge"):
            s = kind == k
            assert np.abs(fd[s] - K_flat[s]).max() > 1e-2 * np.abs(K[s]).max(), k


def test_near_zero_distance_uses_the_pseudo_normal():
    """On a reflex edge or vertex itself (|x - x_bar| = 0) the normal is the unit pseudo-normal
    of the feature and the gap is zero: no force, no NaN."""
    body = RigidBody(notched_cube())
    x = np.array([[0.5, 0.5, 0.5], [0.5, 0.5, 0.75], [1.0, 1.0, 0.25], [0.0, 0.0, 0.0]])
    sd = body.signed_distance(x)
    expect = np.array([[1, 1, 1], [1, 1, 0], [1, 1, 0], [-1, -1, -1]]) / np.sqrt([3, 2, 2, 3])[:, None]
    assert np.allclose(sd.normal, expect, atol=1e-15) and np.all(sd.gap == 0.0)
    state = corner_contact(corners_at(x), x, [body])
    assert not state.active.any() and np.all(np.isfinite(state.stiffness))


def test_newton_matrix_with_corners_at_a_reflex_edge(tmp_path, monkeypatch):
    """The straddling model pressed by a plate with a 2 cm step under it: corners beside the step
    meet its reflex edge; the assembled matrix is still the derivative of the residual."""
    from conftest import free_increment, residual_fd_error
    from mpmx.log import RunLog
    from mpmx.simulation import setup_step
    from test_tangent import straddling_model

    model = straddling_model(tmp_path)
    st = model.state
    corners_x = np.unique(np.round((st.x[:, None, 0] + st.l[:, None, 0] * [-1, 1]).ravel(), 12))
    step_x = corners_x[len(corners_x) // 2] + 0.01  # 1 cm beside a column of corners
    top = model.bodies[0].lowest_point
    plate = trimesh.creation.box(extents=(2.0, 2.0, 0.5))
    plate.apply_translation((0.5, 0.5, top + 0.02 + 0.25))
    # the step: x below step_x, from the plate down 2 cm; the body is pushed 3 cm (1 cm past it)
    filled = np.ones((2, 1, 2), dtype=bool)
    filled[1, 0, 0] = False
    grid_x = np.array([-0.5, step_x, 1.5])
    grid_z = np.array([top, top + 0.02, top + 0.52])
    mesh = voxel_surface(filled, 1.0)
    v = mesh.vertices.copy()
    v[:, 0] = grid_x[np.round(v[:, 0]).astype(int)]
    v[:, 1] = np.where(v[:, 1] > 0.5, 1.5, -0.5)
    v[:, 2] = grid_z[np.round(v[:, 2]).astype(int)]
    mesh = trimesh.Trimesh(v, mesh.faces)
    assert mesh.is_watertight and mesh.volume > 0
    body = model.bodies[0]
    body.surface = mesh
    setup = setup_step(model, 1.0, 1.0, RunLog(quiet=True))
    system = setup.system
    rng = np.random.default_rng(9)
    free, du, direction = free_increment(system, setup.fixed, rng, 1e-4)
    r, _, _, K, _, contact = system.evaluate(du)
    edge = contact.active & (contact.feature >= EDGE)
    print(f"{contact.active.sum()} corners in contact, {edge.sum()} at the reflex edge")
    assert edge.sum() >= 8
    assert np.min(np.abs(contact.gap[contact.active])) > 1e-4
    rel, fd = residual_fd_error(system, free, du, direction, 1e-8, K)[:2]
    print(f"tangent vs finite difference with a reflex edge: {rel:.2e}")
    assert rel < 1e-5, rel
    # the check has teeth: the face formula eps_N n n^T at the edge breaks it
    from mpmx.contact.features import SignedDistance
    from mpmx.fem import to_scipy

    monkeypatch.setattr(SignedDistance, "curvature", lambda self: np.zeros((len(self.gap), 3, 3)))
    Kd = to_scipy(system.evaluate(du)[3]) @ direction
    assert np.linalg.norm((fd - Kd)[free]) / np.linalg.norm(Kd[free]) > 1e-3


@pytest.mark.parametrize("name", ["cube", "sphere", "pile"])
def test_compiled_signed_distance_matches_numpy_twin(name):
    """features.signed_distance_kernel against the numpy code of features.signed_distance, at
    points around faces, edges and vertices (inside and outside), on the surface itself (no
    direction: the pseudo-normal) and away from it."""
    from mpmx.contact.features import signed_distance

    body = RigidBody.from_stl(MESHES / f"{name}.stl")
    rng = np.random.default_rng(9)
    lo, hi = body.bounds
    p = np.concatenate([near_surface_points(body.surface, rng, 3000, 1e-2),
                        rng.uniform(lo - 0.2 * (hi - lo), hi + 0.2 * (hi - lo), size=(500, 3))])
    closest, tri, feature = body.closest_features(p)
    p[:50] = closest[:50]  # on the surface
    out = [signed_distance(p, closest, tri, feature, body.features, compiled=c) for c in (False, True)]
    a, b = out
    assert a.turning.sum() > 100 and (~a.turning).sum() > 100 and not a.turning[:50].any()
    assert np.array_equal(a.turning, b.turning) and np.array_equal(a.edge, b.edge)
    assert np.abs(a.gap - b.gap).max() <= 1e-15 * np.abs(p).max()
    assert np.abs(a.normal - b.normal).max() <= 1e-15
    assert np.array_equal(a.curvature(), np.where(a.turning[:, None, None], np.eye(3) - a.normal[:, :, None]
                                                  * a.normal[:, None, :] - a.edge[:, :, None] * a.edge[:, None, :], 0.0))
