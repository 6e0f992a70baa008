"""The assembled Newton matrix is the derivative of the residual (contact, cut cells, ghost)."""
import numpy as np
import pytest
import scipy.sparse as sp

from conftest import deformed_model, offset_block, free_increment, residual_fd_error, write_input
from mpmx.fem import to_scipy
from mpmx.log import RunLog
from mpmx.simulation import setup_step
from mpi4py import MPI


def straddling_model(tmp_path):
    """3x3x3 cells of 0.4 m; GIMPs offset by 0.1 m so they straddle cell faces and leave the
    outer cells partly filled; a pre-deformed, pre-stressed state; the rigid cube pushed in."""
    import trimesh

    plate = trimesh.creation.box(extents=(2.0, 2.0, 0.5))
    plate.apply_translation((0.5, 0.5, 1.0))  # wide: every pushed corner meets its bottom face
    plate.export(tmp_path / "plate.stl")

    def edit(d):
        d["Rigid body"]["geometry"] = "plate.stl"
        offset_block(d)
        d["Rigid body"]["prescribed displacement z"] = -0.03
    return deformed_model(tmp_path, edit)


def test_tangent_matches_finite_difference_of_residual(tmp_path):
    model = straddling_model(tmp_path)
    setup = setup_step(model, 1.0, 1.0, RunLog(quiet=True))
    system = setup.system
    assert setup.active_cells.sum() == 18  # the two lower layers hold GIMPs, none is full
    free, du, direction = free_increment(system, setup.fixed, np.random.default_rng(5), 1e-3)
    r, _, _, K, _, contact = system.evaluate(du)
    n_active = int(contact.active.sum())
    assert n_active >= 40  # contact really active
    assert np.min(np.abs(contact.gap[contact.active])) > 1e-3  # active set stable under the FD step
    rel, fd, Kd, K = residual_fd_error(system, free, du, direction, 1e-7, K)
    print(f"tangent vs finite difference: relative error {rel:.2e}")
    assert rel < 1e-5, rel
    # the check has teeth: dropping the geometric or contact part breaks it
    contact_part = to_scipy(system.contact_tangent(contact)) @ direction
    assert np.linalg.norm((fd - (Kd - contact_part))[free]) / np.linalg.norm(Kd[free]) > 1e-2


def test_dolfinx_tables_agree_with_structured_numbering(tmp_path):
    model = straddling_model(tmp_path)
    bg, grid = model.background, model.grid
    cells = np.arange(grid.num_cells)
    struct_nodes = grid.cell_nodes(grid.cell_ijk(cells))  # (nc, 8) tensor order
    dolfinx_blocks = bg.V.dofmap.list.array.reshape(-1, 8)[bg.cell_local[cells]]
    assert np.array_equal(bg.node_block[struct_nodes], dolfinx_blocks)
    X = bg.V.tabulate_dof_coordinates()
    assert np.allclose(X[bg.node_block], grid.node_coordinates(), atol=1e-12)


def test_ghost_penalty_vanishes_on_linear_fields_only(tmp_path):
    model = straddling_model(tmp_path)
    bg, grid = model.background, model.grid
    active = np.ones(grid.num_cells, dtype=bool)
    partial = np.zeros(grid.num_cells, dtype=bool)
    partial[grid.cell_id(np.array([1, 1, 2]))] = True  # one cut cell on top of the centre

    def ghost_matrix(ghost_value):
        rows, cols, vals = bg.ghost_entries(active, partial, ghost_value)
        return sp.csr_matrix((vals, (rows, cols)), shape=(bg.num_dofs, bg.num_dofs))

    KG = ghost_matrix(1e6)
    X = grid.node_coordinates()
    linear = (X @ np.array([[0.1, 0.2, -0.3], [0.0, 0.5, 0.1], [0.2, -0.1, 0.4]])).ravel()
    u = np.zeros(bg.num_dofs)
    u[bg.node_dofs(np.arange(grid.num_nodes)).ravel()] = linear
    assert np.linalg.norm(KG @ u) < 1e-8 * np.abs(KG).max() * np.abs(u).max()
    quad = np.zeros(bg.num_dofs)
    quad[bg.node_dofs(np.arange(grid.num_nodes))[:, 2]] = (X[:, 2] - 0.6) ** 2
    energy = quad @ (KG @ quad)
    assert energy > 0
    # coefficient ghost_value * h / 3: the energy scales linearly with the ghost value
    assert quad @ (ghost_matrix(2e6) @ quad) / energy == pytest.approx(2, rel=1e-12)
    # only the faces of the cut cell with its 5 neighbours (its top face is on the boundary)
    assert len(bg.ghost_faces(active, partial)) == 5
    assert bg.ghost_entries(active, np.zeros_like(partial), 1e6) is None


