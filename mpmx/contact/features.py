"""Closest features of a closed triangulated surface and the exact signed distance to it.

The closest point x_bar of a point x on a triangle lies in one of the triangle's 7 Voronoi
regions (Ericson, Real-Time Collision Detection, 5.1.5): its interior, one of its 3 edges or one
of its 3 vertices. The *feature code* of a closest point names that region:

    FACE = 0,   VERTEX + k (k = 0, 1, 2: vertex k),   EDGE + k (the edge from vertex k to k+1 mod 3)

The sign of the distance (inside or outside) comes from the angle-weighted pseudo-normal of the
feature holding x_bar (Baerentzen & Aanaes 2005): the face normal for a face, the sum of the two
adjacent face normals for an edge, the sum of the incident face normals weighted by their
incident angles for a vertex; x is outside where (x - x_bar) . psi > 0.

* :func:`surface_features` precomputes, once per surface, the unit pseudo-normals of every
  feature of every triangle and which features are flat (the surface is a plane around them).
* :func:`closest_on_triangle` gives, for points and one triangle each, the closest point and
  its feature code (compiled, with :func:`closest_on_triangle_numpy` as its numpy twin): the
  classification step of any search (the searches themselves: :mod:`mpmx.contact.bvh`).
* :func:`signed_distance` turns closest points and features into the signed gap, the outward
  normal and what the contact tangent needs (the edge direction, where the normal turns).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mpmx.compiled import _njit

FACE, VERTEX, EDGE = 0, 1, 4
NUM_FEATURES = 7

#: a feature is flat when every face around it has a normal within this of its pseudo-normal
#: (1 - cos: 1e-12 is an angle of 1.4e-6 rad)
FLAT = 1e-12
#: below this distance (relative to the bounding-box diagonal) x - x_bar gives no direction
NEAR_ZERO = 1e-12


@dataclass(frozen=True)
class SurfaceFeatures:
    """Pseudo-normals of a triangulated surface, per triangle and feature (see module doc)."""

    normals: np.ndarray  # (nf, 7, 3) unit pseudo-normal of each feature (face: the face normal)
    flat: np.ndarray  # (nf, 7) bool, the surface is flat around the feature (faces: True)
    edges: np.ndarray  # (nf, 3, 3) unit direction of edge k, vertex k to vertex k+1
    size: float  # bounding-box diagonal [m]


def _unit(v: np.ndarray) -> np.ndarray:
    """Rows of ``v`` (..., 3) normalised (zero rows stay zero)."""
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(norm > 0.0, norm, 1.0)


def surface_features(vertices: np.ndarray, faces: np.ndarray,
                     face_normals: np.ndarray) -> SurfaceFeatures:
    """The pseudo-normals of the closed surface ``vertices`` (nv, 3) [m], ``faces`` (nf, 3),
    with unit outward ``face_normals`` (nf, 3) (taken as they are for the face features)."""
    vertices, faces = np.asarray(vertices, dtype=float), np.asarray(faces, dtype=np.int64)
    fn = np.asarray(face_normals, dtype=float)
    nf, nv = faces.shape[0], vertices.shape[0]
    tri = vertices[faces]  # (nf, 3, 3)
    edge_vec = np.roll(tri, -1, axis=1) - tri  # edge k: vertex k -> k + 1
    # edges: the sum of the normals of the faces sharing the edge (two on a closed surface)
    a, b = faces, np.roll(faces, -1, axis=1)
    key = (np.minimum(a, b) * nv + np.maximum(a, b)).ravel()
    _, edge_id = np.unique(key, return_inverse=True)
    face_of = np.repeat(np.arange(nf), 3)
    edge_sum = np.zeros((edge_id.max() + 1, 3))
    np.add.at(edge_sum, edge_id, fn[face_of])
    edge_psi = _unit(edge_sum)
    edge_flat = np.ones(edge_sum.shape[0])
    np.minimum.at(edge_flat, edge_id, np.einsum("ei,ei->e", fn[face_of], edge_psi[edge_id]))
    # vertices: the incident face normals weighted by the angle of the face at the vertex
    u, w = edge_vec, -np.roll(edge_vec, 1, axis=1)  # at vertex k: towards k + 1 and k - 1
    angle = np.arctan2(np.linalg.norm(np.cross(u, w), axis=2), np.einsum("fki,fki->fk", u, w))
    vertex_sum = np.zeros((nv, 3))
    np.add.at(vertex_sum, faces.ravel(), (angle[:, :, None] * fn[:, None, :]).reshape(-1, 3))
    vertex_psi = _unit(vertex_sum)
    vertex_flat = np.ones(nv)
    np.minimum.at(vertex_flat, faces.ravel(), np.einsum("fi,fki->fk", fn, vertex_psi[faces]).ravel())
    normals = np.concatenate([fn[:, None], vertex_psi[faces], edge_psi[edge_id].reshape(nf, 3, 3)], axis=1)
    flat = np.concatenate([np.ones((nf, 1)), vertex_flat[faces], edge_flat[edge_id].reshape(nf, 3)], axis=1)
    size = float(np.linalg.norm(np.ptp(vertices, axis=0))) if nv else 0.0
    return SurfaceFeatures(normals=normals, flat=flat >= 1.0 - FLAT, edges=_unit(edge_vec), size=size)


def closest_on_triangle_numpy(points: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest point (n, 3) on ``triangles[i]`` (n, 3, 3) of each of ``points`` (n, 3), and its
    feature code (n,) int64 (module doc), by Voronoi regions tested in Ericson's order (the
    numpy twin of :func:`mpmx.contact.bvh.closest_feature`; degenerate triangles as there)."""
    A, B, C = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    ab, ac = B - A, C - A
    dot = lambda u, v: u[:, 0] * v[:, 0] + u[:, 1] * v[:, 1] + u[:, 2] * v[:, 2]  # noqa: E731 (the kernel's order)
    ap, bp, cp = points - A, points - B, points - C
    d1, d2, d3, d4, d5, d6 = dot(ab, ap), dot(ac, ap), dot(ab, bp), dot(ac, bp), dot(ab, cp), dot(ac, cp)
    vc, vb, va = d1 * d4 - d3 * d2, d5 * d2 - d1 * d6, d3 * d6 - d5 * d4
    regions = [  # (feature, test), first test that holds wins
        (VERTEX + 0, (d1 <= 0.0) & (d2 <= 0.0)),
        (VERTEX + 1, (d3 >= 0.0) & (d4 <= d3)),
        (EDGE + 0, (vc <= 0.0) & (d1 >= 0.0) & (d3 <= 0.0) & (d1 - d3 > 0.0)),
        (VERTEX + 2, (d6 >= 0.0) & (d5 <= d6)),
        (EDGE + 2, (vb <= 0.0) & (d2 >= 0.0) & (d6 <= 0.0) & (d2 - d6 > 0.0)),
        (EDGE + 1, (va <= 0.0) & (d4 - d3 >= 0.0) & (d5 - d6 >= 0.0) & ((d4 - d3) + (d5 - d6) > 0.0)),
        (VERTEX + 0, ~(va + vb + vc > 0.0)),  # the interior of a zero-area triangle: vertex 0
    ]
    feature = np.select([t for _, t in regions], [f for f, _ in regions], FACE).astype(np.int64)
    with np.errstate(divide="ignore", invalid="ignore"):
        s_ab = d1 / (d1 - d3)
        s_ac = d2 / (d2 - d6)
        s_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        denom = 1.0 / (va + vb + vc)
        v, w = vb * denom, vc * denom
        closest = A + ab * v[:, None] + ac * w[:, None]  # the face interior (NaN: not taken)
    for f, q in ((VERTEX + 0, A), (VERTEX + 1, B), (VERTEX + 2, C), (EDGE + 0, A + s_ab[:, None] * ab),
                 (EDGE + 2, A + s_ac[:, None] * ac), (EDGE + 1, B + s_bc[:, None] * (C - B))):
        closest = np.where((feature == f)[:, None], q, closest)
    return closest, feature


