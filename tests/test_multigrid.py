"""Geometric multigrid on the background grid (mpmx.fem.multigrid, "cg-gmg" / "gmg-reuse"):
the levels, the interpolations (exact on linear fields, numbered alike on any rank count), and
runs that give the direct solver's answer in a few Krylov iterations per solve."""
import json

import numpy as np
import pytest
import scipy.sparse as sp

from mpmx.fem import multigrid
from mpmx.fem import to_scipy
from mpmx.fem.multigrid import GridHierarchy, level_cells, node_interpolation

from conftest import write_input


def test_levels_halve_the_axes_that_have_cells():
    assert [tuple(c) for c in level_cells(np.array([32, 32, 32]))] == [(32, 32, 32), (16, 16, 16), (8, 8, 8), (4, 4, 4)]
    # odd counts round up; a single cell along an axis stays one; the tutorial's 2^3: one level
    assert [tuple(c) for c in level_cells(np.array([41, 1, 30]))] == [(41, 1, 30), (21, 1, 15), (11, 1, 8)]
    assert len(level_cells(np.array([2, 2, 2]))) == 1


@pytest.mark.parametrize("n_fine", [(8, 6, 4), (7, 1, 5)])
def test_interpolation_is_exact_on_linear_fields(n_fine):
    """Trilinear interpolation from the coarse nodes (at twice the spacing; one beyond the
    domain where the count is odd) reproduces a linear field at every fine node, and its rows
    sum to one."""
    n_fine = np.array(n_fine)
    n_coarse = level_cells(n_fine)[1] if len(level_cells(n_fine)) > 1 else np.where(n_fine > 1, (n_fine + 1) // 2, n_fine)
    P = node_interpolation(n_fine, n_coarse)
    step = np.where(n_coarse < n_fine, 2.0, 1.0)
    xc = multigrid._ids(n_coarse) * step  # coarse node positions in fine spacings
    xf = multigrid._ids(n_fine).astype(float)
    a, g = 0.3, np.array([1.0, -2.0, 0.5])
    assert np.allclose(P @ (a + xc @ g), a + xf @ g, rtol=0, atol=1e-12)
    assert np.allclose(np.asarray(P.sum(axis=1)).ravel(), 1.0)
    assert np.abs(P @ xc[:, 0] ** 2 - xf[:, 0] ** 2).max() > 0.5  # not exact beyond (multi)linear


def test_ranks_split_the_serial_interpolation():
    """Two ranks' rows of each level's interpolation, in their global numbering, are the serial
    interpolation's rows and columns renumbered: the same operator, whatever the ownership;
    the free bodies' dofs (last rank) are carried unchanged."""
    n = np.array([8, 6, 4])
    nodes = np.prod(n + 1)
    rng = np.random.default_rng(1)
    node_block = rng.permutation(nodes)  # dolfinx's numbering of the structured nodes
    serial = GridHierarchy(n, node_block, np.array([[0, nodes]]), 0)
    ranges = np.array([[0, 140], [140, nodes]])
    two = [GridHierarchy(n, node_block, ranges, r) for r in (0, 1)]
    extra = 6
    for level in range(serial.num_levels - 1):
        S = serial.local_interpolation(level, extra)[0].toarray()
        rows = [h.local_interpolation(level, extra) for h in two]
        assert rows[0][1][1] == rows[1][1][1] == S.shape[0]
        assert rows[0][2][0] + rows[1][2][0] == S.shape[1]  # the columns split between ranks
        D = np.vstack([r[0].toarray() for r in rows])  # global rows of the 2-rank numbering
        # renumber: the serial numbering of each global row/column of the 2-rank one
        row_map = _dof_map(serial.number[level], two[0].number[level], extra)
        col_map = _dof_map(serial.number[level + 1], two[0].number[level + 1], extra)
        assert np.array_equal(D, S[np.ix_(row_map, col_map)])
        assert np.array_equal(rows[1][0].toarray()[-extra:, -extra:], np.eye(extra))


def _dof_map(serial_number, parallel_number, extra):
    """For each dof of the parallel numbering, the serial dof of the same node and component."""
    node_of_parallel = np.argsort(parallel_number)
    dofs = (3 * serial_number[node_of_parallel][:, None] + np.arange(3)).ravel()
    return np.concatenate([dofs, 3 * serial_number.size + np.arange(extra)])


def cube16(d):
    """The tutorial's compaction on 16^3 cells of 0.05 m (14,739 dofs, three grid levels):
    the plate pressed 0.8 mm in 2 increments (its second increment's GIMPs straddle faces:
    another matrix pattern), penalty factor 1000."""
    d["Mesh"]["dx refined"] = 0.05
    d["Rigid body"]["prescribed displacement z"] = -0.0008
    d["Rigid body"]["normal penalty factor"] = 1000
    d["Solver"]["number of increments"] = 2
    d["Output Data"] = {"vtu data": "no", "vtk data": "no"}


def test_geometric_multigrid_gives_the_direct_answer(tmp_path):
    """cg-gmg and gmg-reuse reach the answer of exact MUMPS solves (the summary to 1e-8) with at
    most 10 CG iterations per solve, in the second increment too: PCMG's levels are made anew
    for a matrix of another pattern (with the last pattern's Galerkin products it took 116)."""
    import mpmx

    results = {}
    for kind in ("mumps", "cg-gmg", "gmg-reuse"):
        path = write_input(tmp_path / kind, lambda d: (cube16(d), d["Solver"].update({"linear solver": kind})))
        results[kind] = mpmx.run(path, output_dir=tmp_path / kind / "out", quiet=True)
    ref = results["mumps"]
    for kind in ("cg-gmg", "gmg-reuse"):
        res = results[kind]
        assert res.solver["kind"] == kind
        for a, b in zip(res.summary.values(), ref.summary.values()):
            assert a == pytest.approx(b, rel=1e-8), (kind, res.summary, ref.summary)
        assert res.solver["krylov_iterations"] <= 10 * res.solver["solves"], res.solver
    # a multigrid set-up per solve, in both increments (3 solves from the predicted start, 4 from zero)
    assert results["cg-gmg"].solver["factorizations"] == results["cg-gmg"].solver["solves"] >= 3


def test_geometric_multigrid_on_the_octree_is_amg(tmp_path):
    """An octree has no grid hierarchy: cg-gmg runs as cg-gamg, and the log says so."""
    from mpmx.solver_model import choose

    choice = choose("cg-gmg", 10_000, "mumps", None, geometric=False)
    assert choice.kind == "cg-gamg" and "octree" in choice.note
    assert choose("gmg-reuse", 10_000, "mumps", None, geometric=False).kind == "gamg-reuse"
    assert choose("cg-gmg", 10_000, "mumps", None, geometric=True).kind == "cg-gmg"


def test_solver_key_accepts_the_multigrid_kinds(tmp_path):
    from mpmx.config.loader import load_config

    for kind in ("cg-gmg", "gmg-reuse"):
        path = write_input(tmp_path, lambda d: d["Solver"].update({"linear solver": kind}))
        assert load_config(path)["Solver"]["linear solver"] == kind
    assert json.loads(path.read_text())["Solver"]["linear solver"] == "gmg-reuse"


def _laplace_system(n: int, coefficient: np.ndarray, wide: bool = False):
    """A 3-component 7-point diffusion matrix on the (n + 1)^3 grid nodes (PETSc AIJ, the
    structured node order), with a per-node ``coefficient``, and a right-hand side; ``wide``:
    plus a weak coupling of nodes two apart along x (another pattern)."""
    import scipy.sparse as sp
    from petsc4py import PETSc

    m = n + 1
    D = sp.diags([-np.ones(m - 1), 2 * np.ones(m), -np.ones(m - 1)], [-1, 0, 1])
    I1 = sp.identity(m)
    L = sp.kron(I1, sp.kron(I1, D)) + sp.kron(I1, sp.kron(D, I1)) + sp.kron(D, sp.kron(I1, I1))
    if wide:
        W = sp.diags([-0.1 * np.ones(m - 2), 0.2 * np.ones(m), -0.1 * np.ones(m - 2)], [-2, 0, 2])
        L = L + sp.kron(I1, sp.kron(I1, W))
    C = sp.diags(np.sqrt(coefficient))
    K = sp.kron(C @ L @ C + 1e-3 * sp.identity(m**3), sp.identity(3), format="csr")
    A = PETSc.Mat().createAIJ(size=K.shape, csr=(K.indptr.astype(PETSc.IntType),
                                                K.indices.astype(PETSc.IntType), K.data),
                              comm=PETSc.COMM_SELF)
    A.assemble()
    b = A.createVecLeft()
    b.array[:] = np.random.default_rng(0).normal(size=K.shape[0])
    return A, b


@pytest.mark.parametrize("symmetric", [True, False])  # CG with ICC(0), GMRES with ILU(0)
def test_kept_levels_follow_each_matrix_of_the_same_pattern(monkeypatch, symmetric):
    """cg-gmg on matrices of the same pattern but other values (a coefficient jump of 10^4 over
    half the grid, then back) gives a fresh solver's solution, bit for bit, in its iterations:
    the Galerkin products and smoothers are those of the matrix solved (they were the first
    one's before the kept copy), while the levels (the symbolic products) are made once per
    pattern. A matrix of another pattern (a wider stencil) gets new levels, and again a fresh
    solver's solution; each is the direct solution to the Krylov tolerance."""
    from mpi4py import MPI

    from mpmx.fem import LinearSolver

    made, original = [], multigrid.set_levels
    monkeypatch.setattr(multigrid, "set_levels", lambda *a, **k: made.append(1) or original(*a, **k))
    n = 16
    hierarchy = GridHierarchy(np.array([n, n, n]), np.arange((n + 1) ** 3), np.array([[0, (n + 1) ** 3]]), 0)
    z = multigrid._ids(np.array([n, n, n]))[:, 2]
    uniform, jump = np.ones(z.size), np.where(z > n // 2, 1e4, 1.0)
    fixed = np.zeros(0, dtype=np.int64)

    def solve(solver, coefficient, wide=False):
        import scipy.sparse.linalg as sla

        A, b = _laplace_system(n, coefficient, wide)
        exact = sla.spsolve(to_scipy(A).tocsc(), b.array.copy())
        before = solver.stats.krylov_iterations
        x = solver.solve(A, b, fixed).array.copy()
        assert np.linalg.norm(x - exact) <= 1e-8 * np.linalg.norm(exact)
        return x, solver.stats.krylov_iterations - before

    def fresh():
        return LinearSolver(MPI.COMM_SELF, "cg-gmg", 3 * (n + 1) ** 3, hierarchy=hierarchy,
                            symmetric=symmetric)

    used = fresh()
    assert solve(used, uniform)[1] <= 12
    for coefficient, wide in ((jump, False), (uniform, False), (jump, True)):
        (x, its), (x_ref, its_ref) = solve(used, coefficient, wide), solve(fresh(), coefficient, wide)
        assert its == its_ref, (its, its_ref)
        assert np.array_equal(x, x_ref)
    assert len(made) == 2 + 3  # the used solver's two patterns, the three fresh solvers


def test_an_indefinite_matrix_turns_cg_into_gmres():
    """A symmetric Newton matrix need not be positive definite (the pressed icosphere's 19th
    was not): CG stops at it; the solve is redone with GMRES and the same multigrid, which
    solves it, and GMRES stays, with a note (auto used to give up multigrid for MUMPS)."""
    from mpi4py import MPI
    from petsc4py import PETSc

    from mpmx.fem import LinearSolver

    n = 16  # three levels (4^3 cells would be one: the coarsest LU alone)
    nodes = (n + 1) ** 3
    hierarchy = GridHierarchy(np.array([n, n, n]), np.arange(nodes), np.array([[0, nodes]]), 0)
    A, b = _laplace_system(n, np.ones(nodes))
    shift = A.createVecLeft()
    shift.array[:] = np.where(np.arange(3 * nodes) < 30, -50.0, 0.0)  # 30 negative eigenvalues
    A.setDiagonal(shift, addv=PETSc.InsertMode.ADD_VALUES)
    A0 = A.duplicate(copy=True)
    solver = LinearSolver(MPI.COMM_SELF, "cg-gmg", 3 * nodes, hierarchy=hierarchy)
    x = solver.solve(A, b.copy(), np.zeros(0, dtype=np.int64))
    assert not solver.symmetric and solver.ksp.getType() == "gmres"
    assert any("indefinite" in note for note in solver.notes)
    r = b.duplicate()
    A0.mult(x, r)
    r.axpy(-1.0, b)
    assert r.norm() <= 1e-8 * b.norm()


def test_a_free_body_keeps_its_dofs_on_every_level(tmp_path):
    """A plate free to settle under its weight (its dofs past the grid's, the last rank's, in
    every level's numbering): cg-gmg gives MUMPS's settlement, in a few CG iterations per
    solve (16 x 16 x 12 cells: three levels). (That the body's dofs are carried, not dropped, is
    checked by test_ranks_split_the_serial_interpolation; dropping them costs no iterations
    here.)"""
    import mpmx

    from test_free_body import resting_block

    out = {}
    for kind in ("mumps", "cg-gmg"):
        (tmp_path / kind).mkdir()
        path = resting_block(tmp_path / kind, 6400.0, solver={"linear solver": kind}, increments=2)
        data = json.loads(path.read_text())
        data["Mesh"]["dx refined"] = 0.05
        data["Output Data"] = {"vtu data": "no", "vtk data": "no"}
        path.write_text(json.dumps(data))
        out[kind] = mpmx.run(path, quiet=True)
    ref, res = out["mumps"], out["cg-gmg"]
    assert res.final_height == pytest.approx(ref.final_height, rel=1e-12)
    assert res.increments[-1].translation[0][2] == pytest.approx(ref.increments[-1].translation[0][2], rel=1e-10)
    assert res.solver["kind"] == "cg-gmg"
    assert res.solver["krylov_iterations"] <= 8 * res.solver["solves"], res.solver


def test_the_finest_smoother_keeps_the_couplings_of_neighbour_nodes():
    """mpmx.fem.near_couplings: the compiled kernel and its numpy twin drop exactly the entries
    between grid nodes more than one cell apart along an axis (in the hierarchy's global block
    numbering), and keep every entry of a row or column past the grid (a free body's dofs)."""
    from mpmx.fem.near_couplings import near_couplings, near_couplings_numpy

    rng = np.random.default_rng(3)
    n = np.array([4, 3, 2])
    nodes = int(np.prod(n + 1))
    node_block = rng.permutation(nodes)  # a reordered numbering, as dolfinx's
    hierarchy = GridHierarchy(n, node_block, np.array([[0, nodes]]), 0)
    size = 3 * nodes + 6  # and a free body's 6 dofs
    dense = np.where(rng.random((size, size)) < 0.3, rng.standard_normal((size, size)), 0.0)
    M = sp.csr_matrix(dense)
    ijk = hierarchy.block_ijk
    blocks = np.arange(size) // 3
    grid = blocks < nodes
    near = np.ones((size, size), dtype=bool)
    g = np.flatnonzero(grid)
    d = np.abs(ijk[blocks[g]][:, None, :] - ijk[blocks[g]][None, :, :]).max(axis=2)
    near[np.ix_(g, g)] = d <= 1
    expected = np.where(near, dense, 0.0)
    assert 0 < np.count_nonzero(expected) < np.count_nonzero(dense)
    for kernel in (near_couplings, near_couplings_numpy):
        indptr, kept = kernel(M.indptr.astype(np.int32), M.indices.astype(np.int32), ijk, 0)
        got = sp.csr_matrix((M.data[kept], M.indices[kept], indptr), shape=M.shape).toarray()
        assert np.array_equal(got, expected)
        # two ranks' rows (global columns), the second's from global row `cut`: the same entries
        cut = 3 * 17
        first, second = M[:cut], M[cut:]
        indptr0, kept0 = kernel(first.indptr.astype(np.int32), first.indices.astype(np.int32), ijk, 0)
        indptr1, kept1 = kernel(second.indptr.astype(np.int32), second.indices.astype(np.int32), ijk, cut)
        assert np.array_equal(np.r_[kept0, kept1 + first.nnz], kept)
        assert np.array_equal(np.r_[indptr0[:-1], indptr1 + indptr0[-1]], indptr)


def _wide_system(n: int, scale: float):
    """A 3-component SPD diffusion matrix with the 5^3-node stencil of straddling GIMPs (a 7-point
    Laplacian plus a weak square of a 27-point stencil, the components coupled: 22 % of an inner
    row's entries couple nodes at most one cell apart), on the structured (n + 1)^3 nodes, and a
    right-hand side."""
    from petsc4py import PETSc

    m = n + 1
    I1 = sp.identity(m)
    D = sp.diags([-np.ones(m - 1), 2 * np.ones(m), -np.ones(m - 1)], [-1, 0, 1])
    L = sp.kron(I1, sp.kron(I1, D)) + sp.kron(I1, sp.kron(D, I1)) + sp.kron(D, sp.kron(I1, I1))
    T = sp.diags([np.ones(m - 1), 3 * np.ones(m), np.ones(m - 1)], [-1, 0, 1])
    B = sp.kron(T, sp.kron(T, T))
    rng = np.random.default_rng(1)
    C = sp.diags(np.sqrt(1.0 + scale * rng.random(m**3)))
    S = np.array([[2.0, 0.5, 0.0], [0.5, 2.0, 0.5], [0.0, 0.5, 2.0]])  # couples the components
    K = sp.kron(C @ (L + 0.1 * (B @ B) / 11.0**3) @ C + 1e-3 * sp.identity(m**3), S, format="csr")
    A = PETSc.Mat().createAIJ(size=K.shape, csr=(K.indptr.astype(PETSc.IntType),
                                                K.indices.astype(PETSc.IntType), K.data),
                              comm=PETSc.COMM_SELF)
    A.assemble()
    b = A.createVecLeft()
    b.array[:] = rng.normal(size=K.shape[0])
    return A, b, K


def test_the_finest_smoother_factorises_the_near_couplings_of_a_wide_pattern():
    """cg-gmg on a matrix of straddling GIMPs' pattern (5^3 nodes per row): the finest smoother's
    matrix holds the near couplings alone (made once for the pattern, its values redone for the
    next matrix of that pattern), and each solve is the matrix's own (scipy's) to 1e-9."""
    from mpi4py import MPI
    from scipy.sparse.linalg import spsolve

    from mpmx.fem import LinearSolver

    n = 12
    nodes = (n + 1) ** 3
    hierarchy = GridHierarchy(np.array([n, n, n]), np.arange(nodes), np.array([[0, nodes]]), 0)
    solver = LinearSolver(MPI.COMM_SELF, "cg-gmg", 3 * nodes, hierarchy=hierarchy)
    kept = None
    for scale in (0.5, 2.0):
        A, b, K = _wide_system(n, scale)
        x = solver.solve(A, b.copy(), np.zeros(0, dtype=np.int64), rtol=1e-12, true_residual=True)
        smoother = solver.levels.smoother
        assert smoother is not None and 0.2 < smoother.getInfo()["nz_used"] / K.nnz < 0.3
        kept = kept or smoother
        assert smoother is kept  # the same pattern: the same matrix, new values
        exact = spsolve(K.tocsc(), b.array)
        assert np.linalg.norm(x.array - exact) <= 1e-9 * np.linalg.norm(exact)
    assert solver.stats.krylov_iterations <= 2 * 8, solver.stats.krylov_iterations  # 8 measured