def test_gimp_spanning_three_cells_widens_the_pattern(tmp_path):
    """A GIMP stretched over 3 cells along x and z (its stencil nodes 3 apart): the matrix
    pattern widens to offsets [-3, 3]^3 and the tangent is still the derivative."""
    model = straddling_model(tmp_path)
    st = model.state
    centre = np.argmin(np.linalg.norm(st.x - [0.6, 0.4, 0.6], axis=1))
    st.l[centre] = [0.35, 0.1, 0.35]  # 0.7 m wide: 3 cells of 0.4 m
    setup = setup_step(model, 1.0, 1.0, RunLog(quiet=True))
    system = setup.system
    assert system.reach == 3 and max(max(g.shape) for g in system.basis.groups) == 3
    free, du, direction = free_increment(system, setup.fixed, np.random.default_rng(7), 1e-4)
    rel = residual_fd_error(system, free, du, direction, 1e-7, system.evaluate(du)[3])[0]
    assert rel < 1e-5


def test_fbar_tangent_matches_finite_difference(tmp_path):
    """F-bar (cell-mean dilation): the assembled matrix, with its cell coupling H (x) g, is the
    derivative of the residual; dropping the coupling breaks it."""
    model = straddling_model(tmp_path)
    model.config["Solver"]["F-bar"] = "yes"
    setup = setup_step(model, 1.0, 1.0, RunLog(quiet=True))
    system = setup.system
    assert system.fbar is not None and system.fbar.num_cells >= 8
    free, du, direction = free_increment(system, setup.fixed, np.random.default_rng(11), 1e-3)
    r, _, _, K, _, contact = system.evaluate(du)
    rel = residual_fd_error(system, free, du, direction, 1e-7, K)[0]
    print(f"F-bar tangent vs finite difference: {rel:.2e}")
    assert rel < 1e-5, rel
    # the F-bar stress differs from the plain one (the check is not of the plain tangent)
    model.config["Solver"]["F-bar"] = "no"
    f_int = system.evaluate(du, tangent=False)[1]
    plain = setup_step(model, 1.0, 1.0, RunLog(quiet=True)).system.evaluate(du, tangent=False)[1]
    assert np.linalg.norm((plain - f_int)[free]) > 1e-3 * np.linalg.norm(f_int[free])


@pytest.mark.parametrize("fbar", ["no", "yes"])
def test_a_held_component_leaves_the_other_entries_as_they_were(tmp_path, fbar):
    """A displacement component held at every node (the y of a plane-strain slice) has no
    element-matrix entries computed by the compiled kernels (Hencky's, and the principal one of
    F-bar): every entry outside its rows and columns is bit for bit the one of the full matrix,
    so the solver's matrix, those rows and columns zeroed, is too."""
    from mpmx.simulation import held_components

    model = straddling_model(tmp_path)
    model.config["Solver"]["F-bar"] = fbar
    setup = setup_step(model, 1.0, 1.0, RunLog(quiet=True))
    system = setup.system
    assert list(system.held_components) == [0, 0, 0]  # rollers at the base only: none held
    du = free_increment(system, setup.fixed, np.random.default_rng(3), 1e-3)[1]
    system.eig_hint = None  # each evaluation's Jacobi iterations start alike (from the identity)
    full = to_scipy(system.evaluate(du)[3]).toarray()
    system.held_components = np.array([0, 1, 0], dtype=np.int64)
    system.eig_hint = None
    held = to_scipy(system.evaluate(du)[3]).toarray()
    y = np.arange(full.shape[0]) % 3 == 1
    np.testing.assert_array_equal(held[np.ix_(~y, ~y)], full[np.ix_(~y, ~y)])
    gimp_part = full - held  # in the held rows and columns: the GIMPs' entries, left out
    yy = np.abs(gimp_part[np.ix_(y, y)])
    assert np.count_nonzero(yy > 1.0) > 100 and yy.max() > 1e3  # GIMP stiffness, N/m
    # held_components: y is held when every supported node's y-dof is fixed
    bg = model.background
    nodes = np.arange(model.grid.num_nodes)
    y_dofs = bg.owned_node_dofs(nodes).reshape(-1, 3)[:, 1]
    assert list(held_components(bg, nodes, y_dofs)) == [0, 1, 0]
    assert list(held_components(bg, nodes, y_dofs[1:])) == [0, 0, 0]


def test_kept_slots_give_the_same_matrix(tmp_path, monkeypatch):
    """The numpy path keeps its stencil runs' and F-bar boxes' AIJ slots for the step
    (StepSystem.kept_slots): a later evaluation, at another du, gives the matrix and residual of
    a fresh system that keeps none, bit for bit."""
    from mpmx.assembly import StepSystem

    monkeypatch.setenv("MPMX_COMPILED", "0")  # the numpy path
    model = straddling_model(tmp_path)
    model.config["Solver"]["F-bar"] = "yes"
    setup = setup_step(model, 1.0, 1.0, RunLog(quiet=True))
    system = setup.system
    assert not system.compiled and not system.compiled_plastic
    free, du, direction = free_increment(system, setup.fixed, np.random.default_rng(11), 1e-3)
    system.evaluate(np.zeros_like(du))[3].destroy()  # keeps the slots
    assert len(system._kept_slots) >= 2
    r1, K1 = (lambda out: (out[0], to_scipy(out[3])))(system.evaluate(du))
    monkeypatch.setattr(StepSystem, "KEPT_SLOT_BYTES", 0)
    fresh = setup_step(model, 1.0, 1.0, RunLog(quiet=True)).system
    r2, K2 = (lambda out: (out[0], to_scipy(out[3])))(fresh.evaluate(du))
    assert not fresh._kept_slots
    assert np.array_equal(r1, r2)
    assert (K1 != K2).nnz == 0 and K1.nnz == K2.nnz


