"""Newmark time stepping of the MPM body: mass, projection, inertia in Newton, GIMP update.

One dynamic step (updated Lagrangian, the mesh reset as in a static step), with the nodal
displacement increment du of the step as the unknown:

1. **Mass** (:func:`mass_values`): the consistent mass of the GIMP basis,
   M_vw = sum_p m_p S_vp S_wp (x) I3,  m_p = rho_p V0_p,
   on the step's matrix pattern (a GIMP couples the nodes of its stencil, as in K). It is the
   mass whose L2 projection and interpolation are inverse to each other: a nodal field w sampled
   at the GIMPs (w_p = sum_v S_vp w_v) projects back to w exactly, so a step that does not move
   the GIMPs loses no kinetic energy in the transfers. Never lumped; no mass ghost term (the
   mass is positive definite on every node a GIMP supports, the Newton matrix
   K + M / (beta dt^2) carries the stiffness ghost penalty, and a ghost mass, tried, lost
   8x more energy on cut cells: docs/method.md, Dynamic stages).
2. **Projection** (:class:`MassSolver`): the nodal velocity at the step start is the
   consistent-mass L2 projection of the GIMPs' momentum, M v_n = sum_p m_p S_vp v_p, zero on
   the step's fixed dofs, by one LU factorisation (MUMPS where PETSc has it). The nodal
   acceleration is, with trapezoidal Newmark, that of the equation of motion without the
   contact, M a_n = f_ext - f_int at du = 0 on the step's basis (:func:`smooth_forces`), and
   with gamma > 1/2 the projection M a_n = sum_p m_p S_vp a_p. A failed factorisation, or a
   relative residual above ``PROJECTION_RTOL`` (a singular or ill-conditioned mass), stops the
   run with a :class:`~mpmx.errors.SolverError` (exit status 3) naming the projection; it is
   not a step to cut (the mass does not depend on dt). (CG was not kept: on cut cells the
   mass's condition number reaches 1e9, 7e8 measured, as nodes see a GIMP corner only, and CG
   then took 0.1 s per step on 325 GIMPs.)
3. **Newton** (:class:`DynamicSystem`): Newmark's
   a(du) = (du - dt v_n - dt^2 (1/2 - beta) a_n) / (beta dt^2)
   puts the inertia M a(du) into the residual, r = f_int - f_ext + M a(du), and
   M / (beta dt^2) into the consistent tangent of the same Newton solve. The error's reference
   stays max(|f_int|, |f_ext|): at convergence |M a| <= |f_int| + |f_ext|, while f_ext - M a
   vanishes in free fall and f_int + M a in free vibration, so that a reference built from
   either would never let Newton converge. In free flight without load all of them vanish:
   Newton then stops at the round-off of the inertial terms (:meth:`DynamicSystem.
   roundoff_squares`).
4. **GIMP update** (:func:`end_step`): v_new = v_n + dt ((1 - gamma) a_n + gamma a(du)) at the
   nodes; each GIMP takes v_new and the physical acceleration at the step end interpolated
   with the step's basis S_vp (as its position takes du).

**Contact** (trapezoidal steps, ``"contact integration"``): the rigid-body contact acts as an
impulse over the step. Its corner forces f_c (the penalty force at the step's end, or with
``energy conserving`` the discrete gradient of the penalty energy between the step's start
and end, :func:`mpmx.contact.penalty.dynamic_normal_force`) enter the residual with the weight
1 / gamma and are left out of a_n (item 2), so that v_new gains exactly dt M^-1 f_c from them;
the GIMPs carry the physical acceleration a(du) + (1 - 1 / gamma) M^-1 f_c
(:func:`contact_impulse_rate`). docs/method.md (Dynamic stages) has the measured energies.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp
from mpi4py import MPI

from mpmx.errors import SolverError

if TYPE_CHECKING:
    from mpmx.assembly import StepSystem
    from mpmx.model import Model
    from mpmx.points import GimpState

#: the largest relative residual |M w - b| / |b| of a projection's LU solve
PROJECTION_RTOL = 1e-8
#: GIMPs per chunk of the mass assembly (bounds the (n, s, s) position arrays)
CHUNK = 4096


@dataclass(frozen=True)
class Newmark:
    """Newmark's scheme for one step of ``dt`` [s]."""

    beta: float
    gamma: float
    dt: float
    contact: str = "end of step"  # the "contact integration" of the stage

    @property
    def impulse(self) -> bool:
        """The contact acts as an impulse over the step (:func:`contact_as_impulse`)."""
        return contact_as_impulse(self.beta, self.gamma)

    @property
    def mass_factor(self) -> float:
        """d a / d du = 1 / (beta dt^2) [1/s^2]."""
        return 1.0 / (self.beta * self.dt**2)

    def acceleration(self, du: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Acceleration [m/s^2] at the step end for the increment ``du`` [m] from the
        step-start velocity ``v`` and acceleration ``a`` (arrays of one shape)."""
        b, dt = self.beta, self.dt
        return (du - dt * v - dt * dt * (0.5 - b) * a) / (b * dt * dt)

    def velocity(self, v: np.ndarray, a: np.ndarray, a_new: np.ndarray) -> np.ndarray:
        """Velocity [m/s] at the step end."""
        return v + self.dt * ((1.0 - self.gamma) * a + self.gamma * a_new)


def contact_as_impulse(beta: float, gamma: float) -> bool:
    """Whether a Newmark step takes the rigid-body contact as an impulse over the step: in
    trapezoidal steps (beta = 1/4, gamma = 1/2; module doc, Contact). With gamma > 1/2 it is the
    force at the step's end, carried in the accelerations as every other force (the impulse
    form, tried, let the damped rule pump velocity into the nodes that a sliver of GIMP volume
    supports)."""
    return beta == 0.25 and gamma == 0.5


def gimp_mass(model: "Model", state: "GimpState | None" = None) -> np.ndarray:
    """(N,) mass m_p = rho V0_p [kg] of this rank's GIMPs."""
    st = model.state if state is None else state
    return model.density[st.material] * st.v0


