"""Penalty contact with Coulomb friction at the 8 contact corners of every GIMP.

Corner c of GIMP p is a material point (:mod:`mpmx.contact.corners`): made at x_p + l_p *
(+/-1, +/-1, +/-1), it sits at X_c at the start of the step and moves with the background
field: x_c = X_c + sum_v N_v(X_c) du_v (the Q1 basis of the cell of the GIMP's box at that
corner), which is where the next step finds it. With x_bar the closest point of x_c
on the rigid surface, the gap g is the exact signed distance (:mod:`mpmx.contact.features`):
g = s |x_c - x_bar|, s = -1 inside by the angle-weighted pseudo-normal of the closest feature
(face, edge or vertex of the triangle holding x_bar), and the outward normal is
n = s (x_c - x_bar) / |x_c - x_bar| (on a face, or where the surface is flat, the face normal
and g = (x_c - x_bar) . n: the same thing). A corner with g < 0 has penetrated and receives

    f_N n = -eps_N g n = -eps_N (x_c - x_bar),   f_N = -eps_N g >= 0,   eps_N = p_N k_p  [N/m],

k_p the corner stiffness per unit penalty factor (:meth:`RigidBody.corner_stiffness`).

The normal turns with x_c at an edge (unit direction t) or a vertex of the surface:
dn/dx_c = B / g with B = I - n n^T - t t^T (t = 0 at a vertex), and B = 0 on a face or a flat
feature, where n is constant. The normal stiffness -d(f_N n)/dx_c = eps_N (I - dx_bar/dx_c) is

    K_N = eps_N (n n^T + B):   eps_N n n^T on a face,   eps_N (I - t t^T) on an edge,   eps_N I at a vertex.

Where |x_c - x_bar| is below 1e-12 times the body size (no direction), n is the feature's unit
pseudo-normal and the face formulas are used (f_N is zero there to that precision).

Friction (Laursen's penalty regularisation, an elastic stick and a Coulomb slip law). With the
tangential force f_T,n of the corner at the end of the previous step (zero for a new contact),
the motion db over the step of the body point under the corner (the body's translation; for a
body that turns by dR about its centre c: c_end + dR (X_c - c_start) - X_c, and f_T,n is turned
to dR f_T,n) and P = I - n n^T, the trial tangential force is

    f_tr = P u,   u = f_T,n - eps_T (x_c - X_c - db),   eps_T = p_T k_p,

and the return mapping gives f_T = f_tr if |f_tr| < mu f_N (stick), else mu f_N t_s with
t_s = f_tr / |f_tr| (slip). Each force is spread to the nodes with N_v(X_c). With
M = -d f_tr/dx_c = eps_T P + G, where G = ((n . u) B + n (B u)^T) / g comes from the turning
normal (G = 0 on faces and flat features), the consistent corner stiffness
K_c = -d(f_N n + f_T)/dx_c is

    K_c = K_N + M                                                  (stick)
    K_c = K_N + mu eps_N t_s n^T + mu f_N / |f_tr| (I - t_s t_s^T) M   (slip, non-symmetric)
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mpmx.contact import clearance as clearance_module
from mpmx.contact.clearance import Clearance, bounded_distances
from mpmx.contact.corners import corner_basis, corner_cells, corners_in_box
from mpmx.contact.features import FACE, SignedDistance
from mpmx.grid import StructuredGrid
from mpmx.points import CORNER_SIGNS, box_corners


#: a penetrating corner that came back this many times to the face it was on two Newton
#: iterates before is held against its plane for the rest of the step (:meth:`ContactCorners.note_iterate`)
RETURNS_BEFORE_HOLD = 2


@dataclass
class ContactCorners:
    """GIMP corners kept by the broad phase, with their Q1 basis at the start of the step."""

    owner: np.ndarray  # (nc,) GIMP index
    key: np.ndarray  # (nc,) int64 8 * GIMP id + corner: the corner's name across steps
    body: np.ndarray  # (nc,) index of the rigid body the corner may touch
    X: np.ndarray  # (nc, 3) start-of-step corner positions
    cell: np.ndarray  # (nc,) structured id of the cell holding the corner
    nodes: np.ndarray  # (nc, 8) structured node ids of the cell holding the corner
    N: np.ndarray  # (nc, 8) Q1 basis of those nodes at the corner
    eps_N: np.ndarray  # (nc,) normal penalty stiffness [N/m]
    eps_T: np.ndarray  # (nc,) tangential penalty stiffness [N/m]
    mu: np.ndarray  # (nc,) friction coefficient
    f_T_old: np.ndarray  # (nc, 3) tangential force at the end of the previous step [N]
    slipped: np.ndarray  # (nc,) bool, the corner slipped at the end of the previous step
    db: np.ndarray  # (nc, 3) motion over this step of the body point under the corner [m]
    #: a dynamic step's contact: the residual weight 1 / gamma of the step-average corner
    #: forces (:func:`dynamic_normal_force`, :mod:`mpmx.dynamics.newmark`); 0 in static steps
    dynamic: float = 0.0
    gap_start: np.ndarray | None = None  # (nc,) signed gap at the step's start (dynamic) [m]
    conserving: bool = False  # dynamic: the discrete-gradient normal force, else the end-of-step one
    #: (nc,) bool: the corners in contact at the end of the last step ("first contact set":
    #: "last converged"); while ``holding`` (the first Newton iterate of the step, at zero or
    #: at the prediction: :func:`mpmx.newton.newton`), every other corner is out of contact
    start_set: np.ndarray | None = None
    holding: bool = False
    #: the corners' last closest-point queries, which prove most of them outside the body in
    #: later evaluations of the step without a query (:mod:`mpmx.contact.clearance`)
    clearance: Clearance | None = None
    #: (nc, 2) the faces of the penetrating corners' closest points at the step's last two
    #: Newton iterates (-1: none), (nc,) how often a corner came back to the face of two iterates
    #: before, (nc,) the face whose plane a corner is held against (-1: none; :meth:`note_iterate`)
    last_triangles: np.ndarray | None = None
    returns: np.ndarray | None = None
    held_triangle: np.ndarray | None = None

    @property
    def size(self) -> int:
        return self.owner.shape[0]

    def note_iterate(self, contact: "ContactState") -> int:
        """Watch the closest faces of the penetrating corners at a Newton iterate: a corner
        that comes back to the face it was on two iterates before, :data:`RETURNS_BEFORE_HOLD`
        times in the step, is held against that face's plane for the rest of the step. (Inside
        a faceted body the closest face jumps across the bisector of a convex edge, and with it
        the force's direction; a corner whose equilibrium lies on that bisector, under the apex
        of a faceted sphere, makes Newton cycle between the two faces. Both planes give the
        same gap on the bisector.) Returns how many corners are held."""
        if contact.feature is None:
            return 0
        tri = np.where(contact.active & (contact.feature == FACE), contact.triangle, -1)
        if self.last_triangles is None:
            self.last_triangles = np.full((self.size, 2), -1, dtype=np.int64)
            self.returns = np.zeros(self.size, dtype=np.int64)
            self.held_triangle = np.full(self.size, -1, dtype=np.int64)
        before, last = self.last_triangles[:, 0], self.last_triangles[:, 1]
        self.returns += (tri >= 0) & (tri == before) & (tri != last)
        hold = (self.returns >= RETURNS_BEFORE_HOLD) & (self.held_triangle < 0)
        self.held_triangle[hold] = tri[hold]
        self.last_triangles = np.stack([last, tri], axis=1)
        return int(np.sum(self.held_triangle >= 0))


def broad_phase(grid: StructuredGrid, x: np.ndarray, l: np.ndarray, gid: np.ndarray,
                stiffness: np.ndarray, bodies: list, margins: list, db: np.ndarray,
                history: list | None = None, motion: list | None = None,
                corners: np.ndarray | None = None) -> ContactCorners:
    """The GIMPs' contact corners ``corners`` (N, 8, 3) [m] (default: the corners of the boxes
    ``x +/- l`` (N, 3)) within ``margins[j]`` of the bounding box of ``bodies[j]``, with the Q1
    basis of the cell of their box at that corner (:mod:`mpmx.contact.corners`).
    ``stiffness`` (N,) or (n_bodies, N): the corner stiffness per unit penalty
    factor [N/m] of each GIMP (against each body); ``db`` (n_bodies, 3): the
    bodies' translation over the step; ``history[j]``: :class:`FrictionHistory` of body j;
    ``motion[j]``: the :class:`mpmx.contact.motion.StepMotion` of a body that turns in the step
    (None: it only translates), which moves the body point under each corner by
    c_end + dR (X_c - c_start) - X_c in place of ``db`` and turns the stored tangential force
    with the body (f_T,n -> dR f_T,n)."""
    from mpmx import compiled

    C = box_corners(x, l) if corners is None else np.ascontiguousarray(corners, dtype=float)
    parts = []
    for j, body in enumerate(bodies):
        if compiled.AVAILABLE:
            lo, hi = body.bounds
            out = np.empty(8 * x.shape[0], dtype=np.int64)
            n = corners_in_box(C, lo - margins[j], hi + margins[j], out)
            keep = out[:n]
        else:
            keep = np.flatnonzero(body.near(C.reshape(-1, 3), margins[j]))
        parts.append((np.full(keep.size, j), keep))
    body_idx = np.concatenate([p[0] for p in parts]) if parts else np.zeros(0, dtype=np.int64)
    keep = np.concatenate([p[1] for p in parts]) if parts else np.zeros(0, dtype=np.int64)
    owner = keep // 8
    key = 8 * gid[owner].astype(np.int64) + keep % 8
    if compiled.AVAILABLE:  # positions, cells, nodes and Q1 basis in one pass
        k = keep.size
        X, cell = np.empty((k, 3)), np.empty(k, dtype=np.int64)
        nodes, N = np.empty((k, 8), dtype=np.int64), np.empty((k, 8))
        corner_cells(keep.astype(np.int64), np.ascontiguousarray(x, dtype=float),
                     np.ascontiguousarray(l, dtype=float), C, CORNER_SIGNS,
                     np.asarray(grid.origin, dtype=float), float(grid.h),
                     np.asarray(grid.n, dtype=np.int64), X, cell, nodes, N)
    else:
        X, cell, nodes, N = corner_basis(grid, x, l, C, keep)
    pN = np.array([b.normal_penalty for b in bodies])[body_idx]
    pT = np.array([b.tangential_penalty for b in bodies])[body_idx]
    mu = np.array([b.friction for b in bodies])[body_idx]
    f_T_old = np.zeros((keep.size, 3))
    slipped = np.zeros(keep.size, dtype=bool)
    if history is not None:
        for j, h in enumerate(history):
            sel = np.flatnonzero(body_idx == j)
            if h is not None and sel.size:
                f_T_old[sel], slipped[sel] = h.lookup(key[sel])
    stiffness = np.asarray(stiffness, dtype=float)
    k = stiffness[body_idx, owner] if stiffness.ndim == 2 else stiffness[owner]
    db_c = np.asarray(db, dtype=float).reshape(-1, 3)[body_idx]
    for j, m in enumerate(motion or []):
        sel = np.flatnonzero(body_idx == j)
        if m is not None and sel.size:
            db_c[sel] = m.point_motion(X[sel])
            f_T_old[sel] = f_T_old[sel] @ m.dR.T
    return ContactCorners(owner=owner, key=key, body=body_idx, X=X, cell=cell, nodes=nodes, N=N,
                          eps_N=pN * k, eps_T=pT * k, mu=mu, f_T_old=f_T_old, slipped=slipped,
                          db=db_c)


@dataclass
class FrictionHistory:
    """Tangential forces of the sticking or slipping corners of one body at the end of the last
    converged step, replicated on every rank (only corners in contact: a thin surface layer)."""

    keys: np.ndarray  # (k,) sorted corner keys
    f_T: np.ndarray  # (k, 3) [N]
    slip: np.ndarray | None = None  # (k,) bool, slipping (None: none)

    def lookup(self, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(n, 3) stored force and (n,) slip flag of ``keys`` (zero / False for corners not in
        contact before)."""
        out, slip = np.zeros((keys.size, 3)), np.zeros(keys.size, dtype=bool)
        if self.keys.size == 0:
            return out, slip
        pos = np.clip(np.searchsorted(self.keys, keys), 0, self.keys.size - 1)
        hit = self.keys[pos] == keys
        out[hit] = self.f_T[pos[hit]]
        if self.slip is not None:
            slip[hit] = self.slip[pos[hit]]
        return out, slip

    @classmethod
    def gather(cls, comm, keys: np.ndarray, f_T: np.ndarray, slip: np.ndarray) -> "FrictionHistory":
        """Combine every rank's corners (collective)."""
        if comm.size > 1:
            keys, f_T, slip = (np.concatenate(comm.allgather(a)) for a in (keys, f_T, slip))
        order = np.argsort(keys, kind="stable")
        return cls(keys=keys[order], f_T=f_T[order].reshape(-1, 3), slip=slip[order].astype(bool))


