"""An exact direct solve (mumps) on 1-3 ranks of a 2D Laplacian whose held dofs change on one
rank only, the pattern staying: the factorised copy without the fixed dofs' couplings is made
anew on every rank (its key holds each rank's fixed dofs), no rank waits on another, and each
solve is scipy's answer on the free dofs to 1e-12. Prints "OK <numeric-only factorisations>"
on rank 0."""
import numpy as np
import scipy.sparse as sp
from mpi4py import MPI
from petsc4py import PETSc
from scipy.sparse.linalg import spsolve

from mpmx.fem import LinearSolver

comm = MPI.COMM_WORLD
m = 16
T = sp.diags([-1.0, 2.0, -1.0], [-1, 0, 1], shape=(m, m))
S = (sp.kron(T, sp.eye(m)) + sp.kron(sp.eye(m), T)).tocsr()
n = m * m
cuts = [n * r // comm.size for r in range(comm.size + 1)]
lo, hi = cuts[comm.rank], cuts[comm.rank + 1]
rhs_values = np.random.default_rng(2).normal(size=n)
held = [np.arange(m), np.r_[np.arange(m), np.arange(n - m, n)], np.r_[np.arange(m), np.arange(n - m, n)]]
solver = LinearSolver(comm, "mumps", n)
for k, (every, scale) in enumerate(zip(held, (1.0, 1.0, 2.0))):
    # the second solve holds the last grid row too, whose dofs are the last rank's alone
    fixed = every[(every >= lo) & (every < hi)].astype(np.int64)
    rows = (scale * S)[lo:hi]
    A = PETSc.Mat().createAIJ(size=((hi - lo, n), (hi - lo, n)), comm=comm,
                              csr=(rows.indptr.astype(PETSc.IntType), rows.indices.astype(PETSc.IntType),
                                   rows.data))
    A.assemble()
    b = A.createVecLeft()
    b.array[:] = rhs_values[lo:hi]
    x = solver.solve(A, b, fixed)
    got = np.concatenate(comm.allgather(x.array))
    free = np.setdiff1d(np.arange(n), every)
    exact = spsolve((scale * S)[free][:, free].tocsc(), rhs_values[free])
    assert np.linalg.norm(got[free] - exact) <= 1e-12 * np.linalg.norm(exact), k
    assert np.all(got[every] == 0.0)
    A.destroy()
if comm.rank == 0:
    print("OK", solver.stats.numeric_only)
