"""Penalty normal contact at the 8 corners of every GIMP's current domain.

Corner c of GIMP p sits at X_c = x_p + l_p * (+/-1, +/-1, +/-1) at the start of the step and moves
with the background field: x_c = X_c + sum_v N_v(X_c) du_v. With x_bar the closest point on the
rigid surface and n its outward normal there, the gap is g = (x_c - x_bar) . n; a corner with
g < 0 has penetrated and receives the force

    f_c = -eps_N g n,      eps_N = p_f E_p (V_p0)^(2/3)  [N/m],

spread to the nodes with N_v(X_c). For a flat facet dg/dx_c = n, so its consistent stiffness is
eps_N n n^T (the curvature term of curved surfaces is zero on a triangulated surface).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mpmx.contact.rigid import RigidBody
from mpmx.grid import VERTEX_OFFSETS, StructuredGrid, q1_basis

#: (8, 3) signs of the corners of a box, tensor-product order.
CORNER_SIGNS = 2.0 * VERTEX_OFFSETS - 1.0


@dataclass
class ContactCorners:
    """GIMP corners kept by the broad phase, with their Q1 basis at the start of the step."""

    owner: np.ndarray  # (nc,) GIMP index
    X: np.ndarray  # (nc, 3) start-of-step corner positions
    cell: np.ndarray  # (nc,) structured id of the cell holding the corner
    nodes: np.ndarray  # (nc, 8) structured node ids of the cell holding the corner
    N: np.ndarray  # (nc, 8) Q1 basis of those nodes at the corner
    eps_N: np.ndarray  # (nc,) penalty stiffness [N/m]

    @property
    def size(self) -> int:
        return self.owner.shape[0]


def broad_phase(grid: StructuredGrid, x: np.ndarray, l: np.ndarray, eps_N_gimp: np.ndarray,
                body: RigidBody, margin: float) -> ContactCorners:
    """Corners of the GIMP boxes ``x +/- l`` (N, 3) within ``margin`` of ``body``'s bounding box."""
    corners = x[:, None, :] + l[:, None, :] * CORNER_SIGNS[None]  # (N, 8, 3)
    flat = corners.reshape(-1, 3)
    keep = np.flatnonzero(body.near(flat, margin))
    X = flat[keep]
    owner = keep // 8
    ijk, xi = grid.locate(X)
    N, _ = q1_basis(xi, grid.h)
    return ContactCorners(owner=owner, X=X, cell=grid.cell_id(ijk), nodes=grid.cell_nodes(ijk), N=N,
                          eps_N=eps_N_gimp[owner])


@dataclass
class ContactState:
    """Narrow-phase result for the current displacement increment."""

    x: np.ndarray  # (nc, 3) current corner positions
    gap: np.ndarray  # (nc,) signed gap [m], negative when penetrating
    normal: np.ndarray  # (nc, 3) outward normal of the rigid surface
    force: np.ndarray  # (nc, 3) force on the deformable body at the corner [N]
    active: np.ndarray  # (nc,) bool, penetrating corners
    triangle: np.ndarray  # (nc,) triangle of the rigid surface holding the closest point

    @property
    def total_force(self) -> np.ndarray:
        """(3,) resultant force of the rigid body on the deformable body [N]."""
        return self.force.sum(axis=0)

    def triangle_forces(self, n_triangles: int) -> np.ndarray:
        """(n_triangles, 3) contact force on each triangle of the rigid surface [N] (the
        reaction of the corner forces: minus their sum per triangle)."""
        return -np.stack([np.bincount(self.triangle, weights=self.force[:, i], minlength=n_triangles)
                          for i in range(3)], axis=1)


def narrow_phase(corners: ContactCorners, du_nodes: np.ndarray, body: RigidBody) -> ContactState:
    """Gaps, normals and penalty forces of the corners for nodal increments ``du_nodes`` (nc, 8, 3)."""
    x = corners.X + np.einsum("ca,cai->ci", corners.N, du_nodes)
    closest, normal, triangle = body.closest(x)
    gap = np.einsum("ci,ci->c", x - closest, normal)
    active = gap < 0.0
    force = np.where(active[:, None], -(corners.eps_N * gap)[:, None] * normal, 0.0)
    return ContactState(x=x, gap=gap, normal=normal, force=force, active=active, triangle=triangle)