@dataclass
class ContactState:
    """Narrow-phase result for the current displacement increment."""

    x: np.ndarray  # (nc, 3) current corner positions
    gap: np.ndarray  # (nc,) signed gap [m], negative when penetrating
    normal: np.ndarray  # (nc, 3) outward normal of the rigid surface
    force: np.ndarray  # (nc, 3) force on the deformable body at the corner [N]
    active: np.ndarray  # (nc,) bool, penetrating corners
    triangle: np.ndarray  # (nc,) triangle of the rigid surface holding the closest point
    body: np.ndarray  # (nc,) rigid body index
    f_T: np.ndarray  # (nc, 3) tangential part of ``force`` [N]
    slip: np.ndarray  # (nc,) bool, active corners on the Coulomb cone
    stiffness: np.ndarray  # (nc, 3, 3) corner stiffness K_c = -d force / d x_c [N/m]
    feature: np.ndarray | None = None  # (nc,) feature code of the closest point (contact.features)
    #: ``force`` and ``stiffness`` are the corner forces as the residual takes them: in a
    #: dynamic step ``scale`` = 1 / gamma times the step-average force (1 in static steps);
    #: ``f_T`` and the reported forces (:meth:`body_force`, :meth:`triangle_forces`,
    #: :attr:`average_force`) are the physical ones
    scale: float = 1.0
    held_out: int = 0  # penetrating corners held out of contact (ContactCorners.start_set)

    @property
    def average_force(self) -> np.ndarray:
        """(nc, 3) the force on the deformable body at each corner [N]: in a dynamic step its
        average over the step (whose impulse is dt times it), in a static step the force."""
        return self.force / self.scale if self.scale != 1.0 else self.force

    def roundoff_squares(self, eps_N: np.ndarray) -> float:
        """Sum over the penetrating corners of (eps_N |x_c|_max)^2 [N^2]: the gap g is a
        difference of coordinates of size |x_c|, so each penalty force -eps_N g carries a
        round-off of about eps_N |x_c| times the machine epsilon, which no Newton iteration can
        remove (see :func:`mpmx.simulation.newton`)."""
        if not np.any(self.active):
            return 0.0
        scale = self.scale * eps_N[self.active] * np.max(np.abs(self.x[self.active]), axis=1)
        return float(np.sum(scale**2))

    def body_force(self, j: int) -> np.ndarray:
        """(3,) resultant force of rigid body ``j`` on the deformable body [N]."""
        return self.average_force[self.body == j].sum(axis=0)

    @property
    def total_force(self) -> np.ndarray:
        """(3,) resultant force of all rigid bodies on the deformable body [N]."""
        return self.average_force.sum(axis=0)

    def triangle_forces(self, n_triangles: int, j: int = 0) -> np.ndarray:
        """(n_triangles, 3) contact force on each triangle of rigid body ``j`` [N] (the
        reaction of the corner forces: minus their sum per triangle)."""
        s = self.body == j
        f = self.average_force
        return -np.stack([np.bincount(self.triangle[s], weights=f[s, i], minlength=n_triangles)
                          for i in range(3)], axis=1)


