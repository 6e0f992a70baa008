"""The input side of the FEM twin (:mod:`mpmx.fem.reference`), without dolfinx: which inputs it
takes (:func:`check_twin_input`), its material, mesh size, gravity and the rigid body's flat
footprint, all from the config dict of :func:`mpmx.config.load_config`."""
from __future__ import annotations

import numpy as np

from mpmx.errors import InputError
from mpmx.materials.hencky import Hencky, hencky_update
from mpmx.materials.neohookean import NeoHookean, neohookean_update

#: material "type" -> (model class, kernel, default path)
MATERIALS = {
    "Elastic": (Hencky, hencky_update, "quadrature"),
    "Hencky": (Hencky, hencky_update, "quadrature"),
    "NeoHookean": (NeoHookean, neohookean_update, "ufl"),
}

#: ``"neg x-plane"`` etc. -> (axis, side): side 0 the minimum face, 1 the maximum face
PLANES = {f"{s} {a}-plane": (i, j) for i, a in enumerate("xyz") for j, s in enumerate(("neg", "pos"))}

#: a body face closer than this many cells (``Mesh."dx refined"``) to a constrained mesh plane
#: is taken to lie on it
PLANE_GAP = 1e-2


def material_from_layer(layer: dict):
    """(model, kernel, default path, type name) of a ``Material.layers[i]`` entry."""
    kind = layer.get("type", "Elastic")
    if kind not in MATERIALS:
        raise InputError(f"Material.layers[0].type: the FEM twin has no model {kind!r}; "
                         f"known: {', '.join(sorted(MATERIALS))}")
    cls, kernel, path = MATERIALS[kind]
    props = layer["assigned material properties"]
    return cls(E=float(props["E"]), nu=float(props["nu"])), kernel, path, kind


def cells_per_axis(extent: np.ndarray, dx: float, n_cells) -> list[int]:
    """Cells per axis of the twin's box of edges ``extent`` (3,) [m]: ``n_cells`` (three ints, or
    one along the longest edge, the others in proportion), else edges of about ``dx`` [m]."""
    if n_cells is None:
        return [max(1, int(round(e / dx))) for e in extent]
    if np.isscalar(n_cells):
        longest = float(np.max(extent))
        return [max(1, int(round(int(n_cells) * e / longest))) for e in extent]
    n = [int(k) for k in n_cells]
    if len(n) != 3 or min(n) < 1:
        raise ValueError(f"n_cells must be an int or three positive ints, got {n_cells!r}")
    return n


def gravity_vector(config: dict, gravity):
    """Gravity vector [m/s^2]: the ``gravity`` argument, else a top-level ``"gravity"`` entry of
    the config (a 3-list or a dict with x/y/z or "gravity x/y/z" keys), else none."""
    if gravity is None and any(config.get("Solver", {}).get(f"gravity {a}", 0.0) for a in "xyz"):
        gravity = [config["Solver"][f"gravity {a}"] for a in "xyz"]
    g = gravity if gravity is not None else config.get("gravity", config.get("Gravity"))
    if g is None:
        return None
    if isinstance(g, dict):
        g = [g.get(a, g.get(f"gravity {a}", 0.0)) for a in "xyz"]
    g = np.asarray(g, dtype=float).reshape(3)
    return g if np.any(g != 0.0) else None


def flat_bottom_footprint(config: dict, top_z: float):
    """Triangles (k, 3, 2) in x-y of the rigid body's flat lowest face, placed as mpmx places it
    (lowest point on the body's top, x and y as in the file)."""
    from mpmx.contact.rigid import RigidBody

    rb = config["Rigid body"]
    disp = [rb.get(f"prescribed displacement {a}", 0.0) for a in "xyz"]
    body = RigidBody.from_block(rb, top_z)
    V, T = body.vertices, body.faces
    tri = V[T]  # (nf, 3, 3)
    span = float(np.ptp(V, axis=0).max())
    zmin = float(V[:, 2].min())
    tol = 1e-6 * span
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    nn = np.linalg.norm(normals, axis=1)
    keep = (np.all(np.abs(tri[:, :, 2] - zmin) < tol, axis=1) & (nn > 0)
            & (normals[:, 2] < -0.999999 * nn))
    if not keep.any():
        raise InputError("Rigid body.geometry: the FEM twin needs a rigid body whose lowest part is "
                         "a flat face (normal -z); this one has none")
    return tri[keep][:, :, :2], np.asarray(disp, dtype=float), tol


def in_triangles(xy: np.ndarray, tris: np.ndarray, tol: float) -> np.ndarray:
    """(m,) bool: points ``xy`` (m, 2) inside (or within ``tol`` of) any triangle (k, 3, 2)."""
    inside = np.zeros(len(xy), dtype=bool)
    for a, b, c in tris:
        m = np.array([[b[0] - a[0], c[0] - a[0]], [b[1] - a[1], c[1] - a[1]]])
        lam = np.linalg.solve(m, (xy - a).T).T  # barycentric (l1, l2)
        scale = tol / max(np.linalg.norm(b - a), np.linalg.norm(c - a), 1e-300)
        inside |= (lam[:, 0] >= -scale) & (lam[:, 1] >= -scale) & (lam.sum(axis=1) <= 1 + 2 * scale)
    return inside


def check_twin_input(config: dict) -> None:
    """InputError unless the twin can solve ``config``: one material layer, one rigid body that
    is frictionless, placed 'on top' and only translated on its prescribed path, one static
    stage, stress free at the start."""
    if len(config["Material"]["layers"]) > 1:
        raise InputError("Material.layers: the FEM twin takes one layer; this input has "
                         f"{len(config['Material']['layers'])}")
    for key, why in (("Rigid bodies", "one 'Rigid body'"), ("Stages", "one stage")):
        if config.get(key) is not None:
            raise InputError(f"{key}: the FEM twin takes {why}; compare a simpler input")
    rb = config.get("Rigid body")
    if rb is not None and (rb.get("friction coefficient", 0.0) > 0 or rb.get("placement", "on top") != "on top"):
        raise InputError("Rigid body: the FEM twin takes a frictionless body placed 'on top'")
    if rb is not None and (any(rb.get(f"prescribed rotation {a}", 0.0) != 0.0 for a in "xyz") or any(
            rb.get(k, "prescribed") != "prescribed" for k in [f"{a} dof" for a in "xyz"]
            + [f"{a} rotation dof" for a in "xyz"])):
        raise InputError("Rigid body: the FEM twin takes a body that translates on its prescribed "
                         "path (no rotation, no free or fixed dof)")
    if config.get("Solver", {}).get("solve type", "static") != "static":
        raise InputError("Solver.solve type: the FEM twin is quasi-static; compare a static input")
    if config.get("Solver", {}).get("initial stress", "none") != "none":
        raise InputError("Solver.initial stress: the FEM twin starts stress free")