def closest_on_triangle(points: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest point (n, 3) on ``triangles[i]`` (n, 3, 3) of each of ``points`` (n, 3) [m] and its
    feature code (n,): compiled when numba is present, else :func:`closest_on_triangle_numpy`."""
    from mpmx import compiled
    from mpmx.contact import bvh

    if not compiled.AVAILABLE:
        return closest_on_triangle_numpy(points, triangles)
    n = points.shape[0]
    closest, feature = np.empty((n, 3)), np.empty(n, dtype=np.int64)
    bvh.closest_feature(np.ascontiguousarray(points, dtype=float),
                             np.ascontiguousarray(triangles, dtype=float), closest, feature)
    return closest, feature


@dataclass
class SignedDistance:
    """Signed distance of points to a surface, with what the contact tangent needs."""

    closest: np.ndarray  # (n, 3) closest surface points x_bar [m]
    gap: np.ndarray  # (n,) signed distance g [m], negative inside
    normal: np.ndarray  # (n, 3) outward unit normal n
    triangle: np.ndarray  # (n,) triangle holding x_bar
    feature: np.ndarray  # (n,) feature code of x_bar in that triangle
    edge: np.ndarray  # (n, 3) unit edge direction t where n turns about an edge, else 0
    turning: np.ndarray  # (n,) bool, n = sign (x - x_bar) / |x - x_bar| turns with x (edge, vertex)

    def curvature(self) -> np.ndarray:
        """(n, 3, 3) B = g dn/dx = I - n n^T - t t^T where the normal turns (t = 0 at a vertex),
        0 on faces and flat features (where dn/dx = 0); made on the turning rows only."""
        B = np.zeros((self.normal.shape[0], 3, 3))
        k = np.flatnonzero(self.turning)
        n, t = self.normal[k], self.edge[k]
        B[k] = np.eye(3) - n[:, :, None] * n[:, None, :] - t[:, :, None] * t[:, None, :]
        return B


def signed_distance(points: np.ndarray, closest: np.ndarray, triangle: np.ndarray, feature: np.ndarray,
                    surface: SurfaceFeatures, compiled: bool | None = None) -> SignedDistance:
    """Signed distance of ``points`` (n, 3) [m] with closest surface points ``closest`` (n, 3) in
    ``triangle`` (n,) at ``feature`` (n,).

    On a face or a flat feature the surface is locally the plane of the triangle: n is its face
    normal and g = (x - x_bar) . n. On an edge or a vertex, g = s |x - x_bar| and
    n = s (x - x_bar) / |x - x_bar|, the sign s = +1 outside from the feature's pseudo-normal psi;
    where |x - x_bar| < NEAR_ZERO times the body size, n = psi and g = (x - x_bar) . psi.
    Compiled (:func:`signed_distance_kernel`) when numba is there, unless ``compiled`` is
    False (this function's numpy code is its twin)."""
    from mpmx import compiled as comp

    if comp.AVAILABLE if compiled is None else compiled:
        n = points.shape[0]
        gap, normal, edge, turning = np.empty(n), np.empty((n, 3)), np.empty((n, 3)), np.empty(n, dtype=bool)
        triangle, feature = np.asarray(triangle, dtype=np.int64), np.asarray(feature, dtype=np.int64)
        signed_distance_kernel(np.ascontiguousarray(points, dtype=float), np.ascontiguousarray(closest, dtype=float),
                               triangle, feature, surface.normals, surface.flat, surface.edges,
                               NEAR_ZERO * surface.size, gap, normal, edge, turning)
        return SignedDistance(closest=closest, gap=gap, normal=normal, triangle=triangle, feature=feature,
                              edge=edge, turning=turning)
    r = points - closest
    d = np.linalg.norm(r, axis=1)
    psi = surface.normals[triangle, feature]
    plane = surface.flat[triangle, feature]
    near = ~plane & (d <= NEAR_ZERO * surface.size)
    turning = ~plane & ~near
    s = np.where(np.einsum("ni,ni->n", r, psi) < 0.0, -1.0, 1.0)  # ambiguous (r . psi = 0): outside
    normal = np.where(plane[:, None], surface.normals[triangle, FACE], psi)
    normal = np.where(turning[:, None], (s / np.where(turning, d, 1.0))[:, None] * r, normal)
    gap = np.where(turning, s * d, np.einsum("ni,ni->n", r, normal))
    on_edge = turning & (feature >= EDGE)
    edge = np.where(on_edge[:, None], surface.edges[triangle, np.clip(feature - EDGE, 0, 2)], 0.0)
    return SignedDistance(closest=closest, gap=gap, normal=normal, triangle=triangle, feature=feature,
                          edge=edge, turning=turning)


@_njit
def signed_distance_kernel(points, closest, triangle, feature, normals, flat, edges, near, gap, normal,
                           edge, turning):
    """:func:`signed_distance` point by point (its numpy code is the twin): ``points`` and
    ``closest`` (n, 3) [m], ``triangle`` and ``feature`` (n,), the surface's ``normals``
    (nf, 7, 3), ``flat`` (nf, 7) and ``edges`` (nf, 3, 3), ``near`` = NEAR_ZERO times its size
    [m]; writes ``gap`` (n,), ``normal`` (n, 3), ``edge`` (n, 3) and ``turning`` (n,)."""
    for q in range(points.shape[0]):
        f, k = triangle[q], feature[q]
        r0 = points[q, 0] - closest[q, 0]
        r1 = points[q, 1] - closest[q, 1]
        r2 = points[q, 2] - closest[q, 2]
        d = np.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
        plane = flat[f, k]
        turn = not plane and not d <= near
        turning[q] = turn
        edge[q, 0] = edge[q, 1] = edge[q, 2] = 0.0
        if turn:
            s = -1.0 if r0 * normals[f, k, 0] + r1 * normals[f, k, 1] + r2 * normals[f, k, 2] < 0.0 else 1.0
            normal[q, 0], normal[q, 1], normal[q, 2] = s / d * r0, s / d * r1, s / d * r2
            gap[q] = s * d
            if k >= EDGE:
                for i in range(3):
                    edge[q, i] = edges[f, k - EDGE, i]
            continue
        j = FACE if plane else k
        n0, n1, n2 = normals[f, j, 0], normals[f, j, 1], normals[f, j, 2]
        normal[q, 0], normal[q, 1], normal[q, 2] = n0, n1, n2
        gap[q] = r0 * n0 + r1 * n1 + r2 * n2