def coulomb(f_N: np.ndarray, normal: np.ndarray, f_tr: np.ndarray, mu: np.ndarray,
            eps_N: np.ndarray, eps_T: np.ndarray, slip_tangent: np.ndarray | None = None,
            turning: np.ndarray | None = None):
    """Return mapping onto the Coulomb cone |f_T| <= mu f_N for trial tangential forces ``f_tr``
    (n, 3) with normal forces ``f_N`` (n,) >= 0 along ``normal`` (n, 3). Returns f_T (n, 3), slip
    (n,) and the tangential part of the corner stiffness -d f_T / d x_c (n, 3, 3).

    ``slip_tangent`` (n,) bool: sticking corners that get the slip stiffness all the same, with
    eps_T in place of mu f_N eps_T / |f_tr| (the Newton predictor of corners that slipped in the
    last step); their force is the stick force. ``turning`` (n, 3, 3): G, the part of
    -d f_tr / d x_c from a turning normal (module doc; None: a constant normal)."""
    P = np.eye(3) - normal[:, :, None] * normal[:, None, :]
    norm = np.linalg.norm(f_tr, axis=1)
    limit = mu * f_N
    # on the cone (a corner that slipped in the last step, before it moves): the slip branch,
    # whose tangent lets the corner keep sliding; the force is the same on either branch
    slip = norm >= limit * (1.0 - 1e-10)
    sliding = slip if slip_tangent is None else slip | slip_tangent
    safe = np.where(sliding & (norm > 0.0), norm, 1.0)
    t = f_tr / safe[:, None]
    f_T = np.where(slip[:, None], limit[:, None] * t, f_tr)
    K_stick = eps_T[:, None, None] * P
    ratio = np.where(slip, limit / safe, 1.0)
    tt = t[:, :, None] * t[:, None, :]
    K_slip = ((mu * eps_N)[:, None, None] * t[:, :, None] * normal[:, None, :]
              + (eps_T * ratio)[:, None, None] * (P - tt))
    if turning is not None:
        K_stick = K_stick + turning
        K_slip = K_slip + ratio[:, None, None] * ((np.eye(3) - tt) @ turning)
    return f_T, slip, np.where(sliding[:, None, None], K_slip, K_stick)


