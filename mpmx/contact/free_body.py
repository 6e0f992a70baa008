"""Free rigid-body dofs, solved monolithically with the MPM body (issue 16, part B).

A body with free dofs adds 6 unknowns to the Newton system: its translation increment db and
its rotation-vector increment dtheta over the step (prescribed components from the load path,
free components from the solve, fixed ones zero). Its pose at the iterate is

    b = b_n + db,   R = exp(dtheta) R_n   (c = c0 + b, the centre of rotation)

and its residual, with f_c the contact force on corner c (on the MPM body), r_c = x_c - c,
W = m g (times the gravity factor) acting at the centre of mass x_m = c + R a, a = m0 - c0:

    r_b = sum_c f_c - W,     r_theta = sum_c r_c x f_c - (R a) x W

(the contact force and torque on the body, -sum f_c and -sum r_c x f_c, balance the weight and
its moment). The corner force is objective: turning the body by exp(dphi) about c turns the
force of the corner at x into exp(dphi) f(c + exp(-dphi)(x - c)) (the slip is measured against
the body point, c + dR (X_c - c_n), and the stored tangential force turns with the body, see
:mod:`mpmx.contact.penalty`), and translating it by d shifts it to f(x - d). With the corner
stiffness K_c = -df/dx this gives every coupling block:

    df/db = K_c,    df/dphi = -[f]x - K_c [r]x        ([a]x b = a x b)

    d r_v / d db = -N_v K_c,        d r_v / d dphi = N_v ([f]x + K_c [r]x)
    d r_b / d u_v = -K_c N_v,       d r_theta / d u_v = -([f]x + [r]x K_c) N_v
    d r_b / d db = sum K_c,         d r_b / d dphi = sum (-[f]x - K_c [r]x)
    d r_theta / d db = sum ([f]x + [r]x K_c),   d r_theta / d dphi = sum [r]x (-[f]x - K_c [r]x) - [W]x [R a]x

and the spatial rotation dphi = J_l(dtheta) d(dtheta) (:func:`mpmx.contact.pose.left_jacobian`)
for the additive unknown. ``tests/test_free_body.py`` checks all of it against finite
differences of the residual, with friction.

Numbering: body k's 6 dofs follow the MPM dofs, locally (every rank touches them) and globally
(global dof 3 n_blocks + 6 k + i). PETSc's layout is contiguous per rank, so they are owned by
the last rank (rank 0 in serial). Each rank adds its corners' share; PETSc sums the ranks'.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mpmx.contact import pose
from mpmx.errors import StepFailure


@dataclass
class BodyStep:
    """A body with free dofs over one step."""

    index: int  # in the model's body list
    b_start: np.ndarray  # (3,) translation at the step's start [m]
    q_start: np.ndarray  # (4,) rotation at the step's start
    db_prescribed: np.ndarray  # (3,) prescribed translation increment (0 where free or fixed) [m]
    dtheta_prescribed: np.ndarray  # (3,) prescribed rotation-vector increment [rad]
    weight: np.ndarray  # (3,) m g times the gravity factor at the step's end [N]
    margin: float  # how far a body point may move in the step before contacts are missed [m]
    radius: float  # largest distance of a surface point from the centre [m]
    k_start: float = 0.0  # [N/m] stiffness of the predictor's starting spring (class doc)
    newmark: object = None  # contact.body_dynamics.Newmark in a dynamic step (inertia), else None


def has_free_bodies(bodies: list) -> bool:
    return any(body.free.any() for body in bodies)


def init_body_states(bodies: list) -> None:
    """The committed (start-of-step) pose of each body with free dofs: the placed pose."""
    for body in bodies:
        if body.free.any() and body.committed is None:
            body.committed = (np.zeros(3), pose.IDENTITY.copy())
            body.last_motion = 0.0


def body_steps(bodies: list, path, t_start: float, t_end: float, gravity: np.ndarray,
               h: float, E: float = 0.0, newmark=None) -> list[BodyStep]:
    """A :class:`BodyStep` for each body with free dofs, placed at its predicted pose (start
    plus the prescribed increment); ``h``: the cell size [m], ``E``: the smallest Young's
    modulus [Pa] (the starting spring p_N E h, :class:`CoupledSystem`); ``newmark``: the
    step's :class:`mpmx.dynamics.newmark.Newmark` in a dynamic stage (the bodies' inertia,
    :mod:`mpmx.contact.body_dynamics`), None in a static one."""
    from mpmx.contact.body_dynamics import BodyMotion, Newmark

    init_body_states(bodies)
    out = []
    k = path.stage_of(t_start)
    db_path = path.body_translation(t_end) - path.body_translation(t_start)
    factor = path.gravity_factor(t_end)
    for j, body in enumerate(bodies):
        if not body.free.any():
            continue
        presc = body.prescribed
        b_n, q_n = body.committed
        dth = np.zeros(3)
        if path.stage_rotation is not None:
            dth = path.stage_rotation[k, j] * (t_end - t_start)
        db_p, dth_p = db_path[j] * presc[:3], dth * presc[3:]
        body.move_to(b_n, q_n)
        radius = float(np.max(np.linalg.norm(body.vertices - body.centre, axis=1)))
        body.move_to(b_n + db_p, pose.multiply(pose.quaternion(dth_p), q_n))
        reach = np.linalg.norm(db_p) + np.linalg.norm(dth_p) * radius
        # twice the last step's motion: a body that keeps accelerating (a rolling sphere) moves
        # a little further in each step, and its steps should not all be cut for that
        margin = 0.25 * h + 2.0 * (reach + max(2.0 * body.last_motion, 0.25 * h))
        out.append(BodyStep(index=j, b_start=b_n.copy(), q_start=q_n.copy(), db_prescribed=db_p,
                            dtheta_prescribed=dth_p, weight=body.mass * factor * gravity,
                            margin=margin, radius=radius, k_start=body.normal_penalty * E * h,
                            newmark=None if newmark is None else Newmark(
                                _start_rates(body.motion or BodyMotion(), newmark), newmark.dt,
                                newmark.beta, newmark.gamma)))
    return out


def _start_rates(motion, newmark):
    """A body's rates at a dynamic step's start: the contact acts within the step as an
    impulse, so the last step's contact share of the accelerations is taken out
    (:func:`mpmx.contact.body_dynamics.advance`)."""
    return motion.without_contact() if newmark.impulse else motion


class CoupledSystem:
    """A :class:`mpmx.assembly.StepSystem` with the free bodies' dofs appended (module doc).
    Everything else is the inner system's (attributes are forwarded).

    The predictor (the first iteration of a step, du = 0) adds a spring k = p_N E h (about one
    corner's penalty stiffness) to each free translation and k r^2 to each free rotation (r the
    body's radius), on its Newton matrix only: a body placed touching the material has no
    penetrating corner yet, so nothing else holds it, and the spring lets the first correction
    press it in. The residual is never changed, and the later iterations use the exact tangent;
    against the contact stiffness of the corners it is a perturbation of about one corner in
    the number in contact."""

    def __init__(self, inner, bodies: list, steps: list[BodyStep], comm):
        self.inner, self.bodies, self.steps, self.comm = inner, bodies, steps, comm
        self.n_mpm = inner.num_dofs
        nb = len(steps)
        self.num_dofs = self.n_mpm + 6 * nb
        bg = inner.bg
        self.touched_blocks = np.concatenate([inner.touched_blocks,
                                              bg.num_blocks + np.arange(2 * nb)]).astype(inner.touched_blocks.dtype)
        lo, hi = bg.block_range
        last = comm.rank == comm.size - 1
        self.global_blocks = (bg.num_blocks + 2 * nb, (lo, hi + (2 * nb if last else 0)))
        corners = inner.corners
        self._f_T_base = corners.f_T_old.copy() if corners is not None else None
        self._layout = None  # the coupled matrix's CSR layout, made on the first tangent

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def body_global_dofs(self) -> np.ndarray:
        """(6 n_free_bodies,) global dofs of the body unknowns."""
        return 3 * self.inner.bg.num_blocks + np.arange(6 * len(self.steps))

    def fixed_dofs(self) -> np.ndarray:
        """The owned global body dofs that are not free (their correction stays zero)."""
        if self.comm.rank != self.comm.size - 1:
            return np.zeros(0, dtype=np.int64)
        base = 3 * self.inner.bg.num_blocks
        not_free = [base + 6 * k + np.flatnonzero(~self.bodies[s.index].free) for k, s in enumerate(self.steps)]
        return np.concatenate(not_free).astype(np.int64) if not_free else np.zeros(0, dtype=np.int64)

    def place(self, du_b: np.ndarray) -> list:
        """Put each free body at the pose of the body unknowns ``du_b`` (6 n,); move the body
        points under its corners and turn their stored tangential forces. Returns per body
        (centre (3,), R (3, 3), J_l (3, 3), the step's rotation vector (3,))."""
        corners, out = self.inner.corners, []
        for k, st in enumerate(self.steps):
            body = self.bodies[st.index]
            d = du_b[6 * k:6 * k + 6]
            theta = st.dtheta_prescribed + d[3:]
            body.move_to(st.b_start + st.db_prescribed + d[:3], pose.multiply(pose.quaternion(theta), st.q_start))
            dR = pose.exp_matrix(theta)
            c_start = body.centre0 + st.b_start
            if corners is not None:
                sel = np.flatnonzero(corners.body == st.index)
                X = corners.X[sel]
                corners.db[sel] = pose.body_point_motion(X, dR, c_start, body.centre)
                corners.f_T_old[sel] = self._f_T_base[sel] @ dR.T
            out.append((body.centre.copy(), body.rotation.copy(), pose.left_jacobian(theta), theta))
        return out

    def evaluate(self, du: np.ndarray, tangent: bool = True):
        """As :meth:`StepSystem.evaluate`, over the MPM and the body dofs."""
        n = self.n_mpm
        poses = self.place(du[n:])
        r, f_int, f_ext, K, trial, contact = self.inner.evaluate(du[:n], tangent)
        nb = len(self.steps)
        fi_b, fe_b = np.zeros(6 * nb), np.zeros(6 * nb)
        owner = self.comm.rank == 0  # one rank adds the weight
        for k, (st, (c, R, _, _)) in enumerate(zip(self.steps, poses)):
            if contact is not None:
                s = contact.body == st.index
                f, rr = contact.force[s], contact.x[s] - c
                fi_b[6 * k:6 * k + 3] = f.sum(axis=0)
                fi_b[6 * k + 3:6 * k + 6] = np.cross(rr, f).sum(axis=0)
            if owner:
                arm = R @ (self.bodies[st.index].mass_centre0 - self.bodies[st.index].centre0)
                fe_b[6 * k:6 * k + 3] = st.weight
                fe_b[6 * k + 3:6 * k + 6] = np.cross(arm, st.weight)
                if st.newmark is not None:  # m a and the inertial torque (contact.body_dynamics)
                    fi_b[6 * k:6 * k + 6] += self._inertia(k, du[n:])[0]
        # the inner r (not f_int - f_ext: a dynamic step's inner system adds its inertia to r)
        r = np.concatenate([r, fi_b - fe_b])
        f_int, f_ext = np.concatenate([f_int, fi_b]), np.concatenate([f_ext, fe_b])
        if tangent:
            K = self._coupled_matrix(K, contact, poses, owner, predictor=not np.any(du), du_b=du[n:])
        return r, f_int, f_ext, K, trial, contact

    def _inertia(self, k: int, du_b: np.ndarray):
        """Newmark inertia residual (6,) and tangent (6, 6) of free body ``k``."""
        from mpmx.contact.body_dynamics import inertia_terms

        st = self.steps[k]
        body = self.bodies[st.index]
        d = du_b[6 * k:6 * k + 6]
        return inertia_terms(body.mass, body.inertia, pose.matrix(st.q_start), st.db_prescribed + d[:3],
                             st.dtheta_prescribed + d[3:], st.newmark)

    def _coupled_matrix(self, K, contact, poses, owner, predictor=False, du_b=None):
        """The inner local matrix ``K`` (consumed) with the coupling blocks (module doc)
        appended: a new local PETSc matrix."""
        parts, Kbb = self._coupling_blocks(contact, poses, owner, predictor, du_b)
        return self._append_bodies(K, parts, Kbb)

    def _coupling_blocks(self, contact, poses, owner, predictor, du_b):
        """Per body with corners: (body k, corner dofs (m, 8, 3), MPM-row blocks (m, 8, 3, 6),
        body-row blocks (m, 8, 6, 3)); and the body-body matrix (6 n, 6 n)."""
        nbd = self.num_dofs - self.n_mpm
        parts, Kbb_all = [], np.zeros((nbd, nbd))
        for k, (st, (c, R, J, _)) in enumerate(zip(self.steps, poses)):
            body = self.bodies[st.index]
            Kbb = Kbb_all[6 * k:6 * k + 6, 6 * k:6 * k + 6]
            if contact is not None:
                # every corner of the body, also those not in contact (zero blocks): the
                # pattern is then the same in every iteration of the step (PETSc reuses the
                # distributed matrix's preallocation)
                a = np.flatnonzero(contact.body == st.index)
                Kc, f = contact.stiffness[a], contact.force[a]
                Sr, Sf = pose.skew(contact.x[a] - c), pose.skew(f)
                dfdphi = -Sf - Kc @ Sr  # (m, 3, 3)
                Cm = np.concatenate([-Kc, -dfdphi @ J], axis=2)  # MPM rows x body columns (m, 3, 6)
                Cb = np.concatenate([-Kc, -(Sf + Sr @ Kc)], axis=1)  # body rows x MPM columns (m, 6, 3)
                Nw = self.inner.corners.N[a]  # (m, 8)
                parts.append((k, self.inner.corner_dofs[a], Nw[:, :, None, None] * Cm[:, None],
                              Nw[:, :, None, None] * Cb[:, None]))
                Kbb[:3, :3] += Kc.sum(axis=0)
                Kbb[:3, 3:] += dfdphi.sum(axis=0) @ J
                Kbb[3:, :3] += (Sf + Sr @ Kc).sum(axis=0)
                Kbb[3:, 3:] += (Sr @ dfdphi).sum(axis=0) @ J
            if owner:
                arm = R @ (body.mass_centre0 - body.centre0)
                Kbb[3:, 3:] -= pose.skew(st.weight) @ pose.skew(arm) @ J
                if st.newmark is not None:
                    Kbb += self._inertia(k, du_b)[1]
                if predictor and st.newmark is None:
                    spring = st.k_start * np.r_[np.ones(3), np.full(3, st.radius**2)]
                    Kbb += np.diag(np.where(body.free, spring, 0.0))
        return parts, Kbb_all

    def _append_bodies(self, K, parts, Kbb_all):
        """CSR built directly: the inner rows, with the body columns on the rows of the bodies'
        candidate corners, then the body rows. The layout is made once per step (the pattern
        is fixed within it) and only the values are filled after."""
        from petsc4py import PETSc

        from mpmx.fem import to_scipy

        n, nbd = self.n_mpm, self.num_dofs - self.n_mpm
        A = to_scipy(K)  # sorted rows, explicit zeros kept (the Dirichlet rows' diagonal)
        K.destroy()
        lay = self._layout
        if lay is None or lay["nnz"] != A.indptr[-1]:
            lay = self._layout = self._csr_layout(A, parts)
        nS = lay["S"].size
        Cmb, Cbm = np.zeros(nS * nbd), np.zeros(nbd * nS)  # (nS, nbd), (nbd, nS)
        for (k, dofs, vm, vb), (fm, fb) in zip(parts, lay["flat"]):
            Cmb += np.bincount(fm, vm.ravel(), nS * nbd)
            Cbm += np.bincount(fb, vb.ravel(), nbd * nS)
        val = np.empty(lay["idx"].size)
        val[lay["dest_K"]] = A.data
        val[lay["dest_mb"]] = Cmb.reshape(nS, nbd)
        val[lay["dest_b"]] = np.concatenate([Cbm.reshape(nbd, nS), Kbb_all], axis=1)
        self._csr = (lay["ptr"], lay["idx"], val)  # PETSc keeps a reference
        out = PETSc.Mat().createAIJWithArrays((n + nbd, n + nbd), self._csr, bsize=3, comm=PETSc.COMM_SELF)
        out.assemble()
        return out

    def _csr_layout(self, A, parts) -> dict:
        """Where each value of the coupled CSR goes (:meth:`_append_bodies`)."""
        from petsc4py import PETSc

        n, nbd = self.n_mpm, self.num_dofs - self.n_mpm
        S = np.unique(np.concatenate([p[1].ravel() for p in parts])) if parts else np.zeros(0, dtype=np.int64)
        nS = S.size
        flat = []
        for k, dofs, _, _ in parts:
            pos = np.searchsorted(S, dofs)  # (m, 8, 3)
            col = 6 * k + np.arange(6)
            flat.append(((pos[:, :, :, None] * nbd + col).ravel(), (col[:, None] * nS + pos[:, :, None, :]).ravel()))
        nK = np.diff(A.indptr)
        extra = np.zeros(n, dtype=np.int64)
        extra[S] = nbd
        ptr = np.concatenate([[0], np.cumsum(np.concatenate([nK + extra, np.full(nbd, nS + nbd)]))])
        idx = np.empty(ptr[-1], dtype=PETSc.IntType)
        row = np.repeat(np.arange(n), nK)
        dest_K = ptr[row] + np.arange(A.indptr[-1]) - A.indptr[row]
        idx[dest_K] = A.indices
        dest_mb = (ptr[S] + nK[S])[:, None] + np.arange(nbd)
        idx[dest_mb] = n + np.arange(nbd)
        dest_b = ptr[n:n + nbd, None] + np.arange(nS + nbd)
        idx[dest_b] = np.concatenate([S, n + np.arange(nbd)])
        return {"nnz": A.indptr[-1], "S": S, "flat": flat, "ptr": ptr.astype(PETSc.IntType), "idx": idx,
                "dest_K": dest_K, "dest_mb": dest_mb, "dest_b": dest_b}


def contact_on_bodies(system: CoupledSystem, contact) -> list:
    """Per free body of ``system``: the (step-average) contact force (3,) [N] and torque (3,)
    [N m] about its centre on the body, summed over the ranks (collective)."""
    out = np.zeros((len(system.steps), 6))
    if contact is not None:
        f = contact.average_force
        for k, st in enumerate(system.steps):
            s = contact.body == st.index
            c = system.bodies[st.index].centre
            out[k, :3] = -f[s].sum(axis=0)
            out[k, 3:] = -np.cross(contact.x[s] - c, f[s]).sum(axis=0)
    out = system.comm.allreduce(out)
    return [(row[:3], row[3:]) for row in out]


def commit(system: CoupledSystem, du_local: np.ndarray, contact=None) -> None:
    """After a converged step: each free body takes the pose of the solution (local dofs
    ``du_local``) as its committed pose, and in a dynamic step its rates at the step's end
    (with the ``contact`` state's impulse, :func:`mpmx.contact.body_dynamics.advance`).
    Raises StepFailure (the step is cut) when a body point moved further than the contact
    search looked (contacts could have been missed)."""
    n = system.n_mpm
    system.place(du_local[n:])
    loads = contact_on_bodies(system, contact)
    for k, st in enumerate(system.steps):
        body = system.bodies[st.index]
        d = du_local[n + 6 * k:n + 6 * k + 6]
        motion = np.linalg.norm(st.db_prescribed + d[:3]) + np.linalg.norm(st.dtheta_prescribed + d[3:]) * st.radius
        if 2.0 * motion > st.margin - 0.25 * system.inner.grid.h:
            raise StepFailure(f"the free body {body.name} moved {motion:.3g} m in the step, "
                              f"beyond the contact search margin ({st.margin:.3g} m)")
    from mpmx.contact.body_dynamics import BodyMotion, advance, contact_rates

    for k, st in enumerate(system.steps):
        body = system.bodies[st.index]
        d = du_local[n + 6 * k:n + 6 * k + 6]
        c = contact_rates(body.mass, body.inertia, body.rotation, *loads[k])
        body.motion = BodyMotion(contact_acceleration=c) if st.newmark is None else advance(  # static: at rest
            pose.matrix(st.q_start), st.db_prescribed + d[:3], st.dtheta_prescribed + d[3:], st.newmark, c)
        body.committed = (body.translation.copy(), body.quaternion.copy())
        body.last_motion = float(np.linalg.norm(st.db_prescribed + d[:3])
                                 + np.linalg.norm(st.dtheta_prescribed + d[3:]) * st.radius)


def pad_modes(modes: np.ndarray, bodies: list, comm) -> np.ndarray:
    """The rigid-body modes of the owned MPM dofs (owned dofs, 6), with zero rows for the free
    bodies' dofs owned by this rank (the last one), for the singular-matrix check."""
    n = 6 * sum(1 for b in bodies if b.free.any())
    if n == 0 or comm.rank != comm.size - 1:
        return modes
    return np.concatenate([modes, np.zeros((n, modes.shape[1]))])


def translations(bodies: list, path, t: float) -> np.ndarray:
    """(n_bodies, 3) each body's translation at ``t`` [m]: the load path's, or the committed
    one of a body with free dofs."""
    out = np.array(path.body_translation(t), dtype=float)
    for j, body in enumerate(bodies):
        if body.committed is not None:
            out[j] = body.committed[0]
    return out
