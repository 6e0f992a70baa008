"""Reuse of the linear solver's work across Newton iterations and increments (issue 15): a kept
factorisation preconditions GMRES, the Newton steps are inexact (Eisenstat-Walker) and tight at
the end; the converged answers are those of exact steps."""
import math

import numpy as np
import pytest
from mpi4py import MPI
from petsc4py import PETSc

import mpmx
from conftest import write_input
from test_parallel import MPIRUN, assert_same, larger_variant, run_ranks


def _larger(d):
    """tests/test_parallel.py's larger variant: 8^3 cells (2,187 dofs), a plate pressed into a
    body not aligned with the cells, 4 increments of 3 Newton iterations."""
    larger_variant(d)
    d["Output Data"] = {"vtu data": "no", "vtk data": "no"}


def _run(tmp_path, kind, edit=_larger):
    def with_solver(d):
        if edit is not None:
            edit(d)
        d["Solver"]["linear solver"] = kind
    return mpmx.run(write_input(tmp_path / kind, with_solver), quiet=True)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("reuse")
    return {kind: _run(folder, kind) for kind in ("mumps", "mumps-reuse")}


def _force_difference(a, b):
    worst = 0.0
    for x, y in zip(a.increments, b.increments):
        x, y = np.asarray(x.body_forces), np.asarray(y.body_forces)
        worst = max(worst, float(np.linalg.norm(x - y) / np.linalg.norm(y)))
    return worst


def test_reuse_converges_to_the_exact_answer(runs):
    exact, reuse = runs["mumps"], runs["mumps-reuse"]
    assert len(reuse.increments) == len(exact.increments)
    assert _force_difference(reuse, exact) <= 1e-6
    for a, b in zip(reuse.summary.values(), exact.summary.values()):
        assert a == pytest.approx(b, rel=1e-8)
    # as many Newton iterations as with exact steps (3 per increment), give or take one
    its, its0 = [h.iterations for h in reuse.increments], [h.iterations for h in exact.increments]
    assert all(abs(a - b) <= 1 for a, b in zip(its, its0)), (its, its0)


def test_a_kept_factorisation_serves_several_newton_iterations(runs):
    stats = runs["mumps-reuse"].solver
    newton = sum(h.iterations for h in runs["mumps-reuse"].increments)
    assert stats["kind"] == "mumps-reuse" and stats["solves"] == newton
    assert stats["factorizations"] < newton and stats["krylov_iterations"] > newton
    # a new factorisation of a matrix with the pattern of the kept one reuses its analysis
    assert stats["numeric_only"] >= 1
    exact = runs["mumps"].solver
    assert exact["factorizations"] == exact["solves"] == sum(h.iterations for h in runs["mumps"].increments)


def test_newton_keeps_its_quadratic_end(runs):
    """The last error of every increment is about the square of the one before (exact steps:
    6.9e-7 -> 9.5e-12): the end game's solves are tight."""
    for h in runs["mumps-reuse"].increments:
        e = h.errors
        assert e[-1] < 1e-9 and e[-2] < 1e-2
        assert math.log(e[-1]) / math.log(e[-2]) >= 1.6, e


def test_the_tutorial_keeps_its_row(tmp_path, tutorial_run):
    """auto factorises every matrix of the tutorial (81 dofs): its row is the one it always was;
    mumps-reuse gives it to 1e-9."""
    assert tutorial_run.solver["kind"] == "mumps"
    assert tutorial_run.solver["factorizations"] == tutorial_run.solver["solves"]
    reuse = _run(tmp_path, "mumps-reuse", edit=None)
    for a, b in zip(reuse.summary.values(), tutorial_run.summary.values()):
        assert a == pytest.approx(b, rel=1e-9)


# --------------------------------------------------------------------------------- unit level
def _laplacian(n, shift=0.0, scale=1.0):
    """A tridiagonal SPD matrix (sequential AIJ) built on numpy arrays, as the assembly does."""
    indptr = np.zeros(n + 1, dtype=PETSc.IntType)
    cols, vals = [], []
    for i in range(n):
        row = [j for j in (i - 1, i, i + 1) if 0 <= j < n]
        cols += row
        vals += [scale * (2.0 + shift) if j == i else -scale for j in row]
        indptr[i + 1] = len(cols)
    data = np.array(vals)
    A = PETSc.Mat().createAIJWithArrays((n, n), (indptr, np.array(cols, dtype=PETSc.IntType), data),
                                        comm=PETSc.COMM_SELF)
    A.assemble()
    return A, data


