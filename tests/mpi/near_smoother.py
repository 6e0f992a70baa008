"""cg-gmg on 1-3 ranks on a matrix of straddling GIMPs' pattern (tests/test_multigrid.py's
wide system): the finest smoother's matrix (each rank's rows of the near couplings, made once
for the pattern, its values redone for the next matrix) and each solve the matrix's own
(scipy's) to 1e-9. Prints "OK <Krylov iterations> <near entries / entries>" on rank 0."""
import sys
from pathlib import Path

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc
from scipy.sparse.linalg import spsolve

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from test_multigrid import _wide_system  # noqa: E402

from mpmx.fem import LinearSolver  # noqa: E402
from mpmx.fem.multigrid import GridHierarchy  # noqa: E402

comm = MPI.COMM_WORLD
n = 12
nodes = (n + 1) ** 3
cuts = [nodes * r // comm.size for r in range(comm.size + 1)]
ranges = np.array([[cuts[r], cuts[r + 1]] for r in range(comm.size)])
lo, hi = 3 * cuts[comm.rank], 3 * cuts[comm.rank + 1]
hierarchy = GridHierarchy(np.array([n, n, n]), np.arange(nodes), ranges, comm.rank)
solver = LinearSolver(comm, "cg-gmg", 3 * nodes, hierarchy=hierarchy)
kept, share = None, 0.0
for scale in (0.5, 2.0):
    _, b_seq, K = _wide_system(n, scale)
    rows = K[lo:hi]
    A = PETSc.Mat().createAIJ(size=((hi - lo, 3 * nodes), (hi - lo, 3 * nodes)), comm=comm,
                              csr=(rows.indptr.astype(PETSc.IntType), rows.indices.astype(PETSc.IntType),
                                   rows.data))
    A.assemble()
    b = A.createVecLeft()
    b.array[:] = b_seq.array[lo:hi]
    x = solver.solve(A, b.copy(), np.zeros(0, dtype=np.int64), rtol=1e-12, true_residual=True)
    smoother = solver.levels.smoother
    assert smoother is not None
    share = smoother.getInfo(PETSc.Mat.InfoType.GLOBAL_SUM)["nz_used"] / K.nnz
    kept = kept or smoother
    assert smoother is kept  # the same pattern: the same matrix, new values
    got = np.concatenate(comm.allgather(x.array))
    exact = spsolve(K.tocsc(), b_seq.array)
    assert np.linalg.norm(got - exact) <= 1e-9 * np.linalg.norm(exact)
if comm.rank == 0:
    print("OK", solver.stats.krylov_iterations, f"{share:.3f}")
