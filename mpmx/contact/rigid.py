"""Rigid bodies from STL surfaces (trimesh): placement, prescribed motion, closest-point queries."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from mpmx.errors import InputError

#: surfaces with at most this many triangles are searched exhaustively (vectorised)
BRUTE_FORCE_FACES = 64


class RigidBody:
    """A closed triangulated surface moved rigidly by a prescribed translation.

    The surface is kept at its placed (initial) position; a query at time ``t`` shifts the points
    by minus the body's translation instead of moving the surface, so trimesh's BVH is built once.
    """

    def __init__(self, surface: trimesh.Trimesh, total_displacement, name: str = "rigid body"):
        self.surface = surface
        self.total_displacement = np.asarray(total_displacement, dtype=float)
        self.name = name
        self.translation = np.zeros(3)  # current rigid translation from the placed position

    @classmethod
    def from_stl(cls, path: str | Path, total_displacement, key: str = "Rigid body.geometry"):
        path = Path(path)
        try:
            surface = trimesh.load(path, force="mesh")
        except Exception as exc:  # trimesh raises many kinds
            raise InputError(f"{key}: cannot read STL file {path}: {exc}") from None
        if not isinstance(surface, trimesh.Trimesh) or len(surface.faces) == 0:
            raise InputError(f"{key}: {path} holds no triangles")
        surface.merge_vertices()
        if not surface.is_watertight:
            raise InputError(f"{key}: {path} is not a closed surface (not watertight)")
        if surface.volume < 0:
            surface.invert()
        return cls(surface, total_displacement, name=path.stem)

    def place_on_top(self, top_z: float) -> None:
        """Translate the surface vertically so its lowest point sits at ``top_z`` (x, y as given)."""
        shift = np.array([0.0, 0.0, top_z - self.surface.bounds[0, 2]])
        self.surface.apply_translation(shift)

    def move_to(self, t: float) -> None:
        """Place the body at pseudo-time ``t`` in [0, 1] of its ramped prescribed displacement."""
        self.translation = t * self.total_displacement

    @property
    def vertices(self) -> np.ndarray:
        """(nv, 3) current vertex positions."""
        return self.surface.vertices + self.translation

    @property
    def faces(self) -> np.ndarray:
        return self.surface.faces

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) current axis-aligned bounding box."""
        return self.surface.bounds + self.translation

    @property
    def lowest_point(self) -> float:
        return float(self.bounds[0, 2])

    def near(self, points: np.ndarray, margin: float) -> np.ndarray:
        """Broad phase: boolean (n,) for points within ``margin`` of the bounding box."""
        lo, hi = self.bounds
        return np.all((points >= lo - margin) & (points <= hi + margin), axis=1)

    def closest(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Closest surface points (n, 3), outward unit normals there (n, 3), triangles (n,)."""
        if len(points) == 0:
            return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, dtype=np.int64)
        local = points - self.translation
        if len(self.faces) <= BRUTE_FORCE_FACES:
            closest, tri = self._closest_all_faces(local)
        else:  # trimesh's r-tree candidates, then the exact point-triangle distance
            closest, _, tri = trimesh.proximity.closest_point(self.surface, local)
        return closest + self.translation, self.surface.face_normals[tri], tri

    def _closest_all_faces(self, points: np.ndarray, chunk: int = 1 << 18):
        """Exact closest point against every triangle (trimesh's vectorised point-triangle
        kernel), for small surfaces where the r-tree query costs more than it saves."""
        triangles = self.surface.triangles.view(np.ndarray)
        nf = len(triangles)
        step = max(1, chunk // nf)
        closest = np.empty_like(points)
        tri = np.empty(len(points), dtype=np.int64)
        for lo in range(0, len(points), step):
            p = points[lo:lo + step]
            cand = trimesh.triangles.closest_point(np.tile(triangles, (len(p), 1, 1)),
                                                   np.repeat(p, nf, axis=0)).reshape(len(p), nf, 3)
            d2 = np.einsum("pfi,pfi->pf", cand - p[:, None], cand - p[:, None])
            best = np.argmin(d2, axis=1)
            closest[lo:lo + step] = cand[np.arange(len(p)), best]
            tri[lo:lo + step] = best
        return closest, tri