def _residual(A, x, b):
    r = b.duplicate()
    A.mult(x, r)
    r.axpy(-1.0, b)
    return r.norm() / b.norm()


def test_a_stale_factorisation_is_replaced():
    """A kept factorisation serves a nearby matrix in a few iterations; a matrix far from it is
    factorised anew (the Krylov iterations would cost more), and each solve meets its tolerance."""
    from mpmx.fem import LinearSolver

    n = 400
    solver = LinearSolver(MPI.COMM_SELF, "mumps-reuse")
    none = np.zeros(0, dtype=np.int64)
    rhs = PETSc.Vec().createSeq(n, comm=PETSc.COMM_SELF)
    rhs.setArray(np.random.default_rng(0).normal(size=n))
    A, _ = _laplacian(n, shift=0.01)
    x = solver.solve(A, rhs.copy(), none, rtol=1e-8, true_residual=True)
    assert _residual(A, x, rhs) <= 1e-8 and solver.stats.factorizations == 1
    near, _ = _laplacian(n, shift=0.0101)  # the next Newton matrix
    x = solver.solve(near, rhs.copy(), none, rtol=1e-8, true_residual=True)
    assert _residual(near, x, rhs) <= 1e-8
    assert solver.stats.factorizations == 1 and 1 <= solver.stats.trace[-1][1] <= 6
    far, _ = _laplacian(n, shift=1.0, scale=3.0)  # stiffer everywhere: the old factor is poor
    for _ in range(4):
        x = solver.solve(far, rhs.copy(), none, rtol=1e-10, true_residual=True)
        assert _residual(far, x, rhs) <= 1e-10
    assert solver.stats.factorizations == 2  # made again, once, then kept
    assert solver.stats.trace[-1][1] == 1  # a factorisation of this very matrix: one iteration


def test_the_kept_matrix_owns_its_values():
    """The assembly's matrices live on numpy arrays that later iterations replace: the kept
    preconditioner matrix is a copy, and a new factorisation of the same pattern (numeric only)
    takes the new matrix's values."""
    from mpmx.fem import LinearSolver

    n = 200
    solver = LinearSolver(MPI.COMM_SELF, "mumps-reuse")
    none = np.zeros(0, dtype=np.int64)
    rhs = PETSc.Vec().createSeq(n, comm=PETSc.COMM_SELF)
    rhs.set(1.0)
    A, data = _laplacian(n, shift=0.5)
    kept = data.copy()
    solver.solve(A, rhs.copy(), none, rtol=1e-10, true_residual=True)
    data[:] = -7.0  # the arrays reused by the next assembly
    assert np.array_equal(solver._P.getValuesCSR()[2], kept)
    solver._spent = solver.rebuild_iterations  # make the next solve factorise again
    B, _ = _laplacian(n, shift=2.0)
    x = solver.solve(B, rhs.copy(), none, rtol=1e-12, true_residual=True)
    assert solver.stats.factorizations == 2 and solver.stats.numeric_only == 1
    assert _residual(B, x, rhs) <= 1e-12 and solver.stats.trace[-1][1] == 1


def test_exact_solves_of_one_pattern_reuse_the_analysis():
    """An exact direct solver factorises a kept copy of each Newton matrix: numerically only
    while the pattern stays (an increment's iterations), with each matrix's own values (the
    assembly's arrays may change after the solve), anew for another pattern."""
    from mpmx.fem import LinearSolver

    n = 200
    solver = LinearSolver(MPI.COMM_SELF, "mumps")
    none = np.zeros(0, dtype=np.int64)
    rhs = PETSc.Vec().createSeq(n, comm=PETSc.COMM_SELF)
    rhs.set(1.0)
    for k, shift in enumerate((0.5, 2.0, 7.0)):
        A, data = _laplacian(n, shift=shift)
        x = solver.solve(A, rhs.copy(), none)
        assert _residual(A, x, rhs) <= 1e-13
        assert solver.stats.factorizations == k + 1 and solver.stats.numeric_only == k
        data[:] = -7.0  # the next assembly reuses the arrays: the kept copy must not see it
        assert np.all(solver._P.getValuesCSR()[2] != -7.0)
    import scipy.sparse as sp

    S = sp.diags([-1.0, -1.0, 5.0, -1.0, -1.0], [-2, -1, 0, 1, 2], shape=(n, n), format="csr")
    wide = PETSc.Mat().createAIJ((n, n), csr=(S.indptr.astype(PETSc.IntType),
                                              S.indices.astype(PETSc.IntType), S.data),
                                 comm=PETSc.COMM_SELF)  # another pattern: a new analysis
    x = solver.solve(wide, rhs.copy(), none)
    assert _residual(wide, x, rhs) <= 1e-12 and solver.stats.numeric_only == 2