def mass_values(system: "StepSystem", mass: np.ndarray) -> np.ndarray:
    """(nnzb * 9,) values of M = sum_p m_p S_p S_p^T (x) I3 on the pattern of ``system``
    (:class:`mpmx.assembly.StepSystem`: its AIJ value layout, as K's; a system with its own
    ``mass_values``, the octree's, makes it itself); ``mass`` (N,) [kg]."""
    if hasattr(type(system), "mass_values"):
        return system.mass_values(mass)
    data = np.zeros(system.nnzb * 9)
    for g in system.basis.groups:
        lin, codes = system._stencil_tables(g.offsets)
        for lo in range(0, g.size, CHUNK):
            sl = slice(lo, min(lo + CHUNK, g.size))
            S = g.S[sl]
            Me = mass[g.gimps[sl]][:, None, None] * S[:, :, None] * S[:, None, :]  # (n, s, s)
            rows = g.anchor_node[sl][:, None] + lin[None, :]  # (n, s) structured row nodes
            pos = system.posmap[(rows * system.codes)[:, :, None] + codes[None]].astype(np.int64)
            stride = system.node_stride[rows][:, :, None]
            for i in range(3):  # the diagonal (i, i) of each 3x3 block
                data += np.bincount((pos + i * stride + i).ravel(), weights=Me.ravel(),
                                    minlength=data.size)
    return data


def local_mass_matrix(system: "StepSystem", data: np.ndarray) -> sp.csr_matrix:
    """This rank's mass on its local dofs as scipy CSR (for the matrix-vector products)."""
    return sp.csr_matrix((data, system.aij_indices, system.aij_indptr),
                         shape=(system.num_dofs, system.num_dofs))


def gimp_to_nodes(system: "StepSystem", values: np.ndarray) -> np.ndarray:
    """(local dofs,) sum_p S_vp values_p of the (N, 3) GIMP ``values`` (e.g. m_p v_p)."""
    out = np.zeros(system.num_dofs)
    for g, dofs in zip(system.basis.groups, system.group_dofs):
        out += np.bincount(dofs.ravel(), minlength=system.num_dofs,
                           weights=(g.S[:, :, None] * values[g.gimps][:, None, :]).ravel())
    return out