def narrow_phase(corners: ContactCorners, du_nodes: np.ndarray, bodies: list,
                 predictor: bool = False) -> ContactState:
    """Gaps, normals, forces and stiffness of the corners for nodal increments ``du_nodes``
    (nc, 8, 3). ``predictor`` (the first iteration of a step, du = 0): the corners that slipped
    in the last step get the slip stiffness, so that the predictor lets them keep sliding
    (their force is the same on either branch up to the change of f_N; only the first
    Newton matrix differs)."""
    x = corners.X + np.einsum("ca,cai->ci", corners.N, du_nodes)
    return corner_contact(corners, x, bodies, predictor)


def _signed_distances(x: np.ndarray, body: np.ndarray, bodies: list, clearance: Clearance | None = None,
                      exact: np.ndarray | None = None) -> SignedDistance:
    """The signed distance of each of ``x`` (nc, 3) to its body ``bodies[body[c]]``; with a
    ``clearance``, the corners it proves outside are not queried (:mod:`mpmx.contact.clearance`;
    ``exact`` (nc,) bool: corners queried all the same)."""
    if clearance is not None:
        return bounded_distances(x, body, bodies, clearance, lambda xs, rows: _query(xs, body[rows], bodies), exact)
    return _query(x, body, bodies)


def _query(x: np.ndarray, body: np.ndarray, bodies: list) -> SignedDistance:
    """The exact signed distance of each of ``x`` (nc, 3) to its body ``bodies[body[c]]``."""
    nc = x.shape[0]
    if len(bodies) == 1:  # every corner against the one body: its arrays as they come
        return bodies[0].signed_distance(x)
    out = SignedDistance(closest=np.empty((nc, 3)), gap=np.empty(nc), normal=np.empty((nc, 3)),
                         triangle=np.empty(nc, dtype=np.int64), feature=np.empty(nc, dtype=np.int64),
                         edge=np.empty((nc, 3)), turning=np.empty(nc, dtype=bool))
    for j, b in enumerate(bodies):
        s = np.flatnonzero(body == j)
        if s.size:
            part = b.signed_distance(x[s])
            for name in out.__dataclass_fields__:
                getattr(out, name)[s] = getattr(part, name)
    return out