def test_a_direct_solver_factorises_the_free_dofs_graph_alone():
    """The zeroed rows and columns of the Dirichlet dofs stay in the assembled pattern; the
    factorised copy leaves their off-diagonal entries out (the strip footing: 169,122 of
    284,688 entries, half the factorisation's time), is the same matrix, takes each new
    matrix's values in place while pattern and fixed dofs stay (numeric only), and is made
    anew for other fixed dofs."""
    import scipy.sparse as sp

    from mpmx.fem import LinearSolver

    m = 12  # a 5-point Laplacian on a 12 x 12 grid, its first and last grid rows held
    T = sp.diags([-1.0, 2.0, -1.0], [-1, 0, 1], shape=(m, m))
    S = (sp.kron(T, sp.eye(m)) + sp.kron(sp.eye(m), T)).tocsr()
    n = m * m
    fixed = np.r_[np.arange(m), np.arange(n - m, n)].astype(np.int64)
    free = np.setdiff1d(np.arange(n), fixed)
    rhs_values = np.random.default_rng(1).normal(size=n)
    solver = LinearSolver(MPI.COMM_SELF, "mumps")
    for k, scale in enumerate((1.0, 3.0)):  # the same pattern twice: numeric only the second time
        data = scale * S.data.copy()
        A = PETSc.Mat().createAIJWithArrays((n, n), (S.indptr.astype(PETSc.IntType),
                                                     S.indices.astype(PETSc.IntType), data),
                                            comm=PETSc.COMM_SELF)
        A.assemble()
        rhs = PETSc.Vec().createSeq(n, comm=PETSc.COMM_SELF)
        rhs.setArray(rhs_values.copy())
        x = solver.solve(A, rhs, fixed)
        Kf = (scale * S)[free][:, free].tocsc()
        expected = sp.linalg.spsolve(Kf, rhs_values[free])
        np.testing.assert_allclose(x.array[free], expected, rtol=1e-12)
        assert np.all(x.array[fixed] == 0.0)
        assert solver.stats.numeric_only == k
        P = sp.csr_matrix(solver._P.getValuesCSR()[::-1], shape=(n, n))
        coupled = np.isin(S.tocoo().row, fixed) | np.isin(S.tocoo().col, fixed)
        off_diagonal = S.tocoo().row != S.tocoo().col
        assert P.nnz == S.nnz - int(np.sum(coupled & off_diagonal))  # the fixed couplings left out
        A_zeroed = sp.csr_matrix(A.getValuesCSR()[::-1], shape=(n, n))
        assert abs(P - A_zeroed).max() == 0.0  # the same matrix
    A.destroy()
    B = PETSc.Mat().createAIJ((n, n), csr=(S.indptr.astype(PETSc.IntType), S.indices.astype(PETSc.IntType),
                                           S.data), comm=PETSc.COMM_SELF)
    rhs = PETSc.Vec().createSeq(n, comm=PETSc.COMM_SELF)
    rhs.setArray(rhs_values.copy())
    x = solver.solve(B, rhs, fixed[:m])  # other fixed dofs, the same pattern: a new copy
    assert solver.stats.numeric_only == 1
    keep = np.setdiff1d(np.arange(n), fixed[:m])
    np.testing.assert_allclose(x.array[keep], sp.linalg.spsolve(S[keep][:, keep].tocsc(), rhs_values[keep]),
                               rtol=1e-12)


def test_forcing_terms():
    """Eisenstat-Walker choice 2 with its safeguards: the first tolerance, the ratio of the
    errors squared, never looser than ETA_MAX, and the end game against the Newton tolerance."""
    from mpmx.fem import Forcing

    f = Forcing(tol=1e-9)
    assert f(1.0) == Forcing.ETA0 and not f.end
    assert f(0.5) == min(0.9 * 0.25, Forcing.ETA_MAX)
    f = Forcing(tol=1e-9)
    f(1.0)
    assert f(1e-3) == pytest.approx(min(0.9e-6, Forcing.ETA_MAX))  # quadratic phase
    assert not f.end
    eta = f(1e-6)  # the end: the true residual, a hundredth of the tolerance left by the solve
    assert f.end and eta == pytest.approx(1e-2 * 1e-9 / 1e-6)
    assert f(3e-9) == pytest.approx(1e-2 / 3)  # no tighter than that: round-off
    assert Forcing(tol=1e-24)(1e-12) == Forcing.ETA_MIN