def nodes_to_gimps(system: "StepSystem", nodal: np.ndarray, num_gimps: int) -> np.ndarray:
    """(N, 3) sum_v S_vp nodal_v of a nodal field (local dofs), with the step's basis."""
    from mpmx import compiled

    out = np.zeros((num_gimps, 3))
    for i, g in enumerate(system.basis.groups):
        if compiled.AVAILABLE:
            compiled.move_points(out, g.gimps, g.S, g.anchor_node, g.node_shift,
                                 system.local_block, nodal)
        else:
            out[g.gimps] += np.einsum("ps,psi->pi", g.S, nodal[system.group_dofs[i]])
    return out


def _direct_ksp(comm):
    """A direct LU solver: MUMPS where PETSc has it, else superlu_dist in parallel and PETSc's
    LU in serial. (No null-pivot detection: MUMPS flags the pivots of the nodes that see a
    sliver of GIMP volume, which the LU solves to round-off all the same; the residual decides.)"""
    from petsc4py import PETSc

    ksp = PETSc.KSP().create(comm)
    ksp.setType("preonly")
    pc = ksp.getPC()
    pc.setType("lu")
    if PETSc.Sys.hasExternalPackage("mumps"):
        pc.setFactorSolverType("mumps")
    elif comm.size > 1:
        pc.setFactorSolverType("superlu_dist")
    return ksp


def _projection_failure(detail: str) -> SolverError:
    return SolverError("the projection of the GIMP velocities and accelerations to the nodes "
                       f"failed: the consistent mass matrix is singular or ill-conditioned "
                       f"({detail}): a node supported only by a sliver of GIMP volume, or none")


def _solve(ksp, M, rhs):
    """x with M x = rhs and |M x - rhs| / |rhs| <= PROJECTION_RTOL, else SolverError."""
    from petsc4py import PETSc

    x = rhs.duplicate()
    x.set(0.0)
    norm = rhs.norm()
    if norm == 0.0:
        return x
    try:
        ksp.solve(rhs, x)
    except PETSc.Error as exc:  # a zero pivot in the factorisation
        raise _projection_failure(f"the LU factorisation failed: PETSc error {exc.ierr}") from None
    res = rhs.duplicate()
    M.mult(x, res)
    res.axpy(-1.0, rhs)
    rel = res.norm() / norm
    res.destroy()
    if ksp.getConvergedReason() < 0 or not rel <= PROJECTION_RTOL:  # (also NaN)
        raise _projection_failure(f"relative residual {rel:.1e} of the LU solve, KSP reason "
                                  f"{ksp.getConvergedReason()}")
    return x


class MassSolver:
    """The step's consistent mass M, zero rows and columns on ``fixed`` (owned global dofs)
    but a unit diagonal, with one LU factorisation (collective): :meth:`solve` gives w with
    M w = b for right-hand sides b on this rank's local dofs (summed over the ranks). Raises
    SolverError for a singular mass (the factorisation fails) or a solve whose relative
    residual exceeds ``PROJECTION_RTOL`` (an ill-conditioned one)."""

    def __init__(self, system: "StepSystem", mass_data: np.ndarray, fixed: np.ndarray):
        from petsc4py import PETSc

        from mpmx.fem import DistributedSystem

        bg = system.bg
        self.dist = DistributedSystem(bg.comm, system.touched_blocks, bg.num_blocks, bg.block_range)
        self.M = self.dist.matrix(system.matrix(mass_data.copy()))  # (the solve zeroes rows: a copy)
        self.rows = fixed.astype(PETSc.IntType)
        self.M.zeroRowsColumns(self.rows, diag=1.0)
        self.ksp = _direct_ksp(bg.comm)
        self.ksp.setOperators(self.M)

    def solve(self, moments: list[np.ndarray]) -> list[np.ndarray]:
        from petsc4py import PETSc

        out = []
        for b in moments:
            rhs = self.dist.to_global(b)
            rhs.setValues(self.rows, np.zeros(self.rows.size), addv=PETSc.InsertMode.INSERT_VALUES)
            rhs.assemble()
            x = _solve(self.ksp, self.M, rhs)
            out.append(self.dist.to_local(x))
            rhs.destroy(); x.destroy()
        return out

    def destroy(self) -> None:
        self.ksp.destroy()
        self.M.destroy()


def project(system: "StepSystem", mass_data: np.ndarray, fixed: np.ndarray,
            moments: list[np.ndarray]) -> list[np.ndarray]:
    """Consistent-mass L2 projections: solve M w = b for each right-hand side ``moments``
    (local dof arrays, summed over the ranks), with w = 0 on ``fixed`` (owned global dofs), by
    one LU factorisation of M (:class:`MassSolver`); returns each w at this rank's local dofs
    (collective)."""
    solver = MassSolver(system, mass_data, fixed)
    try:
        return solver.solve(moments)
    finally:
        solver.destroy()