def held_planes(sd: SignedDistance, x: np.ndarray, body: np.ndarray, held: np.ndarray, bodies: list) -> SignedDistance:
    """``sd`` with the corners ``held >= 0`` (nc,) measured against the plane of their held
    triangle of their body (at its current pose): g = (x - v) . n_t, n = n_t, a face."""
    k = np.flatnonzero(held >= 0)
    out = SignedDistance(**{name: np.array(getattr(sd, name)) for name in sd.__dataclass_fields__})
    for j, b in enumerate(bodies):
        s = k[body[k] == j]
        if s.size == 0:
            continue
        t = held[s]
        n = b.face_normals[t]
        g = np.einsum("ci,ci->c", x[s] - b.vertices[b.faces[t, 0]], n)
        out.gap[s], out.normal[s], out.closest[s] = g, n, x[s] - g[:, None] * n
        out.triangle[s], out.feature[s], out.edge[s], out.turning[s] = t, FACE, 0.0, False
    return out


def corner_contact(corners: ContactCorners, x: np.ndarray, bodies: list, predictor: bool = False) -> ContactState:
    """Contact state of the corners at current positions ``x`` (nc, 3) [m] (module doc)."""
    nc = corners.size
    if corners.clearance is None and clearance_module.ENABLED:
        corners.clearance = Clearance(nc)
    exact = None
    if corners.dynamic and corners.conserving and corners.gap_start is not None:
        exact = corners.gap_start < 0.0  # leaving corners' force needs their exact gap
    sd = _signed_distances(x, corners.body, bodies, corners.clearance, exact)
    if corners.held_triangle is not None and np.any(corners.held_triangle >= 0):
        sd = held_planes(sd, x, corners.body, corners.held_triangle, bodies)
    gap, normal = sd.gap, sd.normal
    B = sd.curvature()  # g dn/dx, zero on faces and flat features
    stiffness = np.zeros((nc, 3, 3))
    held_out = 0
    if corners.dynamic and corners.conserving:  # the step-average (discrete-gradient) normal force
        if corners.gap_start is None:  # the corner against the body at the step's start pose
            corners.gap_start = _signed_distances(corners.X + corners.db, corners.body, bodies).gap
        f_N, dfN = dynamic_normal_force(corners.eps_N, corners.gap_start, gap)
        active = f_N > 0.0
        a = np.flatnonzero(active)
        g = gap[a]
        curv = np.divide(f_N[a], g, out=np.zeros(a.size), where=g != 0.0)  # f_N / g
        stiffness[a] = (dfN[a, None, None] * normal[a, :, None] * normal[a, None, :]
                        - curv[:, None, None] * B[a])
    else:
        active = gap < 0.0
        if corners.holding and corners.start_set is not None:
            held_out = int(np.sum(active & ~corners.start_set))
            active &= corners.start_set
        f_N = np.where(active, -corners.eps_N * gap, 0.0)
        eps = corners.eps_N[active, None, None]
        stiffness[active] = eps * normal[active, :, None] * normal[active, None, :] + eps * B[active]
    force = f_N[:, None] * normal
    f_T = np.zeros((nc, 3))
    slip = np.zeros(nc, dtype=bool)
    fric = np.flatnonzero(active & (corners.mu > 0.0))
    if fric.size:
        n = normal[fric]
        u = corners.f_T_old[fric] - corners.eps_T[fric, None] * (x[fric] - corners.X[fric] - corners.db[fric])
        f_tr = u - np.einsum("ci,ci->c", u, n)[:, None] * n
        turning = None
        if sd.turning[fric].any():  # G = ((n . u) B + n (B u)^T) / g
            Bf, g = B[fric], gap[fric]
            turning = (np.einsum("ci,ci->c", n, u)[:, None, None] * Bf
                       + n[:, :, None] * np.einsum("cij,cj->ci", Bf, u)[:, None, :]) / g[:, None, None]
        f_T[fric], slip[fric], K_T = coulomb(f_N[fric], n, f_tr, corners.mu[fric],
                                             corners.eps_N[fric], corners.eps_T[fric],
                                             corners.slipped[fric] if predictor else None, turning)
        force[fric] += f_T[fric]
        stiffness[fric] += K_T
    scale = 1.0
    if corners.dynamic:
        scale = corners.dynamic
        force, stiffness = scale * force, scale * stiffness
    return ContactState(x=x, gap=gap, normal=normal, force=force, active=active, triangle=sd.triangle,
                        body=corners.body, f_T=f_T, slip=slip, stiffness=stiffness, feature=sd.feature,
                        scale=scale, held_out=held_out)