def test_ghost_entries_from_reference_faces_equal_dolfinx_assembly(tmp_path):
    """K_G summed from the three reference face matrices is dolfinx's assembly of the form on
    the faces themselves (several cut cells, faces of all three normals)."""
    model = straddling_model(tmp_path)
    bg, grid = model.background, model.grid
    active = np.ones(grid.num_cells, dtype=bool)
    partial = np.zeros(grid.num_cells, dtype=bool)
    partial[grid.cell_id(np.array([[1, 1, 2], [0, 2, 1], [2, 0, 0]]))] = True
    n = bg.num_dofs
    fast = sp.csr_matrix((lambda r, c, v: (v, (r, c)))(*bg.ghost_entries(active, partial, 3e5)), shape=(n, n))
    ref = sp.csr_matrix((lambda r, c, v: (v, (r, c)))(*bg.ghost_entries_dolfinx(active, partial, 3e5)), shape=(n, n))
    assert abs(ref).max() > 0 and len(bg.ghost_faces(active, partial)) > 10
    assert abs(fast - ref).max() <= 1e-12 * abs(ref).max()


# --- which Newton matrices are symmetric: CG or GMRES (issue 13) --------------------------

def _asymmetry(model):
    """|K - K^T|_F / |K|_F of the first Newton matrix of a pre-deformed ``model``."""
    setup = setup_step(model, 1.0, 1.0, RunLog(quiet=True))
    free, du, _ = free_increment(setup.system, setup.fixed, np.random.default_rng(5), 1e-3)
    K = to_scipy(setup.system.evaluate(du)[3])[free][:, free]
    return sp.linalg.norm(K - K.T) / sp.linalg.norm(K)


def test_tangent_is_symmetric_decides_cg_or_gmres(tmp_path):
    """Every non-symmetric tangent (F-bar, friction, Drucker-Prager with psi != phi) is declared
    so, and an iterative solve of it is GMRES: F-bar's matrix is |K - K^T| / |K| ~ 1e-4 off."""
    from mpmx.fem import LinearSolver
    from mpmx.materials import DruckerPrager
    from mpmx.simulation import tangent_is_symmetric

    model = straddling_model(tmp_path)
    assert tangent_is_symmetric(model)
    assert _asymmetry(model) < 1e-12
    model.config["Solver"]["F-bar"] = "yes"
    assert _asymmetry(model) > 1e-6
    assert not tangent_is_symmetric(model)
    for kind in ("cg-gamg", "gamg-reuse"):
        solver = LinearSolver(MPI.COMM_WORLD, kind, 10**6, tangent_is_symmetric(model))
        assert (solver.kind, solver.ksp.getType()) == (kind, "gmres")
    assert LinearSolver(MPI.COMM_WORLD, "gamg-reuse", 10**6, True).ksp.getType() == "cg"
    model.config["Solver"]["F-bar"] = "no"
    model.bodies[0].friction = 0.3
    assert not tangent_is_symmetric(model)
    model.bodies[0].friction = 0.0
    model.materials = [DruckerPrager(E=1e6, nu=0.3, phi=30.0, psi=10.0)]
    assert not tangent_is_symmetric(model)
    model.materials = [DruckerPrager(E=1e6, nu=0.3, phi=30.0, psi=30.0)]
    assert tangent_is_symmetric(model)


def test_a_run_with_fbar_solves_iteratively_with_gmres(tmp_path, monkeypatch):
    """simulate() hands the decision to the linear solver: with F-bar and "auto" where no
    factorisation fits in memory (made so here), geometric multigrid with GMRES."""
    import mpmx
    from mpmx import solver_model
    from mpmx.fem import linear

    kinds = []
    configure = linear.LinearSolver._configure

    def spy(self, kind):
        configure(self, kind)
        kinds.append(self.ksp.getType())

    monkeypatch.setattr(solver_model, "DIRECT_MEMORY_SHARE", 0.0)
    monkeypatch.setattr(linear.LinearSolver, "_configure", spy)
    path = write_input(tmp_path, lambda d: d["Solver"].update({"F-bar": "yes", "number of increments": 2}))
    res = mpmx.run(path, quiet=True)
    assert kinds[0] == "gmres" and res.solver["kind"] == "cg-gmg"  # ("cg": GMRES if not symmetric)