class DynamicSystem:
    """A step's :class:`~mpmx.assembly.StepSystem` with the inertia of a Newmark step: its
    :meth:`evaluate` returns r + M a(du) and K + M / (beta dt^2) (f_int and f_ext as they
    are); every other attribute is the step system's.

    ``terms``: further inertial terms (the hook for the 6-DOF rigid bodies, issue 16 part B):
    callables ``term(du, r, f_ext, K) -> (r, f_ext)`` on this rank's local dofs that add
    their residual (and their external-force share) and, when ``K`` is not None, their tangent
    to K in place (PETSc local matrix of the step's pattern), called in order after the GIMPs'.
    """

    def __init__(self, system: "StepSystem", newmark: Newmark, mass_data: np.ndarray,
                 v: np.ndarray, a: np.ndarray, fixed: np.ndarray | None = None):
        self.system = system
        self.fixed = np.zeros(0, dtype=np.int64) if fixed is None else fixed  # owned global dofs
        self.newmark = newmark
        self.mass_data = mass_data
        self.M = local_mass_matrix(system, mass_data)
        self._M_petsc = None
        self.v, self.a = v, a  # (local dofs,) nodal velocity and acceleration at the step start
        self.terms: list = []
        self.mass_solver: MassSolver | None = None  # the projection's LU, kept for end_step
        self._du = None  # the last evaluated increment (for roundoff_squares)

    def __getattr__(self, name):
        return getattr(self.__dict__["system"], name)

    def mass_matrix(self):
        """This rank's mass as a PETSc local matrix (made once; references ``mass_data``)."""
        if self._M_petsc is None:
            self._M_petsc = self.system.matrix(self.mass_data)
        return self._M_petsc

    #: what :func:`mpmx.simulation.contact_roundoff` names when Newton stops at the round-off
    roundoff_of = "contact and inertial forces"

    def roundoff_squares(self) -> float:
        """This rank's sum of squares of the inertial terms' magnitudes at the last evaluated
        du, M (|du| + dt |v_n| + dt^2 |1/2 - beta| |a_n|) / (beta dt^2) [N] (M >= 0 entrywise):
        a, computed from terms that cancel (free flight: du = dt v_n), is only known to about
        8 machine epsilons of them (:func:`mpmx.simulation.contact_roundoff`)."""
        du = self._du
        if du is None:
            return 0.0
        nm = self.newmark
        size = self.M @ ((np.abs(du) + nm.dt * np.abs(self.v)
                          + nm.dt**2 * abs(0.5 - nm.beta) * np.abs(self.a)) * nm.mass_factor)
        return float(size @ size)

    def acceleration(self, du: np.ndarray) -> np.ndarray:
        """(local dofs,) nodal acceleration at the step end for the increment ``du``."""
        return self.newmark.acceleration(du, self.v, self.a)

    def evaluate(self, du: np.ndarray, tangent: bool = True):
        """As :meth:`mpmx.assembly.StepSystem.evaluate`, with the inertial terms."""
        from petsc4py import PETSc

        r, f_int, f_ext, K, trial, contact = self.system.evaluate(du, tangent)
        r = r + self.M @ self.acceleration(du)
        self._du = du
        if K is not None:
            K.axpy(self.newmark.mass_factor, self.mass_matrix(),
                   structure=PETSc.Mat.Structure.SAME_NONZERO_PATTERN)
        for term in self.terms:
            r, f_ext = term(du, r, f_ext, K)
        return r, f_int, f_ext, K, trial, contact


def nodal_corner_forces(system: "StepSystem", forces: np.ndarray) -> np.ndarray:
    """(local dofs,) sum_c N_v(X_c) f_c of corner forces ``forces`` (nc, 3) of the step's
    contact corners."""
    return np.bincount(system.corner_dofs.ravel(), minlength=system.num_dofs,
                       weights=np.einsum("ca,ci->cai", system.corners.N, forces).ravel())