def dynamic_normal_force(eps_N: np.ndarray, gap_start: np.ndarray, gap: np.ndarray):
    """The step-average normal force of a dynamic step and its derivative with respect to the
    penetration s = -g: the discrete gradient of the penalty energy Phi(s) = eps_N <s>^2 / 2
    between the step's start (s_n = -``gap_start``) and end (s = -``gap``),

        f_N = (Phi(s) - Phi(s_n)) / (s - s_n)  (eps_N (s + s_n) / 2 in contact at both ends),

    so that its work f_N (s - s_n) over the step is exactly the change of the penalty energy
    (Gonzalez's discrete gradient; Laursen and Chawla 1997, Hauret and Le Tallec 2006, for
    penalty contact). A corner that enters the body in the step gets less than eps_N s, one
    that leaves it still gets eps_N s_n^2 / (2 (s_n - s)): the trapezoidal rule's end-point
    forces would make the impact absorb too much on entry and give back too much on exit.
    All arrays (nc,); returns f_N [N] and d f_N / d s [N/m]."""
    s, sn = -gap, -gap_start
    f = np.zeros_like(s)
    df = np.zeros_like(s)
    both = (s >= 0.0) & (sn >= 0.0)
    f[both] = 0.5 * eps_N[both] * (s[both] + sn[both])
    df[both] = 0.5 * eps_N[both]
    enter = (s > 0.0) & (sn < 0.0)  # s - sn > s > 0
    e, d = eps_N[enter], s[enter] - sn[enter]
    f[enter] = 0.5 * e * s[enter] ** 2 / d
    df[enter] = 0.5 * e * s[enter] * (s[enter] - 2.0 * sn[enter]) / d**2
    leave = (sn > 0.0) & (s < 0.0)  # sn - s > sn > 0
    e, d = eps_N[leave], sn[leave] - s[leave]
    f[leave] = 0.5 * e * sn[leave] ** 2 / d
    df[leave] = 0.5 * e * sn[leave] ** 2 / d**2
    return f, df