def test_auto_chooses_from_the_cost_and_the_memory():
    from mpmx import solver_model as sm

    assert sm.choose("auto", 81, "mumps", None).kind == "mumps"  # the tutorial
    assert sm.choose("auto", 2_187, "mumps", None).kind == "mumps"
    assert sm.choose("auto", 27_783, "mumps", 20e9).kind == "mumps-reuse"
    big = sm.choose("auto", 2_000_000, "mumps", 20e9)
    assert big.kind == "gamg-reuse" and "would not fit" in big.note
    # a direct solver that does not fit is never used, whatever the input asks
    for kind, instead in (("mumps", "cg-gamg"), ("mumps-reuse", "gamg-reuse")):
        choice = sm.choose(kind, 27_783, "mumps", 1e9)
        assert choice.kind == instead and "more than fits" in choice.note
    assert sm.solver_bytes("mumps-reuse", 27_783) > sm.solver_bytes("mumps", 27_783) > 0.7e9
    # on the uniform grid the iterative path is geometric multigrid
    for kind, instead in (("mumps", "cg-gmg"), ("mumps-reuse", "gmg-reuse")):
        assert sm.choose(kind, 27_783, "mumps", 1e9, geometric=True).kind == instead
    assert sm.choose("auto", 2_000_000, "mumps", 20e9, geometric=True).kind == "cg-gmg"


def test_the_cost_model_follows_the_crossover_bench():
    """The model's seconds per Newton iteration against those bench/solver_crossover.py measured
    (the pressed sphere on 10-20 cells per metre, 25 Dec 2026): each within 1.5x, and auto's
    pick the cheaper measured one (cg-gmg at every size from 3,993 dofs on the uniform grid,
    exact mumps below about 3,000)."""
    from mpmx import solver_model as sm

    measured = {  # dofs: (mumps-reuse, cg-gmg) [s per Newton iteration]
        3_993: (0.053, 0.046), 6_591: (0.106, 0.081), 10_125: (0.159, 0.135),
        14_739: (0.333, 0.249), 27_783: (1.368, 0.563)}
    for n, times in measured.items():
        for kind, t in zip(("mumps-reuse", "cg-gmg"), times):
            assert 1 / 1.5 < sm.seconds_per_iteration(kind, n) / t < 1.5, (kind, n)
        assert sm.choose("auto", n, "mumps", None, geometric=True).kind == "cg-gmg"
    assert sm.factor_seconds(3_993) == pytest.approx(0.096, rel=0.5)  # exact mumps there: 0.100 s
    assert sm.choose("auto", 2_142, "mumps", None, geometric=True).kind == "mumps"  # the footing


def test_a_direct_solver_that_does_not_fit_falls_back_with_a_note():
    from mpmx.fem import LinearSolver

    solver = LinearSolver(MPI.COMM_WORLD, "mumps-reuse", num_dofs=27_783, available=1e9)
    assert solver.kind == "gamg-reuse" and solver.inexact
    assert solver.notes and "gamg-reuse instead" in solver.notes[0]


@pytest.mark.skipif(MPIRUN is None, reason="no mpirun")
def test_reuse_on_two_and_three_ranks_gives_the_serial_answer(tmp_path):
    inp = write_input(tmp_path, lambda d: (_larger(d), d["Solver"].update({"linear solver": "mumps-reuse"})))
    res = run_ranks(tmp_path, inp, (1, 2, 3))
    for n in (2, 3):
        assert_same(res[n], res[1])
        np.testing.assert_allclose(res[n]["body_forces"], res[1]["body_forces"], rtol=1e-8)


def test_restart_with_a_kept_factorisation_is_bit_for_bit(tmp_path):
    """A checkpoint drops the kept factorisation (LinearSolver.forget), so the uninterrupted
    run and one restarted from the checkpoint start the next increment alike: the same Newton
    errors and answer bit for bit, with the inexact steps of mumps-reuse."""
    import shutil

    def edit(d):  # the tutorial: a factorisation serves 6-9 increments
        d["Output Data"] = {"vtu data": "no", "vtk data": "no", "checkpoint every": 10}
        d["Solver"]["linear solver"] = "mumps-reuse"

    path = write_input(tmp_path / "a", edit)
    full = mpmx.run(path, quiet=True)
    assert full.solver["factorizations"] < full.solver["solves"] / 4  # factors were kept
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    again = mpmx.run(tmp_path / "b" / "input_data.json", quiet=True,
                     restart=tmp_path / "b" / "output" / "checkpoint_10")
    assert [h.errors for h in again.increments] == [h.errors for h in full.increments]
    assert np.array_equal(again.state.x, full.state.x)