def smooth_forces(model: "Model", system: "StepSystem", t_start: float, t_end: float) -> np.ndarray:
    """(local dofs,) f_ext - f_int at the step's start without the contact forces, on the
    step's basis: the step system's residual at du = 0 without its corners, its gravity taken
    back from the load factor of ``t_end`` to that of ``t_start`` (pseudo-times; a traction
    is taken at the step's end)."""
    corners = system.corners
    system.corners = None
    try:
        r0 = system.evaluate(np.zeros(system.num_dofs), tangent=False)[0]
    finally:
        system.corners = corners
    change = model.path.gravity_factor(t_end) - model.path.gravity_factor(t_start)
    if change != 0.0 and np.any(model.gravity != 0.0):
        weight = gimp_mass(model)[:, None] * model.gravity[None, :]
        r0 = r0 + change * gimp_to_nodes(system, weight)
    return -r0


def dynamic_system(model: "Model", system: "StepSystem", fixed: np.ndarray,
                   newmark: Newmark, t_start: float = 0.0, t_end: float = 0.0) -> DynamicSystem:
    """Stage 1 of a dynamic step: the mass of ``system``'s step, the projection of the GIMP
    velocities to its nodes and the nodal acceleration of the equation of motion at the step's
    start without the contact, M a_n = f_ext - f_int (module doc, Contact; collective)."""
    st = model.state
    mass = gimp_mass(model)
    data = mass_values(system, mass)
    solver = MassSolver(system, data, fixed)
    if newmark.impulse:  # the acceleration of the equation of motion, without the contact
        b_a = smooth_forces(model, system, t_start, t_end)
    else:  # the GIMPs' accelerations, projected
        b_a = gimp_to_nodes(system, mass[:, None] * st.acceleration)
    v, a = solver.solve([gimp_to_nodes(system, mass[:, None] * st.velocity), b_a])
    if system.corners is not None and newmark.impulse:  # step-average contact (contact.penalty)
        system.corners.dynamic = 1.0 / newmark.gamma
        system.corners.conserving = newmark.contact == "energy conserving"
    out = DynamicSystem(system, newmark, data, v, a, fixed)
    out.mass_solver = solver
    return out


def contact_impulse_rate(system: "DynamicSystem", contact) -> np.ndarray | None:
    """(local dofs,) w = M^-1 f_c of the step-average contact forces f_c at the nodes (their
    impulse over the step is dt f_c), zero on the fixed dofs; None without contact forces
    (collective). Uses (and then frees) the step's mass factorisation."""
    inner = system.system
    comm = inner.bg.comm
    has = contact is not None and bool(np.any(contact.force))
    if not comm.allreduce(has, op=MPI.LOR):
        return None
    f_c = nodal_corner_forces(inner, contact.average_force) if has else np.zeros(inner.num_dofs)
    if system.mass_solver is None:
        system.mass_solver = MassSolver(inner, system.mass_data, system.fixed)
    return system.mass_solver.solve([f_c])[0]


def end_step(model: "Model", system: "StepSystem | DynamicSystem", du: np.ndarray,
             contact=None) -> None:
    """Stage 4 of a step, before the GIMPs move: a dynamic step gives each GIMP the nodal
    acceleration and velocity of its end (:class:`DynamicSystem`, with the converged
    ``contact`` state: the contact impulse, module doc); a static one leaves them at rest."""
    st = model.state
    if not isinstance(system, DynamicSystem):  # (or a wrapper of one: mpmx.dynamics.stepping)
        system = getattr(system, "inner", None)
    if not isinstance(system, DynamicSystem):
        if np.any(st.velocity) or np.any(st.acceleration):
            st.velocity = np.zeros_like(st.velocity)
            st.acceleration = np.zeros_like(st.acceleration)
        return
    du = du[:system.num_dofs]  # the MPM dofs (a wrapper's follow them)
    nm = system.newmark
    a_new = system.acceleration(du)
    v_new = nm.velocity(system.v, system.a, a_new)
    w = contact_impulse_rate(system, contact) if nm.impulse else None
    if w is not None:  # the contact's share of a(du) was weighted 1 / gamma: the physical one
        a_new = a_new + (1.0 - 1.0 / nm.gamma) * w
    if system.mass_solver is not None:
        system.mass_solver.destroy()
        system.mass_solver = None
    st.velocity = nodes_to_gimps(system.system, v_new, st.size)
    st.acceleration = nodes_to_gimps(system.system, a_new, st.size)
